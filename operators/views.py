"""Pictures of a bake: a render of the baked colours and the convergence plot."""
from __future__ import annotations

import bpy


def _attribute_material(attribute):
    """Emission shader (strength 1) fed by the colour attribute: renders the bake as is."""
    mat = bpy.data.materials.get("Radiosity View") or bpy.data.materials.new("Radiosity View")
    if bpy.app.version < (5, 0, 0) and not mat.use_nodes:
        mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    attr = nt.nodes.new("ShaderNodeVertexColor")
    attr.layer_name = attribute
    em = nt.nodes.new("ShaderNodeEmission")
    em.inputs["Strength"].default_value = 1.0
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(attr.outputs["Color"], em.inputs["Color"])
    nt.links.new(em.outputs["Emission"], out.inputs["Surface"])
    return mat


def render_attribute(path, attribute="Radiosity", resolution=400, samples=16, threads=2):
    """Render the scene's camera view of the baked attribute to a PNG with Cycles (CPU).

    Uses a view-layer material override, so the user's materials are untouched;
    the override and render settings are restored afterwards.
    """
    scene = bpy.context.scene
    view_layer = bpy.context.view_layer
    if scene.camera is None:
        raise RuntimeError("the scene has no camera to render from")
    r = scene.render
    saved = dict(engine=r.engine, x=r.resolution_x, y=r.resolution_y, pct=r.resolution_percentage,
                 path=r.filepath, fmt=r.image_settings.file_format, tm=r.threads_mode, th=r.threads,
                 override=view_layer.material_override, view=scene.view_settings.view_transform)
    try:
        r.engine = "CYCLES"
        scene.cycles.device = "CPU"
        scene.cycles.samples = samples
        scene.cycles.use_adaptive_sampling = False
        scene.cycles.use_denoising = False
        scene.cycles.max_bounces = 0
        r.resolution_x = r.resolution_y = resolution
        r.resolution_percentage = 100
        r.threads_mode, r.threads = "FIXED", threads
        r.image_settings.file_format = "PNG"
        scene.view_settings.view_transform = "Standard"
        view_layer.material_override = _attribute_material(attribute)
        r.filepath = path
        bpy.ops.render.render(write_still=True)
    finally:
        r.engine = saved["engine"]
        r.resolution_x, r.resolution_y, r.resolution_percentage = saved["x"], saved["y"], saved["pct"]
        r.filepath = saved["path"]
        r.image_settings.file_format = saved["fmt"]
        r.threads_mode, r.threads = saved["tm"], saved["th"]
        view_layer.material_override = saved["override"]
        scene.view_settings.view_transform = saved["view"]
    return path


def convergence_plot(path, history, title="Convergence"):
    """p-error (area-weighted mean |p|, all channels) against steps and against seconds."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [h for h in history if h.get("perror")]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    if rows:
        steps = [h["step"] for h in rows]
        secs = [h["seconds"] for h in rows]
        err = [max(h["perror"]["all"]["mean"], 1e-12) for h in rows]
        unshot = [max(h["unshot"], 1e-12) for h in rows]
        for ax, x, lab in ((axes[0], steps, "steps (shots + gathers)"), (axes[1], secs, "seconds since bake start")):
            ax.semilogy(x, err, label="p-error mean |p|")
            ax.semilogy(x, unshot, "--", label="unshot / emitted")
            ax.set_xlabel(lab)
            ax.grid(True, which="both", alpha=0.3)
            ax.legend()
    else:
        for ax in axes:
            ax.text(0.5, 0.5, "no p-error history (run with --reference)", ha="center", va="center")
    axes[0].set_ylabel("relative error")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path

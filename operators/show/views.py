"""Pictures of a bake: a render of the baked colours, the convergence plot (PNG),
and the error views on the model (radiosity.view)."""
from __future__ import annotations

import math

import bpy
import numpy as np

try:        # optional: the CLI's PNG uses it when installed (Blender ships none)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
except ImportError:
    Figure = FigureCanvasAgg = None

from ...solver.iterate.error import estimated_perror, perror
from ..bake import state
from ..bridge.records import record_written
from ..bridge.writeback import WritebackError, apply_corner_colours, plan_corner_colours
from . import plot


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


def _history_panels(history):
    rows = [h for h in history if h.get("perror")]
    steps = [h["step"] for h in rows]
    secs = [h["seconds"] for h in rows]
    err = [max(h["perror"]["all"]["mean"], 1e-12) for h in rows]
    unshot = [max(h["unshot"], 1e-12) for h in rows]
    return rows, [(lab, x, err, unshot) for lab, x in (("steps (shots + gathers)", steps),
                                                        ("seconds since bake start", secs))]


def convergence_plot(path, history, title="Convergence"):
    """p-error (area-weighted mean |p|, all channels) against steps and against seconds.
    matplotlib when installed; else the numpy rasteriser (plot.py): never an ImportError."""
    rows, panels = _history_panels(history)
    if Figure is None:
        rgba = plot.plot_rgba(
            [{"xlabel": lab, "ylabel": "relative error" if i == 0 else "",
              "series": [("p-error mean |p|", x, err, False), ("unshot / emitted", x, unshot, True)]
              if rows else []} for i, (lab, x, err, unshot) in enumerate(panels)],
            title, 1000, 400, empty_text="no p-error history (run with --reference)")
        return plot.write_png(path, rgba)
    fig = Figure(figsize=(10, 4))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    for ax, (lab, x, err, unshot) in zip(axes, panels):
        if rows:
            ax.semilogy(x, err, label="p-error mean |p|")
            ax.semilogy(x, unshot, "--", label="unshot / emitted")
            ax.set_xlabel(lab)
            ax.grid(True, which="both", alpha=0.3)
            ax.legend()
        else:
            ax.text(0.5, 0.5, "no p-error history (run with --reference)", ha="center", va="center")
    axes[0].set_ylabel("relative error")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100, format="png")
    return path


# --------------------------------------------------------------------------- error views
#
# Each view is its own colour attribute next to the bake (never the bake itself),
# written flat per element (smoothing would blur exactly what a view must show),
# and made the active colour attribute; "Show Bake" makes the bake active again.

UNDER = (0.15, 0.35, 1.0)     # under-lit (p < 0): blue
OVER = (1.0, 0.3, 0.05)       # over-lit (p > 0): red-orange
SHOOTER = (0.1, 0.9, 0.2)     # ffa view: elements that shot this session (huge ffa)
GATHERER = (1.0, 0.85, 0.0)   # ffa view: the next gatherers (smallest ffa)
LOG_DECADES = 3.0

VIEWS = {   # key -> (label, attribute suffix)
    "PERROR": ("p-error", "p-error"),
    "ESTIMATED": ("Estimated Error", "estimated error"),
    "FFA": ("Covered Form Factor", "ffa"),
}


def view_attribute(bake_attribute, view):
    return f"{bake_attribute} {VIEWS[view][1]}"


def intensity(mag, scale, log):
    """|p| -> [0, 1]: full at `scale`; log maps LOG_DECADES decades below it onto the ramp."""
    r = np.asarray(mag, float) / scale
    if log:
        return np.clip((np.log10(np.maximum(r, 1e-300)) + LOG_DECADES) / LOG_DECADES, 0.0, 1.0)
    return np.clip(r, 0.0, 1.0)


def signed_colours(p, channel="ALL", scale=0.1, log=True):
    """(n,3) signed p-error -> (n,3) RGB: blue under-lit, red over-lit, brightness by |p|."""
    p = np.asarray(p, float)
    if channel == "ALL":   # the channel with the largest |p|, keeping its sign
        v = p[np.arange(len(p)), np.abs(p).argmax(1)]
    else:
        v = p[:, "RGB".index(channel)]
    t = intensity(np.abs(v), scale, log)[:, None]
    return np.where((v < 0)[:, None], t * np.array(UNDER), t * np.array(OVER))


def ffa_colours(ffa, gatherers=0):
    """ffa in [0, 1] as grey; shooters (huge ffa) green; the next `gatherers` yellow."""
    ffa = np.asarray(ffa, float)
    out = np.repeat(np.clip(ffa, 0.0, 1.0)[:, None], 3, 1)
    out[ffa > 1.0 + 1e-6] = SHOOTER
    if gatherers > 0:
        out[np.argsort(ffa, kind="stable")[:gatherers]] = GATHERER
    return out


def legend(settings):
    """Rows (text) describing the scale, for the panel."""
    s = settings.view_scale
    if settings.view_log:
        ticks = ", ".join(f"{s * 10 ** -k:.3g}" for k in range(int(LOG_DECADES), -1, -1))
        ramp = f"|p| log scale: black <= {s * 10 ** -LOG_DECADES:.3g}, full at >= {s:.3g} ({ticks})"
    else:
        ramp = f"|p| linear: black at 0, full at >= {s:.3g}"
    return ["Blue: under-lit (p < 0)", "Red: over-lit (p > 0)", ramp,
            "ffa: grey = covered form factor 0..1, green = shot, yellow = next gatherers"]


def view_values(ses, view, settings):
    """(n,3) display colours per element for `view`, from the session's last result."""
    res = ses.result
    el = res.elements
    if view == "PERROR":
        if ses.reference is None:
            raise ValueError("no reference: run Compute Reference (or bake with Reference) first")
        p = perror(res.radiosity, ses.reference, el.area)
        return signed_colours(p, settings.view_channel, settings.view_scale, settings.view_log)
    if view == "ESTIMATED":
        est = estimated_perror(res.radiosity, res.unshot, el.area, el.reflectance)
        # the estimate is light still to arrive: under-lit by construction
        return signed_colours(-est, settings.view_channel, settings.view_scale, settings.view_log)
    if view == "FFA":
        g = ses.settings.gathers_per_session if ses.settings.method == "interleaved" else 0
        return ffa_colours(res.ffa, g)
    raise ValueError(f"unknown view {view!r}")


class _Shown:
    """What writeback.plan_corner_colours reads: elements and display values (x pi:
    it stores exitance / pi, and views want the colour itself)."""

    def __init__(self, elements, colours):
        self.elements, self._c = elements, np.asarray(colours, float) * math.pi

    def display_radiosity(self):
        return self._c


def show_solid_attributes(context):
    """Solid-mode viewports show the active colour attribute, so the view is visible."""
    screen = context.screen
    for area in (screen.areas if screen is not None else ()):
        for space in area.spaces:
            if space.type == "VIEW_3D" and space.shading.type == "SOLID":
                space.shading.color_type = "VERTEX"
        area.tag_redraw()


def write_view(context, view):
    ses = state.SESSIONS.get(context.scene.name)
    if ses is None or ses.result is None:
        raise ValueError("bake first: the views show the last bake of this session")
    settings = context.scene.radiosity
    name = view_attribute(ses.settings.attribute, view)
    planned, _ = plan_corner_colours(ses.export, _Shown(ses.result.elements,
                                                        view_values(ses, view, settings)), False)
    apply_corner_colours(planned, name)
    for p in planned:
        record_written(bpy.data.objects[p.object_name].data, name)
    context.scene.radiosity_stats.view = view
    show_solid_attributes(context)
    return name, [p.object_name for p in planned]


def show_bake(context):
    ses = state.SESSIONS.get(context.scene.name)
    name = ses.settings.attribute if ses is not None else context.scene.radiosity.attribute
    for ob in context.scene.objects:
        if ob.type == "MESH" and name in ob.data.color_attributes:
            ob.data.color_attributes.active_color = ob.data.color_attributes[name]
            ob.data.update()
    context.scene.radiosity_stats.view = ""
    show_solid_attributes(context)


class RADIOSITY_OT_view(bpy.types.Operator):
    """Show an error view of the last bake on the model (its own attribute: the bake is kept)"""
    bl_idname = "radiosity.view"
    bl_label = "Radiosity View"
    bl_options = {"REGISTER", "UNDO"}

    view: bpy.props.EnumProperty(name="View", description="What the model shows", items=[
        ("BAKE", "Bake", "The baked radiosity"),
        ("PERROR", "p-error", "Signed relative error against the reference: blue under-lit, red over-lit"),
        ("ESTIMATED", "Estimated Error", "Error estimated from the unshot energy, no reference needed"),
        ("FFA", "Covered Form Factor", "ffa of the last session: what picks the gatherers")])

    @classmethod
    def poll(cls, context):
        return state.allow(cls, state.session_refusal(
            context.scene, "the error views show the last bake of this session"))

    def execute(self, context):
        if self.view == "BAKE":
            show_bake(context)
            return {"FINISHED"}
        if state.edit_mode_objects(context.scene):
            self.report({"ERROR"}, "Leave Edit Mode first")
            return {"CANCELLED"}
        try:
            name, objs = write_view(context, self.view)
        except (ValueError, WritebackError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Radiosity: {VIEWS[self.view][0]} in attribute {name!r} on {len(objs)} object(s)")
        return {"FINISHED"}


classes = (RADIOSITY_OT_view,)


# Blender's own helper: registers in order, unregisters in reverse.
register, unregister = bpy.utils.register_classes_factory(classes)

"""See the bake: viewport Solid shading, the material hookup for renders (a
Cycles render of it gives the stored radiance x 2^stops), and Clear restoring
the user's materials exactly."""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import FakeLayout  # noqa: E402
import interleaved_radiosity  # noqa: E402
from interleaved_radiosity.operators.bake import live, pipeline, state  # noqa: E402
from interleaved_radiosity.operators.bake.settings import BakeSettings  # noqa: E402
from interleaved_radiosity.operators.bridge import build, records  # noqa: E402
from interleaved_radiosity.operators.show import display, shipping  # noqa: E402
from interleaved_radiosity.operators.bridge.records import record_written  # noqa: E402


@pytest.fixture(autouse=True)
def fresh():
    bpy.ops.wm.read_homefile(use_empty=True)
    yield
    state.SESSIONS.clear()
    bpy.ops.wm.read_homefile(use_empty=True)


def snapshot(mat):
    nt = mat.node_tree
    nodes = sorted((n.name, n.bl_idname, getattr(n, "is_active_output", None)) for n in nt.nodes)
    links = sorted((l.from_node.name, l.from_socket.identifier, l.to_node.name, l.to_socket.identifier)
                   for l in nt.links)
    return nodes, links


def test_hookup_is_removed_by_clear_and_leaves_materials_as_they_were():
    build.new_cornell_scene(0.3)
    s = BakeSettings(tolerance=1e-3)
    live.adopt(bpy.context.scene, s, pipeline.run_bake(s))
    shipping.write_light_from_session(bpy.context.scene)
    scene = bpy.context.scene
    mats = {m.name: snapshot(m) for m in bpy.data.materials}
    vt = scene.view_settings.view_transform
    hooked = display.show_render(bpy.context, "Radiosity", "LIGHT", 1.0, "Standard")
    assert sorted(hooked) == sorted(mats)
    for name in hooked:
        nt = bpy.data.materials[name].node_tree
        active = [n for n in nt.nodes if n.type == "OUTPUT_MATERIAL" and n.is_active_output]
        assert [n.name for n in active] == [display.NODE + " Output"]
        g = nt.nodes[display.NODE]
        assert g.node_tree.nodes["Attribute"].layer_name == "Radiosity Light"
    assert scene.view_settings.view_transform == "Standard"
    display.set_view(scene, stops=-2.0)
    g = bpy.data.node_groups[display.group_name("Radiosity Light", "LIGHT")]
    assert g.nodes["Exposure"].outputs[0].default_value == 0.25
    # hooking twice does not stack
    display.show_render(bpy.context, "Radiosity", "FULL", 0.0, "AgX")
    assert sum(n.name.startswith(display.NODE) for n in bpy.data.materials["Floor"].node_tree.nodes) == 2
    display.show_viewport(bpy.context, "Radiosity")
    assert scene.display.shading.color_type == "VERTEX"
    assert all(o.data.color_attributes.active_color.name == "Radiosity"
               for o in scene.objects if o.type == "MESH")

    assert display.clear_display(scene) == len(mats)
    assert {m.name: snapshot(m) for m in bpy.data.materials} == mats
    assert not [g for g in bpy.data.node_groups if g.name.startswith(display.GROUP)]
    assert scene.view_settings.view_transform == vt
    assert display.SCENE_PROP not in scene
    # the bake itself (linear) is untouched by the display
    assert "Radiosity" in bpy.data.objects["Floor"].data.color_attributes


def _plane_scene(value, base=None):
    """A camera looking at a plane filling the view, its attribute `value` everywhere."""
    bpy.ops.mesh.primitive_plane_add(size=4.0)
    plane = bpy.context.active_object
    if base is not None:
        mat = bpy.data.materials.new("Grey")
        if bpy.app.version < (5, 0, 0):
            mat.use_nodes = True
        mat.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (*base, 1.0)
        plane.data.materials.append(mat)
    for name in ("Radiosity", "Radiosity Light"):
        a = plane.data.color_attributes.new(name, "FLOAT_COLOR", "CORNER")
        a.data.foreach_set("color", np.tile([*value, 1.0], len(a.data)).astype(np.float32))
        record_written(plane.data, name)
    cam = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    cam.location = (0, 0, 3)
    bpy.context.scene.collection.objects.link(cam)
    scene = bpy.context.scene
    scene.camera = cam
    r = scene.render
    r.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 1
    scene.cycles.use_denoising = False
    r.resolution_x = r.resolution_y = 8
    r.threads_mode, r.threads = "FIXED", 2
    return plane


def _render_centre(tmp_path):
    scene = bpy.context.scene
    scene.render.image_settings.file_format = "OPEN_EXR"    # linear, no view transform baked in
    scene.render.filepath = str(tmp_path / "r.exr")
    bpy.ops.render.render(write_still=True)
    img = bpy.data.images.load(str(tmp_path / "r.exr"))
    px = np.array(img.pixels[:]).reshape(8, 8, 4)
    return px[3:5, 3:5, :3].reshape(-1, 3).mean(0)


@pytest.mark.parametrize("mode,base", [("FULL", None), ("LIGHT", (0.5, 0.25, 1.0))])
def test_render_shows_stored_radiance_times_exposure(tmp_path, mode, base):
    value = (0.25, 0.1, 0.05)
    plane = _plane_scene(value, base)
    display.show_render(bpy.context, "Radiosity", mode, 1.0, "Standard")
    if base is None:
        assert plane.get(display.SLOT_PROP)      # no material: a display slot was added
    want = 2.0 * np.array(value) * (np.array(base) if mode == "LIGHT" else 1.0)
    np.testing.assert_allclose(_render_centre(tmp_path), want, rtol=1e-3)
    display.clear_display(bpy.context.scene)
    assert len(plane.data.materials) == (0 if base is None else 1)
    assert display.GROUP not in bpy.data.materials


def test_operators_use_output_settings():
    interleaved_radiosity.register()
    try:
        _plane_scene((0.2, 0.2, 0.2), (0.8, 0.8, 0.8))
        out = bpy.context.scene.radiosity_output
        out.output, out.display_exposure, out.view_transform = "LIGHT", 2.0, "Standard"
        assert bpy.ops.radiosity.show_render() == {"FINISHED"}
        g = bpy.data.node_groups[display.group_name("Radiosity Light", "LIGHT")]
        assert g.nodes["Exposure"].outputs[0].default_value == 4.0
        out.display_exposure = 1.0               # live update of the display gain
        assert g.nodes["Exposure"].outputs[0].default_value == 2.0
        assert bpy.ops.radiosity.show_viewport() == {"FINISHED"}
        assert bpy.ops.radiosity.clear_display() == {"FINISHED"}
        assert "Exposure" not in [n.name for m in bpy.data.materials for n in m.node_tree.nodes]
    finally:
        interleaved_radiosity.unregister()


def test_output_panel_draws_in_the_radiosity_tab():
    import types
    from interleaved_radiosity.ui import panel, panel_output
    interleaved_radiosity.register()
    try:
        cls = panel_output.RADIOSITY_PT_output
        assert cls.bl_parent_id in {c.__name__ for c in panel.classes}
        assert cls.bl_category == "Radiosity"
        scene = bpy.context.scene
        log = []
        ctx = types.SimpleNamespace(scene=scene)
        assert cls.poll(ctx)
        cls.draw(types.SimpleNamespace(layout=FakeLayout(log)), ctx)
        ops = {k for kind, k in log if kind == "operator"}
        assert {"radiosity.show_viewport", "radiosity.show_render", "radiosity.clear_display",
                "radiosity.write_light", "radiosity.export_ready"} <= ops
        props = {k for kind, k in log if kind == "prop"}
        assert {"output", "display_exposure", "view_transform",
                "export_format", "export_exposure", "tone"} <= props
    finally:
        interleaved_radiosity.unregister()


def test_clear_removes_hookup_records_and_outputs():
    from interleaved_radiosity.operators.bake import subset
    from interleaved_radiosity.operators.show import clear
    build.new_cornell_scene(0.3)
    scene = bpy.context.scene
    mats = {m.name: snapshot(m) for m in bpy.data.materials}
    subset.bake_subset(bpy.context, BakeSettings(tolerance=1e-3), output="LIGHT")
    shipping.write_export_ready(scene)
    display.show_render(bpy.context, "Radiosity", "FULL", 0.0, "Standard")
    assert records.records(scene)
    clear.clear_scene(scene)
    assert {m.name: snapshot(m) for m in bpy.data.materials} == mats
    assert not records.records(scene)
    for o in scene.objects:
        if o.type == "MESH":
            assert not o.data.color_attributes, o.name

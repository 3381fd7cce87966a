"""Ship to engines through FBX: Blender's own FBX exporter (io_scene_fbx, in the
bpy wheel) writes the export-ready colours as the mesh's vertex colours, and
Blender's FBX importer reads back, per object and corner, the same 8-bit sRGB
values."""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from interleaved_radiosity.operators.bake import pipeline  # noqa: E402
from interleaved_radiosity.operators.bridge import outputs  # noqa: E402
from interleaved_radiosity.operators.bake.settings import BakeSettings  # noqa: E402

from interleaved_radiosity.operators.bridge import build  # noqa: E402

from interleaved_radiosity.operators.show import shipping  # noqa: E402

pytestmark = pytest.mark.slow

CELL = 0.3


def _srgb(attr):
    buf = np.empty(len(attr.data) * 4, np.float32)
    attr.data.foreach_get("color_srgb", buf)
    return buf.reshape(-1, 4)[:, :3]


@pytest.mark.parametrize("curve", ["NONE", "REINHARD"])
def test_fbx_roundtrip_keeps_the_export_colours(tmp_path, curve):
    bpy.ops.wm.read_homefile(use_empty=True)
    try:
        build.new_cornell_scene(CELL)
        pipeline.run_bake(BakeSettings(tolerance=1e-4))
        written = shipping.write_export_ready(bpy.context.scene, fmt="BYTE", stops=1.0, curve=curve)
        assert written
        name = outputs.export_name("Radiosity")
        expected = {o.name: _srgb(o.data.color_attributes[name])
                    for o in bpy.context.scene.objects if o.type == "MESH"}
        assert all(np.ptp(v) > 0.05 for v in expected.values() if len(v) > 8)  # not blank
        path = str(tmp_path / "baked.fbx")
        assert bpy.ops.export_scene.fbx(filepath=path, object_types={"MESH"}, colors_type="SRGB",
                                        prioritize_active_color=True) == {"FINISHED"}
        bpy.ops.wm.read_homefile(use_empty=True)
        assert bpy.ops.import_scene.fbx(filepath=path, colors_type="SRGB") == {"FINISHED"}
        imported = {o.name: o for o in bpy.context.scene.objects if o.type == "MESH"}
        assert set(imported) == set(expected)
        for obj_name, want in expected.items():
            attrs = imported[obj_name].data.color_attributes
            assert len(attrs) >= 1, obj_name
            got = _srgb(attrs[0])
            assert got.shape == want.shape
            assert np.abs(got - want).max() <= 0.5 / 255 + 1e-6, obj_name
    finally:
        bpy.ops.wm.read_homefile(use_empty=True)


def test_a_pipeline_bake_is_recorded_for_clear():
    """The CLI's path (pipeline.run_bake, no operator): Clear still finds what it wrote."""
    from interleaved_radiosity.operators.show import clear
    bpy.ops.wm.read_homefile(use_empty=True)
    try:
        build.new_cornell_scene(CELL)
        out = pipeline.run_bake(BakeSettings(tolerance=1e-3))
        meshes = [bpy.data.objects[n].data for n in out.written]
        assert meshes and all("Radiosity" in m.color_attributes for m in meshes)
        n_attr, _ = clear.clear_scene(bpy.context.scene)
        assert n_attr == len(meshes)
        assert not any("Radiosity" in m.color_attributes for m in meshes)
    finally:
        bpy.ops.wm.read_homefile(use_empty=True)

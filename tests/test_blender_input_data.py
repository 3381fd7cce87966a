"""Bad and odd Blender input, part 2: shared and linked data, modes, cancelling,
receivers, sides and the memory budget (bpy wheel)."""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402

from blender_helpers import attribute  # noqa: E402
from test_blender_input import mesh_object, point_light  # noqa: E402

from interleaved_radiosity.operators.bake import pipeline  # noqa: E402
from interleaved_radiosity.operators.bridge import outputs  # noqa: E402
from interleaved_radiosity.operators.bake.settings import BakeSettings  # noqa: E402

from interleaved_radiosity.operators.bridge import build, export, writeback  # noqa: E402
from interleaved_radiosity.solver.scene import SceneError  # noqa: E402

QUAD = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]


@pytest.fixture(autouse=True)
def fresh_file():
    bpy.ops.wm.read_homefile(use_empty=True)
    yield
    bpy.ops.wm.read_homefile(use_empty=True)


def grey():
    return build.principled_material("Grey", (0.5, 0.5, 0.5))


def grid_floor(size, cells=12):
    """A flat-shaded grid (corners to sample), reflectance 0.5, at z = 0."""
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=cells, y_subdivisions=cells, size=size)
    floor = bpy.context.object
    floor.name = "Floor"
    floor.data.materials.append(grey())
    return floor


def corner_xy(obj):
    lv = np.empty(len(obj.data.loops), np.int32)
    obj.data.loops.foreach_get("vertex_index", lv)
    co = np.empty(len(obj.data.vertices) * 3, np.float32)
    obj.data.vertices.foreach_get("co", co)
    return co.reshape(-1, 3)[lv, :2]


def linked_pair():
    """Two quads sharing one mesh, one right under the lamp, one far off to the side."""
    a = mesh_object("Near", QUAD, [(0, 1, 2, 3)], material=grey())
    b = bpy.data.objects.new("Far", a.data)
    b.location = (4, 0, 0)
    bpy.context.scene.collection.objects.link(b)
    point_light((0.5, 0.5, 1.0))
    bpy.context.view_layer.update()
    return a, b


def snapshot():
    """Every mesh's colour attributes, to compare before and after a failed bake."""
    out = {}
    for m in bpy.data.meshes:
        for at in m.color_attributes:
            out[(m.name, at.name)] = np.array([tuple(d.color) for d in at.data])
    return out, sorted(m.name for m in bpy.data.meshes), {o.name: o.data.name for o in bpy.data.objects
                                                          if o.type == "MESH"}


def same(before, after):
    (a, ma, oa), (b, mb, ob) = before, after
    assert ma == mb and oa == ob and a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


# --------------------------------------------------------------------------- linked duplicates

def test_linked_duplicates_refused_by_default_naming_them():
    linked_pair()
    with pytest.raises(export.ExportError, match=r"'Far', 'Near'.*turn on Single User"):
        pipeline.run_bake(BakeSettings(method="exact"))
    assert not bpy.data.meshes["Near"].color_attributes


def test_single_user_gives_each_its_own_lighting():
    a, b = linked_pair()
    out = pipeline.run_bake(BakeSettings(method="exact", single_user=True))
    assert a.data is not b.data and "Near" in {a.data.name, b.data.name}
    copied = out.report["scene"]["single_user"]
    assert len(copied) == 1 and bpy.data.objects[copied[0]].data.name != "Near"
    assert any("single-user" in w for w in out.warnings)
    near, far = attribute(a)[:, :3].mean(), attribute(b)[:, :3].mean()
    assert near > 10 * far > 0


def test_writes_after_a_single_user_bake_find_the_copies():
    """Later writes from the bake's export (light only, the error views) go to
    the single-user copies, not refused as 'changed since the export'."""
    a, b = linked_pair()
    out = pipeline.run_bake(BakeSettings(method="exact", single_user=True))
    written = outputs.write_light_only(bpy.context.scene, out.export, out.result)
    assert sorted(written) == ["Far", "Near"]
    assert attribute(a, "Radiosity Light")[:, :3].mean() > 10 * attribute(b, "Radiosity Light")[:, :3].mean() > 0


def test_linked_duplicates_bake_to_new_meshes():
    a, b = linked_pair()
    out = pipeline.run_bake(BakeSettings(method="exact", to_new_meshes=True))
    assert sorted(out.written) == ["Far.radiosity", "Near.radiosity"] and a.data is b.data
    near = attribute(bpy.data.objects["Near.radiosity"])[:, :3].mean()
    far = attribute(bpy.data.objects["Far.radiosity"])[:, :3].mean()
    assert near > 10 * far > 0


def test_hidden_user_of_a_shared_mesh_keeps_the_original():
    a, b = linked_pair()
    b.hide_render = True
    with pytest.raises(export.ExportError, match="shared"):
        pipeline.run_bake(BakeSettings(method="exact"))
    pipeline.run_bake(BakeSettings(method="exact", single_user=True))
    assert a.data is not b.data and not b.data.color_attributes and a.data.color_attributes


# --------------------------------------------------------------------------- modifiers, edit mode, libraries

def test_modifiers_written_on_the_original_corners():
    """Displace keeps the topology, Subdivision changes it: both are written on
    their own mesh's corners. Remesh keeps no trace of the original faces: not
    written, named in the warnings; bake to new meshes still writes it."""
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=4, y_subdivisions=4, size=2.0)
    grid = bpy.context.object
    grid.modifiers.new("d", "DISPLACE").strength = 0.1         # moves vertices, same topology
    bpy.ops.mesh.primitive_plane_add(size=1.0, location=(3, 0, 0))
    sub = bpy.context.object
    sub.modifiers.new("s", "SUBSURF").levels = 1             # new topology, traced back
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(-3, 0, 0))
    rem = bpy.context.object
    rem.modifiers.new("r", "REMESH")                         # new topology, no trace
    point_light((1.5, 0, 2))
    out = pipeline.run_bake(BakeSettings(method="exact"))
    assert sorted(out.written) == sorted([grid.name, sub.name])
    assert any(rem.name in w and "no trace" in w for w in out.warnings)
    assert attribute(grid)[:, :3].min() > 0
    assert len(attribute(sub)) == 4 and attribute(sub)[:, :3].min() > 0
    assert out.report["scene"]["modifier_corners"] == {sub.name: {"corners": 4, "nearest": 0}}
    out = pipeline.run_bake(BakeSettings(method="exact", to_new_meshes=True))
    assert f"{sub.name}.radiosity" in out.written and f"{rem.name}.radiosity" in out.written


def test_edit_mode_is_left_and_edits_are_kept():
    bpy.ops.mesh.primitive_cube_add(size=2.0)
    cube = bpy.context.object
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.subdivide()                 # only in the edit mesh until Edit Mode is left
    point_light((0, 0, 5))
    out = pipeline.run_bake(BakeSettings(method="exact"))
    assert cube.mode == "OBJECT" and len(cube.data.polygons) == 24
    assert out.report["scene"]["left_edit_mode"] == [cube.name]
    assert len(attribute(cube)) == len(cube.data.loops) == 96


def test_library_linked_object_casts_shadows_but_is_not_written(tmp_path):
    lib = tmp_path / "lib.blend"
    mesh_object("Shade", [(-1, -1, 1), (1, -1, 1), (1, 1, 1), (-1, 1, 1)], [(0, 1, 2, 3)])
    bpy.ops.wm.save_as_mainfile(filepath=str(lib), check_existing=False)
    bpy.ops.wm.read_homefile(use_empty=True)
    with bpy.data.libraries.load(str(lib), link=True) as (src, dst):
        dst.objects = ["Shade"]
    shade = dst.objects[0]
    bpy.context.scene.collection.objects.link(shade)
    floor = grid_floor(6.0)
    point_light((0, 0, 3))
    bpy.context.view_layer.update()
    out = pipeline.run_bake(BakeSettings(method="exact"))
    assert out.written == ["Floor"]
    assert any("Shade" in w and "library" in w for w in out.warnings)
    c = attribute(floor)[:, :3]
    xy = corner_xy(floor)
    under = (np.abs(xy) < 0.7).all(axis=1)
    rim = (np.abs(xy) > 2.0).any(axis=1)
    assert c[under].max() < 0.2 * c[rim].min()        # the linked quad shades the floor


# --------------------------------------------------------------------------- cancel and failures

def small_room():
    objs = build.add_scene_objects(__import__("interleaved_radiosity.solver.scenes", fromlist=["x"])
                                   .cornell_box(0.25))
    bpy.context.view_layer.update()
    return objs


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.integers(0, 40))
def test_cancel_at_any_step_writes_nothing(k):
    bpy.ops.wm.read_homefile(use_empty=True)
    small_room()
    pipeline.run_bake(BakeSettings(method="shooting", tolerance=1e-2))
    before = snapshot()

    def cancel(p):
        return p.step >= k

    with pytest.raises(pipeline.BakeCancelled, match="nothing written"):
        pipeline.run_bake(BakeSettings(method="interleaved", tolerance=1e-9, shots_per_session=5,
                                                gathers_per_session=2), callback=cancel)
    same(before, snapshot())


@pytest.mark.parametrize("fail_at", [0, 3, 7])
def test_write_failure_part_way_rolls_back(monkeypatch, fail_at):
    objs = small_room()
    pipeline.run_bake(BakeSettings(method="shooting", tolerance=1e-2))
    # A linked duplicate too, so that a mesh copy has to be undone as well.
    twin = bpy.data.objects.new("Twin", objs[0].data)
    twin.location = (0, 0, -2)
    bpy.context.scene.collection.objects.link(twin)
    bpy.context.view_layer.update()
    before = snapshot()
    real, calls = writeback._ensure_attribute, []

    def flaky(mesh, name):
        calls.append(mesh.name)
        if len(calls) > fail_at:
            raise KeyboardInterrupt          # the harshest interruption
        return real(mesh, name)

    monkeypatch.setattr(writeback, "_ensure_attribute", flaky)
    with pytest.raises(KeyboardInterrupt):
        pipeline.run_bake(BakeSettings(method="shooting", tolerance=1e-2, single_user=True,
                                                attribute="Radiosity"))
    same(before, snapshot())


def test_new_meshes_failure_keeps_the_previous_copies(monkeypatch):
    small_room()
    pipeline.run_bake(BakeSettings(method="shooting", tolerance=1e-2, to_new_meshes=True))
    names = sorted(o.name for o in bpy.data.collections["Radiosity Bake"].objects)
    n_meshes = len(bpy.data.meshes)
    real, calls = writeback._new_object, []

    def flaky(p, name):
        calls.append(p)
        if len(calls) > 4:
            raise RuntimeError("disk full")
        return real(p, name)

    monkeypatch.setattr(writeback, "_new_object", flaky)
    with pytest.raises(RuntimeError):
        pipeline.run_bake(BakeSettings(method="shooting", tolerance=1e-2, to_new_meshes=True))
    assert sorted(o.name for o in bpy.data.collections["Radiosity Bake"].objects) == names
    assert len(bpy.data.meshes) == n_meshes


# --------------------------------------------------------------------------- receivers, sides, memory

def test_selected_receivers_others_cast_shadows_only():
    floor = grid_floor(4.0)
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0, 0, 1))
    box = bpy.context.object
    point_light((0, 0, 3))
    bpy.ops.object.select_all(action="DESELECT")
    floor.select_set(True)
    ex = export.export_scene(receivers="SELECTED")
    rec = ex.arrays.face_receiver
    nf = len(floor.data.polygons)
    assert rec[:nf].all() and not rec[nf:].any()
    out = pipeline.run_bake(BakeSettings(method="exact", receivers="SELECTED"))
    assert out.written == ["Floor"] and not any("Cube" in w for w in out.warnings)
    assert "Radiosity" not in box.data.color_attributes
    c = attribute(floor)[:, :3]
    xy = corner_xy(floor)
    assert c[(np.abs(xy) < 0.3).all(axis=1)].max() < 0.2 * c.max()    # the box's shadow
    bpy.ops.object.select_all(action="DESELECT")
    with pytest.raises(export.ExportError, match="no render-visible mesh is selected"):
        pipeline.run_bake(BakeSettings(receivers="SELECTED"))


def test_unselected_emitter_still_emits():
    floor = mesh_object("Floor", [(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], [(0, 1, 2, 3)],
                        material=grey())
    lamp = build.principled_material("Lamp", (0, 0, 0), (1, 1, 1), 5.0)
    mesh_object("Panel", [(-1, -1, 1), (-1, 1, 1), (1, 1, 1), (1, -1, 1)], [(0, 1, 2, 3)], material=lamp)
    bpy.ops.object.select_all(action="DESELECT")
    floor.select_set(True)
    out = pipeline.run_bake(BakeSettings(method="exact", receivers="SELECTED"))
    assert out.written == ["Floor"] and attribute(floor)[:, :3].min() > 0


def test_two_sided_auto_always_never():
    plane = mesh_object("Plane", QUAD, [(0, 1, 2, 3)], location=(0, 0, 3))
    bpy.ops.mesh.primitive_cube_add(size=1.0)
    cube = bpy.context.object
    point_light((0.5, 0.5, 5))
    bpy.context.view_layer.update()
    faces = {"AUTO": [True] + [False] * 6, "ALWAYS": [True] * 7, "NEVER": [False] * 7}
    for mode, expect in faces.items():
        assert export.export_scene(two_sided=mode).arrays.face_two_sided.tolist() == expect, mode
    n = {m: pipeline.run_bake(BakeSettings(method="exact", two_sided=m, coarse_divisions=0)).result.elements.n
         for m in ("AUTO", "NEVER")}                    # faces as they are: one element each
    assert n == {"AUTO": 8, "NEVER": 7}
    cube["radiosity_two_sided"] = True                  # per-object override of AUTO
    assert export.export_scene().arrays.face_two_sided.all()
    plane["radiosity_two_sided"] = False
    assert not export.export_scene().arrays.face_two_sided[0]
    # Emitters are two-sided whatever the mode.
    plane.data.materials.append(build.principled_material("E", (0, 0, 0), (1, 1, 1), 1.0))
    assert export.export_scene(two_sided="NEVER").arrays.face_two_sided[0]


def test_open_part_of_a_mesh_is_two_sided_closed_part_is_not():
    bpy.ops.mesh.primitive_cube_add(size=1.0)
    cube = bpy.context.object
    bpy.ops.mesh.primitive_plane_add(size=1.0, location=(3, 0, 0))
    plane = bpy.context.object
    bpy.ops.object.select_all(action="DESELECT")
    cube.select_set(True)
    plane.select_set(True)
    bpy.context.view_layer.objects.active = cube
    bpy.ops.object.join()
    point_light((0, 0, 5))
    two = export.export_scene().arrays.face_two_sided
    assert sorted(two.tolist()) == [False] * 6 + [True]


def test_front_side_is_written_for_two_sided_faces():
    """Lit from below, the plane's front (+Z normal) stores 0. Its back is lit but sees
    nothing, so it is no element (solver/geometry/blind.py), and the bake still runs."""
    plane = mesh_object("Plane", QUAD, [(0, 1, 2, 3)], material=grey())
    point_light((0.5, 0.5, -1.0))
    out = pipeline.run_bake(BakeSettings(method="exact", coarse_divisions=0))   # the face as it is
    assert out.result.elements.n == 1 and out.result.stats["blind_backs_skipped"] == 1
    np.testing.assert_array_equal(attribute(plane)[:, :3], 0.0)


def test_memory_budget_fails_early_with_numbers():
    small_room()
    with pytest.raises(SceneError, match=r"needs about [\d.,]+ MB.*budget of 0\.01 MB"):
        pipeline.run_bake(BakeSettings(reference=True, memory_budget_mb=0.01))
    assert not any(m.color_attributes for m in bpy.data.meshes)
    assert BakeSettings(memory_budget_mb=123.0).solve_options().memory_budget_mb == 123.0
    with pytest.raises(ValueError, match="memory_budget_mb"):
        BakeSettings(memory_budget_mb=0).validate()


def test_collection_instances_bake_to_new_meshes_each_lit_its_own_way():
    coll = bpy.data.collections.new("Src")
    bpy.context.scene.collection.children.link(coll)
    mesh = bpy.data.meshes.new("Quad")
    mesh.from_pydata(QUAD, [], [(0, 1, 2, 3)])
    mesh.materials.append(grey())
    coll.objects.link(bpy.data.objects.new("Quad", mesh))
    inst = bpy.data.objects.new("Inst", None)
    inst.instance_type, inst.instance_collection = "COLLECTION", coll
    inst.location = (5, 0, 0)                          # far from the lamp
    bpy.context.scene.collection.objects.link(inst)
    point_light((0.5, 0.5, 1.0))
    bpy.context.view_layer.update()
    out = pipeline.run_bake(BakeSettings(method="exact"))
    assert out.written == ["Quad"] and any("instance" in w for w in out.warnings)
    out = pipeline.run_bake(BakeSettings(method="exact", to_new_meshes=True))
    assert len(out.written) == 2
    a, b = (attribute(bpy.data.objects[n])[:, :3].mean() for n in out.written)
    assert max(a, b) > 10 * min(a, b) > 0

"""Blender end to end with the bpy wheel: export, write-back, operator and CLI."""
import json
import math
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import attribute, run_cli, saved_cornell  # noqa: E402

import interleaved_radiosity  # noqa: E402
from interleaved_radiosity.operators.bake import pipeline  # noqa: E402
from interleaved_radiosity.operators.bake.settings import BakeSettings  # noqa: E402
from interleaved_radiosity.operators.bridge import build, export  # noqa: E402
from interleaved_radiosity.solver import scenes  # noqa: E402

CELL = 0.15                       # coarse Cornell box: ~100 quads, fast
LIGHT = 15.0 * np.array([1.0, 0.85, 0.6])
FAST = ["--tolerance", "1e-3"]


@pytest.fixture(autouse=True)
def fresh_file():
    bpy.ops.wm.read_homefile(use_empty=True)
    yield
    bpy.ops.wm.read_homefile(use_empty=True)


@pytest.fixture(scope="module")
def cornell_blend(tmp_path_factory):
    return saved_cornell(tmp_path_factory, CELL, "scenes")


def _meshes():
    return [o for o in bpy.context.scene.objects if o.type == "MESH"]


def check_baked(name="Radiosity"):
    meshes = _meshes()
    assert len(meshes) == 8
    for o in meshes:
        attr = o.data.color_attributes.get(name)
        assert attr is not None, f"{o.name} has no {name}"
        assert attr.domain == "CORNER" and attr.data_type == "FLOAT_COLOR"
        c = attribute(o, name)
        assert len(c) == len(o.data.loops)
        assert np.isfinite(c).all()
        assert (c[:, :3] >= 0).all()
        if o.name == "Light":
            np.testing.assert_allclose(c[:, :3], np.broadcast_to(LIGHT, c[:, :3].shape), rtol=1e-4)
        else:
            assert c[:, :3].max() > 0, f"{o.name} received no light"


# --------------------------------------------------------------------------- export

def test_export_matches_solver_scene():
    bpy.ops.wm.read_homefile(use_empty=True)
    build.add_scene_objects(scenes.cornell_box(0.1))
    ex = export.export_scene()
    ref = scenes.to_arrays(scenes.cornell_box(0.1))
    a = ex.arrays
    assert a.triangles.shape == ref.triangles.shape and a.n_faces == ref.n_faces
    np.testing.assert_allclose(a.vertices, ref.vertices, atol=1e-6)
    np.testing.assert_allclose(a.face_emission, ref.face_emission, rtol=1e-6)
    np.testing.assert_allclose(a.face_reflectance, ref.face_reflectance, atol=1e-6)
    np.testing.assert_array_equal(a.face_two_sided, ref.face_two_sided)
    assert not ex.warnings and all(m.writable for m in ex.objects)


def _normals(a):
    p = a.vertices[a.triangles]
    return np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])


def test_export_mirrored_object_keeps_normals():
    bpy.ops.mesh.primitive_plane_add(size=1.0)
    plane = bpy.context.object
    plane.data.materials.append(build.principled_material("E", (0, 0, 0), (1, 1, 1), 1.0))
    n0 = _normals(export.export_scene().arrays)
    assert (n0[:, 2] > 0).all()
    plane.scale = (-1.0, 1.0, 1.0)         # mirrored in x: the front still faces +Z
    bpy.context.view_layer.update()
    n1 = _normals(export.export_scene().arrays)
    assert (n1[:, 2] > 0).all()


def test_export_modifiers_instances_and_hidden():
    bpy.ops.mesh.primitive_cube_add(size=1.0)
    cube = bpy.context.object
    cube.data.materials.append(build.principled_material("E", (0.5, 0.5, 0.5), (1, 1, 1), 2.0))
    cube.modifiers.new("sub", "SUBSURF").levels = 1
    bpy.ops.object.duplicate_move_linked()          # linked duplicate shares the mesh
    twin = bpy.context.object
    bpy.ops.mesh.primitive_plane_add(size=1.0, location=(5, 0, 0))
    bpy.context.object.hide_render = True
    ex = export.export_scene()
    assert len(ex.objects) == 2                       # hidden plane skipped
    assert ex.stats["triangles"] == 2 * 24 * 2        # subdivided: 24 quads per cube
    # written on the original mesh's corners (origins.py): each takes an evaluated corner
    om = ex.objects[0]
    assert om.writable and om.corners is not None and om.corners.nearest == 0
    assert om.corners.corners == len(cube.data.loops) == 24
    assert om.corners.source.max() < om.n_loops == 96
    assert not any(a.name.startswith(".radiosity_origin") for a in cube.data.attributes)
    np.testing.assert_allclose(ex.arrays.face_emission.max(0), math.pi * 2.0)
    assert ex.arrays.face_two_sided.all()
    assert twin.name in {m.name for m in ex.objects}


def test_export_material_fallbacks_and_lights():
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    plane = bpy.context.object
    mat = build.principled_material("Textured", (0.3, 0.4, 0.5))
    tex = mat.node_tree.nodes.new("ShaderNodeTexChecker")
    bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    mat.node_tree.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    plane.data.materials.append(mat)
    bpy.ops.mesh.primitive_plane_add(size=1.0, location=(3, 0, 0))   # no material
    for kind, loc in (("POINT", (0, 0, 2)), ("SUN", (0, 0, 5)), ("SPOT", (1, 0, 2)), ("AREA", (0, 1, 2))):
        bpy.ops.object.light_add(type=kind, location=loc)
        bpy.context.object.data.energy = 10.0
    area = bpy.context.object
    area.data.shape = "RECTANGLE"
    area.data.size, area.data.size_y = 2.0, 1.0
    ex = export.export_scene()
    assert any("Textured" in w and "linked" in w for w in ex.warnings)
    np.testing.assert_allclose(ex.arrays.face_reflectance[:1], [[0.3, 0.4, 0.5]], atol=1e-6)
    np.testing.assert_allclose(ex.arrays.face_reflectance[-1], [0.8, 0.8, 0.8], atol=1e-6)
    kinds = sorted(type(l).__name__ for l in ex.arrays.lights)
    assert kinds == ["AreaLight", "PointLight", "SpotLight", "SunLight"]
    al = next(l for l in ex.arrays.lights if type(l).__name__ == "AreaLight")
    poly = al.polygon
    n = np.cross(poly[1] - poly[0], poly[2] - poly[0])
    assert n[2] < 0 and np.isclose(np.linalg.norm(n), 2.0)          # lit side is -Z, area 2
    sun = next(l for l in ex.arrays.lights if type(l).__name__ == "SunLight")
    np.testing.assert_allclose(sun.direction, [0, 0, -1], atol=1e-6)
    np.testing.assert_allclose(sun.irradiance, [10, 10, 10])


def test_export_rejects_empty_and_unlit():
    with pytest.raises(export.ExportError, match="nothing to bake"):
        export.export_scene()
    bpy.ops.mesh.primitive_cube_add()
    with pytest.raises(export.ExportError, match="no light"):
        export.export_scene()


# --------------------------------------------------------------------------- write-back units

def test_furnace_stores_s_over_one_minus_rho():
    """Closed box, every face emitting S with reflectance rho: stored S/(1-rho)."""
    build.add_scene_objects(scenes.closed_box(1.0, 3, reflectance=0.5, strength=1.5))
    pipeline.run_bake(BakeSettings(method="gathering", tolerance=1e-7))
    c = attribute(bpy.data.objects["Box"])[:, :3]
    np.testing.assert_allclose(c, 1.5 / (1 - 0.5), rtol=5e-3)


# --------------------------------------------------------------------------- operator

def test_operator_bakes_cornell_box(registered, tmp_path):
    build.new_cornell_scene(CELL)
    report = tmp_path / "op.json"
    assert bpy.ops.radiosity.bake(tolerance=1e-3, report_path=str(report)) == {"FINISHED"}
    check_baked()
    data = json.loads(report.read_text())
    assert data["scene"]["objects"] == 8 and data["scene"]["elements"] > 0


def test_operator_flat_custom_name_and_new_meshes(registered):
    build.new_cornell_scene(CELL)
    assert bpy.ops.radiosity.bake(tolerance=1e-3, smooth=False, attribute="GI") == {"FINISHED"}
    check_baked("GI")
    assert bpy.ops.radiosity.bake(tolerance=1e-3, to_new_meshes=True) == {"FINISHED"}
    coll = bpy.data.collections["Radiosity Bake"]
    assert len(coll.objects) == 8
    for o in coll.objects:
        c = attribute(o)
        assert len(c) == len(o.data.loops) > 0 and np.isfinite(c).all() and (c >= 0).all()
    light = coll.objects["Light.radiosity"]
    np.testing.assert_allclose(attribute(light)[:, :3], np.broadcast_to(LIGHT, (len(light.data.loops), 3)),
                               rtol=1e-4)
    # Baking again replaces the copies instead of piling them up.
    assert bpy.ops.radiosity.bake(tolerance=1e-3, to_new_meshes=True) == {"FINISHED"}
    assert len(bpy.data.collections["Radiosity Bake"].objects) == 8


def test_operator_cancels_without_light(registered):
    bpy.ops.mesh.primitive_cube_add()
    with pytest.raises(RuntimeError, match="no light"):
        bpy.ops.radiosity.bake()
    assert "Radiosity" not in bpy.context.object.data.color_attributes


def test_cli_command_registered(registered):
    from interleaved_radiosity.operators import cli
    assert interleaved_radiosity._cli_handle is not None
    assert cli.blender_command(["bake", "missing.blend", "--out", "x.blend"]) == 2


# --------------------------------------------------------------------------- CLI

def test_cli_bake(cornell_blend, tmp_path):
    out, rep = tmp_path / "baked.blend", tmp_path / "report.json"
    r = run_cli("bake", cornell_blend, "--out", out, "--report", rep, "--reference", *FAST)
    assert r.returncode == 0, r.stderr
    assert "elements" in r.stdout and "solver: full matrix" in r.stdout
    assert "(against the exact solve)" in r.stdout
    assert sorted(os.listdir(tmp_path)) == ["baked.blend", "report.json"]
    data = json.loads(rep.read_text())
    assert {"scene", "settings", "timings", "history", "result"} <= set(data)
    assert {"elements", "triangles", "objects", "warnings"} <= set(data["scene"])
    assert {"export", "bvh", "form_factors", "iterations", "writeback", "total"} <= set(data["timings"])
    h = data["history"]
    assert h and all({"step", "kind", "seconds", "unshot", "perror"} <= set(e) for e in h)
    assert all(e["reference"] == "exact" for e in h) and data["result"]["stats"]["reference"]["kind"] == "exact"
    secs = [e["seconds"] for e in h]
    assert secs == sorted(secs) and secs[0] >= data["timings"]["export"]
    assert data["settings"]["reference"] is True
    bpy.ops.wm.open_mainfile(filepath=str(out))
    check_baked()


def test_cli_bake_with_the_hierarchy(cornell_blend, tmp_path):
    out, rep = tmp_path / "h.blend", tmp_path / "h.json"
    r = run_cli("bake", cornell_blend, "--out", out, "--report", rep, "--storage", "hierarchy", "--reference", *FAST)
    assert r.returncode == 0, r.stderr
    assert "solver: hierarchy (" in r.stdout and "cluster links" in r.stdout
    assert "(against the tight hierarchy)" in r.stdout
    data = json.loads(rep.read_text())
    assert data["settings"]["storage"] == "hierarchy"
    assert data["result"]["stats"]["storage"] == "hierarchy"
    links = data["result"]["stats"]["links"]
    assert links["cluster_links"] + links["element_links"] > 0 and links["bytes"] > 0
    ref = data["result"]["stats"]["reference"]
    assert ref["kind"] == "hierarchy" and ref["link_tolerance"] < 5e-4 and ref["converged"]
    assert data["history"] and all(e["reference"] == "hierarchy" and "perror" in e for e in data["history"])
    bpy.ops.wm.open_mainfile(filepath=str(out))
    check_baked()


def test_cli_bake_options(cornell_blend, tmp_path):
    out = tmp_path / "b.blend"
    r = run_cli("bake", cornell_blend, "--out", out, "--method", "shooting", "--max-steps", "50",
                "--attribute", "GI", "--max-element-size", "0.3")
    assert r.returncode == 0, r.stderr
    bpy.ops.wm.open_mainfile(filepath=str(out))
    check_baked("GI")


@pytest.mark.parametrize("args, needle", [
    (["--method", "nope"], "invalid choice"),
    (["--shots-per-session", "0"], "positive"),
    (["--tolerance", "-1"], ">= 0"),
    (["--bogus"], "unrecognized"),
])
def test_cli_bad_flags(cornell_blend, tmp_path, args, needle):
    out = tmp_path / "o.blend"
    r = run_cli("bake", cornell_blend, "--out", out, *args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert not os.listdir(tmp_path)


def _save(path):
    bpy.ops.wm.save_as_mainfile(filepath=str(path), check_existing=False)
    return path


@pytest.mark.parametrize("case", ["missing", "not_blend", "no_light", "nothing", "unwritable"])
def test_cli_errors_exit_2_without_output(tmp_path, case):
    src = tmp_path / "in.blend"
    outdir = tmp_path / "out"
    outdir.mkdir()
    out = outdir / "o.blend"
    if case == "not_blend":
        src.write_text("not a blend file\n")
    elif case == "no_light":
        bpy.ops.mesh.primitive_cube_add()
        _save(src)
    elif case == "nothing":
        bpy.ops.object.light_add(type="POINT")
        _save(src)
    elif case == "unwritable":
        build.new_cornell_scene(CELL)
        _save(src)
        out = tmp_path / "no" / "such" / "dir" / "o.blend"
    r = run_cli("bake", src, "--out", out, "--report", outdir / "r.json")
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("radiosity: error:"), r.stderr
    expected = {"missing": "no such file", "not_blend": "cannot read", "no_light": "no light",
                "nothing": "nothing to bake", "unwritable": "does not exist"}[case]
    assert expected in lines[0]
    assert not os.listdir(outdir)


def test_scene_settings_drive_operator(registered):
    build.new_cornell_scene(CELL)
    s = bpy.context.scene.radiosity
    s.tolerance, s.attribute, s.method = 1e-3, "FromPanel", "shooting"
    assert bpy.ops.radiosity.bake(**s.operator_kwargs()) == {"FINISHED"}
    check_baked("FromPanel")


def test_export_collection_instance_is_lit_but_not_written():
    coll = bpy.data.collections.new("Src")
    bpy.context.scene.collection.children.link(coll)
    mesh = bpy.data.meshes.new("Quad")
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], [], [(0, 1, 2, 3)])
    mesh.materials.append(build.principled_material("E", (0.5, 0.5, 0.5), (1, 1, 1), 1.0))
    coll.objects.link(bpy.data.objects.new("Quad", mesh))
    inst = bpy.data.objects.new("Inst", None)
    inst.instance_type = "COLLECTION"
    inst.instance_collection = coll
    inst.location = (0, 0, 2)
    inst.rotation_euler = (math.pi, 0, 0)          # facing down, towards the original
    bpy.context.scene.collection.objects.link(inst)
    bpy.context.view_layer.update()
    ex = export.export_scene()
    assert [m.is_instance for m in ex.objects] == [False, True]
    assert ex.objects[0].writable and not ex.objects[1].writable
    z = ex.arrays.vertices[ex.arrays.triangles[ex.objects[1].tri_start:]][..., 2]
    np.testing.assert_allclose(z, 2.0, atol=1e-6)
    n = _normals(ex.arrays)
    assert n[0, 2] > 0 and n[-1, 2] < 0
    out = pipeline.run_bake(BakeSettings(method="exact"))
    assert out.written == ["Quad"] and any("instance" in w for w in out.warnings)
    # Each quad emits 1 (black would store 1); reflectance 0.5 adds what the other sends.
    c = attribute(bpy.data.objects["Quad"])[:, :3]
    assert (c > 1.0).all() and (c < 2.0).all()


def test_smooth_stays_inside_flat_shaded_polygons():
    """A flat-shaded cube keeps each face's colour to itself; shade smooth blends the corners."""
    bpy.ops.mesh.primitive_cube_add(size=2.0)
    cube = bpy.context.object
    cube.data.materials.append(build.principled_material("Grey", (0.5, 0.5, 0.5)))
    cube.scale = (1.0, 1.0, 0.5)
    bpy.ops.object.light_add(type="POINT", location=(0, 0, 3))
    bpy.context.object.data.energy = 100.0
    bpy.context.view_layer.update()
    ex = export.export_scene()
    assert len(np.unique(ex.arrays.triangles)) == 24          # 6 faces x 4 own corners
    pipeline.run_bake(BakeSettings(method="exact"))
    c = attribute(cube)[:, :3]
    poly_loops = [list(p.loop_indices) for p in cube.data.polygons]
    for loops in poly_loops:                                # one element per face: uniform
        np.testing.assert_allclose(c[loops], np.broadcast_to(c[loops[0]], (4, 3)), rtol=1e-5)
    bottom = next(i for i, p in enumerate(cube.data.polygons) if p.normal.z < -0.5)
    np.testing.assert_allclose(c[poly_loops[bottom]], 0.0, atol=1e-7)   # unlit, even at shared corners

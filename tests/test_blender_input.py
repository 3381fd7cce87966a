"""Bad and odd Blender input, part 1: geometry and materials (bpy wheel).

Each test builds the odd case in a fresh file and checks the export reads it
as documented in operators/export.py and operators/materials.py, and, where it
matters, that a whole bake goes through with finite colours on every corner.
"""
import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402

from blender_helpers import attribute  # noqa: E402

from interleaved_radiosity.operators.bake import pipeline  # noqa: E402
from interleaved_radiosity.operators.bake.settings import BakeSettings  # noqa: E402

from interleaved_radiosity.operators.bridge import build, export, materials  # noqa: E402


@pytest.fixture(autouse=True)
def fresh_file():
    bpy.ops.wm.read_homefile(use_empty=True)
    yield
    bpy.ops.wm.read_homefile(use_empty=True)


def mesh_object(name, verts, faces, edges=(), material=None, location=(0, 0, 0)):
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([tuple(map(float, v)) for v in verts], list(edges), [tuple(f) for f in faces])
    mesh.update()
    if material is not None:
        mesh.materials.append(material)
    obj = bpy.data.objects.new(name, mesh)
    obj.location = location
    bpy.context.scene.collection.objects.link(obj)
    return obj


def point_light(location=(0, 0, 2), energy=100.0):
    data = bpy.data.lights.new("Lamp", "POINT")
    data.energy = energy
    data.shadow_soft_size = 0.0
    obj = bpy.data.objects.new("Lamp", data)
    obj.location = location
    bpy.context.scene.collection.objects.link(obj)
    return obj


def tri_areas(a, sel=slice(None)):
    p = a.vertices[a.triangles[sel]]
    return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)


def check_finite_attribute(obj):
    c = attribute(obj)
    assert len(c) == len(obj.data.loops) and np.isfinite(c).all() and (c[:, :3] >= 0).all()
    return c


# --------------------------------------------------------------------------- empty, hidden, unlit

def test_only_hidden_objects_is_a_clear_error():
    point_light()
    a = mesh_object("A", [(0, 0, 0), (1, 0, 0), (1, 1, 0)], [(0, 1, 2)])
    b = mesh_object("B", [(0, 0, 1), (1, 0, 1), (1, 1, 1)], [(0, 1, 2)])
    a.hide_render = True
    b.hide_viewport = True
    bpy.context.view_layer.update()
    with pytest.raises(export.ExportError, match=r"nothing to bake: all 2 mesh object\(s\) are hidden"):
        export.export_scene()


def test_empty_scene_and_lights_without_power():
    with pytest.raises(export.ExportError, match="nothing to bake"):
        pipeline.run_bake(BakeSettings())
    mesh_object("Floor", [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], [(0, 1, 2, 3)])
    point_light(energy=0.0)
    with pytest.raises(export.ExportError, match="no light"):
        pipeline.run_bake(BakeSettings())
    assert "Radiosity" not in bpy.data.objects["Floor"].data.color_attributes


# --------------------------------------------------------------------------- geometry

def test_degenerate_faces_are_skipped_and_counted():
    verts = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0),       # a good quad
             (2, 0, 0), (3, 0, 0), (4, 0, 0),                  # collinear triangle
             (5, 0, 0), (5, 0, 0), (6, 1, 0)]                  # two vertices at one place
    obj = mesh_object("Bad", verts, [(0, 1, 2, 3), (4, 5, 6), (7, 8, 9)])
    point_light((0.5, 0.5, 1.0))
    ex = export.export_scene()
    assert ex.degenerate == 2 and len(ex.arrays.triangles) == 2
    assert any("2 degenerate" in w for w in ex.warnings)
    out = pipeline.run_bake(BakeSettings(method="exact"))
    assert out.report["scene"]["degenerate_triangles"] == 2
    c = check_finite_attribute(obj)
    assert c[:4, :3].min() > 0          # the good quad is lit; the others store 0
    np.testing.assert_array_equal(c[4:, :3], 0.0)


def test_ngons_concave_nonmanifold_and_loose_parts_bake():
    # Concave L-shaped hexagon of area 3, three quads on one edge (non-manifold),
    # a loose edge and a loose vertex.
    L = [(0, 0, 0), (2, 0, 0), (2, 1, 0), (1, 1, 0), (1, 2, 0), (0, 2, 0)]
    fin = [(3, 0, 0), (3, 1, 0), (4, 0, 0), (4, 1, 0), (3, 0, 1), (3, 1, 1), (2.5, 0, -0.5), (2.5, 1, -0.5)]
    loose = [(6, 0, 0), (6, 1, 0), (7, 7, 7)]
    verts = L + fin + loose
    faces = [tuple(range(6)), (6, 8, 9, 7), (6, 7, 11, 10), (6, 12, 13, 7)]
    obj = mesh_object("Odd", verts, faces, edges=[(14, 15)])
    point_light((1.0, 1.0, 3.0))
    ex = export.export_scene()
    a = ex.arrays
    on_L = a.tri_face == 0
    assert math.isclose(tri_areas(a, on_L).sum(), 3.0, rel_tol=1e-6)
    assert ex.degenerate == 0 and a.n_faces == 4
    out = pipeline.run_bake(BakeSettings(method="exact"))
    assert out.written == ["Odd"]
    c = check_finite_attribute(obj)
    assert c[:6, :3].min() > 0                                 # every corner of the L is lit


def _cube(name, scale):
    bpy.ops.mesh.primitive_cube_add(size=2.0)
    cube = bpy.context.object
    cube.name = name
    cube.scale = scale
    bpy.context.view_layer.update()
    return cube


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.tuples(*[st.floats(0.05, 20.0).flatmap(lambda v: st.sampled_from([v, -v]))] * 3))
def test_any_scale_keeps_area_and_outward_normals(scale):
    """Negative and non-uniform scale: world-space areas and outward normals."""
    bpy.ops.wm.read_homefile(use_empty=True)
    _cube("Cube", scale)
    bpy.ops.object.light_add(type="POINT", location=(0, 0, 50))
    a = export.export_scene().arrays
    sx, sy, sz = (abs(v) for v in scale)
    expect = 2 * 4 * (sx * sy + sy * sz + sx * sz)
    assert math.isclose(tri_areas(a).sum(), expect, rel_tol=1e-5)
    p = a.vertices[a.triangles]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    assert (np.einsum("ij,ij->i", n, p.mean(axis=1)) > 0).all()   # centred at the origin


def test_mirrored_closed_box_furnace():
    """A mirrored (negative scale) inward-facing box still gives S / (1 - rho)."""
    from interleaved_radiosity.solver import scenes
    (box,) = build.add_scene_objects(scenes.closed_box(1.0, 2, reflectance=0.5, strength=1.0))
    box.scale = (-1.0, 2.0, 0.5)
    bpy.context.view_layer.update()
    pipeline.run_bake(BakeSettings(method="exact"))
    np.testing.assert_allclose(attribute(box)[:, :3], 2.0, rtol=5e-3)


# --------------------------------------------------------------------------- materials

def _plane_with(mat):
    return mesh_object("P", [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], [(0, 1, 2, 3)], material=mat)


def _read(mat):
    warnings = []
    rho, em = materials.read_material(mat, warnings.append)
    return rho, em, warnings


def _principled(name="M", base=(0.5, 0.5, 0.5)):
    return build.principled_material(name, base)


def _bsdf(mat):
    return next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")


def test_no_material_and_foreign_shader():
    rho, em, w = _read(None)
    np.testing.assert_allclose(rho, 0.8)
    assert not w and not em.any()
    mat = bpy.data.materials.new("Shiny")
    tree = mat.node_tree
    for n in list(tree.nodes):
        if n.type == "BSDF_PRINCIPLED":
            tree.nodes.remove(n)
    glossy = tree.nodes.new("ShaderNodeBsdfGlossy")
    out = next(n for n in tree.nodes if n.type == "OUTPUT_MATERIAL")
    tree.links.new(glossy.outputs[0], out.inputs["Surface"])
    mat.diffuse_color = (0.2, 0.3, 0.4, 1.0)
    rho, em, w = _read(mat)
    np.testing.assert_allclose(rho, [0.2, 0.3, 0.4], atol=1e-6)
    assert any("viewport color" in x for x in w)


def test_diffuse_and_emission_shaders():
    mat = bpy.data.materials.new("D")
    tree = mat.node_tree
    diff = tree.nodes.new("ShaderNodeBsdfDiffuse")
    diff.inputs["Color"].default_value = (0.1, 0.2, 0.3, 1)
    out = next(n for n in tree.nodes if n.type == "OUTPUT_MATERIAL")
    tree.links.new(diff.outputs[0], out.inputs["Surface"])
    rho, em, w = _read(mat)
    np.testing.assert_allclose(rho, [0.1, 0.2, 0.3], atol=1e-6)
    emit = tree.nodes.new("ShaderNodeEmission")
    emit.inputs["Strength"].default_value = 4.0
    tree.links.new(emit.outputs[0], out.inputs["Surface"])
    rho, em, w = _read(mat)
    assert not rho.any()
    np.testing.assert_allclose(em, 4.0)


def test_metallic_and_transmission_weights():
    mat = _principled(base=(0.8, 0.6, 0.4))
    _bsdf(mat).inputs["Metallic"].default_value = 0.25
    rho, _, w = _read(mat)
    np.testing.assert_allclose(rho, np.array([0.8, 0.6, 0.4]) * 0.75, atol=1e-6)
    assert any("Metallic" in x for x in w)
    mat = _principled(base=(0.8, 0.6, 0.4))
    _bsdf(mat).inputs["Transmission Weight"].default_value = 1.0
    rho, _, w = _read(mat)
    np.testing.assert_allclose(rho, 0.0, atol=1e-7)
    assert any("Transmission" in x and "blocks light" in x for x in w)


def _image_texture(mat, image):
    tex = mat.node_tree.nodes.new("ShaderNodeTexImage")
    tex.image = image
    mat.node_tree.links.new(tex.outputs["Color"], _bsdf(mat).inputs["Base Color"])
    return tex


def test_image_texture_gives_its_linear_average():
    px = np.array([[1.0, 0.0, 0.0, 1.0], [0.0, 1.0, 0.0, 1.0], [0.0, 0.0, 1.0, 1.0], [0.5, 0.5, 0.5, 1.0]],
                  np.float32)
    flt = bpy.data.images.new("Lin", 2, 2, float_buffer=True)
    flt.pixels.foreach_set(px.reshape(-1))
    mat = _principled("Tex")
    _image_texture(mat, flt)
    rho, _, w = _read(mat)
    np.testing.assert_allclose(rho, px[:, :3].mean(0), atol=1e-6)
    assert any("average color" in x for x in w)
    # A byte sRGB image: each pixel is decoded to linear before averaging.
    srgb = bpy.data.images.new("Srgb", 2, 2)
    srgb.colorspace_settings.name = "sRGB"
    srgb.pixels.foreach_set(px.reshape(-1))
    mat = _principled("Tex2")
    _image_texture(mat, srgb)
    rho, _, _ = _read(mat)
    stored = np.round(px[:, :3] * 255) / 255
    lin = np.where(stored <= 0.04045, stored / 12.92, ((stored + 0.055) / 1.055) ** 2.4)
    np.testing.assert_allclose(rho, lin.mean(0), atol=2e-3)


def test_missing_image_and_procedural_texture_fall_back_to_the_socket_value():
    img = bpy.data.images.new("Missing", 4, 4)
    img.source, img.filepath = "FILE", "/nonexistent/texture.png"       # the file has gone
    img.reload()
    mat = _principled("Missing", base=(0.3, 0.4, 0.5))
    _image_texture(mat, img)
    rho, _, w = _read(mat)
    np.testing.assert_allclose(rho, [0.3, 0.4, 0.5], atol=1e-6)
    assert any("no pixels" in x for x in w)
    mat = _principled("Noise", base=(0.3, 0.4, 0.5))
    noise = mat.node_tree.nodes.new("ShaderNodeTexNoise")
    mat.node_tree.links.new(noise.outputs["Color"], _bsdf(mat).inputs["Base Color"])
    rho, _, w = _read(mat)
    np.testing.assert_allclose(rho, [0.3, 0.4, 0.5], atol=1e-6)
    assert any("linked" in x for x in w)


def test_textured_plane_bakes_with_the_average_and_reports_it():
    img = bpy.data.images.new("Half", 2, 1, float_buffer=True)
    img.pixels.foreach_set(np.array([1, 1, 1, 1, 0, 0, 0, 1], np.float32))
    mat = _principled("Half")
    _image_texture(mat, img)
    plane = _plane_with(mat)
    point_light((0.5, 0.5, 1.0))
    out = pipeline.run_bake(BakeSettings(method="exact"))
    assert any("average color" in w for w in out.report["scene"]["warnings"])
    check_finite_attribute(plane)
    np.testing.assert_allclose(out.export.arrays.face_reflectance, 0.5, atol=1e-6)


CUBE_QUADS = [(0, 1, 2, 3), (4, 7, 6, 5), (0, 4, 5, 1), (1, 5, 6, 2), (2, 6, 7, 3), (3, 7, 4, 0)]


@settings(max_examples=40, deadline=None)
@given(st.lists(st.booleans(), min_size=6, max_size=6), st.permutations(range(16)))
def test_open_parts_found_by_boundary_edges(keep_first, perm):
    """Two cubes in one mesh; faces removed from the first make (only) it open."""
    from interleaved_radiosity.operators.bridge.topology import open_polygons
    first = [q for q, k in zip(CUBE_QUADS, keep_first) if k]
    second = [tuple(v + 8 for v in q) for q in CUBE_QUADS]
    polys = first + second
    relabel = np.array(perm)                      # vertex numbering must not matter
    loop_vert = relabel[np.concatenate(polys)]
    loop_start = np.arange(0, 4 * len(polys), 4)
    got = open_polygons(loop_start, loop_vert, 16)
    expect = [len(first) < 6] * len(first) + [False] * 6
    assert got.tolist() == expect


@pytest.mark.parametrize("bad, how", [(float("nan"), "rna"), (float("inf"), "rna"), (-float("inf"), "array"),
                                      (float("nan"), "array")])
def test_nonfinite_vertex_is_named_and_the_rest_bakes(bad, how):
    """A NaN or infinite coordinate (Blender clamps an infinity set through RNA to
    the float32 limit; foreach_set, as importers use, stores it as it is)."""
    verts = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (2, 0, 0), (2, 1, 0)]
    obj = mesh_object("Wild", verts, [(0, 1, 2, 3), (1, 4, 5, 2)])
    point_light((0.5, 0.5, 1.0))
    if how == "rna":
        obj.data.vertices[4].co = (bad, 0.0, 0.0)
    else:
        co = np.zeros(18, np.float32)
        obj.data.vertices.foreach_get("co", co)
        co[12] = bad
        obj.data.vertices.foreach_set("co", co)
    obj.data.update()
    ex = export.export_scene()
    assert ex.nonfinite == 1 and ex.degenerate == 0 and len(ex.arrays.triangles) == 3
    msgs = [w for w in ex.warnings if "Wild" in w]
    assert len(msgs) == 1 and "NaN or infinite" in msgs[0] and "zero area" not in msgs[0], ex.warnings
    assert np.isfinite(ex.arrays.vertices).all()
    out = pipeline.run_bake(BakeSettings(method="exact"))
    w = out.report["scene"]["warnings"]
    assert len(w) == len(set(w)) and sum("NaN or infinite" in x for x in w) == 1, w
    assert out.report["scene"]["nonfinite_triangles"] == 1
    c = check_finite_attribute(obj)
    assert c[:4, :3].min() > 0                      # the good quad is lit
    at_bad = np.array([lp.vertex_index == 4 for lp in obj.data.loops])
    np.testing.assert_array_equal(c[at_bad, :3], 0.0)   # the corner on the bad vertex stores 0
    assert c[~at_bad, :3].min() > 0                     # the second quad's good triangle is lit
    x = obj.data.vertices[4].co.x                   # the mesh itself is untouched
    assert (math.isnan(x) if math.isnan(bad) else abs(x) >= 3.4e38)


def test_degenerate_warning_once_in_the_report():
    verts = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (2, 0, 0), (3, 0, 0), (4, 0, 0)]
    mesh_object("Bad", verts, [(0, 1, 2, 3), (4, 5, 6)])
    point_light((0.5, 0.5, 1.0))
    out = pipeline.run_bake(BakeSettings(method="exact"))
    w = out.report["scene"]["warnings"]
    assert sum("degenerate" in x for x in w) == 1 and len(w) == len(set(w)), w
    assert out.warnings == w


def test_repeated_material_warnings_collapse_into_a_count():
    """One warning per texture-averaged material would flood the Info editor: the
    operators show the first and a count; the report keeps every one."""
    warnings = []
    for k in range(5):
        img = bpy.data.images.new(f"T{k}", 2, 1, float_buffer=True)
        img.pixels.foreach_set(np.array([k / 5, 1, 1, 1, 0, 0, 0, 1], np.float32))
        mat = _principled(f"Tex{k}")
        _image_texture(mat, img)
        warnings += _read(mat)[2]
    warnings.append("3 degenerate triangles skipped")
    lines = pipeline.collapse_warnings(warnings)
    assert len([w for w in warnings if "average color" in w]) == 5
    assert lines[0] == warnings[0] and "average color" in lines[0]
    assert lines[1] == "Radiosity: 4 more warning(s) like the one above"
    assert lines[2:] == ["3 degenerate triangles skipped"]
    assert pipeline.collapse_warnings(["a 'x'", "b"]) == ["a 'x'", "b"]


def test_winding_numbers_tell_inside_from_outside_and_the_normals_way():
    """The generalised winding number about a closed cube: +1 inside when its
    normals point out, -1 when they point in, 0 outside; lit_inside flags only
    the closed part that holds a point inside with its normals pointing out."""
    from interleaved_radiosity.operators.bridge.topology import lit_inside, polygon_parts, winding_numbers
    corners = np.array([(x, y, z) for z in (0, 1) for y in (0, 1) for x in (0, 1)], float)[[0, 1, 3, 2, 4, 5, 7, 6]]
    outward = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    tri = np.array([[corners[q[0]], corners[q[i]], corners[q[i + 1]]] for q in outward for i in (1, 2)])
    pts = np.array([(0.5, 0.5, 0.5), (0.2, 0.9, 0.1), (1.5, 0.5, 0.5), (0.5, -3.0, 0.2)])
    np.testing.assert_allclose(winding_numbers(pts, tri), [1, 1, 0, 0], atol=1e-9)
    np.testing.assert_allclose(winding_numbers(pts, tri[:, ::-1]), [-1, -1, 0, 0], atol=1e-9)
    # two cubes in one mesh (the second shifted by 3 in x, its normals pointing in): a lamp in each
    polys = outward + [tuple(v + 8 for v in q[::-1]) for q in outward]
    loop_vert = np.concatenate(polys)
    part, open_ = polygon_parts(np.arange(0, 4 * len(polys), 4), loop_vert, 16)
    assert len(np.unique(part)) == 2 and not open_.any()
    both = np.concatenate([corners, corners + (3, 0, 0)])
    t = np.array([[both[q[0]], both[q[i]], both[q[i + 1]]] for q in polys for i in (1, 2)])
    tri_poly = np.repeat(np.arange(len(polys)), 2)
    hit = lit_inside(part, ~open_, t, tri_poly, np.array([(0.5, 0.5, 0.5), (3.5, 0.5, 0.5)]))
    assert hit.tolist() == [True] * 6 + [False] * 6
    assert not lit_inside(part, ~open_, t, tri_poly, np.array([(1.5, 0.5, 0.5)])).any()


def _room_with_box(flip):
    """A 4 x 3 x 2.5 m room from Blender's cube (normals out unless `flip`), a box
    inside it and a point light; the walls in 4 x 4 quads."""
    room = _cube("Room", (2.0, 1.5, 1.25))
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    bpy.ops.mesh.subdivide(number_cuts=3)
    if flip:
        bpy.ops.mesh.flip_normals()
    bpy.ops.object.mode_set(mode="OBJECT")
    box = _cube("Box", (0.3, 0.3, 0.3))
    box.location = (0.5, 0.2, -0.5)
    point_light((-0.5, 0.0, 0.6), energy=300.0)
    bpy.context.view_layer.update()
    return room, box


def test_a_room_from_a_cube_with_its_normals_out_lights_what_is_inside_it():
    """A room made from Blender's cube whose normals were never flipped: one-sided,
    its walls faced the void and the light saw only their backs (no light reached
    any face: the bake was refused). Now the closed part that holds the light is
    two-sided, with a warning naming it: the box inside gets the walls' bounce as
    in the same room with its normals flipped, and the walls' written side, the
    one their normals face, is dark, as Cycles' bake writes it."""
    room, box = _room_with_box(flip=False)
    out = pipeline.run_bake(BakeSettings(method="exact"))
    warned = [w for w in out.report["scene"]["warnings"] if "'Room'" in w and "normals point out" in w]
    assert warned, out.report["scene"]["warnings"]
    turned = attribute(box)[:, :3].mean(0)
    assert attribute(room)[:, :3].max() < 1e-6
    bpy.ops.wm.read_homefile(use_empty=True)
    room, box = _room_with_box(flip=True)
    out = pipeline.run_bake(BakeSettings(method="exact"))
    assert not any("normals point out" in w for w in out.report["scene"]["warnings"])
    np.testing.assert_allclose(turned, attribute(box)[:, :3].mean(0), rtol=0.02)
    assert attribute(room)[:, :3].mean() > 0.01

"""Ship to real-time engines: export a baked scene with Blender's own glTF
exporter (io_scene_gltf2, in the bpy wheel) and read the file back with numpy:
every baked mesh carries COLOR_0 and its values match the export-ready
attribute within the quantisation of the chosen format."""
import json
import math
import struct

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import attribute  # noqa: E402

from interleaved_radiosity.operators.bake import live, pipeline  # noqa: E402
from interleaved_radiosity.operators.bridge import outputs  # noqa: E402
from interleaved_radiosity.operators.bake import state  # noqa: E402
from interleaved_radiosity.operators.bake.settings import BakeSettings  # noqa: E402

from interleaved_radiosity.operators.bridge import build  # noqa: E402

from interleaved_radiosity.operators.show import shipping  # noqa: E402

pytestmark = pytest.mark.slow

CELL = 0.3
# glTF stores COLOR_0 as float or normalised unsigned short/byte: half a step of
# 16 bits, plus float32 rounding.
GLTF_TOL = 0.5 / 65535 + 1e-6
COMPONENTS = {5126: (np.float32, None), 5123: (np.uint16, 65535.0), 5121: (np.uint8, 255.0)}
WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}


@pytest.fixture(scope="module")
def baked():
    build.new_cornell_scene(CELL)
    s = BakeSettings(tolerance=1e-4)
    out = pipeline.run_bake(s)
    live.adopt(bpy.context.scene, s, out)
    shipping.write_light_from_session(bpy.context.scene)
    yield out
    state.SESSIONS.clear()
    bpy.ops.wm.read_homefile(use_empty=True)


def read_gltf(path):
    """(json, [binary buffers]) of a .gltf (with its .bin) or a .glb."""
    raw = path.read_bytes()
    if raw[:4] == b"glTF":
        n = struct.unpack_from("<I", raw, 12)[0]
        doc = json.loads(raw[20:20 + n])
        off = 20 + n
        blen = struct.unpack_from("<I", raw, off)[0]
        return doc, [raw[off + 8:off + 8 + blen]]
    doc = json.loads(raw)
    return doc, [(path.parent / b["uri"]).read_bytes() for b in doc["buffers"]]


def accessor(doc, bufs, index):
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    dtype, scale = COMPONENTS[acc["componentType"]]
    width = WIDTH[acc["type"]]
    item = np.dtype(dtype).itemsize * width
    stride = view.get("byteStride", item)
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    buf = np.frombuffer(bufs[view["buffer"]], np.uint8)
    rows = np.stack([buf[start + i * stride:start + i * stride + item] for i in range(acc["count"])])
    vals = rows.view(dtype).reshape(acc["count"], width).astype(np.float64)
    if scale is not None:
        assert acc.get("normalized"), "integer colours must be normalised"
        vals /= scale
    return vals


def corner_colours(mesh, name):
    """(vertex positions (v,3), {vertex index: (k,3) colours of its corners})."""
    ob = next(o for o in bpy.data.objects if o.data == mesh)
    c = attribute(ob, name)[:, :3].astype(np.float64)
    vi = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", vi)
    co = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", co)
    out = {}
    for v, col in zip(vi, c):
        out.setdefault(int(v), []).append(col)
    return co.reshape(-1, 3).astype(np.float64), {k: np.array(v) for k, v in out.items()}


def check_roundtrip(path, name, expected_meshes):
    doc, bufs = read_gltf(path)
    by_name = {m["name"]: m for m in doc["meshes"]}
    assert sorted(by_name) == sorted(expected_meshes)
    for mname in expected_meshes:
        co, corners = corner_colours(bpy.data.meshes[mname], name)
        found = set()
        for prim in by_name[mname]["primitives"]:
            assert "COLOR_0" in prim["attributes"], f"{mname}: no COLOR_0"
            col = accessor(doc, bufs, prim["attributes"]["COLOR_0"])
            pos = accessor(doc, bufs, prim["attributes"]["POSITION"])
            assert np.all(col[:, 3] == 1.0)
            # glTF splits vertices by colour: match each to the Blender vertices at
            # its position (coincident vertices: any of them)
            d = np.linalg.norm(pos[:, None, :] - co[None, :, :], axis=2)
            assert d.min(1).max() < 1e-5
            for row, c in zip(d, col[:, :3]):
                cand = [(int(v), k) for v in np.flatnonzero(row < 1e-5) for k in range(len(corners.get(int(v), ())))]
                err = [np.abs(corners[v][k] - c).max() for v, k in cand]
                j = int(np.argmin(err))
                assert err[j] <= GLTF_TOL, f"{mname}: exported {c}, corners there {[corners[v][k] for v, k in cand]}"
                # coincident vertices with the same colour are one glTF vertex: all are found
                found.update(cv for cv, ev in zip(cand, err) if ev <= GLTF_TOL)
        # and every corner colour of the mesh made it into the file (equal colours
        # at one vertex are one glTF vertex)
        for v, cs in corners.items():
            for c in cs:
                assert any((v, j) in found and np.abs(cs[j] - c).max() <= GLTF_TOL
                           for j in range(len(cs))), f"{mname}: corner colour {c} at vertex {v} not exported"


@pytest.mark.parametrize("fmt,output,curve,stops,ext", [
    ("BYTE", "FULL", "NONE", 0.0, "gltf"),
    ("FLOAT", "LIGHT", "REINHARD", 1.5, "glb"),
    ("BYTE", "LIGHT", "FILMIC", -0.5, "glb"),
])
def test_gltf_roundtrip(baked, tmp_path, fmt, output, curve, stops, ext):
    scene = bpy.context.scene
    names = shipping.write_export_ready(scene, "Radiosity", output, fmt, stops, curve)
    assert sorted(names) == sorted(o.data.name for o in scene.objects if o.type == "MESH")
    target = outputs.export_name("Radiosity")
    src = outputs.source_name("Radiosity", output)
    for mname in names:
        mesh = bpy.data.meshes[mname]
        attr = mesh.color_attributes[target]
        assert attr.data_type == ("BYTE_COLOR" if fmt == "BYTE" else "FLOAT_COLOR")
        assert mesh.color_attributes.active_color.name == target
        ob = next(o for o in scene.objects if o.data == mesh)
        want = shipping.export_ready(attribute(ob, src)[:, :3], stops, curve)
        got = attribute(ob, target)[:, :3]
        # the attribute is the documented formula, quantised to the format (Blender decodes
        # bytes in float32: a few ulps, far below one 8-bit step)
        np.testing.assert_allclose(got, shipping.quantised(want, fmt), atol=5e-7)
        assert got.min() >= 0.0 and got.max() <= 1.0
    path = tmp_path / f"baked.{ext}"
    res = bpy.ops.export_scene.gltf(
        filepath=str(path), export_format="GLTF_SEPARATE" if ext == "gltf" else "GLB",
        export_vertex_color="ACTIVE", export_all_vertex_colors=False, export_yup=False,
        export_materials="NONE", export_normals=False)
    assert res == {"FINISHED"}
    check_roundtrip(path, target, names)


def test_light_only_is_incident_light(baked):
    """rho x (H / pi) + E / pi == B / pi per element, flat (the two outputs agree)."""
    res = baked.result
    el = res.elements
    B = res.radiosity / math.pi
    rebuilt = el.reflectance * res.incident / math.pi + el.emission / math.pi
    np.testing.assert_allclose(rebuilt, B, rtol=1e-6, atol=1e-9)
    # the light attribute is H / pi: on a light-grey wall it exceeds the full result
    floor = bpy.data.objects["Floor"]
    full, light = attribute(floor, "Radiosity")[:, :3], attribute(floor, "Radiosity Light")[:, :3]
    assert (light > full).all()


def test_tone_curves_and_srgb():
    x = np.array([0.0, 0.001, 0.18, 1.0, 4.0, 1e6])
    assert np.allclose(shipping.export_ready(x, 0, "NONE"), np.minimum(x, 1))
    assert np.allclose(shipping.export_ready(x, 1, "REINHARD"), 2 * x / (1 + 2 * x))
    f = shipping.export_ready(x, 0, "FILMIC")
    assert f[0] == 0 and np.all(np.diff(f) >= 0) and f[-1] == 1.0
    y = np.linspace(0, 1, 1001)
    assert np.allclose(shipping.srgb_decode(shipping.srgb_encode(y)), y, atol=1e-12)
    assert abs(shipping.srgb_encode(0.5) - 0.7353569) < 1e-6
    q = shipping.quantised(y, "BYTE")
    # half an 8-bit sRGB step in linear: largest at 1, d(decode)/ds = 2.4/1.055 there
    assert np.abs(q - y).max() <= 0.5 / 255 * 2.4 / 1.055 + 1e-9
    with pytest.raises(ValueError):
        shipping.export_ready(x, 0, "ACES2")

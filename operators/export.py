"""Evaluated Blender scene -> solver arrays (one way: nothing here changes the scene).

What is read
------------
* Every render-visible object of the view layer that evaluates to a mesh (meshes,
  curves, text, ...), with modifiers applied, including instances
  (``depsgraph.object_instances``: particles, collection instances, geometry
  nodes). Render-visible means ``hide_render`` is off on the object, on the
  instancer and on at least one of the collections holding it, and the object is
  in the evaluated view layer.
* Vertices in world space (``matrix_world``); a matrix with a negative
  determinant (mirroring) reverses the triangle winding so normals keep pointing
  to the side that Blender shades as the front.
* Per polygon, the material of its slot:

  - reflectance = Principled BSDF *Base Color* (or Diffuse BSDF *Color*),
    clamped to [0, 0.999];
  - emission = *Emission Color* x *Emission Strength* (an Emission shader counts
    as a black emitter); exitance = pi x strength x colour; emitting faces are
    two-sided, as Cycles' mesh emission is.

  Fallbacks, each with a warning: a colour input linked to an RGB node uses that
  node's colour; linked to anything else (textures, ...) it uses the socket's
  own unlinked value; a material whose surface is not one of the shaders above
  uses the material's viewport display colour; a polygon with no material uses
  grey 0.8 (Blender's default surface).
* Lights in Cycles' units: point and spot ``power`` P watts with colour c give
  ``power = P * c``; a sun's ``strength`` is the irradiance (W/m^2) times colour;
  an area light of power P emits ``P * c`` from its world-space polygon (square,
  rectangle; disk and ellipse as 16-gons) along its local -Z axis.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import bpy
import numpy as np

from ..solver.scene import AreaLight, PointLight, SceneArrays, SpotLight, SunLight

DEFAULT_REFLECTANCE = (0.8, 0.8, 0.8)
MAX_REFLECTANCE = 0.999
DISK_SIDES = 16

_MESHLIKE = {"MESH", "CURVE", "SURFACE", "FONT", "META", "CURVES"}


class ExportError(Exception):
    """The scene cannot be baked; the message says why, in one line."""


@dataclass
class ObjectMap:
    """Where one exported object's triangles went, so write-back can find corners."""
    name: str                  # the original object's name
    mesh_name: str             # the original object's mesh datablock name ('' if none)
    tri_start: int             # first row in SceneArrays.triangles
    tri_count: int
    face_start: int            # first face index (one face per polygon)
    face_count: int
    loops: np.ndarray          # (tri_count,3) loop index of each triangle corner
    n_loops: int               # loop count of the evaluated mesh
    material_names: list       # material per slot ('' for an empty slot)
    face_slot: np.ndarray      # (face_count,) material slot per polygon
    is_instance: bool = False
    writable: bool = True      # can the attribute go onto the original mesh?
    reason: str = ""           # why not, when not writable


@dataclass
class Export:
    arrays: SceneArrays
    objects: list = field(default_factory=list)     # ObjectMap per exported object
    warnings: list = field(default_factory=list)
    seconds: float = 0.0

    @property
    def stats(self) -> dict:
        return {
            "objects": len(self.objects),
            "triangles": int(len(self.arrays.triangles)),
            "faces": int(self.arrays.n_faces),
            "lights": len(self.arrays.lights),
        }


# --------------------------------------------------------------------------- materials

def _socket(node, *names):
    for n in names:
        s = node.inputs.get(n)
        if s is not None:
            return s
    return None


def _colour(socket, what, warn):
    """RGB of a colour socket; linked inputs fall back as documented above."""
    if socket is None:
        return None
    if socket.is_linked:
        link = socket.links[0]
        src = link.from_node
        if src.type == "RGB":
            return tuple(src.outputs[0].default_value[:3])
        warn(f"{what} is linked to a {src.bl_idname} node: using the socket's own value "
             f"{tuple(round(v, 3) for v in socket.default_value[:3])}")
    return tuple(socket.default_value[:3])


def _value(socket, what, warn):
    if socket is None:
        return 0.0
    if socket.is_linked:
        src = socket.links[0].from_node
        if src.type == "VALUE":
            return float(src.outputs[0].default_value)
        warn(f"{what} is linked to a {src.bl_idname} node: using the socket's own value "
             f"{socket.default_value:.3g}")
    return float(socket.default_value)


def _surface_shader(tree):
    outs = [n for n in tree.nodes if n.type == "OUTPUT_MATERIAL"]
    if not outs:
        return None
    active = [n for n in outs if n.is_active_output] or outs
    # Prefer the output that Cycles uses.
    for n in active + outs:
        if n.target in {"ALL", "CYCLES"}:
            out = n
            break
    else:
        out = active[0]
    surf = out.inputs.get("Surface")
    if surf is None or not surf.is_linked:
        return None
    node = surf.links[0].from_node
    while node.type == "REROUTE" and node.inputs[0].is_linked:
        node = node.inputs[0].links[0].from_node
    return node


def read_material(mat, warn):
    """(reflectance (3,), emission radiance (3,) = strength x colour) of a material."""
    if mat is None:
        return np.array(DEFAULT_REFLECTANCE), np.zeros(3)
    name = f"material {mat.name!r}"
    tree = mat.node_tree
    node = _surface_shader(tree) if tree is not None else None
    if node is None:
        warn(f"{name} has no surface shader: using its viewport colour")
        return np.array(mat.diffuse_color[:3], float), np.zeros(3)
    if node.type == "BSDF_PRINCIPLED":
        rho = _colour(_socket(node, "Base Color"), f"{name} Base Color", warn)
        ecol = _colour(_socket(node, "Emission Color", "Emission"), f"{name} Emission Color", warn)
        estr = _value(_socket(node, "Emission Strength"), f"{name} Emission Strength", warn)
        for extra in ("Metallic", "Transmission Weight", "Transmission"):
            s = _socket(node, extra)
            if s is not None and not s.is_linked and s.default_value > 0:
                warn(f"{name} has {extra} {s.default_value:.3g}: treated as diffuse")
                break
        return np.array(rho, float), np.asarray(ecol, float) * estr
    if node.type == "BSDF_DIFFUSE":
        rho = _colour(_socket(node, "Color"), f"{name} Color", warn)
        return np.array(rho, float), np.zeros(3)
    if node.type == "EMISSION":
        ecol = _colour(_socket(node, "Color"), f"{name} Emission Color", warn)
        estr = _value(_socket(node, "Strength"), f"{name} Emission Strength", warn)
        return np.zeros(3), np.asarray(ecol, float) * estr
    warn(f"{name}: cannot read a {node.bl_idname} surface; using its viewport colour")
    return np.array(mat.diffuse_color[:3], float), np.zeros(3)


# --------------------------------------------------------------------------- visibility

BAKE_OUTPUT_COLLECTION = "Radiosity Bake"   # writeback.BAKE_COLLECTION: our own output, never input


def _render_visible(obj) -> bool:
    obj = obj.original
    if obj.hide_render:
        return False
    cols = obj.users_collection
    if any(c.name == BAKE_OUTPUT_COLLECTION for c in cols):
        return False
    return not cols or any(not c.hide_render for c in cols)


# --------------------------------------------------------------------------- meshes

def _mesh_arrays(mesh):
    """Float32/int32 buffers of one mesh (loop triangles computed here)."""
    mesh.calc_loop_triangles()
    nv, nt, np_ = len(mesh.vertices), len(mesh.loop_triangles), len(mesh.polygons)
    co = np.empty(nv * 3, np.float32)
    mesh.vertices.foreach_get("co", co)
    tv = np.empty(nt * 3, np.int32)
    mesh.loop_triangles.foreach_get("vertices", tv)
    tl = np.empty(nt * 3, np.int32)
    mesh.loop_triangles.foreach_get("loops", tl)
    tp = np.empty(nt, np.int32)
    mesh.loop_triangles.foreach_get("polygon_index", tp)
    mi = np.empty(np_, np.int32)
    mesh.polygons.foreach_get("material_index", mi)
    ls = np.empty(np_, np.int32)
    mesh.polygons.foreach_get("loop_start", ls)
    sm = np.empty(np_, bool)
    mesh.polygons.foreach_get("use_smooth", sm)
    return co.reshape(nv, 3), tv.reshape(nt, 3), tl.reshape(nt, 3), tp, mi, ls, sm, len(mesh.loops)


def _split_flat(co, tv, tp, smooth_poly):
    """Give the triangles of flat-shaded polygons vertices of their own.

    The solver smooths over elements that share an input vertex; Blender's
    flat shading (the default, e.g. a cube) means the polygon's colour should
    not bleed over its edges, so only smooth-shaded polygons share vertices."""
    flat = ~smooth_poly[tp]
    if not flat.any():
        return co, tv
    key = np.stack([np.repeat(tp[flat], 3), tv[flat].reshape(-1)], 1)
    uniq, inv = np.unique(key, axis=0, return_inverse=True)
    tv = tv.copy()
    tv[flat] = len(co) + inv.reshape(-1, 3)
    return np.concatenate([co, co[uniq[:, 1]]]), tv


def _same_topology(orig_mesh, n_loops, loop_start) -> bool:
    if orig_mesh is None or len(orig_mesh.loops) != n_loops or len(orig_mesh.polygons) != len(loop_start):
        return False
    ls = np.empty(len(orig_mesh.polygons), np.int32)
    orig_mesh.polygons.foreach_get("loop_start", ls)
    return bool(np.array_equal(ls, loop_start))


# --------------------------------------------------------------------------- lights

def _light(obj, matrix, warn):
    data = obj.data
    m = np.array(matrix, float)
    pos = m[:3, 3]
    down = m[:3, :3] @ np.array([0.0, 0.0, -1.0])
    down /= np.linalg.norm(down) or 1.0
    colour = np.array(data.color[:3], float)
    kind = data.type
    if kind == "POINT":
        return PointLight(pos, data.energy * colour, float(data.shadow_soft_size))
    if kind == "SPOT":
        return SpotLight(pos, down, data.energy * colour, float(data.spot_size),
                         float(data.spot_blend), float(data.shadow_soft_size))
    if kind == "SUN":
        return SunLight(down, data.energy * colour)
    if kind == "AREA":
        sx = data.size
        sy = data.size_y if data.shape in {"RECTANGLE", "ELLIPSE"} else data.size
        if data.shape in {"DISK", "ELLIPSE"}:
            a = np.linspace(0, 2 * math.pi, DISK_SIDES, endpoint=False)
            local = np.stack([0.5 * sx * np.cos(a), 0.5 * sy * np.sin(a), np.zeros_like(a)], 1)
        else:
            local = np.array([[-sx, -sy, 0], [sx, -sy, 0], [sx, sy, 0], [-sx, sy, 0]], float) * 0.5
        poly = local @ m[:3, :3].T + pos
        n = np.cross(poly[1] - poly[0], poly[2] - poly[0])
        if np.dot(n, down) < 0:          # counter-clockwise seen from the lit side (-Z)
            poly = poly[::-1].copy()
        if getattr(data, "spread", math.pi) < math.pi - 1e-6:
            warn(f"area light {obj.name!r}: spread is ignored (treated as 180 degrees)")
        return AreaLight(poly, data.energy * colour)
    warn(f"light {obj.name!r}: unsupported type {kind}, skipped")
    return None


# --------------------------------------------------------------------------- export

def export_scene(depsgraph=None, *, require_light: bool = True) -> Export:
    """Read the evaluated scene into SceneArrays plus the write-back mapping."""
    t0 = time.perf_counter()
    if depsgraph is None:
        depsgraph = bpy.context.evaluated_depsgraph_get()
    warnings: list[str] = []
    seen = set()

    def warn(msg):
        if msg not in seen:
            seen.add(msg)
            warnings.append(msg)

    mat_cache: dict = {}

    def material(mat):
        key = None if mat is None else mat.original.name
        if key not in mat_cache:
            mat_cache[key] = read_material(None if mat is None else mat.original, warn)
        return mat_cache[key]

    verts, tris, tri_face, rho, emis = [], [], [], [], []
    maps: list[ObjectMap] = []
    lights = []
    voff = foff = toff = 0
    mesh_users: dict = {}

    for inst in depsgraph.object_instances:
        ob = inst.object
        if not _render_visible(ob) or (inst.is_instance and inst.parent and not _render_visible(inst.parent)):
            continue
        matrix = inst.matrix_world.copy()
        if ob.type == "LIGHT":
            light = _light(ob, matrix, warn)
            if light is not None:
                lights.append(light)
            continue
        if ob.type not in _MESHLIKE:
            continue
        try:
            mesh = ob.to_mesh()
        except RuntimeError:
            mesh = None
        if mesh is None:
            continue
        try:
            co, tv, tl, tp, mi, ls, smooth_poly, n_loops = _mesh_arrays(mesh)
        finally:
            ob.to_mesh_clear()
        if len(tv) == 0:
            continue
        m = np.array(matrix, float)
        wco = co.astype(np.float64) @ m[:3, :3].T + m[:3, 3]
        if np.linalg.det(m[:3, :3]) < 0:
            tv = tv[:, [0, 2, 1]]
            tl = tl[:, [0, 2, 1]]
        # Drop degenerate triangles (zero area): they carry no energy.
        p = wco[tv]
        area2 = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
        scale = max(float(np.ptp(wco, axis=0).max()), 1e-30)
        keep = area2 > 1e-12 * scale * scale
        if not keep.all():
            warn(f"object {ob.original.name!r}: {int((~keep).sum())} degenerate triangle(s) ignored")
            tv, tl, tp = tv[keep], tl[keep], tp[keep]
        if len(tv) == 0:
            continue
        wco, tv = _split_flat(wco, tv, tp, smooth_poly)

        slots = ob.material_slots
        mats = [s.material for s in slots]
        if not mats:
            mats = [None]
        table = [material(mt) for mt in mats]
        slot = np.clip(mi, 0, len(mats) - 1)
        f_rho = np.array([t[0] for t in table])[slot]
        f_em = np.array([t[1] for t in table])[slot]

        orig = ob.original
        orig_mesh = orig.data if orig.type == "MESH" else None
        writable, reason = True, ""
        if inst.is_instance:
            writable, reason = False, "it is an instance (write-back goes to real objects only)"
        elif orig_mesh is None:
            writable, reason = False, f"it is a {orig.type.lower()}, not a mesh"
        elif not _same_topology(orig_mesh, n_loops, ls):
            writable, reason = False, "its modifiers change the topology"
        if writable:
            prev = mesh_users.setdefault(orig_mesh.name, orig.name)
            if prev != orig.name:
                writable = False
                reason = f"it shares mesh {orig_mesh.name!r} with {prev!r}"

        verts.append(wco)
        tris.append(tv.astype(np.int64) + voff)
        tri_face.append(tp.astype(np.int64) + foff)
        rho.append(f_rho)
        emis.append(f_em)
        maps.append(ObjectMap(
            name=orig.name, mesh_name=orig_mesh.name if orig_mesh is not None else "",
            tri_start=toff, tri_count=len(tv), face_start=foff, face_count=len(mi),
            loops=tl.astype(np.int64), n_loops=n_loops,
            material_names=[mt.original.name if mt is not None else "" for mt in mats],
            face_slot=slot.astype(np.int64), is_instance=bool(inst.is_instance),
            writable=writable, reason=reason))
        voff += len(wco)
        foff += len(mi)
        toff += len(tv)

    if not maps:
        raise ExportError("nothing to bake: the scene has no render-visible mesh objects")

    face_rho = np.concatenate(rho)
    if face_rho.max() > MAX_REFLECTANCE or face_rho.min() < 0:
        warn(f"reflectance clamped to [0, {MAX_REFLECTANCE}]")
    face_rho = np.clip(face_rho, 0.0, MAX_REFLECTANCE)
    face_rad = np.maximum(np.concatenate(emis), 0.0)
    arrays = SceneArrays(
        vertices=np.concatenate(verts),
        triangles=np.concatenate(tris),
        tri_face=np.concatenate(tri_face),
        face_reflectance=face_rho,
        face_emission=math.pi * face_rad,
        face_two_sided=face_rad.max(axis=1) > 0,
        face_receiver=np.ones(len(face_rho), bool),
        lights=lights,
        warnings=list(warnings),
    )
    if require_light and not arrays.has_light():
        raise ExportError("no light: no emissive material and no light with power in the scene")
    return Export(arrays, maps, warnings, time.perf_counter() - t0)

"""Evaluated Blender scene -> solver arrays (one way: the scene comes out as it
went in; the only change, the origin attributes of origins.py, lasts while the
scene is read).

What is read
------------
* Every render-visible object of the view layer that evaluates to a mesh (meshes,
  curves, text, ...), with modifiers applied, including instances
  (``depsgraph.object_instances``: particles, collection instances, geometry
  nodes). Render-visible means ``hide_render`` is off on the object, on the
  instancer and on at least one of the collections holding it, and the object is
  in the evaluated view layer.
* Vertices in world space (``matrix_world``, any scale, negative and
  non-uniform included); a matrix with a negative determinant (mirroring)
  reverses the triangle winding so normals keep pointing to the side that
  Blender shades as the front.
* Triangles of zero area (collinear or repeated vertices) are dropped and
  counted (``Export.degenerate``); n-gons and concave polygons use Blender's own
  triangulation; loose edges and vertices have no polygons and are ignored.
* Materials: see operators/materials.py.
* Sides (``two_sided``): 'AUTO' makes the faces of open surfaces two-sided (a
  connected part of a mesh with a boundary edge, e.g. a single plane: both of
  its sides can be seen) and closed parts one-sided (their inside is never
  seen, back elements would only cost time), unless a lamp or an emitter lies
  inside a closed part whose normals point out (a room made from a cube and
  never flipped): Cycles lights that inside, so it is two-sided too, with a
  warning (topology.lit_inside); the object custom property
  ``radiosity_two_sided`` (bool) overrides AUTO per object. 'ALWAYS' / 'NEVER'
  force all faces. Emitting faces are always two-sided, as Cycles' mesh
  emission is.
* Receivers (``receivers``): 'ALL', or 'SELECTED': only selected objects (for an
  instance: its instancer) get elements; all other render-visible meshes are
  shadow casters only (``face_receiver`` False: they block light, reflect
  nothing, are not written). Emitting faces always get elements, since only
  elements can shoot.
* Lights in Cycles' units: point and spot ``power`` P watts with colour c give
  ``power = P * c``; a sun's ``strength`` is the irradiance (W/m^2) times colour;
  an area light of power P emits ``P * c`` from its world-space polygon (square,
  rectangle; disk and ellipse as 16-gons) along its local -Z axis.
* Objects whose modifiers change the topology (Subdivision Surface, Bevel,
  Solidify, Array, Mirror, Weld, ...) are written on their original mesh's
  corners, as Cycles does: ``ObjectMap.corners`` says which evaluated corner
  each original corner takes its value from (operators/bridge/origins.py; the
  origin attributes are on the original meshes only while the scene is read).
* Objects not written back (``ObjectMap.writable`` False, with the reason):
  instances, non-mesh objects, modifiers that keep no trace of the original
  faces (Remesh), and library-linked (read-only) meshes. They still take part
  in the light transport.
  Meshes shared by several objects are listed in ``Export.shared`` for the
  pipeline to refuse or make single-user.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import bpy
import numpy as np

from ...solver.scene import AreaLight, PointLight, SceneArrays, SpotLight, SunLight
from . import origins
from .materials import read_material
from .topology import lit_inside, mesh_arrays, polygon_parts, same_topology, split_flat

MAX_REFLECTANCE = 0.999
RECEIVER_ITEMS = [("ALL", "All", "Every render-visible mesh receives light"),
                  ("SELECTED", "Selected", "Only selected objects receive light; the rest still cast shadows")]
TWO_SIDED_ITEMS = [("AUTO", "Auto", "Open surfaces (with boundary edges) two-sided, closed meshes one-sided"),
                  ("ALWAYS", "Always", "Every face receives on both sides"),
                  ("NEVER", "Never", "Only the front side (emitters are always two-sided)")]
RECEIVERS = tuple(k for k, _, _ in RECEIVER_ITEMS)
TWO_SIDED = tuple(k for k, _, _ in TWO_SIDED_ITEMS)
DISK_SIDES = 16

_MESHLIKE = {"MESH", "CURVE", "SURFACE", "FONT", "META", "CURVES"}


_FLOAT32_MAX = float(np.finfo(np.float32).max)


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
    receiver: bool = True      # gets elements (receivers = SELECTED: only selected objects)
    corners: object = None     # origins.CornerMap when the modifiers change the topology


@dataclass
class Export:
    arrays: SceneArrays
    objects: list = field(default_factory=list)     # ObjectMap per exported object
    warnings: list = field(default_factory=list)
    seconds: float = 0.0
    degenerate: int = 0                              # zero-area triangles skipped here
    nonfinite: int = 0                               # triangles skipped for NaN/inf coordinates
    nearest_corners: dict = field(default_factory=dict)  # object -> corners without counterpart
    shared: dict = field(default_factory=dict)       # mesh -> objects sharing it (written ones)

    @property
    def stats(self) -> dict:
        a = self.arrays
        return {
            "objects": len(self.objects),
            "triangles": int(len(a.triangles)),
            "faces": int(a.n_faces),
            "two_sided_faces": int(np.count_nonzero(a.face_two_sided)),
            "receiver_faces": int(np.count_nonzero(a.face_receiver)),
            "lights": len(a.lights),
        }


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
        sx, sy = np.linalg.norm(m[:3, 0]), np.linalg.norm(m[:3, 1])
        if not math.isclose(sx, sy, rel_tol=1e-3):
            # Cycles scales the cone with the object (scaled_axis_u/v in its spot kernel).
            warn(f"spot light {obj.name!r}: non-uniform scale makes Cycles' cone elliptical; "
                 "treated as circular")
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

def _sides(ob, mode, n_poly, topo):
    """(P,) bool two-sided per polygon of one object, before the emitter rule,
    and for AUTO the polygons' parts and which are closed (polygon_parts), for
    the lit-inside rule (_lit_inside_out), else None."""
    if mode == "ALWAYS":
        return np.ones(n_poly, bool), None
    if mode == "NEVER":
        return np.zeros(n_poly, bool), None
    override = ob.original.get("radiosity_two_sided")
    if override is not None:
        return np.full(n_poly, bool(override)), None
    part, open_ = polygon_parts(topo["ls"], topo["loop_vert"], len(topo["co"]))
    return open_, (part, ~open_)


def _light_points(lights, verts, tris, tri_face, emitting, diagonal):
    """Points whose light reaches a surface: the lamps' positions (an area
    light's centre, just in front of it) and, just in front of them, up to 256
    emitting triangles' centroids (their backs light only the inside of their
    own object, an emissive ball's, which nobody sees)."""
    pts = [lt.position for lt in lights if hasattr(lt, "position")]
    for lt in lights:
        if hasattr(lt, "polygon"):
            c = lt.polygon.mean(0)
            n = np.cross(lt.polygon[1] - lt.polygon[0], lt.polygon[2] - lt.polygon[0])
            pts.append(c + 1e-4 * diagonal * n / (np.linalg.norm(n) or 1.0))
    out = [np.asarray(pts, float).reshape(-1, 3)]
    em = np.flatnonzero(emitting[tri_face])
    if len(em):
        em = em[np.linspace(0, len(em) - 1, min(len(em), 256)).astype(np.int64)]
        t = verts[tris[em]]
        n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
        c = t.mean(1)
        out.append(c + 1e-4 * diagonal * n)
    return np.concatenate(out)


def _lit_inside_out(auto_parts, sides, maps, arrays_parts, lights, warn):
    """AUTO's closed parts that hold a lamp or an emitter inside with their
    normals pointing out (topology.lit_inside) become two-sided, with a
    warning: Cycles shades both sides, and one-sided such a room gets no light."""
    verts, tris, tri_face, emitting = arrays_parts
    diagonal = float(np.linalg.norm(np.ptp(verts, axis=0)))
    points = None
    for i, parts in auto_parts:
        part, closed = parts
        if not closed.any():
            continue
        if points is None:
            points = _light_points(lights, verts, tris, tri_face, emitting, diagonal)
        om = maps[i]
        t0, t1 = om.tri_start, om.tri_start + om.tri_count
        hit = lit_inside(part, closed, verts[tris[t0:t1]], tri_face[t0:t1] - om.face_start, points)
        if hit.any():
            sides[i] = sides[i] | hit
            warn(f"object {om.name!r}: a closed part of it holds a light, but its normals point out, away "
                 "from the light (a room made from a cube?). Its inside is lit and lights what is in it, "
                 "but a bake (like Cycles' own) writes the side the normals face: dark. Flip its normals "
                 "(Edit Mode, Mesh > Normals > Flip) to bake the inside")


def _read_only(orig, orig_mesh):
    for idb in (orig, orig_mesh):
        lib = getattr(idb, "library", None)
        if lib is not None:
            return f"it is linked from library {lib.filepath!r} (read-only)"
        if idb is not None and not getattr(idb, "is_editable", True):
            return f"{idb.name!r} is not editable (linked data)"
    return ""


def export_scene(depsgraph=None, *, require_light: bool = True, receivers: str = "ALL",
                 two_sided: str = "AUTO") -> Export:
    """Read the evaluated scene into SceneArrays plus the write-back mapping."""
    if receivers not in RECEIVERS:
        raise ExportError(f"receivers must be one of {', '.join(RECEIVERS)}, got {receivers!r}")
    if two_sided not in TWO_SIDED:
        raise ExportError(f"two_sided must be one of {', '.join(TWO_SIDED)}, got {two_sided!r}")
    t0 = time.perf_counter()
    if depsgraph is None:
        depsgraph = bpy.context.evaluated_depsgraph_get()
    # The origin attributes ride through the modifier stacks only for this read.
    # (Only objects that can be written: visible and, for SELECTED, selected.)
    tagged = origins.tag_scene(o for o in depsgraph.view_layer.objects
                               if _render_visible(o) and (receivers == "ALL" or o.select_get()))
    try:
        if tagged:
            depsgraph.update()
        return _export(depsgraph, t0, require_light, receivers, two_sided)
    finally:
        for mesh in tagged:
            origins.untag(mesh)


def _export(depsgraph, t0, require_light, receivers, two_sided) -> Export:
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

    verts, tris, tri_face, rho, emis, sides, recv = [], [], [], [], [], [], []
    auto_parts = []          # (object's index, (part, closed) per polygon) for AUTO's lit-inside rule
    maps: list[ObjectMap] = []
    lights = []
    voff = foff = toff = 0
    degenerate = nonfinite = 0
    nearest: dict = {}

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
        orig = ob.original
        orig_mesh = orig.data if orig.type == "MESH" else None
        try:
            topo = mesh_arrays(mesh)
            same = orig_mesh is not None and same_topology(orig_mesh, topo["n_loops"], topo["ls"])
            tags = None if same or inst.is_instance or orig_mesh is None else origins.read_tags(mesh)
        finally:
            ob.to_mesh_clear()
        co, tv, tl, tp, mi, ls = (topo[k] for k in ("co", "tv", "tl", "tp", "mi", "ls"))
        if len(tv) == 0:
            continue
        m = np.array(matrix, float)
        wco = co.astype(np.float64) @ m[:3, :3].T + m[:3, 3]
        if np.linalg.det(m[:3, :3]) < 0:
            tv = tv[:, [0, 2, 1]]
            tl = tl[:, [0, 2, 1]]
        # Non-finite coordinates (NaN or infinity, in the mesh or from the
        # transform): the triangles that use them are skipped and named as such,
        # not as zero area; the vertices themselves are left as they are in the
        # mesh, and the solver's copy gets a finite stand-in nobody references.
        # Blender clamps an infinity typed into a coordinate to the float32
        # limit: that counts as infinite too.
        bad_v = ~(np.isfinite(wco).all(axis=1) & (np.abs(co) < _FLOAT32_MAX).all(axis=1))
        if bad_v.any():
            bad_t = bad_v[tv].any(axis=1)
            nonfinite += int(bad_t.sum())
            warn(f"object {ob.original.name!r}: {int(bad_v.sum())} vertex coordinate(s) NaN or infinite; "
                 f"{int(bad_t.sum())} triangle(s) using them skipped")
            tv, tl, tp = tv[~bad_t], tl[~bad_t], tp[~bad_t]
            wco = np.where(bad_v[:, None], wco[~bad_v][0] if (~bad_v).any() else 0.0, wco)
            if len(tv) == 0:
                continue
        # Drop degenerate triangles (zero area: collinear or repeated vertices):
        # they carry no energy and have no normal.
        p = wco[tv]
        area2 = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
        scale = max(float(np.ptp(wco, axis=0).max()), 1e-30)
        keep = area2 > 1e-12 * scale * scale
        if not keep.all():
            degenerate += int((~keep).sum())
            warn(f"object {ob.original.name!r}: {int((~keep).sum())} degenerate triangle(s) "
                 "(zero area) skipped")
            tv, tl, tp = tv[keep], tl[keep], tp[keep]
        if len(tv) == 0:
            continue
        wco, tv = split_flat(wco, tv, tp, topo["smooth"])

        mats = [s.material for s in ob.material_slots] or [None]
        table = [material(mt) for mt in mats]
        slot = np.clip(mi, 0, len(mats) - 1)
        f_rho = np.array([t[0] for t in table])[slot]
        f_em = np.array([t[1] for t in table])[slot]

        chooser = inst.parent.original if inst.is_instance and inst.parent else orig
        receiver = receivers == "ALL" or chooser.select_get()
        writable, reason, cmap = True, "", None
        if not receiver:
            writable, reason = False, "not a receiver (receivers = SELECTED)"
        elif inst.is_instance:
            writable, reason = False, "it is an instance (write-back goes to real objects only)"
        elif orig_mesh is None:
            writable, reason = False, f"it is a {orig.type.lower()}, not a mesh"
        elif _read_only(orig, orig_mesh):
            writable, reason = False, _read_only(orig, orig_mesh)
        elif not same:
            # Modifiers changed the topology: each original corner takes the value
            # of the evaluated corner that came from it (origins.py).
            if tags is not None:
                cmap = origins.corner_map(orig_mesh, tags[0], tags[1], ls, tl, topo["loop_vert"])
            if cmap is None:
                writable, reason = False, ("its modifiers keep no trace of the original faces "
                                           "(e.g. Remesh; use bake to new meshes)")
            elif cmap.nearest:
                nearest[orig.name] = cmap.nearest
                warn(f"object {orig.name!r}: {cmap.nearest} of {cmap.corners} corner(s) have no "
                     "counterpart after its modifiers (merged away, e.g. by Weld); they take the "
                     "nearest baked value of their face")

        verts.append(wco)
        tris.append(tv.astype(np.int64) + voff)
        tri_face.append(tp.astype(np.int64) + foff)
        rho.append(f_rho)
        emis.append(f_em)
        side, parts = _sides(ob, two_sided, len(mi), topo)
        sides.append(side)
        if parts is not None:
            auto_parts.append((len(maps), parts))
        recv.append(np.full(len(mi), receiver))
        maps.append(ObjectMap(
            name=orig.name, mesh_name=orig_mesh.name if orig_mesh is not None else "",
            tri_start=toff, tri_count=len(tv), face_start=foff, face_count=len(mi),
            loops=tl.astype(np.int64), n_loops=topo["n_loops"],
            material_names=[mt.original.name if mt is not None else "" for mt in mats],
            face_slot=slot.astype(np.int64), is_instance=bool(inst.is_instance),
            writable=writable, reason=reason, receiver=bool(receiver), corners=cmap))
        voff += len(wco)
        foff += len(mi)
        toff += len(tv)

    if not maps:
        hidden = sum(o.type in _MESHLIKE for o in depsgraph.scene.original.objects)
        if hidden:
            raise ExportError(f"nothing to bake: all {hidden} mesh object(s) are hidden "
                              "(disabled in renders or viewport, or only in hidden collections)")
        raise ExportError("nothing to bake: the scene has no render-visible mesh objects")
    if not any(om.receiver for om in maps):
        raise ExportError("nothing to bake: receivers = SELECTED but no render-visible mesh is selected")

    face_rho = np.concatenate(rho)
    if face_rho.max() > MAX_REFLECTANCE or face_rho.min() < 0:
        warn(f"reflectance clamped to [0, {MAX_REFLECTANCE}]")
    face_rho = np.clip(face_rho, 0.0, MAX_REFLECTANCE)
    face_rad = np.maximum(np.concatenate(emis), 0.0)
    emitting = face_rad.max(axis=1) > 0
    all_verts, all_tris, all_tf = np.concatenate(verts), np.concatenate(tris), np.concatenate(tri_face)
    if auto_parts:
        _lit_inside_out(auto_parts, sides, maps, (all_verts, all_tris, all_tf, emitting), lights, warn)
    arrays = SceneArrays(
        vertices=all_verts,
        triangles=all_tris,
        tri_face=all_tf,
        face_reflectance=face_rho,
        face_emission=math.pi * face_rad,
        face_two_sided=np.concatenate(sides) | emitting,
        # Only elements shoot: an emitter outside the receivers still gets elements.
        face_receiver=np.concatenate(recv) | emitting,
        lights=lights,
        warnings=list(warnings),
    )
    if require_light and not arrays.has_light():
        raise ExportError("no light: no emissive material and no light with power in the scene")
    return Export(arrays, maps, warnings, time.perf_counter() - t0, degenerate=degenerate, nonfinite=nonfinite,
                  shared=_shared_meshes(maps), nearest_corners=nearest)


def _shared_meshes(maps) -> dict:
    """{mesh name: [object names]} for meshes that get written and have several object users.

    Every user of a mesh shows the one attribute written to it, although each is
    lit differently: the pipeline refuses, or makes the written ones single-user."""
    written = {om.mesh_name for om in maps if om.writable}
    users: dict = {}
    for ob in bpy.data.objects:
        if ob.type == "MESH" and ob.data is not None and ob.data.name in written and ob.data.library is None:
            users.setdefault(ob.data.name, []).append(ob.name)
    return {k: sorted(v) for k, v in users.items() if len(v) > 1}

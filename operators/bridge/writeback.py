"""Element radiosity -> colour attributes.

Stored values are linear radiance in Cycles' units: exitance / pi, alpha 1. An
emitter with a black base colour therefore stores Emission Strength x Emission
Color, and a closed box of reflectance rho whose faces all emit S stores
S / (1 - rho).

Everything is computed first (`plan_*`), then written (`apply_*`). The writes
are a transaction: if anything fails or is interrupted part-way, what was
already changed is put back (attribute values, the active colour attribute,
meshes made single-user, the previous bake-to-new-meshes copies), so the scene
is either fully baked or as it was.

Two-sided faces have a front and a back element; the attribute stores the
front side (the side the polygon's normal points to), since a corner holds
one colour.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import bpy
import numpy as np

from ...solver.geometry.elements import corner_exitance
from .export import BAKE_OUTPUT_COLLECTION as BAKE_COLLECTION


class WritebackError(Exception):
    """The result cannot be written; one-line message."""


def _check_finite(values):
    if not np.all(np.isfinite(values)) or np.abs(values).max(initial=0) > np.finfo(np.float32).max:
        raise WritebackError("the solver returned non-finite or out-of-range radiosity; nothing written")


@dataclass
class Planned:
    object_name: str
    mesh_name: str
    colours: np.ndarray          # (n_loops*4,) float32 RGBA per corner


def plan_corner_colours(export, result, smooth: bool = True):
    """Per writable object, RGBA per loop of its original mesh (through
    ObjectMap.corners when its modifiers changed the topology).

    Returns (planned list, skipped list of 'object: reason' strings)."""
    ce = corner_exitance(result, smooth) / math.pi              # (T,3,3) radiance
    _check_finite(ce)
    planned, skipped = [], []
    for om in export.objects:
        if not om.receiver:          # receivers = SELECTED: not asked for, not a warning
            continue
        if not om.writable:
            skipped.append(f"{om.name}: {om.reason}")
            continue
        vals = ce[om.tri_start:om.tri_start + om.tri_count].reshape(-1, 3)
        loops = om.loops.reshape(-1)
        acc = np.zeros((om.n_loops, 3))
        cnt = np.zeros(om.n_loops)
        np.add.at(acc, loops, vals)
        np.add.at(cnt, loops, 1.0)
        rgba = np.ones((om.n_loops, 4), np.float32)
        rgba[:, :3] = acc / np.maximum(cnt, 1.0)[:, None]
        if om.corners is not None:
            # Modifiers changed the topology: the original corners take the values
            # of the evaluated corners they came from (origins.py), at the first
            # triangle holding that corner, as Cycles does (where a non-planar
            # evaluated face splits, its triangles' normals differ).
            _, first = np.unique(loops, return_index=True)
            at = np.full(om.n_loops, -1, np.int64)
            at[np.unique(loops)] = first
            src = at[om.corners.source]
            rgba = rgba[om.corners.source]
            rgba[src >= 0, :3] = vals[src[src >= 0]]
        planned.append(Planned(om.name, om.mesh_name, rgba.reshape(-1)))
    if not planned:
        raise WritebackError("nothing to write: " + ("; ".join(skipped) or "no objects")
                             + " (try bake to new meshes)")
    return planned, skipped


def _ensure_attribute(mesh, name):
    attr = mesh.color_attributes.get(name)
    if attr is not None and (attr.domain != "CORNER" or attr.data_type != "FLOAT_COLOR"):
        mesh.color_attributes.remove(attr)
        attr = None
    if attr is None:
        attr = mesh.color_attributes.new(name, "FLOAT_COLOR", "CORNER")
    return attr


def _snapshot(mesh, name):
    """What writing attribute `name` onto `mesh` changes, to put it back on failure."""
    attr = mesh.color_attributes.get(name)
    active = mesh.color_attributes.active_color
    old = None
    if attr is not None:
        buf = np.empty(len(attr.data) * 4, np.float32)
        attr.data.foreach_get("color", buf)
        old = (attr.domain, attr.data_type, buf)
    return mesh, old, active.name if active is not None else None


def _restore(mesh, name, old, active_name):
    attr = mesh.color_attributes.get(name)
    if attr is not None:
        mesh.color_attributes.remove(attr)
    if old is not None:
        domain, dtype, buf = old
        attr = mesh.color_attributes.new(name, dtype, domain)
        attr.data.foreach_set("color", buf)
    if active_name is not None and active_name in mesh.color_attributes:
        mesh.color_attributes.active_color = mesh.color_attributes[active_name]
    mesh.update()


def apply_corner_colours(planned, name="Radiosity", single_user=()):
    """Write the planned colours; all lookups are checked before the first write.

    `single_user`: names of objects that get their own copy of their mesh first
    (linked duplicates). Returns the names of the objects written."""
    targets = []
    for p in planned:
        obj = bpy.data.objects.get(p.object_name)
        mesh = obj.data if obj is not None and obj.type == "MESH" else None
        if mesh is None or mesh.name != p.mesh_name or len(mesh.loops) * 4 != len(p.colours):
            raise WritebackError(f"object {p.object_name!r} changed since the export; nothing written")
        targets.append((obj, p))
    copies, snaps = [], []
    try:
        for obj, p in targets:
            if obj.name in single_user:
                orig = obj.data
                obj.data = orig.copy()
                copies.append((obj, orig))
            mesh = obj.data
            snaps.append(_snapshot(mesh, name))
            attr = _ensure_attribute(mesh, name)
            attr.data.foreach_set("color", p.colours)
            mesh.color_attributes.active_color = attr
            mesh.update()
    except BaseException:
        # Put everything back (interrupts included), newest first.
        for mesh, old, active in reversed(snaps):
            _restore(mesh, name, old, active)
        for obj, orig in reversed(copies):
            copy = obj.data
            obj.data = orig
            if copy.users == 0:
                bpy.data.meshes.remove(copy)
        raise
    return [p.object_name for p in planned]


# --------------------------------------------------------------------------- new meshes

@dataclass
class PlannedCopy:
    source: str
    vertices: np.ndarray         # (v,3) welded positions
    triangles: np.ndarray        # (t,3)
    colours: np.ndarray          # (t*3*4,) float32 RGBA per corner
    material_index: np.ndarray   # (t,) slot of the source material
    materials: list              # material names per slot


def plan_new_meshes(export, result, smooth: bool = True):
    """Element-level copies: one new mesh per exported object, front elements only."""
    el = result.elements
    rad = result.display_radiosity() / math.pi
    _check_finite(rad)
    face_start = np.array([om.face_start for om in export.objects])
    tri_el = np.asarray(el.tri_element)
    tri_face = np.asarray(el.face)[tri_el]
    front = ~np.asarray(el.back)[tri_el]
    tri_obj = np.searchsorted(face_start, tri_face, side="right") - 1
    tv_all = np.asarray(el.tri_vertices)
    plans = []
    for k, om in enumerate(export.objects):
        if not om.receiver:
            continue
        sel = np.nonzero(front & (tri_obj == k))[0]
        if len(sel) == 0:
            continue
        tv = tv_all[sel].reshape(-1, 3)
        scale = max(float(np.ptp(tv, axis=0).max()), 1e-30)
        q = np.round(tv / (scale * 1e-7)).astype(np.int64)
        uniq, inv = np.unique(q, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        verts = np.zeros((len(uniq), 3))
        np.add.at(verts, inv, tv)
        verts /= np.bincount(inv, minlength=len(uniq))[:, None]
        tris = inv.reshape(-1, 3)
        e = tri_el[sel]
        corner = np.repeat(rad[e], 3, axis=0)                     # flat: (t*3,3)
        if smooth:
            # area-weighted at welded vertices, within one input face
            p = tv_all[sel]
            area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
            key = np.stack([np.repeat(tri_face[sel], 3), inv], 1)
            _, kinv = np.unique(key, axis=0, return_inverse=True)
            kinv = kinv.reshape(-1)
            w = np.repeat(area, 3)
            acc = np.zeros((kinv.max() + 1, 3))
            ws = np.zeros(kinv.max() + 1)
            np.add.at(acc, kinv, corner * w[:, None])
            np.add.at(ws, kinv, w)
            corner = acc[kinv] / np.maximum(ws[kinv], 1e-300)[:, None]
        slot = om.face_slot[tri_face[sel] - om.face_start]
        ok = (tris[:, 0] != tris[:, 1]) & (tris[:, 1] != tris[:, 2]) & (tris[:, 0] != tris[:, 2])
        tris, slot = tris[ok], slot[ok]
        corner = corner.reshape(-1, 3, 3)[ok].reshape(-1, 3)
        rgba = np.ones((len(corner), 4), np.float32)
        rgba[:, :3] = corner
        plans.append(PlannedCopy(om.name, verts, tris, rgba.reshape(-1), slot, om.material_names))
    if not plans:
        raise WritebackError("nothing to write: the solver produced no front elements")
    return plans


def _new_object(p, name):
    mesh = bpy.data.meshes.new(f"{p.source}.radiosity")
    try:
        nv, nt = len(p.vertices), len(p.triangles)
        mesh.vertices.add(nv)
        mesh.vertices.foreach_set("co", p.vertices.astype(np.float32).reshape(-1))
        mesh.loops.add(nt * 3)
        mesh.loops.foreach_set("vertex_index", p.triangles.astype(np.int32).reshape(-1))
        mesh.polygons.add(nt)
        mesh.polygons.foreach_set("loop_start", np.arange(0, nt * 3, 3, dtype=np.int32))
        mesh.polygons.foreach_set("material_index", p.material_index.astype(np.int32))
        mesh.update(calc_edges=True)
        for mname in p.materials:
            mesh.materials.append(bpy.data.materials.get(mname) if mname else None)
        attr = _ensure_attribute(mesh, name)
        attr.data.foreach_set("color", p.colours)
        mesh.color_attributes.active_color = attr
        return bpy.data.objects.new(f"{p.source}.radiosity", mesh)
    except BaseException:
        bpy.data.meshes.remove(mesh)
        raise


def apply_new_meshes(plans, name="Radiosity", collection_name=BAKE_COLLECTION):
    """Create the copies in a (replaced) collection linked to the active scene.

    The new objects are all built before the old copies are removed, so a
    failure leaves the previous bake in place."""
    scene = bpy.context.scene
    made = []
    try:
        for p in plans:
            made.append(_new_object(p, name))
    except BaseException:
        for obj in made:
            mesh = obj.data
            bpy.data.objects.remove(obj)
            bpy.data.meshes.remove(mesh)
        raise
    old = bpy.data.collections.get(collection_name)
    if old is not None:
        for ob in list(old.objects):
            mesh = ob.data
            bpy.data.objects.remove(ob)
            if mesh is not None and mesh.users == 0:
                bpy.data.meshes.remove(mesh)
        coll = old
    else:
        coll = bpy.data.collections.new(collection_name)
    if coll.name not in scene.collection.children:
        scene.collection.children.link(coll)
    for obj in made:
        coll.objects.link(obj)
    return [obj.name for obj in made]

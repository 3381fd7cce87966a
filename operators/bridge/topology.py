"""Mesh buffers and topology of one evaluated mesh (no Blender state is changed)."""
from __future__ import annotations

import numpy as np


def mesh_arrays(mesh):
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
    lv = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", lv)
    return dict(co=co.reshape(nv, 3), tv=tv.reshape(nt, 3), tl=tl.reshape(nt, 3), tp=tp, mi=mi,
                ls=ls, smooth=sm, n_loops=len(mesh.loops), loop_vert=lv)


def polygon_parts(loop_start, loop_vert, n_verts):
    """(part, open): per polygon, the label of the connected part of the mesh it
    lies in, and whether that part has a boundary edge (an edge used by exactly
    one polygon: a plane's rim). Parts connected through shared vertices count
    as one; loose edges and vertices belong to no polygon and are ignored."""
    P = len(loop_start)
    if P == 0:
        return np.zeros(0, np.int64), np.zeros(0, bool)
    n_loops = len(loop_vert)
    total = np.diff(np.append(loop_start, n_loops))
    nxt = np.arange(n_loops) + 1
    last = loop_start + total - 1
    nxt[last] = loop_start                       # each polygon's loop closes on itself
    a, b = loop_vert, loop_vert[nxt]
    key = np.minimum(a, b).astype(np.int64) * (n_verts + 1) + np.maximum(a, b)
    _, inv, count = np.unique(key, return_inverse=True, return_counts=True)
    boundary_loop = count[inv] == 1
    # Connected parts by vertex labels: min-label propagation with pointer jumping.
    label = np.arange(n_verts)
    while True:
        m = np.minimum(label[a], label[b])
        new = label.copy()
        np.minimum.at(new, a, m)
        np.minimum.at(new, b, m)
        new = new[new]
        if np.array_equal(new, label):
            break
        label = new
    part = label[a]                              # part of each loop
    open_part = np.zeros(n_verts, bool)
    open_part[part[boundary_loop]] = True
    poly_part = label[loop_vert[loop_start]]
    return poly_part.astype(np.int64), open_part[poly_part]


def open_polygons(loop_start, loop_vert, n_verts):
    """(P,) bool: the polygon lies in a connected part of the mesh that has a
    boundary edge (polygon_parts): both sides of such a surface can be seen."""
    return polygon_parts(loop_start, loop_vert, n_verts)[1]


def winding_numbers(points, tri):
    """(K,) generalised winding number of each point about triangles tri (T,3,3):
    the solid angle they subtend, signed by their winding, over 4 pi (Van
    Oosterom and Strackee's formula). About a closed surface it is +1 inside
    when its normals point out, -1 inside when they point in, 0 outside."""
    out = np.zeros(len(points))
    step = max(1024, (1 << 20) // max(len(points), 1))      # (K, step) temporaries: ~8 MB each
    for lo in range(0, len(tri), step):
        t = tri[lo:lo + step]
        a, b, c = (t[None, :, i] - points[:, None] for i in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
        det = np.einsum("kti,kti->kt", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("kti,kti->kt", a, b) * lc + np.einsum("kti,kti->kt", b, c) * la
               + np.einsum("kti,kti->kt", c, a) * lb)
        out += 2.0 * np.arctan2(det, den).sum(1)
    return out / (4.0 * np.pi)


def lit_inside(part, closed, tri_xyz, tri_poly, points):
    """(P,) bool: polygons of closed parts (closed[p]) that hold one of `points`
    (lights, emitters) inside while their normals point out, so that what the
    points light is their back: a room modelled from a cube whose normals were
    never flipped. Cycles shades both sides; baked one-sided, such a room
    would get no light at all."""
    hit = np.zeros(len(part), bool)
    if len(points) == 0 or not closed.any():
        return hit
    tpart = part[tri_poly]
    keep = np.flatnonzero(closed[tri_poly])
    order = keep[np.argsort(tpart[keep], kind="stable")]     # the closed parts' triangles, part by part
    labels, first = np.unique(tpart[order], return_index=True)
    lo = np.minimum.reduceat(tri_xyz[order].min(1), first)   # (parts, 3) boxes
    hi = np.maximum.reduceat(tri_xyz[order].max(1), first)
    ends = np.append(first[1:], len(order))
    # a point outside a part's box has no winding about it: only parts whose box holds
    # a point are summed (a mesh of thousands of small closed parts, books, costs one pass)
    holds = ((points[None] > lo[:, None]) & (points[None] < hi[:, None])).all(2)      # (parts, K)
    for g in np.flatnonzero(holds.any(1)):
        t = tri_xyz[order[first[g]:ends[g]]]
        if (winding_numbers(points[holds[g]], t) > 0.5).any():
            hit[part == labels[g]] = True
    return hit


def split_flat(co, tv, tp, smooth_poly):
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


def same_topology(orig_mesh, n_loops, loop_start) -> bool:
    if orig_mesh is None or len(orig_mesh.loops) != n_loops or len(orig_mesh.polygons) != len(loop_start):
        return False
    ls = np.empty(len(orig_mesh.polygons), np.int32)
    orig_mesh.polygons.foreach_get("loop_start", ls)
    return bool(np.array_equal(ls, loop_start))

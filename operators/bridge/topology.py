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


def open_polygons(loop_start, loop_vert, n_verts):
    """(P,) bool: the polygon lies in a connected part of the mesh that has a boundary edge.

    A boundary edge is used by exactly one polygon (a plane's rim): both sides
    of such a surface can be seen. Parts connected through shared vertices
    count as one; loose edges and vertices belong to no polygon and are ignored.
    """
    P = len(loop_start)
    if P == 0:
        return np.zeros(0, bool)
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
    return open_part[label[loop_vert[loop_start]]]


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

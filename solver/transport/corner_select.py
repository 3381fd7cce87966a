"""Which corners the Draft quality gathers at their own point (corners.py).

The final gather costs per corner and per near pair, but it changes the answer
mostly where a corner has other geometry close by: a concave edge, the foot of
a block, a wall's rim behind the wall it overlaps. Away from that, the light
over a corner is smooth at the scale of its elements, and the elements' values
averaged at the vertex (what a bake without the gather writes) are close to
the point's own. So Draft gathers only the corners within NEAR_SPAN element
diameters of a near partner outside their own plane, and those whose element's
value is far from the smoothed one (`uneven`: a cell under a block, which has no
near partner it faces, among lit ones); the others take the smoothed element
values. On the user box that is a minority of the corners for
most of the gather's gain (benchmarks/README.md, "A Draft quality").
"""
from __future__ import annotations

import numpy as np

NEAR_SPAN = 0.75        # corners within this many diameters (the larger of the two elements') of a near
                        # partner outside their plane are gathered
UNEVEN = 0.5            # ... and those whose element's value differs from the smoothed one by more than this
PLANE = 1e-3            # a partner whose centroid is within this of its diameter of the corner's plane is in it
WIDE = False           # the gathered corners also gather the sources around large elements (extra_pairs.wide_sources)
SLOPE_PASSES = 0        # ... and read their near cells linear (near_slope.py; corners.SLOPE_PASSES)
CHUNK = 1 << 16         # corner points a pass (bounds the pairs' temporaries)


def near_corners(el, p, e, start, members, span=NEAR_SPAN):
    """(P,) bool: the corner points p (P,3) of elements e (P,) with a near
    partner (CSR start, members: corners._neighbours) outside their element's
    plane whose centroid lies within `span` diameters of the point."""
    out = np.zeros(len(e), bool)
    for lo in range(0, len(e), CHUNK):
        ee = e[lo:lo + CHUNK]
        cnt = start[ee + 1] - start[ee]
        pi = np.repeat(np.arange(len(ee)), cnt)
        pj = members[np.repeat(start[ee], cnt) + np.arange(len(pi)) - np.repeat(np.cumsum(cnt) - cnt, cnt)]
        pj = pj.astype(np.int64)
        r = el.centroid[pj] - p[lo + pi]
        h = np.abs(np.einsum("ij,ij->i", r, el.normal[ee[pi]]))
        reach = span * np.maximum(el.diameter[pj], el.diameter[ee[pi]])
        hit = (h > PLANE * el.diameter[pj]) & (np.einsum("ij,ij->i", r, r) < reach * reach)
        out[lo + pi[hit]] = True
    return out


def uneven(Be, Bs, ratio=UNEVEN):
    """(P,) bool: corners whose element's value Be (P,C) differs from the smoothed
    value Bs (P,C) at their vertex by more than `ratio` of it (in some channel;
    values under 1e-3 of the largest count as that)."""
    floor = 1e-3 * max(float(Bs.max()) if Bs.size else 0.0, 1e-300)
    return (np.abs(Be - Bs) > ratio * np.maximum(Bs, floor)).any(1)


def smoothed(el, index, X):
    """(P,C) per corner point (`index` (T,3) of corners.corner_points): the
    area-weighted mean of X (n,C) over the elements holding a corner at its
    input vertex, as geometry.elements.corner_exitance smooths a bake without
    the gather (each triangle corner counted, so the two agree corner for corner)."""
    ce = el.corner_element
    has = ce >= 0
    vid = el.input_triangles[has]
    ee = ce[has]
    nv = int(el.input_triangles.max()) + 1 if el.input_triangles.size else 0
    w = el.area[ee]
    acc = np.zeros((nv, X.shape[1]))
    wsum = np.zeros(nv)
    np.add.at(acc, vid, X[ee] * w[:, None])
    np.add.at(wsum, vid, w)
    out = np.zeros((int(index.max()) + 1 if index.size else 0, X.shape[1]))
    out[index[has]] = acc[vid] / wsum[vid][:, None]
    return out

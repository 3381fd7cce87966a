"""Which element a corner takes its far field from (corners.py's final gather).

A corner's far term is its element's: what the element gathers beyond its near
field, measured by rays from the element's centroid. That holds while the
corner and the centroid see the same far field. Where geometry stands between
them it does not: a floor cell that a block covers for the most part has its
centroid under the block, every ray from there is blocked, and its far term is
0; its corner a few millimetres outside the block then got no far light at
all (issue 11's user box: the lit floor corners within 2 cm of the blocks 13%
too dark, single corners 3-6x; benchmarks/README.md, session 7).

So a corner that cannot see its own element's centroid (a ray in the face's
plane, eps above it) takes the far field of another element of the same plane
at the same vertex whose centroid it does see (the nearest); with none it keeps
its own. The corner's own openness test (the far probes) and its near field
are unchanged: the donor supplies the far light, the corner's rays decide how
much of it arrives.
"""
from __future__ import annotations

import numpy as np

PLANE_TOL = 1e-6        # same plane: normals within this of each other and offsets within this of the diagonal
CHUNK = 1 << 17         # corners whose centroid rays are built at once (their rays and float64 frames)


def far_donors(el, vis, p, e, index):
    """(P,) the element each corner (points p (P,3) of elements e (P,), `index`
    (T,3) of corner_points) takes its far field from: e where the corner sees
    its element's centroid."""
    donor = e.copy()
    if not len(e):
        return donor
    # in chunks: every corner at once put all their rays and frames on top of the
    # gather's arrays, the 200k floor's peak (benchmarks/README.md, session 12); each ray is its own
    blocked = []
    for lo in range(0, len(e), CHUNK):
        ec = e[lo:lo + CHUNK]
        n = el.normal[ec]
        blocked.append(lo + np.flatnonzero(vis.visible(p[lo:lo + CHUNK], n, el.centroid[ec], n) < 1))
    blocked = np.concatenate(blocked)
    if not len(blocked):
        return donor
    # each corner's vertex by position (faces exported flat carry their own copies
    # of a vertex), and the corners of the same vertex (CSR by vertex)
    has = index >= 0
    vid = np.empty(len(e), np.int64)
    vid[index[has]] = el.input_triangles[has]
    grid = np.round((el.input_vertices - el.input_vertices.min(0)) / (PLANE_TOL * el.diagonal)).astype(np.int64)
    m = grid.max(0) + 1
    vid = ((grid[:, 0] * m[1] + grid[:, 1]) * m[2] + grid[:, 2])[vid]     # < 2^63 for m < 2^21 a side
    order = np.argsort(vid, kind="stable")
    sv = vid[order]
    lo = np.searchsorted(sv, vid[blocked], "left")
    hi = np.searchsorted(sv, vid[blocked], "right")
    cnt = hi - lo
    c = np.repeat(blocked, cnt)                                          # the blocked corner
    k = order[np.repeat(lo, cnt) + np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)]
    ec, ek = e[c], e[k]
    same = (ek != ec) & (np.einsum("ij,ij->i", el.normal[ec], el.normal[ek]) > 1 - PLANE_TOL) \
        & (np.abs(np.einsum("ij,ij->i", el.normal[ec], el.centroid[ek] - el.centroid[ec])) <= PLANE_TOL * el.diagonal)
    c, ek = c[same], ek[same]
    if not len(c):
        return donor
    seen = vis.visible(p[c], el.normal[e[c]], el.centroid[ek], el.normal[ek]) > 0
    c, ek = c[seen], ek[seen]
    if not len(c):
        return donor
    # the nearest centroid of those it sees
    dist = np.linalg.norm(el.centroid[ek] - p[c], axis=1)
    pick = np.lexsort((dist, c))
    c, ek = c[pick], ek[pick]
    first = np.unique(c, return_index=True)[1]
    donor[c[first]] = ek[first]
    return donor


def buried_values(el, e, ef, Bp, H):
    """(n,) elements buried at their centroid: with corners that took a donor
    whose light (H (n,3), the solve's incident light) is more than their own,
    and (n,3) the mean of those corners' values Bp. What a neighbour sees of
    such an element is its open part, whose light its own B (from rays at its
    centroid: none under a block) does not hold (the user box: the blocks'
    bottom edges 9-14% too dark, the floor cells at their feet black in their
    near field)."""
    moved = (ef != e) & (H[ef].mean(1) > H[e].mean(1))
    buried = np.zeros(el.n, bool)
    buried[e[moved]] = True
    cnt = np.bincount(e[moved], minlength=el.n)
    vals = np.stack([np.bincount(e[moved], Bp[moved, k], minlength=el.n) for k in range(Bp.shape[1])], 1)
    return buried, vals / np.maximum(cnt, 1)[:, None]

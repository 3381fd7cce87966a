"""A linear reconstruction of the near cells' radiosity for the corners' gather.

The final gather (corners.py) takes a near element j at its mean B_j. Where the
radiosity changes steeply across j, the corner sees the wrong part of it: a
corner on a concave edge weights the strip of the adjacent cell along the edge
most (the kernel grows as 1/r^2 towards it), and under a lamp hung just below
the ceiling the walls' radiosity falls to the lamp's plane within the top row of
cells, so the ceiling's edge corners saw those cells' brighter mean.

So after a first gather, each non-emitting element gets the slope g_j of the
plane through its own corners' gathered values (least squares in its plane),
and a pair (p, j) takes j at B_j + g_j . (x_p - c_j), with x_p the centroid of
j as p sees it: the factor-weighted mean of the area centroids of j's
subtriangles (each triangle split in 4), clipped to p's hemisphere. Linear in
j with value B_j at the centroid keeps j's mean (the solve's); the value is
kept >= 0. The pairs' factors and visibility are the first gather's, so a
further pass costs only the sums (corners.SLOPE_PASSES). Slopes from the
neighbours' means instead (a plane through the coplanar neighbours'
centroids) did less on issue 11's user box (benchmarks/README.md, session 6):
the top row's fall to the lamp's plane lies within the cell. Compiled
(corner_kernels.seen_offsets) when numba is there, else numpy (same numbers).
"""
from __future__ import annotations

import numpy as np

from . import corner_kernels, kernels
from .analytic import clip_triangles, point_polygon_factor

CHUNK = 1 << 14        # pairs per batch


def slopes(el, p, e, Bp):
    """(n,3,3) in-plane gradient of each element's radiosity (axis 1: x, y, z;
    axis 2: channel): the least-squares plane through the values Bp (P,3) at its
    corners p (P,3) of elements e (P,); zero for elements with fewer than 3
    corners (the inner elements of a split face, emitters)."""
    d = p - el.centroid[e]
    X = np.concatenate([np.ones((len(e), 1)), d], 1)                        # (P,4): value, slope
    M = _sum_by(e, (X[:, :, None] * X[:, None, :]).reshape(len(e), -1), el.n).reshape(el.n, 4, 4)
    rhs = _sum_by(e, (X[:, :, None] * Bp[:, None, :]).reshape(len(e), -1), el.n).reshape(el.n, 4, Bp.shape[1])
    ok = np.flatnonzero((np.bincount(e, minlength=el.n) >= 3) & (el.emission.max(1) <= 0))
    g = np.zeros((el.n, 3, Bp.shape[1]))
    if not len(ok):
        return g
    # no slope along the normal, and a tiny ridge for corners on one line
    Mk = M[ok]
    tr = np.trace(Mk[:, 1:, 1:], axis1=1, axis2=2)[:, None, None]
    nrm = el.normal[ok]
    Mk[:, 1:, 1:] += tr * (nrm[:, :, None] * nrm[:, None, :] + 1e-6 * np.eye(3))
    g[ok] = np.linalg.solve(Mk, rhs[ok])[:, 1:, :]
    return g


def _sum_by(e, v, n):
    """(n,k) sums of the rows of v (P,k) per element e (P,): one bincount a
    column (np.add.at over (P,4,4) took 25 ms of the user box's 19k corners)."""
    return np.stack([np.bincount(e, v[:, k], minlength=n) for k in range(v.shape[1])], 1)


def _split4(tris):
    """(..., 2, 3, 3) triangles -> (..., 8, 3, 3): each cut in 4 at its edge midpoints."""
    a, b, c = tris[..., 0, :], tris[..., 1, :], tris[..., 2, :]
    ab, bc, ca = 0.5 * (a + b), 0.5 * (b + c), 0.5 * (c + a)
    sub = np.stack([np.stack(t, -2) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))], -3)
    return sub.reshape(tris.shape[:-3] + (8, 3, 3))


def _area_centroid(poly):
    """(...,3) area centroids of (...,4,3) planar polygons (fan from vertex 0; a
    clipped triangle repeats a vertex, which adds no area: the vertex mean would
    depend on which one is repeated, and that flips with rounding); the vertex
    mean where the area is 0."""
    r0, r1, r2, r3 = (poly[..., k, :] for k in range(4))
    a1 = np.linalg.norm(np.cross(r1 - r0, r2 - r0), axis=-1)[..., None]
    a2 = np.linalg.norm(np.cross(r2 - r0, r3 - r0), axis=-1)[..., None]
    tot = a1 + a2
    c = (a1 * (r0 + r1 + r2) + a2 * (r0 + r2 + r3)) / (3 * np.where(tot > 0, tot, 1))
    return np.where(tot > 0, c, poly.mean(-2))


def seen_centroids(el, p, n, j):
    """(P,3) the centroid of element j as point p (normal n) sees it: subtriangle
    centroids weighted by their clipped point factors (j's centroid if none)."""
    sub = _split4(el.tris[j])                                               # (P,8,3,3)
    rec = clip_triangles(p[:, None, :], n[:, None, :], sub)                 # (P,8,4,3)
    rw = np.repeat(el.tri_weight[j], 4, axis=1)                             # (P,8)
    f = point_polygon_factor(p[:, None, :], n[:, None, :], rec) * rw
    c = _area_centroid(rec)
    tot = f.sum(1)
    x = np.einsum("ps,psc->pc", f, c) / np.where(tot > 0, tot, 1)[:, None]
    return np.where((tot > 0)[:, None], x, el.centroid[j])


def seen_offsets(el, p, n, pi, pj, run=None, parts=1):
    """(L,3) x_p - c_j for the pairs (pi, pj), in batches (compiled:
    corner_kernels.seen_offsets, the same numbers, in `parts` ranges given to
    run(f, ranges), the visibility pool's map: the kernel releases the GIL)."""
    out = np.empty((len(pi), 3))
    if kernels.AVAILABLE:
        args = [np.ascontiguousarray(x, np.float64) for x in (p, n)]
        pi, pj = np.ascontiguousarray(pi, np.int64), np.ascontiguousarray(pj, np.int64)
        geo = [np.ascontiguousarray(x, np.float64) for x in (el.tris, el.tri_weight, el.centroid)]
        cuts = np.linspace(0, len(pi), max(1, parts) + 1).astype(np.int64)

        def one(r):
            sl = slice(r[0], r[1])
            corner_kernels.seen_offsets(*args, pi[sl], pj[sl], *geo, out[sl])
        (run or (lambda f, xs: [f(x) for x in xs]))(one, list(zip(cuts[:-1], cuts[1:])))
        return out
    for lo in range(0, len(pi), CHUNK):
        i, j = pi[lo:lo + CHUNK], pj[lo:lo + CHUNK]
        out[lo:lo + CHUNK] = seen_centroids(el, p[i], n[i], j) - el.centroid[j]
    return out


def correction(B, grad, npts, pi, pj, f, dx, B_near=None):
    """(npts,3) what the pairs' linear reconstruction adds to the points'
    irradiance: f (B_j + g_j . (x_p - c_j))^+ - f B_j, summed per point pi
    (dx = x_p - c_j from seen_offsets); with B_near, that in place of B_j in
    the first term (an element whose centroid is buried: far_donor.py)."""
    bj = (B if B_near is None else B_near)[pj] + np.einsum("pk,pkc->pc", dx, grad[pj])
    out = np.zeros((npts, B.shape[1]))
    np.add.at(out, pi, f[:, None] * (np.maximum(bj, 0.0) - B[pj]))
    return out

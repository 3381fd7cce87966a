"""Near-field form factors: pairs closer than a couple of element diameters.

G_ij for such pairs is computed by a rule that depends only on the pair,
never on which row asked for it: the element with the smaller area (ties:
smaller index) is the "source", integrated with a midpoint quadrature whose
order grows as the pair gets closer; the other is the "receiver", integrated
exactly with Lambert's contour formula (clipped to the source point's
hemisphere). Visibility is one ray per source quadrature point. These pairs
are few (under 1% of all pairs on a 5,000-element Cornell box; see
benchmarks/README.md) but carry a fifth of every row sum, so they get the
expensive treatment.
"""
from __future__ import annotations


import numpy as np

from ..geometry.visibility import quantise
from . import kernels
from .analytic import clip_triangles, point_polygon_factor, subtriangle_points

# Tiers by distance / (diameter_i + diameter_j): (upper bound, quadrature level).
# Level L puts L^2 points on each source triangle (and 4 L^2 for the
# extrapolation partner).
# Level 0 (available, not used by default) is the 4-point sigma rule on the
# source (c +- sqrt(2) s_k, degree 3) with the receiver exact: at 1-1.5
# diameters it is off by 6e-4 (G-weighted, bias +1.3e-4) where level 1 is
# off by 1.4e-4 (bias -1e-5); with it closed-box row sums went from
# 1 +- 5e-5 (mean 0.99999) to 1 +- 8e-5 (mean 1.00001) for 10% less time.
TIERS = ((0.3, 3), (1.0, 2), (1.5, 1))
NEAR_RATIO = TIERS[-1][0]
AREA_TIE = 1e-9   # relative: areas this close are equal (rounding, not geometry)
_CHUNK = 768  # pairs per batch: the level-6 partner makes (P, 72, 2, 4, 3) arrays
PARTNER_ALL = False   # True: the Richardson partner of every pair, blocked or not (the tests compare)


def source_is_a(area_a, area_b, a, b):
    """The pair's source: the smaller area, ties (equal up to AREA_TIE) the
    smaller index. Equal areas compared exactly gave whatever the rounding of
    the scaled coordinates gave: a floor cell and a wall cell of one grid
    swapped roles between a box at 1 m and at 10 m, and the quadrature (a few
    points on the source next to a block standing on it) changed by 100%."""
    tie = np.abs(area_a - area_b) <= AREA_TIE * np.maximum(area_a, area_b)
    return np.where(tie, a < b, area_a < area_b)


def facing(el, pts, plane_d, a, b):
    """Pairs (a, b) where each element has some vertex in front of the other."""
    eps = 1e-9 * el.diagonal
    db = np.einsum("pkc,pc->pk", pts[b], el.normal[a]) - plane_d[a][:, None]
    da = np.einsum("pkc,pc->pk", pts[a], el.normal[b]) - plane_d[b][:, None]
    return (db.max(1) > eps) & (da.max(1) > eps)


def outlines(el, which=None):
    """(n,4,3) each element as one polygon, and where that is valid (with
    `which`, an index array: those elements' only).

    A two-triangle element (a quad) becomes its 4-vertex outline: the
    contour formula then walks 4 edges instead of 2 x 4, halving the
    near-field work. One-triangle elements repeat a vertex (a zero edge adds
    nothing). Elements whose triangles share no edge keep the two-triangle path.
    """
    tris, weight = (el.tris, el.tri_weight) if which is None else (el.tris[which], el.tri_weight[which])
    t0, t1 = tris[:, 0], tris[:, 1]
    eq = np.all(t1[:, :, None, :] == t0[:, None, :, :], axis=-1)    # (n,3,3): t1[k] == t0[l]
    in0 = eq.any(2)                                                # t1 vertex k shared
    sh0 = eq.any(1)                                                # t0 vertex l shared
    two = weight[:, 1] > 0
    ok = ~two | ((in0.sum(1) == 2) & (sh0.sum(1) == 2))
    k = np.argmin(in0, axis=1)                                     # t1's own vertex
    l0 = np.argmin(sh0, axis=1)                                    # t0's own vertex
    r = np.arange(len(tris))
    x = t1[r, k]
    quad = np.stack([t0[r, l0], t0[r, (l0 + 1) % 3], x, t0[r, (l0 + 2) % 3]], axis=1)
    single = np.stack([t0[:, 0], t0[:, 1], t0[:, 2], t0[:, 2]], axis=1)
    return np.where(two[:, None, None], quad, single), ok


def near_G(el, vis, a, b, ratio, sigma, outline=None):
    """G for pairs (a, b) (already culled to facing pairs), float64."""
    g = np.zeros(len(a))
    a_src = source_is_a(el.area[a], el.area[b], a, b)
    src = np.where(a_src, a, b)
    dst = np.where(a_src, b, a)
    lo = 0.0
    for k, (hi, level) in enumerate(TIERS):
        # the last tier takes every pair it is handed: the float32 kernels decide
        # which pairs are near, and one at exactly NEAR_RATIO used to fall between
        # the two and get no form factor at all
        sel = np.flatnonzero((ratio >= lo) & ((ratio < hi) | (k == len(TIERS) - 1)))
        lo = hi
        for c in range(0, len(sel), _CHUNK):
            s = sel[c:c + _CHUNK]
            g[s] = _quadrature(el, vis, src[s], dst[s], level, sigma, outline)
    return g


def _unoccluded(el, src, dst, level, rec, sigma=None, rw=None):
    """Quadrature points, weights and point-to-receiver factors at `level`.

    `rec` (P,2,4,3) is the receiver already clipped to the source's plane:
    every source point lies in that plane, so one clip per pair serves all
    of its points (clipping per point was most of the near-field time).
    """
    P = len(src)
    if level == 0:
        sv = np.sqrt(2.0) * sigma[src]
        pts = el.centroid[src][:, None, :] + np.concatenate([sv, -sv], axis=1)   # (P,4,3)
        w = np.repeat(el.area[src][:, None] / 4, 4, axis=1)
    else:
        pts, w = subtriangle_points(el.tris[src], level)    # (P,2,s,3), (P,2,s)
        w = w * el.tri_weight[src][:, :, None]
        pts = pts.reshape(P, -1, 3)
        w = w.reshape(P, -1)
    nrm = np.broadcast_to(el.normal[src][:, None, :], pts.shape)
    if kernels.AVAILABLE:
        f = np.empty(pts.shape[:2])
        kernels.point_polygons_factor(np.ascontiguousarray(pts, np.float64), np.ascontiguousarray(el.normal[src]),
                                  np.ascontiguousarray(rec, np.float64), np.ascontiguousarray(rw, np.float64), f)
    else:
        f = point_polygon_factor(pts[:, :, None, :], nrm[:, :, None, :], rec[:, None])   # (P,S,K)
        f = (f * rw[:, None, :]).sum(-1)                                                 # (P,S)
    return pts, nrm, w, f


def _receivers(el, src, dst, outline):
    """Receiver polygons (P,K,4,3) and weights (P,K), clipped to the source plane.

    Every source point lies in that plane, so one clip per pair serves all
    of its points. A quad receiver wholly in front (the usual case) is one
    4-vertex polygon; otherwise its triangles are clipped one by one.
    """
    tri = el.tris[dst]
    if outline is not None:   # the caller checked: every receiver here is a quad wholly in front
        return outline[0][dst][:, None], np.ones((len(dst), 1))
    c = np.broadcast_to(el.centroid[src][:, None, :], (len(src), 2, 3))
    nc = np.broadcast_to(el.normal[src][:, None, :], (len(src), 2, 3))
    return clip_triangles(c, nc, tri), el.tri_weight[dst]


def _quadrature(el, vis, src, dst, level, sigma, outline=None):
    """G for pairs (src, dst): Richardson-extrapolated quadrature times visibility.

    The midpoint rule on the source converges as 1/L^2 (slowly next to a
    shared edge, where the integrand has a log singularity), so levels L
    and 2L are combined as (4 G_2L - G_L) / 3: on unit squares this gives
    the catalogue values to 1e-5 where L=8 alone is off by 4e-4, and closed
    rooms get row sums of 1 to that order. Visibility is the F-weighted
    fraction of free rays from the level-L points, applied to the
    extrapolated unoccluded value so it stays within [0, G].
    """
    if outline is not None:   # split into quads wholly in front and the rest
        poly, ok = outline
        d = np.einsum("pkc,pc->pk", el.tris[dst].reshape(len(dst), 6, 3) - el.centroid[src][:, None, :],
                      el.normal[src])
        whole = ok[dst] & (d.min(1) >= -1e-12 * el.diagonal)
        if whole.any() and not whole.all():
            out = np.empty(len(src))
            for m, o in ((whole, outline), (~whole, None)):
                i = np.flatnonzero(m)
                out[i] = _quadrature(el, vis, src[i], dst[i], level, sigma, o)
            return out
        if not whole.all():
            outline = None
    rec, rw = _receivers(el, src, dst, outline)
    if kernels.AVAILABLE and level > 0:
        return _quadrature_jit(el, vis, src, dst, level, rec, rw)
    pts, nrm, w, f = _unoccluded(el, src, dst, level, rec, sigma, rw)
    if level == 0:
        g = (f * w).sum(1)
    else:
        _, _, w2, f2 = _unoccluded(el, src, dst, 2 * level, rec, rw=rw)
        g = np.maximum((4 * (f2 * w2).sum(1) - (f * w).sum(1)) / 3, 0.0)
    # visibility: each source point to one receiver point (vis_targets)
    q = vis_targets(el, dst, pts, el.normal[src], level)
    live = (f > 0) & (w > 0)
    v = np.zeros_like(f)
    if live.any():
        v[live] = vis.visible(pts[live], nrm[live], q[live],
                              np.broadcast_to(el.normal[dst][:, None, :], q.shape)[live], threads=1)
    return _visible_share(g, f, w, v)


def vis_targets(el, dst, pts, n_src, level):
    """(P,S,3) each source point's ray target on its pair's receiver.

    The candidates are the receiver's level-max(level, VIS_LEVEL) midpoints
    (real triangles only); the s-th source point x takes the one where the
    cumulative point-to-point kernel max(cos_x, 0) max(cos_y, 0) / r^2 dA_y
    first passes the fraction (0.5 + s VIS_STEP) mod 1 of its sum
    (kernels.VIS_LEVEL): a point behind the source's plane, or one the
    receiver turns its back on, is never drawn, and the parts of a large
    receiver next to the source are drawn as often as they weigh. Where no
    candidate has weight, the receiver's points are cycled (s mod count).
    """
    P, S = pts.shape[:2]
    rp, ra = subtriangle_points(el.tris[dst], max(level, kernels.VIS_LEVEL))   # (P,2,r,3), (P,2,r)
    ra = (ra * el.tri_weight[dst][:, :, None]).reshape(P, -1)
    rp = rp.reshape(P, -1, 3)
    real = (el.tri_weight[dst][:, :, None] > 0) & np.ones(rp.shape[1] // 2, bool)
    order = np.argsort(~real.reshape(P, -1), axis=1, kind="stable")     # real triangles' points first
    rp, ra = np.take_along_axis(rp, order[..., None], 1), np.take_along_axis(ra, order, 1)
    d = rp[:, None, :, :] - pts[:, :, None, :]                          # (P,S,R,3)
    cs = np.einsum("psrc,pc->psr", d, n_src)
    cr = -np.einsum("psrc,pc->psr", d, el.normal[dst])
    r2 = np.einsum("psrc,psrc->psr", d, d)
    ok = (cs > 0) & (cr > 0) & (r2 > 0)
    kern = np.where(ok, cs * cr / np.where(ok, r2 * r2, 1.0), 0.0) * ra[:, None, :]
    cum = np.cumsum(kern, axis=2)
    tot = cum[:, :, -1]
    s = np.arange(S)
    x = ((0.5 + s * kernels.VIS_STEP) % 1.0)[None, :] * tot
    j = np.minimum((cum <= x[..., None]).sum(2), rp.shape[1] - 1)
    nreal = real.reshape(P, -1).sum(1)
    j = np.where(tot > 0, j, s[None, :] % nreal[:, None])
    return np.take_along_axis(rp, j[..., None], 1)


def _visible_share(g, f, w, v):
    """g times the F-weighted fraction of free rays (v) from the level-L points."""
    fw = f * w
    tot = fw.sum(1)
    return g * np.where(tot > 0, (fw * v).sum(1) / np.where(tot > 0, tot, 1), 0.0)


def _quadrature_jit(el, vis, src, dst, level, rec, rw):
    """`_quadrature` with the points, factors and rays from the compiled kernels (kernels.py)."""
    P, S = len(src), 2 * level * level
    ts = np.ascontiguousarray(el.tris[src])
    tws = np.ascontiguousarray(el.tri_weight[src], np.float64)
    ns = np.ascontiguousarray(quantise(el.normal[src]))
    rec = np.ascontiguousarray(rec, np.float64)
    rw = np.ascontiguousarray(rw, np.float64)
    f, w, v = np.empty((P, S)), np.empty((P, S)), np.empty((P, S))
    o, d = np.empty((P * S, 3), np.float32), np.empty((P * S, 3), np.float32)
    t, ray_of = np.empty(P * S, np.float32), np.empty(P * S, np.int64)
    # points, factors and rays in Embree's local frame (visibility.py: the rays'
    # float32 numbers do not depend on the scene's scale); f is dimensionless,
    # the weights w come back in local area units
    k = kernels.near_points(np.ascontiguousarray(vis.local(ts)), tws, ns, np.ascontiguousarray(vis.local(rec)), rw,
                            np.ascontiguousarray(vis.local(el.tris[dst])),
                            np.ascontiguousarray(el.tri_weight[dst], np.float64),
                            np.ascontiguousarray(quantise(el.normal[dst])),
                            level, float(vis.eps_local), f, w, v, o, d, t, ray_of)
    w *= vis.unit * vis.unit
    if k:
        v.reshape(-1)[ray_of[:k]] = vis.segments_run(o[:k], d[:k], t[:k])
    # the level-2L partner only where some ray is free: a pair whose every
    # weighted ray is blocked gets 0 from _visible_share whatever g is (most
    # near pairs the hierarchy hands over at 50k; the partner was 40% of the time)
    g2 = np.zeros(P)
    seen = np.arange(P) if PARTNER_ALL else np.flatnonzero((f * w * v).sum(1) != 0)
    if len(seen) == P:
        kernels.level_sum(ts, tws, ns, rec, rw, 2 * level, g2)
    elif len(seen):
        part = np.empty(len(seen))
        kernels.level_sum(ts[seen], tws[seen], ns[seen], rec[seen], rw[seen], 2 * level, part)
        g2[seen] = part
    g = np.maximum((4 * g2 - (f * w).sum(1)) / 3, 0.0)
    return _visible_share(g, f, w, v)

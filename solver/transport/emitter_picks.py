"""The many emitters' light at the corners: each corner's shadow rays to them.

Past POINT_EMITTERS emitter elements (corners.py) a corner takes the emitters
beyond KERNEL_RATIO of their diameters as one unoccluded kernel sum kB, times
the free share of EMITTER_SAMPLES rays to targets among them. The targets are
picked per corner, in proportion to what each emitter brings it: stratified
over the running sum of its kernels in a spatially grouped order (the
emitter tree's walk, emitter_sums.tree_picks; with numpy, flat_picks over the
tree's member order). The share is per channel, weighted by the picks'
colours, so a corner that sees every target gets kB itself.

One set of targets for every corner, spread over all the emitters, was what
this replaced: in a building with lamps in every room a room's lamps got one
target or none, and its corners took their share from other rooms' lamps
(benchmarks/README.md, "The written corners against Cycles", session 10).
"""
from __future__ import annotations

import numpy as np

from . import corner_kernels, emitter_sums
from .emitter_tree import emitter_tree


def tree_light(vis, p, n, emit, m, fields, ratio, tree, kB, frame, out, chunk):
    """out (P,3) = the far emitters' light at corners p (normals n) with the
    compiled kernels: kB (P,3) their kernel sums (emitter_sums.tree_kernels),
    `tree` emitter_sums.cached_tree's arrays, fields (centroid, normal, area,
    diameter, B) as float64, frame (centre, unit, eps) the ray frame. In parts
    of `chunk` corners, one part a ray thread: its picks, their rays through
    the far probes' compiled kernel (each pick stands in for an element), the
    share."""
    cen, nrm, area, diam, Bc = fields
    centre, unit, eps = frame

    def part(r):
        sl, c = slice(r[0], r[1]), r[1] - r[0]
        tpos, tnrm, tcol = (np.zeros((c, m, 3)) for _ in range(3))
        emitter_sums.tree_picks(p[sl], n[sl], emit, m, cen, nrm, area, diam, Bc, ratio, emitter_sums.THETA,
                                *tree, kB[sl].sum(1), tpos, tnrm, tcol)
        v = np.empty(c * m)
        ro, rd, rt, rs = (np.empty((c * m, 3), np.float32), np.empty((c * m, 3), np.float32),
                          np.empty(c * m, np.float32), np.empty(c * m, np.int64))
        k = corner_kernels.probe_rays(p[sl], n[sl], np.arange(c), np.arange(c * m).reshape(c, m), tcol.sum(-1),
                                      tpos.reshape(-1, 3), tnrm.reshape(-1, 3), centre, unit, eps, v, ro, rd, rt, rs)
        v[rs[:k][vis.segments_run(ro[:k], rd[:k], rt[:k])]] = 1.0
        out[sl] = kB[sl] * free_share(tcol, v.reshape(c, m))

    vis.map(part, [(lo, min(lo + chunk, len(p))) for lo in range(0, len(p), chunk)])


def picked_light(vis, p, n, kB, tpos, tnrm, tcol):
    """(P,3) the far emitters' light at the corners: their unoccluded kernel sum kB
    times, per channel, the free share of each corner's picks (tpos, tnrm, tcol
    (P,m,3): targets, their normals, colours; zeros where no pick), weighted by
    the picks' colours: all free gives kB itself."""
    P, m = tcol.shape[:2]
    live = tcol.sum(-1) > 0
    v = np.zeros((P, m))
    if live.any():
        rep = np.broadcast_to(np.arange(P)[:, None], (P, m))[live]
        v[live] = vis.visible(p[rep], n[rep], tpos[live], tnrm[live])
    return kB * free_share(tcol, v)


def free_share(tcol, v):
    """(P,3) per channel, the picks' free share v (P,m) weighted by their colours
    tcol (P,m,3); 0 where a corner has no pick."""
    den = tcol.sum(1)
    num = (tcol * v[..., None]).sum(1)
    return np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)


def member_order(el, emit):
    """Positions in `emit` in the emitter tree's member order: the order of
    tree_picks' walk with every node opened (flat_picks' order)."""
    return np.searchsorted(emit, emitter_tree(el, emit).members)


def flat_picks(emit, order, k, B, m):
    """The numpy path's picks (emitter_sums.tree_picks with every node opened): per
    corner (rows of the far kernels k (c, len(emit))), m emitters where the running
    sum of k B (channels summed, emitters in `order`, member_order's) passes
    (s + 1/2) / m of its total; their element ids and colours (c,m), (c,m,3)."""
    Bs = B[emit].sum(1)
    cum = np.cumsum(k[:, order] * Bs[order], axis=1)
    W = cum[:, -1]
    thr = (np.arange(m) + 0.5) / m * W[:, None]                          # (c,m)
    idx = np.stack([(cum < thr[:, s:s + 1]).sum(1) for s in range(m)], axis=1).clip(0, len(emit) - 1)
    j = emit[order[idx]]                                                  # (c,m) element ids
    col = B[j] / np.where(Bs[order[idx]] > 0, Bs[order[idx]], 1.0)[..., None]
    col = np.where((W > 0)[:, None, None], col, 0.0)
    return j, col

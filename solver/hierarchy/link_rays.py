"""The links' rays: visibility of a link by a few segments between members of
its two ends (links.py's refinement asks it for free fractions and shaft
tests; blockers.py bounds where these segments start and end).

Members are drawn by open area, stratified over each end and paired by a
random permutation; the random numbers are a hash of a running counter, so
the compiled path (link_kernels.link_rays) and the numpy one here cast the
same rays however the links are cut into batches.
"""
from __future__ import annotations

import numpy as np

from ..transport.kernels import AVAILABLE
from . import link_kernels as lk

RAY_BATCH = 1 << 16       # rays per batch on the visibility pool
SPLIT_RAYS = 1 << 12      # a sampler call with this many rays or more is cut into one part a thread at least


class Sampler:
    """Visibility of links by a few rays between their members
    (`sampler(ip, iq, n, closed)` -> free fraction per link, ray count per
    link, rays traced; links `closed` are blocked without tracing).

    Members are drawn by open area (a member covered by a block or a lamp
    carries nothing, and its blocked rays must not close the link),
    stratified over each end (Morton order: spread in space), the two ends'
    strata paired by a random permutation. The random numbers are a hash of
    a running counter (link_kernels.mix64), so the compiled and numpy paths
    cast the same rays, and however the links are cut into batches. Each of
    the pool's threads builds and traces its own batch."""

    def __init__(self, tree, ff, vis, seed):
        self.tree, self.vis = tree, vis
        self.cum = np.concatenate([[0.0], np.cumsum(ff._area_open[tree.order])])
        # in the tree's order: a member's position indexes its points directly
        # (no lookup through tree.order) and a node's members are one run of memory
        self.ends = np.ascontiguousarray(ray_ends(ff)[tree.order])
        self.counter = int(seed) << 48

    def __call__(self, ip, iq, n, closed=None, any_free=False):
        """`any_free`: only whether a link has a free ray matters (a shaft test),
        so its first ray is traced alone and the other n - 1 only if it was
        blocked; its free fraction is then > 0 exactly when the n rays' would be."""
        m = len(ip)
        base = self.counter
        self.counter += 3 * m * n                  # closed links too: the others keep their draws
        per = max(1, RAY_BATCH // n)
        if m * n >= SPLIT_RAYS:                    # one part a thread at least (else the main thread
            per = min(per, -(-m // self.vis.threads))   # traced a small call alone, the other core idle)
        parts = [(lo, min(lo + per, m)) for lo in range(0, m, per)]
        trace = None if closed is None else ~np.asarray(closed, bool)
        rounds = _rounds(n) if any_free else [(0, n)]

        def run(ab):
            """Free rays per link of the part (counted, not stored: the free
            fraction is that count over n, the mean of a row of n answers with
            the untraced ones blocked) and the rays traced."""
            a, b = ab
            got = np.zeros(b - a, np.int64)
            t = np.arange(b - a) if trace is None else np.flatnonzero(trace[a:b])
            cast = 0
            if len(t):
                ia, ib = (ip[a:b], iq[a:b]) if trace is None else (ip[a:b][t], iq[a:b][t])
                live = None                                   # None: every traced link of the part
                for j0, j1 in rounds:
                    if live is not None and not len(live):
                        break
                    pa, pb, rows = (ia, ib, t) if live is None else (ia[live], ib[live], t[live])
                    o, d = self.rays(pa, pb, n, base + 3 * a * n, rows=rows, j0=j0, j1=j1)
                    c = np.count_nonzero(self.vis.segments_free(o, d).reshape(len(rows), j1 - j0), axis=1)
                    got[rows] += c
                    cast += len(rows) * (j1 - j0)
                    live = np.flatnonzero(c == 0) if live is None else live[c == 0]
            return got, cast
        out = self.vis.map(run, parts)
        got = np.concatenate([g for g, _ in out]) if out else np.zeros(0, np.int64)
        return got / n, np.full(m, n), sum(c for _, c in out)

    def rays(self, ip, iq, n, base, rows=None, j0=0, j1=None):
        """float32 origins and vectors ((m (j1 - j0), 3)) of segments j0 <= j < j1
        of the n per link; link i draws from the counters of row `rows[i]`
        (default i) after `base`."""
        t = self.tree
        j1 = n if j1 is None else j1
        rows = np.arange(len(ip), dtype=np.int64) if rows is None else np.asarray(rows, np.int64)
        if AVAILABLE:
            o = np.empty((len(ip) * (j1 - j0), 3), np.float32)
            d = np.empty_like(o)
            lk.link_rays(ip, iq, rows, n, j0, j1, t.lo, t.hi, t.even, self.cum, self.ends,
                         np.uint64(base % 2**64), o, d)
            return o, d
        o, d = _rays_numpy(t, self.cum, self.ends, ip, iq, n, base, rows)
        if (j0, j1) == (0, n):
            return o, d
        pick = lambda x: np.ascontiguousarray(x.reshape(len(ip), n, 3)[:, j0:j1].reshape(-1, 3))
        return pick(o), pick(d)


def _rounds(n):
    """Ray ranges [j0, j1) of a shaft test's two rounds: its first ray, then the
    rest (finer rounds cost more in calls and draws than they saved: each draw
    sorts all n of a link's keys)."""
    return [(0, 1), (1, n)] if n > 1 else [(0, n)]


def _rays_numpy(tree, cum, ends, ip, iq, n, base, rows=None):
    """The numpy path of link_kernels.link_rays (the same rays)."""
    rows = np.arange(len(ip)) if rows is None else rows
    idx = np.uint64(base % 2**64) + np.uint64(3) * (
        np.asarray(rows, np.uint64)[:, None] * np.uint64(n) + np.arange(n, dtype=np.uint64)[None, :])
    with np.errstate(over="ignore"):
        u = [lk.mix64_numpy(idx + np.uint64(c)) for c in range(3)]
    perm = np.argsort(u[2], axis=1, kind="stable")
    up = _members(tree, cum, ip, (np.arange(n)[None, :] + u[0]) / n)
    uq = _members(tree, cum, iq, (perm + u[1]) / n)
    o = _points(ends, up)
    return o, _points(ends, uq) - o


def ray_ends(ff):
    """(n,5,3) float32: each element's ray origin and its four sigma points, in
    Embree's frame, eps off the surface (FormFactors' own); the sampler keeps
    them in the tree's order."""
    return np.ascontiguousarray(
        np.concatenate([ff._rp[:, None, :], ff._sig_pts.astype(np.float32)], axis=1), np.float32)


def ray_points(ff, ends):
    """`ends` (ray_ends) back in world coordinates, float64: where the links' rays
    start and end (blockers.py bounds them per node)."""
    return ends.astype(np.float64) * ff.vis.unit + ff.vis.centre


def _points(ends, members):
    """Ray end points on members (m, k) (positions in the tree's order, as `ends`
    is kept): each element's ray origin, then its
    four sigma points in turn, so an element drawn again and again (a single
    element's end of a link) is seen from across its area, as the matrix's
    emitter pairs are: a floor element half under a block sees a lamp from
    its open half only."""
    k = np.arange(members.shape[1])[None, :] % 5
    return ends.reshape(-1, 3)[(members * 5 + k).reshape(-1)]


def _members(tree, cum, nodes, strata):
    """Positions in the sorted order of members of `nodes` at area fractions
    `strata`. Nodes whose members all have the same open area (a gridded wall)
    take the fraction of their range directly; the others search the
    cumulative areas (the search was a fifth of the links' time at 50k)."""
    lo, hi = tree.lo[nodes][:, None], tree.hi[nodes][:, None]
    pos = lo + (strata * (hi - lo)).astype(np.int64)
    odd = ~tree.even[nodes]
    if odd.any():
        lo_o, hi_o = lo[odd], hi[odd]
        target = cum[lo_o] + strata[odd] * (cum[hi_o] - cum[lo_o])
        pos[odd] = np.searchsorted(cum, target, side="right") - 1
    return np.clip(pos, lo, hi - 1)

"""Compiled kernels of the links' refinement (links.py), used when numba
imports (transport.kernels.AVAILABLE); links.py keeps the numpy path.

Two passes took most of the refinement's time outside Embree, as numpy
temporaries over millions of candidate pairs: the classification of each
pair (cull, accept, test its shaft, hand to the element form factors, or
refine) and drawing the members and points of each visibility ray. Both are
here, one loop each, with the numpy path's float64 arithmetic; the rays'
random numbers come from a counter-based hash (`mix64`), the same in both
paths, so both cast the same rays (tests/test_solver_hierarchy_compiled.py).
Cached on disk like transport/kernels.py, each module name in its own cache
directory (kernels.py says why).
"""
from __future__ import annotations

import numpy as np

from ..transport.kernels import AVAILABLE, cache_by_module

# codes of classify(): what becomes of a candidate pair
DROP, SELF, CULL, ELEM, ACCEPT, SHAFT, SPLIT = range(7)
# why a pair is refined (SPLIT, SHAFT), first reason only
NEAR, FACING, ERROR = range(3)

# columns of node_fields(): what classify() reads of a node, in one row (one or
# two cache lines per node, where a dozen separate arrays took a line each:
# a quarter of the classification's time at 50k)
F_CENTRE, F_NORMAL, F_HALF, F_SLAB = 0, 3, 6, 9
F_CONE, F_RADIUS, F_AREA, F_BMAX, F_BMIN, F_RHO, F_LEAF, F_PLANAR, F_APART = range(11, 20)
F_COLUMNS = 20


def node_fields(tree, leaf, planar):
    """(N, F_COLUMNS) float64: the tree's fields classify() reads, a row a node
    (the flags as 0.0 / 1.0); the same float64 values as the tree's arrays."""
    F = np.empty((tree.n_nodes, F_COLUMNS))
    F[:, F_CENTRE:F_CENTRE + 3] = tree.centre
    F[:, F_NORMAL:F_NORMAL + 3] = tree.normal
    F[:, F_HALF:F_HALF + 3] = tree.half
    F[:, F_SLAB:F_SLAB + 2] = tree.slab
    for c, x in ((F_CONE, tree.cone), (F_RADIUS, tree.radius), (F_AREA, tree.area), (F_BMAX, tree.bmax),
                 (F_BMIN, tree.bmin), (F_RHO, tree.rho), (F_LEAF, leaf), (F_PLANAR, planar), (F_APART, tree.apart)):
        F[:, c] = x
    return F


_GOLDEN = 0x9E3779B97F4A7C15
_M1 = 0xBF58476D1CE4E5B9
_M2 = 0x94D049BB133111EB


def mix64_numpy(x):
    """splitmix64's finaliser on uint64 counters: uniform doubles in [0, 1)."""
    with np.errstate(over="ignore"):
        z = x + np.uint64(_GOLDEN)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(_M1)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(_M2)
        z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


if AVAILABLE:
    import numba
    from numba import njit

    _cache_dir_before = cache_by_module(__file__, __name__)

    _U_GOLDEN, _U_M1, _U_M2 = np.uint64(_GOLDEN), np.uint64(_M1), np.uint64(_M2)
    _S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)

    @njit(nogil=True, cache=True, inline="always")
    def _mix64(x):
        z = x + _U_GOLDEN
        z = (z ^ (z >> _S30)) * _U_M1
        z = (z ^ (z >> _S27)) * _U_M2
        z = z ^ (z >> _S31)
        return np.float64(z >> _S11) * (1.0 / 9007199254740992.0)

    @njit(nogil=True, cache=True, inline="always")
    def _clip1(x):
        return min(max(x, -1.0), 1.0)

    @njit(nogil=True, cache=True, inline="always")
    def _behind(p, q, F, eps):
        """links._behind_planar for one pair (p planar), on node_fields' rows."""
        m0, m1, m2 = F[p, F_NORMAL], F[p, F_NORMAL + 1], F[p, F_NORMAL + 2]
        c = F[q, F_CENTRE] * m0 + F[q, F_CENTRE + 1] * m1 + F[q, F_CENTRE + 2] * m2
        h = F[q, F_HALF] * abs(m0) + F[q, F_HALF + 1] * abs(m1) + F[q, F_HALF + 2] * abs(m2)
        hi_q = c + h
        if F[q, F_CONE] <= 1e-6:
            dot = m0 * F[q, F_NORMAL] + m1 * F[q, F_NORMAL + 1] + m2 * F[q, F_NORMAL + 2]
            if dot >= 1 - 1e-12:
                hi_q = F[q, F_SLAB + 1]
            elif dot <= -1 + 1e-12:
                hi_q = -F[q, F_SLAB]
        return hi_q <= F[p, F_SLAB + 1] + eps

    @njit(nogil=True, cache=True)
    def classify(P, Q, F, eps, theta, tol, code, reason, moves):
        """links._classify_numpy, one pair at a time: code, reason and moves per
        pair; F the nodes' fields as rows (node_fields)."""
        half_pi = np.pi / 2
        for i in range(len(P)):
            p, q = P[i], Q[i]
            reason[i] = ERROR
            moves[i] = 0.0
            leaf_p, leaf_q = F[p, F_LEAF] != 0, F[q, F_LEAF] != 0
            planar_p, planar_q = F[p, F_PLANAR] != 0, F[q, F_PLANAR] != 0
            if p == q:
                code[i] = DROP if (leaf_p or planar_p) else SELF
                continue
            # culled and element pairs leave as soon as that is known: their
            # oracle's m is read by nobody (a quarter of the pairs at 50k)
            if (planar_p and _behind(p, q, F, eps)) or (planar_q and _behind(q, p, F, eps)):
                code[i] = CULL
                continue
            d0 = F[q, F_CENTRE] - F[p, F_CENTRE]
            d1 = F[q, F_CENTRE + 1] - F[p, F_CENTRE + 1]
            d2 = F[q, F_CENTRE + 2] - F[p, F_CENTRE + 2]
            r = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            rs = max(r, 1e-300)
            ratio = (F[p, F_RADIUS] + F[q, F_RADIUS]) / rs
            far = ratio < 1
            # a pair too close for a link (ratio >= theta) that is neither culled nor
            # two leaves is refined, and nobody reads its m: it leaves before the
            # oracle, and before the cones' angles when no cone can cull it (not far)
            if not far and (leaf_p and leaf_q or ratio >= theta):
                if leaf_p and leaf_q:
                    code[i] = ELEM
                else:
                    code[i] = SPLIT
                    reason[i] = NEAR
                continue
            h0, h1, h2 = d0 / rs, d1 / rs, d2 / rs
            spread = np.arcsin(min(ratio, 1.0)) if ratio < 1 else half_pi
            ap = np.arccos(_clip1(F[p, F_NORMAL] * h0 + F[p, F_NORMAL + 1] * h1 + F[p, F_NORMAL + 2] * h2))
            aq = np.arccos(_clip1(-(F[q, F_NORMAL] * h0) - F[q, F_NORMAL + 1] * h1 - F[q, F_NORMAL + 2] * h2))
            cone_p, cone_q = F[p, F_CONE], F[q, F_CONE]
            if far and ((ap - cone_p - spread > half_pi) or (aq - cone_q - spread > half_pi)):
                code[i] = CULL
                continue
            if leaf_p and leaf_q:
                code[i] = ELEM
                continue
            if ratio >= theta:
                code[i] = SPLIT
                reason[i] = NEAR
                continue
            mp = half_pi - ap - cone_p - spread
            mq = half_pi - aq - cone_q - spread
            graze = np.sin(max(-mp, 0.0)) + np.sin(max(-mq, 0.0))
            front = far and (ap + cone_p < half_pi) and (aq + cone_q < half_pi) and (graze < 0.5)
            # the BF oracle (links._link_error)
            cp = np.cos(min(max(ap - cone_p - spread, 0.0), half_pi))
            cq = np.cos(min(max(aq - cone_q - spread, 0.0), half_pi))
            k = cp * cq / (np.pi * max(r * r, 1e-300))
            to_q = F[q, F_RHO] * F[p, F_BMAX] * F[p, F_AREA] * k / max(F[q, F_BMIN], 1e-300)
            to_p = F[p, F_RHO] * F[q, F_BMAX] * F[q, F_AREA] * k / max(F[p, F_BMIN], 1e-300)
            mv = min(max(to_q, to_p), 1e30)
            moves[i] = mv
            resolved = (leaf_p or F[p, F_APART] == 0) and (leaf_q or F[q, F_APART] == 0)
            rr = min(ratio, 1.0)
            if front and ratio < theta and mv * (rr * rr + graze) < tol:
                code[i] = ACCEPT
            else:
                code[i] = SHAFT if (resolved and ratio < theta) else SPLIT
                reason[i] = NEAR if ratio >= theta else (FACING if not front else ERROR)

    @njit(nogil=True, cache=True, inline="always")
    def _member(k, s, lo, hi, even, cum):
        """link_rays._members for one node k and area fraction s."""
        a, b = lo[k], hi[k]
        if even[k]:
            pos = a + np.int64(s * (b - a))
        else:
            # searchsorted(cum, target, 'right') within [a, b]: cum is sorted and
            # cum[a] <= target, so no index below a can hold a larger value, and
            # any answer past b comes out as b - 1 after the clip either way;
            # a node's few entries stay in cache where the whole array's did not
            target = cum[a] + s * (cum[b] - cum[a])
            i, j = a, b + 1
            while i < j:
                m = (i + j) >> 1
                if cum[m] <= target:
                    i = m + 1
                else:
                    j = m
            pos = i - 1
        return min(max(pos, a), b - 1)

    @njit(nogil=True, cache=True)
    def link_rays(ip, iq, rows, n, j0, j1, lo, hi, even, cum, ends, base, o, d):
        """link_rays._rays_numpy: segments j0 <= j < j1 of the n per link (ip, iq),
        float32 origins o and vectors d ((m (j1 - j0), 3)), from the counters
        base + 3 (rows[i] n + j) + c (the permutation pairing the strata needs
        all n keys, the members only the rays made); `ends` in the tree's order."""
        w = j1 - j0
        perm = np.empty(n, np.int64)
        key = np.empty(n)
        for i in range(len(ip)):
            row = np.uint64(rows[i] * n)
            if j0 == 0 and j1 == 1:
                # only perm[0] (a shaft test's first ray): the first smallest key,
                # which is where a stable argsort puts it, in one pass
                best = 0
                low = _mix64(base + np.uint64(3) * row + np.uint64(2))
                for j in range(1, n):
                    kj = _mix64(base + np.uint64(3) * (row + np.uint64(j)) + np.uint64(2))
                    if kj < low:
                        low, best = kj, j
                perm[0] = best
            else:
                for j in range(n):                   # a random permutation: argsort of n keys (stable)
                    key[j] = _mix64(base + np.uint64(3) * (row + np.uint64(j)) + np.uint64(2))
                    t = j
                    while t > 0 and key[perm[t - 1]] > key[j]:
                        perm[t] = perm[t - 1]
                        t -= 1
                    perm[t] = j
            for j in range(j0, j1):
                c = base + np.uint64(3) * (row + np.uint64(j))
                sp = (j + _mix64(c)) / n
                sq = (perm[j] + _mix64(c + np.uint64(1))) / n
                ep = _member(ip[i], sp, lo, hi, even, cum)
                eq = _member(iq[i], sq, lo, hi, even, cum)
                col = j % 5
                r = i * w + (j - j0)
                for x in range(3):
                    a = ends[ep, col, x]
                    o[r, x] = a
                    d[r, x] = ends[eq, col, x] - a

    @njit(nogil=True, cache=True, inline="always")
    def _push(kv, ki, cnt, v, j):
        """Keep the k largest (v, j) in kv, ki (ties: the lower j); returns the new count."""
        k = len(kv)
        if cnt < k:
            kv[cnt], ki[cnt] = v, j
            return cnt + 1
        lo = 0
        for t in range(1, k):
            if kv[t] < kv[lo] or (kv[t] == kv[lo] and ki[t] > ki[lo]):
                lo = t
        if v > kv[lo] or (v == kv[lo] and j < ki[lo]):
            kv[lo], ki[lo] = v, j
        return cnt

    @njit(nogil=True, cache=True, inline="always")
    def _cluster_source(kv, ki, cnt, e, qn, c, cen, nrm, area, an, centre, rep, skip):
        j = rep[qn]
        if skip[j]:
            return cnt
        d0, d1, d2 = centre[qn, 0] - cen[e, 0], centre[qn, 1] - cen[e, 1], centre[qn, 2] - cen[e, 2]
        r2 = d0 * d0 + d1 * d1 + d2 * d2
        ca = nrm[e, 0] * d0 + nrm[e, 1] * d1 + nrm[e, 2] * d2
        cb = -(an[qn, 0] * d0 + an[qn, 1] * d1 + an[qn, 2] * d2)
        if ca > 0 and cb > 0:
            v = area[e] * c * ca * cb / max(r2 * r2, 1e-300)
            if v > 0:
                cnt = _push(kv, ki, cnt, v, j)
        return cnt

    @njit(nogil=True, cache=True)
    def far_sources(ue, leaf_of, parent, La, Lb, Lg, near, ga, gb, ob, Lp, Lq, Lc, gp, op, gq, oq,
                    cen, nrm, area, an, centre, rep, skip, top, w):
        """gather.GatherView.far_sources per element (gather._far_sources_numpy looped);
        the element links sorted by La (ga its offsets); op empty: the cluster
        links sorted by Lp (gp its offsets)."""
        k = top.shape[1]
        kv = np.empty(k)
        ki = np.empty(k, np.int64)
        for b in range(len(ue)):
            e = ue[b]
            cnt = 0
            for l in range(ga[e], ga[e + 1]):
                j = np.int64(Lb[l])
                if not near[l] and not skip[j] and Lg[l] > 0:
                    cnt = _push(kv, ki, cnt, np.float64(Lg[l]), j)
            for t in range(gb[e], gb[e + 1]):
                l = ob[t]
                j = np.int64(La[l])
                if not near[l] and not skip[j] and Lg[l] > 0:
                    cnt = _push(kv, ki, cnt, np.float64(Lg[l]), j)
            node = leaf_of[e]
            while node >= 0:
                for t in range(gp[node], gp[node + 1]):
                    l = op[t] if len(op) else t          # no order: the links are sorted by p
                    cnt = _cluster_source(kv, ki, cnt, e, np.int64(Lq[l]), np.float64(Lc[l]), cen, nrm, area, an,
                                          centre, rep, skip)
                for t in range(gq[node], gq[node + 1]):
                    l = oq[t]
                    cnt = _cluster_source(kv, ki, cnt, e, np.int64(Lp[l]), np.float64(Lc[l]), cen, nrm, area, an,
                                          centre, rep, skip)
                node = parent[node]
            # sorted by element id, the padding (-1, weight 0) first
            for t in range(k):
                top[b, t] = -1
                w[b, t] = 0.0
            for t in range(cnt):                 # insertion by id into the last cnt slots
                x = k - cnt + t
                while x > k - cnt and top[b, x - 1] > ki[t]:
                    top[b, x], w[b, x] = top[b, x - 1], w[b, x - 1]
                    x -= 1
                top[b, x], w[b, x] = ki[t], kv[t]

    numba.config.CACHE_DIR = _cache_dir_before

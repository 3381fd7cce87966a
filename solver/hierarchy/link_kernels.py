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

import os

import numpy as np

from ..transport.kernels import AVAILABLE

# codes of classify(): what becomes of a candidate pair
DROP, SELF, CULL, ELEM, ACCEPT, SHAFT, SPLIT = range(7)
# why a pair is refined (SPLIT, SHAFT), first reason only
NEAR, FACING, ERROR = range(3)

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

    _cache_dir_before = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = os.path.join(
        _cache_dir_before or os.path.join(os.path.dirname(os.path.abspath(__file__)), "__pycache__", "numba"),
        __name__)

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
    def _behind(p, q, normal, cone, slab, centre, half, eps):
        """links._behind_planar for one pair (p planar)."""
        m0, m1, m2 = normal[p, 0], normal[p, 1], normal[p, 2]
        c = centre[q, 0] * m0 + centre[q, 1] * m1 + centre[q, 2] * m2
        h = half[q, 0] * abs(m0) + half[q, 1] * abs(m1) + half[q, 2] * abs(m2)
        hi_q = c + h
        if cone[q] <= 1e-6:
            dot = m0 * normal[q, 0] + m1 * normal[q, 1] + m2 * normal[q, 2]
            if dot >= 1 - 1e-12:
                hi_q = slab[q, 1]
            elif dot <= -1 + 1e-12:
                hi_q = -slab[q, 0]
        return hi_q <= slab[p, 1] + eps

    @njit(nogil=True, cache=True)
    def classify(P, Q, leaf, planar, apart, normal, cone, slab, centre, half, radius,
                 area, bmax, bmin, rho, eps, theta, tol, code, reason, moves):
        """links._classify_numpy, one pair at a time: code, reason and moves per pair."""
        half_pi = np.pi / 2
        for i in range(len(P)):
            p, q = P[i], Q[i]
            reason[i] = ERROR
            moves[i] = 0.0
            if p == q:
                code[i] = DROP if (leaf[p] or planar[p]) else SELF
                continue
            cull = (planar[p] and _behind(p, q, normal, cone, slab, centre, half, eps)) or \
                   (planar[q] and _behind(q, p, normal, cone, slab, centre, half, eps))
            d0, d1, d2 = centre[q, 0] - centre[p, 0], centre[q, 1] - centre[p, 1], centre[q, 2] - centre[p, 2]
            r = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            rs = max(r, 1e-300)
            ratio = (radius[p] + radius[q]) / rs
            h0, h1, h2 = d0 / rs, d1 / rs, d2 / rs
            spread = np.arcsin(min(ratio, 1.0)) if ratio < 1 else half_pi
            ap = np.arccos(_clip1(normal[p, 0] * h0 + normal[p, 1] * h1 + normal[p, 2] * h2))
            aq = np.arccos(_clip1(-(normal[q, 0] * h0) - normal[q, 1] * h1 - normal[q, 2] * h2))
            far = ratio < 1
            if far and ((ap - cone[p] - spread > half_pi) or (aq - cone[q] - spread > half_pi)):
                cull = True
            mp = half_pi - ap - cone[p] - spread
            mq = half_pi - aq - cone[q] - spread
            graze = np.sin(max(-mp, 0.0)) + np.sin(max(-mq, 0.0))
            front = far and (ap + cone[p] < half_pi) and (aq + cone[q] < half_pi) and (graze < 0.5)
            both = leaf[p] and leaf[q]
            # the BF oracle (links._link_error)
            cp = np.cos(min(max(ap - cone[p] - spread, 0.0), half_pi))
            cq = np.cos(min(max(aq - cone[q] - spread, 0.0), half_pi))
            k = cp * cq / (np.pi * max(r * r, 1e-300))
            to_q = rho[q] * bmax[p] * area[p] * k / max(bmin[q], 1e-300)
            to_p = rho[p] * bmax[q] * area[q] * k / max(bmin[p], 1e-300)
            mv = min(max(to_q, to_p), 1e30)
            moves[i] = mv
            resolved = (leaf[p] or not apart[p]) and (leaf[q] or not apart[q])
            rr = min(ratio, 1.0)
            if cull:
                code[i] = CULL
            elif both:
                code[i] = ELEM
            elif front and ratio < theta and mv * (rr * rr + graze) < tol:
                code[i] = ACCEPT
            else:
                code[i] = SHAFT if (resolved and ratio < theta) else SPLIT
                reason[i] = NEAR if ratio >= theta else (FACING if not front else ERROR)

    @njit(nogil=True, cache=True, inline="always")
    def _member(k, s, lo, hi, even, cum):
        """links._members for one node k and area fraction s."""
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
    def link_rays(ip, iq, rows, n, j0, j1, lo, hi, even, cum, order, ends, base, o, d):
        """links._rays_numpy: segments j0 <= j < j1 of the n per link (ip, iq),
        float32 origins o and vectors d ((m (j1 - j0), 3)), from the counters
        base + 3 (rows[i] n + j) + c (the permutation pairing the strata needs
        all n keys, the members only the rays made)."""
        w = j1 - j0
        perm = np.empty(n, np.int64)
        key = np.empty(n)
        for i in range(len(ip)):
            row = np.uint64(rows[i] * n)
            for j in range(n):                       # a random permutation: argsort of n keys (stable)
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
                ep = order[_member(ip[i], sp, lo, hi, even, cum)]
                eq = order[_member(iq[i], sq, lo, hi, even, cum)]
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

"""The first bounce of the emitters' light, without form factors or links.

The preview a large bake shows before its links exist (solve.py, "preview"):
irradiance H_i = sum_j F_ij E_j at every receiver from every emitting element,
estimated in a time that grows with the elements, not their pairs.

- The emitter elements are grouped into a tree of clusters
  (emitter_tree.py): at most 256 at the top, by grid cell (the coarsest
  grid that gives few enough) and the dominant axis of the normal, so a
  two-sided lamp's two sides stay apart; a cluster of more than 32 members
  split on a grid twice as fine. A node sends as a disk of its members'
  area A_c and power P_c, from its power-weighted centre along its mean
  normal: H = P_c cos_i cos_c / (pi r^2 + A_c), the point kernel bounded
  where the receiver is as close as the disk is wide (it tends to
  E cos_i cos_c).
- A receiver within NEAR radii of a node's centre descends to its children;
  a near leaf it takes member by member, without rays: the same kernel per
  element, or within NEAR_ELEMENT of its diameters the exact
  point-to-polygon factor from the receiver's centroid (a ceiling just
  above a lamp's back, where one disk for the whole lamp, or the centroids'
  direction, is wrong). The receiver's far nodes are its candidates.
- Visibility: one ray per sample from the receiver's centroid to the
  centroid of a member drawn by power. The TOP candidates that send the
  most (unoccluded) get one ray each; the rest share SAMPLES rays drawn in
  proportion to what they send (stratified), each weighed by its
  probability, so the estimate is unbiased and its noise is only that of
  the far nodes' visibility.

Cost at n receivers: n times (the top clusters, plus the children of the
nodes each is near) kernel terms (one compiled pass with numba,
`_select_pass`; numpy in chunks over every node otherwise, the same draws),
the near leaves' members (at most 32 each), and n (TOP + SAMPLES) rays.
"""
from __future__ import annotations

import numpy as np

from . import kernels
from .analytic import point_triangles_factor
from .emitter_tree import emitter_tree

NEAR = 2.0              # receivers within this many node radii descend (at a leaf: its members one by one)
OPEN = 4.0              # ... this many, for a node with children (it opens into them)
NEAR_ELEMENT = 2.0      # ... and within this many of a member's diameters, its exact unoccluded factor
TOP = 4                 # the strongest clusters of each receiver: one ray each
SAMPLES = 4             # rays shared by the rest, drawn by what they send
CHUNK = 4096            # receivers per chunk (its 32k rays are traced on both ray threads)


def near_radius2(T):
    """Squared distance from a node's centre within which a receiver descends:
    OPEN radii for a node with children (its disk stands for lamps of
    several rooms: opened wider, the far field is the one of flat clusters
    to 1-2%), NEAR for a leaf (its members one by one, without rays)."""
    return (np.where(T.leaf, NEAR, OPEN) * T.radius) ** 2


def _kernel(x, nx, c, nc, area):
    """cos_i cos_c / (pi r^2 + A) for receivers x (m,3) against sources c (k,3): (m,k)."""
    r = c[None, :, :] - x[:, None, :]
    d2 = np.einsum("mkc,mkc->mk", r, r)
    inv = 1.0 / np.sqrt(np.maximum(d2, 1e-300))
    ci = np.einsum("mkc,mc->mk", r, nx) * inv
    cc = -np.einsum("mkc,kc->mk", r, nc) * inv
    return np.where((ci > 0) & (cc > 0), ci * cc / (np.pi * d2 + area[None, :]), 0.0), d2


def emitter_bounce(el, vis, receive=None, seed=0, compiled=True):
    """(n,3) irradiance from the emitting elements (E > 0) at every element.

    `receive` (n,) bool: the elements to compute (default: those with some
    reflectance; the rest get 0). `vis`: geometry.visibility.Visibility.
    `compiled`: the numba selection when numba imports (False: numpy).
    """
    n = el.n
    H = np.zeros((n, 3))
    emit = np.flatnonzero(el.emission.max(1) > 0)
    if not len(emit):
        return H
    rec = np.flatnonzero(el.reflectance.max(1) > 0 if receive is None else receive)
    rng = np.random.default_rng(seed)
    T = emitter_tree(el, emit)
    P, Ps, members, lo_, hi_ = T.P, T.Ps, T.members, T.lo, T.hi
    C = T.n
    pw = (el.area[members, None] * el.emission[members]).sum(1)
    # draws by power: each node's members are one run of `members`
    cdf = np.cumsum(pw)
    cdf_lo = np.concatenate([[0.0], cdf])[lo_]

    def draw_member(c, u):
        """An emitter element of node c (k,) drawn by power with uniforms u (k,)."""
        t = cdf_lo[c] + u * (cdf[hi_[c] - 1] - cdf_lo[c])
        j = np.searchsorted(cdf, t, side="right")
        return members[np.clip(j, lo_[c], hi_[c] - 1)]

    top = min(TOP, C)
    near_r2 = near_radius2(T)
    # every draw's uniform up front, one per slot: the compiled and numpy
    # selections then cast the same rays
    u_top = rng.random((len(rec), top))
    u_samp = (np.arange(SAMPLES)[None, :] + rng.random((len(rec), SAMPLES))) / SAMPLES
    u_mem = rng.random((len(rec), SAMPLES))
    select = _select_compiled if (compiled and kernels.AVAILABLE) else _select

    def chunk(lo):
        """The receivers rec[lo:lo + CHUNK]: their rows of H are theirs alone, and
        their draws were made up front, so chunks may run on any thread in any
        order and give the same numbers (the compiled selection and Embree
        release the GIL: both ray threads work)."""
        r = rec[lo:lo + CHUNK]
        m = len(r)
        x, nx = el.centroid[r], el.normal[r]
        ct, kt, cs, rest, a, c = select(x, nx, T, near_r2, top, u_samp[lo:lo + m])
        Hc = np.zeros((m, 3))
        # ---- the strongest clusters: one ray each
        rows = np.repeat(np.arange(m), top)
        cb, kb = ct.reshape(-1), kt.reshape(-1)
        live = (cb >= 0) & (kb > 0)
        if live.any():
            j = draw_member(cb[live], u_top[lo:lo + m].reshape(-1)[live])
            v = vis.visible(x[rows[live]], nx[rows[live]], el.centroid[j], el.normal[j], threads=1)
            np.add.at(Hc, rows[live], (kb[live] * v)[:, None] * P[cb[live]])
        # ---- the rest: SAMPLES stratified draws by what they send
        rows = np.repeat(np.arange(m), SAMPLES)
        cs = cs.reshape(-1)
        live = cs >= 0
        if live.any():
            j = draw_member(cs[live], u_mem[lo:lo + m].reshape(-1)[live])
            v = vis.visible(x[rows[live]], nx[rows[live]], el.centroid[j], el.normal[j], threads=1)
            # w / p with p = w / rest: each sample stands for rest / SAMPLES of what is sent,
            # split among the channels as its cluster's power is
            share = v * rest[rows[live]] / SAMPLES / np.maximum(Ps[cs[live]], 1e-300)
            np.add.at(Hc, rows[live], share[:, None] * P[cs[live]])
        H[r] = Hc
        # ---- near leaves member by member (no rays)
        if len(a):
            cnt = hi_[c] - lo_[c]
            ia = np.repeat(a, cnt)
            off = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
            j = members[np.repeat(lo_[c], cnt) + off]
            kk = _near_factors(el, x[ia], nx[ia], j)
            kk[r[ia] == j] = 0.0
            Hn = np.zeros((m, 3))
            np.add.at(Hn, ia, kk[:, None] * el.emission[j])
            H[r] += Hn

    vis.map(chunk, range(0, len(rec), CHUNK))
    return H


def _select(x, nx, T, near_r2, top, u):
    """Per receiver (x, nx: (m,3)): its `top` strongest far nodes of the
    emitter tree T (ids, -1 for none, and their kernel), SAMPLES nodes of the
    rest drawn by what they send with the stratified uniforms u (m,SAMPLES)
    (-1: none), what the rest send in all (m,), and its near leaves as pairs
    (receiver rows, node ids), by receiver then node. A node is a candidate
    where every ancestor is near and it is not; a near node descends, a near
    leaf is taken member by member. numpy over every node (m,N); _select_compiled
    is the same in one compiled pass that visits only the tree's frontier."""
    m, C = len(x), T.n
    k, d2 = _kernel(x, nx, T.centre, T.nrm, T.area)                   # (m,N)
    near = d2 < near_r2[None, :]
    active = np.zeros((m, C), bool)
    active[:, T.roots] = True
    for l in range(1, int(T.level.max()) + 1 if C else 0):
        nodes = np.flatnonzero(T.level == l)
        active[:, nodes] = active[:, T.parent[nodes]] & near[:, T.parent[nodes]]
    k[~active | near] = 0.0
    w = k * T.Ps[None, :]
    # largest first, the earlier node first between equal weights: the compiled
    # insertion's slots, so each slot's uniform draws the same member
    best = np.argsort(-w, axis=1, kind="stable")[:, :top]
    kt = np.take_along_axis(k, best, 1)
    ct = np.where(kt > 0, best, -1)
    kt = np.where(kt > 0, kt, 0.0)
    np.put_along_axis(w, best, 0.0, 1)
    rest = w.sum(1)
    cs = np.full((m, SAMPLES), -1, np.int64)
    ok = rest > 0
    if C > top and ok.any():
        cw = np.cumsum(w[ok], 1) / rest[ok][:, None]                    # each row's CDF, 0..1
        pick = np.minimum(_rowwise_search(cw, u[ok]), C - 1)
        cs[ok] = np.where(np.take_along_axis(w[ok], pick, 1) > 0, pick, -1)
    a, c = np.nonzero(active & near & T.leaf[None, :])
    return ct, kt, cs, rest, a, c


if kernels.AVAILABLE:
    from numba import njit

    @njit(nogil=True, cache=True)
    def _select_pass(x, nx, centre, nrm, area, Ps, near_r2, roots, child_start, child, top, u,
                     ct, kt, cs, rest, near_c, near_n):
        m, C = x.shape[0], centre.shape[0]
        S = u.shape[1]
        KN = near_c.shape[1]
        w = np.zeros(C)                  # candidates' weights by node, zeroed after each receiver
        cand = np.empty(C, np.int64)     # the receiver's candidates in pre-order
        stack = np.empty(C, np.int64)
        for i in range(m):
            for t in range(top):
                ct[i, t] = -1
                kt[i, t] = 0.0
            nc, nn, sp = 0, 0, 0
            for q in range(len(roots) - 1, -1, -1):
                stack[sp] = roots[q]
                sp += 1
            while sp > 0:
                sp -= 1
                c = stack[sp]
                rx = centre[c, 0] - x[i, 0]
                ry = centre[c, 1] - x[i, 1]
                rz = centre[c, 2] - x[i, 2]
                d2 = rx * rx + ry * ry + rz * rz
                if d2 < near_r2[c]:
                    if child_start[c + 1] > child_start[c]:
                        for q in range(child_start[c + 1] - 1, child_start[c] - 1, -1):
                            stack[sp] = child[q]
                            sp += 1
                    else:
                        if nn < KN:
                            near_c[i, nn] = c
                        nn += 1
                    continue
                cand[nc] = c
                nc += 1
                inv = 1.0 / np.sqrt(max(d2, 1e-300))
                ci = (rx * nx[i, 0] + ry * nx[i, 1] + rz * nx[i, 2]) * inv
                cc = -(rx * nrm[c, 0] + ry * nrm[c, 1] + rz * nrm[c, 2]) * inv
                if ci > 0 and cc > 0:
                    k = ci * cc / (np.pi * d2 + area[c])
                    wc = k * Ps[c]
                    w[c] = wc
                    # keep the `top` largest, largest first (insertion)
                    if wc > 0 and (ct[i, top - 1] < 0 or wc > kt[i, top - 1] * Ps[ct[i, top - 1]]):
                        t = top - 1
                        while t > 0 and (ct[i, t - 1] < 0 or wc > kt[i, t - 1] * Ps[ct[i, t - 1]]):
                            ct[i, t] = ct[i, t - 1]
                            kt[i, t] = kt[i, t - 1]
                            t -= 1
                        ct[i, t] = c
                        kt[i, t] = k
            near_n[i] = nn
            for t in range(top):
                if ct[i, t] >= 0:
                    w[ct[i, t]] = 0.0
            r = 0.0
            for q in range(nc):
                r += w[cand[q]]
            rest[i] = r
            for s in range(S):
                cs[i, s] = -1
            if r > 0 and C > top:
                acc, q = 0.0, 0
                for s in range(S):
                    target = u[i, s] * r
                    while q < nc - 1 and acc + w[cand[q]] <= target:
                        acc += w[cand[q]]
                        q += 1
                    if w[cand[q]] > 0:
                        cs[i, s] = cand[q]
            for q in range(nc):
                w[cand[q]] = 0.0

    def _select_compiled(x, nx, T, near_r2, top, u):
        m = len(x)
        f64 = lambda v: np.ascontiguousarray(v, np.float64)
        args = (f64(x), f64(nx), f64(T.centre), f64(T.nrm), f64(T.area), f64(T.Ps), f64(near_r2),
                T.roots, T.child_start, T.child, top, f64(u))
        ct = np.empty((m, top), np.int64)
        kt = np.empty((m, top))
        cs = np.empty((m, SAMPLES), np.int64)
        rest = np.empty(m)
        near_n = np.zeros(m, np.int64)
        kn = 16
        while True:          # a receiver with more near leaves than the buffer: again, wider
            near_c = np.empty((m, kn), np.int64)
            _select_pass(*args, ct, kt, cs, rest, near_c, near_n)
            if m == 0 or near_n.max() <= kn:
                break
            kn = int(near_n.max())
        a = np.repeat(np.arange(m), near_n)
        c = near_c[np.arange(kn)[None, :] < near_n[:, None]]
        return ct, kt, cs, rest, a, c
else:
    _select_compiled = None


def _near_factors(el, x, nx, j):
    """F from points x (p,3) with normals nx to emitter elements j (p,): the
    contour integral over the part of j in front of x where j is within
    NEAR_ELEMENT of its diameters (a ceiling just above a lamp's back: the
    centroids' direction says nothing there), the bounded point kernel
    beyond. No visibility: what is this near a lamp sees it."""
    rr = el.centroid[j] - x
    dd = np.einsum("pc,pc->p", rr, rr)
    inv = 1.0 / np.sqrt(np.maximum(dd, 1e-300))
    ci = np.einsum("pc,pc->p", rr, nx) * inv
    cc = -np.einsum("pc,pc->p", rr, el.normal[j]) * inv
    f = np.where((ci > 0) & (cc > 0), el.area[j] * ci * cc / (np.pi * dd + el.area[j]), 0.0)
    close = np.flatnonzero(dd < (NEAR_ELEMENT * el.diameter[j]) ** 2)
    if len(close):
        jc = j[close]
        front = np.einsum("pc,pc->p", x[close] - el.centroid[jc], el.normal[jc]) > 0
        P = np.repeat(x[close][:, None, :], 2, 1)
        N = np.repeat(nx[close][:, None, :], 2, 1)
        fc = (point_triangles_factor(P, N, el.tris[jc]) * el.tri_weight[jc]).sum(1)
        f[close] = np.where(front, fc, 0.0)
    return f


def _rowwise_search(cw, u):
    """searchsorted per row: CDF rows cw (m,C) in [0, 1], u (m,s) in [0, 1) -> (m,s) indices."""
    m, C = cw.shape
    # row i shifted by 2i: one flat search serves all rows
    base = 2.0 * np.arange(m)[:, None]
    flat = (cw + base).reshape(-1)
    idx = np.searchsorted(flat, (u + base).reshape(-1), side="right")
    return (idx.reshape(m, -1) - np.arange(m)[:, None] * C)

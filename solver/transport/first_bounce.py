"""The first bounce of the emitters' light, without form factors or links.

The preview a large bake shows before its links exist (solve.py, "preview"):
irradiance H_i = sum_j F_ij E_j at every receiver from every emitting element,
estimated in a time that grows with the elements, not their pairs.

- The emitter elements are grouped into at most MAX_CLUSTERS clusters: a
  grid cell (the coarsest one that gives few enough clusters) and the
  dominant axis of the normal, so a two-sided lamp's two sides stay apart.
  A cluster sends as a disk of its members' area A_c and power P_c, from its
  power-weighted centre along its mean normal:
  H = P_c cos_i cos_c / (pi r^2 + A_c), the point kernel bounded where the
  receiver is as close as the disk is wide (it tends to E cos_i cos_c).
- Receivers within NEAR cluster radii of a cluster's centre take that
  cluster member by member, without rays: the same kernel per element, or
  within NEAR_ELEMENT of its diameters the exact point-to-polygon factor
  from the receiver's centroid (a ceiling just above a lamp's back, where
  one disk for the whole lamp, or the centroids' direction, is wrong).
- Visibility: one ray per sample from the receiver's centroid to the
  centroid of a member drawn by power. The TOP clusters that send the most
  (unoccluded) get one ray each; the rest share SAMPLES rays drawn in
  proportion to what they send (stratified), each weighed by its
  probability, so the estimate is unbiased and its noise is only that of
  the far clusters' visibility.

Cost at n receivers and C clusters: n C kernel terms (one compiled pass with
numba, `_select_pass`; numpy in chunks otherwise, the same draws) and
n (TOP + SAMPLES) rays.
"""
from __future__ import annotations

import numpy as np

from . import kernels
from .analytic import point_triangles_factor

MAX_CLUSTERS = 256      # emitter clusters of the far field
NEAR = 2.0              # receivers within this many cluster radii take the members one by one
NEAR_ELEMENT = 2.0      # ... and within this many of a member's diameters, its exact unoccluded factor
TOP = 4                 # the strongest clusters of each receiver: one ray each
SAMPLES = 4             # rays shared by the rest, drawn by what they send
CHUNK = 4096            # receivers per chunk (its 32k rays are traced on both ray threads)


def emitter_clusters(el, emit):
    """Cluster id per emitter (len(emit),) and the number of clusters."""
    c = el.centroid[emit]
    axis = np.argmax(np.abs(el.normal[emit]), axis=1)
    side = axis * 2 + (el.normal[emit][np.arange(len(emit)), axis] > 0)
    lo = c.min(0)
    span = max(float((c.max(0) - lo).max()), 1e-12)
    cells = 64
    while True:
        g = np.floor((c - lo) / span * cells).clip(0, cells - 1).astype(np.int64)
        key = ((g[:, 0] * cells + g[:, 1]) * cells + g[:, 2]) * 6 + side
        _, cid = np.unique(key, return_inverse=True)
        k = int(cid.max()) + 1 if len(cid) else 0
        if k <= MAX_CLUSTERS or cells == 1:
            return cid.reshape(-1), k
        cells //= 2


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
    cid, C = emitter_clusters(el, emit)
    power = el.area[emit, None] * el.emission[emit]                  # (m,3)
    pw = power.sum(1)
    P = np.zeros((C, 3))
    np.add.at(P, cid, power)
    Ps = P.sum(1)
    wsum = np.maximum(np.bincount(cid, pw, C), 1e-300)
    centre = np.stack([np.bincount(cid, pw * el.centroid[emit, k], C) for k in range(3)], 1) / wsum[:, None]
    nrm = np.stack([np.bincount(cid, el.area[emit] * el.normal[emit, k], C) for k in range(3)], 1)
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1), 1e-300)[:, None]
    area = np.bincount(cid, el.area[emit], C)
    radius = np.zeros(C)
    np.maximum.at(radius, cid, np.linalg.norm(el.centroid[emit] - centre[cid], axis=1) + 0.5 * el.diameter[emit])
    # members of each cluster, by cluster, with their power CDF (draws by power)
    order = np.argsort(cid, kind="stable")
    start = np.concatenate([[0], np.cumsum(np.bincount(cid, minlength=C))])
    cdf = np.cumsum(pw[order])
    cdf_lo = np.concatenate([[0.0], cdf])[start[:-1]]
    members = emit[order]

    def draw_member(c, u):
        """An emitter element of cluster c (k,) drawn by power with uniforms u (k,)."""
        t = cdf_lo[c] + u * (cdf[start[c + 1] - 1] - cdf_lo[c])
        j = np.searchsorted(cdf, t, side="right")
        return members[np.clip(j, start[c], start[c + 1] - 1)]

    top = min(TOP, C)
    near_r2 = (NEAR * radius) ** 2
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
        ct, kt, cs, rest, near = select(x, nx, centre, nrm, area, Ps, near_r2, top, u_samp[lo:lo + m])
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
        # ---- near clusters member by member (no rays)
        a, c = np.nonzero(near)
        if len(a):
            cnt = start[c + 1] - start[c]
            ia = np.repeat(a, cnt)
            off = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
            j = members[np.repeat(start[c], cnt) + off]
            kk = _near_factors(el, x[ia], nx[ia], j)
            kk[r[ia] == j] = 0.0
            Hn = np.zeros((m, 3))
            np.add.at(Hn, ia, kk[:, None] * el.emission[j])
            H[r] += Hn

    vis.map(chunk, range(0, len(rec), CHUNK))
    return H


def _select(x, nx, centre, nrm, area, Ps, near_r2, top, u):
    """Per receiver (x, nx: (m,3)): its `top` strongest far clusters (ids, -1 for
    none, and their kernel), SAMPLES clusters of the rest drawn by what they
    send with the stratified uniforms u (m,SAMPLES) (-1: none), what the rest
    send in all (m,), and the near clusters (m,C) bool. numpy; _select_compiled
    is the same in one compiled pass."""
    m, C = len(x), len(centre)
    k, d2 = _kernel(x, nx, centre, nrm, area)                     # (m,C)
    near = d2 < near_r2[None, :]
    k[near] = 0.0
    w = k * Ps[None, :]
    best = np.argpartition(-w, top - 1, axis=1)[:, :top] if top < C else np.tile(np.arange(C), (m, 1))
    kt = np.take_along_axis(k, best, 1)
    ct = np.where(kt > 0, best, -1)
    np.put_along_axis(w, best, 0.0, 1)
    rest = w.sum(1)
    cs = np.full((m, SAMPLES), -1, np.int64)
    ok = rest > 0
    if C > top and ok.any():
        cw = np.cumsum(w[ok], 1) / rest[ok][:, None]                    # each row's CDF, 0..1
        pick = np.minimum(_rowwise_search(cw, u[ok]), C - 1)
        cs[ok] = np.where(np.take_along_axis(w[ok], pick, 1) > 0, pick, -1)
    return ct, kt, cs, rest, near


if kernels.AVAILABLE:
    from numba import njit

    @njit(nogil=True, cache=True)
    def _select_pass(x, nx, centre, nrm, area, Ps, near_r2, top, u, ct, kt, cs, rest, near):
        m, C = x.shape[0], centre.shape[0]
        S = u.shape[1]
        w = np.empty(C)
        for i in range(m):
            for t in range(top):
                ct[i, t] = -1
                kt[i, t] = 0.0
            total = 0.0
            for c in range(C):
                rx = centre[c, 0] - x[i, 0]
                ry = centre[c, 1] - x[i, 1]
                rz = centre[c, 2] - x[i, 2]
                d2 = rx * rx + ry * ry + rz * rz
                w[c] = 0.0
                if d2 < near_r2[c]:
                    near[i, c] = True
                    continue
                inv = 1.0 / np.sqrt(max(d2, 1e-300))
                ci = (rx * nx[i, 0] + ry * nx[i, 1] + rz * nx[i, 2]) * inv
                cc = -(rx * nrm[c, 0] + ry * nrm[c, 1] + rz * nrm[c, 2]) * inv
                if ci > 0 and cc > 0:
                    k = ci * cc / (np.pi * d2 + area[c])
                    wc = k * Ps[c]
                    w[c] = wc
                    total += wc
                    # keep the `top` largest, largest first (insertion)
                    if wc > 0 and (ct[i, top - 1] < 0 or wc > kt[i, top - 1] * Ps[ct[i, top - 1]]):
                        t = top - 1
                        while t > 0 and (ct[i, t - 1] < 0 or wc > kt[i, t - 1] * Ps[ct[i, t - 1]]):
                            ct[i, t] = ct[i, t - 1]
                            kt[i, t] = kt[i, t - 1]
                            t -= 1
                        ct[i, t] = c
                        kt[i, t] = k
            for t in range(top):
                if ct[i, t] >= 0:
                    total -= w[ct[i, t]]
                    w[ct[i, t]] = 0.0
            r = 0.0
            for c in range(C):
                r += w[c]
            rest[i] = r
            for s in range(S):
                cs[i, s] = -1
            if r <= 0 or C <= top:
                continue
            acc, c = 0.0, 0
            for s in range(S):
                target = u[i, s] * r
                while c < C - 1 and acc + w[c] <= target:
                    acc += w[c]
                    c += 1
                if w[c] > 0:
                    cs[i, s] = c

    def _select_compiled(x, nx, centre, nrm, area, Ps, near_r2, top, u):
        m, C = len(x), len(centre)
        ct = np.empty((m, top), np.int64)
        kt = np.empty((m, top))
        cs = np.empty((m, SAMPLES), np.int64)
        rest = np.empty(m)
        near = np.zeros((m, C), np.bool_)
        _select_pass(np.ascontiguousarray(x, np.float64), np.ascontiguousarray(nx, np.float64),
                     np.ascontiguousarray(centre, np.float64), np.ascontiguousarray(nrm, np.float64),
                     np.ascontiguousarray(area, np.float64), np.ascontiguousarray(Ps, np.float64),
                     np.ascontiguousarray(near_r2, np.float64), top,
                     np.ascontiguousarray(u, np.float64), ct, kt, cs, rest, near)
        return ct, kt, cs, rest, near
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

"""The many emitters' point kernels at the corners, through the emitter tree.

corners.py's many-emitter path (more than POINT_EMITTERS emitter elements: a
lamp split finely, or many lamps) gives each corner kB = sum over the emitters
beyond KERNEL_RATIO of their diameters of A_j cos_p cos_j / (pi d^4) B_j, the
(corner, emitter) pairs within KERNEL_RATIO, and (tree_picks) the targets of
its EMITTER_SAMPLES shadow rays, stratified over the walk's far terms by what
each brings the corner (tree_kernels' kernels at fixed picks serve the tests
and benchmarks/corner_emitters.py).
corner_kernels.emitter_kernels does it against every emitter: corners times
emitters, 4 M corners by 15,876 emitters on the 1M floor (n^2: the corners'
stage grew 9.8x from 200k to 1M). Here each corner walks the tree of
emitter_tree.py instead:

- a node whose members are all beyond their KERNEL_RATIO (its centre farther
  than its radius plus its largest member's limit) and that is small from
  the corner (radius < THETA distance) is one kernel from its centre, along
  its mean normal, with its members' summed A B / pi;
- a leaf that fails either test: its members one by one, with
  emitter_kernels' own arithmetic; an inner node: its children.

Near members are never approximated, so the near count and the near pairs
are emitter_kernels' (the pairs in its order, by emitter); kB changes only
by the far nodes' one-kernel error (THETA 0.05: 2e-4 of kB on the 1M floor,
benchmarks/README.md, session 8), and on a scene whose emitters are all
within 1/THETA radii of every corner it is the same sum in another order.
"""
from __future__ import annotations

import weakref

import numpy as np

from .emitter_tree import emitter_tree
from .kernels import AVAILABLE

THETA = 0.05             # a far node within this of its distance (radius / d) is one kernel


def tree_arrays(el, emit, B, ratio):
    """The tree's fields the walk reads: centre, nrm (N,3), radius, lim (its
    members' largest KERNEL_RATIO distance), AB (N,3) sum of A_j B_j / pi, the
    members as positions in `emit`, their runs lo/hi, children CSR, roots."""
    T = emitter_tree(el, emit)
    pos = np.searchsorted(emit, T.members)
    lim = np.zeros(T.n)
    ab = el.area[T.members, None] / np.pi * B[T.members]
    cs = np.concatenate([np.zeros((1, 3)), np.cumsum(ab, 0)])
    AB = cs[T.hi] - cs[T.lo]
    d = ratio * el.diameter[T.members]
    for k in range(T.n):        # N ~ emitters / 10 nodes
        lim[k] = d[T.lo[k]:T.hi[k]].max()
    ca = np.concatenate([np.zeros((1, 3)), np.cumsum(el.area[T.members, None] * el.normal[T.members], 0)])
    an = ca[T.hi] - ca[T.lo]
    an /= np.maximum(np.linalg.norm(an, axis=1), 1e-300)[:, None]
    f = lambda x: np.ascontiguousarray(x, np.float64)
    return (f(T.centre), f(an), f(T.radius), f(lim), f(AB), pos.astype(np.int64), T.lo, T.hi,
            T.child_start, T.child, T.roots)


_cache = [None]


def cached_tree(el, emit, B, ratio):
    """tree_arrays for this gather: the corners' blocks share one (the same
    elements, and the same emitters' B: a live bake's B changes in place
    between two gathers, so the emitters' values are compared, not only the
    object). The elements are held by weak reference: the cache keeps
    nothing alive."""
    c = _cache[0]
    Be = np.array(B[emit], np.float64)
    if c is None or c[0]() is not el or c[2] != ratio or not np.array_equal(c[1], Be):
        c = (weakref.ref(el), Be, ratio, tree_arrays(el, emit, B, ratio))
        _cache[0] = c
    return c[3]


if AVAILABLE:
    from numba import njit

    @njit(nogil=True, cache=True)
    def _push_children(c, child_start, child, stack, sp):
        """Push node c's children (the first on top); the new stack size."""
        for q in range(child_start[c + 1] - 1, child_start[c] - 1, -1):
            stack[sp] = child[q]
            sp += 1
        return sp

    @njit(nogil=True, cache=True)
    def _term(w0, w1, w2, x, y, z, ux, uy, uz, W, m, cum, s, acc, tp, tn, tc):
        """One far term of a corner's walk, of weight (w0, w1, w2) at (x, y, z) with
        normal u: W <= 0 adds it to acc; W > 0 places the picks whose stratum it
        ends (tree_picks). Returns (cum, s): the running weight and picks placed."""
        if W <= 0.0:
            acc[0] += w0
            acc[1] += w1
            acc[2] += w2
            return cum, s
        w = w0 + w1 + w2
        if w > 0.0:
            cum += w
            while s < m and (s + 0.5) * W / m <= cum:
                tp[s, 0], tp[s, 1], tp[s, 2] = x, y, z
                tn[s, 0], tn[s, 1], tn[s, 2] = ux, uy, uz
                tc[s, 0], tc[s, 1], tc[s, 2] = w0 / w, w1 / w, w2 / w
                s += 1
        return cum, s

    @njit(nogil=True, cache=True)
    def _walk(px, py, pz, nx, ny, nz, emit, centroid, normal, area, diameter, B, ratio, theta,
              centre, nrm, radius, lim, AB, pos, lo, hi, child_start, child, roots, stack, W, m, acc, tp, tn, tc):
        """The walk of the module docstring for one corner at p with normal n. Its
        far terms (a far node: one kernel from its centre, with its members'
        summed A B / pi; a far member: its own kernel times B) come in one fixed,
        spatially grouped order. W <= 0: their sums go to acc[0:3] and the near
        members' count to acc[3]. W > 0: the m picks of tree_picks go to tp, tn,
        tc (m,3), and the walk stops at the last one."""
        cum, s = 0.0, 0
        sp = 0
        for q in range(len(roots) - 1, -1, -1):
            stack[sp] = roots[q]
            sp += 1
        while sp > 0 and (W <= 0.0 or s < m):
            sp -= 1
            c = stack[sp]
            rx, ry, rz = centre[c, 0] - px, centre[c, 1] - py, centre[c, 2] - pz
            d = np.sqrt(rx * rx + ry * ry + rz * rz)
            cp = rx * nx + ry * ny + rz * nz
            cj = -(rx * nrm[c, 0] + ry * nrm[c, 1] + rz * nrm[c, 2])
            if d - radius[c] > lim[c] * (1 + 1e-9) and radius[c] < theta * d:
                if cp > 0.0 and cj > 0.0:
                    kk = cp * cj / (d * d * d * d)
                    cum, s = _term(kk * AB[c, 0], kk * AB[c, 1], kk * AB[c, 2], centre[c, 0], centre[c, 1],
                                   centre[c, 2], nrm[c, 0], nrm[c, 1], nrm[c, 2], W, m, cum, s, acc, tp, tn, tc)
                continue
            if child_start[c + 1] > child_start[c]:
                sp = _push_children(c, child_start, child, stack, sp)
                continue
            for t in range(lo[c], hi[c]):
                j = emit[pos[t]]
                ex, ey, ez = centroid[j, 0] - px, centroid[j, 1] - py, centroid[j, 2] - pz
                d2 = ex * ex + ey * ey + ez * ez
                cp = ex * nx + ey * ny + ez * nz
                cj = -(ex * normal[j, 0] + ey * normal[j, 1] + ez * normal[j, 2])
                lm = ratio * diameter[j]
                if d2 < lm * lm:
                    acc[3] += 1.0
                elif cp > 0.0 and cj > 0.0:
                    kk = area[j] / np.pi * cp * cj / (d2 * d2)
                    cum, s = _term(kk * B[j, 0], kk * B[j, 1], kk * B[j, 2], centroid[j, 0], centroid[j, 1],
                                   centroid[j, 2], normal[j, 0], normal[j, 1], normal[j, 2], W, m, cum, s,
                                   acc, tp, tn, tc)

    @njit(nogil=True, cache=True)
    def tree_kernels(p, n, emit, pick, centroid, normal, area, diameter, B, ratio, theta,
                     centre, nrm, radius, lim, AB, pos, lo, hi, child_start, child, roots, kB, ks, near):
        """corner_kernels.emitter_kernels' outputs (kB, ks, near) by the walk of
        the module docstring; ks exactly, at the picks."""
        stack = np.empty(len(radius), np.int64)
        acc = np.empty(4)
        none = np.empty((0, 3))
        for i in range(len(p)):
            px, py, pz = p[i, 0], p[i, 1], p[i, 2]
            nx, ny, nz = n[i, 0], n[i, 1], n[i, 2]
            acc[:] = 0.0
            _walk(px, py, pz, nx, ny, nz, emit, centroid, normal, area, diameter, B, ratio, theta, centre, nrm,
                  radius, lim, AB, pos, lo, hi, child_start, child, roots, stack, 0.0, 0, acc, none, none, none)
            kB[i, 0], kB[i, 1], kB[i, 2] = acc[0], acc[1], acc[2]
            near[i] = int(acc[3])
            for s in range(len(pick)):
                j = emit[pick[s]]
                ex, ey, ez = centroid[j, 0] - px, centroid[j, 1] - py, centroid[j, 2] - pz
                d2 = ex * ex + ey * ey + ez * ez
                cp = ex * nx + ey * ny + ez * nz
                cj = -(ex * normal[j, 0] + ey * normal[j, 1] + ez * normal[j, 2])
                lm = ratio * diameter[j]
                far = d2 >= lm * lm
                ks[i, s] = area[j] / np.pi * cp * cj / (d2 * d2) if (cp > 0.0 and cj > 0.0 and far) else 0.0

    @njit(nogil=True, cache=True)
    def tree_picks(p, n, emit, m, centroid, normal, area, diameter, B, ratio, theta,
                   centre, nrm, radius, lim, AB, pos, lo, hi, child_start, child, roots, W, tpos, tnrm, tcol):
        """m ray targets a corner among the far terms of tree_kernels' walk (far
        nodes and far members, in the walk's order: spatially grouped), stratified
        by their weight w = kernel x (A B / pi of a node, or B of a member) summed
        over channels: pick s is the term where the running sum of w passes
        (s + 1/2) W / m, W (P,) the sum of w (tree_kernels' kB summed over
        channels: the same walk). Each pick's target (a node's centre or a
        member's centroid), its normal, and its colour (w's channels over their
        sum) go to tpos, tnrm, tcol (P,m,3); a corner with no far term keeps zeros."""
        stack = np.empty(len(radius), np.int64)
        acc = np.empty(4)
        for i in range(len(p)):
            if W[i] > 0.0:
                _walk(p[i, 0], p[i, 1], p[i, 2], n[i, 0], n[i, 1], n[i, 2], emit, centroid, normal, area, diameter,
                      B, ratio, theta, centre, nrm, radius, lim, AB, pos, lo, hi, child_start, child, roots, stack,
                      W[i], m, acc, tpos[i], tnrm[i], tcol[i])

    @njit(nogil=True, cache=True)
    def tree_near_pairs(p, emit, centroid, diameter, ratio, centre, radius, lim, pos, lo, hi, child_start,
                        child, roots, off, pi, pj):
        """corner_kernels.emitter_near_pairs by the walk: only nodes that can hold a
        near member are opened; each corner's pairs sorted by emitter, as there."""
        N = len(radius)
        stack = np.empty(N, np.int64)
        for i in range(len(p)):
            k0 = off[i]
            if off[i + 1] == k0:
                continue
            k = k0
            sp = 0
            for q in range(len(roots) - 1, -1, -1):
                stack[sp] = roots[q]
                sp += 1
            while sp > 0:
                sp -= 1
                c = stack[sp]
                rx, ry, rz = centre[c, 0] - p[i, 0], centre[c, 1] - p[i, 1], centre[c, 2] - p[i, 2]
                if np.sqrt(rx * rx + ry * ry + rz * rz) - radius[c] > lim[c] * (1 + 1e-9):
                    continue
                if child_start[c + 1] > child_start[c]:
                    sp = _push_children(c, child_start, child, stack, sp)
                    continue
                for t in range(lo[c], hi[c]):
                    j = emit[pos[t]]
                    ex, ey, ez = centroid[j, 0] - p[i, 0], centroid[j, 1] - p[i, 1], centroid[j, 2] - p[i, 2]
                    lm = ratio * diameter[j]
                    if ex * ex + ey * ey + ez * ez < lm * lm:
                        pj[k] = pos[t]          # sorted below, then made element ids
                        k += 1
            pj[k0:k] = np.sort(pj[k0:k])
            for t in range(k0, k):
                pi[t] = i
                pj[t] = emit[pj[t]]

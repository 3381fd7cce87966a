"""Compiled kernels of the hierarchy's product (matrix.py `HierarchyMatrix._raw_times`),
used when numba imports (transport.kernels.AVAILABLE); matrix.py keeps the numpy
path, and both give the same sums up to their order (tests/test_solver_hierarchy_product.py).

A product is a pull (each node's monopole W and dipole M from its children), a
transfer (every cluster link both ways), a push (each node's irradiance vector H
and gradient Gr down to the leaves, then A_i n_i . H at each element) and the
element links (and the corners' search of the element links, gather.py
`_find`). In numpy the pull and push were a few array passes a tree level
and the element links six bincounts; here each is one loop. The transfer reads
the links sorted by p (`sort_cluster_links`): the p side of a run of links is
read and written once, so only the q side jumps about memory (a random order of
the 50k floor's 3.5 M links took 1.9x the time of the sorted one,
benchmarks/README.md, session 7).
Cached on disk like transport/kernels.py, each module name in its own cache
directory (kernels.py says why).
"""
from __future__ import annotations

import numpy as np

from ..transport.kernels import AVAILABLE, cache_by_module

if AVAILABLE:
    import numba
    from numba import njit

    _cache_dir_before = cache_by_module(__file__, __name__)

    @njit(nogil=True, cache=True)
    def pull(inner, child, centre, leaf, an, offset, X, W, M):
        """W, M (N,3,C), (N,3,3,C), zero on entry: at the leaves A n X and
        A X n (x) u (u the element's centroid about its leaf's centre); at the
        inner nodes (`inner`, children before parents) the sums of their
        children's, the dipoles moved to the parent's centre."""
        C = X.shape[1]
        for i in range(len(leaf)):
            f = leaf[i]
            for a in range(3):
                for c in range(C):
                    w = an[i, a] * X[i, c]
                    W[f, a, c] = w
                    for b in range(3):
                        M[f, a, b, c] = w * offset[i, b]
        for t in range(len(inner)):
            u = inner[t]
            for k in range(2):
                ch = child[u, k]
                s0 = centre[ch, 0] - centre[u, 0]
                s1 = centre[ch, 1] - centre[u, 1]
                s2 = centre[ch, 2] - centre[u, 2]
                for a in range(3):
                    for c in range(C):
                        w = W[ch, a, c]
                        W[u, a, c] += w
                        M[u, a, 0, c] += M[ch, a, 0, c] + w * s0
                        M[u, a, 1, c] += M[ch, a, 1, c] + w * s1
                        M[u, a, 2, c] += M[ch, a, 2, c] + w * s2

    @njit(nogil=True, cache=True, inline="always")
    def _field_add(k, d0, d1, d2, i4, i6, W, M, s, Hr, Gr, r):
        """Hr[r] += h and Gr[r] += g from source s along d (matrix.py `_field`),
        factored: h = -k ((a + b - tr i4) d - i4 M^T d) and g = -k (d v^T + a I)
        with v = i4 w - e d, which takes about half the arithmetic of the
        term-by-term form."""
        C = W.shape[2]
        kd0, kd1, kd2 = k * d0, k * d1, k * d2
        for c in range(C):
            w0, w1, w2 = W[s, 0, c], W[s, 1, c], W[s, 2, c]
            dW = d0 * w0 + d1 * w1 + d2 * w2
            m0 = M[s, 0, 0, c] * d0 + M[s, 1, 0, c] * d1 + M[s, 2, 0, c] * d2
            m1 = M[s, 0, 1, c] * d0 + M[s, 1, 1, c] * d1 + M[s, 2, 1, c] * d2
            m2 = M[s, 0, 2, c] * d0 + M[s, 1, 2, c] * d1 + M[s, 2, 2, c] * d2
            tr = M[s, 0, 0, c] + M[s, 1, 1, c] + M[s, 2, 2, c]
            dMd = m0 * d0 + m1 * d1 + m2 * d2
            a = dW * i4
            al = a + 4.0 * dMd * i6 - tr * i4
            ki4 = k * i4
            Hr[r, 0, c] -= kd0 * al - ki4 * m0
            Hr[r, 1, c] -= kd1 * al - ki4 * m1
            Hr[r, 2, c] -= kd2 * al - ki4 * m2
            e = 4.0 * dW * i6
            v0, v1, v2 = i4 * w0 - e * d0, i4 * w1 - e * d1, i4 * w2 - e * d2
            ka = k * a
            Gr[r, 0, 0, c] -= kd0 * v0 + ka
            Gr[r, 0, 1, c] -= kd0 * v1
            Gr[r, 0, 2, c] -= kd0 * v2
            Gr[r, 1, 0, c] -= kd1 * v0
            Gr[r, 1, 1, c] -= kd1 * v1 + ka
            Gr[r, 1, 2, c] -= kd1 * v2
            Gr[r, 2, 0, c] -= kd2 * v0
            Gr[r, 2, 1, c] -= kd2 * v1
            Gr[r, 2, 2, c] -= kd2 * v2 + ka

    @njit(nogil=True, cache=True)
    def transfer(p, q, coef, centre, W, M, H, Gr):
        """Every cluster link both ways: H[q] += h, Gr[q] += g from p along d,
        and the mirror terms at p from q along -d. Right in any order of the
        links; fast when they are sorted by p (a run's p-side sums are kept in
        a small buffer and written once). d = centre[q] - centre[p] rounded to
        float32, as links.separations gives it (and as the links once stored
        it: 12 bytes a link), so the sums are those of the stored d bit for bit."""
        C = W.shape[2]
        hp = np.zeros((1, 3, C))
        gp = np.zeros((1, 3, 3, C))
        cur = -1
        c0 = c1 = c2 = 0.0
        for l in range(len(p)):
            u = p[l]
            if u != cur:
                if cur >= 0:
                    H[cur] += hp[0]
                    Gr[cur] += gp[0]
                    hp[:] = 0.0
                    gp[:] = 0.0
                cur = u
                c0, c1, c2 = centre[u, 0], centre[u, 1], centre[u, 2]
            k = np.float64(coef[l])
            v = q[l]
            d0 = np.float64(np.float32(centre[v, 0] - c0))
            d1 = np.float64(np.float32(centre[v, 1] - c1))
            d2 = np.float64(np.float32(centre[v, 2] - c2))
            r2 = d0 * d0 + d1 * d1 + d2 * d2
            i4 = 1.0 / (r2 * r2)
            i6 = i4 / r2
            _field_add(k, d0, d1, d2, i4, i6, W, M, u, H, Gr, v)
            _field_add(k, -d0, -d1, -d2, i4, i6, W, M, v, hp, gp, 0)
        if cur >= 0:
            H[cur] += hp[0]
            Gr[cur] += gp[0]

    @njit(nogil=True, cache=True)
    def push(inner, child, centre, leaf, an, offset, H, Gr, out):
        """H and Gr down the tree (`inner` root first: each child gains its
        parent's H moved by the gradient, and its Gr), then out[i] = A_i n_i .
        (H + Gr u_i) at each element's leaf. H, Gr are changed in place."""
        C = H.shape[2]
        for t in range(len(inner)):
            u = inner[t]
            for k in range(2):
                ch = child[u, k]
                s0 = centre[ch, 0] - centre[u, 0]
                s1 = centre[ch, 1] - centre[u, 1]
                s2 = centre[ch, 2] - centre[u, 2]
                for a in range(3):
                    for c in range(C):
                        H[ch, a, c] += H[u, a, c] + (Gr[u, a, 0, c] * s0 + Gr[u, a, 1, c] * s1 + Gr[u, a, 2, c] * s2)
                        for b in range(3):
                            Gr[ch, a, b, c] += Gr[u, a, b, c]
        for i in range(len(leaf)):
            f = leaf[i]
            o0, o1, o2 = offset[i, 0], offset[i, 1], offset[i, 2]
            for c in range(C):
                acc = 0.0
                for a in range(3):
                    acc += an[i, a] * (H[f, a, c] + (Gr[f, a, 0, c] * o0 + Gr[f, a, 1, c] * o1 + Gr[f, a, 2, c] * o2))
                out[i, c] = acc

    @njit(nogil=True, cache=True)
    def element_links(a, b, g, X, out):
        """out[a] += g X[b] and out[b] += g X[a] for every element link."""
        C = X.shape[1]
        for l in range(len(a)):
            i, j = a[l], b[l]
            v = np.float64(g[l])
            for c in range(C):
                out[i, c] += v * X[j, c]
                out[j, c] += v * X[i, c]

    @njit(nogil=True, cache=True)
    def permute_rows(x, order, seen):
        """x[:] = x[order] in place (x (L,m); a 1-d array as x.reshape(L, 1)),
        by following the permutation's cycles: no copy of x (the 200k floor's
        q is 46 MB). `seen` (L,) bool, False on entry."""
        for s in range(len(order)):
            if seen[s] or order[s] == s:
                continue
            tmp = x[s].copy()
            j = s
            while True:
                seen[j] = True
                k = order[j]
                if k == s:
                    x[j] = tmp
                    break
                x[j] = x[k]
                j = k

    @njit(nogil=True, cache=True)
    def find_pairs(start, b, lo, hi, pos, found):
        """gather._find looped: for each query (lo, hi), a binary search of hi in
        lo's run b[start[lo]:start[lo + 1]] (links sorted by (a, b))."""
        for i in range(len(lo)):
            left, right = start[lo[i]], start[lo[i] + 1]
            end = right
            h = hi[i]
            while left < right:
                mid = (left + right) // 2
                if b[mid] < h:
                    left = mid + 1
                else:
                    right = mid
            pos[i] = left
            found[i] = left < end and b[left] == h

    numba.config.CACHE_DIR = _cache_dir_before

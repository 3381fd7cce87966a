"""Two-level radiosity (Cohen et al. 1986 substructuring): patches shoot, elements receive.

For scenes whose n x n matrix does not fit (the 50k target), fine elements
are grouped into coplanar patches of about `patch_size` (a 3D grid over
each plane). Element j then gathers

    B_j = E_j + rho_j * ( sum_P F_jP B_P  +  sum_{k near j} F_jk B_k )

where far patches (distance >= FAR_RATIO x (diam_j + diam_P)) act as one
uniform source (T2 kernel between element and patch, one ray), and near
patches are expanded into their elements with the full fine-level rules
(formfactor.py), so contact and shadow detail stay at element resolution.
B_P is the area-weighted mean of its elements. Memory: n x m float32 for
the far part plus the sparse near part, instead of n x n.

EXPERIMENTAL, not wired into the solver: the patch-uniform source
assumption is not accurate enough yet. Measured on the 5,188-element
Cornell box against the fine dense solution (converged, 40 Jacobi sweeps):
patch 0.05 m / far ratio 3: 1,512 patches, 5.6M near pairs, mean p-error
5.3% (p95 9.6%); far ratio 6: 20M near pairs, 1.8%; patch 0.1 m / ratio 6:
0.12% but 24M near pairs of 27M (no saving). With the exact fine F summed
per patch and the same uniform-source sweep the error stays (2.7% at 1,248
elements), so it is the assumption, not the kernel: a far patch seen
partly in shadow (or a patch straddling a shadow edge) is not a uniform
source for every receiver. Diagnosed at 1,248 elements (patch 0.1 m): far
patches carry 7.7% of a gather, and one gather over B* is off by +0.37% of
the total (signed: too much light; same with the exact fine F summed per
patch), which multiple bounces amplify by ~1/(1 - rho). A first-moment
term (kernel gradient x the B-weighted offset along the patch axes) did not
reduce it (tried: 5.37% instead of 5.34% at 5k), so the variation is not
linear across patches (shadow edges, partly hidden patches). Next step: visibility-weighted B_P per
receiver cluster (hierarchical radiosity with links refined on
B-variation x F), or patches split along shadow edges.
"""
from __future__ import annotations

import time

import numpy as np

from .formfactor import FormFactors
from .geometry import t2_kernel

FAR_RATIO = 3.0
BLOCK_PAIRS = 1 << 17


def make_patches(el, patch_size):
    """Patch id per element: same plane (normal, offset) and same grid cube."""
    nq = np.rint(el.normal * 1e4).astype(np.int64)
    off = np.rint(np.einsum("ij,ij->i", el.normal, el.centroid) / (1e-5 * el.diagonal)).astype(np.int64)
    cube = np.floor(el.centroid / patch_size).astype(np.int64)
    key = np.concatenate([nq, off[:, None], cube, el.back[:, None].astype(np.int64)], axis=1)
    _, pid = np.unique(key, axis=0, return_inverse=True)
    return pid.reshape(-1)


class TwoLevel:
    def __init__(self, elements, visibility, patch_size, ff: FormFactors | None = None):
        t0 = time.perf_counter()
        self.el = e = elements
        self.vis = visibility
        self.ff = ff or FormFactors(e, visibility, cache_memory_mb=0, prefetch="never")
        self.pid = pid = make_patches(e, patch_size)
        self.m = m = int(pid.max()) + 1
        A = e.area
        self.PA = PA = np.bincount(pid, A, m)
        pc = np.stack([np.bincount(pid, A * e.centroid[:, c], m) for c in range(3)], 1) / PA[:, None]
        pn = np.stack([np.bincount(pid, A * e.normal[:, c], m) for c in range(3)], 1)
        pn /= np.linalg.norm(pn, axis=1, keepdims=True)
        # patch covariance = mean member covariance + spread of member centroids
        s = self.ff._s
        C = np.einsum("nki,nkj->nij", s, s) + np.einsum("ni,nj->nij", e.centroid - pc[pid], e.centroid - pc[pid])
        PC = np.zeros((m, 3, 3))
        np.add.at(PC, pid, A[:, None, None] * C)
        PC /= PA[:, None, None]
        ev, vec = np.linalg.eigh(PC)
        ps = np.stack([vec[:, :, 2] * np.sqrt(np.maximum(ev[:, 2], 0))[:, None],
                       vec[:, :, 1] * np.sqrt(np.maximum(ev[:, 1], 0))[:, None]], 1)
        reach = np.linalg.norm(e.centroid - pc[pid], axis=1) + 0.5 * e.diameter
        pd = np.zeros(m)
        np.maximum.at(pd, pid, reach)
        pd *= 2
        openf = np.bincount(pid, A * self.ff.open_frac, m) / PA
        centre = 0.5 * (e.centroid.min(0) + e.centroid.max(0))
        self._pf = np.ascontiguousarray(np.array(
            [*(pc - centre).T, *pn.T, *ps[:, 0].T, *ps[:, 1].T, (ps ** 2).sum((1, 2)), PA * openf, pd], np.float32))
        self._prp = np.ascontiguousarray((pc + visibility.eps * pn).astype(np.float32))
        self.members = np.argsort(pid, kind="stable")
        self.starts = np.searchsorted(pid[self.members], np.arange(m + 1))
        self.setup_seconds = time.perf_counter() - t0
        self.Ffar = None
        self.near = None

    def compute(self):
        """The far matrix F_jP (n x m float32) and the sparse near F_jk, on the ray threads."""
        t0 = time.perf_counter()
        n, m = self.el.n, self.m
        F = np.zeros((n, m), np.float32)
        rows = max(1, BLOCK_PAIRS // max(1, m))
        blocks = [(lo, min(n, lo + rows)) for lo in range(0, n, rows)]
        near_parts = []

        def work(b):
            lo, hi = b
            fa = self.ff._f[:, lo:hi, None]
            fb = self._pf[:, None, :]
            with np.errstate(all="ignore"):
                val, d2, al, be = t2_kernel(
                    (fb[0] - fa[0], fb[1] - fa[1], fb[2] - fa[2]), fa[3:6], fb[3:6],
                    ((fa[6], fa[7], fa[8]), (fa[9], fa[10], fa[11])), ((fb[6], fb[7], fb[8]), (fb[9], fb[10], fb[11])),
                    fa[12], fb[12])
            val = val * fb[13] * (self.ff.open_frac[lo:hi, None].astype(np.float32))   # F_jP = G_jP / A_j
            span = fa[14] + fb[14]
            nearm = d2 < np.float32(FAR_RATIO ** 2) * span * span
            live = (al > 0) & (be > 0) & ~nearm
            val[~live] = 0
            idx = np.flatnonzero(live)
            if len(idx):
                r, c = np.divmod(idx, m)
                o = self.ff._rp[lo + r]
                free = self.vis.segments_free(o, self._prp[c] - o)
                val.reshape(-1)[idx[~free]] = 0
            F[lo:hi] = val
            r, c = np.nonzero(nearm)
            near_parts.append((lo + r, c))

        self.vis.map(work, blocks)
        # near: expand (j, P) into (j, k in P)
        j = np.concatenate([p[0] for p in near_parts])
        P = np.concatenate([p[1] for p in near_parts])
        cnt = self.starts[P + 1] - self.starts[P]
        jj = np.repeat(j, cnt)
        off = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        kk = self.members[np.repeat(self.starts[P], cnt) + off]
        keep = jj != kk
        jj, kk = jj[keep], kk[keep]
        self.near_pairs = len(jj)
        parts = np.array_split(np.arange(len(jj)), max(1, len(jj) // 200_000))

        def work_near(idx):
            a = np.minimum(jj[idx], kk[idx])[None, :]
            b = np.maximum(jj[idx], kk[idx])[None, :]
            return self.ff._pairs(a, b, self.ff._f[:, None, a[0]], self.ff._f[:, None, b[0]])[0]

        g = np.concatenate(self.vis.map(work_near, parts)) if len(jj) else np.zeros(0, np.float32)
        order = np.argsort(jj, kind="stable")
        jj, kk, v = jj[order], kk[order], (g[order] / self.el.area[jj[order]]).astype(np.float32)
        nz = v != 0
        self.near = (jj[nz], kk[nz], v[nz])
        self.Ffar = F
        self.seconds = time.perf_counter() - t0
        return self

    def _near_mv(self, B):
        j, k, v = self.near
        out = np.zeros_like(B)
        if len(j):   # rows sorted by j: one reduceat, no Python loop
            starts = np.flatnonzero(np.r_[True, j[1:] != j[:-1]])
            out[j[starts]] = np.add.reduceat(v[:, None] * B[k], starts, axis=0)
        return out

    def sweep(self, B, E, rho):
        """One Jacobi sweep of the two-level system."""
        BP = np.stack([np.bincount(self.pid, self.el.area * B[:, c], self.m) for c in range(B.shape[1])], 1) / self.PA[:, None]
        far = (self.Ffar @ BP.astype(np.float32)).astype(np.float64)
        return E + rho * (far + self._near_mv(B))

    def row_sums(self):
        j, _, v = self.near
        return self.Ffar.sum(1, dtype=np.float64) + np.bincount(j, v, self.el.n)

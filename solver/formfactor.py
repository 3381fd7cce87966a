"""Form-factor rows on demand, symmetric by construction, with a row cache.

A row holds the geometric throughput G_ij = A_i F_ij, which is symmetric, so
F_ij = G_ij / A_i and F_ji = G_ij / A_j come from the same numbers (exact
reciprocity) and one set of rays serves both directions.

G_ij is computed by a rule that depends only on the pair, never on which row
asked for it: the element with the smaller area (ties: smaller index) is the
"source", integrated with a quadrature whose order grows as the pair gets
closer; the other is the "receiver", integrated exactly with Lambert's contour
formula (clipped to the source point's hemisphere). Visibility is one ray per
source quadrature point. Far pairs use the point-to-point kernel.
"""
from __future__ import annotations

import time
from collections import OrderedDict

import numpy as np

from .geometry import point_triangles_factor, subtriangle_points

# Tiers by distance / (diameter_i + diameter_j): (upper bound, quadrature level).
# Level L puts L^2 points on each source triangle (and 4 L^2 for the
# extrapolation partner); beyond the last tier, the point-to-point kernel.
TIERS = ((0.3, 3), (1.0, 2), (6.0, 1))


class FormFactors:
    def __init__(self, elements, visibility, cache_memory_mb: float = 1024.0):
        self.el = elements
        self.vis = visibility
        e = elements
        self.n = e.n
        self.cache = OrderedDict()
        self.cache_limit = int(cache_memory_mb * 2**20 // max(1, 4 * self.n))
        self.rows_computed = 0
        self.seconds = 0.0
        # plane offsets for culling pairs that cannot see each other
        pts = e.tris.reshape(self.n, 6, 3)
        self._pts = pts
        self._plane_d = np.einsum("ij,ij->i", e.normal, e.centroid)

    # ------------------------------------------------------------------ rows
    def row(self, i: int) -> np.ndarray:
        """G_i. as float64 (n,)."""
        r = self.cache.get(i)
        if r is not None:
            self.cache.move_to_end(i)
            return r.astype(np.float64)
        t0 = time.perf_counter()
        g = self._compute_row(i)
        self.seconds += time.perf_counter() - t0
        self.rows_computed += 1
        if self.cache_limit > 0:
            self.cache[i] = g.astype(np.float32)
            if len(self.cache) > self.cache_limit:
                self.cache.popitem(last=False)
        return g

    def dense(self) -> np.ndarray:
        """The whole G matrix (n,n); for the exact solve and tests."""
        return np.stack([self.row(i) for i in range(self.n)])

    # ----------------------------------------------------------- internals
    def _candidates(self, i):
        """Pairs (i, j) where each element has some part in front of the other."""
        e = self.el
        eps = 1e-9 * e.diagonal
        # j in front of i: some vertex of j above i's plane, and vice versa
        dj = np.einsum("jkc,c->jk", self._pts, e.normal[i]) - self._plane_d[i]
        di = np.einsum("kc,jc->jk", self._pts[i], e.normal) - self._plane_d[:, None]
        ok = (dj.max(1) > eps) & (di.max(1) > eps)
        ok[i] = False
        return np.flatnonzero(ok)

    def _compute_row(self, i):
        e = self.el
        n = self.n
        g = np.zeros(n)
        js = self._candidates(i)
        if len(js) == 0:
            return g
        d = np.linalg.norm(e.centroid[js] - e.centroid[i], axis=1)
        ratio = d / (e.diameter[js] + e.diameter[i])
        # source = smaller area; ties broken by index so the rule is symmetric
        i_src = (e.area[i] < e.area[js]) | ((e.area[i] == e.area[js]) & (i < js))
        lo = 0.0
        for hi, level in TIERS:
            sel = (ratio >= lo) & (ratio < hi)
            lo = hi
            if sel.any():
                for src_is_i in (True, False):
                    m = sel & (i_src == src_is_i)
                    if m.any():
                        jj = js[m]
                        src = np.full(len(jj), i) if src_is_i else jj
                        dst = jj if src_is_i else np.full(len(jj), i)
                        g[jj] = self._quadrature(src, dst, level)
        far = ratio >= lo
        if far.any():
            g[js[far]] = self._point_to_point(np.full(int(far.sum()), i), js[far])
        return g

    def _unoccluded(self, src, dst, level):
        """Quadrature points, weights and point-to-receiver factors at `level`."""
        e = self.el
        pts, w = subtriangle_points(e.tris[src], level)        # (P,2,s,3), (P,2,s)
        w = w * e.tri_weight[src][:, :, None]
        P = len(src)
        pts = pts.reshape(P, -1, 3)
        w = w.reshape(P, -1)
        S = pts.shape[1]
        nrm = np.broadcast_to(e.normal[src][:, None, :], pts.shape)
        rec = e.tris[dst]                                       # (P,2,3,3)
        f = point_triangles_factor(pts[:, :, None, :].repeat(2, 2),
                                   nrm[:, :, None, :].repeat(2, 2),
                                   np.broadcast_to(rec[:, None], (P, S, 2, 3, 3)))
        f = (f * e.tri_weight[dst][:, None, :]).sum(-1)         # (P,S)
        return pts, nrm, w, f

    def _quadrature(self, src, dst, level):
        """G for pairs (src, dst): Richardson-extrapolated quadrature times visibility.

        The midpoint rule on the source converges as 1/L^2 (slowly next to a
        shared edge, where the integrand has a log singularity), so levels L
        and 2L are combined as (4 G_2L - G_L) / 3: on unit squares this gives
        the catalogue values to 1e-5 where L=8 alone is off by 4e-4, and closed
        rooms get row sums of 1 to that order. Visibility is the F-weighted
        fraction of free rays from the level-L points, applied to the
        extrapolated unoccluded value so it stays within [0, G].
        """
        e = self.el
        pts, nrm, w, f = self._unoccluded(src, dst, level)
        _, _, w2, f2 = self._unoccluded(src, dst, 2 * level)
        g_lo = (f * w).sum(1)
        g_hi = (f2 * w2).sum(1)
        g = np.maximum((4 * g_hi - g_lo) / 3, 0.0)
        # visibility: each source point to a receiver point (cycling over the
        # receiver's own split, real triangles only)
        P, S = f.shape
        rp, _ = subtriangle_points(e.tris[dst], max(level, 2))  # (P,2,r,3)
        rw = e.tri_weight[dst][:, :, None] * np.ones(rp.shape[2])
        rp = rp.reshape(P, -1, 3)
        rw = rw.reshape(P, -1)
        order = np.argsort(-rw, axis=1, kind="stable")
        nreal = (rw > 0).sum(1)
        k = np.arange(S)[None, :] % nreal[:, None]
        q = np.take_along_axis(rp, np.take_along_axis(order, k, 1)[..., None], 1)
        live = (f > 0) & (w > 0)
        vis = np.zeros_like(f)
        if live.any():
            vis[live] = self.vis.visible(pts[live], nrm[live], q[live],
                                         np.broadcast_to(e.normal[dst][:, None, :], q.shape)[live])
        fw = f * w
        tot = fw.sum(1)
        frac = np.where(tot > 0, (fw * vis).sum(1) / np.where(tot > 0, tot, 1), 0.0)
        return g * frac

    def _point_to_point(self, a, b):
        e = self.el
        a, b = np.minimum(a, b), np.maximum(a, b)   # the same ray whichever row asks
        r = e.centroid[b] - e.centroid[a]
        d2 = np.einsum("ij,ij->i", r, r)
        ca = np.einsum("ij,ij->i", r, e.normal[a])
        cb = -np.einsum("ij,ij->i", r, e.normal[b])
        k = np.clip(ca, 0, None) * np.clip(cb, 0, None) / (np.pi * d2 * d2)
        live = k > 0
        vis = np.zeros(len(a))
        if live.any():
            vis[live] = self.vis.visible(e.centroid[a][live], e.normal[a][live],
                                         e.centroid[b][live], e.normal[b][live])
        return e.area[a] * e.area[b] * k * vis

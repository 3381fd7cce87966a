"""Form factors: rows on demand or the whole matrix in blocks, exactly symmetric.

A row holds the geometric throughput G_ij = A_i F_ij, which is symmetric, so
F_ij = G_ij / A_i and F_ji = G_ij / A_j come from the same numbers (exact
reciprocity) and one ray serves both directions.

Every pair (a, b) is evaluated in a canonical orientation (a < b) by a rule
that depends only on the pair, so a row computed alone and the same pair
seen from the other row give bit-identical values. Tiers by the distance
ratio d / (diam_a + diam_b):
  < 1.5  near field (nearfield.py): Richardson quadrature, several rays;
  < 3    mid kernel P16: 16 sigma-point pairs between the two elements;
  >= 3   T2: point kernel with its covariance correction, in float32 over
         whole blocks of pairs (the vast majority; the tiers' shares
         are in benchmarks/README.md).
Mid and far pairs get one centre-to-centre ray (float32, built in bulk,
pairs facing away culled without a ray). See analytic.py for the error of
each kernel.

Speed comes from working on blocks of rows x columns (~10^5 pairs a call),
each one compiled pass (kernels.py: tiers, kernels, rays; numpy when numba is
missing) and one Embree call, with blocks run on the visibility pool's
threads (numba, numpy and Embree all release the GIL). Rays are traced
against the occlusion mesh (geometry/occluders.py). The whole matrix is float32 n x n,
or float16 upper-triangle tiles (packed.py) when only those fit.
"""
from __future__ import annotations

import time
from collections import OrderedDict

import numpy as np

from ..geometry.emitter_split import CLOSE, lit_gap, near_pairs
from ..geometry.visibility import quantise
from ..iterate.rows import Rows
from . import fields, kernels
from .analytic import p16_kernel, sigma_vectors, t2_kernel
from .nearfield import NEAR_RATIO, facing, near_G, outlines
from .packed import TILE, PackedMatrix, packed_bytes

EMITTER_RAYS = 4          # extra rays per mid/far pair that involves an emitter (kernels.py has 4 built in)
MID_RATIO = 3.0          # below: the mid kernel; at and above: T2
COVER_PROBE = 0.05       # probe length / element diameter: contact occluders only
BLOCK_PAIRS = 1 << 17    # pairs per block: arrays of 0.5 MB stay in L2
MIRROR_TILE = 256        # square tiles of the mirror pass (a few hundred pages each)
_MID_CHUNK = 4096         # pairs per numpy P16 call


class FormFactors(Rows):
    """G rows with a cache under `cache_memory_mb`.

    prefetch: "auto" computes the whole matrix in blocks on the first row
    request when it fits the budget (every method then reads rows for free),
    "never" keeps to rows on demand (LRU cache of float32 rows). The solver
    takes the whole matrix into its own storage (dense.py, packed.py) when it
    fits; this class then serves the rows the iteration never reads (incident
    light at black elements) and the LRU rows when nothing fits.
    """

    def __init__(self, elements, visibility, cache_memory_mb: float = 1024.0, prefetch: str = "auto"):
        self.el = e = elements
        self.vis = visibility
        self.n = n = e.n
        self.budget = int(cache_memory_mb * 2**20)
        self.cache = OrderedDict()
        self.cache_limit = int(self.budget // max(1, 4 * n))
        self.prefetch = prefetch
        self.jit = kernels.AVAILABLE and EMITTER_RAYS == 4
        self.rows_computed = 0
        self.seconds = 0.0
        self.pairs = {"near": 0, "mid": 0, "far": 0}
        self._dense = None
        self.G_row_sums = None     # sum_j G_ij (float64) of the last whole matrix, when the kernels give it
        self.near_pairs = None     # (a, b) facing near-field pairs of the last whole matrix (corners.py)
        # float32 fields for the far kernel, coordinates centred on the scene
        # so float32 keeps its precision wherever the scene sits
        centre = 0.5 * (e.centroid.min(0) + e.centroid.max(0)) if n else np.zeros(3)
        s = sigma_vectors(e.tris, e.tri_weight, e.centroid, e.area) if n else np.zeros((0, 2, 3))
        self._s = s
        self._cover(s)
        self._area_open = e.area * self.open_frac
        # Centred centroids and normals on the local grid (visibility.quantise):
        # float64 noise of the scaled input would survive in float32 next to 0
        # and decide pairs at the horizon (a centroid exactly in the other's
        # plane, al = 0) differently at each scale.
        # The fields are in that local frame too (lengths over the diagonal), so
        # the float32 kernels take every decision (facing, tiers at exactly 1.5
        # or 3 diameters on a regular grid) on the same numbers at every scale;
        # their G comes out in local units and is scaled back by unit^2.
        unit = visibility.unit
        self._u2 = np.float32(unit * unit)
        self._cl = quantise((e.centroid - centre) / unit)          # float64, for the near tiers' ratio
        self._dl = quantise(e.diameter / unit)
        self._f = fields.pack(self._cl, quantise(e.normal), quantise(s / unit),
                              quantise(self._area_open / (unit * unit)), self._dl)
        self._pts = e.tris.reshape(n, 6, 3)
        self._outline = outlines(e) if n else None
        self._plane_d = np.einsum("ij,ij->i", e.normal, e.centroid)

    def _cover(self, s):
        """Open fraction and ray origin of each element, for mid and far pairs.

        Geometry lying on an element (a block standing on a floor element, a
        lamp 0.1 mm under a ceiling element) hides part of it from the whole
        room, which one centre-to-centre ray cannot see: measured on the
        Cornell box, such elements had row sums up to 1.25. Five points
        (centroid, sigma points) each test a short ray along the normal; the
        covered fraction sees nothing beyond the near field, so mid/far G is
        scaled by open_a * open_b (symmetric), and rays start from the first
        open point.
        """
        e, vis = self.el, self.vis
        n = self.n
        h = np.sqrt(2.0)
        pts = np.concatenate([e.centroid[:, None], e.centroid[:, None] + h * s, e.centroid[:, None] - h * s], axis=1)
        P = pts.reshape(-1, 3)
        N = np.repeat(e.normal, 5, axis=0)
        # rays in Embree's local frame (visibility.py), rounded to float32 last
        L = np.repeat(COVER_PROBE * e.diameter / vis.unit, 5)
        N = quantise(N)
        o = np.ascontiguousarray(quantise(vis.local(P) + vis.eps_local * N).astype(np.float32))
        d = np.ascontiguousarray(quantise(L[:, None] * N).astype(np.float32))
        free = vis.segments_free(o, d).reshape(n, 5) if n else np.zeros((0, 5), bool)
        self.open_frac = free.mean(1)
        first = np.where(free.any(1), np.argmax(free, axis=1), 0)
        origin = pts[np.arange(n), first]
        # ray end points: eps off each surface, in Embree's local frame
        nq = quantise(e.normal)
        self._rp = np.ascontiguousarray(quantise(vis.local(origin) + vis.eps_local * nq).astype(np.float32))
        # Pairs with an emitter carry the direct light, where one centre ray
        # per pair shows most: a lamp kept as one element had its form factor
        # to the floor 6% high (penumbra behind the block all "visible"). Such
        # pairs get EMITTER_RAYS rays between sigma points on both elements.
        self._emit = (e.emission.max(1) > 0) | lit_gap(e)
        self._sig_pts = quantise(
            vis.local(np.concatenate([e.centroid[:, None] + h * s, e.centroid[:, None] - h * s], axis=1))
            + vis.eps_local * nq[:, None, :])                      # (n,4,3), eps off the surface, local frame

    # ------------------------------------------------------------ public
    def fits_dense(self) -> bool:
        return 4 * self.n * self.n <= self.budget

    def fits_packed(self) -> bool:
        """The float16 upper-triangle tiles (packed.py) fit the budget."""
        return packed_bytes(self.n) <= self.budget

    def packed(self) -> PackedMatrix:
        """The whole matrix as float16 tiles of its upper triangle (packed.py)."""
        t0 = time.perf_counter()
        n, T = self.n, TILE
        P = PackedMatrix(n, self.el.area, T)
        P.map = self.vis.map
        work = [(r0, c0) for r0 in range(0, n, T) for c0 in range(r0, n, 2 * T)]
        near = []

        def block(w):
            r0, c0 = w
            rows = np.arange(r0, min(n, r0 + T))
            cols = np.arange(c0, min(n, c0 + 2 * T))
            if self.jit:
                buf = self._pairs_jit(rows, cols, near)
            else:
                ia, ib = rows[:, None], cols[None, :]
                buf = self._pairs(ia, ib, self._f[:, rows, None], self._f[:, None, cols], ib > ia, near)
            P.put_block(r0, c0, buf.astype(np.float32, copy=False))

        self.vis.map(block, work)
        if near:
            a = np.concatenate([x[0] for x in near])
            b = np.concatenate([x[1] for x in near])
            self.near_pairs = (a, b)
            parts = np.array_split(np.arange(len(a)), max(1, min(4 * self.vis.threads, len(a) // 2000)))
            self.vis.map(lambda idx: P.put_pairs(a[idx], b[idx], self._near(a[idx], b[idx])), parts)
        self.rows_computed += n
        self.seconds += time.perf_counter() - t0
        return P

    def row(self, i: int) -> np.ndarray:
        """G_i. as float64 (n,)."""
        if self._dense is None and self.prefetch == "auto" and self.n > 1 and self.fits_dense():
            self.precompute()
        if self._dense is not None:
            return self._dense[i].astype(np.float64)
        r = self.cache.get(i)
        if r is not None:
            self.cache.move_to_end(i)
            return r.astype(np.float64)
        t0 = time.perf_counter()
        g = self._row(int(i))
        self.seconds += time.perf_counter() - t0
        self.rows_computed += 1
        if self.cache_limit > 0:
            self.cache[i] = g.astype(np.float32)
            if len(self.cache) > self.cache_limit:
                self.cache.popitem(last=False)
        return g

    def precompute(self):
        """Compute the whole matrix into the cache (it must fit the budget)."""
        if self._dense is None:
            t0 = time.perf_counter()
            self._dense = self._compute_dense()
            self.rows_computed += self.n
            self.seconds += time.perf_counter() - t0
        return self._dense

    def dense(self) -> np.ndarray:
        """The whole G matrix (n,n) float64; kept as the cache when it fits."""
        if self._dense is not None:
            return self._dense.astype(np.float64)
        t0 = time.perf_counter()
        G = self._compute_dense()
        self.seconds += time.perf_counter() - t0
        self.rows_computed += self.n
        if self.fits_dense() and self.budget > 0:
            self._dense = G
        return G.astype(np.float64)

    def release_whole(self):
        """The caller took the whole matrix: forget it here and stay with rows on demand."""
        self._dense = None
        self.cache = OrderedDict()
        self.prefetch = "never"

    @property
    def rows_cached(self) -> int:
        return self.n if self._dense is not None else len(self.cache)

    def exercise_kernels(self):
        """Run every compiled kernel once with each output layout (solver.warm_up)."""
        G = self._compute_dense()
        self.row(0)                                                     # rows: contiguous outputs
        self._pairs_jit(np.arange(8, 16), np.arange(8, self.n), [], out=G[8:16, 8:])   # strided ones

    # --------------------------------------------------------- internals
    def _compute_dense(self) -> np.ndarray:
        """Upper triangle in blocks of rows (one ray per pair), then mirrored."""
        n = self.n
        G = np.zeros((n, n), np.float32)
        blocks, i0 = [], 0
        while i0 < n:
            rows = max(1, min(n - i0, BLOCK_PAIRS // max(1, n - i0)))
            blocks.append((i0, i0 + rows))
            i0 += rows
        # biggest blocks first keeps both threads busy to the end
        blocks.sort(key=lambda b: -(b[1] - b[0]) * (n - b[0]))

        near = []   # near pairs of all blocks, done together: fewer, fuller numpy batches

        def work(b):
            lo, hi = b
            ia = np.arange(lo, hi)[:, None]
            ib = np.arange(lo, n)[None, :]
            if self.jit:
                self._pairs_jit(ia[:, 0], ib[0], near, out=G[lo:hi, lo:])
            else:
                G[lo:hi, lo:] = self._pairs(ia, ib, self._f[:, lo:hi, None], self._f[:, None, lo:], ib > ia, near)

        self.vis.map(work, blocks)
        if near:
            a = np.concatenate([x[0] for x in near])
            b = np.concatenate([x[1] for x in near])
            self.near_pairs = (a, b)
            parts = np.array_split(np.arange(len(a)), max(1, min(4 * self.vis.threads, len(a) // 2000)))

            def work_near(idx):
                G[a[idx], b[idx]] = self._near(a[idx], b[idx])

            self.vis.map(work_near, parts)
        if self.jit:
            T = MIRROR_TILE
            nt = -(-n // T)
            # tile rows near the top carry the most tiles: split by tile count
            work_per = np.arange(nt, 0, -1).cumsum()
            cut = int(np.searchsorted(work_per, work_per[-1] / 2)) + 1 if nt > 1 else nt
            parts = [(0, cut), (cut, nt)] if self.vis.threads > 1 else [(0, nt)]
            parts = [p for p in parts if p[1] > p[0]]
            sums = [np.zeros(n) for _ in parts]
            self.vis.map(lambda k: kernels.mirror_tiles(G, parts[k][0], parts[k][1], T, sums[k]), range(len(parts)))
            self.G_row_sums = np.sum(sums, axis=0)
            return G

        def mirror(b):   # blocks write disjoint rows; numpy copies release the GIL
            lo, hi = b
            G[lo:hi, :lo] = G[:lo, lo:hi].T
            D = G[lo:hi, lo:hi]
            D += D.T.copy()

        self.vis.map(mirror, blocks)
        return G

    def _row(self, i):
        g = np.zeros(self.n)
        if i + 1 < self.n:   # pairs (i, j > i): i is the canonical a
            ib = np.arange(i + 1, self.n)[None, :]
            if self.jit:
                g[i + 1:] = self._pairs_jit(np.array([i]), ib[0])[0]
            else:
                g[i + 1:] = self._pairs(np.array([[i]]), ib, self._f[:, i:i + 1, None], self._f[:, None, i + 1:])[0]
        if i > 0:            # pairs (j < i, i): j is the canonical a
            ia = np.arange(i)[None, :]
            if self.jit:
                g[:i] = self._pairs_jit(ia[0], np.array([i]))[:, 0]
            else:
                g[:i] = self._pairs(ia, np.array([[i]]), self._f[:, None, :i], self._f[:, i:i + 1, None])[0]
        return g

    def _pairs_jit(self, rows, cols, defer=None, out=None):
        """`_pairs` for rows x cols (cols a contiguous range), tiers and rays from one compiled pass."""
        R, C = len(rows), len(cols)
        val = np.empty((R, C), np.float32) if out is None else out
        live = np.empty(R * C, np.int64)
        mid = np.empty(R * C, np.uint8)
        near = np.empty(R * C, np.int64)
        o = np.empty((R * C, 3), np.float32)
        d = np.empty((R * C, 3), np.float32)
        ne_max = int(self._emit[rows].sum()) * C + R * int(self._emit[cols].sum())
        em_k = np.empty(ne_max, np.int64)
        oe = np.empty((4 * ne_max, 3), np.float32)
        de = np.empty((4 * ne_max, 3), np.float32)
        nl, nn, ne = kernels.classify_pairs(self._f, rows.astype(np.int64), int(cols[0]), C, self._rp,
                                        np.float32(NEAR_RATIO ** 2), np.float32(MID_RATIO ** 2),
                                        val, live, mid, near, o, d, self._emit, self._sig_pts, em_k, oe, de)
        if nl:
            free = self.vis.segments_free(o[:nl], d[:nl]).astype(np.float32)
            free_e = self.vis.segments_free(oe[:4 * ne], de[:4 * ne]).astype(np.float64)
            r, c = np.divmod(live[em_k[:ne]], C)
            valid_e = self._sigma_rays_valid(rows[r], cols[c], de[:4 * ne])
            kernels.apply_visibility(val, live[:nl], free, em_k[:ne], free_e, valid_e)
            nmid = int(np.count_nonzero(mid[:nl]))
            self.pairs["far"] += nl - nmid
            self.pairs["mid"] += nmid
        val *= self._u2                       # local units -> world (near pairs come after, in world)
        if nn:
            r, c = np.divmod(near[:nn], C)
            if defer is None:
                self._near_pairs(val.reshape(-1), near[:nn], rows[r], cols[c], None)
            else:
                self._near_pairs(None, None, rows[r], cols[c], defer)
        return val

    def _finish_live(self, flat, idx, a, b, free, mid):
        """numpy path: scale live pairs by their visibility; emitter pairs get more rays, mid pairs P16."""
        em = np.flatnonzero(self._emit[a] | self._emit[b])
        if len(em):
            vf, nv = self._fraction_free(a[em], b[em])
            free[em] = (free[em] + vf) / (1 + nv)
        m = np.flatnonzero(mid & (free > 0))
        if len(m):
            flat[idx[m]] = self._mid(a[m], b[m])
        flat[idx] *= free
        nmid = int(mid.sum())
        self.pairs["far"] += len(idx) - nmid
        self.pairs["mid"] += nmid

    def _near_pairs(self, flat, nidx, a, b, defer):
        ok = facing(self.el, self._pts, self._plane_d, a, b)
        if ok.any():
            a, b = a[ok], b[ok]
            self.pairs["near"] += len(a)
            if defer is not None:   # batched later with every block's near pairs
                defer.append((a, b))
            else:
                flat[nidx[ok]] = self._near(a, b)

    def _pairs(self, ia, ib, fa, fb, mask=None, defer=None):
        """G (float32) for the broadcast pairs ia x ib, all with a < b where mask."""
        # the rows in fields.py order
        cxa, cya, cza, nxa, nya, nza, s1xa, s1ya, s1za, s2xa, s2ya, s2za, qa, Aa, Da = fa
        cxb, cyb, czb, nxb, nyb, nzb, s1xb, s1yb, s1zb, s2xb, s2yb, s2zb, qb, Ab, Db = fb
        with np.errstate(all="ignore"):  # coincident centroids (two-sided faces): masked below
            val, d2, al, be = t2_kernel((cxb - cxa, cyb - cya, czb - cza), (nxa, nya, nza), (nxb, nyb, nzb),
                                        ((s1xa, s1ya, s1za), (s2xa, s2ya, s2za)),
                                        ((s1xb, s1yb, s1zb), (s2xb, s2yb, s2zb)), qa, qb)
            val = val * (Aa * Ab) * self._u2     # local fields -> world units
        span2 = (Da + Db) * (Da + Db)
        near = d2 < np.float32(NEAR_RATIO ** 2) * span2
        live = (al > 0) & (be > 0) & ~near
        if mask is not None:
            near &= mask
            live &= mask
        val[~live] = 0
        flat = val.reshape(-1)
        idx = np.flatnonzero(live)
        if len(idx):
            r, c = np.unravel_index(idx, val.shape)
            a, b = _take(ia, r, c), _take(ib, r, c)
            o = self._rp[a]
            free = self.vis.segments_free(o, self._rp[b] - o).astype(np.float32)
            mid = (d2 < np.float32(MID_RATIO ** 2) * span2).reshape(-1)[idx]
            self._finish_live(flat, idx, a, b, free, mid)
        nidx = np.flatnonzero(near)
        if len(nidx):
            r, c = np.unravel_index(nidx, val.shape)
            self._near_pairs(flat, nidx, _take(ia, r, c), _take(ib, r, c), defer)
        return val

    def _sigma_rays_valid(self, a, b, d):
        """(4P,) 1.0 where sigma ray d (4 per pair (a, b), a's point to b's) joins
        points in front of each other, else 0.0. A pair that straddles the
        other's plane (a lamp over a block's face) has sigma points behind it:
        their rays only test the element's own solid (the faces a lamp
        straddles lost 4% of it on the user box, issue 11), so they do not count."""
        na = np.repeat(self.el.normal[a], 4, axis=0)
        nb = np.repeat(self.el.normal[b], 4, axis=0)
        d = np.asarray(d, np.float64)
        return ((np.einsum("ij,ij->i", d, na) > 0) & (np.einsum("ij,ij->i", d, nb) < 0)).astype(np.float64)

    def _fraction_free(self, a, b):
        """(free, counted) sums over the EMITTER_RAYS segments between sigma points
        of a and b that join points in front of each other (_sigma_rays_valid)."""
        k = np.arange(EMITTER_RAYS)
        p = self._sig_pts[a][:, k % 4].reshape(-1, 3)
        q = self._sig_pts[b][:, (k + 1) % 4].reshape(-1, 3)      # shifted: not mirror images
        o = np.ascontiguousarray(p, np.float32)
        d = np.ascontiguousarray(q - p, np.float32)
        free = self.vis.segments_free(o, d)
        if EMITTER_RAYS == 4:
            ok = self._sigma_rays_valid(a, b, d)
        else:
            ok = np.ones(len(d))
        return (free * ok).reshape(len(a), -1).sum(1), ok.reshape(len(a), -1).sum(1)

    def _near(self, a, b):
        # the ratio from the local fields: the same number at every scale
        ratio = np.linalg.norm(self._cl[b] - self._cl[a], axis=1) / (self._dl[a] + self._dl[b])
        return near_G(self.el, self.vis, a, b, ratio, self._s, self._outline)

    def _mid(self, a, b):
        """Mid-tier G for canonical pairs (a, b): source = smaller area (ties: a)."""
        e = self.el
        a_src = e.area[a] <= e.area[b]
        src = np.where(a_src, a, b)
        dst = np.where(a_src, b, a)
        out = np.empty(len(a))
        for c in range(0, len(a), _MID_CHUNK):
            s, d = src[c:c + _MID_CHUNK], dst[c:c + _MID_CHUNK]
            out[c:c + _MID_CHUNK] = self._area_open[s] * self._area_open[d] * p16_kernel(
                e.centroid[s], e.normal[s], self._s[s], e.centroid[d], e.normal[d], self._s[d])
        return out

def _take(x, r, c):
    """x[r, c] for a (B,1), (1,m) or (B,m) index array broadcast over the block."""
    return np.broadcast_to(x[r if x.shape[0] > 1 else 0, c if x.shape[1] > 1 else 0], r.shape)

"""The whole form-factor matrix in memory as one dense array.

G is float32 from the form-factor pass (4 n^2 bytes: 20,000 elements in
1.6 GB) or float64 (the exact solve, tests); every product with it
accumulates in float64. The closure scaling and the row-sum cap rewrite it
in place, so no second n x n copy is ever made.
"""
from __future__ import annotations

import numpy as np

from ..iterate.rows import Rows
from ..iterate.sweeps import block_gauss_seidel
from . import kernels
from .closure import normalise_closed, row_sums


# products of at least this many entries are split over the two ray threads
# (a 256-row block of Gauss-Seidel on the 4,886-element user box is 1.25 M;
# below this the pool's hand-over would weigh against the product)
PARALLEL_PRODUCT = 1 << 18


class DenseMatrix(Rows):
    whole = True

    def __init__(self, G, sums=None):
        """`sums`: sum_j G_ij (float64) if the pass that filled G already has them."""
        self.G = G
        self.n = len(G)
        self.rows_computed = 0
        self._G_sums = sums
        self.map = None            # fn, items -> results on the ray threads (solve.py sets Visibility.map)

    @classmethod
    def from_factors(cls, F, area):
        """From a dense F (tests, oracles): G = A_i F_ij in float64."""
        return cls(np.asarray(F, float) * np.asarray(area, float)[:, None])

    def row(self, i):
        self.rows_computed += 1
        return self.G[i].astype(np.float64)

    def _product(self):
        """(lo, hi, X) -> G[lo:hi] @ X in float64 with the compiled kernel
        (kernels.rows_times3: float64 sums, twice the speed of sgemm on 3
        columns), or None (numpy: BLAS)."""
        if not kernels.AVAILABLE or self.G.dtype not in (np.float32, np.float64) or not self.G.flags.c_contiguous:
            return None
        G, run = self.G, self.map

        def product(lo, hi, X):
            if X.ndim != 2 or X.shape[1] != 3:
                return G[lo:hi].astype(np.float64) @ X
            out = np.empty((hi - lo, 3))
            Xt = np.ascontiguousarray(X.T, np.float64)
            if run is None or (hi - lo) * self.n < PARALLEL_PRODUCT:
                kernels.rows_times3(G, lo, hi, Xt, out)
            else:       # each row's sum is its own: the same numbers split over the threads
                mid = (lo + hi) // 2
                run(lambda r: kernels.rows_times3(G, r[0], r[1], Xt, out[r[0] - lo:r[1] - lo]),
                    [(lo, mid), (mid, hi)])
            return out
        return product

    def times(self, X, block=1024):
        """G @ X in float64, a block of rows at a time (no n x n float64 copy)."""
        product = self._product()
        if product is not None and X.ndim == 2:
            return product(0, self.n, X)
        if product is not None and X.ndim == 1:
            # one vector (the enclosed rows' Sinkhorn passes and row sums): the compiled
            # three-column product, which reads G once as one column would; numpy's
            # float64 copy of each block is 5x slower (0.48 s against 0.085 s at 8,000)
            return product(0, self.n, np.repeat(np.asarray(X, np.float64)[:, None], 3, 1))[:, 0]
        out = np.empty((self.n,) + X.shape[1:])
        for lo in range(0, self.n, block):
            out[lo:lo + block] = self.G[lo:lo + block].astype(np.float64) @ X
        return out

    def entries(self, a, b):
        return self.G[a, b].astype(np.float64)

    def sweeps(self, st):
        return block_gauss_seidel(st, self.G, product=self._product())

    # -------------------------------------------- closure and the row-sum cap
    def row_sums(self, area):
        """sum_j F_ij per row (float64)."""
        if self._G_sums is not None:
            return self._G_sums / area
        return row_sums(self.G, area)

    def normalise_closed(self, area, active=None):
        normalise_closed(self.G, area, active=active)
        self._G_sums = None

    def scale_symmetric(self, c):
        """G_ij *= c_i c_j in place (c: (n,), most entries 1; the cap's are under 1,
        the enclosed rows' closure's either side of it)."""
        G = self.G
        idx = np.flatnonzero(c != 1)
        if 8 * len(idx) < len(c):        # a few rows (the Cornell box: 76 of 5,188): only those
            G[idx] *= c[idx, None].astype(G.dtype)
            G[:, idx] *= c[None, idx].astype(G.dtype)
        else:                            # many (the furnished room: 1,977 of 5,044): two plain passes
            G *= c[:, None].astype(G.dtype)
            G *= c[None, :].astype(G.dtype)
        self._G_sums = None

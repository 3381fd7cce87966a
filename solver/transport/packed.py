"""The form-factor matrix as float16 tiles of its upper triangle: 50,000 elements in 2.5 GB.

Above ~28,000 elements the float32 n x n matrix no longer fits the default
3 GB budget (4 n^2 bytes: 10 GB at 50,000), and rows on demand are far too
slow for the iterative methods (one row is one 50,000-ray pass; measured at
20,000 elements in benchmarks/README.md). G is symmetric,
so the upper triangle suffices, and it is stored in T x T tiles as float16
of the scaled values

    v_ij = S G_ij / sqrt(A_i A_j) = S sqrt(F_ij F_ji)  <=  S,

which keeps the entries in float16's normal range whatever the element
sizes (G = A_i F_ij itself, with A ~1e-4 m^2 at 50,000 elements of the
Cornell box, lies mostly below float16's smallest normal, 6e-5), at a relative
rounding of 2^-11 per entry, unbiased (round to nearest even). The row sums,
the cap and the closure scaling are kept as a float64 scale vector w:
G'_ij = w_i w_j G_ij, never rewritten into the tiles.

Gauss-Seidel with the tiles reads each tile once a sweep: while row block J
is updated with the newest B, each tile (J, I > J) also carries the new
B_J forward into the pending sums of the later blocks I (the transposed
half of the symmetric matrix), so every block still sees the newest values
of all blocks before it, as in sweeps.block_gauss_seidel.
"""
from __future__ import annotations

import threading

import numpy as np

from ..iterate.rows import Rows
from .closure import sinkhorn

TILE = 256
SCALE = 16384.0          # v <= S sqrt(F_ij F_ji): 4x headroom below float16's 65504 for F > 1 (coincident faces)
F16_MAX = 65504.0


def tiles_needed(n: int, T: int = TILE) -> int:
    nt = -(-n // T)
    return nt * (nt + 1) // 2


def packed_bytes(n: int, T: int = TILE) -> int:
    return 2 * T * T * tiles_needed(n, T)


class PackedMatrix(Rows):
    """Upper-triangle float16 tiles of v; rows and products of G' = W G W (float64 out)."""

    whole = True

    def __init__(self, n: int, area: np.ndarray, T: int = TILE):
        self.n, self.T = n, T
        self.nt = -(-n // T)
        self.tiles = np.zeros((tiles_needed(n, T), T, T), np.float16)
        self.sqrtA = np.sqrt(np.asarray(area, float))
        self.w = np.ones(n)
        self.clipped = 0
        self.map = None        # a thread map (Visibility.map): the sweeps use both cores
        self._vsum = np.zeros(n)            # sum_j v_ij sqrtA_j of what is stored
        self._lock = threading.Lock()
        # tile row I starts at _start[I]; tile (I, J >= I) is _start[I] + J - I
        I = np.arange(self.nt)
        self._start = I * self.nt - I * (I - 1) // 2

    def tid(self, I, J):
        return self._start[I] + J - I

    # ---------------------------------------------------------- filling
    def put_block(self, r0, c0, G):
        """Store the float32 G block rows r0.., columns c0.. (both tile aligned, c0 >= r0)."""
        T = self.T
        R, C = G.shape
        I = r0 // T
        v = G * (SCALE / self.sqrtA[r0:r0 + R])[:, None].astype(np.float32)
        v *= (1.0 / self.sqrtA[c0:c0 + C]).astype(np.float32)[None, :]
        over = int(np.count_nonzero(v > F16_MAX))
        if over:
            with self._lock:
                self.clipped += over
            np.minimum(v, F16_MAX, out=v)
        v16 = v.astype(np.float16)
        for k in range(0, C, T):
            J = (c0 + k) // T
            w = min(T, C - k)
            self.tiles[self.tid(I, J), :R, :w] = v16[:, k:k + w]
        # row sums of what is stored, while the block is at hand (a separate
        # pass over all the tiles costs seconds at 50,000 elements): sum_j v_ij sqrtA_j, both halves
        vr = v16.astype(np.float32)
        sr = vr @ self.sqrtA[c0:c0 + C].astype(np.float32)
        sc = self.sqrtA[r0:r0 + R].astype(np.float32) @ vr
        with self._lock:
            self._vsum[r0:r0 + R] += sr
            self._vsum[c0:c0 + C] += sc

    def put_pairs(self, a, b, g):
        """Single pairs a < b with values G_ab (the near field)."""
        T = self.T
        v = np.minimum(SCALE * g / (self.sqrtA[a] * self.sqrtA[b]), F16_MAX).astype(np.float16)
        self.tiles[self.tid(a // T, b // T), a % T, b % T] = v
        v = v.astype(np.float64)
        with self._lock:            # these entries were 0 when their block was summed
            np.add.at(self._vsum, a, v * self.sqrtA[b])
            np.add.at(self._vsum, b, v * self.sqrtA[a])

    def add_pairs(self, a, b, dg):
        """G_ab += dg for pairs a != b (either order; repeats add up), both halves:
        the lamp gaps' slits (gap.py), after the blocks are stored."""
        a, b = np.asarray(a, np.int64), np.asarray(b, np.int64)
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        T = self.T
        dv = SCALE * np.asarray(dg, float) / (self.sqrtA[lo] * self.sqrtA[hi])
        flat = (self.tid(lo // T, hi // T) * T + lo % T) * T + hi % T
        tiles = self.tiles.reshape(-1)
        np.add.at(tiles, flat, dv.astype(np.float16))
        with self._lock:
            np.add.at(self._vsum, lo, dv * self.sqrtA[hi])
            np.add.at(self._vsum, hi, dv * self.sqrtA[lo])

    # ---------------------------------------------------------- reading
    def _v_row(self, i):
        T, I, r = self.T, i // self.T, i % self.T
        out = np.zeros(self.nt * T, np.float32)
        for J in range(self.nt):
            if J > I:
                out[J * T:(J + 1) * T] = self.tiles[self.tid(I, J), r]
            elif J < I:
                out[J * T:(J + 1) * T] = self.tiles[self.tid(J, I), :, r]
            else:
                t = self.tiles[self.tid(I, I)]
                out[J * T:(J + 1) * T] = t[r].astype(np.float32) + t[:, r]
        return out[:self.n]

    def row(self, i):
        """G'_i. (float64)."""
        s = self.w * self.sqrtA
        return self._v_row(int(i)) * (s[i] / SCALE) * s

    def entries(self, a, b):
        """G'_ab (float64) for index arrays a, b."""
        a, b = np.minimum(a, b), np.maximum(a, b)           # symmetric: the upper triangle holds it
        T = self.T
        I, J = a // T, b // T
        v = self.tiles[self.tid(I, J), a % T, b % T].astype(np.float64)
        same = I == J                                        # diagonal tiles keep one triangle of the pair
        v[same] += self.tiles[self.tid(I[same], I[same]), b[same] % T, a[same] % T]
        v[a == b] /= 2
        s = self.w * self.sqrtA
        return v * s[a] * s[b] / SCALE

    def times(self, X):
        """G' @ X (float64), one pass over the tiles."""
        X = np.asarray(X, float)
        flat = X.ndim == 1
        X = X.reshape(self.n, -1)
        s = (self.w * self.sqrtA)[:, None]
        Y = self._v_times(X * s / SCALE) * s
        return Y[:, 0] if flat else Y

    def _v_times(self, Xs):
        T, n, nt = self.T, self.n, self.nt
        Xp = np.zeros((nt * T,) + Xs.shape[1:], np.float32)
        Xp[:n] = Xs

        def part(rows):               # tile rows; each thread its own sum
            Y = np.zeros(Xp.shape)
            for I in rows:
                rI = slice(I * T, (I + 1) * T)
                t = self.tiles[self.tid(I, I)].astype(np.float32)
                Y[rI] += (t + t.T) @ Xp[rI]
                for J in range(I + 1, nt):
                    rJ = slice(J * T, (J + 1) * T)
                    t = self.tiles[self.tid(I, J)].astype(np.float32)
                    Y[rI] += t @ Xp[rJ]
                    Y[rJ] += t.T @ Xp[rI]
            return Y

        # tile row I holds nt - I tiles: deal rows out alternately for balance
        run = self.map or (lambda fn, items: [fn(x) for x in items])
        return sum(run(part, [range(0, nt, 2), range(1, nt, 2)]))[:n]

    def normalise_closed(self, area, iterations=12, active=None):
        """closure.normalise_closed on the scale vector: the active rows of W G W
        sum to A (Sinkhorn); each iteration is a pass over the tiles: few, it
        starts near 1."""
        self.w = np.ones(self.n)
        self.w = sinkhorn(self.times, area, active, iterations, tol=1e-10)

    def scale_symmetric(self, c):
        """G'_ij *= c_i c_j: the row-sum cap, kept in the scale vector."""
        self.w = self.w * c

    def row_sums(self, area):
        """sum_j F'_ij (from the sums kept while filling, unless w was changed since)."""
        if np.all(self.w == 1):
            return self.sqrtA * self._vsum / SCALE / np.asarray(area, float)
        return self.times(np.ones(self.n)) / np.asarray(area, float)

    # ------------------------------------------------------ Gauss-Seidel
    def sweeps(self, st):
        """Generator of block Gauss-Seidel steps on G' (see the module docstring).

        Same bookkeeping as sweeps.block_gauss_seidel: U holds each block's
        change at its last update; yields ("gather", rows) per tile row.
        """
        T, n, nt = self.T, self.n, self.nt
        s = self.w * self.sqrtA
        coef = (s / SCALE)                                   # G'B = s * (V (s B)) / S
        st.U = st.E.copy()
        P = st.B.shape[1]
        run = self.map or (lambda fn, items: [fn(x) for x in items])
        while True:
            X = np.zeros((nt * T, P), np.float32)
            X[:n] = st.B * s[:, None]
            pend = np.zeros((nt * T, P))                     # new-B contributions of earlier blocks
            for J in range(nt):
                rJ = slice(J * T, min((J + 1) * T, n))
                full = slice(J * T, (J + 1) * T)
                later = np.arange(J + 1, nt)
                chunks = [c for c in np.array_split(later, 2) if len(c)] if len(later) > 8 else [later]

                def gather(chunk):            # tile conversions and products release the GIL
                    conv = [self.tiles[self.tid(J, I)].astype(np.float32) for I in chunk]
                    y = np.zeros((T, P))
                    for I, t in zip(chunk, conv):
                        y += t @ X[I * T:(I + 1) * T]
                    return conv, y

                parts = run(gather, chunks)
                t = self.tiles[self.tid(J, J)].astype(np.float32)
                y = pend[full] + (t + t.T) @ X[full] + sum(p[1] for p in parts)
                m = rJ.stop - rJ.start
                new = st.E[rJ] + st.rho[rJ] * (coef[rJ, None] * y[:m]) / st.A[rJ, None]
                st.U[rJ] = new - st.B[rJ]
                st.B[rJ] = new
                X[rJ] = new * s[rJ, None]
                xJ = X[full]

                def carry(k):                 # the transposed half: new B_J into the later blocks
                    for I, t in zip(chunks[k], parts[k][0]):
                        pend[I * T:(I + 1) * T] += t.T @ xJ

                run(carry, range(len(chunks)))
                st.gathers += m
                yield ("gather", m)

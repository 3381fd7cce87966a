"""Whole-matrix Gauss-Seidel in blocks of rows: the fast route when G fits in memory.

methods.gathering takes one row per step in Python (~4n steps to 1% mean
p-error on the Cornell box); here one step updates a block of rows with one
matrix product, so a sweep of 5,000 rows is ~20 BLAS calls and 1% takes about
5 sweeps (timed by benchmarks/run_whatif.py: see benchmarks/README.md).
methods.gathering runs block_gauss_seidel whenever the whole matrix is in
memory; Jacobi (one product per sweep) is here for the what-if comparison.

Same bookkeeping as methods.gathering: U holds each element's change at
its last update, so `State.unshot_fraction()` measures what the last sweep
still moved and the driver's tolerance works unchanged.
"""
from __future__ import annotations

import numpy as np

BLOCK_ROWS = 256


def block_gauss_seidel(st, G, block: int = BLOCK_ROWS, product=None):
    """Generator of steps; each step updates `block` rows with the newest B.

    st: methods.State; G: (n,n) symmetric throughput A_i F_ij (float32 or
    float64). Yields ("gather", rows) once per block: a step is still a row.
    product(lo, hi, B): G[lo:hi] @ B as float64, if the storage has a faster
    one than BLAS (dense.py: a compiled kernel).
    """
    n = len(st.A)
    st.U = st.E.copy()
    invA = (1.0 / st.A)[:, None]
    f32 = G.dtype == np.float32
    while True:
        for lo in range(0, n, block):
            hi = min(n, lo + block)
            if product is not None:
                GB = product(lo, hi, st.B)
            else:
                Bm = st.B.astype(np.float32) if f32 else st.B
                GB = (G[lo:hi] @ Bm).astype(np.float64)
            new = st.E[lo:hi] + st.rho[lo:hi] * (GB * invA[lo:hi])
            st.U[lo:hi] = new - st.B[lo:hi]
            st.B[lo:hi] = new
            st.gathers += hi - lo
            yield ("gather", hi - lo)


def jacobi(st, G):
    """Generator: one Jacobi sweep (one product with the whole matrix) per step."""
    st.U = st.E.copy()
    invA = (1.0 / st.A)[:, None]
    f32 = G.dtype == np.float32
    while True:
        Bm = st.B.astype(np.float32) if f32 else st.B
        new = st.E + st.rho * ((G @ Bm).astype(np.float64) * invA)
        st.U = new - st.B
        st.B = new
        st.gathers += len(new)
        yield "gather"

"""Whole-matrix Gauss-Seidel in blocks of rows: the fast route when G fits in memory.

methods.gathering takes one row per step in Python (~4n steps to 1% mean
p-error on the Cornell box); here one step updates a block of rows with one
matrix product, so a sweep of 5,000 rows is ~20 BLAS calls and 1% takes about
5 sweeps (timed by benchmarks/run_whatif.py: see benchmarks/README.md).
methods.gathering runs block_gauss_seidel whenever the whole matrix is in
memory; Jacobi (one product per sweep) is here for the what-if comparison;
conjugate gradients (one product a step, any storage's `times`) is what the
hierarchy (solver/hierarchy/matrix.py) iterates with.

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


def conjugate_gradients(st, times):
    """Generator of steps solving (I - P F) B = E with one product G @ X a step.

    Scaled by A / rho the system is K B = (A / rho) E with K = A / rho - G,
    symmetric and positive definite (row sums of F at most 1 and rho < 1),
    so conjugate gradients apply, per channel, with K's diagonal A / rho as
    the preconditioner. Elements with rho = 0 keep B = E and enter through G.
    Where Jacobi sweeps need ~log(eps) / log(rho) products (50 for 1e-5 at
    rho = 0.8), this needs a few times fewer. U holds each step's change,
    as for the other gathering sweeps, so the driver's tolerance works
    unchanged. Yields ("gather", 1) per step: a step here is one iteration
    (one product over every link), not n row updates as for block
    Gauss-Seidel, so `max_steps` does not stop a 200,000-element bake after
    one iteration; `gathers` still counts n per iteration.
    """
    n = len(st.A)
    free = st.rho > 0
    w = np.where(free, st.A[:, None] / np.where(free, st.rho, 1.0), 0.0)
    inv_w = np.where(free, 1.0 / np.where(free, w, 1.0), 0.0)
    B = np.where(free, st.B, st.E)
    r = np.where(free, w * (st.E - B) + times(B), 0.0)
    z = r * inv_w
    d = z.copy()
    rz = (r * z).sum(0)
    st.U = st.E.copy()
    while True:
        Kd = np.where(free, w * d - times(d), 0.0)
        dKd = (d * Kd).sum(0)
        alpha = np.where(dKd > 0, rz / np.where(dKd > 0, dKd, 1.0), 0.0)
        new = B + alpha * d
        r = r - alpha * Kd
        z = r * inv_w
        rz_new = (r * z).sum(0)
        beta = np.where(rz > 0, rz_new / np.where(rz > 0, rz, 1.0), 0.0)
        d = z + beta * d
        rz = rz_new
        st.U = new - B
        st.B = B = new
        st.gathers += n
        yield ("gather", 1)

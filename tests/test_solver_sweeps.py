"""Whole-matrix block Gauss-Seidel and Jacobi (solver/sweeps.py) converge to the exact solution."""
import numpy as np
import pytest

from interleaved_radiosity.solver.iterate.methods import State, exact
from interleaved_radiosity.solver.iterate.sweeps import block_gauss_seidel, jacobi
from interleaved_radiosity.solver.transport import kernels
from interleaved_radiosity.solver.transport.dense import DenseMatrix

from solver_helpers import random_dense_system


@pytest.mark.parametrize("make", [lambda st, G: block_gauss_seidel(st, G, block=7), jacobi])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_sweeps_converge_to_exact(make, dtype):
    rng = np.random.default_rng(3)
    A, F, rho, E = random_dense_system(rng, 40)
    G = (F * A[:, None]).astype(dtype)
    st = State(None, A, rho, E)
    steps = make(st, G)
    for _ in range(3000):
        next(steps)
    ref = exact(F, rho, E)
    np.testing.assert_allclose(st.B, ref, rtol=1e-5 if dtype == np.float32 else 1e-10, atol=1e-12)
    assert st.gathers > 0


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_dense_products_compiled_and_numpy(dtype, monkeypatch):
    """DenseMatrix's products with the compiled kernel (kernels.rows_times3, float64
    sums) against numpy's float64 product, and its sweeps to the exact solution."""
    assert kernels.AVAILABLE, f"numba did not import ({kernels.WHY_NOT}): make venv installs it"
    rng = np.random.default_rng(5)
    A, F, rho, E = random_dense_system(rng, 301)
    G = (F * A[:, None]).astype(dtype)
    X = rng.uniform(0, 2, (301, 3))
    want = G.astype(np.float64) @ X
    got = {}
    for compiled in (True, False):
        monkeypatch.setattr(kernels, "AVAILABLE", compiled)
        d = DenseMatrix(G)
        assert (d._product() is not None) == compiled
        got[compiled] = d.times(X)
        st = State(d, A, rho, E)
        steps = d.sweeps(st)
        for _ in range(40 * 2):             # 301 rows, blocks of 256: 2 steps a sweep
            next(steps)
        np.testing.assert_allclose(st.B, exact(F, rho, E), rtol=1e-5 if dtype == np.float32 else 1e-10, atol=1e-12)
    np.testing.assert_allclose(got[True], want, rtol=1e-13)
    np.testing.assert_allclose(got[False], want, rtol=1e-13)

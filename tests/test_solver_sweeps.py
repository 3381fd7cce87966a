"""Whole-matrix block Gauss-Seidel and Jacobi (solver/sweeps.py) converge to the exact solution."""
import numpy as np
import pytest

from interleaved_radiosity.solver.iterate.methods import State, exact
from interleaved_radiosity.solver.iterate.sweeps import block_gauss_seidel, jacobi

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

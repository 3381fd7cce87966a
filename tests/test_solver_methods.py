"""Furnace, the bookkeeping invariant (docs/solver.md, "Keeping the interleaving exact"),
and convergence of every method."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from interleaved_radiosity.solver import SolveOptions, solve
from interleaved_radiosity.solver.iterate import methods
from interleaved_radiosity.solver.transport.dense import DenseMatrix
from interleaved_radiosity.solver.scenes import closed_box, to_arrays

from solver_helpers import random_dense_system

ALL = ["exact", "gathering", "shooting", "overshooting", "interleaved", "auto"]


@pytest.mark.parametrize("rho", [0.5, 0.9])
@pytest.mark.parametrize("method", ALL)
def test_furnace(method, rho):
    arr = to_arrays(closed_box(cells=3, reflectance=rho, strength=1.0), two_sided_emitters=False)
    # closure_correction off: the form factors themselves face the oracle
    res = solve(arr, SolveOptions(method=method, tolerance=1e-6, shots_per_session=20,
                                  gathers_per_session=10, closure_correction=False))
    assert res.converged
    expected = np.pi * 1.0 / (1 - rho)
    assert np.all(np.abs(res.radiosity / expected - 1) < 0.005)


def _run_ops(A, F, rho, E, ops):
    rows = DenseMatrix.from_factors(F, A)
    st_ = methods.State(rows, A, rho, E)
    PF = rho[:, None, :] * F[:, :, None]  # (n,n,3): (P F)_ij per channel
    pf = lambda x: np.einsum("ijc,jc->ic", PF, x)
    Bstar = methods.exact(F, rho, E)
    prev = st_.B.copy()
    for kind, idx in ops:
        if kind == "shot":
            st_.shoot(idx % len(A))
        else:
            st_.gather(idx % len(A))
        resid = E + pf(st_.B) - st_.B
        scale = max(1.0, np.abs(Bstar).max())
        assert np.allclose(resid, pf(st_.U) - st_.K, atol=1e-9 * scale)
        assert np.all(st_.K >= -1e-12 * scale)
        assert np.all(st_.K <= pf(st_.U) + 1e-9 * scale)
        assert np.all(st_.B <= Bstar + 1e-9 * scale), "overshot the exact solution"
        assert np.all(st_.B >= prev - 1e-12 * scale), "B decreased"
        prev = st_.B.copy()
    return st_


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(2, 12),
       ops=st.lists(st.tuples(st.sampled_from(["shot", "gather"]), st.integers(0, 1000)), max_size=60))
def test_invariant_after_random_shots_and_gathers(seed, n, ops):
    A, F, rho, E = random_dense_system(np.random.default_rng(seed), n)
    _run_ops(A, F, rho, E, ops)


def test_gathering_twice_does_not_take_the_same_energy_twice():
    A, F, rho, E = random_dense_system(np.random.default_rng(3), 8)
    st_ = _run_ops(A, F, rho, E, [("gather", 5), ("gather", 5), ("gather", 5)])
    once = _run_ops(A, F, rho, E, [("gather", 5)])
    assert np.allclose(st_.B, once.B)


@pytest.mark.parametrize("method", ["gathering", "shooting", "overshooting", "interleaved", "auto"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_every_method_converges_to_the_exact_solution(method, seed):
    A, F, rho, E = random_dense_system(np.random.default_rng(seed), 30)
    st_ = methods.State(DenseMatrix.from_factors(F, A), A, rho, E)
    steps = methods.make_steps(method, st_, shots_per_session=7, gathers_per_session=3)
    Bstar = methods.exact(F, rho, E)
    for _ in range(20000):
        next(steps)
        if np.abs(st_.B - Bstar).max() <= 1e-9 * np.abs(Bstar).max():
            break
    assert np.allclose(st_.B, Bstar, rtol=1e-7, atol=1e-9 * np.abs(Bstar).max())


def test_interleaved_gathers_the_least_covered_elements():
    A, F, rho, E = random_dense_system(np.random.default_rng(5), 20)
    st_ = methods.State(DenseMatrix.from_factors(F, A), A, rho, E)
    steps = methods.interleaved(st_, 4, 3)
    kinds = [next(steps) for _ in range(7)]
    assert kinds == ["shot"] * 4 + ["gather"] * 3


def test_interleaved_without_the_credit_would_overshoot():
    """The failure docs/solver.md ("Keeping the interleaving exact") describes is real:
    the credit is what prevents it."""
    A, F, rho, E = random_dense_system(np.random.default_rng(7), 10)
    Bstar = methods.exact(F, rho, E)
    st_ = methods.State(DenseMatrix.from_factors(F, A), A, rho, E)
    for _ in range(3):                     # gather at 1 three times, forgetting K
        g = rho[1] * (F[1] @ st_.U)
        st_.B[1] += g
        st_.U[1] += g
    for _ in range(500):
        st_.K[:] = 0
        st_.shoot(st_.shooter())
    assert np.any(st_.B > Bstar * (1 + 1e-6))


def test_auto_picks_gathering_with_the_whole_matrix_and_balances_without():
    arr = to_arrays(closed_box(cells=3, reflectance=0.5), two_sided_emitters=False)
    with_matrix = solve(arr, SolveOptions(method="auto", tolerance=1e-6))
    rows_only = solve(arr, SolveOptions(method="auto", tolerance=1e-6, cache_memory_mb=0, storage="matrix"))
    assert with_matrix.stats["auto_choice"] == "gathering"
    assert rows_only.stats["auto_choice"] == "auto_balance"
    assert with_matrix.converged and rows_only.converged
    assert np.allclose(with_matrix.radiosity, rows_only.radiosity, rtol=1e-4)


def test_auto_balance_keeps_the_invariant_and_adapts():
    A, F, rho, E = random_dense_system(np.random.default_rng(11), 40)
    st_ = methods.State(DenseMatrix.from_factors(F, A), A, rho, E)
    steps = methods.auto_balance(st_, 8, 4)
    Bstar = methods.exact(F, rho, E)
    PF = rho[:, None, :] * F[:, :, None]
    for _ in range(600):
        next(steps)
        resid = E + np.einsum("ijc,jc->ic", PF, st_.B) - st_.B
        assert np.allclose(resid, np.einsum("ijc,jc->ic", PF, st_.U) - st_.K, atol=1e-9)
        assert np.all(st_.B <= Bstar + 1e-9)
    gs = [g for _, g, _, _ in st_.balance]
    assert len(gs) > 5 and all(1 <= g <= 8 for g in gs)

"""The float16 upper-triangle tiles against the float32 matrix and the physics oracles."""
import numpy as np
import pytest

from interleaved_radiosity.solver import SolveOptions, solve
from interleaved_radiosity.solver.iterate.error import perror_stats
from interleaved_radiosity.solver.transport.formfactor import FormFactors
from interleaved_radiosity.solver.geometry.elements import build_elements
from interleaved_radiosity.solver.iterate.methods import State
from interleaved_radiosity.solver.transport.packed import packed_bytes
from interleaved_radiosity.solver.scenes import closed_box, cornell_box, to_arrays
from interleaved_radiosity.solver.iterate.sweeps import block_gauss_seidel
from interleaved_radiosity.solver.geometry.visibility import Visibility


def _budget_between(n):
    """A cache budget (MB) where the float32 matrix does not fit and the tiles do."""
    lo, hi = packed_bytes(n), 4 * n * n
    assert lo < hi
    return (lo + hi) / 2 / 2**20


@pytest.fixture(scope="module")
def cornell():
    arr = to_arrays(cornell_box(cell_size=0.06)).validated()
    el = build_elements(arr)
    ff = FormFactors(el, Visibility(arr.vertices[arr.triangles]), 0)
    return arr, el, ff._compute_dense(), ff.packed()


def test_tiles_hold_the_matrix_to_float16_rounding(cornell):
    _, el, G, P = cornell
    G = G.astype(float)
    for i in [0, 1, 255, 256, el.n // 2, el.n - 1]:           # tile edges included
        assert np.abs(P.row(i) - G[i]).max() <= 1e-3 * np.abs(G[i]).max()
    X = np.random.default_rng(0).random((el.n, 3))
    assert np.abs(P.times(X) - G @ X).max() <= 1e-3 * np.abs(G @ X).max()
    assert np.allclose(P.row_sums(el.area), G.sum(1) / el.area, rtol=0, atol=1e-3)
    assert np.array_equal(P.row(7)[12], P.row(12)[7])         # symmetric storage: exact reciprocity


def test_tile_gauss_seidel_matches_the_float32_sweeps(cornell):
    _, el, G, P = cornell
    a = State(None, el.area, el.reflectance, el.emission.copy())
    b = State(None, el.area, el.reflectance, el.emission.copy())
    ga, gb = block_gauss_seidel(a, G), P.sweeps(b)
    for _ in range(40 * -(-el.n // 256)):
        next(ga)
        next(gb)
    assert perror_stats(b.B, a.B, el.area)["all"]["max"] < 2e-3


def test_solver_uses_the_tiles_when_only_they_fit(cornell):
    arr, el, _, _ = cornell
    dense = solve(arr, SolveOptions(method="gathering", tolerance=1e-8))
    opts = SolveOptions(method="gathering", tolerance=1e-8, cache_memory_mb=_budget_between(el.n))
    tiled = solve(arr, opts)
    assert tiled.stats["rows_computed"] == el.n and tiled.stats["rows_cached"] == 0
    assert perror_stats(tiled.radiosity, dense.radiosity, el.area)["all"]["mean"] < 1e-3
    # the guaranteed bound still holds against the exact solve of the float32 matrix
    ref = solve(arr, SolveOptions(method="exact"))
    early = solve(arr, SolveOptions(method="gathering", max_steps=el.n, tolerance=0,
                                    cache_memory_mb=_budget_between(el.n)))
    true_max = perror_stats(early.radiosity, ref.radiosity, el.area)["all"]["max"]
    assert early.error_bound["max"] >= true_max - 2e-3          # float16 rounding aside
    for method in ("shooting", "auto"):
        r = solve(arr, SolveOptions(method=method, tolerance=1e-7, cache_memory_mb=_budget_between(el.n)))
        assert perror_stats(r.radiosity, dense.radiosity, el.area)["all"]["mean"] < 2e-3, method


@pytest.mark.parametrize("rho", [0.5, 0.9])
def test_furnace_with_tiles(rho):
    arr = to_arrays(closed_box(cells=6, reflectance=rho), two_sided_emitters=False)
    el = build_elements(arr.validated())
    r = solve(arr, SolveOptions(method="gathering", tolerance=1e-10, max_steps=10**6,
                                cache_memory_mb=_budget_between(el.n)))
    assert r.stats["closed"] is True
    E = el.emission
    assert np.allclose(r.radiosity, E / (1 - rho), rtol=1e-4)


def test_row_sums_kept_while_filling_match_a_pass_over_the_tiles(cornell):
    _, el, _, P = cornell
    kept = P.row_sums(el.area)
    P.w = np.full(el.n, 1 - 1e-15)          # forces the pass over the tiles
    try:
        swept = P.row_sums(el.area)
    finally:
        P.w = np.ones(el.n)
    assert np.allclose(kept, swept, rtol=1e-5, atol=0)


def test_rows_on_demand_say_so(cornell):
    arr, el, _, _ = cornell
    r = solve(arr, SolveOptions(method="shooting", max_steps=50, tolerance=0,
                                cache_memory_mb=0.5 * packed_bytes(el.n) / 2**20, storage="matrix"))
    assert any("rows are computed on demand" in w for w in r.warnings), r.warnings
    fits = solve(arr, SolveOptions(method="shooting", max_steps=50, tolerance=0,
                                   cache_memory_mb=_budget_between(el.n)))
    assert not any("on demand" in w for w in fits.warnings)

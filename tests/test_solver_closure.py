"""Closure decided from the elements that take part (issue 12).

A closed room built from six separate planes (each wall its own open mesh:
two_sided AUTO gives every face a back element, which faces the void and
sees nothing) must behave like the same room as one closed mesh.
"""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from interleaved_radiosity.solver import SolveOptions, solve
from interleaved_radiosity.solver.geometry.elements import build_elements
from interleaved_radiosity.solver.iterate import methods
from interleaved_radiosity.solver.scenes import closed_box, cornell_box, six_plane_room, to_arrays
from interleaved_radiosity.solver.transport.closure import is_closed, normalise_closed, takes_part
from interleaved_radiosity.solver.transport.dense import DenseMatrix
from interleaved_radiosity.solver.transport.packed import packed_bytes

from solver_helpers import random_dense_system


def _planes(rho, cells=3, strength=1.0):
    return to_arrays(six_plane_room(cells=cells, reflectance=rho, strength=strength),
                     two_sided_emitters=False, two_sided=True)


def _mesh(rho, cells=3, strength=1.0):
    return to_arrays(closed_box(cells=cells, reflectance=rho, strength=strength), two_sided_emitters=False)


def test_six_planes_are_the_closed_box_with_back_elements():
    planes = build_elements(_planes(0.5).validated())
    mesh = build_elements(_mesh(0.5).validated())
    assert planes.n == 2 * mesh.n and planes.back.sum() == mesh.n
    assert np.isclose(planes.area[~planes.back].sum(), mesh.area.sum())


@pytest.mark.parametrize("rho", [0.9, 0.999])
def test_six_planes_exact_furnace_within_a_tenth_of_a_percent(rho):
    res = solve(_planes(rho), SolveOptions(method="exact"))
    assert res.stats["closed"] is True and res.stats["rows_capped"] == 0
    front = ~res.elements.back
    assert res.stats["seeing_nothing"] == int((~front).sum())
    expected = np.pi / (1 - rho)
    assert np.abs(res.radiosity[front] / expected - 1).max() < 1e-3
    # the back elements see nothing: they keep their own emission
    np.testing.assert_allclose(res.radiosity[~front], np.pi, rtol=1e-12)


def test_six_planes_exact_furnace_with_tiles():
    arr = _planes(0.99, cells=4)
    n = build_elements(arr.validated()).n
    budget = (packed_bytes(n) + 4 * n * n) / 2 / 2**20      # tiles fit, float32 does not
    res = solve(arr, SolveOptions(method="gathering", tolerance=1e-9, max_steps=10**7, cache_memory_mb=budget, storage="matrix"))
    assert res.converged and res.stats["closed"] is True
    front = ~res.elements.back
    assert np.abs(res.radiosity[front] / (np.pi / 0.01) - 1).max() < 1e-3


@pytest.mark.parametrize("method", ["interleaved", "shooting", "gathering"])
def test_six_planes_iterate_like_the_closed_mesh(method):
    """Back elements never gather (they would take nothing) and what they hold
    unshot reaches nobody: the room converges in the steps the closed mesh takes
    (Gauss-Seidel sweeps every row, the back ones too: in as many sweeps)."""
    opts = SolveOptions(method=method, shots_per_session=20, gathers_per_session=5, tolerance=1e-3)
    planes, mesh = solve(_planes(0.99), opts), solve(_mesh(0.99), opts)
    assert planes.converged and mesh.converged
    per = planes.elements.n / mesh.elements.n if method == "gathering" else 1
    assert planes.stats["steps"] == per * mesh.stats["steps"]
    front = ~planes.elements.back
    np.testing.assert_allclose(planes.radiosity[front], mesh.radiosity, rtol=1e-6)


def test_default_bake_converges_at_rho_099():
    res = solve(_planes(0.99, cells=3), SolveOptions())
    assert res.converged and res.stats["closed"] is True
    assert res.history[-1]["unshot"] <= SolveOptions().tolerance


def test_open_scenes_stay_open():
    res = solve(to_arrays(cornell_box(cell_size=0.14)), SolveOptions(method="exact"))
    assert res.stats["closed"] is False
    # one wall missing: the rest see the opening, closure must not apply
    walls = six_plane_room(cells=3, reflectance=0.9)[:-1]
    res = solve(to_arrays(walls, two_sided_emitters=False, two_sided=True), SolveOptions(method="exact"))
    assert res.stats["closed"] is False


def test_is_closed_ignores_rows_that_see_nothing_only():
    sums = np.array([1.0, 1.0 - 2e-4, 0.0, 3e-4])
    assert takes_part(sums).tolist() == [True, True, False, False]
    assert is_closed(sums)
    assert not is_closed(np.array([1.0, 0.5, 0.0]))      # a row half open still breaks it
    assert not is_closed(np.zeros(3))                     # nothing takes part: not a room


def test_normalise_closed_leaves_rows_that_see_nothing_alone():
    rng = np.random.default_rng(4)
    n = 12
    A = rng.uniform(0.5, 2, n)
    G = rng.uniform(0, 1, (n, n))
    G = G + G.T
    G *= (A / G.sum(1))[:, None] * 0.9999         # near 1 already, not symmetric yet
    G = (G + G.T) / 2
    dead = np.zeros(n, bool)
    dead[[3, 7]] = True
    G[dead] = 0
    G[:, dead] = 0
    G[3, 5] = G[5, 3] = 1e-5 * A[3]                # a sliver: still sees (almost) nothing
    sums = G.sum(1) / A
    part = takes_part(sums)
    assert part.tolist() == (~dead).tolist()
    normalise_closed(G, A, active=part)
    np.testing.assert_allclose(G.sum(1)[part] / A[part], 1, atol=1e-12)
    np.testing.assert_allclose(G, G.T, atol=1e-15)
    assert np.isfinite(G).all() and G[3, 5] > 0


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(3, 14), dead=st.integers(1, 3),
       method=st.sampled_from(["shooting", "overshooting", "interleaved", "auto", "gathering"]))
def test_bookkeeping_stays_exact_with_elements_that_see_nothing(seed, n, dead, method):
    """Elements whose rows are zero (left out of gathers and of the measure):
    the residual identity E + PFB - B = PFU - K still holds at every step, B never
    overshoots, and the solution is the exact one, theirs being their emission."""
    rng = np.random.default_rng(seed)
    A, F, rho, E = random_dense_system(rng, n)
    off = rng.choice(np.arange(2, n), size=min(dead, n - 2), replace=False)   # 0-1 keep a link
    F[off] = 0
    F[:, off] = 0
    E[off] = rng.uniform(0, 5, (len(off), 3))             # they may emit (into the void)
    active = np.ones(n, bool)
    active[off] = False
    rows = DenseMatrix.from_factors(F, A)
    s = methods.State(rows, A, rho, E, active=active)
    steps = methods.make_steps(method, s, shots_per_session=4, gathers_per_session=2)
    Bstar = methods.exact(F, rho, E)
    PF = rho[:, None, :] * F[:, :, None]
    scale = max(1.0, np.abs(Bstar).max())
    for _ in range(3000):
        next(steps)
        if method != "gathering" and method != "auto":
            resid = E + np.einsum("ijc,jc->ic", PF, s.B) - s.B
            assert np.allclose(resid, np.einsum("ijc,jc->ic", PF, s.U) - s.K, atol=1e-9 * scale)
            if method != "overshooting":
                assert np.all(s.B <= Bstar + 1e-9 * scale)
        if s.unshot_fraction() < 1e-13:
            break
    np.testing.assert_allclose(s.B[off], E[off], rtol=0, atol=0)
    np.testing.assert_allclose(s.B, Bstar, rtol=1e-6, atol=1e-9 * scale)


def test_the_cap_counts_rows_over_one_by_more_than_rounding_only():
    """A row at 1 + 3e-8 (where the enclosed rows' closure leaves rows it put at
    1: float32 rounding, and a scale of the scene moves it to 1 - 4e-8) is
    capped but not counted: counted, rows_capped flipped with the scene's scale
    (test_solver_scale.py, test_random_boxes_at_random_scales) with no
    difference in the bake. A row 1% over is counted."""
    from interleaved_radiosity.solver.transport.closure import ROUNDING, close_or_cap
    G = np.array([[0.0, 0.4, 0.3], [0.4, 0.0, 0.2], [0.3, 0.2, 0.0]])
    area = np.array([0.7, 0.6, 0.5]) / np.array([1 + 3e-8, 1.01, 0.9])   # rows of F: 1 + 3e-8, 1.01, 0.9
    rows = DenseMatrix(G.copy(), None)
    tr = close_or_cap(rows, area, True, 1e-3)
    assert not tr.closed and 3e-8 < ROUNDING
    assert tr.capped == 1
    assert np.all(rows.row_sums(area) <= 1 + 1e-12)       # the row within rounding capped all the same
    np.testing.assert_allclose(rows.G, rows.G.T)

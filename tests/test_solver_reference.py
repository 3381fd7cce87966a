"""The reference a bake is measured against (solver/reference.py): the exact solve
where it fits, the hierarchy at a tenfold tighter link tolerance elsewhere."""
import numpy as np
import pytest

from interleaved_radiosity.solver.iterate.error import perror_stats
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.reference import exact_need_mb
from interleaved_radiosity.solver.scene import SceneError
from interleaved_radiosity.solver.scenes import cornell_box, to_arrays
from interleaved_radiosity.solver.solve import solve

# measured on this box (939 elements): the tight hierarchy is 0.14% from the
# exact solve, the bake's own links 0.55%
TIGHT_FROM_EXACT = 0.004


@pytest.fixture(scope="module")
def box():
    sc = to_arrays(cornell_box(cell_size=0.05))
    base = dict(storage="hierarchy", reference=True, tolerance=1e-7, corner_gather=False)
    exact = solve(sc, SolveOptions(reference_kind="exact", **base))
    tight = solve(sc, SolveOptions(reference_kind="hierarchy", **base))
    return sc, exact, tight


def test_the_tight_reference_agrees_with_the_exact_solve(box):
    _, exact, tight = box
    assert exact.stats["reference"]["kind"] == "exact"
    info = tight.stats["reference"]
    assert info["kind"] == "hierarchy" and info["converged"]
    assert info["link_tolerance"] == pytest.approx(SolveOptions().link_tolerance / 10)
    A = tight.elements.area
    assert perror_stats(tight.reference, exact.reference, A)["all"]["mean"] < TIGHT_FROM_EXACT
    # it is not the bake's own result: the bake's links are looser
    assert perror_stats(tight.radiosity, tight.reference, A)["all"]["mean"] > 1e-3


def test_perror_against_the_tight_reference_works_like_the_exact(box):
    _, exact, tight = box
    hist = [h for h in tight.history if "perror" in h]
    assert len(hist) == len(tight.history) >= 3
    assert all(h["reference"] == "hierarchy" for h in hist)
    assert all(h["reference"] == "exact" for h in exact.history)
    means = [h["perror"]["all"]["mean"] for h in hist]
    assert means[-1] < 0.1 * means[0]
    # the bake's error measured against it is close to its error against the exact solve
    assert abs(tight.perror["all"]["mean"] - exact.perror["all"]["mean"]) < TIGHT_FROM_EXACT


def test_the_reference_leaves_the_bake_alone(box):
    sc, _, tight = box
    plain = solve(sc, SolveOptions(storage="hierarchy", tolerance=1e-7, corner_gather=False))
    np.testing.assert_array_equal(plain.radiosity, tight.radiosity)
    assert plain.stats["rays"] == tight.stats["rays"]


def test_auto_takes_the_exact_solve_where_it_fits_else_the_tight_hierarchy():
    sc = to_arrays(cornell_box(cell_size=0.05))
    opts = dict(reference=True, tolerance=1e-4, corner_gather=False)
    r = solve(sc, SolveOptions(**opts))
    assert r.stats["storage"] == "matrix" and r.stats["reference"]["kind"] == "exact"
    n = r.elements.n
    budget = exact_need_mb(n) / 2        # the exact solve does not fit, the links do
    r = solve(sc, SolveOptions(memory_budget_mb=budget, **opts))
    assert r.stats["storage"] == "matrix" and r.stats["reference"]["kind"] == "hierarchy"
    assert r.perror["all"]["mean"] < 0.01
    r = solve(sc, SolveOptions(storage="hierarchy", **opts))
    assert r.stats["reference"]["kind"] == "hierarchy"


def test_an_exact_request_over_the_budget_is_refused_with_numbers():
    sc = to_arrays(cornell_box(cell_size=0.05))
    with pytest.raises(SceneError, match=r"exact reference of \d+ elements needs about [\d.,]+ MB.*budget of 5 MB"):
        solve(sc, SolveOptions(reference=True, reference_kind="exact", memory_budget_mb=5))
    with pytest.raises(SceneError, match=r"exact solve of \d+ elements needs about .*budget of 5 MB"):
        solve(sc, SolveOptions(method="exact", memory_budget_mb=5))
    # nothing fits: both kinds named
    with pytest.raises(SceneError, match=r"no reference fits: the exact solve of \d+ elements needs about [\d.,]+ MB "
                                         r"and the tight hierarchy .*budget of 0\.01 MB"):
        solve(sc, SolveOptions(reference=True, memory_budget_mb=0.01))


def test_reference_options_are_checked():
    with pytest.raises(ValueError, match="reference_kind"):
        SolveOptions(reference_kind="cycles").validate()
    with pytest.raises(ValueError, match="reference_link_factor"):
        SolveOptions(reference_link_factor=0.5).validate()

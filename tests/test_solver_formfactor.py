"""Form factors against analytic values, reciprocity and closed-room row sums."""
import numpy as np
import pytest

from solver.formfactor import FormFactors
from solver.mesh import build_elements
from solver.scenes import closed_box, to_arrays
from solver.visibility import Visibility

from solver_helpers import quads_to_arrays

UNIT_DOWN = [(0, 0, 1), (0, 1, 1), (1, 1, 1), (1, 0, 1)]   # faces -z
FLOOR = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]       # faces +z
WALL = [(0, 0, 0), (0, 0, 1), (1, 0, 1), (1, 0, 0)]        # y = 0, faces +y


def _ff(quads, max_size=np.inf):
    arr = quads_to_arrays(quads).validated()
    el = build_elements(arr, max_size)
    vis = Visibility(arr.vertices[arr.triangles])
    ff = FormFactors(el, vis, cache_memory_mb=0)
    return el, ff.dense()


@pytest.mark.parametrize("max_size", [np.inf, 0.5, 0.26])
def test_parallel_unit_squares(max_size):
    el, G = _ff([FLOOR, UNIT_DOWN], max_size)
    F = G[el.face == 0][:, el.face == 1].sum() / el.area[el.face == 0].sum()
    assert F == pytest.approx(0.19982, rel=0.01)


@pytest.mark.parametrize("max_size", [np.inf, 0.5, 0.26])
def test_perpendicular_squares_sharing_an_edge(max_size):
    el, G = _ff([FLOOR, WALL], max_size)
    F = G[el.face == 0][:, el.face == 1].sum() / el.area[el.face == 0].sum()
    assert F == pytest.approx(0.20004, rel=0.01)


def test_squares_facing_away_see_nothing():
    up = [(0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)]  # faces +z, away from the floor's back
    down = [(0, 0, 0), (0, 1, 0), (1, 1, 0), (1, 0, 0)]  # faces -z
    _, G = _ff([down, up])
    assert np.all(G == 0)


def test_occluder_blocks_the_view():
    blocker = [(-1, -1, 0.5), (2, -1, 0.5), (2, 2, 0.5), (-1, 2, 0.5)]  # faces +z, between
    arr = quads_to_arrays([FLOOR, UNIT_DOWN, blocker]).validated()
    arr.face_receiver = np.array([True, True, False])
    el = build_elements(arr)
    ff = FormFactors(el, Visibility(arr.vertices[arr.triangles]), 0)
    assert el.n == 2
    assert np.all(ff.dense() == 0)


@pytest.fixture(scope="module")
def closed_room():
    arr = to_arrays(closed_box(cells=5), two_sided_emitters=False).validated()
    el = build_elements(arr)
    ff = FormFactors(el, Visibility(arr.vertices[arr.triangles]), cache_memory_mb=0)
    return el, ff


def test_closed_room_rows_sum_to_one(closed_room):
    el, ff = closed_room
    F = ff.dense() / el.area[:, None]
    assert np.all(np.abs(F.sum(1) - 1) < 2e-4)


def test_reciprocity_between_rows_computed_separately(closed_room):
    el, ff = closed_room
    rng = np.random.default_rng(1)
    for i, j in rng.integers(0, el.n, (20, 2)):
        gi, gj = ff.row(int(i)), ff.row(int(j))  # no cache: each row computed afresh
        assert gi[j] == pytest.approx(gj[i], rel=1e-12, abs=1e-15)


def test_row_cache_respects_its_budget():
    arr = to_arrays(closed_box(cells=3), two_sided_emitters=False).validated()
    el = build_elements(arr)
    budget_rows = 10
    ff = FormFactors(el, Visibility(arr.vertices[arr.triangles]), cache_memory_mb=budget_rows * 4 * el.n / 2**20)
    for i in range(el.n):
        ff.row(i)
    assert len(ff.cache) == budget_rows
    before = ff.rows_computed
    ff.row(el.n - 1)
    assert ff.rows_computed == before  # served from the cache

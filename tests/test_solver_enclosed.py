"""Rows of elements enclosed by geometry (geometry/enclosed.py, closure.close_enclosed).

The oracle is the geometry's own: an element that sees surfaces in every
direction has a row of form factors summing to exactly 1. The hierarchy's
links put such rows a few tenths of a percent either side of 1; the cap
alone cut the ones over 1 (twice: the row and its neighbours), a one-signed
loss the bake then carried (benchmarks/README.md, "Energy the hierarchy
loses as scenes grow")."""
import numpy as np
import pytest

from interleaved_radiosity.solver.geometry.elements import build_elements
from interleaved_radiosity.solver.geometry.enclosed import enclosed
from interleaved_radiosity.solver.geometry.visibility import Visibility
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.solve import Solver
from interleaved_radiosity.solver.transport.closure import ENCLOSED_BAND, close_enclosed, sinkhorn

from solver_helpers import block_quads, lamp_under_ceiling_box, quads_to_arrays

FLOOR = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]       # faces +z
WALL = [(0, 0, 0), (0, 0, 1), (1, 0, 1), (1, 0, 0)]        # y = 0, faces +y


@pytest.fixture(scope="module")
def furnished_box():
    """The closed lamp box with two blocks (no bottom faces) standing on its floor."""
    _, quads = lamp_under_ceiling_box()
    q = quads[:-1] + block_quads(0.2, 0.4, 0.3) + block_quads(0.6, 0.75, 0.5) + [quads[-1]]
    F = len(q)
    arr = quads_to_arrays(q, reflectance=[[0.5] * 3] * (F - 1) + [[0.0] * 3],
                          emission=[[0.0] * 3] * (F - 1) + [[1.0] * 3])
    arr.face_two_sided = np.arange(F) == F - 1
    arr = arr.validated()
    return arr, Solver(arr, SolveOptions(storage="hierarchy", corner_gather=False))


def _elements(arr):
    arr = arr.validated()
    el = build_elements(arr, np.inf)
    return el, Visibility(arr.vertices[arr.triangles])


def test_nothing_is_enclosed_in_an_open_scene():
    el, vis = _elements(quads_to_arrays([FLOOR, WALL]))
    assert not enclosed(el, vis).any()


def test_walls_are_enclosed_and_the_floor_under_a_block_is_not(furnished_box):
    _, s = furnished_box
    el = s.elements
    enc = enclosed(el, s.visibility)
    wall = (np.abs(el.normal[:, 0]) > 0.9) & ((el.centroid[:, 0] < 1e-6) | (el.centroid[:, 0] > 1 - 1e-6))
    assert wall.sum() >= 100 and enc[wall].all()
    # floor elements under the first block see the backs of its walls (one-sided)
    c = el.centroid
    under = (el.normal[:, 2] > 0.9) & (c[:, 2] < 1e-6) & (c[:, 0] > 0.2) & (c[:, 0] < 0.4) \
        & (c[:, 1] > 0.2) & (c[:, 1] < 0.4)
    assert under.any() and not enc[under].any()


def test_enclosed_rows_of_the_hierarchy_sum_to_one(furnished_box):
    """The links alone leave these rows up to a few percent off 1 (0.97% on
    average at the default link tolerance 1.25e-3, 0.72% at 5e-4); the bake's
    rows (after close_enclosed and the cap) average within 2.5e-4 of it (2.1e-4;
    1.6e-4 at 5e-4), where the cap alone left them 0.8% short on average."""
    _, s = furnished_box
    assert s.storage == "hierarchy" and not s.closed
    el, H = s.elements, s.rows
    A = el.area
    c = H.c.copy()
    H.c[:] = 1.0
    try:
        raw = H.row_sums(A)
    finally:
        H.c[:] = c
    enc = enclosed(el, s.visibility) & (s.ff.open_frac >= 1) & (np.abs(raw - 1) < ENCLOSED_BAND)
    assert enc.sum() >= 600 and s.rows_enclosed == enc.sum()
    got = H.row_sums(A)
    mean_off = (A[enc] * np.abs(got[enc] - 1)).sum() / A[enc].sum()
    raw_off = (A[enc] * np.abs(raw[enc] - 1)).sum() / A[enc].sum()
    assert raw_off > 2e-3                      # the links' own error, which there is to correct
    assert mean_off < 2.5e-4, (mean_off, raw_off)
    assert got.max() <= 1 + 1e-6               # and still no row over 1 (the cap after it)


def test_close_enclosed_keeps_other_rows_at_most_their_sum():
    """A dense symmetric G: the enclosed rows reach 1, the others their own sum
    or 1, whichever is lower; G stays symmetric (one scale d both sides)."""
    rng = np.random.default_rng(3)
    n = 40
    A = rng.uniform(0.5, 2.0, n)
    M = rng.uniform(0.97, 1.03, (n, n))
    G = np.outer(A, A) / A.sum() * (M + M.T) / 2        # row sums of F about 1, either side
    g = np.where(np.arange(n) % 8 == 0, 1.0 + 2 * ENCLOSED_BAND, 1.0)   # and a few out of the band
    G *= g[:, None] * g[None, :]
    G /= np.median(G.sum(1) / A)
    s = G.sum(1) / A
    assert (s > 1.0).any() and (s < 1.0).any()
    enc = np.arange(n) < 25
    near = np.abs(s - 1) < ENCLOSED_BAND
    d, closed = close_enclosed(lambda v: G @ v, A, s, enc, np.ones(n, bool), iterations=200)
    assert (closed == (enc & near)).all() and closed.sum() >= 3
    got = d * (G @ d) / A
    assert np.allclose(got[closed], 1.0, atol=1e-5)
    assert np.allclose(got[~closed], np.minimum(s, 1.0)[~closed], atol=1e-5)


def test_the_probes_asked_about_some_rows_answer_as_all_probes_do(furnished_box):
    """enclosed(among=m): only m's elements probed, each answered as when all are
    (the other elements False); the closure asks about the rows it may scale."""
    _, s = furnished_box
    el = s.elements
    every = enclosed(el, s.visibility)
    m = np.random.default_rng(7).random(el.n) < 0.5
    m[np.flatnonzero(every)[:5]] = True
    m[np.flatnonzero(~every)[:5]] = True
    got = enclosed(el, s.visibility, among=m)
    assert np.array_equal(got, every & m) and got.any() and (m & ~every).any()
    assert not enclosed(el, s.visibility, among=np.zeros(el.n, bool)).any()


def _sym(n, seed):
    rng = np.random.default_rng(seed)
    A = rng.uniform(0.5, 2.0, n)
    M = rng.uniform(0.97, 1.03, (n, n))
    G = np.outer(A, A) / A.sum() * (M + M.T) / 2
    return A, G


def test_sinkhorn_s_exponent_and_first_product_reach_the_same_scale():
    """The exponent 2/3 (close_enclosed's) converges to the scale of the square
    root's, and a `first` product given is the pass that costs no product."""
    A, G = _sym(30, 5)
    calls = []

    def product(v):
        calls.append(1)
        return G @ v
    half = sinkhorn(product, A, iterations=200, tol=1e-14)
    calls.clear()
    two_thirds = sinkhorn(product, A, iterations=200, tol=1e-14, exponent=2 / 3, first=G @ np.ones(30))
    assert np.allclose(half, two_thirds, rtol=1e-10)
    n_two_thirds = len(calls)
    calls.clear()
    sinkhorn(product, A, iterations=3, tol=0.0, exponent=2 / 3, first=G @ np.ones(30))
    assert len(calls) == 2 and n_two_thirds < 200


def test_the_closure_s_passes_leave_less_than_as_many_square_root_passes():
    """On rows within the band of 1 whose neighbours need other scales, three
    passes at 2/3 leave a smaller residual than three at 1/2."""
    A, G = _sym(60, 9)
    s = G.sum(1) / A
    enc = np.ones(60, bool)
    res = {}
    for om in (0.5, 2 / 3):
        d, closed = close_enclosed(lambda v: G @ v, A, s, enc, enc, iterations=3, exponent=om)
        res[om] = np.abs(d * (G @ d) / A - 1)[closed].mean()
    assert res[2 / 3] < 0.5 * res[0.5], res


def test_enclosed_rows_of_the_full_matrix_sum_to_one_too(furnished_box):
    """The same box on the full matrix: its enclosed rows closed to 1 as the
    hierarchy's are (before, the matrix had the cap alone: the imported 10k
    floor's furniture 3-5% dark against Cycles, benchmarks/README.md,
    session 11)."""
    arr, _ = furnished_box
    s = Solver(arr, SolveOptions(storage="matrix", corner_gather=False))
    assert s.storage == "matrix" and not s.closed
    el = s.elements
    A = el.area
    assert s.ff.G_row_sums is not None        # the matrix's own row sums before the closure
    raw = s.ff.G_row_sums / A
    got = s.rows.row_sums(A)
    enc = enclosed(el, s.visibility) & (s.ff.open_frac >= 1) & (np.abs(raw - 1) < ENCLOSED_BAND)
    assert enc.sum() >= 600 and s.rows_enclosed == enc.sum()
    mean_off = (A[enc] * np.abs(got[enc] - 1)).sum() / A[enc].sum()
    raw_off = (A[enc] * np.abs(raw[enc] - 1)).sum() / A[enc].sum()
    assert raw_off > 5 * mean_off, (raw_off, mean_off)
    assert mean_off < 2e-4, (mean_off, raw_off)
    assert got.max() <= 1 + 1e-6



def test_enclosed_rows_of_the_float16_tiles_sum_to_one_too(furnished_box):
    """The same box with a budget that fits the float16 tiles but not float32:
    the tiles' scale_symmetric multiplies their weight vector, so rows go up
    as well as down there too, and the enclosed rows reach 1 as the float32
    matrix's do."""
    from interleaved_radiosity.solver.transport.packed import PackedMatrix, packed_bytes
    arr, _ = furnished_box
    dense = Solver(arr, SolveOptions(storage="matrix", corner_gather=False))
    el = dense.elements
    n, A = el.n, el.area
    budget = (packed_bytes(n) + 4 * n * n) / 2 / 2**20
    s = Solver(arr, SolveOptions(storage="matrix", corner_gather=False, cache_memory_mb=budget))
    assert isinstance(s.rows, PackedMatrix)
    raw = dense.ff.G_row_sums / A
    enc = enclosed(el, s.visibility) & (s.ff.open_frac >= 1) & (np.abs(raw - 1) < ENCLOSED_BAND)
    assert enc.sum() >= 600 and s.rows_enclosed == enc.sum()
    got = s.rows.row_sums(A)
    mean_off = (A[enc] * np.abs(got[enc] - 1)).sum() / A[enc].sum()
    assert mean_off < 2e-4, mean_off
    assert got.max() <= 1 + 1e-6

def test_dense_scale_symmetric_scales_rows_up_as_well_as_down():
    """DenseMatrix.scale_symmetric with a few entries of c over 1 (the enclosed
    rows' closure raises rows): G_ij c_i c_j for every pair, not only c < 1."""
    from interleaved_radiosity.solver.transport.dense import DenseMatrix
    rng = np.random.default_rng(5)
    n = 64
    G = rng.uniform(0.0, 1.0, (n, n)).astype(np.float32)
    G = (G + G.T) / 2
    c = np.ones(n)
    c[[3, 17]] = 1.02
    c[40] = 0.9
    D = DenseMatrix(G.copy())
    D.scale_symmetric(c)
    assert np.allclose(D.G, G * np.outer(c, c).astype(np.float32), rtol=1e-6)



@pytest.mark.parametrize("compiled", [True, False])
def test_dense_times_one_vector_is_the_float64_product(compiled, monkeypatch):
    """DenseMatrix.times of one vector (the closure's Sinkhorn passes) takes the
    compiled product when numba is there, numpy's blocks otherwise: both the
    float64 product of the float32 G."""
    from interleaved_radiosity.solver.transport import dense, kernels
    monkeypatch.setattr(kernels, "AVAILABLE", compiled and kernels.AVAILABLE)
    rng = np.random.default_rng(3)
    n = 700
    G = rng.uniform(0.0, 1e-3, (n, n)).astype(np.float32)
    x = rng.uniform(0.5, 1.5, n)
    got = dense.DenseMatrix(G).times(x)
    assert got.shape == (n,)
    np.testing.assert_allclose(got, G.astype(np.float64) @ x, rtol=1e-12)

def test_enclosed_rows_six_percent_off_either_way_reach_one():
    """The near field leaves single rows of books and shelves about 6% either
    side of 1 (p10 / p90 on the 10k floor), with their mean within 0.5% of it.
    With a 3% band the short ones were held and the long ones capped, a
    one-signed cut (books' rows as solved 2.1% short of Monte Carlo at 10k);
    the default band now scales both to 1."""
    rng = np.random.default_rng(5)
    n = 60
    A = rng.uniform(0.5, 2.0, n)
    M = rng.uniform(0.99, 1.01, (n, n))
    G = np.outer(A, A) / A.sum() * (M + M.T) / 2
    g = np.where(np.arange(n) % 2 == 0, 0.94, 1.06)       # rows about 6% short and 6% over, alternately
    G *= g[:, None] * g[None, :]
    s = G.sum(1) / A
    short, long_ = s < 0.96, s > 1.04
    assert short.sum() >= 10 and long_.sum() >= 10
    enc = np.ones(n, bool)
    d, closed = close_enclosed(lambda v: G @ v, A, s, enc, np.ones(n, bool), iterations=200)
    got = d * (G @ d) / A
    assert closed[short].all() and closed[long_].all()
    assert np.allclose(got, 1.0, atol=1e-5)

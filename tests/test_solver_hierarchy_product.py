"""The hierarchy's product compiled (solver/hierarchy/product_kernels.py) against
the numpy path it replaces, and the cluster links sorted by p in place
(matrix.sort_cluster_links): every link kept, and the same product in any order."""
import numpy as np
import pytest

from interleaved_radiosity.solver.hierarchy import matrix as hm
from interleaved_radiosity.solver.hierarchy.links import Links
from interleaved_radiosity.solver.hierarchy import product_kernels as pk
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.scenes import cornell_box, to_arrays
from interleaved_radiosity.solver.solve import Solver
from interleaved_radiosity.solver.transport import kernels

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed: nothing compiled to compare")


@pytest.fixture(scope="module")
def box():
    """The Cornell box's hierarchy at 10 cm, with its lamp's slits."""
    return Solver(to_arrays(cornell_box(cell_size=0.1)), SolveOptions(storage="hierarchy", tolerance=1e-6))


def _numpy(monkeypatch):
    monkeypatch.setattr(pk, "AVAILABLE", False)
    monkeypatch.setattr(kernels, "AVAILABLE", False)


@pytest.mark.parametrize("shape", ["vector", "three", "four"])
def test_the_compiled_product_is_the_numpy_product(box, monkeypatch, shape):
    H = box.rows
    assert len(H.links.p) > 1000 and len(H.links.a) > 10_000 and H.slits is not None
    rng = np.random.default_rng(1)
    X = {"vector": rng.random(H.n), "three": rng.random((H.n, 3)), "four": rng.random((H.n, 4))}[shape]
    got = H.times(X)
    raw = H._raw_times(X)
    _numpy(monkeypatch)
    want = H.times(X)
    want_raw = H._raw_times(X)
    assert got.shape == want.shape
    scale = np.abs(want).max()
    np.testing.assert_allclose(got, want, rtol=1e-11, atol=1e-14 * scale)
    np.testing.assert_allclose(raw, want_raw, rtol=1e-11, atol=1e-14 * np.abs(want_raw).max())


def test_the_bake_is_the_same_either_way(monkeypatch):
    """The whole bake (links, closure, conjugate gradients) with the compiled
    product and with numpy's: the same radiosity to 1e-10."""
    scene = to_arrays(cornell_box(cell_size=0.15))
    opts = SolveOptions(storage="hierarchy", tolerance=1e-7, corner_gather=False)
    a = Solver(scene, opts)
    a.advance()
    monkeypatch.setattr(pk, "AVAILABLE", False)
    b = Solver(scene, opts)
    b.advance()
    assert a.step == b.step and a.step > 3
    np.testing.assert_allclose(a.state.B, b.state.B, rtol=1e-10, atol=1e-13 * a.state.B.max())


def test_the_cluster_links_are_sorted_by_p_keeping_every_link(box, monkeypatch):
    L = box.rows.links
    assert np.all(np.diff(L.p) >= 0)
    perm = np.random.default_rng(5).permutation(len(L.p))
    shuffled = [x[perm].copy() for x in (L.p, L.q, L.coef)]
    order = np.argsort(shuffled[0], kind="stable")
    want = [x[order] for x in shuffled]
    for compiled in (True, False):
        monkeypatch.setattr(kernels, "AVAILABLE", compiled)
        got = Links(*(x.copy() for x in shuffled), L.a, L.b, L.g)
        hm.sort_cluster_links(got)
        for g, w in zip((got.p, got.q, got.coef), want):
            assert g.dtype == w.dtype and np.array_equal(g, w)


def test_the_product_does_not_depend_on_the_cluster_links_order(box):
    """The transfer is right in any order of the links (sorted by p it is only faster)."""
    H = box.rows
    L = H.links
    X = np.random.default_rng(2).random((H.n, 3))
    want = H.times(X)
    keep = (L.p, L.q, L.coef)
    perm = np.random.default_rng(4).permutation(len(L.p))
    try:
        L.p, L.q, L.coef = (x[perm] for x in keep)
        got = H.times(X)
    finally:
        L.p, L.q, L.coef = keep
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15 * np.abs(want).max())


@pytest.mark.parametrize("cols", [1, 3])
def test_rows_permuted_in_place_are_the_fancy_indexed_copy(cols):
    rng = np.random.default_rng(cols)
    x = rng.random((5000, cols)).astype(np.float32)
    order = np.concatenate([np.arange(100), 100 + rng.permutation(4900)]).astype(np.int32)   # fixed points too
    want = x[order]
    pk.permute_rows(x, order, np.zeros(5000, bool))
    assert np.array_equal(x, want)


def test_the_transfer_on_two_threads_is_the_one_thread_transfer(box, monkeypatch):
    """The cluster links cut between the ray threads, each into arrays of its
    own, summed: the one-thread product within rounding, and the same from one
    call to the next (the cut depends on the thread count only)."""
    H = box.rows
    assert H.pool is not None and H.pool.threads == 2
    X = np.random.default_rng(4).random((H.n, 3))
    one = H.times(X)                                        # the box has fewer links than TRANSFER_SPLIT
    calls = []
    real = H.pool.map
    monkeypatch.setattr(H.pool, "map", lambda fn, items: calls.append(list(items)) or real(fn, items))
    monkeypatch.setattr(hm, "TRANSFER_SPLIT", 0)
    two = H.times(X)
    assert calls == [[0, 1]]
    np.testing.assert_allclose(two, one, rtol=1e-12, atol=1e-15 * np.abs(one).max())
    assert np.array_equal(H.times(X), two)
    monkeypatch.setattr(H, "pool", None)
    np.testing.assert_array_equal(H.times(X), one)

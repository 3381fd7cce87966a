"""The many emitters' kernels at the corners through the emitter tree
(solver/transport/emitter_sums.py) against corner_kernels' sums over every
emitter: the near counts, near pairs and picked kernels the same, the far
kernel sum within the far nodes' one-kernel error."""
import numpy as np
import pytest

from interleaved_radiosity.benchmarks.floor_scene import furnished_floor
from interleaved_radiosity.solver.geometry.elements import build_elements
from interleaved_radiosity.solver.geometry.emitter_split import emitter_split
from interleaved_radiosity.solver.transport import corners as C
from interleaved_radiosity.solver.transport import emitter_sums as ES
from interleaved_radiosity.solver.transport import kernels

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed: the numpy path sums every emitter")


def both(el, p, pn, emit, B, theta=None):
    from interleaved_radiosity.solver.transport import corner_kernels as ck
    spread = emit[np.lexsort(el.centroid[emit].T[::-1])]
    pick = np.searchsorted(emit, spread[np.linspace(0, len(emit) - 1, min(C.EMITTER_SAMPLES, len(emit))).astype(int)])
    args = (emit, pick, el.centroid, el.normal, el.area, el.diameter, B, C.KERNEL_RATIO)
    out = []
    for tree in (False, True):
        kB, ks, cnt = np.zeros((len(p), 3)), np.zeros((len(p), len(pick))), np.zeros(len(p), np.int64)
        tr = ES.tree_arrays(el, emit, B, C.KERNEL_RATIO)
        if tree:
            ES.tree_kernels(p, pn, *args, ES.THETA if theta is None else theta, *tr, kB, ks, cnt)
        else:
            ck.emitter_kernels(p, pn, *args, kB, ks, cnt)
        off = np.concatenate([[0], np.cumsum(cnt)])
        ni, nj = np.full(off[-1], -1, np.int64), np.full(off[-1], -1, np.int64)
        if tree:
            c, _, r, lim, _, *walk = tr
            ES.tree_near_pairs(p, emit, el.centroid, el.diameter, C.KERNEL_RATIO, c, r, lim, *walk, off, ni, nj)
        else:
            ck.emitter_near_pairs(p, emit, el.centroid, el.diameter, C.KERNEL_RATIO, off, ni, nj)
        out.append((kB, ks, cnt, ni, nj))
    return out


@pytest.fixture(scope="module")
def floor():
    """The 20k floor's elements, 20,000 of its corners, and a B."""
    sc = furnished_floor(20000).arrays.validated()
    el = build_elements(sc, np.inf, emitter_split(sc))
    p, e, _ = C.corner_points(el)
    emit = np.flatnonzero(el.emission.max(1) > 0)
    B = np.ascontiguousarray(el.emission + 0.3 * el.reflectance, np.float64)
    s = np.random.default_rng(0).choice(len(p), 20000, replace=False)
    return el, np.ascontiguousarray(p[s]), np.ascontiguousarray(el.normal[e[s]]), emit, B


def test_the_tree_keeps_the_near_field_and_the_picks(floor):
    el, p, pn, emit, B = floor
    (kB0, ks0, c0, i0, j0), (kB1, ks1, c1, i1, j1) = both(el, p, pn, emit, B)
    assert c0.sum() > 1000 and (ks0 > 0).any()
    assert np.array_equal(c0, c1) and np.array_equal(ks0, ks1)
    assert np.array_equal(i0, i1) and np.array_equal(j0, j1)


def test_the_far_sum_is_within_the_one_kernel_error(floor):
    """Measured on this floor: 7e-5 of kB at THETA 0.05 (the corners' 99th
    percentile 3.5e-4), 6e-4 at 0.1 (5e-3); with THETA 0 no node is one
    kernel: the same sums in another order."""
    el, p, pn, emit, B = floor
    (kB0, *_), (kB1, *_) = both(el, p, pn, emit, B)
    live = kB0.sum(1) > 1e-3 * np.median(kB0.sum(1))
    assert live.mean() > 0.5
    rel = np.abs(kB1 - kB0).sum(1)[live] / kB0.sum(1)[live]
    assert np.abs(kB1 - kB0).sum() / kB0.sum() < 5e-4 and np.percentile(rel, 99) < 1.5e-3
    (kB0, *_), (kB1, *_) = both(el, p, pn, emit, B, theta=0.0)
    np.testing.assert_allclose(kB1, kB0, rtol=1e-12, atol=1e-15 * kB0.max())


def test_the_cached_tree_follows_b_changed_in_place(floor):
    """A live bake gathers its corners again with B changed in place: the
    cached tree's summed A B must be the new one."""
    el, _, _, emit, B = floor
    B = B.copy()
    a = ES.cached_tree(el, emit, B, C.KERNEL_RATIO)[4].copy()
    assert ES.cached_tree(el, emit, B, C.KERNEL_RATIO)[4] is ES.cached_tree(el, emit, B, C.KERNEL_RATIO)[4]
    B *= 2.0
    np.testing.assert_allclose(ES.cached_tree(el, emit, B, C.KERNEL_RATIO)[4], 2.0 * a, rtol=1e-12)

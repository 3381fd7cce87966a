"""The corners' gather on the hierarchy (hierarchy/gather.py, transport/corners.py),
session 7: the search of the element links compiled, the cluster links' p side
grouped by offsets alone (they are sorted by p), and the near pairs kept for the
slopes let go as soon as they pass SLOPE_MAX_PAIRS. The same numbers, less memory."""
import tracemalloc

import numpy as np
import pytest

from interleaved_radiosity.solver.hierarchy import gather, matrix as hm, product_kernels as pk
from interleaved_radiosity.solver.hierarchy.links import Links
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.scenes import cornell_box, to_arrays
from interleaved_radiosity.solver.solve import Solver
from interleaved_radiosity.solver.transport import corners, kernels

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed: nothing compiled to compare")


@pytest.fixture(scope="module")
def box():
    s = Solver(to_arrays(cornell_box(cell_size=0.1)), SolveOptions(storage="hierarchy", corner_gather=True,
                                                                   tolerance=1e-6))
    s.advance()
    return s


def test_the_compiled_search_is_the_numpy_search(monkeypatch):
    rng = np.random.default_rng(3)
    n, k = 700, 30_000
    a, b = rng.integers(0, n, k), rng.integers(0, n, k)
    a, b = np.minimum(a, b).astype(np.int32), np.maximum(a, b).astype(np.int32)
    L = Links(np.zeros(0, np.int32), np.zeros(0, np.int32), np.zeros(0, np.float32),
              a, b, rng.random(k).astype(np.float32))
    hm.sort_element_links(L)
    start = gather._starts(L.a, n)
    have = rng.integers(0, k, 4000)
    lo = np.concatenate([L.a[have], rng.integers(0, n, 4000)]).astype(np.int64)
    hi = np.concatenate([L.b[have], rng.integers(0, n, 4000)]).astype(np.int64)
    lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
    pos, found = gather._find(start, L.b, lo, hi)
    monkeypatch.setattr(pk, "AVAILABLE", False)
    pos2, found2 = gather._find(start, L.b, lo, hi)
    assert found[:4000].all() and not found.all()
    assert np.array_equal(found, found2) and np.array_equal(pos[found], pos2[found])
    assert np.array_equal(L.a[pos[found]], lo[found]) and np.array_equal(L.b[pos[found]], hi[found])


@pytest.mark.parametrize("compiled", [True, False])
def test_far_sources_group_the_sorted_cluster_links_by_offsets_alone(box, monkeypatch, compiled):
    """Sorted by p (matrix.sort_cluster_links), the p side needs no order array (4
    bytes a cluster link); shuffled, a view groups them by argsort: the same sources."""
    if not compiled:
        monkeypatch.setattr(gather.lk, "AVAILABLE", False)
        monkeypatch.setattr(kernels, "AVAILABLE", False)
    H, el = box.rows, box.elements
    ue = np.arange(0, el.n, 2)
    skip = el.emission.max(1) > 0
    view = gather.GatherView(H, el, box.ff)
    top, w = view.far_sources(ue, 16, skip)
    (_, _, _, gp, op, _, _), _, _ = view._groups
    assert len(op) == 0 and gp[-1] == len(H.links.p)
    L = H.links
    keep = (L.p, L.q, L.coef)
    perm = np.random.default_rng(6).permutation(len(L.p))
    try:
        L.p, L.q, L.coef = (x[perm] for x in keep)
        other = gather.GatherView(H, el, box.ff)
        t2, w2 = other.far_sources(ue, 16, skip)
        assert len(other._groups[0][4]) == len(L.p)
    finally:
        L.p, L.q, L.coef = keep
    assert (w > 0).sum() > 10 * len(ue)
    assert np.array_equal(top, t2) and np.allclose(w, w2, rtol=1e-12, atol=0)


def test_the_slope_pairs_over_the_cap_are_not_held_through_the_blocks(box, monkeypatch):
    """With the cap at 0 every block's near pairs are let go at once: the traced
    memory at each block's start does not grow with the blocks done (it grew by
    12 bytes a pair when they were dropped only after the last block), and the
    corners are those without slopes."""
    s = box
    monkeypatch.setattr(corners, "POINTS_PER_BLOCK", 128)
    monkeypatch.setattr(corners, "SLOPE_MAX_PAIRS", 0)
    view = s.rows.gather_view(s.elements, s.ff)
    args = (s.elements, s.visibility, view, s.lights, s.state.B, s.incident(), s.irradiance, view.near_pairs,
            s.ff.open_frac)
    at = []
    tracemalloc.start()
    try:
        got = corners.gather_corners(*args, on_block=lambda done, total: at.append(tracemalloc.get_traced_memory()[0]))
    finally:
        tracemalloc.stop()
    blocks = len(at) - 1
    assert blocks >= 8
    pairs = len(corners._neighbours(s.elements.n, view.near_pairs)[1])     # both directions: a lower bound
    assert at[-1] - at[1] < 0.1 * 12 * pairs * (blocks - 1) / blocks, (at[1], at[-1], pairs)
    monkeypatch.setattr(corners, "SLOPE_PASSES", 0)
    flat = corners.gather_corners(*args)
    assert np.array_equal(got[0], flat[0])


def test_the_emitter_kernels_are_the_numpy_sums():
    """corner_kernels.emitter_kernels (emitters gathered into contiguous arrays)
    against the numpy of corners._many_emitters' far sum, with corners near some
    emitters, behind others; and emitter_near_pairs fills exactly the slots its
    count sized."""
    from interleaved_radiosity.solver.transport import corner_kernels as ck
    rng = np.random.default_rng(9)
    n, P = 400, 3000
    cen = rng.random((n, 3)) * 4
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    area, diam = rng.random(n) * 0.01 + 1e-3, rng.random(n) * 0.1 + 0.01
    B = rng.random((n, 3))
    emit = np.sort(rng.choice(n, 150, replace=False))
    p = np.concatenate([rng.random((P - 100, 3)) * 4, cen[emit[:100]] + 0.01])     # 100 corners by an emitter
    pn = rng.normal(size=(P, 3))
    pn /= np.linalg.norm(pn, axis=1)[:, None]
    pick = np.arange(0, 150, 5)
    kB, ks, cnt = np.zeros((P, 3)), np.zeros((P, len(pick))), np.zeros(P, np.int64)
    ck.emitter_kernels(p, pn, emit, pick, cen, nrm, area, diam, B, corners.KERNEL_RATIO, kB, ks, cnt)
    r = cen[emit][None] - p[:, None]
    d2 = np.einsum("cmk,cmk->cm", r, r)
    cp = np.einsum("cmk,ck->cm", r, pn)
    cj = -np.einsum("cmk,mk->cm", r, nrm[emit])
    k = np.where((cp > 0) & (cj > 0), area[emit] * cp * cj / (np.pi * d2 * d2), 0.0)
    near = d2 < (corners.KERNEL_RATIO * diam[emit]) ** 2
    k[near] = 0.0
    assert near.any(1).sum() >= 100 and (k > 0).mean() > 0.1
    # einsum sums the cosines in another order: a few near-grazing kernels differ in their last bits
    np.testing.assert_allclose(kB, k @ B[emit], rtol=1e-11, atol=1e-14 * kB.max())
    np.testing.assert_allclose(ks, k[:, pick], rtol=1e-11, atol=1e-14 * ks.max())
    assert np.array_equal(cnt, near.sum(1))
    off = np.concatenate([[0], np.cumsum(cnt)])
    ni, nj = np.full(off[-1], -1), np.full(off[-1], -1)
    ck.emitter_near_pairs(p, emit, cen, diam, corners.KERNEL_RATIO, off, ni, nj)
    a, b = np.nonzero(near)
    assert np.array_equal(ni, a) and np.array_equal(nj, emit[b])


def test_the_heaps_are_trimmed_before_every_block(box, monkeypatch):
    """What a block frees in small buffers stays in the heaps, cut up between live
    ones, unless handed back (allocator.trim): the 200k floor's resident crept over
    its blocks (benchmarks/README.md, session 12). Each block now
    starts with a trim, after the previous block's buffers are gone."""
    from interleaved_radiosity.solver import allocator
    s = box
    monkeypatch.setattr(corners, "POINTS_PER_BLOCK", 128)
    view = s.rows.gather_view(s.elements, s.ff)
    events = []
    monkeypatch.setattr(allocator, "trim", lambda: events.append("trim"))
    corners.gather_corners(s.elements, s.visibility, view, s.lights, s.state.B, s.incident(), s.irradiance,
                           view.near_pairs, s.ff.open_frac, on_block=lambda done, total: events.append(done))
    blocks = [i for i, x in enumerate(events[:-1]) if x != "trim"]
    assert len(blocks) >= 8
    assert all(events[i + 1] == "trim" for i in blocks)


def test_the_emitters_product_comes_before_the_table_and_the_corner_arrays(box, monkeypatch):
    """The hierarchy gives the emitters' share of each element's light by one
    product, whose own buffers sat on top of the far-source table and the corner
    arrays. It now runs first, before any of them is made; the corners are the same."""
    s = box
    view = s.rows.gather_view(s.elements, s.ff)
    args = (s.elements, s.visibility, view, s.lights, s.state.B, s.incident(), s.irradiance, view.near_pairs,
            s.ff.open_frac)
    before = corners.gather_corners(*args)
    order = []
    times, prepare, points = view.times, view.prepare_far_sources, corners.corner_points
    monkeypatch.setattr(view, "times", lambda X: order.append("product") or times(X))
    monkeypatch.setattr(view, "prepare_far_sources", lambda *a: order.append("table") or prepare(*a))
    monkeypatch.setattr(corners, "corner_points", lambda el: order.append("points") or points(el))
    after = corners.gather_corners(*args)
    assert (s.elements.emission.max(1) > 0).any()
    assert order == ["product", "table", "points"]
    assert np.array_equal(before[0], after[0]) and np.array_equal(before[1], after[1])


def test_the_far_donors_rays_are_built_a_chunk_of_corners_at_a_time(box, monkeypatch):
    """far_donors traced every corner's ray to its centroid in one call (the rays
    and their float64 frames for all of the 200k floor's 798k corners at once, on
    top of the gather's arrays); a chunk at a time it finds the same donors."""
    from interleaved_radiosity.solver.transport import far_donor
    s, el = box, box.elements
    p, e, index = corners.corner_points(el)
    whole = far_donor.far_donors(el, s.visibility, p, e, index)
    assert (whole != e).any()                       # some corner does take a donor
    sizes, visible = [], s.visibility.visible
    monkeypatch.setattr(far_donor, "CHUNK", 97, raising=False)
    monkeypatch.setattr(s.visibility, "visible", lambda p_, *a, **k: sizes.append(len(p_)) or visible(p_, *a, **k))
    chunked = far_donor.far_donors(el, s.visibility, p, e, index)
    assert len(sizes) > len(e) // 97 and sizes[0] == 97
    assert np.array_equal(whole, chunked)

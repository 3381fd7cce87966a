"""What keeps a hierarchy bake's memory down (issue 13) does not change its results:
the int32 groupings and the element links sorted in place (hierarchy/gather.py,
matrix.py), the pairs' G stored as computed, the preview's BVH let go before
the links, and the allocator's settings (solver/allocator.py)."""
import gc
import sys
import weakref

import numpy as np
import pytest

from interleaved_radiosity.solver import allocator
from interleaved_radiosity.solver.hierarchy import gather, links as hl, matrix as hm
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.scenes import cornell_box, to_arrays
from interleaved_radiosity.solver.solve import Solver
from interleaved_radiosity.solver.transport import kernels


@pytest.fixture(scope="module")
def box():
    return Solver(to_arrays(cornell_box(cell_size=0.1)), SolveOptions(storage="hierarchy", corner_gather=True,
                                                                      tolerance=1e-6))


@pytest.fixture
def numpy_path(monkeypatch):
    monkeypatch.setattr(kernels, "AVAILABLE", False)


@pytest.fixture(params=["compiled", "numpy"])
def kernel_path(request, monkeypatch):
    """Each test once with the compiled kernels and once on the numpy path."""
    if request.param == "numpy":
        monkeypatch.setattr(kernels, "AVAILABLE", False)
    elif not kernels.AVAILABLE:
        pytest.skip("numba is not installed")
    return request.param


def _keys(n, size, seed):
    rng = np.random.default_rng(seed)
    k = rng.integers(0, n, size).astype(np.int32)
    k[:50] = n - 1                         # a crowded key, and some keys with no link
    return k


def test_group_by_is_the_stable_argsort_in_int32(kernel_path):
    keys = _keys(997, 200_000, 1)
    start, order = gather.group_by(keys, 997)
    assert order.dtype == np.int32
    assert np.array_equal(order, np.argsort(keys, kind="stable"))
    assert np.array_equal(start, np.concatenate([[0], np.cumsum(np.bincount(keys, minlength=997))]))


def _random_element_links(n=500, k=20_000, seed=3):
    rng = np.random.default_rng(seed)
    a, b = rng.integers(0, n, k), rng.integers(0, n, k)
    pair = np.unique(np.minimum(a, b) * n + np.maximum(a, b))
    pair = pair[pair // n != pair % n]
    rng.shuffle(pair)
    z = np.zeros(0, np.int32)
    return hl.Links(p=z, q=z, coef=np.zeros(0, np.float32),
                    a=(pair // n).astype(np.int32), b=(pair % n).astype(np.int32),
                    g=rng.random(len(pair)).astype(np.float32)), n


def test_element_links_sorted_in_place_keep_every_pair_and_its_g(kernel_path):
    L, n = _random_element_links()
    before = dict(zip((L.a.astype(np.int64) * n + L.b).tolist(), L.g.tolist()))
    hm.sort_element_links(L)
    key = L.a.astype(np.int64) * n + L.b
    assert (np.diff(key) > 0).all(), "sorted by (a, b)"
    assert L.a.dtype == L.b.dtype == np.int32 and L.g.dtype == np.float32
    assert dict(zip(key.tolist(), L.g.tolist())) == before


def test_the_search_in_a_s_run_finds_each_pair_and_only_those():
    L, n = _random_element_links()
    hm.sort_element_links(L)
    start = gather._starts(L.a, n)
    rng = np.random.default_rng(5)
    have = rng.integers(0, len(L.a), 3000)
    lo = np.concatenate([L.a[have], rng.integers(0, n, 3000)]).astype(np.int64)
    hi = np.concatenate([L.b[have], rng.integers(0, n, 3000)]).astype(np.int64)
    lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
    pos, found = gather._find(start, L.b, lo, hi)
    table = {(x, y): i for i, (x, y) in enumerate(zip(L.a.tolist(), L.b.tolist()))}
    want = np.array([(x, y) in table for x, y in zip(lo.tolist(), hi.tolist())])
    assert np.array_equal(found, want) and found[:3000].all() and not want.all()
    assert np.array_equal(pos[found], [table[(x, y)] for x, y in zip(lo[found].tolist(), hi[found].tolist())])


def test_the_product_does_not_depend_on_the_element_links_order(box):
    H = box.rows
    X = np.random.default_rng(2).random((H.n, 3))
    want = H.times(X)
    L = H.links
    keep = (L.a.copy(), L.b.copy(), L.g.copy())
    perm = np.random.default_rng(4).permutation(len(L.a))
    try:
        L.a, L.b, L.g = L.a[perm], L.b[perm], L.g[perm]
        got = H.times(X)
    finally:
        L.a, L.b, L.g = keep
    assert len(L.a) > 1000
    assert np.allclose(got, want, rtol=1e-12, atol=1e-15 * np.abs(want).max())


def test_the_gather_view_s_entries_are_the_links_own_g(box):
    """entries() finds each element link (sorted, searched in place) and gives its
    own stored G, scaled by the closure; a pair inside a cluster link is computed."""
    H = box.rows
    view = H.gather_view(box.elements, box.ff)
    L = H.links
    sel = np.arange(0, len(L.a), 7)
    a, b = L.a[sel].astype(np.int64), L.b[sel].astype(np.int64)
    got = view.entries(b, a)                          # either order
    assert np.allclose(got, L.g[sel].astype(np.float64) * H.c[a] * H.c[b], rtol=1e-14, atol=0)
    # a pair with no element link (inside a cluster link): the matrix's own rules
    have = set(zip(L.a.tolist(), L.b.tolist()))
    n = box.elements.n
    miss = [(i, j) for i in range(0, n, 5) for j in range(i + 1, n, 3) if (i, j) not in have][:2000]
    ma, mb = np.array(miss).T
    want = hl.element_pairs(box.ff, ma, mb) * H.c[ma] * H.c[mb]
    assert (want > 0).sum() > 10
    assert np.allclose(view.entries(ma, mb), want, rtol=1e-14, atol=0)


def test_far_sources_on_sorted_links_equal_the_numpy_path(box, monkeypatch):
    if not kernels.AVAILABLE:
        pytest.skip("numba is not installed")
    view = box.rows.gather_view(box.elements, box.ff)
    view._groups = None
    ue = np.arange(0, box.elements.n, 2)
    skip = box.elements.emission.max(1) > 0
    top, w = view.far_sources(ue, 16, skip)
    monkeypatch.setattr(gather.lk, "AVAILABLE", False)
    monkeypatch.setattr(kernels, "AVAILABLE", False)
    view._groups = None                               # the orderings by argsort this time
    t2, w2 = view.far_sources(ue, 16, skip)
    assert (w > 0).sum() > 10 * len(ue)
    assert np.array_equal(top, t2) and np.allclose(w, w2, rtol=1e-12, atol=0)


@pytest.mark.parametrize("threads", [2, 1])
def test_element_pairs_streamed_during_the_refinement_are_those_computed_at_the_end(box, threads, monkeypatch):
    """links._PairStream hands chunks of the pairs to the ray threads as they
    come and computes the rest at the end: the same nonzero pairs, values and
    order as element_pairs over all of them (one thread: all at the end)."""
    L = box.rows.links
    rng = np.random.default_rng(1)
    n = box.elements.n
    a = rng.integers(0, n - 1, 20_000)
    b = np.minimum(a + rng.integers(1, 40, len(a)), n - 1)          # near pairs among them
    a, b = np.concatenate([L.a[:10_000], a]).astype(np.int32), np.concatenate([L.b[:10_000], b]).astype(np.int32)
    keep = a < b
    a, b = a[keep], b[keep]
    monkeypatch.setattr(hl, "STREAM_PAIRS", 1000)
    ff = box.ff
    monkeypatch.setattr(ff.vis, "threads", threads)
    stream = hl._PairStream(ff)
    cut = np.sort(rng.choice(len(a), 40, replace=False))
    for x, y in zip(np.split(a, cut), np.split(b, cut)):
        stream.add(x, y)
    ga, gb, gg = stream.finish()
    g = hl.element_pairs(ff, a, b, dtype=np.float32)
    nz = g != 0
    assert (stream.streamed >= 2000) if threads > 1 else stream.streamed == 0
    assert stream.count == len(a) and nz.sum() > 1000
    assert np.array_equal(ga, a[nz]) and np.array_equal(gb, b[nz]) and np.array_equal(gg, g[nz])


def test_element_pairs_stored_float32_are_the_float64_values_rounded(box):
    L = box.rows.links
    a, b = L.a[:5000].copy(), L.b[:5000].copy()
    g64 = hl.element_pairs(box.ff, a, b)
    g32 = hl.element_pairs(box.ff, a, b, dtype=np.float32)
    assert g32.dtype == np.float32 and np.array_equal(g32, g64.astype(np.float32))


def test_the_preview_s_bvh_is_let_go_before_the_links(monkeypatch):
    """A large scene's hierarchy preview traces the input triangles (this small box
    made large by lowering the bound); build() swaps in the simplified occluders,
    and nothing must hold the first BVH while the links build."""
    monkeypatch.setattr(sys.modules[Solver.__module__], "SIMPLIFIED_PREVIEW_UNDER", 0)
    s = Solver(to_arrays(cornell_box(cell_size=0.1)), SolveOptions(storage="hierarchy", corner_gather=False),
               defer=True)
    first = weakref.ref(s.visibility)
    alive = []

    def progress(stats):
        gc.collect()
        alive.append(first() is not None)
        return False
    assert s.build(progress=progress)
    assert alive and not any(alive)
    assert s.visibility is not None and s.visibility.rays_cast > 0


def test_the_allocator_settings_take_and_trim_is_harmless(monkeypatch):
    import sys
    if not sys.platform.startswith("linux"):
        assert allocator.configure() is False
        return
    monkeypatch.setattr(allocator, "configured", False)
    monkeypatch.delenv("MALLOC_MMAP_THRESHOLD_", raising=False)
    monkeypatch.delenv("MALLOC_ARENA_MAX", raising=False)
    assert allocator.configure() is True
    assert allocator.configure() is True              # once, then the same answer
    allocator.trim()
    x = np.ones(3 * allocator.MMAP_THRESHOLD // 8)    # still allocates and frees as before
    assert x.sum() == len(x)


def test_the_product_runs_a_channel_at_a_time(box, monkeypatch):
    """On a big tree (over PER_CHANNEL_NODES: this small one with the bound
    lowered), three channels hold the pull and push arrays of one (not three
    at once), and give each channel's own product."""
    import tracemalloc
    from interleaved_radiosity.solver.hierarchy import matrix as hm
    monkeypatch.setattr(hm, "PER_CHANNEL_NODES", 0)
    H = box.rows
    X = np.random.default_rng(8).random((H.n, 3))
    peaks = []
    for x in (X[:, 0].copy(), X):
        tracemalloc.start()
        H.times(x)
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    assert peaks[1] < 1.5 * peaks[0]
    got = H.times(X)
    for j in range(3):
        assert np.array_equal(got[:, j], H.times(X[:, j]))
    monkeypatch.setattr(hm, "PER_CHANNEL_NODES", 1 << 40)     # small trees: all channels at once, the same sums
    np.testing.assert_allclose(H.times(X), got, rtol=1e-12)


def test_parts_merged_as_they_come_are_the_same_arrays_end_to_end(monkeypatch):
    monkeypatch.setattr(hl, "MERGE_BYTES", 4000)
    rng = np.random.default_rng(9)
    parts, plain = hl._Parts(), []
    for _ in range(300):
        x = rng.integers(0, 1 << 30, rng.integers(0, 200)).astype(np.int32)
        parts.append(x)
        plain.append(x)
    big = rng.integers(0, 9, 5000).astype(np.int32)       # a large part stays as it is
    parts.append(big)
    plain.append(big)
    assert len(parts) < len(plain) / 5              # ~120 kB in merged arrays of >= 4000 bytes
    assert sum(len(x) for x in parts) == sum(len(x) for x in plain)
    assert parts[-1] is big
    want = np.concatenate(plain)
    assert np.array_equal(hl._drain(parts, np.int32), want) and len(parts) == 0
    d = hl._Parts()
    for _ in range(50):
        d.append(rng.random((30, 3)).astype(np.float32))
    assert hl._drain(d, np.float32, (3,)).shape == (1500, 3)


def test_a_cluster_link_holds_12_bytes_its_separation_is_the_node_centres(box):
    """No separation stored per cluster link (it was 12 bytes of 24): two int32
    ends and a float32 factor; the transfer takes d from the tree's centres."""
    L = box.rows.links
    assert not hasattr(L, "dvec") and hl.CLUSTER_LINK_BYTES == 12
    assert len(L.p) > 1000
    assert L.nbytes == hl.CLUSTER_LINK_BYTES * len(L.p) + hl.ELEMENT_LINK_BYTES * len(L.a)
    d = hl.separations(box.rows.tree.centre, L.p, L.q)
    assert d.dtype == np.float32 and d.shape == (len(L.p), 3)
    assert np.array_equal(d, (box.rows.tree.centre[L.q] - box.rows.tree.centre[L.p]).astype(np.float32))


def _transfer_by_field(H, X, d):
    """The transfer term by term (matrix._field, float64 scatters) along separations d (L,3)."""
    t, L = H.tree, H.links
    N, c = t.n_nodes, X.shape[1]
    k = L.coef.astype(np.float64)
    rng = np.random.default_rng(11)            # the sources: random monopoles and dipoles
    W = rng.standard_normal((N, 3, c))
    M = 0.1 * rng.standard_normal((N, 3, 3, c))
    Hs, Gs = np.zeros((N, 3, c)), np.zeros((N, 3, 3, c))
    for src, rec, sign in ((L.p, L.q, 1.0), (L.q, L.p, -1.0)):
        h, g = hm._field(sign * d, k, W[src], M[src])
        hm._scatter(Hs, rec, h)
        hm._scatter(Gs, rec, g)
    return W, M, Hs, Gs


@pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed")
def test_the_compiled_transfer_s_separation_is_the_float32_one(box):
    """product_kernels.transfer recomputes d from the centres rounded to float32,
    as the links once stored it (the same product bit for bit): it agrees with
    the term-by-term field along links.separations to 1e-12, and not along the
    unrounded float64 separations, which differ by float32 rounding."""
    from interleaved_radiosity.solver.hierarchy import product_kernels as pk
    H = box.rows
    t, L = H.tree, H.links
    X = np.random.default_rng(3).random((H.n, 1))
    d32 = hl.separations(t.centre, L.p, L.q).astype(np.float64)
    W, M, want, want_g = _transfer_by_field(H, X, d32)
    got, got_g = np.zeros_like(want), np.zeros_like(want_g)
    pk.transfer(L.p, L.q, L.coef, t.centre, W, M, got, got_g)
    scale, scale_g = np.abs(want).max(), np.abs(want_g).max()
    assert np.abs(got - want).max() <= 1e-12 * scale and np.abs(got_g - want_g).max() <= 1e-12 * scale_g
    _, _, exact, _ = _transfer_by_field(H, X, t.centre[L.q] - t.centre[L.p])
    assert np.abs(got - exact).max() > 1e3 * np.abs(got - want).max()
    # the numpy path's compiled loop (transport/kernels.link_transfer) takes the same d
    got2, got2_g = np.zeros_like(want), np.zeros_like(want_g)
    kernels.link_transfer(L.p, L.q, L.coef, t.centre, W, M, got2, got2_g)
    assert np.abs(got2 - want).max() <= 1e-12 * scale and np.abs(got2_g - want_g).max() <= 1e-12 * scale_g


def test_the_tree_lets_go_of_its_refinement_fields_once_the_links_are_made(box):
    """The product and the corners read the tree's structure and centres; what
    only the refinement reads (tree.REFINEMENT_FIELDS, 114 bytes a node) is let go."""
    from interleaved_radiosity.solver.hierarchy.tree import REFINEMENT_FIELDS
    t = box.rows.tree
    assert {"area", "normal", "cone", "slab", "half", "radius", "bmax", "bmin", "rho"} <= set(REFINEMENT_FIELDS)
    assert all(getattr(t, name) is None for name in REFINEMENT_FIELDS)
    assert t.centre.shape == (t.n_nodes, 3) and t.child.shape == (t.n_nodes, 2) and len(t.parent) == t.n_nodes


def test_the_gather_lets_go_of_the_far_sources_orderings_after_its_blocks(box):
    """far_sources' orderings (4 bytes a link) are read in the corners' blocks
    only: released before the gather's outputs are made, and made again by a
    later gather, which gives the same corners."""
    first = box.result(corners=True)
    view = box.rows.gather_view(box.elements, box.ff)
    assert first.corners is not None and view._groups is None
    again = box.result(corners=True)
    assert view._groups is None and np.array_equal(again.corners, first.corners)


def test_the_corner_outputs_are_zero_where_no_element_and_the_corner_s_value_elsewhere():
    """gather_corners indexes its (P,3) corner values by the (T,3) corner index
    whole and zeroes the -1 entries (no masked copies): a degenerate triangle
    (no element) gets zeros, every other corner its own value (-1 must not read
    the last corner's)."""
    import dataclasses
    plain = to_arrays(cornell_box(cell_size=0.2))
    v = len(plain.vertices)
    sc = dataclasses.replace(plain, vertices=np.vstack([plain.vertices, plain.vertices.mean(0, keepdims=True)]),
                             triangles=np.vstack([plain.triangles, [[v, v, v]]]),
                             tri_face=np.concatenate([plain.tri_face, [0]]))
    got, want = [], []
    for scene, out in ((sc, got), (plain, want)):
        s = Solver(scene, SolveOptions(storage="hierarchy", corner_gather=True))
        s.advance()
        out.append(s.result(corners=True))
    r, r0 = got[0], want[0]
    assert r.corners.shape == (len(sc.triangles), 3, 3)
    assert np.all(r.corners[-1] == 0) and np.all(r.corner_incident[-1] == 0)
    assert (r0.corners[-1] > 0).any()              # what the last real corner holds: not copied into the -1s
    np.testing.assert_allclose(r.corners[:-1], r0.corners, rtol=1e-12, atol=0)
    np.testing.assert_allclose(r.corner_incident[:-1], r0.corner_incident, rtol=1e-12, atol=0)


def test_the_corners_read_a_far_source_table_the_same_rows_as_the_orderings(box, monkeypatch):
    """prepare_far_sources: every element's far sources in one int32 table and the
    orderings let go before the blocks; the corners are those read through the
    orderings block by block, bit for bit, and the table's rows are the
    orderings' own."""
    from interleaved_radiosity.solver.transport import corners
    view = box.rows.gather_view(box.elements, box.ff)
    with_table = box.result(corners=True).corners
    el = box.elements
    skip = el.emission.max(1) > 0
    k = min(corners.FAR_PROBES, el.n - 1)
    view.release_groups()
    ue = np.arange(0, el.n, 3)
    want = view.far_sources(ue, k, skip)
    assert view._groups is not None
    view.prepare_far_sources(k, skip, chunk=97)
    assert view._groups is None and view._table[2].dtype == np.int32
    got = view.far_sources(ue, k, skip)
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
    monkeypatch.setattr(gather.GatherView, "prepare_far_sources", lambda self, k, skip: None)
    view.release_groups()
    assert np.array_equal(box.result(corners=True).corners, with_table)


def test_the_gather_view_s_near_pairs_are_int32(box):
    view = box.rows.gather_view(box.elements, box.ff)
    a, b = view.near_pairs
    assert a.dtype == b.dtype == np.int32 and len(a) == len(b) > 0


def test_corner_blocks_bounded_by_points_and_pairs_give_the_same_corners(box, monkeypatch):
    """_blocks: contiguous ranges over every point, each within both caps (or one
    point); the corners gathered in many small blocks are those of one block."""
    from interleaved_radiosity.solver.transport import corners
    view = box.rows.gather_view(box.elements, box.ff)
    start, _ = corners._neighbours(box.elements.n, view.near_pairs)
    _, e, _ = corners.corner_points(box.elements)
    whole = box.result(corners=True).corners
    monkeypatch.setattr(corners, "POINTS_PER_BLOCK", 97)
    monkeypatch.setattr(corners, "PAIRS_PER_BLOCK", 500)
    b = corners._blocks(start, e)
    assert b[0][0] == 0 and b[-1][1] == len(e) and all(x[1] == y[0] for x, y in zip(b, b[1:]))
    cnt = start[e + 1] - start[e]
    assert all(hi - lo <= 97 and (hi - lo == 1 or cnt[lo:hi].sum() <= 500) for lo, hi in b)
    assert any(cnt[lo:hi].sum() > 400 and hi - lo < 97 for lo, hi in b)     # the pairs' cap cut some
    assert len(b) > 10
    assert np.array_equal(box.result(corners=True).corners, whole)


@pytest.mark.parametrize("chunk", [1 << 20, 37])
def test_the_view_s_neighbours_are_the_near_pairs_csr_entry_for_entry(box, chunk, kernel_path):
    """GatherView.neighbours, a chunk at a time from the links' own ends: the CSR
    corners._neighbours makes of near_pairs, every offset and member in order."""
    from interleaved_radiosity.solver.transport import corners
    view = box.rows.gather_view(box.elements, box.ff)
    a, b = view.near_pairs
    want = corners._neighbours(box.elements.n, (a.astype(np.int64), b.astype(np.int64)))
    got = view.neighbours(chunk=chunk)
    assert got[1].dtype == np.int32 and len(got[1]) == 2 * len(a) > 100
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])

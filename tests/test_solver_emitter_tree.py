"""The first bounce's emitter tree (solver/transport/emitter_tree.py) on the
furnished floor's 4 rooms with the level-0 clusters forced coarse
(MAX_CLUSTERS 4 or 8: what the 1M floor's 16 cells over 90 m are, in a
small scene): clusters spanning rooms must be split, so that no light goes
through the walls and the near field's work stays bounded. Oracle: the same
first bounce with clusters to spare (each a lamp's side, no split)."""
import numpy as np
import pytest

from interleaved_radiosity.benchmarks.floor_scene import furnished_floor
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.solve import Solver
from interleaved_radiosity.solver.transport import emitter_tree as ET
from interleaved_radiosity.solver.transport import first_bounce as FB
from interleaved_radiosity.solver.transport import kernels


@pytest.fixture(scope="module")
def floor():
    f = furnished_floor(10000)
    s = Solver(f.arrays, SolveOptions(storage="hierarchy", corner_gather=False), defer=True)
    el = s.elements
    return el, s.visibility, np.flatnonzero(el.emission.max(1) > 0)


def near_members(el, T, compiled):
    """(receiver, member) pairs the near leaves cost at every receiver."""
    rec = np.flatnonzero(el.reflectance.max(1) > 0)
    u = np.full((len(rec), FB.SAMPLES), 0.5)
    select = FB._select_compiled if compiled else FB._select
    *_, a, c = select(el.centroid[rec], el.normal[rec], T, FB.near_radius2(T), min(FB.TOP, T.n), u)
    return int((T.hi[c] - T.lo[c]).sum())


def test_the_tree_nests_its_members(floor, monkeypatch):
    """Every node's members are one run holding exactly its children's runs, in
    order; leaves are compact (LEAF members, SPREAD diameters) and the node's
    power is its members'."""
    el, _, emit = floor
    monkeypatch.setattr(ET, "MAX_CLUSTERS", 4)
    T = ET.emitter_tree(el, emit)
    assert len(T.roots) <= 4 and T.level.max() >= 1
    assert np.array_equal(np.sort(T.members), emit)
    assert np.array_equal(T.lo[T.roots][1:], T.hi[T.roots][:-1]) and T.lo[T.roots[0]] == 0
    for p in range(T.n):
        kids = T.child[T.child_start[p]:T.child_start[p + 1]]
        if len(kids):
            assert np.all(T.parent[kids] == p) and np.all(kids > p)          # pre-order
            assert T.lo[kids[0]] == T.lo[p] and T.hi[kids[-1]] == T.hi[p]
            assert np.array_equal(T.lo[kids[1:]], T.hi[kids[:-1]])
        j = T.members[T.lo[p]:T.hi[p]]
        np.testing.assert_allclose(T.P[p], (el.area[j, None] * el.emission[j]).sum(0), rtol=1e-12)
    leaf = T.leaf
    m = T.hi - T.lo
    dmax = np.array([el.diameter[T.members[a:b]].max() for a, b in zip(T.lo, T.hi)])
    assert np.all((m[leaf] <= ET.LEAF) & ((T.radius <= ET.SPREAD * dmax) | (m == 1))[leaf])


def test_clusters_spanning_rooms_leak_no_light(floor, monkeypatch):
    """Level-0 clusters of lamps from several rooms: a receiver near one took every
    member without rays, through the walls (main: +33% reflected power with 8
    clusters, +36% with 4). Split, the bounce is the one with clusters to spare:
    the same reflected power to 1%, and room by room (corridor too) to 2%
    (measured: 0.2-0.8% low, the seeds' spread 0.1-0.7%)."""
    el, vis, _ = floor
    A = el.area[:, None]
    want = FB.emitter_bounce(el, vis)
    x, y = el.centroid[:, 0], el.centroid[:, 1]
    room = np.floor(x / 5.12).astype(int) * 3 + (y > 6.06) + (y > 8.58)     # floor_scene's ROOM + WALL
    for k in (8, 4):
        monkeypatch.setattr(ET, "MAX_CLUSTERS", k)
        got = FB.emitter_bounce(el, vis)
        assert np.isclose((got * A).sum(), (want * A).sum(), rtol=0.01)
        per_got = np.bincount(room, (got * A).sum(1))
        per_want = np.bincount(room, (want * A).sum(1))
        lit = per_want > 0.01 * per_want.max()
        np.testing.assert_allclose(per_got[lit], per_want[lit], rtol=0.02)


def test_the_near_field_work_stays_bounded(floor, monkeypatch):
    """The member-by-member pairs with 4 level-0 clusters: within ten times those
    with clusters to spare (measured 3,240 against 720: leaves of a lamp's
    elements instead of single elements), where the flat coarse clusters, as
    on main, take every member of a room-spanning cluster at every receiver
    within two of its radii (measured 1,426,320)."""
    el, _, emit = floor
    flat = near_members(el, ET.emitter_tree(el, emit), kernels.AVAILABLE)
    monkeypatch.setattr(ET, "MAX_CLUSTERS", 4)
    T = ET.emitter_tree(el, emit)
    tree = near_members(el, T, kernels.AVAILABLE)
    assert tree <= 10 * flat
    # the flat coarse clusters' cost, for scale: what main did
    monkeypatch.setattr(ET, "MAX_CELLS", 1)
    assert ET.emitter_tree(el, emit).n == len(T.roots)
    assert near_members(el, ET.emitter_tree(el, emit), kernels.AVAILABLE) > 100 * tree


@pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed: only the numpy selection exists")
def test_the_compiled_descent_casts_the_numpy_rays(floor, monkeypatch):
    """On a tree of several levels, numba's descent and the numpy selection over
    every node: the same candidates, draws and near leaves, the same bounce."""
    el, vis, emit = floor
    monkeypatch.setattr(ET, "MAX_CLUSTERS", 4)
    T = ET.emitter_tree(el, emit)
    assert T.level.max() >= 2
    rec = np.flatnonzero(el.reflectance.max(1) > 0)
    u = (np.arange(FB.SAMPLES) + np.random.default_rng(3).random((len(rec), FB.SAMPLES))) / FB.SAMPLES  # stratified
    args = (el.centroid[rec], el.normal[rec], T, FB.near_radius2(T), min(FB.TOP, T.n), u)
    a = FB._select(*args)
    b = FB._select_compiled(*args)
    for x, y in zip(a[2:], b[2:]):      # samples, rest, near pairs
        np.testing.assert_allclose(x, y, rtol=1e-12)
    # the top: the same weights (in another order; between equal weights, either node)
    w_top = [np.sort(np.where(ct >= 0, kt * T.Ps[ct], 0.0), 1) for ct, kt in (a[:2], b[:2])]
    np.testing.assert_allclose(w_top[0], w_top[1], rtol=1e-12)
    monkeypatch.setattr(FB, "CHUNK", 300)        # several chunks: the near buffer's regrowth per chunk
    h0 = FB.emitter_bounce(el, vis, compiled=False)
    h1 = FB.emitter_bounce(el, vis, compiled=True)
    assert np.allclose(h0, h1, rtol=1e-9, atol=1e-12 * np.abs(h0).max())

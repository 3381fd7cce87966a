"""The links' ray savings that keep the links: shafts proved closed without
rays (solver/hierarchy/blockers.py; every pair it proves closed has all its
rays blocked, the compiled and numpy paths prove the same pairs) and shaft
tests whose rays stop at the first free one (link_rays.Sampler's rounds). The
refinement makes the same links bit for bit with and without them."""
import numpy as np
import pytest

from interleaved_radiosity.benchmarks.floor_scene import furnished_floor
from interleaved_radiosity.solver.hierarchy import blockers as bl
from interleaved_radiosity.solver.hierarchy import link_rays, links
from interleaved_radiosity.solver.hierarchy.apart import clustered_apart
from interleaved_radiosity.solver.hierarchy.matrix import exitance_estimate
from interleaved_radiosity.solver.hierarchy.tree import build_tree
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.solve import Solver
from interleaved_radiosity.solver.transport import kernels


@pytest.fixture(scope="module")
def floor():
    """Four rooms and the corridor of the furnished floor (walls with doors
    between them, desks, shelves, lamps under the ceilings), its tree with
    exitance estimates, and random pairs of its nodes."""
    s = Solver(furnished_floor(3000).arrays, SolveOptions(storage="matrix", max_steps=1))
    el, ff = s.elements, s.ff
    tree = build_tree(el.centroid, el.normal, ff._area_open, el.tris.reshape(el.n, 6, 3),
                      special=clustered_apart(el, ff.vis, ff.open_frac))
    tree.with_estimates(exitance_estimate(el, s.initial), el.reflectance.max(1))
    rng = np.random.default_rng(3)
    P, Q = rng.integers(0, tree.n_nodes, 60_000), rng.integers(0, tree.n_nodes, 60_000)
    return s, tree, P, Q


def _blockers(s, tree, points=True):
    """The proof as refine() builds it: boxes of the rays' end points (or, with
    points=False, of the members grown by MARGIN)."""
    ff = s.ff
    return bl.Blockers(tree, s.elements, link_rays.ray_points(ff, link_rays.ray_ends(ff)[tree.order]) if points else None)


def test_walls_are_found_and_whole(floor):
    s, tree, _, _ = floor
    b = bl.Blockers(tree, s.elements)
    assert len(b) > 0 and np.all(np.diff(b.start) > 0), "planes along every axis (walls, floor, desks)"
    # the largest covered rectangle of the floor's vertical planes spans a wall's
    # height (3 m) though the tree cuts every wall into Morton pieces
    heights = [b.ys[b.yo[k + 1] - 1] - b.ys[b.yo[k]] for k in range(b.start[0], b.start[2])]
    assert max(heights) > 2.9


@pytest.mark.parametrize("points", [True, False])
def test_every_pair_proved_closed_has_all_its_rays_blocked(floor, points):
    s, tree, P, Q = floor
    b = _blockers(s, tree, points)
    closed = b.closed(P, Q)
    assert closed.sum() > 500, "the sample proves too little to test"
    sampler = link_rays.Sampler(tree, s.ff, s.ff.vis, seed=5)
    free, k, traced = sampler(P[closed], Q[closed], 64)
    assert traced == 64 * closed.sum()
    assert np.all(free == 0)
    # and the proof is not vacuous: many pairs it leaves open do have free rays
    open_ = np.flatnonzero(~closed)[:20_000]
    f2, _, _ = sampler(P[open_], Q[open_], 8)
    assert (f2 > 0).mean() > 0.2


def test_a_door_keeps_its_shafts_open(floor):
    """The walls with doors: no pair whose rays find the gap is proved closed
    (the coverage grid leaves the doorway's cells open)."""
    s, tree, P, Q = floor
    b = _blockers(s, tree)
    sampler = link_rays.Sampler(tree, s.ff, s.ff.vis, seed=9)
    free, _, _ = sampler(P, Q, 16)
    assert not (b.closed(P, Q) & (free > 0)).any()


@pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed: nothing compiled to compare")
def test_compiled_and_numpy_prove_the_same_pairs(floor, monkeypatch):
    s, tree, P, Q = floor
    b = _blockers(s, tree)
    compiled = b.closed(P, Q)
    monkeypatch.setattr(bl, "AVAILABLE", False)
    assert np.array_equal(b.closed(P, Q), compiled)


def test_shafts_along_the_floor_through_a_wall_are_proved(floor):
    """Floor to floor (and ceiling to ceiling) across a wall: the rays run eps
    above the wall's bottom edge. Boxes of the members grown by MARGIN cross
    the wall below that edge, outside it, and never proved these; boxes of the
    rays' end points do, and every ray of the pairs proved is blocked."""
    s, tree, P, Q = floor
    z = s.elements.centroid[:, 2]
    low = np.zeros(tree.n_nodes, bool)
    for k in range(tree.n_nodes):                   # nodes of floor elements only (a few thousand)
        m = tree.order[tree.lo[k]:tree.hi[k]]
        low[k] = np.all(np.abs(z[m] - z.min()) < 1e-9) and np.all(s.elements.normal[m, 2] > 0.999)
    rng = np.random.default_rng(4)
    nodes = np.flatnonzero(low)
    a, b = rng.choice(nodes, 40_000), rng.choice(nodes, 40_000)
    new, old = _blockers(s, tree).closed(a, b), _blockers(s, tree, points=False).closed(a, b)
    assert not old.any()                            # member boxes: none along the floor
    assert new.sum() > 200
    sampler = link_rays.Sampler(tree, s.ff, s.ff.vis, seed=6)
    free, _, _ = sampler(a[new], b[new], 64)
    assert np.all(free == 0)


@pytest.mark.parametrize("rule", ["none", "fresh"])
def test_the_links_are_the_same_with_and_without_the_proof(floor, rule, monkeypatch):
    """(links.KEPT_RULE "fresh" too: its fresh rays skip the links the proof was
    asked about that stayed blocked, proved or traced.)"""
    monkeypatch.setattr(links, "KEPT_RULE", rule)
    s, tree, _, _ = floor
    ff = s.ff
    with_proof = links.refine(tree, ff)
    without = links.refine(tree, ff, prove_closed=False, stop_early=False)
    for f in ("p", "q", "coef", "a", "b", "g"):
        assert np.array_equal(getattr(with_proof, f), getattr(without, f)), f
    a, b = with_proof.stats, without.stats
    assert a["shafts_closed"] > 0 and b["shafts_closed"] == b["links_closed"] == 0
    assert a["rays"] < 0.8 * b["rays"]
    assert a["rays_shafts"] < 0.8 * b["rays_shafts"]              # the rounds that stop at a free ray
    assert a["rays_links"] == b["rays_links"]                     # the links' own first rays: all cast
    assert a["rays"] == sum(a[k] for k in ("rays_shafts", "rays_shafts_confirm", "rays_links",
                                          "rays_links_again", "rays_links_confirm", "rays_links_fresh"))


def _covers(cen, pts, query):
    """Whether the pieces of 4 unit squares in the plane z = 0 cover `query`
    (x0, x1, y0, y1) by blockers.py's grid."""
    from types import SimpleNamespace
    nrm = np.tile([0.0, 0.0, 1.0], (len(cen), 1))
    tree = build_tree(cen, nrm, np.ones(len(cen)), pts)
    el = SimpleNamespace(area=np.ones(len(cen)), centroid=cen, normal=nrm, diagonal=10.0)
    axis, plane, rect = bl._pieces(tree, el)
    g = SimpleNamespace(**dict(zip(("axis", "plane", "xs", "ys", "sat", "xo", "yo", "so"),
                                   bl._grids(axis, plane, rect, 1e-9))))
    return len(g.plane) == 1 and bool(bl._covered(g, 0, *(np.array([x]) for x in query))[0])


def test_a_hole_hidden_by_a_duplicate_is_not_covered():
    """A 2 x 2 grid of unit squares with the (1, 1) square replaced by a second
    copy of (0, 0): the areas sum to the rectangle's, but the duplicate test
    refuses the pieces holding both copies, so the hole stays open."""
    sq = np.array([[-.5, -.5, 0], [.5, -.5, 0], [.5, .5, 0], [-.5, -.5, 0], [.5, .5, 0], [-.5, .5, 0]])
    whole = np.array([[0.5, 0.5, 0], [1.5, 0.5, 0], [0.5, 1.5, 0], [1.5, 1.5, 0]], float)
    holed = np.array([[0.5, 0.5, 0], [1.5, 0.5, 0], [0.5, 1.5, 0], [0.5, 0.5, 0]], float)
    assert _covers(whole, whole[:, None] + sq[None], (0.1, 1.9, 0.1, 1.9))
    assert not _covers(holed, holed[:, None] + sq[None], (0.1, 1.9, 0.1, 1.9))
    assert not _covers(holed, holed[:, None] + sq[None], (1.1, 1.9, 1.1, 1.9))
    assert _covers(holed, holed[:, None] + sq[None], (1.1, 1.9, 0.1, 0.9))     # beside the hole


@pytest.mark.parametrize("n", [4, 8, 40])
def test_rounds_that_stop_at_a_free_ray_tell_the_same_shafts_open(floor, n):
    s, tree, P, Q = floor
    whole = link_rays.Sampler(tree, s.ff, s.ff.vis, seed=2)
    early = link_rays.Sampler(tree, s.ff, s.ff.vis, seed=2)
    f1, k1, c1 = whole(P[:20_000], Q[:20_000], n)
    f2, k2, c2 = early(P[:20_000], Q[:20_000], n, any_free=True)
    assert np.array_equal(f1 > 0, f2 > 0) and np.array_equal(k1, k2)
    assert c1 == 20_000 * n and c2 < c1
    assert early.counter == whole.counter                         # the next draws are the same too
    # a link all of whose rays are blocked had every one of them traced
    assert c2 >= n * int((f1 == 0).sum())


@pytest.mark.parametrize("j0, j1", [(3, 11), (0, 1)])
@pytest.mark.parametrize("jit", [True, False])
def test_a_range_of_a_link_s_rays_is_those_rays_of_the_whole_draw(floor, jit, j0, j1, monkeypatch):
    """(0, 1), a shaft test's first ray: the compiled draw finds the permutation's
    first entry in one pass over the keys, without sorting them."""
    s, tree, P, Q = floor
    if not jit:
        monkeypatch.setattr(link_rays, "AVAILABLE", False)
    elif not kernels.AVAILABLE:
        pytest.skip("numba is not installed")
    sampler = link_rays.Sampler(tree, s.ff, s.ff.vis, seed=0)
    ip, iq, n = P[:3000], Q[:3000], 16
    rows = np.arange(7, 3007)
    o, d = sampler.rays(ip, iq, n, 12345, rows=rows)
    o2, d2 = sampler.rays(ip, iq, n, 12345, rows=rows, j0=j0, j1=j1)
    assert np.array_equal(o2, o.reshape(-1, n, 3)[:, j0:j1].reshape(-1, 3))
    assert np.array_equal(d2, d.reshape(-1, n, 3)[:, j0:j1].reshape(-1, 3))


def test_a_room_with_no_axis_aligned_face_bakes_with_the_hierarchy():
    """A Cornell box turned 30 degrees about z has no face in an axis-aligned
    plane, so the proof has no planes at all: the hierarchy used to fail there
    (an IndexError building the grids of one empty plane). It must bake, prove
    nothing, and give the unturned box's answer."""
    from dataclasses import replace

    from interleaved_radiosity.solver.scenes import cornell_box, to_arrays
    plain = to_arrays(cornell_box(cell_size=10.0))
    a = np.radians(30.0)
    rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    turned = replace(plain, vertices=plain.vertices @ rz.T)
    out = []
    for sc in (plain, turned):
        # faces as they are: the default split's size follows the scene's box, which turning changes
        s = Solver(sc, SolveOptions(storage="hierarchy", corner_gather=False, coarse_divisions=0))
        s.advance()
        out.append(s.result().radiosity)
    grids = bl._grids(np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 4)), 1e-6)
    assert len(grids[0]) == 0 and len(grids[-1]) == 1, "no pieces: no planes"
    total = [x.sum(0) for x in out]
    np.testing.assert_allclose(total[1], total[0], rtol=0.01)

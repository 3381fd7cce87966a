"""The links' compiled kernels (solver/hierarchy/link_kernels.py) against the
numpy path they replace: the same classification of candidate pairs, the same
visibility rays bit for bit, and the same bake either way."""
import numpy as np
import pytest

from interleaved_radiosity.solver.hierarchy import link_kernels as lk
from interleaved_radiosity.solver.hierarchy import link_rays, links
from interleaved_radiosity.solver.hierarchy.apart import clustered_apart
from interleaved_radiosity.solver.hierarchy.matrix import exitance_estimate
from interleaved_radiosity.solver.hierarchy.tree import build_tree
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.scenes import cornell_box, to_arrays
from interleaved_radiosity.solver.solve import Solver
from interleaved_radiosity.solver.transport import kernels

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed: nothing compiled to compare")


@pytest.fixture(scope="module")
def box():
    """The Cornell box at 5 cm (blocks on the floor, a lamp under the ceiling):
    its tree with exitance estimates, and random candidate pairs of its nodes."""
    s = Solver(to_arrays(cornell_box(cell_size=0.05)), SolveOptions(storage="matrix", max_steps=1))
    el, ff = s.elements, s.ff
    tree = build_tree(el.centroid, el.normal, ff._area_open, el.tris.reshape(el.n, 6, 3),
                      special=clustered_apart(el, ff.vis, ff.open_frac))
    tree.with_estimates(exitance_estimate(el, s.initial), el.reflectance.max(1))
    rng = np.random.default_rng(7)
    N = tree.n_nodes
    P, Q = rng.integers(0, N, 100_000), rng.integers(0, N, 100_000)
    Q[:500] = P[:500]                                   # some nodes with themselves
    return s, tree, P, Q


def _args(s, tree):
    eps = 1e-7 * s.elements.diagonal
    return tree.child[:, 0] < 0, tree.planar(np.arange(tree.n_nodes), eps), eps


def test_every_code_is_exercised_and_the_compiled_classification_agrees(box):
    s, tree, P, Q = box
    leaf, planar, eps = _args(s, tree)
    c1, r1, m1 = links._classify_numpy(tree, P, Q, leaf, planar, eps, 0.5, 5e-4)
    c2, r2, m2 = links._classify(tree, P, Q, leaf, planar, eps, 0.5, 5e-4)
    assert np.all(np.bincount(c1, minlength=7) > 0), "a code never occurs: the sample tests too little"
    # the same float64 arithmetic; libm and numpy's vector arccos may differ
    # in the last bit, which can flip a pair sitting exactly on a threshold
    assert (c1 != c2).mean() < 1e-4
    refined = (c1 == lk.SPLIT) | (c1 == lk.SHAFT)
    assert (r1[refined] != r2[refined]).mean() < 1e-4
    same = c1 == c2
    assert np.allclose(m1[same], m2[same], rtol=1e-9, atol=0)


def test_culled_and_element_pairs_leave_the_classification_without_an_oracle_value(box):
    """The compiled kernel stops at a pair's cull or at two leaves (nobody reads
    their m, a quarter of the pairs on the floor); both paths then give m = 0
    there, and the oracle's m (mostly > 0) everywhere else."""
    s, tree, P, Q = box
    leaf, planar, eps = _args(s, tree)
    for code, reason, moves in (links._classify_numpy(tree, P, Q, leaf, planar, eps, 0.5, 5e-4),
                                links._classify(tree, P, Q, leaf, planar, eps, 0.5, 5e-4)):
        gone = (code == lk.CULL) | (code == lk.ELEM)
        assert gone.sum() > 1000 and np.all(moves[gone] == 0)
        read = (code == lk.ACCEPT) | (code == lk.SHAFT) | ((code == lk.SPLIT) & (reason != lk.NEAR))
        assert (moves[read] > 0).mean() > 0.5


def test_pairs_refined_as_too_close_leave_before_the_oracle(box):
    """A pair too close for a link (ratio >= theta, refined with reason NEAR)
    gets m = 0 from both paths (nobody reads it; the kernel skips the oracle's
    trigonometry and, when no cone can cull it, the cones' angles too), and the
    codes and reasons are those the oracle would give: with a theta over 1
    (pairs at ratio 1 to theta are then shafts or refined for facing, and read)
    both paths still agree."""
    s, tree, P, Q = box
    leaf, planar, eps = _args(s, tree)
    for theta in (0.5, 1.5):
        got = [links._classify_numpy(tree, P, Q, leaf, planar, eps, theta, 5e-4),
               links._classify(tree, P, Q, leaf, planar, eps, theta, 5e-4)]
        for code, reason, moves in got:
            near = (code == lk.SPLIT) & (reason == lk.NEAR)
            assert near.sum() > 1000 and np.all(moves[near] == 0)
        (c1, r1, m1), (c2, r2, m2) = got
        refined = (c1 == lk.SPLIT) | (c1 == lk.SHAFT)
        assert (c1 != c2).mean() < 1e-4 and (r1[refined] != r2[refined]).mean() < 1e-4
        same = c1 == c2
        assert np.allclose(m1[same], m2[same], rtol=1e-9, atol=0)
        if theta > 1:
            facing = (r1 == lk.FACING) & ((c1 == lk.SHAFT) | (c1 == lk.SPLIT))
            assert facing.any() and (m1[facing] > 0).any()


@pytest.mark.parametrize("n", [4, 8, 40])
def test_the_compiled_rays_are_the_numpy_rays_bit_for_bit(box, n):
    s, tree, P, Q = box
    leaf, planar, eps = _args(s, tree)
    code, _, _ = links._classify_numpy(tree, P, Q, leaf, planar, eps, 0.5, 5e-4)
    ip, iq = P[code == lk.ACCEPT][:3000], Q[code == lk.ACCEPT][:3000]
    sampler = link_rays.Sampler(tree, s.ff, s.ff.vis, seed=3)
    o1, d1 = link_rays._rays_numpy(tree, sampler.cum, sampler.ends, ip, iq, n, 2**63 + 12345)
    o2, d2 = sampler.rays(ip, iq, n, 2**63 + 12345)
    assert o1.dtype == o2.dtype == np.float32
    assert np.array_equal(o1, o2) and np.array_equal(d1, d2)
    # and batches cut anywhere draw the same rays (the counter is per link and ray)
    o3, _ = sampler.rays(ip[1000:], iq[1000:], n, 2**63 + 12345 + 3 * 1000 * n)
    assert np.array_equal(o3, o2[1000 * n:])


def test_rays_end_on_members_of_their_links_ends(box):
    s, tree, P, Q = box
    leaf, planar, eps = _args(s, tree)
    code, _, _ = links._classify_numpy(tree, P, Q, leaf, planar, eps, 0.5, 5e-4)
    ip, iq = P[code == lk.ACCEPT][:2000], Q[code == lk.ACCEPT][:2000]
    sampler = link_rays.Sampler(tree, s.ff, s.ff.vis, seed=0)
    n = 8
    o, d = sampler.rays(ip, iq, n, 0)
    t = o.astype(np.float64) + d
    for k in range(0, len(o), 53):
        link = k // n
        for node, x, tol in ((ip[link], o[k].astype(np.float64), 0.0), (iq[link], t[k], 1e-6)):
            members = tree.order[tree.lo[node]:tree.hi[node]]
            gap = np.abs(link_rays.ray_ends(s.ff)[members].reshape(-1, 3) - x).max(1).min()
            assert gap <= tol * s.elements.diagonal


def test_the_bake_is_the_same_with_and_without_the_kernels(monkeypatch):
    sc = to_arrays(cornell_box(cell_size=0.1))
    opts = SolveOptions(storage="hierarchy", corner_gather=False, tolerance=1e-6)
    with_jit = Solver(sc, opts)
    with_jit.advance()
    monkeypatch.setattr(links, "AVAILABLE", False)            # the classification
    monkeypatch.setattr(link_rays, "AVAILABLE", False)        # the links' rays
    without = Solver(sc, opts)
    without.advance()
    La, Lb = with_jit.rows.links, without.rows.links
    assert abs(len(La.p) - len(Lb.p)) <= 0.001 * len(La.p)
    assert abs(len(La.a) - len(Lb.a)) <= 0.001 * len(La.a)
    A = with_jit.elements.area
    rel = np.abs(with_jit.state.B - without.state.B) / np.maximum(without.state.B, 1e-3 * without.state.B.max())
    assert (A @ rel.mean(1)) / A.sum() < 1e-3


def test_far_sources_compiled_and_numpy_agree():
    from interleaved_radiosity.solver.hierarchy import gather
    s = Solver(to_arrays(cornell_box(cell_size=0.05)), SolveOptions(storage="hierarchy", max_steps=1))
    view = s.rows.gather_view(s.elements, s.ff)
    ue = np.arange(0, s.elements.n, 3)
    skip = s.elements.emission.max(1) > 0
    top, w = view.far_sources(ue, 16, skip)
    t2, w2 = top.copy(), w.copy()
    H, el = view.H, view.el
    # the numpy path on the same inputs
    orig = gather.lk.AVAILABLE
    try:
        gather.lk.AVAILABLE = False
        t3, w3 = view.far_sources(ue, 16, skip)
    finally:
        gather.lk.AVAILABLE = orig
    assert np.mean((w2 > 0).sum(1) == 16) > 0.8, "most elements have all 16 far sources"
    assert np.array_equal(t2, t3)
    assert np.allclose(w2, w3, rtol=1e-12, atol=0)
    assert not skip[t2[w2 > 0]].any(), "no emitter is a far probe"


@pytest.mark.parametrize("any_free", [False, True])
def test_the_samplers_free_fractions_are_the_share_of_its_own_rays_that_are_free(box, any_free):
    """Sampler counts each link's free rays part by part (no per-ray answer
    matrix); the fraction must be the mean of the n answers of the rays it
    draws, closed links and, for a shaft test, the rays after a free one
    counted blocked, traced here one by one from the same draws."""
    s, tree, P, Q = box
    leaf, planar, eps = _args(s, tree)
    code, _, _ = links._classify_numpy(tree, P, Q, leaf, planar, eps, 0.5, 5e-4)
    ip, iq = P[code == lk.ACCEPT][:6000], Q[code == lk.ACCEPT][:6000]
    n = 4
    closed = np.zeros(len(ip), bool)
    closed[::7] = True
    sampler = link_rays.Sampler(tree, s.ff, s.ff.vis, seed=5)
    base = sampler.counter
    free, k, traced = sampler(ip, iq, n, closed, any_free)
    o, d = sampler.rays(ip, iq, n, base)
    hit = s.ff.vis.segments_free(o, d).reshape(len(ip), n)
    hit[closed] = False
    if any_free:                      # the first ray alone; the other n - 1 only when it was blocked
        hit[hit[:, 0], 1:] = False
    assert np.array_equal(free, hit.mean(1)) and np.all(k == n)
    assert 0 < free.mean() < 1 and np.all(free[closed] == 0)
    open_ = ~closed
    assert traced == (open_.sum() * n if not any_free else open_.sum() + (open_ & ~hit[:, 0]).sum() * (n - 1))

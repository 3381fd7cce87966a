"""The hierarchical solver (solver/hierarchy/): its tree, its links' transfer,
and its bakes against oracles nobody here wrote (analytic form factors, the
furnace) and against the dense exact solve of the same elements."""
import numpy as np
import pytest

import importlib
from interleaved_radiosity.solver.geometry.elements import build_elements
from interleaved_radiosity.solver.geometry.visibility import Visibility
from interleaved_radiosity.solver.hierarchy import apart, links
from interleaved_radiosity.solver.hierarchy.matrix import _field, build
from interleaved_radiosity.solver.hierarchy.tree import build_tree
from interleaved_radiosity.solver.iterate.error import perror_stats
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.scene import SceneError
from interleaved_radiosity.solver.scenes import closed_box, cornell_box, to_arrays
from interleaved_radiosity.solver.solve import Solver, solve
from interleaved_radiosity.solver.transport.formfactor import FormFactors

from solver_helpers import quads_to_arrays

FLOOR = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]       # faces +z
WALL = [(0, 0, 0), (0, 0, 1), (1, 0, 1), (1, 0, 0)]        # y = 0, faces +y


def _down(c):
    return [(0, 0, c), (0, 1, c), (1, 1, c), (1, 0, c)]    # faces -z


def parallel_squares(c):
    """Hottel's closed form: unit squares facing each other at distance c."""
    x = y = 1.0 / c
    return 2 / (np.pi * x * y) * (
        0.5 * np.log((1 + x * x) * (1 + y * y) / (1 + x * x + y * y))
        + x * np.sqrt(1 + y * y) * np.arctan(x / np.sqrt(1 + y * y))
        + y * np.sqrt(1 + x * x) * np.arctan(y / np.sqrt(1 + x * x))
        - x * np.arctan(x) - y * np.arctan(y))


def _hierarchy(arr, max_size, **kw):
    arr = arr.validated()
    el = build_elements(arr, max_size)
    vis = Visibility(arr.vertices[arr.triangles])
    ff = FormFactors(el, vis, cache_memory_mb=0)
    initial = el.emission + el.reflectance          # a flat estimate: only its ratios matter
    return el, ff, build(el, ff, initial, **kw)


def _face_factor(el, H, a, b):
    """F from face a to face b through the hierarchy."""
    x = (el.face == b).astype(float)
    return H.times(x)[el.face == a].sum() / el.area[el.face == a].sum()


@pytest.fixture(scope="module")
def cornell():
    """The Cornell box at 5 cm with both storages over the same elements."""
    sc = to_arrays(cornell_box(cell_size=0.05))
    s = Solver(sc, SolveOptions(storage="hierarchy", corner_gather=False))
    G = FormFactors(s.elements, s.visibility, cache_memory_mb=0).dense().astype(np.float64)
    return sc, s, G


# ------------------------------------------------------------------ the tree
def test_tree_nodes_bound_their_members(cornell):
    _, s, _ = cornell
    el, A = s.elements, s.ff._area_open
    # the solver's own tree lets go of its refinement fields once the links are made: the same tree afresh
    t = build_tree(el.centroid, el.normal, A, el.tris.reshape(el.n, 6, 3),
                   special=apart.clustered_apart(el, s.ff.vis, s.ff.open_frac))
    assert np.array_equal(t.order, s.rows.tree.order) and np.array_equal(t.centre, s.rows.tree.centre)
    assert sorted(t.order) == list(range(el.n))
    leaf = t.child[:, 0] < 0
    assert np.all(t.hi[leaf] - t.lo[leaf] == 1)
    assert np.array_equal(np.sort(t.leaf_of), np.flatnonzero(leaf))
    inner = ~leaf
    assert np.all(t.lo[t.child[inner, 0]] == t.lo[inner])
    assert np.all(t.hi[t.child[inner, 0]] == t.lo[t.child[inner, 1]])
    assert np.all(t.hi[t.child[inner, 1]] == t.hi[inner])
    # every member of every node: area sums, normal cones and slabs hold
    size = t.hi - t.lo
    node = np.repeat(np.arange(t.n_nodes), size)
    member = t.order[np.concatenate([np.arange(a, b) for a, b in zip(t.lo, t.hi)])]
    assert np.allclose(np.bincount(node, A[member]), t.area)
    ang = np.arccos(np.clip(np.einsum("ij,ij->i", el.normal[member], t.normal[node]), -1, 1))
    assert np.all(ang <= t.cone[node] + 1e-7)
    pts = el.tris[member].reshape(len(member), 6, 3)
    proj = np.einsum("lkc,lc->lk", pts, t.normal[node])
    assert np.all(proj.min(1) >= t.slab[node, 0] - 1e-9)
    assert np.all(proj.max(1) <= t.slab[node, 1] + 1e-9)


# ---------------------------------------------------------- the link transfer
def test_field_is_first_order_in_the_members_offsets():
    """The dipole expansion's error falls as (size / distance)^2; the centres'
    point value alone (no dipole, no gradient) only as size / distance."""
    rng = np.random.default_rng(3)
    errs, mono = [], []
    d = np.array([0.0, 1.0, 1.3])
    ns = np.tile([0.0, 0.6, 0.8], (40, 1))
    nr = np.tile([0.0, -0.6, -0.8], (40, 1))
    X = rng.uniform(0.5, 1.5, 40)
    u0, v0 = rng.uniform(-1, 1, (2, 40, 3))
    for scale in (0.2, 0.1, 0.05):
        u, v = u0 * scale, v0 * scale                            # sources about 0, receivers about d
        D = d + v[:, None, :] - u[None, :, :]                       # (recv, src, 3)
        r2 = (D ** 2).sum(-1)
        exact = (-(np.einsum("jc,jsc->js", nr, D)) * np.einsum("sc,jsc->js", ns, D) / r2 ** 2 / np.pi) @ X
        W = (ns * X[:, None]).sum(0)[None, :, None]
        M = np.einsum("sa,sk->ak", ns * X[:, None], u)[None, :, :, None]
        h, g = _field(d[None], np.array([1 / np.pi]), W, M)
        approx = np.einsum("jc,jc->j", nr, h[0, :, 0][None, :] + v @ g[0, :, :, 0].T)
        errs.append(np.abs(approx - exact).max() / np.abs(exact).max())
        h0, _ = _field(d[None], np.array([1 / np.pi]), W, 0 * M)
        mono.append(np.abs(nr @ h0[0, :, 0] - exact).max() / np.abs(exact).max())
    assert errs[2] < 0.006 and errs[0] < 0.06
    assert errs[1] / errs[2] > 3.0, errs               # second order: x4 per halving
    assert mono[1] / mono[2] < 2.5 and mono[2] > 10 * errs[2], mono


@pytest.mark.parametrize("c", [1.0, 3.0])
def test_parallel_squares_against_the_closed_form(c):
    """Within 3% at the default opening threshold, within 1% at a tight one:
    the links' error is second order in cluster size over distance."""
    exact = parallel_squares(c)
    el, _, H = _hierarchy(quads_to_arrays([FLOOR, _down(c)]), 0.1)
    assert H.links.stats["cluster_links"] > 0
    assert _face_factor(el, H, 0, 1) == pytest.approx(exact, rel=0.03)
    el, _, H = _hierarchy(quads_to_arrays([FLOOR, _down(c)]), 0.1, theta=0.2)
    assert H.links.stats["cluster_links"] > 0
    assert _face_factor(el, H, 0, 1) == pytest.approx(exact, rel=0.01)


def test_perpendicular_squares_sharing_an_edge():
    el, _, H = _hierarchy(quads_to_arrays([FLOOR, WALL]), 0.1)
    assert _face_factor(el, H, 0, 1) == pytest.approx(0.20004, rel=0.01)


def test_the_transfer_is_exactly_symmetric(cornell):
    _, s, _ = cornell
    rng = np.random.default_rng(0)
    x, y = rng.random((2, s.elements.n))
    assert x @ s.rows.times(y) == pytest.approx(y @ s.rows.times(x), rel=1e-12)


def test_the_transfer_is_close_to_the_full_matrix(cornell):
    _, s, G = cornell
    X = s.elements.emission + np.random.default_rng(1).random((s.elements.n, 3))
    H = s.rows
    c = H.c.copy()
    H.c[:] = 1.0
    try:
        Y = H.times(X)
    finally:
        H.c[:] = c
    assert np.abs(Y - G @ X).sum() / np.abs(G @ X).sum() < 0.02


# ------------------------------------------------------------------- bakes
@pytest.mark.parametrize("rho", [0.5, 0.9])
def test_furnace(rho):
    """Closed box, uniform emission and reflectance: B = E / (1 - rho)."""
    sc = to_arrays(closed_box(cells=8, reflectance=rho), two_sided_emitters=False)
    r = solve(sc, SolveOptions(storage="hierarchy", tolerance=1e-9, max_steps=10**7, corner_gather=False))
    assert r.stats["storage"] == "hierarchy" and r.stats["closed"]
    assert r.stats["links"]["cluster_links"] > 0
    E = r.elements.emission
    assert np.allclose(r.radiosity, E / (1 - rho), rtol=1e-6)


def test_agrees_with_the_dense_exact_solve(cornell):
    sc, s, _ = cornell
    r = solve(sc, SolveOptions(storage="hierarchy", reference=True, reference_kind="exact", tolerance=1e-7,
                               corner_gather=False))
    assert r.stats["storage"] == "hierarchy" and r.stats["reference"]["kind"] == "exact"
    assert r.perror["all"]["mean"] < 0.01, r.perror["all"]


def test_partly_visible_links_are_held_per_receiver():
    """A partly visible link gives every member of its ends the same visibility, so
    where its shadow falls whole on a receiver, that receiver's error is the link's
    m max(V, 1 - V), not the m min(V, 1 - V) the link has on average: the shadow
    factor refines such links at a tenth of the tolerance. On the Cornell box at
    3 cm (2,649 elements), link tolerance 1e-3: 0.98% from the dense exact solve
    with the factor (1,666,490 rays), 1.98% without it (1,341,114 rays; 5e-4, the
    default before the factor, took 1,988,880 rays for 1.20%)."""
    sc = to_arrays(cornell_box(cell_size=0.03))
    base = dict(storage="hierarchy", tolerance=1e-6, corner_gather=False, link_tolerance=1e-3)
    r = solve(sc, SolveOptions(reference=True, reference_kind="exact", link_shadow_factor=0.1, **base))
    assert r.elements.n > 2500 and r.stats["reference"]["kind"] == "exact"
    assert r.perror["all"]["mean"] < 0.0125, r.perror["all"]
    flat = solve(sc, SolveOptions(link_shadow_factor=1.0, **base))
    assert perror_stats(flat.radiosity, r.reference, r.elements.area)["all"]["mean"] > 0.016


def _slats(n, cover, z=0.5):
    """n slats across the unit square at height z, covering `cover` of it (both faces)."""
    out = []
    for i in range(n):
        y0, y1 = i / n, i / n + cover / n
        out += [[(0, y0, z), (1, y0, z), (1, y1, z), (0, y1, z)], [(0, y0, z), (0, y1, z), (1, y1, z), (1, y0, z)]]
    return out


@pytest.fixture(scope="module")
def slatted():
    """A lit floor under a ceiling with slats between covering 70% (V about 0.3):
    its elements, form factors and the dense G."""
    quads = [FLOOR, _down(1.0)] + _slats(4, 0.7)
    em = [[1.0] * 3] + [[0.0] * 3] * (len(quads) - 1)
    arr = quads_to_arrays(quads, emission=em)
    arr = arr.validated()
    el = build_elements(arr, 0.1)
    ff = FormFactors(el, Visibility(arr.vertices[arr.triangles]), cache_memory_mb=0)
    return arr, el, ff, ff.dense().astype(np.float64)


def test_kept_links_carry_their_visibility_through_slats(slatted, monkeypatch):
    """Which links are kept depends on their rays' answer: at the shadow factor's
    0.1, a link through the slats whose 4 rays are all blocked was dropped and one
    with a mid answer refined, so the kept ones carried less than their V (with
    the kept V from the deciding rays, the ceiling got 25% too little of the
    floor's light at this tolerance, 5.8% at 3e-3). From rays drawn after the
    decision the kept V is unbiased: within a few per cent of the dense G
    (links.KEPT_RULE "fresh", not the default: benchmarks/README.md, "The kept
    links' bias")."""
    monkeypatch.setattr(links, "KEPT_RULE", "fresh")
    _, el, ff, G = slatted
    H = build(el, ff, el.emission + el.reflectance, tol=1e-2, shadow_factor=0.1)
    assert H.links.stats["cluster_links"] > 1000 and H.links.stats["element_links"] == 0
    H.c[:] = 1.0
    x = (el.face == 0).astype(float)
    top = el.face == 1
    assert H.times(x)[top].sum() / (G @ x)[top].sum() == pytest.approx(1.0, abs=0.05)


def test_floor_under_a_block_stays_dark(cornell):
    """The floor under the blocks (no bottom faces) sees only the blocks' backs:
    clustered with the lit floor around it, it took the floor's light."""
    sc, s, _ = cornell
    el = s.elements
    inside = apart.partly_inside(el, s.visibility)
    under = inside & (el.normal[:, 2] > 0.9) & (el.centroid[:, 2] < 1e-6)
    assert under.sum() >= 4
    r = solve(sc, SolveOptions(storage="hierarchy", reference=True, reference_kind="exact", tolerance=1e-7,
                               corner_gather=False))
    lit = r.reference[~under & (el.normal[:, 2] > 0.9)].mean()
    dark = under & (r.reference.max(1) < 0.005 * lit)         # wholly under a block
    assert dark.sum() >= 4
    assert np.all(r.radiosity[dark] < 0.02 * lit)


def test_energy_never_grows_in_an_open_scene():
    """Row sums of F stay at most 1 (the cap) and the bounce stays a contraction."""
    arr = quads_to_arrays([FLOOR, _down(0.3), WALL], reflectance=0.9, emission=[1.0, 0, 0])
    r = solve(arr, SolveOptions(storage="hierarchy", max_element_size=0.05, tolerance=1e-9,
                                max_steps=10**7, corner_gather=False))
    s = Solver(arr, SolveOptions(storage="hierarchy", max_element_size=0.05))
    assert s.rows.row_sums(s.elements.area).max() <= 1 + 1e-6
    A = r.elements.area
    emitted = (A[:, None] * r.elements.emission).sum(0)
    assert np.all((A[:, None] * r.radiosity).sum(0) <= emitted / (1 - 0.9) + 1e-9)


def test_auto_picks_the_matrix_for_small_scenes_and_the_hierarchy_beyond(monkeypatch):
    sc = to_arrays(cornell_box(cell_size=0.1))
    r = solve(sc, SolveOptions(tolerance=1e-3))
    assert r.stats["storage"] == "matrix"
    monkeypatch.setattr(importlib.import_module("interleaved_radiosity.solver.solve"), "HIERARCHY_FROM", 10)
    r = solve(sc, SolveOptions(tolerance=1e-3))
    assert r.stats["storage"] == "hierarchy"
    assert r.stats["links"]["bytes"] > 0
    assert r.corners is not None      # the corners' gather runs through the links too


def test_options_are_checked():
    with pytest.raises(ValueError, match="storage"):
        SolveOptions(storage="tree").validate()
    with pytest.raises(ValueError, match="link_theta"):
        SolveOptions(link_theta=1.5).validate()


def test_a_step_is_one_iteration_over_the_links(cornell):
    """max_steps counts conjugate-gradient iterations: a 200,000-element bake is
    not stopped after one (a step of block Gauss-Seidel is a row)."""
    sc, s, _ = cornell
    r = solve(sc, SolveOptions(storage="hierarchy", tolerance=0, max_steps=7, corner_gather=False))
    assert r.stop_reason == "max_steps"
    assert r.stats["steps"] == 7
    assert r.stats["gathers"] == 7 * r.stats["elements"]


def test_links_over_the_memory_budget_are_refused_with_a_message():
    sc = to_arrays(cornell_box(cell_size=0.1))
    with pytest.raises(SceneError, match="memory budget"):
        Solver(sc, SolveOptions(storage="hierarchy", memory_budget_mb=0.01))


def test_the_corners_final_gather_runs_through_the_hierarchy(cornell):
    """Corners evaluated at their points through the hierarchy's links
    (hierarchy/gather.py) agree with the full matrix's final gather."""
    sc, _, _ = cornell
    res = {}
    for storage in ("matrix", "hierarchy"):
        s = Solver(sc, SolveOptions(storage=storage, tolerance=1e-6))
        s.advance()
        res[storage] = s.result(corners=True)
    a, b = res["matrix"].corners, res["hierarchy"].corners
    assert b is not None and b.shape == a.shape
    lit = a.max(-1) > 0
    rel = np.abs(a - b)[lit] / np.maximum(a[lit], 1e-3 * a.max())
    assert rel.mean() < 0.02                    # 0.7% measured
    # and they are not the element values: the gather moved the corners
    el = res["hierarchy"].elements
    flat = res["hierarchy"].radiosity[el.corner_element]
    assert (np.abs(flat - a)[lit] / np.maximum(a[lit], 1e-3 * a.max())).mean() > 2 * rel.mean()


def test_the_hierarchy_serves_the_solve_s_own_element_entries(cornell):
    _, s, G = cornell
    view = s.rows.gather_view(s.elements, s.ff)
    a, b = view.near_pairs
    assert len(a) > 100
    got = view.entries(a, b)
    want = G[a, b] * s.rows.c[a] * s.rows.c[b]
    # the lamp gap's pairs (0.1 mm under the ceiling) carry the graded cover
    # factor of transport/gap.py, the rest the form factors' own
    from interleaved_radiosity.solver.transport.gap import cover_G, find_cavities
    cav = find_cavities(s.elements)
    n = s.elements.n
    gap_key = np.minimum(cav.c, cav.j) * n + np.maximum(cav.c, cav.j)
    in_gap = np.isin(np.minimum(a, b) * n + np.maximum(a, b), gap_key)
    assert in_gap.any()
    assert np.allclose(got[~in_gap], want[~in_gap], rtol=1e-5, atol=1e-12 * G.max())
    k = np.flatnonzero(in_gap)
    graded = cover_G(s.elements, a[k], b[k]) * s.rows.c[a[k]] * s.rows.c[b[k]]
    assert np.allclose(got[k], graded, rtol=1e-5)

"""Rays decided without Embree (solver/geometry/clear.py): what clear.py
calls free or blocked Embree calls so too, so every entry point of Visibility
gives the same answers with it as without, and so does a whole bake; the
compiled and numpy paths decide alike; most rays of a box with blocks are
never traced; the cases near an edge or a plane are left to Embree; too many
triangles: no filter."""
import numpy as np
import pytest

from interleaved_radiosity.solver import SolveOptions
from interleaved_radiosity.solver.geometry import clear, visibility
from interleaved_radiosity.solver.geometry.occluders import simplify
from interleaved_radiosity.solver.geometry.visibility import Visibility
from interleaved_radiosity.solver.scenes import cornell_box, to_arrays
from interleaved_radiosity.solver.solve import Solver


@pytest.fixture(scope="module")
def box():
    arr = to_arrays(cornell_box(cell_size=0.1)).validated()
    tri = arr.vertices[arr.triangles]
    occ, _ = simplify(tri)
    return arr, occ


def _segments(arr, rng, k):
    """Segments between random points on random faces (eps off them, as the solver's
    rays are), plus segments grazing the faces' planes and edges."""
    tri = arr.vertices[arr.triangles]
    i, j = rng.integers(0, len(tri), k), rng.integers(0, len(tri), k)

    def point(t):
        u, v = rng.random(k), rng.random(k)
        flip = u + v > 1
        u, v = np.where(flip, 1 - u, u), np.where(flip, 1 - v, v)
        return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    p, q = point(tri[i]), point(tri[j])
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1)[:, None]
    # a third of them exactly along a face's plane through its vertex: the edge cases
    m = k // 3
    q[:m] = tri[i[:m], 0] + (tri[i[:m], 1] - tri[i[:m], 0]) * rng.random(m)[:, None] * 3
    return p, n[i], q, n[j]


# the built-in box's occluders are 146 triangles (its walls slightly skewed: 63
# planes at the grouping's rounding), over MAX_TRIANGLES: the tests raise it
MANY = 256


def test_filtered_answers_are_embrees(box, monkeypatch):
    arr, occ = box
    monkeypatch.setattr(clear, "MAX_TRIANGLES", MANY)
    rng = np.random.default_rng(3)
    p, np_, q, nq = _segments(arr, rng, 60_000)
    with_f = Visibility(occ, threads=2)
    monkeypatch.setattr(visibility, "CLEAR_FILTER", False)
    plain = Visibility(occ, threads=2)
    assert with_f._groups is not None and plain._groups is None
    a, b = with_f.visible(p, np_, q, nq), plain.visible(p, np_, q, nq)
    np.testing.assert_array_equal(a, b)
    assert 0.05 < b.mean() < 0.95, "the segments should be both free and blocked"
    # the pre-built entry points, o -> o + d and unit rays with a length
    o = np.ascontiguousarray(with_f.local(p).astype(np.float32))
    d = np.ascontiguousarray((with_f.local(q) - with_f.local(p)).astype(np.float32))
    np.testing.assert_array_equal(with_f.segments_free(o, d), plain.segments_free(o, d))
    L = np.linalg.norm(d, axis=1)
    u = np.ascontiguousarray(d / np.maximum(L, 1e-12)[:, None], np.float32)
    t = (L * rng.uniform(0.2, 1.2, len(L))).astype(np.float32)
    np.testing.assert_array_equal(with_f.segments_run(o, u, t), plain.segments_run(o, u, t))
    # these segments start on the faces themselves (no offset, a third of them along
    # an edge's line): about half are left to Embree (0.47 when written)
    assert with_f.rays_untraced > 0.3 * with_f.rays_cast
    assert plain.rays_untraced == 0


def test_same_bake_with_and_without_the_filter(monkeypatch):
    monkeypatch.setattr(clear, "MAX_TRIANGLES", MANY)
    arr = to_arrays(cornell_box(cell_size=0.1)).validated()
    opts = SolveOptions(method="gathering", tolerance=1e-3)
    s1 = Solver(arr, opts)
    s1.advance()
    r1 = s1.result(corners=True)
    monkeypatch.setattr(visibility, "CLEAR_FILTER", False)
    s2 = Solver(arr, opts)
    s2.advance()
    r2 = s2.result(corners=True)
    assert s1.visibility.rays_cast == s2.visibility.rays_cast
    assert s1.visibility.rays_untraced > 0.95 * s1.visibility.rays_cast and s2.visibility.rays_untraced == 0
    np.testing.assert_array_equal(s1.rows.G, s2.rows.G)
    np.testing.assert_array_equal(r1.radiosity, r2.radiosity)
    np.testing.assert_allclose(r1.corners, r2.corners, rtol=1e-12, atol=1e-15)


def test_compiled_and_numpy_filters_agree(box, monkeypatch):
    arr, occ = box
    monkeypatch.setattr(clear, "MAX_TRIANGLES", MANY)
    vis = Visibility(occ, threads=1)
    rng = np.random.default_rng(5)
    p, n_p, q, n_q = _segments(arr, rng, 20_000)
    p, q = p + 1e-3 * n_p, q + 1e-3 * n_q             # off the faces, as the solver's rays start
    o = np.ascontiguousarray(vis.local(p).astype(np.float32))
    d = np.ascontiguousarray((vis.local(q) - vis.local(p)).astype(np.float32))
    t = rng.uniform(0, 1.5, len(o)).astype(np.float32)
    assert clear.AVAILABLE, "numba did not import: make venv installs it"
    got = clear.decide(vis._groups, o, d, t)
    ref = clear._decide_numpy(vis._groups, o.astype(np.float64), d.astype(np.float64), t.astype(np.float64))
    np.testing.assert_array_equal(got, ref)
    assert {clear.FREE, clear.BLOCKED} <= set(np.unique(got).tolist())


def test_decisions_on_one_triangle():
    tri = np.array([[[0.0, 0.0, 0.0], [0.4, 0.0, 0.0], [0.0, 0.4, 0.0]]], np.float32)
    g = clear.plane_groups(tri)
    seg = np.array([
        [[0.1, 0.1, 0.2], [0.1, 0.1, -0.2]],        # through the inside: blocked
        [[0.1, 0.1, 0.2], [0.1, 0.1, 0.01]],        # stops above it: free
        [[0.5, 0.5, 0.2], [0.5, 0.5, -0.2]],        # through the plane outside an edge: free
        [[0.0, 0.0, 0.2], [0.0, 0.0, -0.2]],        # through a vertex: Embree
        [[0.2, 0.0, 0.2], [0.2, 0.0, -0.2]],        # through an edge: Embree
        [[0.1, 0.1, 0.2], [0.1, 0.1, 0.0]],         # ends on it: Embree
        [[-0.1, 0.1, 0.0], [0.3, 0.05, 0.0]],       # along its plane: Embree
    ], np.float32)
    o, d = np.ascontiguousarray(seg[:, 0]), np.ascontiguousarray(seg[:, 1] - seg[:, 0])
    want = [clear.BLOCKED, clear.FREE, clear.FREE, clear.UNSURE, clear.UNSURE, clear.UNSURE, clear.UNSURE]
    assert clear.decide(g, o, d).tolist() == want
    ref = clear._decide_numpy(g, o.astype(np.float64), d.astype(np.float64), np.ones(len(o)))
    assert ref.tolist() == want
    # the same as unit rays with a length
    L = np.linalg.norm(d, axis=1).astype(np.float32)
    assert clear.decide(g, o, np.ascontiguousarray(d / L[:, None]), L).tolist() == want


def test_groups_hold_their_triangles_and_many_triangles_turn_the_filter_off():
    rng = np.random.default_rng(1)
    tri = rng.random((30, 3, 3)).astype(np.float32)            # 30 planes
    g = clear.plane_groups(tri)
    assert g is not None and len(g.box) == 30 and g.start[-1] == 30
    for k, row in enumerate(g.box):                            # each group's triangle inside its slab and box
        t = g.tri[g.start[k]]
        v = next(x.astype(np.float64) for x in tri if np.allclose(np.cross(x[1] - x[0], x[2] - x[0]) @ t[:3], 0,
                                                                 atol=1e-5) is False or True
                 if abs(x.astype(np.float64) @ t[:3] - t[3]).max() < 1e-6)
        assert (v @ row[:3] >= row[3]).all() and (v @ row[:3] <= row[4]).all()
        assert (v >= row[5:8]).all() and (v <= row[8:]).all()
        for e in range(3):                                     # its vertices on the inner side of each edge
            assert (v @ t[4 + 4 * e:7 + 4 * e] - t[7 + 4 * e] >= -1e-9).all()
    assert clear.plane_groups(rng.random((clear.MAX_TRIANGLES + 1, 3, 3)).astype(np.float32)) is None

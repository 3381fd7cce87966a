"""The occlusion mesh: merged patches must block exactly the segments the grid blocks."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from interleaved_radiosity.solver.transport.formfactor import FormFactors
from interleaved_radiosity.solver.geometry.elements import build_elements
from interleaved_radiosity.solver.scenes import cornell_box, to_arrays
from interleaved_radiosity.solver.geometry.visibility import Visibility
from interleaved_radiosity.solver.geometry.occluders import simplify


def grid(cells, k=6, z=0.0, size=1.0):
    """Triangles of the cells (i, j) of a k x k grid on the plane z, two per cell."""
    h = size / k
    out = []
    for i, j in cells:
        a, b = np.array([i * h, j * h, z]), np.array([(i + 1) * h, j * h, z])
        c, d = np.array([(i + 1) * h, (j + 1) * h, z]), np.array([i * h, (j + 1) * h, z])
        out += [[a, b, c], [a, c, d]]
    return np.array(out, float)


def full_grid(k=6, **kw):
    return grid([(i, j) for i in range(k) for j in range(k)], k, **kw)


def test_full_grid_becomes_its_outline():
    tri, stats = simplify(full_grid())
    assert stats["patches_merged"] == 1
    assert len(tri) == 2


@pytest.mark.parametrize("cells, merged", [
    ([(i, j) for i in range(6) for j in range(6) if (i, j) != (2, 3)], 0),         # a hole
    ([(i, j) for i in range(6) for j in range(6) if not (i > 2 and j > 2)], 0),    # an L
    ([(i, j) for i in range(6) for j in range(6) if i != 3], 2),                   # two rectangles
])
def test_only_patches_that_are_their_hull_merge(cells, merged):
    tri = grid(cells)
    out, stats = simplify(tri)
    assert stats["patches_merged"] == merged
    area = lambda t: 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum()
    assert area(out) == pytest.approx(area(tri), rel=1e-12)


def test_overlap_and_t_junction_are_refused():
    base = full_grid()
    doubled = np.concatenate([base, base[:2]])              # one cell twice: overlap
    assert simplify(doubled)[1]["patches_merged"] == 0
    # a cell split into 4 triangles at its edge midpoint next to 2-triangle cells: T-junction
    k, h = 6, 1 / 6
    cells = [(i, j) for i in range(k) for j in range(k) if (i, j) != (2, 2)]
    t = grid(cells, k)
    p = lambda x, y: np.array([x * h, y * h, 0.0])
    m = p(2.5, 2)                                            # midpoint of the bottom edge
    extra = np.array([[p(2, 2), m, p(2, 3)], [m, p(3, 2), p(3, 3)], [m, p(3, 3), p(2, 3)]])
    t = np.concatenate([t, extra])
    assert simplify(t)[1]["patches_merged"] == 0


def test_two_objects_meeting_in_a_plane_merge_only_if_their_union_is_convex():
    left = grid([(i, j) for i in range(3) for j in range(6)])
    right = grid([(i, j) for i in range(3, 6) for j in range(6)])
    out, stats = simplify(np.concatenate([left, right]))
    assert stats["patches_merged"] == 1 and len(out) == 2


@settings(max_examples=25, deadline=None)
@given(holes=st.sets(st.tuples(st.integers(0, 5), st.integers(0, 5)), max_size=8),
       seed=st.integers(0, 2**16))
def test_segments_blocked_exactly_as_by_the_grid(holes, seed):
    """Random grids with random holes, plus an unrelated wall: every segment agrees."""
    cells = [(i, j) for i in range(6) for j in range(6) if (i, j) not in holes]
    if not cells:
        return
    tri = np.concatenate([grid(cells, z=0.5), full_grid(z=0.0, size=2.0)])
    out, _ = simplify(tri)
    rng = np.random.default_rng(seed)
    p = rng.uniform([-0.2, -0.2, 0.05], [1.2, 1.2, 0.95], (4000, 3))
    q = rng.uniform([-0.2, -0.2, 0.05], [1.2, 1.2, 0.95], (4000, 3))
    va, vb = Visibility(tri, threads=1), Visibility(out, threads=1)
    assert np.allclose(va.centre, vb.centre, rtol=0, atol=1e-12) and np.isclose(va.unit, vb.unit, rtol=1e-12)
    o = np.ascontiguousarray(va.local(p), np.float32)
    d = np.ascontiguousarray((q - p) / va.unit, np.float32)
    a = va.segments_free(o, d)
    b = vb.segments_free(o, d)
    assert np.array_equal(a, b)


def test_cornell_box_matrix_unchanged_by_the_merge():
    arr = to_arrays(cornell_box(cell_size=0.06)).validated()
    el = build_elements(arr)
    tri = arr.vertices[arr.triangles]
    out, stats = simplify(tri)
    assert stats["triangles_out"] < 0.5 * stats["triangles_in"]
    G_full = FormFactors(el, Visibility(tri), 0).dense()
    G_merged = FormFactors(el, Visibility(out), 0).dense()
    assert np.array_equal(G_full, G_merged)


def test_indexed_occluders_block_what_their_soup_blocks():
    """Visibility over shared vertices and indices (the input mesh, as the preview
    traces it) gives the soup's frame and the soup's answer on every ray: random
    segments, and segments grazing the triangles' own vertices and edges. Unused
    vertices far away do not move the frame."""
    arr = to_arrays(cornell_box(cell_size=0.2))
    V = np.concatenate([arr.vertices, [[50.0, 50.0, 50.0]]])     # an unused vertex
    soup = Visibility(arr.vertices[arr.triangles])
    indexed = Visibility(V, indices=arr.triangles)
    assert indexed.centre.tolist() == soup.centre.tolist() and indexed.unit == soup.unit
    rng = np.random.default_rng(5)
    lo, hi = arr.vertices.min(0), arr.vertices.max(0)
    p, q = rng.uniform(lo, hi, (20000, 3)), rng.uniform(lo, hi, (20000, 3))
    n = rng.normal(size=(20000, 3))
    n /= np.linalg.norm(n, axis=1)[:, None]
    tri = arr.vertices[arr.triangles]
    i = rng.integers(0, len(tri), 20000)
    p2, q2 = tri[i, 0] + 1e-3 * n, 0.5 * (tri[i, 1] + tri[i, 2])
    for a, b in ((p, q), (p2, q2)):
        want = soup.visible(a, n, b, None)
        assert 0.05 < want.mean() < 0.95
        np.testing.assert_array_equal(indexed.visible(a, n, b, None), want)
    empty = Visibility(V, indices=np.zeros((0, 3), int))
    assert empty.visible(p[:5], n[:5], q[:5]).tolist() == [1.0] * 5

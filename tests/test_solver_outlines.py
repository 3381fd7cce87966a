"""The coarse split's cells cut along what stands on a face and along a lamp
hung close in front of it (geometry/outlines.py)."""
import dataclasses
import importlib

import numpy as np
import pytest

from interleaved_radiosity.solver.geometry import outlines
from interleaved_radiosity.solver.geometry.coarse_split import coarse_split
from interleaved_radiosity.solver.geometry.elements import build_elements
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.solve import Solver
from interleaved_radiosity.solver.transport.analytic import subtriangle_points

from solver_helpers import room_with_box

solve_module = importlib.import_module("interleaved_radiosity.solver.solve")

FOOT = (0.6, 1.4, 0.5, 1.3)          # room_with_box's box: x0, x1, y0, y1 on the floor
LAMP = (1.7, 2.3, 1.3, 1.7)          # ... and its lamp's outline, 1 cm under the ceiling


def _share_inside(el, ids, rect):
    """(len(ids),) share of each element's area inside the rectangle (x0, x1, y0, y1)."""
    q, w = subtriangle_points(el.tris[ids], 5)
    w = w * el.tri_weight[ids][:, :, None]
    x0, x1, y0, y1 = rect
    inside = (q[..., 0] > x0) & (q[..., 0] < x1) & (q[..., 1] > y0) & (q[..., 1] < y1)
    return (inside * w).sum((1, 2)) / w.sum((1, 2))


def _straddling(el, z, rect):
    ids = np.flatnonzero((np.abs(el.centroid[:, 2] - z) < 1e-9) & ~el.back & (el.emission.max(1) == 0))
    share = _share_inside(el, ids, rect)
    return int(((share > 1e-3) & (share < 1 - 1e-3)).sum()), len(ids)


def test_no_cell_of_a_one_quad_floor_or_ceiling_straddles_a_box_or_a_lamp_outline(monkeypatch):
    """On main the 6 x 6 split's cells ran across the box's foot (9 floor cells
    half under it) and across the lamp's outline on the ceiling."""
    arr, _ = room_with_box(cuts=1)
    el = Solver(arr, SolveOptions(), defer=True).elements
    assert _straddling(el, 0.0, FOOT)[0] == 0
    assert _straddling(el, 2.5, LAMP)[0] == 0
    monkeypatch.setattr(solve_module, "OUTLINE_CUTS", False)
    old = Solver(arr, SolveOptions(), defer=True).elements
    assert _straddling(old, 0.0, FOOT)[0] > 0 and _straddling(old, 2.5, LAMP)[0] > 0
    # the pieces tile each face: the same area, and every input corner in an element
    for e in (el, old):
        front = ~e.back
        assert np.bincount(e.face[front], e.area[front]).sum() == pytest.approx(
            np.bincount(old.face[~old.back], old.area[~old.back]).sum(), rel=1e-12)
    assert (el.corner_element >= 0).all()
    assert el.n - old.n < 100, "a few cells along two outlines"


def _box_corners(arr):
    """Box corners keyed by (position, face normal): their mean value."""
    s = Solver(arr, SolveOptions())
    s.advance()
    res = s.result(corners=True)
    pos = arr.vertices[arr.triangles]
    n = np.cross(pos[:, 1] - pos[:, 0], pos[:, 2] - pos[:, 0])
    n /= np.linalg.norm(n, axis=1)[:, None]
    box = (arr.tri_face >= arr.tri_face.max() - 5) & (arr.tri_face < arr.tri_face.max())
    out = {}
    for t in np.flatnonzero(box):
        for c in range(3):
            out.setdefault(tuple(np.round(pos[t, c], 4)) + tuple(np.round(n[t], 3)), []).append(
                res.corners[t, c].mean())
    return {k: np.mean(v) for k, v in out.items()}


def test_the_box_in_a_one_quad_room_is_as_bright_as_in_the_gridded_room():
    """A ceiling cell half over the lamp (lit by its back, 1 cm away) and half
    beside it sent the gap's light into the room from its open half: on main
    the box's lit corners came out 27% brighter in sum than in the same room
    gridded 16 x 16 (top corners 27%, bottom 29% apart on average); cut along
    the lamp's outline and the box's foot, 0.9% in sum."""
    coarse, _ = room_with_box(cuts=1)
    fine, _ = room_with_box(cuts=16)
    got, want = _box_corners(coarse), _box_corners(fine)
    keys = [k for k in got if k in want and want[k] > 1e-3]
    a, b = np.array([got[k] for k in keys]), np.array([want[k] for k in keys])
    assert len(keys) >= 16
    assert a.sum() / b.sum() == pytest.approx(1.0, abs=0.03)
    top = np.array([k[2] > 0.1 for k in keys])
    assert np.abs(a / b - 1)[top].mean() < 0.03


def _square(n=(0, 0, 1)):
    sq = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0]], float), np.array([[0, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    return np.stack(sq)


def test_a_cut_splits_the_pieces_a_segment_runs_through_and_keeps_their_area():
    sub = _square()                                  # two triangles of the unit square, input triangles 0 and 1
    normal = np.array([[0, 0, 1.0], [0, 0, 1.0]])
    # a segment x = 0.7 from y = 0 to 0.6: runs only through triangle 0 (below the diagonal)
    seg = (np.array([0]), np.array([[0.7, 0.0, 0]]), np.array([[0.7, 0.6, 0]]))
    poly, nv, own = outlines.cut(sub, np.array([0, 1]), normal, seg, 1e-9, 100)
    assert len(poly) == 3 and sorted(own.tolist()) == [0, 0, 1]
    area = outlines._area(poly, nv)
    assert area.sum() == pytest.approx(1.0)
    left = [i for i in range(3) if own[i] == 0 and (poly[i, :nv[i], 0] <= 0.7 + 1e-12).all()]
    assert len(left) == 1 and area[left[0]] == pytest.approx(0.5 * 0.7 * 0.7)
    # a segment that stops short of a piece does not cut it; nor one leaving a sliver, nor a short one
    short = (np.array([1]), np.array([[0.7, 0.0, 0]]), np.array([[0.7, 0.6, 0]]))
    assert len(outlines.cut(sub, np.array([0, 1]), normal, short, 1e-9, 100)[0]) == 2
    sliver = (np.array([0]), np.array([[0.995, 0.0, 0]]), np.array([[0.995, 0.9, 0]]))
    assert len(outlines.cut(sub, np.array([0, 1]), normal, sliver, 1e-9, 100)[0]) == 2
    tiny = (np.array([0]), np.array([[0.7, 0.0, 0]]), np.array([[0.7, 0.3, 0]]))     # under MIN_LENGTH of the cell
    assert len(outlines.cut(sub, np.array([0, 1]), normal, tiny, 1e-9, 100)[0]) == 2
    # within the budget: two cuts allowed, a third segment not taken
    three = (np.zeros(3, int), np.array([[0.3, 0, 0], [0.5, 0, 0], [0.7, 0, 0]]),
             np.array([[0.3, 0.4, 0], [0.5, 0.4, 0], [0.7, 0.4, 0]]))
    assert len(outlines.cut(sub[:1], np.array([0]), normal, three, 1e-9, 2)[0]) == 3
    assert len(outlines.cut(sub[:1], np.array([0]), normal, three, 1e-9, 100)[0]) == 4


def test_pieces_of_many_corners_become_elements_of_two_triangles_each():
    # a hexagon: two elements (4 fan triangles), their areas summing to its area
    ang = np.linspace(0, 2 * np.pi, 7)[:-1]
    poly = np.zeros((1, outlines.MAXV, 3))
    poly[0, :6, :2] = np.stack([np.cos(ang), np.sin(ang)], 1)
    tris, w, own = outlines.elements_of(poly, np.array([6]), np.array([4]))
    assert tris.shape == (2, 2, 3, 3) and (w == 1).all() and (own == 4).all()
    a = 0.5 * np.linalg.norm(np.cross(tris[..., 1, :] - tris[..., 0, :], tris[..., 2, :] - tris[..., 0, :]), axis=-1)
    assert a.sum() == pytest.approx(1.5 * np.sqrt(3))


def test_a_wall_crossing_the_floor_is_not_an_outline_and_a_floating_box_is_not_either():
    """Only what stands on the face (an edge in its plane, nothing behind it) and
    lamps close in front are outlines: a wall running 5 mm below the floor (an
    imported room's overlap) and a box hanging 5 cm above it are not."""
    arr, _ = room_with_box(cuts=1)
    V = arr.vertices.copy()
    box = np.unique(arr.triangles[(arr.tri_face >= arr.tri_face.max() - 5) & (arr.tri_face < arr.tri_face.max())])
    k, _ = coarse_split(arr)
    floor = np.flatnonzero((np.abs(V[arr.triangles][..., 2]).max(1) < 1e-9) & (k > 1))
    seg = outlines.segments(arr, floor)
    centre, scale = outlines.local_frame(V)
    a = seg[1] * scale + centre                          # the segments are in the scene's local frame
    foot = (np.abs(a[:, 2]) < 1e-9) & (a[:, 0] > 0.5) & (a[:, 0] < 1.5)
    assert foot.sum() >= 4, "the box's four sides on the floor"
    lifted = dataclasses.replace(arr, vertices=V.copy())
    lifted.vertices[box, 2] += 0.05
    walls = np.flatnonzero(np.isclose(V[:, 2], 0) & ((np.isclose(V[:, 0], 0) | np.isclose(V[:, 0], 4)
                                                     | np.isclose(V[:, 1], 0) | np.isclose(V[:, 1], 3))))
    walls = walls[~np.isin(walls, np.unique(arr.triangles[np.isin(arr.tri_face, np.unique(arr.tri_face[floor]))]))]
    lifted.vertices[walls, 2] -= 0.005
    seg2 = outlines.segments(lifted, floor)
    assert len(seg2[0]) == 0


def test_the_cut_elements_stay_within_their_budget(monkeypatch):
    arr, _ = room_with_box(cuts=1)
    k, _ = coarse_split(arr)
    seg = outlines.segments(arr, np.flatnonzero(k > 1))
    full = build_elements(arr, np.inf, k, seg).n
    base = build_elements(arr, np.inf, k).n
    monkeypatch.setattr(outlines, "BUDGET_MIN", 5)
    assert base < build_elements(arr, np.inf, k, seg).n <= base + 5 * 2 < full


def test_adaptive_locate_finds_the_cut_elements_that_hold_a_point():
    """adaptive.locate read a split triangle's element from the k x k template;
    a cut triangle's pieces do not follow it."""
    from interleaved_radiosity.solver.adaptive import locate
    arr, _ = room_with_box(cuts=1)
    el = Solver(arr, SolveOptions(), defer=True).elements
    front = np.flatnonzero(~el.back & (el.source_tri[:, 1] < 0))
    got = locate(el, el.source_tri[front, 0], el.centroid[front])
    assert (got == front).all()


def test_the_cuts_are_the_same_at_any_scale_and_offset():
    """Decided in the scene's local frame on the 2^-40 grid: the room at 37.5x,
    moved 1 km away, gets the same pieces (the grid-aligned random rooms of
    test_solver_scale.py had their cuts flip at other scales otherwise)."""
    arr, _ = room_with_box(cuts=1)
    big = dataclasses.replace(arr, vertices=arr.vertices * 37.5 + 1000.0)
    a = Solver(arr, SolveOptions(), defer=True).elements
    b = Solver(big, SolveOptions(), defer=True).elements
    assert a.n == b.n
    assert np.allclose(b.area, a.area * 37.5 ** 2, rtol=1e-9)
    assert np.allclose(b.centroid, a.centroid * 37.5 + 1000.0, rtol=0, atol=1e-9 * 37.5 * 6)

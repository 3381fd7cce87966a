"""Faces large against the scene are split by default (geometry/coarse_split.py):
an imported room of one quad per wall bakes like the same room gridded."""
import numpy as np
import pytest

from interleaved_radiosity.solver.geometry import coarse_split as cs
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.solve import Solver

from solver_helpers import room_with_box


def test_large_faces_split_to_the_size_and_fine_or_emitting_ones_left():
    arr, _ = room_with_box(cuts=1)
    k, size = cs.coarse_split(arr)
    diag = np.linalg.norm(arr.vertices.max(0) - arr.vertices.min(0))
    assert size == pytest.approx(diag / cs.DIVISIONS)
    tri = arr.vertices[arr.triangles]
    edge = np.sqrt(((tri - tri[:, [2, 0, 1]]) ** 2).sum(-1).max(1))
    lamp = arr.tri_face == arr.tri_face.max()
    assert (edge / k <= size * (1 + 1e-9))[~lamp].all(), "every receiver's elements within the size"
    assert (k[lamp] == 1).all(), "the lamp keeps its elements (its light is gathered at every corner)"
    fine, _ = room_with_box(cuts=16)
    k_fine, _ = cs.coarse_split(fine)
    planes = fine.tri_face < 6 * 16 * 16
    assert (k_fine[planes] == 1).all() and (k_fine[~planes & (fine.tri_face < fine.tri_face.max())] > 1).all(), \
        "the gridded planes stay; the one-quad box faces (1.1 m across) are split"
    assert cs.coarse_split(arr, divisions=0) == (None, None)


def test_the_split_keeps_within_its_budget(monkeypatch):
    arr, _ = room_with_box(cuts=1)
    monkeypatch.setattr(cs, "MIN_ADDED", 200)
    monkeypatch.setattr(cs, "MAX_ADDED", 200)
    k, size = cs.coarse_split(arr)
    diag = np.linalg.norm(arr.vertices.max(0) - arr.vertices.min(0))
    assert int((k * k - 1).sum()) <= 200 and size > diag / cs.DIVISIONS


def _bottom_corners(arr, bottom, **kw):
    s = Solver(arr, SolveOptions(**kw))
    s.advance()
    res = s.result(corners=True)
    pos = arr.vertices[arr.triangles]                       # (T,3,3)
    box = (arr.tri_face >= arr.tri_face.max() - 5) & (arr.tri_face < arr.tri_face.max())   # its 5 faces
    out = []
    for b in bottom:
        at = (np.abs(pos - b).max(-1) < 1e-9) & box[:, None]
        out.append(res.corners[at].mean())
    return np.array(out), s.elements.n


def test_a_room_of_one_quad_a_wall_bakes_like_the_same_room_gridded():
    """The bottom corners of a box standing on a one-quad floor read the floor as
    one element, its mean: they came out 26-179% (mean 84%) off the same room
    with every plane in 16 x 16 quads. Split by default, 1-55% (mean 28%) while
    the split's triangles ran across the box's foot and the lamp's outline;
    cut along both (geometry/outlines.py), 3-21% (mean 10%)."""
    coarse, bottom = room_with_box(cuts=1)
    fine, _ = room_with_box(cuts=16)
    want, n_fine = _bottom_corners(fine, bottom)
    got, n = _bottom_corners(coarse, bottom)
    off, n_off = _bottom_corners(coarse, bottom, coarse_divisions=0)
    assert n_off < n < n_fine
    err, err_off = np.abs(got / want - 1).mean(), np.abs(off / want - 1).mean()
    assert err < 0.15 and err_off > 0.6, (got, off, want)

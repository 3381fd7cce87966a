"""A corner whose element's centroid lies under a block takes its far field from
a neighbour it sees (solver/transport/far_donor.py)."""
import numpy as np
import pytest

from interleaved_radiosity.solver import SolveOptions
from interleaved_radiosity.solver.solve import Solver

from solver_helpers import block_quads, grid_quads, quads_to_arrays


def _floor_with_a_block(lo=0.305, hi=0.695, h=0.3, shift=0.0):
    """A 1 m floor of 10 x 10 cells, a closed block standing on it whose sides run
    5 mm inside the cells' grid lines (the cells along its foot have their centroid
    under it), four 1 m walls of 4 x 4 cells around, and a lamp 2 m up facing
    down over the block's +x half: the floor along the block's -x side lies in
    its shadow and is lit by the walls, its far field."""
    floor = grid_quads((shift, 0, 0), (1, 0, 0), (0, 1, 0), 10, 10)
    block = block_quads(lo, hi, h, bottom=True)
    walls = (grid_quads((0, 1, 0), (1, 0, 0), (0, 0, 1), 4, 4) + grid_quads((0, 0, 0), (0, 1, 0), (0, 0, 1), 4, 4)
             + grid_quads((1, 0, 0), (0, 0, 1), (0, 1, 0), 4, 4) + grid_quads((0, 0, 0), (0, 0, 1), (1, 0, 0), 4, 4))
    lamp = [(0.5, 0.25, 2.0), (0.5, 0.75, 2.0), (0.95, 0.75, 2.0), (0.95, 0.25, 2.0)]
    quads = floor + block + walls + [lamp]
    F = len(quads)
    em = np.zeros((F, 3))
    em[-1] = 50.0
    rho = np.full((F, 3), 0.7)
    rho[-1] = 0.0
    return quads_to_arrays(quads, reflectance=rho, emission=em)


@pytest.mark.parametrize("compiled", [True, False])
def test_corners_of_one_vertex_outside_a_block_agree(compiled, monkeypatch):
    """At floor vertices 5 mm outside the block's foot, the corners of the cells
    beside the block and of those whose centroid is under it are 0.2 mm apart and
    must agree. The covered cells' far term is 0 (every ray from their centroid is
    blocked) and their corners got none of the walls' light: 17% darker here
    (issue 11's user box: its lit floor corners at the blocks 13% too dark)."""
    from interleaved_radiosity.solver.transport import kernels
    if compiled and not kernels.AVAILABLE:
        pytest.fail(f"numba did not import ({kernels.WHY_NOT}): make venv installs it")
    monkeypatch.setattr(kernels, "AVAILABLE", compiled)
    s = Solver(_floor_with_a_block(), SolveOptions(method="exact", coarse_divisions=0))
    s.advance()
    res = s.result(corners=True)
    el = res.elements
    has = el.corner_element >= 0
    P = el.input_vertices[el.input_triangles]                            # (T,3,3)
    face = np.repeat(np.arange(len(el.input_triangles)) // 2, 3).reshape(-1, 3)
    on_floor = has & (face < 100)
    ring = on_floor & np.isclose(P[..., 0], 0.3) & (P[..., 1] > 0.35) & (P[..., 1] < 0.65)   # x = 0.3, beside the block
    c = res.corners[ring].mean(1)
    inside = el.centroid[el.corner_element[ring]][:, 0] > 0.3            # cells whose centroid is under the block
    assert inside.sum() >= 4 and (~inside).sum() >= 4
    y = np.round(P[ring][:, 1], 6)
    for v in np.unique(y):
        a, b = c[(y == v) & inside], c[(y == v) & ~inside]
        np.testing.assert_allclose(a, b.mean(), rtol=0.05)


def _point_to_quad(p, n, quad, k=60):
    """F from point p (normal n) to a planar quad, by the midpoint rule on k x k
    cells (cos cos / (pi r^2) dA): an outside oracle for a small, distant quad."""
    q = np.asarray(quad, float)
    u, v = np.meshgrid((np.arange(k) + 0.5) / k, (np.arange(k) + 0.5) / k, indexing="ij")
    pts = q[0] + u[..., None] * (q[1] - q[0]) + v[..., None] * (q[3] - q[0])
    nq = np.cross(q[1] - q[0], q[3] - q[0])
    area = np.linalg.norm(nq)
    nq /= area
    r = pts - p
    d2 = (r * r).sum(-1)
    cos_p = np.clip((r @ n) / np.sqrt(d2), 0, None)
    cos_q = np.clip(-(r @ nq) / np.sqrt(d2), 0, None)
    return float((cos_p * cos_q / (np.pi * d2)).sum() * area / k ** 2)


@pytest.mark.parametrize("compiled", [True, False])
def test_a_one_quad_floor_gathers_a_distant_patch_at_each_corner(compiled, monkeypatch):
    """A 2 m floor in one quad lit only by a 0.4 m patch standing 5.5 m from its
    centre (beyond the form factors' near field, 1.5 (diam_e + diam_j) = 5.1 m),
    which a lamp the floor cannot see lights: each floor corner's incident light
    is the patch's B times the corner's own factor to it (the patch taken flat:
    no slope passes). In the element's far term the patch counted at its mean
    over the floor at every corner (-37% and +80% here; the room as imported's
    boxes -3.4% / +5.4% against the subdivided room)."""
    from interleaved_radiosity.solver.transport import corners, kernels
    if compiled and not kernels.AVAILABLE:
        pytest.fail(f"numba did not import ({kernels.WHY_NOT}): make venv installs it")
    monkeypatch.setattr(kernels, "AVAILABLE", compiled)
    monkeypatch.setattr(corners, "SLOPE_PASSES", 0)
    floor = [(0, 0, 0), (2, 0, 0), (2, 2, 0), (0, 2, 0)]
    patch = [(-4.5, 0.8, 0.3), (-4.5, 1.2, 0.3), (-4.5, 1.2, 0.7), (-4.5, 0.8, 0.7)]  # facing +x
    lamp = [(-4.0, 0.8, 1.2), (-4.0, 0.8, 1.6), (-4.0, 1.2, 1.6), (-4.0, 1.2, 1.2)]   # facing -x: the patch
    arr = quads_to_arrays([floor, patch, lamp], reflectance=[[0.5] * 3, [0.8] * 3, [0.0] * 3],
                          emission=[[0.0] * 3, [0.0] * 3, [100.0] * 3])
    s = Solver(arr, SolveOptions(method="exact", coarse_divisions=0))
    s.advance()
    res = s.result(corners=True)
    el = res.elements
    assert el.n == 3
    b_patch = res.radiosity[1, 0]
    assert b_patch > 1.0
    ce = el.corner_element
    got, want = [], []
    for t in range(2):                          # the floor's two triangles
        for k in range(3):
            p = el.input_vertices[el.input_triangles[t, k]]
            assert ce[t, k] == 0
            got.append(res.corner_incident[t, k, 0])
            want.append(b_patch * _point_to_quad(p, np.array([0, 0, 1.0]), patch))
    assert max(want) > 1.5 * min(want)
    np.testing.assert_allclose(got, want, rtol=0.01)


def test_a_block_face_sees_the_open_part_of_a_buried_floor_cell():
    """The block's -x face's bottom corners see the floor along its foot, most of
    all the 5 mm strip next to it. With the floor's grid lines 5 mm outside the
    foot that strip belongs to cells whose centroid is under the block, whose B
    (from rays at the centroid) is 0; with the grid moved 1 cm (its lines 5 mm
    under the block), to cells whose centroid is beside the block. The corners must not depend on where the grid lines fall
    (within 3%): the buried cells are seen at their open corners' mean. Without
    that, 22% darker (issue 11's user box: the blocks' bottom edges 9-14% too
    dark)."""
    def bottom_corners(shift):
        s = Solver(_floor_with_a_block(shift=shift), SolveOptions(method="exact", coarse_divisions=0))
        s.advance()
        res = s.result(corners=True)
        el = res.elements
        P = el.input_vertices[el.input_triangles]
        face = np.repeat(np.arange(len(el.input_triangles)) // 2, 3).reshape(-1, 3)
        m = (face == 104) & np.isclose(P[..., 2], 0) & (el.corner_element >= 0)    # the block's -x side
        order = np.argsort(P[m][:, 1], kind="stable")
        return res.corners[m][order].mean(1)
    buried, beside = bottom_corners(0.0), bottom_corners(0.01)
    np.testing.assert_allclose(buried, beside, rtol=0.03)

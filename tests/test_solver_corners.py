"""The final gather at the corners (solver/transport/corners.py) against outside oracles:
the catalogue's point-to-parallel-rectangle form factor, the closed-box furnace,
and a corner covered by a block standing on the floor."""
import math

import numpy as np
import pytest

from interleaved_radiosity.solver import SolveOptions, solve
from interleaved_radiosity.solver.scenes import closed_box, to_arrays

from solver_helpers import block_quads, quads_to_arrays

RHO = 0.5
E = 10.0


def corner_factor(x, y, c):
    """Catalogue (Howell B-3): a point at height c below one corner of an x by y
    rectangle in a parallel plane, signed so rectangles add by inclusion-exclusion."""
    sx, sy = np.sign(x), np.sign(y)
    a, b = abs(x) / c, abs(y) / c
    f = (a / math.sqrt(1 + a * a) * math.atan(b / math.sqrt(1 + a * a))
         + b / math.sqrt(1 + b * b) * math.atan(a / math.sqrt(1 + b * b))) / (2 * math.pi)
    return sx * sy * f


def rect_factor(p, x0, x1, y0, y1, c):
    """Point p (on z = 0, facing up) to the rectangle [x0,x1] x [y0,y1] at height c."""
    px, py = p
    return (corner_factor(x1 - px, y1 - py, c) - corner_factor(x0 - px, y1 - py, c)
            - corner_factor(x1 - px, y0 - py, c) + corner_factor(x0 - px, y0 - py, c))


FLOOR = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]


def floor_and_lamp(lamp, c):
    x0, x1, y0, y1 = lamp
    down = [(x0, y0, c), (x0, y1, c), (x1, y1, c), (x1, y0, c)]      # counter-clockwise seen from below
    return quads_to_arrays([FLOOR, down], reflectance=[[RHO] * 3, [0.0] * 3],
                           emission=[[0.0] * 3, [E] * 3])


def corner_values(res, face=0):
    """{vertex position: radiosity} of the corners of one input face."""
    el = res.elements
    out = {}
    tri_face = np.arange(len(el.input_triangles)) // 2           # quads_to_arrays: two triangles a face
    for t in np.flatnonzero(tri_face == face):
        for k in range(3):
            v = tuple(np.round(el.input_vertices[el.input_triangles[t, k]], 9))
            out[v] = res.corners[t, k]
    return out


@pytest.mark.parametrize("lamp,c", [((0.0, 0.4, 0.0, 0.3), 0.5), ((0.3, 0.6, 0.2, 0.9), 0.25),
                                    ((0.1, 0.35, 0.2, 0.4), 1.0)])
def test_corner_sees_the_lamp_as_the_catalogue_says(lamp, c):
    """One floor element under a lamp: each corner gets rho E F(corner -> lamp), the
    exact point factor, where the element itself holds only their mean. The third
    lamp is more than corners.FAR_RATIO of its diameters from every corner: its
    centroid's point kernel alone was 0.6-0.9% high there (issue 11's user box:
    the floor's direct light)."""
    res = solve(floor_and_lamp(lamp, c), SolveOptions(method="exact"))
    assert res.corners is not None
    x0, x1, y0, y1 = lamp
    values = corner_values(res)
    assert len(values) == 4
    spread = []
    for (x, y, _), b in values.items():
        want = RHO * E * rect_factor((x, y), x0, x1, y0, y1, c)
        np.testing.assert_allclose(b, want, rtol=2e-3, err_msg=f"corner {(x, y)}")
        spread.append(want)
    # the element mean is far from at least one corner: the test could fail on element output
    mean = res.radiosity[0, 0]
    assert max(abs(w - mean) / w for w in spread) > 0.2


def test_closed_box_corners_keep_the_furnace():
    """Every face emits E and reflects rho: B = E / (1 - rho) everywhere, corners included
    (the point factors and the element far field must add up to the whole hemisphere)."""
    rho, strength = 0.5, 1.0
    arr = to_arrays(closed_box(1.0, 4, reflectance=rho, strength=strength), two_sided_emitters=False)
    res = solve(arr, SolveOptions(method="exact"))
    want = math.pi * strength / (1 - rho)
    has = res.elements.corner_element >= 0
    np.testing.assert_allclose(res.corners[has], want, rtol=5e-3)


def test_floor_corner_under_a_block_is_dark():
    """A block stands on the floor over one floor vertex: that corner is covered, as
    Cycles has it (black); the element average there is lit."""
    lo, hi, h = -0.2, 0.3, 0.5
    block = block_quads(lo, hi, h)
    big = [(-1, -1, 2.0), (-1, 2, 2.0), (2, 2, 2.0), (2, -1, 2.0)]   # a lamp overhead, facing down
    arr = quads_to_arrays([FLOOR] + block + [big], reflectance=[[RHO] * 3] * 6 + [[0.0] * 3],
                          emission=[[0.0] * 3] * 6 + [[E] * 3])
    res = solve(arr, SolveOptions(method="exact"))
    values = corner_values(res)
    covered, open_ = values[(0.0, 0.0, 0.0)], values[(1.0, 1.0, 0.0)]
    mean = res.radiosity[0]
    assert (mean > 0.2 * open_).all()                 # the element itself is mostly lit
    assert (covered < 0.02 * open_).all(), (covered, open_)


def test_light_only_corners_are_the_incident_light():
    res = solve(floor_and_lamp((0.2, 0.8, 0.2, 0.8), 0.4), SolveOptions(method="exact"))
    ce = res.elements.corner_element
    has = ce >= 0
    rebuilt = res.elements.emission[ce[has]] + res.elements.reflectance[ce[has]] * res.corner_incident[has]
    np.testing.assert_allclose(rebuilt, res.corners[has], rtol=1e-12)


def test_corner_gather_can_be_switched_off():
    res = solve(floor_and_lamp((0.2, 0.8, 0.2, 0.8), 0.4), SolveOptions(method="exact", corner_gather=False))
    assert res.corners is None


def _grid(o, u, v, n):
    o, u, v = (np.asarray(x, float) for x in (o, u, v))
    return [[o + i / n * u + j / n * v, o + (i + 1) / n * u + j / n * v,
             o + (i + 1) / n * u + (j + 1) / n * v, o + i / n * u + (j + 1) / n * v]
            for i in range(n) for j in range(n)]


@pytest.mark.parametrize("compiled", [True, False])
def test_gather_of_a_uniform_closed_box_is_the_whole_hemisphere(compiled, monkeypatch):
    """A closed box of 6 x 12 x 12 separate quads (as users build rooms), every element
    at radiosity 1 and incident light its row sum: each corner must gather exactly its
    whole hemisphere, 1, on the room's concave edges too. There the adjacent wall's near
    cells fill half the corner's hemisphere, and the part of that wall beyond them,
    which the element sees through its far field, was counted again: the edges gathered
    6.5% too much (issue 11's user box: its room edges 10-36% brighter than Cycles)."""
    from interleaved_radiosity.solver.solve import Solver
    from interleaved_radiosity.solver.transport import corners, kernels
    if compiled and not kernels.AVAILABLE:
        pytest.fail(f"numba did not import ({kernels.WHY_NOT}): make venv installs it")
    n = 12
    quads = (_grid((0, 0, 0), (1, 0, 0), (0, 1, 0), n) + _grid((0, 0, 1), (0, 1, 0), (1, 0, 0), n)
             + _grid((0, 1, 0), (1, 0, 0), (0, 0, 1), n) + _grid((0, 0, 0), (0, 1, 0), (0, 0, 1), n)
             + _grid((1, 0, 0), (0, 0, 1), (0, 1, 0), n) + _grid((0, 0, 0), (0, 0, 1), (1, 0, 0), n))
    em = np.zeros((len(quads), 3))
    em[n * n // 2] = 1.0                                   # one floor cell lights the box (a near emitter)
    arr = quads_to_arrays(quads, reflectance=RHO, emission=em).validated()
    s = Solver(arr, SolveOptions(method="exact"))
    s.advance()
    el = s.elements
    ones = np.ones((el.n, 3))
    rowsum = np.array([s.rows.row(i).sum() / el.area[i] for i in range(el.n)])
    np.testing.assert_allclose(rowsum, 1.0, atol=1e-6)     # closed: the elements see their whole hemisphere
    monkeypatch.setattr(kernels, "AVAILABLE", compiled)
    _, H = corners.gather_corners(el, s.visibility, s.rows, [], ones, rowsum[:, None] * ones,
                                  np.zeros((el.n, 3)), s.ff.near_pairs, s.ff.open_frac)
    has = el.corner_element >= 0
    P = el.input_vertices[el.input_triangles][has]
    on_edge = (np.isclose(P, 0) | np.isclose(P, 1)).sum(1) >= 2
    assert on_edge.sum() > 500
    np.testing.assert_allclose(H[has][on_edge], 1.0, atol=2e-3)
    np.testing.assert_allclose(H[has][~on_edge], 1.0, atol=2e-3)


def test_the_gather_reports_its_blocks_and_stops_when_asked(monkeypatch):
    """Solver.result(corners=True, on_block=...) hears the gather's progress block
    by block (the live bake shows it and stops it on Esc); True stops it: the
    corners then take their element's value (None) and a warning says so."""
    from interleaved_radiosity.solver import Solver
    from interleaved_radiosity.solver.transport import corners
    monkeypatch.setattr(corners, "POINTS_PER_BLOCK", 5)
    arr = to_arrays(closed_box(1.0, 4, reflectance=0.5, strength=1.0), two_sided_emitters=False)
    s = Solver(arr, SolveOptions(method="exact"))
    s.advance()
    calls = []
    full = s.result(corners=True, on_block=lambda done, total: calls.append((done, total)))
    total = calls[0][1]
    assert total > 20 and [d for d, _ in calls] == list(range(0, total, 5)) + [total]
    assert full.corners is not None and not any("final gather" in w for w in full.warnings)
    stopped = s.result(corners=True, on_block=lambda done, total: done >= 10)
    assert stopped.corners is None and stopped.corner_incident is None
    assert any("final gather at the corners was stopped" in w for w in stopped.warnings)
    np.testing.assert_array_equal(stopped.radiosity, full.radiosity)


@pytest.mark.parametrize("compiled", [True, False])
def test_rim_corners_behind_an_overlapping_wall_are_dark(compiled, monkeypatch):
    """Planes that run 5 mm past each other (an imported room): each plane's rim
    strip lies behind the plane it overlaps and sees only that plane's back and
    the void. Its element's strongest sources are all its near partners, which
    the far probes used to rank first and then leave out, so no probe was left
    and the corner counted as open: the rim came out a quarter as bright as the
    room (the subdivided imported room's 2,864 dark corners at 47% error). The
    probes now rank only sources beyond the near partners, which the wall hides."""
    from interleaved_radiosity.solver.solve import Solver
    from interleaved_radiosity.solver.transport import kernels

    from solver_helpers import overlapping_room
    if compiled and not kernels.AVAILABLE:
        pytest.fail(f"numba did not import ({kernels.WHY_NOT}): make venv installs it")
    monkeypatch.setattr(kernels, "AVAILABLE", compiled)
    arr, (lo, hi) = overlapping_room()
    s = Solver(arr, SolveOptions(storage="matrix"))
    s.advance()
    res = s.result(corners=True)
    pos = arr.vertices[arr.triangles]                                   # (T,3,3) the corners' points
    outside = ((pos < lo - 1e-3) | (pos > hi + 1e-3)).any(-1)
    inside = ((pos > lo + 0.05) & (pos < hi - 0.05)).sum(-1) >= 2    # well inside the room's faces
    lamp = arr.tri_face == arr.tri_face.max()
    B = res.corners.mean(-1)
    hidden, lit = B[outside & ~lamp[:, None]], B[inside & ~lamp[:, None]]
    assert len(hidden) > 100 and len(lit) > 100
    assert hidden.max() < 1e-3 * lit.mean(), (hidden.max(), lit.mean())

"""A corner whose element's centroid lies under a block takes its far field from
a neighbour it sees (solver/transport/far_donor.py)."""
import numpy as np
import pytest

from interleaved_radiosity.solver import SolveOptions
from interleaved_radiosity.solver.solve import Solver

from solver_helpers import grid_quads, quads_to_arrays


def _floor_with_a_block(lo=0.305, hi=0.695, h=0.3):
    """A 1 m floor of 10 x 10 cells, a closed block standing on it whose sides run
    5 mm inside the cells' grid lines (the cells along its foot have their centroid
    under it), four 1 m walls of 4 x 4 cells around, and a lamp 2 m up facing
    down over the block's +x half: the floor along the block's -x side lies in
    its shadow and is lit by the walls, its far field."""
    floor = grid_quads((0, 0, 0), (1, 0, 0), (0, 1, 0), 10, 10)
    block = [
        [(lo, lo, h), (hi, lo, h), (hi, hi, h), (lo, hi, h)],            # top
        [(lo, lo, 0), (hi, lo, 0), (hi, lo, h), (lo, lo, h)],            # -y side
        [(hi, lo, 0), (hi, hi, 0), (hi, hi, h), (hi, lo, h)],            # +x side
        [(hi, hi, 0), (lo, hi, 0), (lo, hi, h), (hi, hi, h)],            # +y side
        [(lo, hi, 0), (lo, lo, 0), (lo, lo, h), (lo, hi, h)],            # -x side
        [(lo, lo, 0), (lo, hi, 0), (hi, hi, 0), (hi, lo, 0)],            # bottom, on the floor, facing down
    ]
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
    s = Solver(_floor_with_a_block(), SolveOptions(method="exact"))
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

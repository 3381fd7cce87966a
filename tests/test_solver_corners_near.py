"""The corners' final gather near a lamp hung under the ceiling and on steep near
cells (solver/transport/corners.py, near_slope.py), against quadrature of the
point kernel (no solver kernels in the oracle), both backends."""
import numpy as np
import pytest

from interleaved_radiosity.solver import SolveOptions
from interleaved_radiosity.solver.geometry.emitter_split import lit_gap
from interleaved_radiosity.solver.solve import Solver
from interleaved_radiosity.solver.transport import corners, kernels, near_slope

from solver_helpers import lamp_under_ceiling_box, quads_to_arrays


def _backend(compiled, monkeypatch):
    if compiled and not kernels.AVAILABLE:
        pytest.fail(f"numba did not import ({kernels.WHY_NOT}): make venv installs it")
    monkeypatch.setattr(kernels, "AVAILABLE", compiled)


def _kernel_quadrature(p, n, quad, values, m=60):
    """sum over an m x m midpoint grid of the quad of B(x) cos_p cos_x / (pi r^2) dA,
    B(x) = values(x); quad (4,3) a parallelogram, its normal from the vertex order."""
    o, a, b = quad[0], quad[1] - quad[0], quad[3] - quad[0]
    nq = np.cross(a, b)
    area = np.linalg.norm(nq)
    nq = nq / area
    s = (np.arange(m) + 0.5) / m
    x = o + s[:, None, None] * a + s[None, :, None] * b
    r = x.reshape(-1, 3) - p
    d2 = (r * r).sum(1)
    cp = np.clip(r @ n, 0, None)
    cq = np.clip(-(r @ nq), 0, None)
    return float((values(x.reshape(-1, 3)) * cp * cq / (np.pi * d2 * d2)).sum() * area / (m * m))


@pytest.mark.parametrize("compiled", [True, False])
def test_corner_above_a_lamps_plane_gets_the_gap_light_it_sees(compiled, monkeypatch):
    """A two-sided lamp 5 mm under a closed box's ceiling; the back wall's top cells
    (12.5 cm) straddle the lamp's plane. Only the ceiling over the lamp (the gap)
    is lit (B = 1): a corner on the wall's top edge, above the lamp's plane, sees
    it at grazing angles (the quadrature of the point kernel, nothing in the way).
    Its element receives the gap's light on its part below the plane, through the
    slit, and the corner took that element's far term: 5-30 times too much."""
    _backend(compiled, monkeypatch)
    z = 1.0 - 0.005
    arr, quads = lamp_under_ceiling_box(0.005)
    s = Solver(arr, SolveOptions(method="exact"))
    s.advance()
    el = s.elements
    gap = lit_gap(el)
    assert 20 <= gap.sum() <= 60
    B = np.where(gap[:, None], 1.0, 0.0) * np.ones((1, 3))
    H = np.stack([s.rows.row(i) @ B[:, 0] / el.area[i] for i in range(el.n)])[:, None] * np.ones((1, 3))
    _, Hc = corners.gather_corners(el, s.visibility, s.rows, [], B, H, np.zeros((el.n, 3)),
                                   s.ff.near_pairs, s.ff.open_frac)
    p, e, index = corners.corner_points(el)
    tri = el.input_triangles
    checked = 0
    for t, k in zip(*np.nonzero(index >= 0)):
        v = el.input_vertices[tri[t, k]]
        ee = el.corner_element[t, k]
        if not (np.isclose(v[1], 1) and np.isclose(v[2], 1) and 0.25 <= v[0] <= 0.75
                and el.normal[ee, 1] < -0.9):
            continue
        q = p[index[t, k]]
        assert q[2] > z                                          # the corner lies above the lamp's plane
        want = sum(_kernel_quadrature(q, el.normal[ee], np.array(quads[f]), lambda x: np.ones(len(x)))
                   for f in np.unique(el.face[gap]))
        assert want < 1e-4                                        # grazing: next to nothing
        assert Hc[t, k, 0] == pytest.approx(want, abs=2e-5), (v, Hc[t, k, 0], want)
        # the element's far term (what the corner took before): far more
        assert H[ee, 0] > 1e-3
        checked += 1
    assert checked >= 5


@pytest.mark.parametrize("compiled", [True, False])
def test_near_cell_with_a_slope_is_seen_as_linear(compiled, monkeypatch):
    """A floor point 1 mm from the foot of a wall cell whose radiosity rises linearly
    with height, B = 1 + 8 z: the point's irradiance from the cell is the kernel's
    quadrature of B over it (the kernel's weight lies within a few mm of the foot,
    where B is 1). The cell at its mean B_j (flat, as before) is 73% too bright;
    its slope fitted to its corners' values and the cell seen from the point
    (near_slope) takes most of that away. Not all: the seen centroid comes from
    the cell cut in 8 triangles, whose lowest centroids sit 3 cm up, where the
    kernel's own centroid sits ~5 mm up (32% too bright here)."""
    _backend(compiled, monkeypatch)
    floor = [[(0, 0, 0), (0.2, 0, 0), (0.2, 0.2, 0), (0, 0.2, 0)]]
    wall = [[(0, 0.2, 0), (0.2, 0.2, 0), (0.2, 0.2, 0.2), (0, 0.2, 0.2)]]       # faces -y
    arr = quads_to_arrays(floor + wall, reflectance=0.5, emission=0.0).validated()
    from interleaved_radiosity.solver.geometry.elements import build_elements
    el = build_elements(arr)
    j = int(np.flatnonzero(el.normal[:, 1] < -0.9)[0])

    def lin(x):
        return 1.0 + 8.0 * x[:, 2]
    # the wall element's corners and their exact values
    pts = el.tris[j].reshape(-1, 3)[np.repeat(el.tri_weight[j] > 0, 3)]
    pts = np.unique(np.round(pts, 12), axis=0)
    Bc = lin(pts)[:, None] * np.ones((1, 3))
    g = near_slope.slopes(el, pts, np.full(len(pts), j), Bc)
    np.testing.assert_allclose(g[j][:, 0], [0, 0, 8.0], rtol=1e-5, atol=1e-9)
    B = np.zeros((el.n, 3))
    B[j] = lin(el.centroid[j:j + 1])[0]                               # its mean: 1 + 8 * 0.1
    p = np.array([[0.1, 0.199, 0.0]])
    n = np.array([[0.0, 0.0, 1.0]])
    want = _kernel_quadrature(p[0], n[0], np.array(wall[0]), lin, m=400)
    f = _kernel_quadrature(p[0], n[0], np.array(wall[0]), lambda x: np.ones(len(x)), m=400)
    flat = f * B[j, 0]
    assert abs(flat / want - 1) > 0.2
    dx = near_slope.seen_offsets(el, p, n, np.array([0]), np.array([j]))
    got = flat + near_slope.correction(B, g, 1, np.array([0]), np.array([j]), np.array([f]), dx)[0, 0]
    assert abs(got - want) < 0.5 * abs(flat - want), (got, want, flat)
    assert got > want


def test_scenes_with_more_corner_pairs_than_the_cap_keep_their_cells_flat(monkeypatch):
    """The slope passes hold every corner-cell pair of the scene at once (the 50k
    floor's corners took 1.0 GB with them, 0.53 GB without): over
    SLOPE_MAX_PAIRS they are skipped, and the corners are the flat gather's."""
    from interleaved_radiosity.solver import SolveOptions, Solver
    from interleaved_radiosity.solver.scenes import cornell_box, to_arrays
    from interleaved_radiosity.solver.transport import corners
    s = Solver(to_arrays(cornell_box(cell_size=0.1)), SolveOptions(method="exact"))
    s.advance()
    sloped = s.result(corners=True).corners
    monkeypatch.setattr(corners, "SLOPE_PASSES", 0)
    flat = s.result(corners=True).corners
    monkeypatch.setattr(corners, "SLOPE_PASSES", 2)
    monkeypatch.setattr(corners, "SLOPE_MAX_PAIRS", 10)
    capped = s.result(corners=True).corners
    assert not np.array_equal(sloped, flat)
    np.testing.assert_array_equal(capped, flat)

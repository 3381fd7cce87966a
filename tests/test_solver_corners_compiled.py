"""The corners' final gather in its two backends (solver/transport/corners.py):
the compiled kernels (corner_kernels.py) and the numpy path give the same corners,
and cast the same rays, on a box with blocks and a lamp (near pairs, emitters
near and far, far probes), through the many-emitter path, and with rows that
are not one dense array."""
import numpy as np
import pytest

from interleaved_radiosity.solver import SolveOptions
from interleaved_radiosity.solver.scenes import cornell_box, to_arrays
from interleaved_radiosity.solver.solve import Solver
from interleaved_radiosity.solver.transport import kernels
from interleaved_radiosity.solver.transport.corners import gather_corners
from interleaved_radiosity.solver.warm_up import _RowsByRow


@pytest.fixture(scope="module")
def solved():
    assert kernels.AVAILABLE, f"numba did not import ({kernels.WHY_NOT}): make venv installs it"
    arr = to_arrays(cornell_box(cell_size=0.07)).validated()
    s = Solver(arr, SolveOptions(method="gathering", tolerance=1e-3))
    s.advance()
    return s, s.result()


def _gather(s, res, compiled, monkeypatch, rows=None, **kw):
    monkeypatch.setattr(kernels, "AVAILABLE", compiled)
    vis = s.visibility
    rays = []
    run = vis._run

    def record(o, d, t):
        rays.append(np.concatenate([o, d, t[:, None]], 1)[t > 0])      # rays of length 0: not traced
        return run(o, d, t)

    monkeypatch.setattr(vis, "_run", record)
    out = gather_corners(s.elements, vis, rows or s.rows, s.lights, s.state.B, res.incident, s.irradiance,
                         s.ff.near_pairs, s.ff.open_frac, **kw)
    monkeypatch.undo()
    return out, np.concatenate(rays)


def _rows_of(x):
    x = np.ascontiguousarray(x, np.float32)
    return x.view(np.dtype((np.void, 4 * x.shape[1]))).ravel()


@pytest.mark.parametrize("path", ["dense", "many_emitters", "rows_by_row"])
def test_compiled_and_numpy_corners_agree(solved, monkeypatch, path):
    s, res = solved
    kw = {"point_emitters": 0} if path == "many_emitters" else {}
    rows = _RowsByRow(s.rows) if path == "rows_by_row" else None
    (B1, H1), r1 = _gather(s, res, True, monkeypatch, rows, **kw)
    (B0, H0), r0 = _gather(s, res, False, monkeypatch, rows, **kw)
    assert B1.max() > 0 and (H1 > 0).mean() > 0.9
    # same float64 arithmetic, sums in another order: rounding only
    np.testing.assert_allclose(B1, B0, rtol=1e-12, atol=1e-14 * B0.max())
    np.testing.assert_allclose(H1, H0, rtol=1e-12, atol=1e-14 * H0.max())
    # every compiled ray is, bit for bit, one the numpy path casts (which also casts
    # the rays of zero-weight targets: the part of an emitter behind the corner)
    assert 0.9 * len(r0) < len(r1) <= len(r0)
    assert np.isin(_rows_of(r1), _rows_of(r0)).all()


@pytest.mark.parametrize("compiled", [True, False])
def test_corners_in_blocks_are_the_corners_all_at_once(solved, monkeypatch, compiled):
    """The gather runs in blocks of corners to bound its memory (POINTS_PER_BLOCK)
    and jobs of at most JOB_SLOTS targets: every corner's sums are its own, so
    blocks of 37 corners and jobs of 1,000 targets give the same numbers."""
    from interleaved_radiosity.solver.transport import corners
    s, res = solved
    (B1, H1), _ = _gather(s, res, compiled, monkeypatch, point_emitters=0)
    monkeypatch.setattr(corners, "POINTS_PER_BLOCK", 37)
    monkeypatch.setattr(corners, "JOB_SLOTS", 1000)
    (B2, H2), _ = _gather(s, res, compiled, monkeypatch, point_emitters=0)
    np.testing.assert_allclose(B2, B1, rtol=1e-13, atol=0)
    np.testing.assert_allclose(H2, H1, rtol=1e-13, atol=0)


@pytest.mark.parametrize("compiled", [True, False])
def test_many_lamps_in_many_rooms_light_each_room_as_one_by_one(monkeypatch, compiled):
    """Past POINT_EMITTERS emitter elements the corners take the far emitters' light
    as one unoccluded kernel sum times the free share of EMITTER_SAMPLES rays. The
    rays' targets were the same for every corner, spread over every emitter: in
    rooms side by side (96 lamp elements, half of them facing up and worth nothing
    to a floor) a room whose lamps got few of them came out dark and another
    bright (here 1.9% and 3.2% a room in the mean, 8.6% at one corner; the 10k
    furnished floor's floors 12-29% dark and 31% bright). Picked per corner in
    proportion to what each brings it, the floors agree with every emitter
    gathered one by one."""
    from solver_helpers import lamp_rooms
    monkeypatch.setattr(kernels, "AVAILABLE", compiled)
    arr = lamp_rooms()
    s = Solver(arr, SolveOptions(storage="matrix", coarse_divisions=0, tolerance=1e-6))
    s.advance()
    res = s.result()
    el = s.elements
    assert (el.emission.max(1) > 0).sum() > 2 * 32        # more than the rays' targets: picks do matter
    H = {}
    for pe in (16, 10**6):                                 # the many-emitter path; each emitter one by one
        _, H[pe] = gather_corners(el, s.visibility, s.rows, s.lights, s.state.B, res.incident, s.irradiance,
                                  s.ff.near_pairs, s.ff.open_frac, point_emitters=pe)
    ce = el.corner_element
    floor = (ce >= 0) & (el.centroid[np.maximum(ce, 0), 2] < 1e-6) & (el.normal[np.maximum(ce, 0), 2] > 0.99)
    rel = H[16][floor].mean(-1) / H[10**6][floor].mean(-1) - 1
    x = arr.vertices[arr.triangles][floor][:, 0]
    per_room = [rel[(x >= r * 4.1) & (x <= r * 4.1 + 4.0)].mean() for r in range(3)]
    assert np.abs(rel).max() < 0.04, np.abs(rel).max()
    assert np.abs(per_room).max() < 0.01, per_room

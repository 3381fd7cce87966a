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

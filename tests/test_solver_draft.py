"""The Draft quality (SolveOptions.quality, transport/corner_select.py): the setting
reaches the solver, the corners gathered at their point are the ones near other
geometry and a minority on a floor with a block, those corners are what the full
gather gives them, and the others are the smoothed element values."""
import dataclasses

import numpy as np
import pytest

from interleaved_radiosity.solver import SolveOptions
from interleaved_radiosity.solver.geometry.elements import corner_exitance
from interleaved_radiosity.solver.options import DRAFT_LINK_TOLERANCE, DRAFT_SHADOW_FACTOR
from interleaved_radiosity.solver.scene import SceneArrays
from interleaved_radiosity.solver.solve import Solver
from interleaved_radiosity.solver.transport import corner_select, corners, kernels

from solver_helpers import block_quads

N = 16          # floor cells a side


def floor_with_block():
    """A 2 x 2 floor of N x N cells with shared vertices (one object, as Blender
    exports a gridded plane), a block on it at one side, a lamp quad overhead."""
    xs = np.linspace(-1, 1, N + 1)
    V = [(x, y, 0.0) for y in xs for x in xs]
    T = []
    for j in range(N):
        for i in range(N):
            a, b, c, d = j * (N + 1) + i, j * (N + 1) + i + 1, (j + 1) * (N + 1) + i + 1, (j + 1) * (N + 1) + i
            T += [(a, b, c), (a, c, d)]
    faces = [k // 2 for k in range(len(T))]
    F = N * N
    extra = block_quads(0.3, 0.7, 0.4) + [[(-0.5, -0.5, 1.5), (-0.5, 0.5, 1.5), (0.5, 0.5, 1.5), (0.5, -0.5, 1.5)]]
    for q in extra:
        base = len(V)
        V += [tuple(v) for v in q]
        T += [(base, base + 1, base + 2), (base, base + 2, base + 3)]
        faces += [F, F]
        F += 1
    rho = np.full((F, 3), 0.6)
    rho[-1] = 0.0
    em = np.zeros((F, 3))
    em[-1] = 5.0
    return SceneArrays(np.array(V, float), np.array(T), np.array(faces), rho, em)


def _solved(quality, **kw):
    s = Solver(floor_with_block(), SolveOptions(quality=quality, **kw))
    s.advance()
    return s


def test_draft_reaches_the_solver():
    s = Solver(floor_with_block(), SolveOptions(quality="draft"))
    assert s.options.quality == "draft" and s.storage == "hierarchy"
    assert s.options.link_tolerance == DRAFT_LINK_TOLERANCE
    # Draft's coarse links keep the partial test they had before Full's shadow factor (0.1)
    assert s.options.link_shadow_factor == DRAFT_SHADOW_FACTOR == 1.0 != SolveOptions().link_shadow_factor
    full = Solver(floor_with_block(), SolveOptions())
    assert full.storage == "matrix" and full.options.link_tolerance == SolveOptions().link_tolerance
    # a storage asked for is kept; applying the quality twice changes nothing more
    assert Solver(floor_with_block(), SolveOptions(quality="draft", storage="matrix")).storage == "matrix"
    o = SolveOptions(quality="draft").for_quality()
    assert o.for_quality() == o
    with pytest.raises(ValueError, match="quality"):
        SolveOptions(quality="rough").validate()


def test_draft_gathers_a_minority_of_corners_the_ones_near_the_block():
    s = _solved("draft")
    res = s.result(corners=True)
    st = res.stats
    assert st["corner_points"] > 4 * N * N
    assert 0 < st["corner_points_gathered"] < 0.3 * st["corner_points"], st
    full = _solved("full").result(corners=True)
    assert "corner_points_gathered" in full.stats
    assert full.stats["corner_points_gathered"] == full.stats["corner_points"]
    # the floor corners just inside the block's foot are gathered: dark, as the
    # full gather has them, where the smoothed values of the cells around are lit
    el = res.elements
    pos = el.input_vertices[el.input_triangles]                  # (T,3,3)
    up = el.normal[el.corner_element.clip(0)][..., 2] > 0.9
    floor = (np.abs(pos[..., 2]) < 1e-9) & (el.corner_element >= 0) & up
    covered = floor & (np.abs(pos[..., 0] - 0.375) < 1e-9) & (pos[..., 1] > 0.35) & (pos[..., 1] < 0.65)
    lit = floor & (np.abs(pos[..., 0] + 0.5) < 0.2) & (np.abs(pos[..., 1]) < 0.3)
    assert covered.any() and lit.any()
    full.corners = None
    smooth = corner_exitance(full, smooth=True)
    assert res.corners[covered].mean() < 0.05 * res.corners[lit].mean()
    assert smooth[covered].mean() > 0.1 * smooth[lit].mean()


@pytest.mark.parametrize("compiled", [True, False])
def test_draft_corners_are_the_full_gather_or_the_smoothed_values(compiled, monkeypatch):
    """The corners Draft gathers get the full gather's values bit for bit (each
    corner's sums are its own), the rest the element values smoothed at the
    vertex as a bake without the gather writes them (corner_exitance)."""
    if compiled and not kernels.AVAILABLE:
        pytest.fail(f"numba did not import ({kernels.WHY_NOT}): make venv installs it")
    monkeypatch.setattr(kernels, "AVAILABLE", compiled)
    # the same passes and pairs on both sides (Draft leaves these out by default)
    monkeypatch.setattr(corners, "SLOPE_PASSES", 0)
    monkeypatch.setattr(corner_select, "SLOPE_PASSES", 0)
    monkeypatch.setattr(corner_select, "WIDE", True)
    s = _solved("draft", storage="hierarchy")
    draft = s.result(corners=True)
    s.options = dataclasses.replace(s.options, quality="full")
    full = s.result(corners=True)
    np.testing.assert_array_equal(draft.radiosity, full.radiosity)
    el = s.elements
    p, e, index = corners.corner_points(el)
    start, members = s.rows.gather_view(el, s.ff).neighbours()
    sel = corner_select.near_corners(el, p, e, start, members) \
        | corner_select.uneven(full.radiosity[e], corner_select.smoothed(el, index, full.radiosity))
    has = index >= 0
    at = np.zeros(index.shape, bool)
    at[has] = sel[index[has]]
    assert at.any() and (has & ~at).any()
    np.testing.assert_array_equal(draft.corners[at], full.corners[at])
    np.testing.assert_array_equal(draft.corner_incident[at], full.corner_incident[at])
    full.corners = None
    smooth = corner_exitance(full, smooth=True)
    np.testing.assert_allclose(draft.corners[has & ~at], smooth[has & ~at], rtol=1e-12, atol=0)


def test_smoothed_is_corner_exitance_corner_for_corner():
    s = _solved("full", storage="matrix", corner_gather=False)
    res = s.result(corners=True)
    el = res.elements
    _, _, index = corners.corner_points(el)
    pts = corner_select.smoothed(el, index, res.radiosity)
    has = index >= 0
    np.testing.assert_allclose(pts[index[has]], corner_exitance(res, smooth=True)[has], rtol=1e-12, atol=0)


def test_near_corners_are_those_near_a_partner_out_of_their_plane():
    """Two coplanar cells never select each other; a wall cell standing at the
    edge selects the corners within NEAR_SPAN of it and not the far ones."""
    s = _solved("full", storage="matrix", corner_gather=False)
    el = s.elements
    p, e, index = corners.corner_points(el)
    start, members = corners._neighbours(el.n, s.ff.near_pairs)
    sel = corner_select.near_corners(el, p, e, start, members)
    on_floor = (np.abs(p[:, 2]) < 1e-6) & (el.normal[e][:, 2] > 0.9)
    far = on_floor & ((p[:, 0] < -0.6) | (p[:, 1] < -0.6))       # over a metre from the block
    foot = on_floor & (np.abs(p[:, 0] - 0.25) < 0.01) & (p[:, 1] > 0.35) & (p[:, 1] < 0.65)
    assert foot.any() and far.any()
    assert sel[foot].all() and not sel[far].any()

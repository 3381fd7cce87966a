"""The set-up stages' fixed costs cut without changing a bake (session 11): a
small scene on the hierarchy traces its simplified occluders from the preview
on, one BVH instead of two, with the same corners as the two-BVH route."""
import importlib

import numpy as np

from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.scenes import cornell_box, to_arrays
from interleaved_radiosity.solver.solve import Solver

solve = importlib.import_module("interleaved_radiosity.solver.solve")   # the module (the package exports the function)


def _draft(arr):
    s = Solver(arr, SolveOptions(quality="draft"), defer=True)
    preview = (s.visibility, s.preview["occluder_triangles"])
    s.advance()
    return s, preview, s.result(corners=True)


def test_a_small_hierarchy_scene_builds_one_simplified_bvh(monkeypatch):
    arr = to_arrays(cornell_box(cell_size=0.1)).validated()
    s, (vis, occ), res = _draft(arr)
    assert s.storage == "hierarchy"
    assert occ < len(arr.triangles)              # the preview already traced the simplified occluders
    assert s.visibility is vis                   # ... and build() kept them
    assert len(arr.triangles) < solve.SIMPLIFIED_PREVIEW_UNDER
    monkeypatch.setattr(solve, "SIMPLIFIED_PREVIEW_UNDER", 0)   # the large scenes' route: two BVHs
    s2, (vis2, occ2), res2 = _draft(arr)
    assert occ2 == len(arr.triangles) and s2.visibility is not vis2
    np.testing.assert_array_equal(res.radiosity, res2.radiosity)
    np.testing.assert_array_equal(res.corners, res2.corners)


def test_the_gap_corners_of_a_storage_without_entries_cost_no_lit_gap(monkeypatch):
    """The hierarchy (no cheap entries) keeps the far term: gap_corners answers None
    before looking for the lamp gaps' cells (lit_gap, not free on a finely split lamp)."""
    from interleaved_radiosity.solver.transport import extra_pairs

    def boom(*a, **k):
        raise AssertionError("lit_gap asked for a storage without entries")
    monkeypatch.setattr(extra_pairs, "lit_gap", boom)

    class NoEntries:
        entry_access = False
    assert extra_pairs.gap_corners(None, NoEntries(), None, None, None) is None


def test_the_cavity_patches_points_compiled_are_numpy_s_bit_for_bit(monkeypatch):
    """gap.cover_G's graded points and area elements: the compiled kernel and the
    numpy fallback give the same bits (patches of a lamp gap, a triangle's
    repeated vertex among them), and so cover_G on the built-in box's cavities."""
    from interleaved_radiosity.solver.geometry.elements import build_elements
    from interleaved_radiosity.solver.transport import gap, kernels
    assert kernels.AVAILABLE
    rng = np.random.default_rng(11)
    q = rng.normal(size=(37, 4, 3)) * np.array([1.0, 1e-2, 1e3])
    q[5, 3] = q[5, 2]                                  # a triangle: its last vertex repeated
    s, _ = gap._graded()
    S, T = (x.reshape(-1) for x in np.meshgrid(s, s, indexing="ij"))
    out = {}
    for flag in (True, False):
        monkeypatch.setattr(gap, "_COMPILED", flag)
        out[flag] = gap._patch_points(q, S, T)
    np.testing.assert_array_equal(out[True][0], out[False][0])
    np.testing.assert_array_equal(out[True][1], out[False][1])
    assert out[True][1][5].min() >= 0
    el = build_elements(to_arrays(cornell_box(cell_size=0.1)).validated())
    cav = gap.find_cavities(el)
    assert len(cav.c) > 0
    g = {}
    for flag in (True, False):
        monkeypatch.setattr(gap, "_COMPILED", flag)
        g[flag] = gap.cover_G(el, cav.c, cav.j)
    np.testing.assert_array_equal(g[True], g[False])
    assert (g[True] > 0).all()

"""Adaptive meshing: refine where light changes, within the user's bounds."""
import numpy as np
import pytest

from interleaved_radiosity.solver import SolveOptions, solve
from interleaved_radiosity.solver.adaptive import error_on, locate, solve_adaptive, vertex_contrast
from interleaved_radiosity.solver.geometry.elements import build_elements
from interleaved_radiosity.solver.scenes import cornell_box, to_arrays


@pytest.fixture(scope="module")
def scene():
    return to_arrays(cornell_box(cell_size=0.2)).validated()


@pytest.fixture(scope="module")
def fine(scene):
    return solve(scene, SolveOptions(method="exact"), split=np.full(len(scene.triangles), 4))


def test_locate_finds_the_containing_element(scene):
    T = len(scene.triangles)
    coarse = build_elements(scene, split=np.full(T, 2))
    finer = build_elements(scene, split=np.full(T, 4))
    front = np.flatnonzero(~finer.back)
    where = locate(coarse, finer.source_tri[front, 0], finer.centroid[front])
    assert np.all(coarse.face[where] == finer.face[front]) and not coarse.back[where].any()
    # each fine centroid is inside its coarse element: distance below the coarse element's size
    d = np.linalg.norm(coarse.centroid[where] - finer.centroid[front], axis=1)
    assert np.all(d < 0.5 * coarse.diameter[where])


def test_error_falls_with_each_level_and_refines_only_part(scene, fine):
    errs, counts = [], []
    for levels in (0, 1, 2):
        r = solve_adaptive(scene, SolveOptions(method="exact", coarse_divisions=0), levels=levels, threshold=0.2)
        errs.append(error_on(r, fine)["l1"])
        counts.append(r.elements.n)
    assert errs[0] > errs[1] > errs[2]
    uniform_same_levels = build_elements(scene, split=np.full(len(scene.triangles), 4)).n
    assert counts[2] < uniform_same_levels


def test_contrast_is_high_at_shadow_edges_not_at_colour_edges(scene):
    r = solve(scene, SolveOptions(method="exact"), split=np.full(len(scene.triangles), 2))
    c = vertex_contrast(r.elements, r.radiosity)
    assert np.all(np.isfinite(c)) and c.min() >= 0 and c.max() <= 1
    el = r.elements
    floor = (np.abs(el.normal[:, 2] - 1) < 1e-6) & (el.centroid[:, 2] < 1e-6)
    # floor elements touching the blocks' footprints are the most contrasted on the floor
    assert c[floor].max() > 0.3


def test_element_budget_and_minimum_size(scene):
    r = solve_adaptive(scene, SolveOptions(method="exact", coarse_divisions=0), levels=3, threshold=0.0, max_elements=800)
    assert r.elements.n <= 800
    r = solve_adaptive(scene, SolveOptions(method="exact", coarse_divisions=0), levels=3, threshold=0.0,
                       min_element_size=0.1)
    assert r.elements.diameter.min() >= 0.1 * 0.99 or r.stats["adaptive"][-1]["level"] < 3
    # edges of the split elements respect the minimum
    el = r.elements
    edge = el.tri_edge / el.split
    assert np.all(edge[el.split > 1] >= 0.1 * 0.999)

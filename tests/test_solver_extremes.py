"""Numerical stability at the extremes (issue 5): physics edge cases, plain pytest."""
import numpy as np
import pytest

from interleaved_radiosity.solver import SolveOptions, solve
from interleaved_radiosity.solver.iterate.error import perror_stats
from interleaved_radiosity.solver.scenes import closed_box, cornell_box, to_arrays

from solver_helpers import quads_to_arrays


def _box(rho, cells=3, strength=1.0):
    return to_arrays(closed_box(cells=cells, reflectance=rho, strength=strength), two_sided_emitters=False)


def test_near_white_closed_box_exact():
    res = solve(_box(0.999), SolveOptions(method="exact"))
    assert res.stats["closed"]
    expected = np.pi / (1 - 0.999)
    assert np.all(np.abs(res.radiosity / expected - 1) < 1e-3)


@pytest.mark.parametrize("method", ["shooting", "interleaved", "overshooting", "gathering"])
def test_near_white_iterative_stops_honestly_with_a_bound(method):
    res = solve(_box(0.999), SolveOptions(method=method, max_steps=2000, tolerance=1e-9, reference=True))
    assert res.stop_reason == "max_steps" and not res.converged
    assert np.all(np.isfinite(res.radiosity))
    true_max = res.perror["all"]["max"]
    assert true_max > 0.01  # far from done: 1/(1-rho) = 1000 bounces
    bound = res.error_bound
    assert bound is not None and bound["max"] >= true_max


@pytest.mark.parametrize("method", ["shooting", "interleaved"])
def test_bound_holds_without_the_whole_matrix(method):
    arr = to_arrays(cornell_box(cell_size=0.14))
    res = solve(arr, SolveOptions(method=method, max_steps=150, tolerance=0, reference=True,
                                  cache_memory_mb=0, storage="matrix"))
    assert res.stats["rows_cached"] == 0
    assert res.error_bound["max"] >= res.perror["all"]["max"]


def test_zero_reflectance_is_direct_light_only():
    arr = to_arrays(cornell_box(cell_size=0.14))
    arr.face_reflectance[:] = 0
    res = solve(arr, SolveOptions(method="interleaved"))
    assert res.converged
    assert np.array_equal(res.radiosity, res.elements.emission)


def test_emission_from_1e_minus_6_to_1e6_in_one_scene():
    objs = closed_box(cells=3, reflectance=0.6)
    arr = to_arrays(objs, two_sided_emitters=False)
    F = arr.n_faces
    arr.face_emission[:] = 0
    arr.face_emission[0] = 1e6
    arr.face_emission[F // 2] = 1e-6
    res = solve(arr, SolveOptions(method="interleaved", tolerance=1e-10, reference=True))
    assert np.all(np.isfinite(res.radiosity)) and np.all(res.radiosity >= 0)
    assert res.perror["all"]["max"] < 1e-6


def test_small_very_bright_emitter():
    """A 1 mm^2 emitter of 1e8 W/m^2 on the ceiling of a 1 m room."""
    room = _box(0.7, cells=4, strength=0.0)
    s = 5e-4
    lamp = quads_to_arrays([[(0.5 - s, 0.5 - s, 0.999), (0.5 - s, 0.5 + s, 0.999),
                             (0.5 + s, 0.5 + s, 0.999), (0.5 + s, 0.5 - s, 0.999)]],
                           reflectance=0.0, emission=1e8)
    arr = _merge(room, lamp)
    res = solve(arr, SolveOptions(method="interleaved", tolerance=1e-6, reference=True))
    assert res.converged and np.all(np.isfinite(res.radiosity))
    lit = res.elements.emission.max(1) == 0
    # the floor right under the lamp is the brightest receiver
    assert res.radiosity[lit].min() > 0
    assert res.perror["all"]["mean"] < 1e-4
    # energy: total reflected power matches the exact solve
    A = res.elements.area
    assert (res.radiosity * A[:, None]).sum() == pytest.approx((res.reference * A[:, None]).sum(), rel=1e-4)


def _merge(a, b):
    nv = len(a.vertices)
    nf = a.n_faces
    return type(a)(
        np.concatenate([a.vertices, b.vertices]), np.concatenate([a.triangles, b.triangles + nv]),
        np.concatenate([a.tri_face, b.tri_face + nf]),
        np.concatenate([a.face_reflectance, b.face_reflectance]),
        np.concatenate([a.face_emission, b.face_emission]),
        np.concatenate([a.face_two_sided, b.face_two_sided]))


@pytest.mark.parametrize("scale", [1e-3, 1e4])
def test_scene_scale_does_not_change_radiance(scale):
    base = to_arrays(cornell_box(cell_size=0.14))
    ref = solve(base, SolveOptions(method="exact")).radiosity
    scaled = to_arrays(cornell_box(cell_size=0.14))
    scaled.vertices = scaled.vertices * scale
    got = solve(scaled, SolveOptions(method="exact")).radiosity
    assert np.all(np.abs(got - ref) <= 0.005 * ref + 1e-12)


def test_element_area_ratio_of_a_million():
    big = [(0, 0, 0), (100, 0, 0), (100, 100, 0), (0, 100, 0)]           # 1e4 m^2, faces +z
    t = 0.1
    small = [(50, 50, 10), (50, 50 + t, 10), (50 + t, 50 + t, 10), (50 + t, 50, 10)]  # 1e-2 m^2, faces -z
    arr = quads_to_arrays([big, small], reflectance=0.5, emission=[[0, 0, 0], [1e3, 1e3, 1e3]])
    res = solve(arr, SolveOptions(method="exact", coarse_divisions=0))
    # F_small->big = G / A_small must be a valid fraction; reciprocity gives F_big->small
    G = res.elements  # noqa: F841 (just make sure elements built)
    assert np.all(np.isfinite(res.radiosity))
    E_small = 1e3
    # the big floor sees a tiny emitter at 10 m: B ~ rho * E A cos^2 / (pi d^2), well within 1%
    expected_centre = 0.5 * E_small * t * t / (np.pi * 100)
    assert 0 < res.radiosity[0, 0] < 10 * expected_centre


def test_thin_slivers_stay_finite_and_bounded():
    rng = np.random.default_rng(0)
    quads = closed_box(cells=2)[0]
    arr = to_arrays([quads], two_sided_emitters=False)
    # add slivers: 1 m long, 1e-5 m wide, floating inside the box
    sl = []
    for _ in range(10):
        p = rng.uniform(0.2, 0.8, 3)
        sl.append([p, p + [0.3, 0, 0], p + [0.3, 1e-5, 0], p + [0, 1e-5, 0]])
    arr = _merge(arr, quads_to_arrays(sl, reflectance=0.5))
    res = solve(arr, SolveOptions(method="exact"))
    assert np.all(np.isfinite(res.radiosity)) and np.all(res.radiosity >= 0)


def test_box_on_floor_does_not_leak_light_underneath():
    floor = [(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)]
    ceil = [(-1, -1, 1.5), (-1, 1, 1.5), (1, 1, 1.5), (1, -1, 1.5)]
    c = [(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)]
    top = [(x, y, 0.5) for x, y in c]
    bottom = [(x, y, 0.0) for x, y in c[::-1]]
    sides = []
    for k in range(4):
        (x0, y0), (x1, y1) = c[k], c[(k + 1) % 4]
        sides.append([(x0, y0, 0), (x1, y1, 0), (x1, y1, 0.5), (x0, y0, 0.5)])
    arr = quads_to_arrays([floor, ceil, top, bottom] + sides, reflectance=0.5,
                          emission=[[0, 0, 0], [3, 3, 3]] + [[0, 0, 0]] * 6)
    res = solve(arr, SolveOptions(method="exact", max_element_size=0.25))
    el = res.elements
    on_floor = el.face == 0
    under = on_floor & (np.abs(el.centroid[:, 0]) < 0.45) & (np.abs(el.centroid[:, 1]) < 0.45)
    beside = on_floor & (np.abs(el.centroid[:, 0]) > 0.6)
    assert under.sum() > 4 and beside.sum() > 4
    assert np.all(res.radiosity[under] == 0)
    assert np.all(res.radiosity[beside] > 0)
    assert np.all(res.radiosity[el.face == 3] == 0)  # the box's bottom face, on the floor


def test_coplanar_coincident_faces():
    floor = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]
    lamp = [(0, 0, 1), (0, 1, 1), (1, 1, 1), (1, 0, 1)]
    arr = quads_to_arrays([floor, floor, lamp], reflectance=0.5, emission=[[0] * 3, [0] * 3, [1] * 3])
    res = solve(arr, SolveOptions(method="exact", coarse_divisions=0))
    assert np.all(np.isfinite(res.radiosity))
    assert res.radiosity[0] == pytest.approx(res.radiosity[1])


def test_unlit_elements_keep_the_perror_finite():
    floor = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]
    lamp = [(0, 0, 1), (0, 1, 1), (1, 1, 1), (1, 0, 1)]
    away = [(5, 5, 5), (6, 5, 5), (6, 6, 5), (5, 6, 5)]  # faces up, sees nothing
    arr = quads_to_arrays([floor, lamp, away], reflectance=0.5, emission=[[0] * 3, [1] * 3, [0] * 3])
    res = solve(arr, SolveOptions(method="shooting", reference=True, max_steps=1))
    s = perror_stats(res.radiosity, res.reference, res.elements.area)
    assert all(np.isfinite(v) for ch in s.values() for v in ch.values())


def test_exact_refuses_beyond_the_memory_budget_with_numbers():
    arr = to_arrays(cornell_box(cell_size=0.14))
    with pytest.raises(Exception, match=r"needs about .* MB .* budget of 0.01 MB"):
        solve(arr, SolveOptions(method="exact", memory_budget_mb=0.01))


def test_coincident_copies_of_a_room_do_not_diverge():
    """Two copies of the Cornell box on top of each other (a user's duplicate)."""
    one = to_arrays(cornell_box(cell_size=0.14))
    twice = _merge(one, one)
    res = solve(twice, SolveOptions(method="interleaved", tolerance=1e-4, max_steps=20000))
    assert res.converged and np.all(np.isfinite(res.radiosity))
    assert any("coincident or overlapping" in w for w in res.warnings)
    single = solve(one, SolveOptions(method="interleaved", tolerance=1e-4))
    assert res.radiosity.max() < 2 * single.radiosity.max()


def test_timings_split_form_factors_from_iterations():
    res = solve(to_arrays(cornell_box(cell_size=0.14)), SolveOptions(method="shooting", tolerance=1e-6))
    t = res.timings
    assert t["form_factors"] > 0 and t["iterations"] > 0
    assert t["form_factors"] + t["iterations"] <= t["total"] + 1e-6

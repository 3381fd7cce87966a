"""The solve() driver: stop criteria, cancel, history, errors, lights, p-error."""
import numpy as np
import pytest

from interleaved_radiosity.solver import PointLight, SceneError, SolveOptions, Solver, SunLight, AreaLight, solve
from interleaved_radiosity.solver.iterate.error import estimated_perror, perror, perror_stats
from interleaved_radiosity.solver.geometry.elements import corner_exitance

from solver_helpers import quads_to_arrays

FLOOR = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]


def test_max_steps_stops_and_says_so(cornell_arrays):
    res = solve(cornell_arrays, SolveOptions(method="shooting", max_steps=7, tolerance=0))
    assert res.stop_reason == "max_steps" and res.stats["steps"] == 7
    assert not res.converged


def test_time_limit_stops(cornell_arrays):
    res = solve(cornell_arrays, SolveOptions(method="shooting", time_limit=0.005, tolerance=0, max_steps=10**9))
    assert res.stop_reason == "time_limit"


def test_callback_can_cancel_and_leaves_a_consistent_result(cornell_arrays):
    seen = []

    def cb(p):
        seen.append(p.step)
        return p.step >= 5

    res = solve(cornell_arrays, SolveOptions(method="interleaved", shots_per_session=3, gathers_per_session=2), cb)
    assert res.stop_reason == "cancelled" and seen == [1, 2, 3, 4, 5]
    assert np.all(np.isfinite(res.radiosity)) and np.all(res.radiosity >= 0)


def test_time_slices_reach_the_same_answer_as_one_run(cornell_arrays):
    opts = SolveOptions(method="interleaved", tolerance=1e-3)
    whole = solve(cornell_arrays, opts)
    s = Solver(cornell_arrays, opts)
    slices = 0
    while not s.advance(seconds=0.01):
        slices += 1
        partial = s.result()
        assert partial.stop_reason == "running"
    assert slices > 0
    assert np.array_equal(s.result().radiosity, whole.radiosity)


def test_history_with_reference_carries_perror_and_ends_low(cornell_arrays):
    res = solve(cornell_arrays, SolveOptions(method="interleaved", reference=True, tolerance=1e-5))
    h = res.history
    assert h[0]["kind"] == "start" and h[-1]["step"] == res.stats["steps"]
    secs = [e["seconds"] for e in h]
    assert secs == sorted(secs)
    assert all({"step", "kind", "seconds", "unshot", "perror"} <= set(e) for e in h)
    assert h[-1]["perror"]["all"]["mean"] < 1e-3 < h[0]["perror"]["all"]["mean"]
    assert res.perror["all"]["mean"] == h[-1]["perror"]["all"]["mean"]


def test_history_is_bounded(cornell_arrays):
    res = solve(cornell_arrays, SolveOptions(method="shooting", tolerance=1e-6, history_limit=50))
    assert len(res.history) <= 51 and res.history[-1]["step"] == res.stats["steps"]


def test_deterministic(cornell_arrays):
    a = solve(cornell_arrays, SolveOptions(max_steps=300))
    b = solve(cornell_arrays, SolveOptions(max_steps=300))
    assert np.array_equal(a.radiosity, b.radiosity)


def test_light_quad_keeps_its_emission(cornell_arrays):
    res = solve(cornell_arrays, SolveOptions(tolerance=1e-4))
    el = res.elements
    light = el.emission.max(1) > 0
    assert light.sum() > 0
    assert np.allclose(res.radiosity[light], el.emission[light])  # black base colour


def test_no_light_is_an_error():
    arr = quads_to_arrays([FLOOR])
    with pytest.raises(SceneError, match="no light"):
        solve(arr)


def test_nothing_to_bake_is_an_error():
    arr = quads_to_arrays([FLOOR], emission=1.0)
    arr.face_receiver = np.array([False])
    with pytest.raises(SceneError, match="nothing to bake"):
        solve(arr)


def test_bad_options_are_rejected():
    with pytest.raises(ValueError, match="unknown method"):
        SolveOptions(method="magic").validate()
    with pytest.raises(ValueError, match="tolerance"):
        SolveOptions(tolerance=-1).validate()


def test_degenerate_triangles_are_skipped_and_counted():
    arr = quads_to_arrays([FLOOR, [(0, 0, 1), (1, 0, 1), (2, 0, 1), (3, 0, 1)]], emission=1.0)
    res = solve(arr, SolveOptions(method="exact"))
    assert res.elements.n == 1 and res.stats["degenerate_triangles"] == 2
    assert any("degenerate" in w for w in res.warnings)


# --- lights in Cycles units ---------------------------------------------------

def _lit_floor(light, size=0.02):
    arr = quads_to_arrays([[(-size, -size, 0), (size, -size, 0), (size, size, 0), (-size, size, 0)]],
                          reflectance=0.5)
    arr.lights = [light]
    return solve(arr, SolveOptions(method="exact"))


def test_point_light_irradiance():
    P = 100.0
    res = _lit_floor(PointLight(np.array([0, 0, 2.0]), np.full(3, P)))
    H = P / (4 * np.pi) / 4.0
    assert res.radiosity[0] == pytest.approx(0.5 * H * np.ones(3), rel=1e-3)


def test_sun_irradiance_with_cosine():
    d = np.array([0, np.sin(0.5), -np.cos(0.5)])
    res = _lit_floor(SunLight(d, np.full(3, 3.0)))
    assert res.radiosity[0] == pytest.approx(0.5 * 3.0 * np.cos(0.5) * np.ones(3), rel=1e-9)


def test_area_light_small_and_far_behaves_like_its_power():
    s = 0.01  # a 2 cm square light 2 m above, facing down: H ~ P/A * A cos^2/(pi d^2)
    poly = np.array([(-s, -s, 2), (-s, s, 2), (s, s, 2), (s, -s, 2)], float)
    res = _lit_floor(AreaLight(poly, np.full(3, 100.0)))
    H = 100.0 / (np.pi * 4.0)
    assert res.radiosity[0] == pytest.approx(0.5 * H * np.ones(3), rel=2e-3)


def test_area_light_is_one_sided():
    s = 0.01
    poly = np.array([(-s, -s, 2), (s, -s, 2), (s, s, 2), (-s, s, 2)], float)  # faces up
    arr = quads_to_arrays([[(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)]])
    arr.lights = [AreaLight(poly, np.full(3, 100.0))]
    with pytest.raises(SceneError, match="no light"):
        solve(arr)


def test_shadowed_point_light():
    arr = quads_to_arrays([FLOOR, [(-1, -1, 1), (2, -1, 1), (2, 2, 1), (-1, 2, 1)]])
    arr.face_receiver = np.array([True, False])
    arr.lights = [PointLight(np.array([0.5, 0.5, 3.0]), np.full(3, 100.0))]
    with pytest.raises(SceneError, match="no light"):
        solve(arr)


# --- p-error --------------------------------------------------------------

def test_perror_sign_and_floor():
    ref = np.array([[1.0, 1, 1], [2, 2, 2], [0, 0, 0]])
    B = np.array([[0.5, 1, 1], [3, 2, 2], [0, 0, 0]])
    A = np.ones(3)
    p = perror(B, ref, A)
    assert p[0, 0] == -0.5 and p[1, 0] == 0.5 and np.all(np.isfinite(p)) and p[2, 0] == 0
    s = perror_stats(B, ref, A)
    assert s["r"]["max"] == 0.5 and s["g"]["max"] == 0
    assert s["r"]["mean"] == pytest.approx(1 / 3)


def test_estimated_error_tracks_the_true_error(cornell_arrays):
    s = Solver(cornell_arrays, SolveOptions(method="shooting", reference=True, tolerance=0, max_steps=10**6))
    est, true = [], []
    for _ in range(6):
        s.options.max_steps = s.step + 40
        s.stop_reason = None
        s.advance()
        st = s.state
        A = s.elements.area
        est.append(float((estimated_perror(st.B, st.U, A, s.elements.reflectance).mean(1) * A).sum() / A.sum()))
        true.append(perror_stats(st.B, s.reference, A)["all"]["mean"])
    assert np.all(np.diff(est) < 0) and np.all(np.diff(true) < 0)
    assert np.corrcoef(np.log(est), np.log(true))[0, 1] > 0.9


def test_corner_values_flat_and_smooth(cornell_arrays):
    res = solve(cornell_arrays, SolveOptions(tolerance=1e-3))
    flat = corner_exitance(res, smooth=False)
    smooth = corner_exitance(res, smooth=True)
    assert flat.shape == smooth.shape == (len(cornell_arrays.triangles), 3, 3)
    assert np.all(np.isfinite(smooth)) and np.all(smooth >= 0)
    # smoothing is an average: it stays within the range of the flat values
    assert smooth.max() <= flat.max() * (1 + 1e-12) and smooth.min() >= flat.min() - 1e-12


def test_incident_light_of_reflectors_and_black_lamps(cornell_arrays):
    s = Solver(cornell_arrays, SolveOptions(method="exact"))
    s.advance()
    res = s.result()
    el = res.elements
    H = res.incident
    assert np.all(np.isfinite(H)) and np.all(H >= -1e-9)
    # reflectors: B = E + rho H exactly; the black lamp gets H from its own row
    assert np.allclose(el.emission + el.reflectance * H, res.radiosity)
    lamp = np.flatnonzero(el.reflectance.sum(1) == 0)
    assert len(lamp) > 0
    G = s.rows.G
    expected = s.irradiance[lamp] + (G[lamp] / el.area[lamp, None]) @ res.radiosity
    assert np.allclose(H[lamp], expected)


@pytest.mark.parametrize("cache_mb", [0, 1024])
def test_gathering_row_by_row_and_by_blocks_reach_the_exact_solution(cornell_arrays, cache_mb):
    res = solve(cornell_arrays, SolveOptions(method="gathering", tolerance=1e-9, reference=True,
                                      cache_memory_mb=cache_mb, storage="matrix"))
    assert res.converged and res.perror["all"]["max"] < 1e-6
    assert res.stats["gathers"] == res.stats["steps"]


def test_iteration_seconds_exclude_the_perror_bookkeeping(cornell_arrays):
    res = solve(cornell_arrays, SolveOptions(method="shooting", tolerance=1e-5, reference=True,
                                      history_limit=100_000))
    t = res.timings
    assert t["iterations"] + t["form_factors"] <= t["total"] + 1e-6
    assert res.history[-1]["seconds"] <= t["total"] + 1e-6


def test_element_diameter_is_the_longest_span_of_its_points():
    """Diameters (the near-field and refinement tests' size) against every pair of
    an element's points, brute force: skewed quads (whose longest span is a
    diagonal or a side), split triangles, back elements."""
    from interleaved_radiosity.solver.geometry.elements import build_elements
    rng = np.random.default_rng(3)
    quads = []
    for _ in range(40):
        c = rng.uniform(-2, 2, 3)
        u, v = rng.normal(size=3), rng.normal(size=3)
        quads.append([c, c + u, c + u + v * rng.uniform(0.2, 3), c + v + u * rng.uniform(-0.5, 0.5)])
    scene = quads_to_arrays(quads, two_sided=True).validated()
    for size in (np.inf, 0.7):
        el = build_elements(scene, size)
        pts = el.tris.reshape(el.n, 6, 3)
        brute = np.linalg.norm(pts[:, :, None] - pts[:, None], axis=3).max(axis=(1, 2))
        np.testing.assert_array_equal(el.diameter, brute)
        tri = scene.vertices[scene.triangles]
        edge = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
        np.testing.assert_array_equal(el.tri_edge, edge)
        assert el.back.any() and (el.tri_weight[:, 1] > 0).any() == np.isinf(size)

"""The furnished floor of issue 13's benchmarks (benchmarks/floor_scene.py), its OBJ
round trip through Blender's importer and the add-on's exporter, and the
harness's bookkeeping (benchmarks/run_hierarchy.py)."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from interleaved_radiosity.benchmarks import floor_scene as fs
from interleaved_radiosity.benchmarks import run_hierarchy as rh
from interleaved_radiosity.solver import SolveOptions, Solver, SunLight
from interleaved_radiosity.solver.iterate.error import perror_stats

try:            # the round trip needs Blender; everything else here does not
    import bpy  # noqa: F401
    from interleaved_radiosity.benchmarks import floor_import
except ImportError:
    floor_import = None

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def floor5k():
    return fs.furnished_floor(5000)


def _shell_volume(floor):
    """Air volume enclosed by floors, ceilings and walls (divergence theorem; inward faces)."""
    a = floor.arrays
    t = a.vertices[a.triangles]
    An = 0.5 * np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    kind = np.array(floor.object_kind)[floor.face_object[a.tri_face]]
    shell = np.isin(kind, ["floor", "ceiling", "walls"])
    return -(An[shell] * t[shell].mean(1)).sum() / 3, An[shell].sum(0)


@pytest.mark.parametrize("target", [2500, 5000, 12000, 50_000, 200_000, 1_000_000])
def test_face_count_within_ten_percent_of_the_target(target):
    f = fs.furnished_floor(target)
    assert abs(f.n_faces - target) <= 0.10 * target
    assert len(f.arrays.triangles) == 2 * f.n_faces
    assert f.arrays.n_faces == f.n_faces


def test_valid_and_scaling(floor5k):
    a = floor5k.arrays.validated()
    assert a.has_light()
    big = fs.furnished_floor(20_000)
    # 4x the target: 4x the faces (within the two builds' 10%), more rooms and furniture
    assert 3.2 < big.n_faces / floor5k.n_faces < 4.9
    assert big.params["rooms"] > floor5k.params["rooms"]
    assert len(big.object_names) > len(floor5k.object_names)
    # faces are planar quads: both triangles of a face share its normal
    t = a.vertices[a.triangles]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    n /= np.linalg.norm(n, axis=1)[:, None]
    assert np.allclose(n[0::2], n[1::2], atol=1e-9)


def test_too_small_a_target_is_refused():
    with pytest.raises(ValueError, match="cannot be hit"):
        fs.furnished_floor(500)


def test_objects_have_ids_and_one_material_each(floor5k):
    f = floor5k
    O = len(f.object_names)
    assert len(set(f.object_names)) == O
    assert f.face_object.shape == (f.n_faces,)
    assert np.all(np.bincount(f.face_object, minlength=O) > 0)     # every object has faces
    a = f.arrays
    for values in (a.face_reflectance, a.face_emission):
        first = np.zeros((O, 3))
        first[f.face_object] = values
        assert np.array_equal(first[f.face_object], values)          # one value per object
    kinds = np.array(f.object_kind)
    rho = f.object_colour
    lamps = kinds == "lamps"
    assert np.all(rho[lamps] == 0) and np.all(f.object_strength[lamps] > 0)
    assert np.all(f.object_strength[~lamps] == 0)
    assert rho[~lamps].min() >= 0.2 and rho[~lamps].max() <= 0.8
    assert np.all(rho[kinds == "ceiling"] == 0.8)
    assert len(np.unique(rho[~lamps].round(6), axis=0)) > 0.5 * (~lamps).sum()   # varied per object
    for kind in ("floor", "ceiling", "walls", "desk", "chair", "monitor", "shelf", "books", "lamps"):
        assert kind in f.object_kind
    # per-object means: a per-face constant comes back as itself
    assert np.allclose(f.object_means(a.face_reflectance), rho)
    # emission is exitance: pi x strength x colour, and emitters are two-sided
    em = a.face_emission.max(1) > 0
    assert np.allclose(a.face_emission[em], np.pi * 10.0 * np.array(fs.LAMP_COLOUR))
    assert np.all(a.face_two_sided[em]) and not np.any(a.face_two_sided[~em])


def test_lamps_hang_one_centimetre_under_the_ceiling_which_is_cut_along_them(floor5k):
    f = floor5k
    a = f.arrays
    q = a.vertices[f.quads]                                    # (F,4,3)
    rooms = sorted({n.split(".")[0] for n in f.object_names})
    assert len(rooms) == f.params["rooms"] + 1                 # and the corridor
    for room in rooms:
        lamp = f.face_object == f.object_names.index(f"{room}.lamps")
        ceil = f.face_object == f.object_names.index(f"{room}.ceiling")
        assert np.allclose(q[ceil][..., 2], fs.H)
        assert np.allclose(q[lamp][..., 2], fs.H - 0.01)
        nl = np.cross(q[lamp][:, 1] - q[lamp][:, 0], q[lamp][:, 2] - q[lamp][:, 0])
        nc = np.cross(q[ceil][:, 1] - q[ceil][:, 0], q[ceil][:, 2] - q[ceil][:, 0])
        assert np.all(nl[:, 2] < 0) and np.all(nc[:, 2] < 0)          # both face down
        lo_c, hi_c = q[ceil][..., :2].min((0, 1)), q[ceil][..., :2].max((0, 1))
        lo_l, hi_l = q[lamp][..., :2].min(1), q[lamp][..., :2].max(1)
        assert np.all(lo_l >= lo_c) and np.all(hi_l <= hi_c)          # under its own ceiling
        # no ceiling face straddles a lamp's outline: each is wholly over a lamp or off it
        lo_f, hi_f = q[ceil][..., :2].min(1), q[ceil][..., :2].max(1)
        ov = np.clip(np.minimum(hi_f[:, None], hi_l[None]) - np.maximum(lo_f[:, None], lo_l[None]), 0, None).prod(2)
        area = (hi_f - lo_f).prod(1)
        frac = ov.sum(1) / area
        assert np.all((frac < 1e-9) | (frac > 1 - 1e-9))
        assert (frac > 0.5).any()


def test_rooms_are_one_closed_inward_shell_planes_overlap_and_windows_open():
    f = fs.furnished_floor(5000)
    n = f.params["rooms_per_side"]
    RX, RY = fs.ROOM
    air = (2 * n * RX * RY * fs.H + (n * (RX + fs.WALL) - fs.WALL) * fs.CORRIDOR * fs.H
           + 2 * n * (fs.DOOR[1] - fs.DOOR[0]) * fs.DOOR[2] * fs.WALL)
    vol, flux = _shell_volume(f)
    assert vol == pytest.approx(air, rel=1e-9)          # closed, and every face faces the air
    assert np.allclose(flux, 0, atol=1e-9 * air)
    # walls as planes: one object per wall, running 5 mm past the corners, two-sided
    p = fs.furnished_floor(5000, walls="planes")
    walls = [k for k, kind in enumerate(p.object_kind) if kind == "walls"]
    assert len(walls) == 4 * (2 * n + 1)
    w = p.face_object == p.object_names.index("S0.wallS")
    x = p.arrays.vertices[p.quads[w]][..., 0]
    assert x.min() == pytest.approx(-fs.OVERLAP) and x.max() == pytest.approx(RX + fs.OVERLAP)
    assert np.all(p.arrays.face_two_sided[np.isin(p.face_object, walls)])
    assert _shell_volume(p)[0] > air
    # windows: the shell is open to the outside, and a sun shines in
    s = fs.furnished_floor(5000, sun=True)
    assert _shell_volume(s)[0] < air - 2 * n * 0.5
    assert any(isinstance(light, SunLight) for light in s.arrays.lights)


def test_box_faces_point_outwards():
    R = fs._Rects()
    R.boxes([(0, 0, 0), (5, 5, 5)], [(1, 2, 3), (6, 6, 6)], R.object("b", "desk"))
    o, u, v, _ = R.arrays()
    n = np.cross(u, v)
    assert np.allclose(n.sum(0), 0)
    assert (n * (o + (u + v) / 2)).sum() / 3 == pytest.approx(6 + 1)


def test_a_tiny_floor_solves_and_every_object_is_lit():
    f = fs.furnished_floor(1200, n_side=1)
    s = Solver(f.arrays, SolveOptions(method="auto", tolerance=1e-3, corner_gather=False))
    s.advance()
    r = s.result()
    assert r.stop_reason == "converged"
    el = r.elements
    B = r.radiosity
    assert np.all(np.isfinite(B)) and B.min() >= 0
    front = ~el.back
    obj = f.face_object[el.face[front]]
    mean = (np.bincount(obj, weights=B[front, 1] * el.area[front], minlength=len(f.object_names))
            / np.bincount(obj, weights=el.area[front], minlength=len(f.object_names)))
    lamps = np.array(f.object_kind) == "lamps"
    assert np.all(mean > 0)                            # every room, desk, chair, book gets light
    assert mean[~lamps].max() < mean[lamps].min()
    assert (B[front & ~np.isin(el.face, np.flatnonzero(f.arrays.face_emission.max(1) > 0))] > 0).mean() > 0.99
    # energy: what leaves the lamps as exitance is at least their emission
    em = el.emission[:, 1] > 0
    assert np.all(B[em, 1] >= el.emission[em, 1] - 1e-9)


def test_mean_perror_is_the_solvers_mean():
    rng = np.random.default_rng(3)
    ref = rng.uniform(0, 2, (500, 3))
    ref[:10] = 0                                        # the floor of dark elements
    B = ref * rng.uniform(0.9, 1.1, (500, 3)) + 0.01
    area = rng.uniform(0.1, 1, 500)
    assert rh.mean_perror(B, ref, area) == pytest.approx(perror_stats(B, ref, area)["all"]["mean"], rel=1e-12)


def test_harness_options_and_table():
    assert rh.parse_opts("tolerance=1e-7,method=gathering,time_limit=inf,threads=1") == {
        "tolerance": 1e-7, "method": "gathering", "time_limit": float("inf"), "threads": 1}
    runs = [{"size": 10, "faces": 11, "elements": 12, "build_seconds": 0.1, "setup_seconds": 1.0,
             "first_history_seconds": 1.5, "reached": {"0.05": {"seconds": 2.0}}, "final_error": 0.03,
             "stop_reason": "time_limit", "peak_rss_mb": 300, "status": "finished"}]
    md = rh.table(runs, [0.05, 0.01])
    assert "| 10 | 11 | 12 | 0.10 | 1.00 | 1.50 | 2.00 | not reached | 0.0300 | time_limit | 300 | - | finished |" in md


def _harness(tmp_path, *extra, size=2500):
    out = tmp_path / "h"
    cmd = [sys.executable, "-m", "benchmarks.run_hierarchy", "--sizes", str(size), "--out", str(out), *extra]
    subprocess.run(cmd, cwd=REPO, check=True, capture_output=True, timeout=120,
                   env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    with open(out / "hierarchy.json") as f:
        return json.load(f)["runs"][0], (out / "hierarchy.md").read_text()


def test_harness_kills_a_run_over_its_time_and_keeps_what_it_measured(tmp_path):
    # 20k faces: the setup alone (form factors of 20,000 elements) takes well over
    # 8 s on 2 cores, while the child's start and the scene's build take ~1.5 s
    # idle (a 1.5 s cap at 10k killed the child before it had built the scene
    # on a machine loaded 5x)
    run, md = _harness(tmp_path, "--reference", "none", "--max-seconds", "8", size=20000)
    assert run["status"].startswith("did not finish")
    assert abs(run["faces"] - 20000) <= 2000 and run["build_seconds"] > 0
    assert run["peak_rss_mb"] > 50
    assert "did not finish" in md


def test_harness_records_a_refusal(tmp_path):
    run, _ = _harness(tmp_path, "--reference", "none", "--method", "exact", "--opt", "memory_budget_mb=1")
    assert run["status"] == "refused" and "memory budget" in run["error"]


@pytest.mark.slow
@pytest.mark.skipif(floor_import is None, reason="needs bpy")
def test_obj_round_trip_through_blender_matches_the_direct_build(tmp_path):
    floor, ex, rep = floor_import.round_trip(5000, workdir=str(tmp_path))
    assert rep["faces"][0] == rep["faces"][1] == floor.n_faces
    assert rep["objects_missing"] == [] and rep["objects"][0] == rep["objects"][1]
    assert rep["objects_with_other_face_count"] == 0
    assert rep["area_rel"] < 1e-6 and rep["object_area_rel_max"] < 1e-4      # %.6f coordinates
    assert rep["power_rel_max"] < 1e-6
    assert rep["reflectance_abs_max"] < 1e-5
    assert rep["emitting_faces"][0] == rep["emitting_faces"][1] > 0
    # the importer's meshes are not welded between grids: AUTO makes every face two-sided
    assert rep["two_sided_faces"][1] == floor.n_faces

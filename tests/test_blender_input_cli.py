"""Bad and odd input, part 3: the command line.

Every failure is one line on stderr naming the problem, exit status 2, and no
file left in the output directory. Most cases call `cli.main` in-process (the
same code `python -m` runs, which only adds `sys.exit`); one subprocess checks
the real exit status of the new flags.
"""
import os

import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import run_cli, saved_cornell  # noqa: E402

from interleaved_radiosity.operators import cli  # noqa: E402

from interleaved_radiosity.operators.bridge import build  # noqa: E402

CELL = 0.25


@pytest.fixture(autouse=True)
def fresh_file():
    bpy.ops.wm.read_homefile(use_empty=True)
    yield
    bpy.ops.wm.read_homefile(use_empty=True)


@pytest.fixture(scope="module")
def cornell(tmp_path_factory):
    return saved_cornell(tmp_path_factory, CELL, "in")


def fails(capsys, argv, needle, outdir=None):
    code = cli.main([str(a) for a in argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, err
    assert len(err) == 1 and err[0].startswith("radiosity: error:") and needle in err[0], err
    if outdir is not None:
        assert not os.listdir(outdir), os.listdir(outdir)
    return err[0]


@pytest.mark.parametrize("args, needle", [
    (["--memory-budget", "0"], "--memory-budget"),
    (["--memory-budget", "-5"], "> 0"),
    (["--memory-budget", "lots"], "--memory-budget"),
    (["--receivers", "SOME"], "invalid choice"),
    (["--two-sided", "maybe"], "invalid choice"),
    (["--max-steps", "-1"], "non-negative"),
    (["--gathers-per-session", "-1"], "non-negative"),
    (["--shots-per-session", "1.5"], "--shots-per-session"),
    (["--time-limit", "nan"], ">= 0"),
    (["--max-element-size", "-0.1"], ">= 0"),
    (["--attribute", " "], "--attribute"),
    (["--single-user=yes"], "--single-user"),
    (["--frobnicate"], "unrecognized"),
    (["--adaptive-levels", "-1"], "non-negative"),
    (["--adaptive-levels", "1.5"], "--adaptive-levels"),
    (["--adaptive-threshold", "0"], "> 0"),
    (["--adaptive-threshold", "inf"], "> 0"),
    (["--min-element-size", "-1"], ">= 0"),
    (["--min-element-size", "inf"], "min_element_size"),
    (["--max-elements", "0"], "positive"),
])
def test_bad_flag_values(capsys, cornell, tmp_path, args, needle):
    fails(capsys, ["bake", cornell, "--out", tmp_path / "o.blend", *args], needle, tmp_path)


@pytest.mark.parametrize("argv, needle", [
    ([], "required"),
    (["render"], "invalid choice"),
    (["bake", "in.blend"], "--out"),
    (["demo", "--cell-size", "0"], "--cell-size"),
    (["demo", "--resolution", "0"], "positive"),
])
def test_bad_commands(capsys, tmp_path, argv, needle):
    fails(capsys, argv, needle)


def test_input_problems(capsys, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    fails(capsys, ["bake", tmp_path / "nope.blend", "--out", out / "o.blend"], "no such file", out)
    fails(capsys, ["bake", tmp_path, "--out", out / "o.blend"], "no such file", out)    # a directory
    junk = tmp_path / "junk.blend"
    junk.write_bytes(b"BLENDER-v300" + os.urandom(64))
    fails(capsys, ["bake", junk, "--out", out / "o.blend"], "cannot read", out)
    empty = tmp_path / "empty.blend"
    empty.write_bytes(b"")
    fails(capsys, ["bake", empty, "--out", out / "o.blend"], "cannot read", out)


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads and writes everything")
def test_permissions(capsys, cornell, tmp_path):
    locked = tmp_path / "locked.blend"
    locked.write_bytes(cornell.read_bytes())
    locked.chmod(0)
    out = tmp_path / "out"
    out.mkdir()
    fails(capsys, ["bake", locked, "--out", out / "o.blend"], "permission denied", out)
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    fails(capsys, ["bake", cornell, "--out", ro / "o.blend"], "not writable", ro)


def test_output_problems(capsys, cornell, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    fails(capsys, ["bake", cornell, "--out", out], "is a directory", out)
    fails(capsys, ["bake", cornell, "--out", out / "o.blend", "--report", tmp_path / "x" / "r.json"],
          "does not exist", out)
    blocker = tmp_path / "file"
    blocker.write_text("")
    fails(capsys, ["bake", cornell, "--out", blocker / "o.blend"], "is not a directory", out)


def test_scene_problems_leave_no_output(capsys, cornell, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    line = fails(capsys, ["bake", cornell, "--out", out / "o.blend", "--report", out / "r.json",
                          "--reference", "--memory-budget", "0.01"], "MB", out)
    assert "budget of 0.01 MB" in line
    # Linked duplicates: refused by default, named, with the way out.
    build.new_cornell_scene(CELL)
    floor = bpy.data.objects["Floor"]
    twin = bpy.data.objects.new("FloorTwin", floor.data)
    twin.location.z = -1.0
    bpy.context.scene.collection.objects.link(twin)
    dup = tmp_path / "dup.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(dup), check_existing=False)
    line = fails(capsys, ["bake", dup, "--out", out / "o.blend"], "--single-user", out)
    assert "'Floor', 'FloorTwin'" in line
    # Nothing selected with --receivers selected.
    bpy.ops.object.select_all(action="DESELECT")
    bpy.ops.wm.save_as_mainfile(filepath=str(dup), check_existing=False)
    fails(capsys, ["bake", dup, "--out", out / "o.blend", "--single-user", "--receivers", "selected"],
          "selected", out)


def test_new_flags_in_a_real_process(tmp_path):
    build.new_cornell_scene(CELL)
    floor = bpy.data.objects["Floor"]
    twin = bpy.data.objects.new("FloorTwin", floor.data)
    twin.location.z = -1.0
    bpy.context.scene.collection.objects.link(twin)
    bpy.ops.object.select_all(action="DESELECT")
    for name in ("Floor", "FloorTwin", "Light"):
        bpy.data.objects[name].select_set(True)
    src = tmp_path / "in.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(src), check_existing=False)
    out, rep = tmp_path / "o.blend", tmp_path / "r.json"
    r = run_cli("bake", src, "--out", out, "--report", rep, "--single-user", "--receivers", "SELECTED",
                "--two-sided", "NEVER", "--memory-budget", "512", "--tolerance", "1e-3")
    assert r.returncode == 0, r.stderr
    import json
    data = json.loads(rep.read_text())
    assert sorted(data["scene"]["written"]) == ["Floor", "FloorTwin", "Light"]
    assert data["scene"]["single_user"] == ["FloorTwin"] or data["scene"]["single_user"] == ["Floor"]
    assert data["settings"]["receivers"] == "SELECTED" and data["solver_options"]["memory_budget_mb"] == 512
    assert data["kernels"]["compiled"] is True and data["kernels"]["status"] in r.stdout
    r = run_cli("bake", src, "--out", tmp_path / "p.blend", "--memory-budget", "-1")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "p.blend").exists()


def test_adaptive_levels_refine_and_write_finite_values(capsys, cornell, tmp_path):
    import json
    import numpy as np
    from blender_helpers import attribute
    reps = {}
    for levels in (0, 1):
        out, rep = tmp_path / f"a{levels}.blend", tmp_path / f"a{levels}.json"
        assert cli.main(["bake", str(cornell), "--out", str(out), "--report", str(rep), "--tolerance", "1e-3",
                         "--adaptive-levels", str(levels)]) == 0, capsys.readouterr().err
        reps[levels] = json.loads(rep.read_text())
    assert reps[1]["scene"]["elements"] > reps[0]["scene"]["elements"]
    assert [lv["level"] for lv in reps[1]["result"]["stats"]["adaptive"]] == [0, 1]
    assert reps[1]["settings"]["adaptive_levels"] == 1
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "a1.blend"), load_ui=False)
    for o in bpy.context.scene.objects:
        if o.type == "MESH":
            c = attribute(o)[:, :3]
            assert np.isfinite(c).all() and (c >= 0).all(), o.name


def test_warnings_print_once_and_a_nan_vertex_is_named(capsys, tmp_path):
    """Each warning once on stderr (the export's warnings also reach the solver's
    result, and used to be printed from both); a NaN coordinate named as such,
    with its object, not as zero area, and the rest of the object still baked."""
    build.new_cornell_scene(CELL)
    verts = [(0, 0, 0.3), (0.2, 0, 0.3), (0.4, 0, 0.3), (0.4, 0.1, 0.3), (0.6, 0, 0.3), (0.6, 0, 0.3), (0.7, 0.1, 0.3)]
    mesh = bpy.data.meshes.new("Bad")
    mesh.from_pydata(verts, [], [(0, 1, 3), (1, 2, 3), (4, 5, 6)])
    bad = bpy.data.objects.new("Bad", mesh)
    bad.location = (0.3, 0.3, 0.0)
    bpy.context.scene.collection.objects.link(bad)
    mesh.vertices[2].co = (float("nan"), 0.0, 0.3)
    src = tmp_path / "nan.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(src), check_existing=False)
    assert cli.main(["bake", str(src), "--out", str(tmp_path / "o.blend"), "--tolerance", "1e-3"]) == 0
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("warning:")]
    assert len(err) == len(set(err)), err
    nan = [ln for ln in err if "NaN or infinite" in ln]
    assert len(nan) == 1 and "'Bad'" in nan[0] and "1 triangle(s)" in nan[0], err
    zero = [ln for ln in err if "zero area" in ln]
    assert len(zero) == 1 and "'Bad'" in zero[0] and "1 degenerate" in zero[0], err
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "o.blend"), load_ui=False)
    from blender_helpers import attribute
    import math
    import numpy as np
    c = attribute(bpy.data.objects["Bad"])[:, :3]
    # the good triangle is lit where it is open: its corners inside the tall block and beyond
    # the right wall are dark, as Cycles has them (the final gather evaluates each corner)
    assert np.isfinite(c).all() and c[:3].max() > 0
    np.testing.assert_array_equal(c[3:], 0.0)                 # the NaN and the zero-area ones store 0
    assert math.isnan(bpy.data.objects["Bad"].data.vertices[2].co.x)   # the mesh is as it was
    assert np.isfinite(attribute(bpy.data.objects["Floor"])).all()

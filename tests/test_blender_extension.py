"""Oracle: Blender's own extension tool (blender_ext.py, shipped in the bpy wheel)."""
import glob
import importlib.util
import os
import subprocess
import sys
import zipfile

import pytest

from blender_helpers import REPO


def _blender_ext():
    spec = importlib.util.find_spec("bpy")
    if spec is None:
        pytest.skip("bpy wheel not installed")
    hits = glob.glob(os.path.join(os.path.dirname(spec.origin), "*", "scripts", "addons_core",
                                  "bl_pkg", "cli", "blender_ext.py"))
    if not hits:
        pytest.skip("blender_ext.py not found in the bpy wheel")
    return hits[0]


def test_manifest_validates():
    r = subprocess.run([sys.executable, _blender_ext(), "validate", REPO],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "Success" in r.stdout


def test_build_packs_the_addon_only(tmp_path):
    r = subprocess.run([sys.executable, _blender_ext(), "build", "--source-dir", REPO,
                        "--output-dir", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    (zpath,) = tmp_path.glob("interleaved_radiosity-*.zip")
    names = zipfile.ZipFile(zpath).namelist()
    for required in ("blender_manifest.toml", "__init__.py", "operators/bake.py", "solver/scene.py"):
        assert required in names
    assert not [n for n in names if n.startswith((".venv/", "tests/", ".git/", ".hypothesis/", "out/"))]


def test_kernel_warm_up_thread_loads_the_compiled_kernels():
    """register() in a UI session starts it; here it is started directly and joined."""
    import threading

    import interleaved_radiosity
    from interleaved_radiosity.solver import jit
    assert jit.AVAILABLE, jit.WHY_NOT
    t = interleaved_radiosity._warm_up_kernels()
    assert isinstance(t, threading.Thread) and t.name == "radiosity-warm-up"
    t.join(timeout=120)
    assert not t.is_alive()
    assert jit.classify_pairs.signatures and jit.level_sum.signatures


def test_kernel_cache_works_under_both_import_names(tmp_path):
    """The same jit.py imported as `solver.jit` (tests) and as the add-on's module (Blender, CLI).

    numba's cache is keyed by file but rebuilds kernels by module name: one
    shared cache made the add-on fail with "No module named 'solver'" after
    the tests had run. Each order, each in a fresh process.
    """
    as_solver = f"import sys; sys.path.insert(0, {REPO!r}); import solver.jit as j; j.warm_up(); print(j.__name__)"
    as_addon = "import interleaved_radiosity.solver.jit as j; j.warm_up(); print(j.__name__)"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "NUMBA_CACHE_DIR")}
    for code in (as_solver, as_addon, as_solver, as_addon):
        p = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True)
        assert p.returncode == 0, p.stderr[-2000:]

"""Oracle: Blender's own extension tool (blender_ext.py, shipped in the bpy wheel)."""
import glob
import importlib.util
import os
import subprocess
import sys
import zipfile

import pytest

from blender_helpers import REPO

pytestmark = pytest.mark.packaging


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
    for required in ("blender_manifest.toml", "__init__.py", "operators/bake/operator.py", "solver/scene.py"):
        assert required in names
    assert not [n for n in names if n.startswith((".venv/", ".venv313/", "docs/", "tests/", ".git/", ".hypothesis/", "out/"))]


def test_kernel_warm_up_thread_loads_the_compiled_kernels():
    """register() in a UI session starts it; here it is started directly and joined."""
    import threading

    import interleaved_radiosity
    from interleaved_radiosity.solver.transport import kernels
    assert kernels.AVAILABLE, kernels.WHY_NOT
    t = interleaved_radiosity._warm_up_kernels()
    assert isinstance(t, threading.Thread) and t.name == "radiosity-warm-up"
    t.join(timeout=120)
    assert not t.is_alive()
    assert kernels.classify_pairs.signatures and kernels.level_sum.signatures


def test_kernel_cache_works_under_both_import_names(tmp_path):
    """The same kernels.py imported as `interleaved_radiosity...` (the venv, the CLI)
    and as an installed extension's `bl_ext.<repo>.interleaved_radiosity...`.

    numba's cache is keyed by file but rebuilds kernels by module name: one
    shared cache made the add-on fail with "No module named ..." after the
    tests had run. Each order, each in a fresh process.
    """
    ext = tmp_path / "bl_ext" / "user_default"
    ext.mkdir(parents=True)
    (tmp_path / "bl_ext" / "__init__.py").write_text("")
    (ext / "__init__.py").write_text("")
    (ext / "interleaved_radiosity").symlink_to(REPO)
    code = ("import sys; sys.path.insert(0, {root!r}); from {pkg}.solver.warm_up import warm_up; warm_up(); "
            "from {pkg}.solver.transport import kernels as k; assert k.AVAILABLE, k.WHY_NOT; print(k.__name__)")
    as_venv = code.format(root=str(tmp_path), pkg="interleaved_radiosity")
    as_addon = code.format(root=str(tmp_path), pkg="bl_ext.user_default.interleaved_radiosity")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "NUMBA_CACHE_DIR")}
    for code in (as_venv, as_addon, as_venv, as_addon):
        p = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True)
        assert p.returncode == 0, p.stderr[-2000:]

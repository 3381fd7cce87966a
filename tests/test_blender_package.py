"""`make package`: per-platform zips with the embreex, numba and llvmlite wheels; the
Linux zip installs, bakes with its bundled embreex and numba (the compiled kernels)
and uninstalls (Blender's own extension operators).

Builds the zips itself (scripts/build_extension.py); downloaded wheels are cached
in wheels/ (gitignored), so only the first run needs PyPI (~500 MB).
"""
import os
import re
import subprocess
import sys
import tempfile
import zipfile

import pytest

pytest.importorskip("bpy")

from blender_helpers import REPO  # noqa: E402

sys.path.insert(0, os.path.join(REPO, "scripts"))
import build_extension  # noqa: E402

pytestmark = pytest.mark.packaging


@pytest.fixture(scope="module")
def zips(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    try:
        return build_extension.build(str(out), os.path.join(REPO, "wheels"), list(build_extension.PLATFORMS))
    except SystemExit as e:
        if "pip download failed" in str(e) and os.environ.get("IR_OFFLINE"):
            pytest.skip(f"offline: {e}")
        raise


def _wheel_key(path):
    name, version, python = os.path.basename(path).split("-")[:3]
    return name, version, python


def test_one_zip_per_platform_with_its_wheels(zips):
    assert len(zips) == 4
    for z in zips:
        plat = os.path.basename(z)[:-4].split("-")[-1].replace("_", "-")
        expected = sorted((*req.split("=="), "cp" + py.replace(".", ""))
                          for py in build_extension.PYTHONS for req in build_extension.requirements(py, plat))
        assert {n for n, _, _ in expected} <= {"embreex", "numba", "llvmlite"}
        names = zipfile.ZipFile(z).namelist()
        wheels = [n for n in names if n.endswith(".whl")]
        assert sorted(_wheel_key(w) for w in wheels) == expected, (z, wheels)
        assert all(build_extension.blender_platform(w) == plat for w in wheels), (z, wheels)
        assert not [n for n in names if "numpy" in n.lower()]
        assert not [n for n in names if n.endswith((".nbi", ".nbc", ".pyc"))], z
        assert not [n for n in names if n.split("/")[0] in build_extension.SKIP - {"wheels"}], z
        for required in ("blender_manifest.toml", "__init__.py", "operators/bake/operator.py", "ui/panel.py",
                         "solver/transport/kernels.py"):
            assert required in names
        manifest = zipfile.ZipFile(z).read("blender_manifest.toml").decode()
        assert "wheels" in manifest and plat in manifest


def test_no_jit_leaves_numba_out():
    for plat in build_extension.PLATFORMS:
        for py in build_extension.PYTHONS:
            assert build_extension.requirements(py, plat, jit=False) == (build_extension.EMBREEX,)


def test_jit_pins_cover_every_platform_and_python():
    assert set(build_extension.JIT) == {(p, py) for p in build_extension.PLATFORMS for py in build_extension.PYTHONS}
    for pins in build_extension.JIT.values():
        assert pins == () or sorted(r.split("==")[0] for r in pins) == ["llvmlite", "numba"], pins
    # the macOS x86_64 zip: no numba with Intel-Mac wheels accepts Blender 5.1+'s numpy 2.4+
    assert build_extension.requirements("3.13", "macos-x64") == (build_extension.EMBREEX,)


def test_bundled_numba_accepts_the_numpy_it_serves(zips):
    """Each bundled numba's own import check admits SERVED_NUMPY for its Python (build checks it too)."""
    seen = 0
    for z in zips:
        with zipfile.ZipFile(z) as zf, tempfile.TemporaryDirectory() as tmp:
            for n in zf.namelist():
                if n.startswith("wheels/numba-"):
                    w = zf.extract(n, tmp)
                    cp = n.split("-")[2]                     # "cp313"
                    (lo, hi), py = build_extension.numba_numpy_range(w), cp[2] + "." + cp[3:]
                    need_lo, need_hi = build_extension.SERVED_NUMPY[py]
                    assert lo <= need_lo and need_hi <= hi, (n, lo, hi, py)
                    seen += 1
    assert seen == sum(1 for pins in build_extension.JIT.values() if pins)


def test_makefile_pins_are_the_linux_zip_pins():
    """The dev venv (make venv) runs the numba, llvmlite and embreex the Linux zip bundles."""
    with open(os.path.join(REPO, "Makefile")) as f:
        text = f.read()
    for py in build_extension.PYTHONS:
        m = re.search(r"^PINS_%s\s*:=(.*)$" % re.escape(py), text, re.M)
        assert m, f"no PINS_{py} in the Makefile"
        for req in build_extension.requirements(py, "linux-x64"):
            assert req in m.group(1).split(), (py, req, m.group(1))


def test_numpy_check_refuses_a_numba_that_cannot_import(tmp_path):
    w = tmp_path / "numba-0.62.1-cp313-cp313-win_amd64.whl"
    with zipfile.ZipFile(w, "w") as zf:
        zf.writestr("numba/__init__.py", "if numpy_version < (1, 22): pass\nif numpy_version > (2, 3): pass\n")
    with pytest.raises(SystemExit, match="accepts numpy 1.22 - 2.3"):
        build_extension.check_numpy_fit([str(w)])


def test_linux_zip_installs_bakes_with_bundled_numba_and_uninstalls(zips, tmp_path):
    (linux,) = [z for z in zips if z.endswith("linux_x64.zip")]
    user = tmp_path / "blender_user"
    user.mkdir()
    pins = build_extension.requirements("%d.%d" % sys.version_info[:2], "linux-x64")
    env = {k: v for k, v in os.environ.items() if k not in ("RADIOSITY_NO_JIT", "NUMBA_DISABLE_JIT")}
    r = subprocess.run([sys.executable, os.path.join(REPO, "tests", "package_install_script.py"),
                        linux, str(user), *pins], capture_output=True, text=True, timeout=600,
                       cwd=str(tmp_path), env=env)
    assert r.returncode == 0 and r.stdout.strip().endswith("OK"), r.stdout[-3000:] + r.stderr[-3000:]
    assert "solver.transport.kernels backend: numba " in r.stdout, r.stdout[-3000:]
    print(r.stdout)

"""`make package`: per-platform zips with the embreex, numba and llvmlite wheels; the
Linux zip installs, bakes with its bundled embreex and numba (the compiled kernels)
and uninstalls (Blender's own extension operators).

Builds the zips itself (scripts/build_extension.py); downloaded wheels are cached
in wheels/ (gitignored), so only the first run needs PyPI (~500 MB).
"""
import os
import subprocess
import sys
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
    expected = sorted((*req.split("=="), "cp" + py.replace(".", ""))
                      for py in build_extension.PYTHONS for req in build_extension.requirements(py))
    assert {n for n, _, _ in expected} == {"embreex", "numba", "llvmlite"}
    for z in zips:
        plat = os.path.basename(z)[:-4].split("-")[-1].replace("_", "-")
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
    assert build_extension.requirements("3.11", jit=False) == (build_extension.EMBREEX,)
    assert build_extension.requirements("3.13", jit=False) == (build_extension.EMBREEX,)


def test_linux_zip_installs_bakes_with_bundled_numba_and_uninstalls(zips, tmp_path):
    (linux,) = [z for z in zips if z.endswith("linux_x64.zip")]
    user = tmp_path / "blender_user"
    user.mkdir()
    pins = build_extension.requirements("%d.%d" % sys.version_info[:2])
    env = {k: v for k, v in os.environ.items() if k not in ("RADIOSITY_NO_JIT", "NUMBA_DISABLE_JIT")}
    r = subprocess.run([sys.executable, os.path.join(REPO, "tests", "package_install_script.py"),
                        linux, str(user), *pins], capture_output=True, text=True, timeout=600,
                       cwd=str(tmp_path), env=env)
    assert r.returncode == 0 and r.stdout.strip().endswith("OK"), r.stdout[-3000:] + r.stderr[-3000:]
    assert "solver.transport.kernels backend: numba " in r.stdout, r.stdout[-3000:]
    print(r.stdout)

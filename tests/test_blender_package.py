"""`make package`: per-platform zips with the embreex wheels; the Linux zip installs,
bakes with its bundled embreex and uninstalls (Blender's own extension operators).

Builds the zips itself (scripts/build_extension.py); downloaded wheels are cached
in wheels/ (gitignored), so only the first run needs PyPI (~90 MB).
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


@pytest.fixture(scope="module")
def zips(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    try:
        return build_extension.build(str(out), os.path.join(REPO, "wheels"), list(build_extension.PLATFORMS))
    except SystemExit as e:
        if "pip download failed" in str(e) and os.environ.get("IR_OFFLINE"):
            pytest.skip(f"offline: {e}")
        raise


def test_one_zip_per_platform_with_its_wheels(zips):
    assert len(zips) == 4
    for z in zips:
        plat = os.path.basename(z)[:-4].split("-")[-1].replace("_", "-")
        names = zipfile.ZipFile(z).namelist()
        wheels = [n for n in names if n.endswith(".whl")]
        assert sorted(w.split("-")[2] for w in wheels) == ["cp311", "cp313"], (z, wheels)
        assert all(build_extension.blender_platform(w) == plat for w in wheels), (z, wheels)
        assert not [n for n in names if "numpy" in n.lower()]
        assert not [n for n in names if n.split("/")[0] in build_extension.SKIP - {"wheels"}], z
        for required in ("blender_manifest.toml", "__init__.py", "operators/bake.py", "ui/panel.py"):
            assert required in names
        manifest = zipfile.ZipFile(z).read("blender_manifest.toml").decode()
        assert "wheels" in manifest and plat in manifest


def test_linux_zip_installs_bakes_and_uninstalls(zips, tmp_path):
    (linux,) = [z for z in zips if z.endswith("linux_x64.zip")]
    user = tmp_path / "blender_user"
    user.mkdir()
    r = subprocess.run([sys.executable, os.path.join(REPO, "tests", "package_install_script.py"),
                        linux, str(user)], capture_output=True, text=True, timeout=300,
                       cwd=str(tmp_path))
    assert r.returncode == 0 and r.stdout.strip().endswith("OK"), r.stdout[-3000:] + r.stderr[-3000:]

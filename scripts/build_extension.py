"""Build the per-platform extension zips with the embreex, numba and llvmlite wheels bundled.

    python scripts/build_extension.py [--output-dir dist] [--wheel-cache wheels]
                                      [--platform linux-x64 ...] [--no-jit]

1. Downloads embreex, numba and llvmlite (``pip download --only-binary
   --no-deps``; the versions pinned in ``EMBREEX`` and, per platform and Python, ``JIT``)
   for every platform and for Python 3.11 (Blender 4.2 - 5.0) and 3.13 (Blender 5.1+) into a cache
   (default ``wheels/``, gitignored; a cached wheel is not fetched again).
   ``--no-jit`` leaves numba and llvmlite out (lean zips: solver/transport/kernels.py then
   falls back to numpy). numpy is not bundled: Blender ships it (``--no-deps``). Each
   bundled numba is checked against the numpy of the Blenders it serves (``SERVED_NUMPY``).
   docs/packaging.md has the pins, the reasons and what was tested.
2. Stages the package (source only) in a temporary directory, adds the wheels
   and a manifest that lists them with ``platforms``: the repo's own manifest
   stays wheel-free, so the checked-out repo keeps working as a dev add-on.
3. Runs Blender's own ``blender_ext.py build --split-platforms`` (from the bpy
   wheel), which validates the manifest, applies its exclusions, and writes one
   zip per platform holding only that platform's wheels.
"""
from __future__ import annotations

import argparse
import glob
import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EMBREEX = "embreex==4.4.0.post1"
PYTHONS = ("3.11", "3.13")
# Bundled per (platform, Python): embreex always, numba + llvmlite (solver/transport/kernels.py)
# unless --no-jit.
# Blender's extension wheels: one zip per platform lists the wheels for both Pythons in one
# manifest `wheels` list, and Blender installs those whose cpXY tag is its own Python, so a zip
# can carry a different numba per Python, or none for one of them.
#
# Each pin is the newest numba (with the llvmlite it requires) that has a wheel for that platform
# and Python AND accepts the numpy of every Blender the wheel serves (SERVED_NUMPY). numba refuses
# to import with a numpy outside its range (numba/__init__.py, _ensure_critical_deps: "Numba needs
# NumPy 2.3 or less. Got NumPy 2.5."); solver/transport/kernels.py then falls back to numpy, so a
# mismatch costs speed, never a bake. Where no numba fits, that zip ships without numba for that Python rather
# than with one that cannot import. `build` checks every bundled numba against SERVED_NUMPY.
#
# numpy accepted, from each numba's own _ensure_critical_deps (= its Requires-Dist numpy):
#   numba 0.61.2 / llvmlite 0.44.0: numpy 1.24 - 2.2
#   numba 0.62.1 / llvmlite 0.45.1: numpy 1.22 - 2.3   (the last numba with macOS x86_64 wheels)
#   numba 0.68.1 / llvmlite 0.50.0: numpy 1.22 - 2.5
# Wheels checked with `pip download --no-deps --only-binary=:all: --platform TAG --python-version
# 3.11|3.13 numba==X` (2026-12-14): 0.68.1 has cp311 and cp313 wheels for linux (manylinux_2_28),
# windows and macOS arm64, none for macOS x86_64; 0.63.0 and 0.65.1 have no macOS x86_64 wheels
# either (cp311 or cp313); 0.62.1 has both. PyPI's bpy wheels for macOS x86_64 stop at 4.5.x
# (cp311): Blender 5.x has no Intel-Mac build, so macos-x64 / 3.13 serves no known Blender.
SERVED_NUMPY = {
    # Blender 4.2 - 5.0 ship numpy 1.26 (the bpy 5.0.1 wheel needs numpy<2).
    "3.11": ((1, 26), (1, 26)),
    # Blender 5.1+: the bpy 5.1 - 5.3 wheels need numpy>=2.2,<3; pip gives bpy 5.3.1 numpy 2.5.5,
    # the newest numpy released (2026-12-14). No numba accepts numpy 2.6+ yet.
    "3.13": ((2, 2), (2, 5)),
}
NUMBA_068 = ("numba==0.68.1", "llvmlite==0.50.0")     # numpy 1.22 - 2.5
NUMBA_062 = ("numba==0.62.1", "llvmlite==0.45.1")     # numpy 1.22 - 2.3
JIT = {
    ("linux-x64", "3.11"): NUMBA_068,
    ("linux-x64", "3.13"): NUMBA_068,
    ("windows-x64", "3.11"): NUMBA_068,
    ("windows-x64", "3.13"): NUMBA_068,
    ("macos-arm64", "3.11"): NUMBA_068,
    ("macos-arm64", "3.13"): NUMBA_068,
    # Blender 4.2 - 4.5 on Intel Macs: numpy 1.26 is inside 0.62.1's range.
    ("macos-x64", "3.11"): NUMBA_062,
    # No numba with macOS x86_64 wheels accepts numpy 2.4+ (0.62.1 stops at 2.3): numpy path.
    ("macos-x64", "3.13"): (),
}
PLATFORMS = {            # Blender platform -> pip platform tags (pip prefers the first)
    "windows-x64": ("win_amd64",),
    "macos-arm64": ("macosx_13_0_arm64",),     # pip also accepts older macOS tags (numba: 11.0)
    "macos-x64": ("macosx_13_0_x86_64",),
    # pip does not widen manylinux_2_28 to older glibc tags; numba and llvmlite ship
    # manylinux2014 (glibc 2.17) only. Blender's Linux builds need glibc 2.28: both run.
    "linux-x64": ("manylinux_2_28_x86_64", "manylinux2014_x86_64"),
}
# Not part of the extension: dev, tests, caches and build products.
SKIP = {".git", ".venv", ".venv313", ".ci", "docs", "tests", "benchmarks", "out", "dist", "wheels", "scripts", "build",
        "paper", ".hypothesis", ".pytest_cache", "__pycache__", "Makefile", "pyproject.toml", ".gitignore"}


def blender_ext():
    spec = importlib.util.find_spec("bpy")
    if spec is None:
        raise SystemExit("build_extension: the bpy wheel is needed (it ships blender_ext.py)")
    hits = glob.glob(os.path.join(os.path.dirname(spec.origin), "*", "scripts", "addons_core",
                                  "bl_pkg", "cli", "blender_ext.py"))
    if not hits:
        raise SystemExit("build_extension: blender_ext.py not found in the bpy wheel")
    return hits[0]


def blender_platform(wheel):
    """Blender platform of a wheel file name (its last tag), or None."""
    tag = os.path.basename(wheel)[:-len(".whl")].split("-")[-1]
    if tag.startswith("win") and tag.endswith("amd64"):
        return "windows-x64"
    if tag.startswith("macosx"):
        return "macos-arm64" if tag.endswith("arm64") else "macos-x64" if tag.endswith("x86_64") else None
    if "linux" in tag and tag.endswith("x86_64"):
        return "linux-x64"
    return None


def requirements(py, platform, jit=True):
    """The pinned requirements bundled for Python `py` ("3.11") in the `platform` zip."""
    return (EMBREEX, *JIT[platform, py]) if jit else (EMBREEX,)


def numba_numpy_range(wheel):
    """((major, minor), (major, minor)): the numpy versions a numba wheel's import check accepts."""
    import re
    import zipfile
    src = zipfile.ZipFile(wheel).read("numba/__init__.py").decode()
    lo = re.search(r"numpy_version < \((\d+), (\d+)\)", src)
    hi = re.search(r"numpy_version > \((\d+), (\d+)\)", src)
    if not (lo and hi):
        raise SystemExit(f"build_extension: no numpy bounds found in {os.path.basename(wheel)}")
    return tuple(map(int, lo.groups())), tuple(map(int, hi.groups()))


def check_numpy_fit(wheels):
    """Every bundled numba must accept the numpy of the Blenders its Python serves (SERVED_NUMPY)."""
    for w in wheels:
        name, version, cp = os.path.basename(w).split("-")[:3]
        if name != "numba":
            continue
        py = cp[2] + "." + cp[3:]
        (lo, hi), (need_lo, need_hi) = numba_numpy_range(w), SERVED_NUMPY[py]
        if not (lo <= need_lo and need_hi <= hi):
            raise SystemExit(f"build_extension: {os.path.basename(w)} accepts numpy %d.%d - %d.%d, but "
                             "Blender's for Python %s is %d.%d - %d.%d" % (*lo, *hi, py, *need_lo, *need_hi))


def _cached(cache, req, py, plat):
    cp = "cp" + py.replace(".", "")
    name, ver = req.split("==")
    return [w for w in glob.glob(os.path.join(cache, f"{name}-{ver}-{cp}-{cp}-*.whl"))
            if blender_platform(w) == plat]


def fetch_wheels(cache, platforms, jit=True):
    os.makedirs(cache, exist_ok=True)
    wheels = []
    for plat in platforms:
        tags = [a for t in PLATFORMS[plat] for a in ("--platform", t)]
        for py in PYTHONS:
            for req in requirements(py, plat, jit):
                hit = _cached(cache, req, py, plat)
                if not hit:
                    cmd = [sys.executable, "-m", "pip", "download", req, "--only-binary=:all:",
                           "--no-deps", *tags, "--python-version", py, "-d", cache, "-q"]
                    r = subprocess.run(cmd, capture_output=True, text=True)
                    if r.returncode != 0:
                        raise SystemExit(f"build_extension: pip download failed for {req}, {plat} / Python {py}: "
                                         + (r.stderr.strip().splitlines() or ["?"])[-1])
                    hit = _cached(cache, req, py, plat)
                if len(hit) != 1:
                    raise SystemExit(f"build_extension: expected one {req} wheel for {plat} / {py}, found {hit}")
                wheels.append(hit[0])
    return wheels


def stage(dest, wheels, platforms):
    def ignore(d, names):
        return [n for n in names if n in SKIP or n.startswith(".venv") or n.endswith((".pyc", ".zip", ".blend1"))]

    shutil.copytree(REPO, dest, ignore=ignore, symlinks=False)
    os.makedirs(os.path.join(dest, "wheels"))
    for w in wheels:
        shutil.copy2(w, os.path.join(dest, "wheels"))
    with open(os.path.join(dest, "blender_manifest.toml")) as f:
        text = f.read()
    lines = ["", "# Added by scripts/build_extension.py", "platforms = ["]
    lines += [f'  "{p}",' for p in platforms] + ["]", "wheels = ["]
    lines += [f'  "./wheels/{os.path.basename(w)}",' for w in sorted(wheels)] + ["]", ""]
    # top-level keys must come before the first [table]
    head, sep, tail = text.partition("\n[")
    with open(os.path.join(dest, "blender_manifest.toml"), "w") as f:
        f.write(head.rstrip() + "\n" + "\n".join(lines) + sep + tail)


def build(output_dir, cache, platforms, jit=True):
    wheels = fetch_wheels(cache, platforms, jit)
    check_numpy_fit(wheels)
    os.makedirs(output_dir, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="ir-ext-") as tmp:
        src = os.path.join(tmp, "interleaved_radiosity")
        stage(src, wheels, platforms)
        tool = blender_ext()
        for sub in (["validate", src],
                    ["build", "--source-dir", src, "--output-dir", output_dir, "--split-platforms"]):
            r = subprocess.run([sys.executable, tool, *sub], capture_output=True, text=True)
            if r.returncode != 0:
                raise SystemExit(f"build_extension: blender_ext.py {sub[0]} failed:\n{r.stdout}{r.stderr}")
    zips = sorted(glob.glob(os.path.join(output_dir, "interleaved_radiosity-*-*.zip")))
    return [z for z in zips if any(p.replace("-", "_") in z for p in platforms)]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--output-dir", default=os.path.join(REPO, "dist"))
    p.add_argument("--wheel-cache", default=os.path.join(REPO, "wheels"))
    p.add_argument("--platform", action="append", choices=sorted(PLATFORMS),
                   help="build only these (default: all four)")
    p.add_argument("--no-jit", action="store_true",
                   help="leave numba and llvmlite out (lean zips; the solver then runs on numpy)")
    a = p.parse_args(argv)
    for z in build(os.path.abspath(a.output_dir), os.path.abspath(a.wheel_cache),
                   a.platform or list(PLATFORMS), jit=not a.no_jit):
        print(f"{z}  {os.path.getsize(z) / 2**20:.1f} MiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())

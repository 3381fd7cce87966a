"""Build the per-platform extension zips with the embreex, numba and llvmlite wheels bundled.

    python scripts/build_extension.py [--output-dir dist] [--wheel-cache wheels]
                                      [--platform linux-x64 ...] [--no-jit]

1. Downloads embreex, numba and llvmlite (``pip download --only-binary
   --no-deps``; the versions pinned in ``EMBREEX`` and ``JIT``) for every platform and for
   Python 3.11 (Blender 4.2 - 5.0) and 3.13 (Blender 5.1+) into a cache
   (default ``wheels/``, gitignored; a cached wheel is not fetched again).
   ``--no-jit`` leaves numba and llvmlite out (lean zips: solver/jit.py then
   falls back to numpy). numpy is not bundled: Blender ships it (``--no-deps``).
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
# Bundled per Python version: embreex always, numba + llvmlite (solver/jit.py) unless --no-jit.
# Each numba pin must have a wheel for all four platforms and accept the numpy Blender ships
# for that Python (numba refuses to import with a numpy outside its range; solver/jit.py then
# falls back to numpy, so a mismatch costs speed, never a bake).
JIT = {
    # Blender 4.2 - 5.0 ship numpy 1.26 (the bpy 5.0.1 wheel needs numpy<2);
    # numba 0.61.2 accepts numpy 1.24 - 2.2.
    "3.11": ("numba==0.61.2", "llvmlite==0.44.0"),
    # Blender 5.1+ ship numpy 2.x (the bpy 5.1.1+ wheels need numpy>=2.2,<3). 0.62.1 / 0.45.1 is
    # the newest pair with cp313 wheels for all four platforms (checked with pip download on
    # 2026-12-12: numba >= 0.63 and llvmlite >= 0.46 have no macOS x86_64 wheels). It accepts
    # numpy 1.22 - 2.3.
    "3.13": ("numba==0.62.1", "llvmlite==0.45.1"),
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
SKIP = {".git", ".venv", ".ci", "tests", "benchmarks", "out", "dist", "wheels", "scripts", "build",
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


def requirements(py, jit=True):
    """The pinned requirements bundled for Python `py` ("3.11")."""
    return (EMBREEX, *JIT[py]) if jit else (EMBREEX,)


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
            for req in requirements(py, jit):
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
        return [n for n in names if n in SKIP or n.endswith((".pyc", ".zip", ".blend1"))]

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

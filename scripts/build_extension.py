"""Build the per-platform extension zips with the embreex wheels bundled.

    python scripts/build_extension.py [--output-dir dist] [--wheel-cache wheels]
                                      [--platform linux-x64 ...]

1. Downloads embreex (``pip download --only-binary --no-deps``) for every
   platform and for Python 3.11 (Blender 4.2 - 5.0) and 3.13 (Blender 5.1+)
   into a cache (default ``wheels/``, gitignored; a cached wheel is not
   fetched again). numpy is not bundled: Blender ships it (``--no-deps``).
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
PLATFORMS = {            # Blender platform -> pip platform tag
    "windows-x64": "win_amd64",
    "macos-arm64": "macosx_13_0_arm64",
    "macos-x64": "macosx_13_0_x86_64",
    "linux-x64": "manylinux_2_28_x86_64",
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


def _cached(cache, py, plat):
    cp = "cp" + py.replace(".", "")
    name, ver = EMBREEX.split("==")
    return [w for w in glob.glob(os.path.join(cache, f"{name}-{ver}-{cp}-{cp}-*.whl"))
            if blender_platform(w) == plat]


def fetch_wheels(cache, platforms):
    os.makedirs(cache, exist_ok=True)
    wheels = []
    for plat in platforms:
        tag = PLATFORMS[plat]
        for py in PYTHONS:
            hit = _cached(cache, py, plat)
            if not hit:
                cmd = [sys.executable, "-m", "pip", "download", EMBREEX, "--only-binary=:all:",
                       "--no-deps", "--platform", tag, "--python-version", py, "-d", cache, "-q"]
                r = subprocess.run(cmd, capture_output=True, text=True)
                if r.returncode != 0:
                    raise SystemExit(f"build_extension: pip download failed for {plat} / Python {py}: "
                                     + (r.stderr.strip().splitlines() or ["?"])[-1])
                hit = _cached(cache, py, plat)
            if len(hit) != 1:
                raise SystemExit(f"build_extension: expected one embreex wheel for {plat} / {py}, found {hit}")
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


def build(output_dir, cache, platforms):
    wheels = fetch_wheels(cache, platforms)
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
    a = p.parse_args(argv)
    for z in build(os.path.abspath(a.output_dir), os.path.abspath(a.wheel_cache),
                   a.platform or list(PLATFORMS)):
        print(f"{z}  {os.path.getsize(z) / 2**20:.1f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())

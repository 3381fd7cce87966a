"""The first bake after installing (issue 12): numba compiled the kernels in the
first bake of a --background run (8-10 s on a 650-element box, against 0.5 s
warm). Registration in background mode now compiles them when their cache is
empty (the first registration after an install, e.g. in `blender --command
extension install-file --enable`), so the first bake only loads them.

Each step runs in its own interpreter with an empty NUMBA_CACHE_DIR: a fresh
install. Measured with the built Linux zip (docs in the report of issue 12):
first bake after install 9.7 s -> 1.8-2.0 s in a new process (0.6-0.8 s warm).
"""
import json
import os
import subprocess
import sys

import pytest

pytest.importorskip("bpy")
pytest.importorskip("numba")

from blender_helpers import PACKAGE_DIR, REPO  # noqa: E402

pytestmark = pytest.mark.slow

REGISTER = """
import json, sys, time
import bpy
import interleaved_radiosity as ir
t = time.perf_counter()
ir.register()
out = {"register": time.perf_counter() - t, "background": bpy.app.background}
if "--bake" in sys.argv:
    from interleaved_radiosity.operators.bake import pipeline
    from interleaved_radiosity.operators.bake.settings import BakeSettings
    from interleaved_radiosity.operators.bridge import build
    from interleaved_radiosity.solver.transport import kernels
    build.new_cornell_scene(0.15)
    t = time.perf_counter()
    pipeline.run_bake(BakeSettings(tolerance=1e-3))
    out["bake"] = time.perf_counter() - t
    disp = {n: v for n, v in vars(kernels).items() if hasattr(v, "stats") and hasattr(v, "signatures")}
    out["misses"] = {n: sum(v.stats.cache_misses.values()) for n, v in disp.items()}
    out["hits"] = {n: sum(v.stats.cache_hits.values()) for n, v in disp.items()}
ir.unregister()
print("RESULT " + json.dumps(out))
"""


def _run(cache, *args):
    env = {k: v for k, v in os.environ.items() if k not in ("RADIOSITY_NO_JIT", "NUMBA_DISABLE_JIT")}
    env["NUMBA_CACHE_DIR"] = str(cache)
    if PACKAGE_DIR:
        env["PYTHONPATH"] = PACKAGE_DIR + os.pathsep + env.get("PYTHONPATH", "")
    r = subprocess.run([sys.executable, "-c", REGISTER, *args], cwd=REPO, env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT "):]), r.stdout


def _cached(cache):
    return [os.path.join(d, f) for d, _, fs in os.walk(cache) for f in fs if f.endswith(".nbi")]


def test_background_registration_compiles_once_and_the_first_bake_only_loads(tmp_path):
    cache = tmp_path / "numba"
    first, out = _run(cache)                       # the registration right after installing
    assert first["background"] is True
    assert "compiled the form-factor kernels once" in out, out
    assert _cached(cache), "registration wrote no kernel cache"
    again, out = _run(cache, "--bake")            # a later --background run: its first bake
    assert "compiled the form-factor kernels" not in out, out      # warm cache: nothing at registration
    ran = {n for n, h in again["hits"].items() if h}
    assert ran, again
    assert all(m == 0 for m in again["misses"].values()), {k: v for k, v in again["misses"].items() if v}   # nothing compiled in the bake

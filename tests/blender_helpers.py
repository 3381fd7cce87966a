"""Helpers shared by the Blender-side tests (bpy wheel under pytest)."""
import os
import subprocess
import sys

import tempfile

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _package_path():
    """A directory from which `import interleaved_radiosity` finds this repo.

    `make venv` links the repo into site-packages; without that link (plain
    pytest in another venv), link it from a temporary directory instead."""
    try:
        import importlib.util
        spec = importlib.util.find_spec("interleaved_radiosity")
        if spec is not None and os.path.realpath(os.path.dirname(spec.origin)) == os.path.realpath(REPO):
            return None
    except (ImportError, ValueError):
        pass
    d = tempfile.mkdtemp(prefix="ir-pkg-")
    os.symlink(REPO, os.path.join(d, "interleaved_radiosity"))
    sys.path.insert(0, d)
    return d


PACKAGE_DIR = _package_path()


def attribute(obj, name="Radiosity"):
    """(n_loops,4) float32 colours of a corner colour attribute."""
    attr = obj.data.color_attributes[name]
    buf = np.empty(len(attr.data) * 4, np.float32)
    attr.data.foreach_get("color", buf)
    return buf.reshape(-1, 4)


def corner_weights(mesh):
    """Area/3 of every loop triangle at each of its corners, summed per loop."""
    mesh.calc_loop_triangles()
    nt = len(mesh.loop_triangles)
    loops = np.empty(nt * 3, np.int32)
    mesh.loop_triangles.foreach_get("loops", loops)
    area = np.empty(nt, np.float32)
    mesh.loop_triangles.foreach_get("area", area)
    w = np.zeros(len(mesh.loops))
    np.add.at(w, loops, np.repeat(area / 3.0, 3))
    return w


def area_mean(obj, name):
    w = corner_weights(obj.data)
    c = attribute(obj, name)[:, :3]
    return (c * w[:, None]).sum(0) / w.sum()


def run_cli(*args, timeout=300):
    """`python -m interleaved_radiosity ARGS` in a subprocess, from the repo root."""
    env = dict(os.environ)
    if PACKAGE_DIR:
        env["PYTHONPATH"] = PACKAGE_DIR + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run([sys.executable, "-m", "interleaved_radiosity", *map(str, args)],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout)

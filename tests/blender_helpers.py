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


from interleaved_radiosity.operators.oracle import attribute_colours as attribute  # noqa: E402
from interleaved_radiosity.operators.oracle import corner_weights  # noqa: E402,F401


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

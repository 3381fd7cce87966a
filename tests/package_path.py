"""Where `import interleaved_radiosity` finds this checkout (the one import name).

`make venv` links the repo into site-packages; without that link (plain
pytest in another venv) the repo is linked from a temporary directory.
Imported first by conftest.py, before any test module.
"""
import os
import sys
import tempfile

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _package_path():
    """None when the package already resolves to this repo, else the temporary
    directory now on sys.path (subprocesses need it on PYTHONPATH)."""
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

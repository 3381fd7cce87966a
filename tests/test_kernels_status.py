"""solver.transport.kernels says whether the compiled kernels are in use and, when
not, why (AVAILABLE, REASON, status()); each case in a fresh interpreter."""
import os
import subprocess
import sys

import pytest

import package_path

SHOW = ("from interleaved_radiosity.solver.transport import kernels as k\n"
        "print(k.AVAILABLE); print(k.REASON); print(k.status())")


def _jit(code=SHOW, pythonpath=None, **env):
    e = {k: v for k, v in os.environ.items() if k != "RADIOSITY_NO_JIT"}
    e.update(env)
    e["PYTHONPATH"] = os.pathsep.join(p for p in (pythonpath, package_path.PACKAGE_DIR) if p)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=e, timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout.splitlines()


def test_in_use():
    pytest.importorskip("numba")
    available, reason, status = _jit()
    assert (available, reason) == ("True", "")
    assert status.startswith("compiled kernels (numba ")


def test_disabled_by_environment():
    assert _jit(RADIOSITY_NO_JIT="1") == [
        "False", "disabled by RADIOSITY_NO_JIT", "numpy, no compiled kernels: disabled by RADIOSITY_NO_JIT"]


def test_numba_not_installed():
    available, reason, status = _jit("import sys; sys.modules['numba'] = None\n" + SHOW)
    assert (available, reason) == ("False", "numba not installed")
    assert status == "numpy, no compiled kernels: numba not installed"


def test_numba_refuses_this_numpy(tmp_path):
    """A bundled numba built for another numpy raises its own ImportError: shown as is."""
    (tmp_path / "numba").mkdir()
    (tmp_path / "numba" / "__init__.py").write_text(
        'raise ImportError("Numba needs NumPy 2.3 or less. Got NumPy 2.5.")\n')
    available, reason, status = _jit(pythonpath=str(tmp_path))
    assert (available, reason) == ("False", "Numba needs NumPy 2.3 or less. Got NumPy 2.5.")
    assert status == "numpy, no compiled kernels: Numba needs NumPy 2.3 or less. Got NumPy 2.5."

"""Shared fixtures and markers.

Markers (pyproject.toml): ``slow`` (Cycles oracles, whole-pipeline imports:
seconds each), ``packaging`` (builds and installs the extension zips).
``make test`` runs everything, as CI does; ``make test-fast`` skips both.

The package is imported under one name, ``interleaved_radiosity``: `make venv`
links the checkout into the venv's site-packages; without that link
blender_helpers links it from a temporary directory.
"""
import pytest

import package_path  # noqa: F401  (makes `interleaved_radiosity` importable first)
from interleaved_radiosity.solver.scenes import cornell_box, to_arrays

UI_CELL = 0.25           # the UI tests' Cornell box


@pytest.fixture(scope="module")
def cornell_arrays():
    """A coarse Cornell box (~100 elements) as solver arrays: fast solver tests."""
    return to_arrays(cornell_box(cell_size=0.14))


def _bpy():
    return pytest.importorskip("bpy")


@pytest.fixture
def registered():
    """The add-on registered for one test; the in-memory bake state is cleared after it."""
    _bpy()
    import interleaved_radiosity
    from interleaved_radiosity.operators.bake import state
    interleaved_radiosity.register()
    yield
    state.SESSIONS.clear()
    state.ACTIVE.clear()
    interleaved_radiosity.unregister()


@pytest.fixture
def ui_scene():
    """A fresh file with the built-in Cornell box and the add-on registered: what a
    user has after installing it and building the demo scene."""
    bpy = _bpy()
    import interleaved_radiosity
    from interleaved_radiosity.operators.bake import state
    from interleaved_radiosity.operators.bridge import build
    bpy.ops.wm.read_homefile(use_empty=True)
    state.SESSIONS.clear()
    interleaved_radiosity.register()
    build.new_cornell_scene(UI_CELL)
    yield bpy.context.scene
    state.SESSIONS.clear()
    state.ACTIVE.clear()
    interleaved_radiosity.unregister()
    bpy.ops.wm.read_homefile(use_empty=True)

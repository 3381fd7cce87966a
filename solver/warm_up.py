"""Load (or, once per install, compile) the numba kernels before the first bake.

The add-on calls `warm_up()` on a thread at registration in UI sessions, so
the first bake does not wait for the kernels.
"""
from __future__ import annotations

from .geometry.elements import build_elements
from .geometry.visibility import Visibility
from .scenes import cornell_box, to_arrays
from .transport import kernels
from .options import SolveOptions
from .solve import Solver
from .transport.formfactor import FormFactors


def warm_up():
    """Compile or load every kernel on a tiny problem (272 elements: every tier)."""
    if not kernels.AVAILABLE:
        return
    arr = to_arrays(cornell_box(cell_size=0.1)).validated()
    el = build_elements(arr)
    vis = Visibility(arr.vertices[arr.triangles], threads=1)
    FormFactors(el, vis, cache_memory_mb=0).exercise_kernels()
    # and the corners' final gather (transport/corners.py), whose point factors
    # take arrays of their own shapes
    s = Solver(arr, SolveOptions(method="gathering", max_steps=1, threads=1))
    s.advance()
    s.result(corners=True)

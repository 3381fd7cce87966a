"""Load (or, once per install, compile) the numba kernels before the first bake.

The add-on calls `warm_up()` on a thread at registration in UI sessions, so
the first bake does not wait for the kernels.
"""
from __future__ import annotations

import numpy as np

from .geometry.elements import build_elements
from .geometry.visibility import Visibility
from .options import SolveOptions
from .scenes import cornell_box, to_arrays
from .solve import Solver
from .transport import kernels
from .transport.corners import gather_corners
from .transport.formfactor import FormFactors


class _RowsByRow:
    """A whole matrix seen through row() only (as packed tiles are)."""
    whole = True

    def __init__(self, rows):
        self._rows = rows

    def row(self, i):
        return self._rows.row(i)

    def entries(self, a, b):
        return self._rows.entries(a, b)


def warm_up():
    """Compile or load every kernel on a tiny problem (272 elements: every tier)."""
    if not kernels.AVAILABLE:
        return
    arr = to_arrays(cornell_box(cell_size=0.1)).validated()
    el = build_elements(arr)
    vis = Visibility(arr.vertices[arr.triangles], threads=1)
    FormFactors(el, vis, cache_memory_mb=0).exercise_kernels()
    # the rays decided without Embree (geometry/clear.py): this box has too many
    # triangles for it, one triangle has few enough
    one = Visibility(np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]]), threads=1)
    o = np.array([[0.1, 0.1, 0.2], [0.1, 0.1, -0.2]], np.float32)
    one.segments_free(o, -o)
    one.segments_run(o, np.array([[0, 0, -1], [0, 0, 1]], np.float32), np.full(2, 0.3, np.float32))
    # and the corners' final gather (transport/corners.py): its dense-matrix path
    # through a bake, then its many-emitter and row-by-row paths
    s = Solver(arr, SolveOptions(method="gathering", max_steps=1, threads=1))
    s.advance()
    res = s.result(corners=True)
    pairs = s.ff.near_pairs
    if pairs:
        gather_corners(s.elements, s.visibility, _RowsByRow(s.rows), s.lights, s.state.B, res.incident,
                       s.irradiance, pairs, s.ff.open_frac, point_emitters=0)
    # and the hierarchy's kernels (hierarchy/link_kernels.py, the links' transfer,
    # the corners' far sources)
    h = Solver(arr, SolveOptions(storage="hierarchy", method="gathering", max_steps=1, threads=1))
    h.advance()
    h.result(corners=True)

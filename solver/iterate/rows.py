"""The one protocol every iterative method reads the form factors through.

A storage serves rows of the symmetric throughput G_ij = A_i F_ij as float64
vectors. Storages that hold the whole matrix in memory (transport/dense.py,
transport/packed.py) say so with `whole = True` and add a product with the
matrix and block Gauss-Seidel sweeps, which are much faster than a row a step.
Rows computed on demand (transport/formfactor.py) offer `row` only.
"""
from __future__ import annotations

import numpy as np


class Rows:
    whole = False          # True: times() and sweeps() work
    entry_access = True    # entries() and row() cost O(1) and O(n): the corners' final gather may use them
    n: int = 0

    def row(self, i: int) -> np.ndarray:
        """G_i. as a float64 (n,) vector."""
        raise NotImplementedError

    def times(self, X: np.ndarray) -> np.ndarray:
        """G @ X in float64 (whole storages only)."""
        raise NotImplementedError(f"{type(self).__name__} does not hold the whole matrix")

    def entries(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """G_ab for index arrays a, b (whole storages only), float64."""
        raise NotImplementedError(f"{type(self).__name__} does not hold the whole matrix")

    def sweeps(self, st):
        """Endless generator of block Gauss-Seidel steps on `st` (methods.State), each
        yielding ("gather", rows); U holds each row's change at its last update."""
        raise NotImplementedError(f"{type(self).__name__} does not hold the whole matrix")

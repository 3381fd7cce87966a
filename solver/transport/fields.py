"""The element fields the pair kernels read, as rows of one float32 array.

`formfactor.FormFactors` packs them once per bake; the compiled kernels
(kernels.py) and the numpy path read them by these names, so the layout is
written down here only. Coordinates are centred on the scene so that float32
keeps its precision wherever the scene sits.
"""
from __future__ import annotations

import numpy as np

CX, CY, CZ = 0, 1, 2            # centroid, relative to the scene's centre
NX, NY, NZ = 3, 4, 5            # unit normal
S1X, S1Y, S1Z = 6, 7, 8         # first sigma vector (analytic.sigma_vectors)
S2X, S2Y, S2Z = 9, 10, 11       # second sigma vector
Q = 12                          # sum of the squared sigma components
AREA = 13                       # area times the open fraction (FormFactors._cover)
DIAM = 14                       # element diameter
COUNT = 15


def pack(centroid, normal, sigma, open_area, diameter) -> np.ndarray:
    """(COUNT, n) C-contiguous float32 in the order above."""
    rows = [*centroid.T, *normal.T, *sigma[:, 0].T, *sigma[:, 1].T,
            (sigma ** 2).sum((1, 2)), open_area, diameter]
    assert len(rows) == COUNT
    return np.ascontiguousarray(np.array(rows, np.float32))

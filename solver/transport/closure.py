"""Closed rooms: make the rows of a dense form-factor matrix sum to exactly 1.

In a closed enclosure every row of F sums to 1. Quadrature leaves an error of
order 1e-5..1e-4 per row, harmless at rho = 0.5 but amplified by 1/(1 - rho):
at rho = 0.999 a row sum of 1 - 5e-5 shifts the furnace answer by 5%. When
every row is already within CLOSED_TOL of 1, the room is closed up to that
quadrature error, and a symmetric scaling G'_ij = d_i d_j G_ij (which keeps
reciprocity) makes every row sum 1 to rounding. Open scenes, or scenes where
shadow-only occluders absorb light, are left untouched.
"""
from __future__ import annotations

import numpy as np

CLOSED_TOL = 1e-3


def row_sums(G, area):
    """sum_j F_ij per row, accumulated in float64 (G may be float32)."""
    return G.sum(1, dtype=np.float64) / area


def is_closed(sums, tol=CLOSED_TOL) -> bool:
    """`sums` from row_sums: the caller also needs them to cap open scenes' rows."""
    return bool(np.all(np.abs(sums - 1.0) < tol))


def normalise_closed(G, area, iterations=50, block=1024):
    """Symmetric (Sinkhorn-style) scaling so that sum_j G_ij = A_i, in place.

    G (float32 or float64) is scaled in place, with the products accumulated
    in float64 a block of rows at a time: no float64 copy of a float32
    matrix (6.4 GB at 28,000 elements). Returns G.
    """
    n = len(area)
    d = np.ones(n)
    for _ in range(iterations):
        s = np.empty(n)
        for lo in range(0, n, block):
            s[lo:lo + block] = G[lo:lo + block].astype(np.float64) @ d
        d = np.sqrt(d * area / s)
        if np.max(np.abs(d * s / area - 1)) < 1e-13:
            break
    G *= d[:, None].astype(G.dtype)
    G *= d[None, :].astype(G.dtype)
    return G

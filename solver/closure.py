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


def normalise_closed(G, area, iterations=50):
    """Symmetric (Sinkhorn-style) scaling so that sum_j G_ij = A_i; returns a new G."""
    G = np.asarray(G, np.float64)
    d = np.ones(len(area))
    for _ in range(iterations):
        s = G @ d
        d = np.sqrt(d * area / s)
        if np.max(np.abs(d * s / area - 1)) < 1e-13:
            break
    return G * d[:, None] * d[None, :]

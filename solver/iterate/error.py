"""p-error (the paper's perceived error) and estimates without a reference.

p_i = (B_i - B*_i) / max(B*_i, floor), per channel: negative = under-lit.
The floor keeps unlit elements finite: PERROR_FLOOR_REL times the
area-weighted mean of B* in that channel (elements darker than 0.1% of the
scene's mean are compared on that absolute scale instead).
"""
from __future__ import annotations

import numpy as np

PERROR_FLOOR_REL = 1e-3
CHANNELS = ("r", "g", "b")


def floors(reference, area):
    mean = (reference * area[:, None]).sum(0) / area.sum()
    return np.maximum(PERROR_FLOOR_REL * mean, np.finfo(float).tiny)


def perror(B, reference, area):
    """(n,3) signed relative error."""
    return (B - reference) / np.maximum(reference, floors(reference, area)[None, :])


def _weighted_percentile(x, w, q):
    order = np.argsort(x)
    cw = np.cumsum(w[order])
    k = np.searchsorted(cw, q * cw[-1])
    return float(x[order][min(k, len(x) - 1)])


def perror_stats(B, reference, area) -> dict:
    """Area-weighted mean |p|, RMS, 95th percentile and max, per channel and all."""
    p = np.abs(perror(B, reference, area))
    w = area / area.sum()
    out = {}
    for c, name in enumerate(CHANNELS):
        out[name] = {
            "mean": float(w @ p[:, c]),
            "rms": float(np.sqrt(w @ p[:, c] ** 2)),
            "p95": _weighted_percentile(p[:, c], w, 0.95),
            "max": float(p[:, c].max()),
        }
    pm = p.mean(1)
    out["all"] = {
        "mean": float(w @ pm),
        "rms": float(np.sqrt(w @ (p ** 2).mean(1))),
        "p95": _weighted_percentile(p.reshape(-1), np.repeat(w, 3) / 3, 0.95),
        "max": float(p.max()),
    }
    return out


def estimated_perror(B, U, area, rho):
    """The paper's estimate p_k = D_k / (B_k / rho_k + D_k), without a reference.

    D_k, the light still to arrive at k, is approximated by the area-weighted
    mean unshot exitance times the multiple-bounce factor 1/(1 - mean rho):
    a uniform-coverage assumption (the paper's). Returns (n,3), >= 0.
    """
    total = area.sum()
    mean_rho = (rho * area[:, None]).sum(0) / total
    D = np.abs(U * area[:, None]).sum(0) / total / np.maximum(1 - mean_rho, 1e-12)
    D = np.broadcast_to(D, B.shape)
    safe_rho = np.where(rho > 0, rho, 1.0)
    est = D / (B / safe_rho + D + 1e-300)
    return np.where(rho > 0, est, 0.0)

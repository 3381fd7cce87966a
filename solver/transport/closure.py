"""Closed rooms: make the rows of a dense form-factor matrix sum to exactly 1.

In a closed enclosure every row of F sums to 1. Quadrature leaves an error of
order 1e-5..1e-4 per row, harmless at rho = 0.5 but amplified by 1/(1 - rho):
at rho = 0.999 a row sum of 1 - 5e-5 shifts the furnace answer by 5%. When
every row is already within CLOSED_TOL of 1, the room is closed up to that
quadrature error, and a symmetric scaling G'_ij = d_i d_j G_ij (which keeps
reciprocity) makes every row sum 1 to rounding. Open scenes, or scenes where
shadow-only occluders absorb light, are left untouched.

Closure is decided from the elements that take part: an element whose row
sums to at most SEES_NOTHING sees (almost) nothing, e.g. the back element of
a wall of a room built from separate planes (two-sided, as open meshes are),
which faces the void. Such rows neither break the closure nor get scaled
(d_i = 1), so a room of six separate planes is closed like one closed mesh.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

CLOSED_TOL = 1e-3
# Row sums at most this: the element sees (almost) nothing and takes no part
# in the closure (nor gathers, nor counts in the convergence measure).
SEES_NOTHING = 1e-3
# A row within this of 1 sums to 1 up to the float32 rounding of G (a few 1e-8
# per row, and that much apart between two scales of one scene): close_enclosed's
# Sinkhorn stops there, and the count of rows over 1 leaves such rows out.
ROUNDING = 1e-6


def row_sums(G, area):
    """sum_j F_ij per row, accumulated in float64 (G may be float32)."""
    return G.sum(1, dtype=np.float64) / area


def takes_part(sums, floor=SEES_NOTHING) -> np.ndarray:
    """(n,) bool: the elements that see something (row sum of F above `floor`)."""
    return np.asarray(sums) > floor


def is_closed(sums, tol=CLOSED_TOL) -> bool:
    """`sums` from row_sums: the caller also needs them to cap open scenes' rows.
    Closed when every element that takes part sees the whole room (and some do)."""
    part = takes_part(sums)
    return bool(part.any() and np.all(np.abs(sums[part] - 1.0) < tol))


def sinkhorn(product, area, active=None, iterations=50, tol=1e-13, exponent=0.5, first=None):
    """The scale d (n,) with sum_j d_i G_ij d_j = A_i on the active rows; d = 1
    elsewhere. `product(d)` returns G @ d in float64; `first`, when given, is
    G @ 1 (the row sums' product, so the first pass costs none). Each pass
    multiplies d_i by (A_i / s_i)^exponent, s_i the scaled row's sum: 1/2 is
    exact when a row's neighbours need the same scale as the row, 1 when they
    need none; 2/3 lies between and halves the residual faster on a mix of
    both (the hierarchy's rows, close_enclosed)."""
    area = np.asarray(area, float)
    n = len(area)
    act = np.ones(n, bool) if active is None else np.asarray(active, bool)
    d = np.ones(n)
    for i in range(iterations):
        s = first if i == 0 and first is not None else product(d)
        if exponent == 0.5:
            d[act] = np.sqrt(d[act] * area[act] / s[act])
        else:
            d[act] *= (area[act] / (d[act] * s[act])) ** exponent
        if np.max(np.abs(d[act] * s[act] / area[act] - 1)) < tol:
            break
    return d


def normalise_closed(G, area, iterations=50, block=1024, active=None):
    """Symmetric (Sinkhorn-style) scaling so that sum_j G_ij = A_i on the rows
    that take part (`active`, default all), in place; the others keep d_i = 1.

    G (float32 or float64) is scaled in place, with the products accumulated
    in float64 a block of rows at a time: no float64 copy of a float32
    matrix (6.4 GB at 28,000 elements). Returns G.
    """
    n = len(area)

    def product(d):
        s = np.empty(n)
        for lo in range(0, n, block):
            s[lo:lo + block] = G[lo:lo + block].astype(np.float64) @ d
        return s
    d = sinkhorn(product, area, active, iterations)
    G *= d[:, None].astype(G.dtype)
    G *= d[None, :].astype(G.dtype)
    return G


# close_enclosed's Sinkhorn passes: each is one product through the links (the
# first is the row sums' own). Fewer passes, or the exponent 2/3, cost the 200k
# floor objects within 3% of Cycles (192 of 307 with three passes at 2/3,
# against 195 with these; benchmarks/README.md, session 9)
ENCLOSED_ITERATIONS = 6
ENCLOSED_EXPONENT = 0.5
# ... and only rows this close to 1. In session 8 the near field's rows were
# 4-11% short on books and shelves, a loss that belongs to their close, dim
# neighbours: a row scale handed it to every source alike, lamps included
# (shelves +10% too bright at 10k), so the band was 3%. That loss is gone (the
# 10k floor's books and shelves within 0.5% of Monte Carlo on average), but their
# rows still lie +-6% (p10 / p90) either side of it, and a 3% band held the
# short ones and capped the long ones: a one-signed cut of 1.4-2% on books
# (benchmarks/README.md, session 11)
ENCLOSED_BAND = 0.10


def enclosed_candidates(sums, active, band=ENCLOSED_BAND):
    """(n,) bool: the rows close_enclosed may scale to 1, whether enclosed or not
    (the probes need ask about these only)."""
    return np.asarray(active, bool) & (np.abs(np.asarray(sums) - 1.0) < band)


def close_enclosed(product, area, sums, enclosed, active, iterations=ENCLOSED_ITERATIONS, band=ENCLOSED_BAND,
                   exponent=ENCLOSED_EXPONENT, first=None):
    """(d, closed): the symmetric scale d (n,) for a scene that is not closed as a whole but
    has elements whose every direction ends on geometry (geometry/enclosed.py):
    their rows, where within `band` of 1, are scaled to sum to 1 (the exact row
    sum there), the other active rows to min(s, 1), their own sum or the cap.
    Capping alone cut only the rows the links' error had put over 1 (and their
    neighbours with them), a one-signed loss where that error is two-signed.
    `product(d)` is G @ d, `sums` the row sums of F, `enclosed` and `active`
    (n,) bool. A few Sinkhorn passes: the rows may end a little either side of
    their targets, so the caller caps what is still over 1. `first`: G 1, the
    first pass's product, when the caller has it. `closed` (n,) bool: the rows
    scaled to 1."""
    area = np.asarray(area, float)
    close = enclosed & enclosed_candidates(sums, active, band)
    target = area * np.where(close, 1.0, np.minimum(sums, 1.0))
    return sinkhorn(product, target, active, iterations=iterations, tol=ROUNDING, exponent=exponent,
                    first=first), close


@dataclass
class Treated:
    """What close_or_cap did to a storage's rows."""
    active: np.ndarray      # (n,) bool: the elements that take part (see something)
    closed: bool            # every active row within the closure tolerance of 1
    normalised: bool        # ... and made to sum to 1 (closure_correction)
    enclosed: int           # rows scaled to 1 as enclosed (close_enclosed)
    enclosed_seconds: float | None   # the enclosed step's seconds (None: not run)
    capped: int             # rows whose own sum was over 1 (by more than ROUNDING): scaled to 1
    sums: np.ndarray        # the row sums of F before the cap
    raw: np.ndarray         # ... and before the closure: the quadrature's own


def close_or_cap(rows, area, closure_correction, closed_tol, find_enclosed=None):
    """Closed rooms: rows of F made to sum to exactly 1 (normalise_closed).
    Otherwise, given `find_enclosed(active)` ((n,) bool: the elements that see
    geometry in every direction; both storages pass it), those rows scaled to 1 and
    the others to at most their sum (close_enclosed); then rows over 1 scaled
    down, G_ij c_i c_j with c = min(1, 1/s), so every row sums to <= 1 (the
    iteration can diverge otherwise). Both keep G symmetric. `rows` is a
    storage with row_sums, normalise_closed, scale_symmetric and times.
    `find_enclosed(among)` is asked about the rows close_enclosed may scale only."""
    area = np.asarray(area, float)
    g1 = None
    if find_enclosed is not None:
        # G 1 kept: the first Sinkhorn pass's own product (and the row sums, G 1 / A)
        g1 = rows.times(np.ones(len(area)))
        sums = g1 / area
    else:
        sums = rows.row_sums(area)
    # Elements that see nothing (back faces facing the void) take no part:
    # they neither break the closure nor gather nor count as unshot.
    active = takes_part(sums)
    closed = is_closed(sums, tol=closed_tol)
    if closure_correction and closed:
        rows.normalise_closed(area, active=active)
        return Treated(active, True, True, 0, None, 0, sums, sums)
    raw = sums
    n_enclosed, seconds = 0, None
    if closure_correction and find_enclosed is not None:
        t = time.perf_counter()
        enc = find_enclosed(enclosed_candidates(sums, active))
        if enc.any():
            d, done = close_enclosed(rows.times, area, sums, enc, active, first=g1)
            n_enclosed = int(done.sum())
            rows.scale_symmetric(d)
            sums = rows.row_sums(area)
        seconds = time.perf_counter() - t
    over = sums > 1.0
    if over.any():
        rows.scale_symmetric(np.where(over, 1.0 / np.maximum(sums, 1.0), 1.0))
    # Counted from the rows' own sums: every row over 1 ends at 1 (the closure's target
    # for it, or the cap). After the closure, what is over 1 is its Sinkhorn's residual
    # (from 1e-8 up to 0.8% after six passes on the random rooms), and a count of that flipped with the scene's
    # scale (359 against 360 rows, with no difference in the bake beyond 2e-7)
    return Treated(active, closed, False, n_enclosed, seconds, int((raw > 1.0 + ROUNDING).sum()), sums, raw)

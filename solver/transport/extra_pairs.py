"""The corners' pairs beyond their element's near field (corners.py).

A corner gathers its element's near field point by point (contour factor and
rays) and takes the rest from its element's far term, a mean over the
element. Two kinds of source are wrong in that mean for some corners, and
these corners gather them point by point as well:

- the cells of a lamp's gap (the ceiling just above a lamp hung under it):
  their light leaves through the slit at grazing angles and lands below the
  lamp's plane; the corners above that plane do not see it (`gap_corners`,
  `with_gap_pairs`);
- the sources around an element that is large against them (a one-quad wall
  next to a box): its top and bottom corners see them differently, its far
  term is one mean (`wide_sources`, `with_wide_pairs`).
"""
from __future__ import annotations

import numpy as np

from ..geometry.emitter_split import lit_gap

GAP_SHARE = 0.01        # corners of elements that get more of their far light than this from a lamp's gap gather it
WIDE_SIZE = 3.0         # sources within this many of a corner's element's diameters are gathered at the corner
WIDE_PAIRS = 1 << 16    # ... adding at most this many (corner, source) pairs, largest elements first (with_wide_pairs)
WIDE_SCAN = 1 << 24     # ... looking through at most this many (element, source) distances (the user box: 1.4 M)
WIDE_BLOCK = 1 << 20    # ... this many at a time (24 MB of temporaries)


def gap_corners(el, rows, B, H, direct):
    """(cells, wants) or None: the elements with a lamp close in front of them
    (geometry.emitter_split.lit_gap: the ceiling over a lamp hung just under
    it), and the elements that get more than GAP_SHARE of their far light
    from them.

    The gap's light leaves through the slit at grazing angles and lands on the
    walls below the lamp's plane; an element that straddles the plane holds it
    in its far term, and its corners above the plane (between it and the
    ceiling) got it too (issue 11's user box: the walls' top edges too bright;
    figures in benchmarks/README.md, session 6). Those corners (with_gap_pairs) gather
    the gap's cells point by point instead: contour factor and rays. Storages
    without cheap entries (the hierarchy) keep the far term as it is."""
    if not getattr(rows, "entry_access", True):
        return None          # asked first: lit_gap is not free on a finely split lamp
    cells, height = lit_gap(el, heights=True)
    cells = np.flatnonzero(cells)
    if not len(cells):
        return None
    gl = np.zeros((el.n, B.shape[1]))
    for lo in range(0, el.n, 4096):
        ee = np.arange(lo, min(el.n, lo + 4096))
        g = rows.entries(np.repeat(ee, len(cells)), np.tile(cells, len(ee))).reshape(len(ee), -1)
        gl[ee] = (g / el.area[ee][:, None]) @ B[cells]
    far = np.maximum(H - direct, 0.0).mean(1)
    wants = (gl.mean(1) > GAP_SHARE * far) & (el.emission.max(1) <= 0)
    wants[cells] = False
    return cells, height[cells], wants


def with_gap_pairs(el, p, e, pi, pj, cells, height, wants):
    """The pairs plus (corner, gap cell) for the corners of `wants` elements
    that lie between a gap cell's plane and its lamp's (in front of the cell,
    nearer than the lamp)."""
    w = np.flatnonzero(wants[e])
    if not len(w):
        return pi, pj
    hp = np.einsum("pgc,gc->pg", p[w][:, None, :] - el.centroid[cells][None], el.normal[cells])
    w = w[((hp > -1e-6 * el.diagonal) & (hp < height[None])).any(1)]
    gi, gj = np.repeat(w, len(cells)), np.tile(cells, len(w))
    mine = np.zeros(len(p), bool)
    mine[w] = True
    have = mine[pi]                      # only these corners' pairs can repeat one (isin over all: 30 ms)
    new = ~np.isin(gi * el.n + gj, pi[have] * el.n + pj[have]) & (e[gi] != gj)
    return np.concatenate([pi, gi[new]]), np.concatenate([pj, gj[new]])


def wide_sources(el, e, size=None, budget=None):
    """(elements, sources) or None: the elements of corners e (all of them)
    that are large against the sources around them, and every non-emitting
    source within `size` (WIDE_SIZE) of the element's diameter (centroid to
    centroid) outside its near field; the corners gather those point by point
    (with_wide_pairs). The near field of the form factors stops at 1.5
    (diam_e + diam_j), so small sources a few metres from a one-quad wall were
    in its far term, which is the element's mean: the same at its top and
    bottom corners (the room as imported: its boxes' faces -3.4% / +5.4%
    against the subdivided room's truth). Largest elements first, while the
    added (corner, source) pairs stay within `budget` (WIDE_PAIRS: a bounded
    cost; on a mesh of small cells the element's far term is the corner's and
    the pairs buy little: against the 8,192-sample truth the user box went
    from 2.554% per corner to 2.536% with 32k more pairs, 2.517% with 190k,
    +68%; benchmarks/README.md, session 7)."""
    size = WIDE_SIZE if size is None else size
    budget = WIDE_PAIRS if budget is None else budget
    if not size or not len(e):
        return None
    ue = np.unique(e)
    # only elements that can have a source inside size * diam and outside the near
    # field's 1.5 (diam_e + diam_j) (a mesh of equal cells has none: its near field
    # reaches 3 diameters already)
    cand = ue[size * el.diameter[ue] > 1.5 * (el.diameter[ue] + 1.25 * el.diameter.min())]
    if not len(cand):
        return None
    # the largest first, and at most WIDE_SCAN distances in all, WIDE_BLOCK at a
    # time (a big scene's hierarchy gather would scan millions of elements a row)
    cand = cand[np.argsort(-el.diameter[cand], kind="stable")][:max(1, WIDE_SCAN // el.n)]
    step = max(1, WIDE_BLOCK // el.n)
    per = np.bincount(e, minlength=el.n)                 # corners per element
    emit = el.emission.max(1) > 0
    room = budget
    add_e, add_j = [], []
    for lo in range(0, len(cand), step):
        c = cand[lo:lo + step]
        d = np.linalg.norm(el.centroid[c][:, None] - el.centroid[None], axis=2)
        ratio = d / (el.diameter[c][:, None] + el.diameter[None])
        a, j = np.nonzero((d < size * el.diameter[c][:, None]) & (ratio >= 1.5) & ~emit[None])
        a = c[a]
        cost = np.cumsum(per[a])
        k = np.searchsorted(cost, room, "right")
        add_e.append(a[:k]), add_j.append(j[:k])
        room -= int(cost[k - 1]) if k else 0
        if k < len(a):
            break
    ae, aj = np.concatenate(add_e), np.concatenate(add_j)
    if not len(ae):
        return None
    order = np.argsort(ae, kind="stable")
    return ae[order], aj[order]


def with_wide_pairs(el, e, pi, pj, ae, aj):
    """The pairs plus (corner, j) for every source j of its element in the
    sorted (ae, aj) of wide_sources that is not a pair yet."""
    s0 = np.searchsorted(ae, np.arange(el.n), "left")
    n_e = np.searchsorted(ae, np.arange(el.n), "right")[e] - s0[e]
    if not n_e.any():
        return pi, pj
    gi = np.repeat(np.arange(len(e)), n_e)
    off = np.arange(len(gi)) - np.repeat(np.cumsum(n_e) - n_e, n_e)
    gj = aj[np.repeat(s0[e], n_e) + off]
    mine = np.zeros(len(e), bool)
    mine[gi] = True
    have = mine[pi]
    new = ~np.isin(gi.astype(np.int64) * el.n + gj, pi[have].astype(np.int64) * el.n + pj[have])
    return np.concatenate([pi, gi[new]]), np.concatenate([pj, gj[new]])

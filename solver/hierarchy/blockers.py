"""Shafts proved closed without rays: flat, gap-free walls between the ends.

The refinement (links.py) drops a pair only when every one of its rays is
blocked, and it casts up to 4 + 64 of them to believe that (the rounds of
`confirm_blocked`). Most such pairs are closed by one wall: a lamp and the
room behind it. This module proves that case exactly, so that those rays
need not be cast:

- a blocker piece is a tree node whose members lie in one axis-aligned
  plane, face one way and tile its bounding rectangle: their areas sum to
  the rectangle's (relative AREA_TOL) and no element occurs twice (a
  duplicate could hide a hole of the same area). Every member is a surface
  of the occlusion mesh (elements are cut from the scene's triangles, which
  the mesh traces, merged or not), so a segment that crosses the piece's
  interior is blocked. The tree cuts a wall into Morton pieces, so the
  pieces of one plane are put together as a coverage grid (the cells
  between their edges, and a summed-area table over them): a rectangle is
  covered when every cell it overlaps is, whatever the wall's outline (a
  wall with a door is covered beside and above the door);
- a pair (p, q) is closed when, along the plane's axis, p's box lies on
  one side of it and q's on the other, and every segment from p's box to
  q's box crosses the plane in covered cells. Where a segment from x to y
  crosses the plane c, t = (c - x_a) / (y_a - x_a) decreases in both x_a and
  y_a, so t spans [t(hi, hi), t(lo, lo)], and each other coordinate
  (1 - t) x_u + t y_u is linear in t for fixed end points: its range is
  spanned at the two ends of t. That bounding rectangle of the crossings,
  grown by the margin, is what must be covered.

The boxes are where the rays can start and end: the bounds of the
members' ray end points (link_rays.ray_ends: each element's ray origin and its
sigma points, eps off the surface), grown by SLACK (relative to the scene's
diagonal; float32 rounding of the points and of Embree's segment is 1e-7 of
it), and the crossings are grown by the same. Without the points, the
nodes' bounding boxes grown by MARGIN stand in for them (the end points sit
eps off the members' surfaces, RAY_EPS_REL, ten times smaller). The points
matter where a shaft runs along a surface: floor to floor through a wall
whose bottom edge is the floor, a lamp under a ceiling to the next room's
ceiling. Their rays cross the wall eps above its edge; a box grown by MARGIN
crosses below the edge, outside the wall, and was never proved.
So a shaft proved closed is one whose rays would all be blocked: the
refinement makes the same links, only with fewer rays
(tests/test_solver_hierarchy_blockers.py checks both, rays traced anyway).
"""
from __future__ import annotations

import numpy as np

from ..transport.kernels import AVAILABLE, cache_by_module

AREA_TOL = 1e-9           # members' area sum against the rectangle's (relative)
AXIS_TOL = 1e-12          # 1 - |n_a|: a normal along an axis
MARGIN = 2e-4             # box growth and crossing growth, relative to the scene's diagonal (member boxes)
SLACK = 1e-6              # the same for boxes of the rays' end points (ten times float32's rounding there)
SNAP = 1e-9               # edges this close (relative to the diagonal) are one grid line
MAX_CELLS = 1 << 22       # a plane with a finer grid is left out (memory; none in the floor scenes)


class Blockers:
    """The coverage grids of the planes, sorted by (axis, plane): planes
    `start[a]:start[a+1]` are axis a's, plane k has grid lines
    `xs[xo[k]:xo[k+1]]`, `ys[yo[k]:yo[k+1]]` and the summed-area table
    `sat[so[k]:so[k+1]]` ((nx, ny) row-major, zeros on the first row and
    column)."""

    def __init__(self, tree, el, points=None):
        """`points` (n,k,3), world, in the tree's order: every point a ray of each
        member may start or end at (module docstring); None: the members' own boxes
        with MARGIN."""
        if points is None:
            self.margin = MARGIN * el.diagonal
            self.lo = tree.centre - tree.half - self.margin        # the nodes' boxes, grown
            self.hi = tree.centre + tree.half + self.margin
        else:
            self.margin = SLACK * el.diagonal
            lo, hi = point_boxes(tree, points)
            self.lo, self.hi = lo - self.margin, hi + self.margin
        axis, plane, rect = _pieces(tree, el)
        self.axis, self.plane, self.xs, self.ys, self.sat, self.xo, self.yo, self.so = \
            _grids(axis, plane, rect, SNAP * el.diagonal)
        self.start = np.searchsorted(self.axis, np.arange(4)).astype(np.int64)
        # each grid's outline (x0, x1, y0, y1): most planes are rejected on it alone
        self.box = np.stack([self.xs[self.xo[:-1]], self.xs[self.xo[1:] - 1],
                             self.ys[self.yo[:-1]], self.ys[self.yo[1:] - 1]], 1) if len(self.plane) \
            else np.zeros((0, 4))

    def __len__(self):
        return len(self.plane)

    def closed(self, p, q):
        """(m,) bool: pairs (p, q) whose every segment box to box crosses covered cells."""
        out = np.zeros(len(p), bool)
        if len(self) == 0 or len(p) == 0:
            return out
        p, q = np.asarray(p, np.int64), np.asarray(q, np.int64)
        if AVAILABLE:
            _closed_kernel(p, q, self.lo, self.hi, self.start, self.plane, self.box, self.xs, self.ys, self.sat,
                           self.xo, self.yo, self.so, self.margin, out)
            return out
        return _closed_numpy(self, p, q)


def point_boxes(tree, points):
    """(lo, hi) (N,3) per node: the bounds of its members' `points` ((n,k,3), in
    the tree's order), bottom-up."""
    lo, hi = np.empty((tree.n_nodes, 3)), np.empty((tree.n_nodes, 3))
    leaf = np.flatnonzero(tree.child[:, 0] < 0)
    e = tree.lo[leaf]
    lo[leaf], hi[leaf] = points[e].min(1), points[e].max(1)
    for ids in reversed(tree.levels):
        p = ids[tree.child[ids, 0] >= 0]
        c0, c1 = tree.child[p, 0], tree.child[p, 1]
        lo[p] = np.minimum(lo[c0], lo[c1])
        hi[p] = np.maximum(hi[c0], hi[c1])
    return lo, hi


def _pieces(tree, el):
    """(axis, plane, rect (B,4): lo, hi of the two other axes) of every blocker
    node whose parent is not one (module docstring)."""
    n_nodes = tree.n_nodes
    I = np.arange(n_nodes)
    a = np.argmax(np.abs(tree.normal), axis=1)
    along = np.abs(tree.normal[I, a]) >= 1 - AXIS_TOL
    thin = tree.half[I, a] <= SNAP * el.diagonal
    flat = (tree.cone <= 1e-6) & along & thin
    # the rectangle's area against the members' own (full, not open: a covered member still blocks)
    u, v = (a + 1) % 3, (a + 2) % 3
    rect_area = 4 * tree.half[I, u] * tree.half[I, v]
    cum = np.concatenate([[0.0], np.cumsum(el.area[tree.order])])
    area = cum[tree.hi] - cum[tree.lo]
    tiled = np.abs(area - rect_area) <= AREA_TOL * np.maximum(rect_area, 1e-300)
    # no element twice (a two-sided face's back faces the other way: another node)
    q = SNAP * el.diagonal
    key = np.concatenate([np.round(el.centroid / q), np.round(4 * el.normal)], 1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    dup = (cnt[inv.reshape(-1)] > 1)[tree.order]
    cd = np.concatenate([[0], np.cumsum(dup)])
    ok = flat & tiled & ((cd[tree.hi] - cd[tree.lo]) == 0) & (rect_area > 0)
    parent_ok = np.zeros(n_nodes, bool)
    has_parent = tree.parent >= 0
    parent_ok[has_parent] = ok[tree.parent[has_parent]]
    k = np.flatnonzero(ok & ~parent_ok)
    c, h, r = tree.centre[k], tree.half[k], np.arange(len(k))
    rect = np.stack([c[r, u[k]] - h[r, u[k]], c[r, u[k]] + h[r, u[k]],
                     c[r, v[k]] - h[r, v[k]], c[r, v[k]] + h[r, v[k]]], 1)
    return a[k].astype(np.int64), c[r, a[k]].astype(np.float64), rect


def _grids(axis, plane, rect, snap):
    """Per plane (pieces grouped by axis and plane coordinate, snapped): the
    grid lines of its pieces' edges and the summed-area table of covered cells.
    A loop over planes (hundreds), each vectorised over its pieces."""
    g = np.round(plane / snap).astype(np.int64)
    rect = np.round(rect / snap) * snap                    # one value per shared edge
    order = np.lexsort((g, axis))
    axis, g, rect = axis[order], g[order], rect[order]
    # no pieces (no face lies in an axis-aligned plane: a rotated room) is no planes,
    # not one empty one (the boundaries below would make one)
    cut = np.flatnonzero(np.concatenate([[True], (axis[1:] != axis[:-1]) | (g[1:] != g[:-1]), [True]])) \
        if len(axis) else np.zeros(1, np.int64)
    A, C, XS, YS, SAT = [], [], [], [], []
    for s0, s1 in zip(cut[:-1], cut[1:]):
        r = rect[s0:s1]
        xs, ys = np.unique(r[:, :2]), np.unique(r[:, 2:])
        if len(xs) * len(ys) > MAX_CELLS:
            continue
        i0, i1 = np.searchsorted(xs, r[:, 0]), np.searchsorted(xs, r[:, 1])
        j0, j1 = np.searchsorted(ys, r[:, 2]), np.searchsorted(ys, r[:, 3])
        diff = np.zeros((len(xs), len(ys)), np.int64)       # 2-D difference array of the pieces
        np.add.at(diff, (i0, j0), 1)
        np.add.at(diff, (i1, j0), -1)
        np.add.at(diff, (i0, j1), -1)
        np.add.at(diff, (i1, j1), 1)
        cover = (diff.cumsum(0).cumsum(1)[:-1, :-1] > 0).astype(np.int64)
        sat = np.zeros((len(xs), len(ys)), np.int64)
        sat[1:, 1:] = cover.cumsum(0).cumsum(1)
        A.append(axis[s0])
        C.append(g[s0] * snap)
        XS.append(xs)
        YS.append(ys)
        SAT.append(sat.reshape(-1))

    def offsets(parts):
        return np.concatenate([[0], np.cumsum([len(x) for x in parts])]).astype(np.int64)

    def cat(parts, dtype):
        return np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype)
    return (np.asarray(A, np.int64), np.asarray(C, np.float64), cat(XS, np.float64), cat(YS, np.float64),
            cat(SAT, np.int64), offsets(XS), offsets(YS), offsets(SAT))


def _crossing(lo, hi, A, B, ax, c, margin):
    """The bounding rectangle (x0, x1, y0, y1) of where segments from box A
    (below c on axis ax) to box B cross the plane c, grown by `margin`
    (arrays of boxes lo, hi; A, B node ids, numpy arrays)."""
    t_lo = (c - hi[A, ax]) / (hi[B, ax] - hi[A, ax])
    t_hi = (c - lo[A, ax]) / (lo[B, ax] - lo[A, ax])
    out = []
    for w in ((ax + 1) % 3, (ax + 2) % 3):
        out.append(np.minimum((1 - t_lo) * lo[A, w] + t_lo * lo[B, w], (1 - t_hi) * lo[A, w] + t_hi * lo[B, w])
                   - margin)
        out.append(np.maximum((1 - t_lo) * hi[A, w] + t_lo * hi[B, w], (1 - t_hi) * hi[A, w] + t_hi * hi[B, w])
                   + margin)
    return out


def _covered(b, k, x0, x1, y0, y1):
    """(m,) bool: rectangles all in covered cells of plane k (numpy)."""
    xs, ys = b.xs[b.xo[k]:b.xo[k + 1]], b.ys[b.yo[k]:b.yo[k + 1]]
    ny = len(ys)
    sat = b.sat[b.so[k]:b.so[k + 1]]
    i0 = np.searchsorted(xs, x0, side="right") - 1
    i1 = np.searchsorted(xs, x1, side="left")
    j0 = np.searchsorted(ys, y0, side="right") - 1
    j1 = np.searchsorted(ys, y1, side="left")
    ok = (i0 >= 0) & (j0 >= 0) & (i1 < len(xs)) & (j1 < ny) & (i1 > i0) & (j1 > j0)
    i0, i1, j0, j1 = (np.where(ok, x, 0) for x in (i0, i1, j0, j1))
    got = sat[i1 * ny + j1] - sat[i0 * ny + j1] - sat[i1 * ny + j0] + sat[i0 * ny + j0]
    return ok & (got == (i1 - i0) * (j1 - j0))


def _closed_numpy(b, p, q):
    """Blockers.closed without numba: each pair against the planes between its
    ends, as (pair, plane) rows built in bulk per axis, then per plane."""
    out = np.zeros(len(p), bool)
    for ax in range(3):
        s0, s1 = b.start[ax], b.start[ax + 1]
        if s1 == s0:
            continue
        below = b.hi[p, ax] < b.lo[q, ax]
        above = b.hi[q, ax] < b.lo[p, ax]
        sel = np.flatnonzero((below | above) & ~out)
        if not len(sel):
            continue
        A = np.where(below[sel], p[sel], q[sel])             # the end below the planes
        B = np.where(below[sel], q[sel], p[sel])
        planes = b.plane[s0:s1]
        j0 = s0 + np.searchsorted(planes, b.hi[A, ax], side="right")
        j1 = s0 + np.searchsorted(planes, b.lo[B, ax], side="left")
        cnt = np.maximum(j1 - j0, 0)
        if not cnt.sum():
            continue
        row = np.repeat(np.arange(len(sel)), cnt)
        k = np.repeat(j0 - np.concatenate([[0], np.cumsum(cnt)[:-1]]), cnt) + np.arange(cnt.sum())
        x0, x1, y0, y1 = _crossing(b.lo, b.hi, A[row], B[row], ax, b.plane[k], b.margin)
        hit = np.zeros(len(row), bool)
        by = np.argsort(k, kind="stable")
        edges = np.flatnonzero(np.concatenate([[True], k[by][1:] != k[by][:-1], [True]]))
        for e0, e1 in zip(edges[:-1], edges[1:]):           # per plane met (hundreds)
            idx = by[e0:e1]
            hit[idx] = _covered(b, k[idx[0]], x0[idx], x1[idx], y0[idx], y1[idx])
        out[sel[np.unique(row[hit])]] = True
    return out


if AVAILABLE:
    import numba
    from numba import njit

    _cache_dir_before = cache_by_module(__file__, __name__)

    @njit(nogil=True, cache=True, inline="always")
    def _first_above(a, i, j, x):
        """The first index in a[i:j] (sorted) whose value is > x (searchsorted 'right')."""
        while i < j:
            m = (i + j) >> 1
            if a[m] <= x:
                i = m + 1
            else:
                j = m
        return i

    @njit(nogil=True, cache=True, inline="always")
    def _first_not_below(a, i, j, x):
        """The first index in a[i:j] (sorted) whose value is >= x (searchsorted 'left')."""
        while i < j:
            m = (i + j) >> 1
            if a[m] < x:
                i = m + 1
            else:
                j = m
        return i

    @njit(nogil=True, cache=True)
    def _closed_kernel(P, Q, lo, hi, start, plane, box, xs, ys, sat, xo, yo, so, margin, out):
        """_closed_numpy, one pair at a time, the same float64 arithmetic."""
        for i in range(len(P)):
            p, q = P[i], Q[i]
            done = False
            for ax in range(3):
                if done:
                    break
                if hi[p, ax] < lo[q, ax]:
                    A, B = p, q
                elif hi[q, ax] < lo[p, ax]:
                    A, B = q, p
                else:
                    continue
                s0, s1 = start[ax], start[ax + 1]
                k = _first_above(plane, s0, s1, hi[A, ax])
                k1 = _first_not_below(plane, s0, s1, lo[B, ax])
                u, v = (ax + 1) % 3, (ax + 2) % 3
                # whatever the plane, the crossings span at least from the larger of
                # the two lower bounds to the smaller of the upper ones
                ux, uy = max(lo[A, u], lo[B, u]) - margin, min(hi[A, u], hi[B, u]) + margin
                vx, vy = max(lo[A, v], lo[B, v]) - margin, min(hi[A, v], hi[B, v]) + margin
                while k < k1 and not done:
                    if box[k, 0] > ux or box[k, 1] < uy or box[k, 2] > vx or box[k, 3] < vy:
                        k += 1
                        continue
                    c = plane[k]
                    t_lo = (c - hi[A, ax]) / (hi[B, ax] - hi[A, ax])
                    t_hi = (c - lo[A, ax]) / (lo[B, ax] - lo[A, ax])
                    x0 = min((1 - t_lo) * lo[A, u] + t_lo * lo[B, u], (1 - t_hi) * lo[A, u] + t_hi * lo[B, u]) - margin
                    x1 = max((1 - t_lo) * hi[A, u] + t_lo * hi[B, u], (1 - t_hi) * hi[A, u] + t_hi * hi[B, u]) + margin
                    y0 = min((1 - t_lo) * lo[A, v] + t_lo * lo[B, v], (1 - t_hi) * lo[A, v] + t_hi * lo[B, v]) - margin
                    y1 = max((1 - t_lo) * hi[A, v] + t_lo * hi[B, v], (1 - t_hi) * hi[A, v] + t_hi * hi[B, v]) + margin
                    if x0 < box[k, 0] or x1 > box[k, 1] or y0 < box[k, 2] or y1 > box[k, 3]:   # outside its grid
                        k += 1
                        continue
                    nx, ny = xo[k + 1] - xo[k], yo[k + 1] - yo[k]
                    i0 = _first_above(xs, xo[k], xo[k + 1], x0) - 1 - xo[k]
                    i1 = _first_not_below(xs, xo[k], xo[k + 1], x1) - xo[k]
                    j0 = _first_above(ys, yo[k], yo[k + 1], y0) - 1 - yo[k]
                    j1 = _first_not_below(ys, yo[k], yo[k + 1], y1) - yo[k]
                    if i0 >= 0 and j0 >= 0 and i1 < nx and j1 < ny and i1 > i0 and j1 > j0:
                        b = so[k]
                        got = sat[b + i1 * ny + j1] - sat[b + i0 * ny + j1] - sat[b + i1 * ny + j0] \
                            + sat[b + i0 * ny + j0]
                        done = got == (i1 - i0) * (j1 - j0)
                    k += 1
            out[i] = done

    numba.config.CACHE_DIR = _cache_dir_before

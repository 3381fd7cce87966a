"""The occlusion mesh: gridded planar patches merged back into their outline.

Scenes for radiosity are meshed finely (a wall of 1,000 quads, a block face
of 400), but a ray is blocked by the wall's outline, not by its grid. Embree
time grows with the triangles a ray passes near, and most rays start and end
on such grids (rays per second against the input mesh and against a handful
of triangles: benchmarks/README.md). So every coplanar, edge-connected patch
whose union is exactly its convex hull is traced as the hull's fan instead.

This is exact, not an approximation: a segment meets the union of the patch
iff it meets the hull, because the two are the same set. The one exception
is a ray through an outline's edge exactly, where Embree's answer depends on
how the edge is triangulated in either mesh (measured: the 5,188-element
Cornell box gives the same matrix bit for bit; the furnished room, whose
furniture stands on the same 0.125 m lattice as the floor elements' centres,
changes 138 of 12.7 M pairs, each a ray grazing a desk's or a leg's edge).
"Exactly the hull" is checked, not assumed, in the patch's plane:
  - the triangles' areas sum to the hull's area (relative 1e-7), and
  - with every triangle turned counter-clockwise, no directed edge occurs
    twice (two triangles on the same side of an edge overlap), and
  - every edge used by one triangle only lies on the hull's boundary
    (a hole, a notch or a T-junction has such edges inside the hull).
Together these mean the triangles tile the hull without overlap or gap.
Anything else (a ceiling with a hole cut for a lamp, curved surfaces,
L-shaped faces) is kept triangle for triangle.
"""
from __future__ import annotations

import numpy as np

from .visibility import quantise

MIN_PATCH = 16           # smaller patches: the check costs more than Embree gains (measured)
AREA_TOL = 1e-7
_QN = 1e6                # normal quantum (plane key)
_QX = 1e-7               # position and offset quantum, relative to the scene diagonal


def simplify(tri: np.ndarray) -> tuple[np.ndarray, dict]:
    """(T,3,3) triangles (no zero-area ones) -> (T',3,3), stats.

    The decisions (planes, hulls, collinear hull points, slivers) are taken on
    the triangles in a local frame (centred, over the diagonal, on the 2^-40
    grid of visibility.quantise), so the same scene at any scale or position
    gets the same occluders: in world coordinates a collinear hull point was
    kept or dropped by rounding, and a sliver of the fan came and went with the
    scale (issue 12)."""
    tri = np.asarray(tri, np.float64)
    T = len(tri)
    stats = {"triangles_in": T, "patches_merged": 0, "triangles_out": T}
    if T < MIN_PATCH:
        return tri, stats
    lo, hi = tri.reshape(-1, 3).min(0), tri.reshape(-1, 3).max(0)
    centre, unit = 0.5 * (lo + hi), float(np.linalg.norm(hi - lo)) or 1.0
    res, stats = _simplify(quantise((tri - centre) / unit), tri, stats)
    return (tri if res is None else res), stats


def _simplify(tri, world, stats):
    """`tri` the local triangles (decisions), `world` the same in world
    coordinates: the output is made of input vertices, exactly."""
    T = len(tri)
    lo, hi = tri.reshape(-1, 3).min(0), tri.reshape(-1, 3).max(0)
    diag = float(np.linalg.norm(hi - lo)) or 1.0
    cr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(cr, axis=1)
    nrm = cr / np.where(area > 0, 2 * area, 1.0)[:, None]   # a sliver under the grid: no plane of its own
    # one key per unoriented plane: flip normals to a canonical hemisphere
    first = np.argmax(np.abs(nrm) > 1e-9, axis=1)
    sgn = np.sign(nrm[np.arange(T), first])
    nk = nrm * sgn[:, None]
    off = np.einsum("ij,ij->i", nk, tri[:, 0])
    key = np.concatenate([np.rint(nk * _QN), np.rint(off / (_QX * diag))[:, None]], 1).astype(np.int64)
    plane = _row_ids(key)
    counts = np.bincount(plane)
    cand = np.flatnonzero(counts[plane] >= MIN_PATCH)
    if len(cand) == 0:
        return None, stats
    # vertices by position, so separate objects touching in a plane still join
    vkey = np.rint(tri[cand].reshape(-1, 3) / (_QX * diag)).astype(np.int64)
    vid = _row_ids(vkey).reshape(-1, 3)
    comp = _components(vid, plane[cand])
    keep = np.ones(T, bool)
    out = []
    order = np.lexsort((comp, plane[cand]))
    c_sorted = comp[order]
    starts = np.flatnonzero(np.r_[True, c_sorted[1:] != c_sorted[:-1]])
    ends = np.r_[starts[1:], len(order)]
    for s, e in zip(starts, ends):
        if e - s < MIN_PATCH:
            continue
        idx = cand[order[s:e]]
        fan = _hull_fan(tri[idx], vid[order[s:e]], area[idx], nk[idx[0]], diag, world[idx])
        if fan is not None:
            keep[idx] = False
            out.append(fan)
            stats["patches_merged"] += 1
    if not out:
        return None, stats
    res = np.concatenate([world[keep]] + out)
    stats["triangles_out"] = len(res)
    return res, stats


def _row_ids(a):
    """Dense ids of the distinct rows of an int64 array (np.unique(axis=0), faster)."""
    a = np.ascontiguousarray(a)
    v = a.view(np.dtype((np.void, a.dtype.itemsize * a.shape[1]))).reshape(-1)
    _, inv = np.unique(v, return_inverse=True)
    return inv.reshape(-1)


def _components(vid, plane):
    """Label of the edge-or-vertex-connected patch of each triangle, within its plane."""
    n = len(vid)
    lab = np.arange(n)
    nv = int(vid.max()) + 1
    # join only inside a plane: vertex label arrays are per (vertex, plane)
    pv = plane[:, None] * nv + vid                       # (n,3) vertex-in-plane ids
    _, pv = np.unique(pv, return_inverse=True)
    pv = pv.reshape(-1, 3)
    while True:
        vl = np.full(int(pv.max()) + 1, n, np.int64)
        np.minimum.at(vl, pv.reshape(-1), np.repeat(lab, 3))
        new = vl[pv].min(1)
        new = new[new]                                   # pointer jumping
        if np.array_equal(new, lab):
            return lab
        lab = new


def _hull_fan(tri, vid, area, normal, diag, world):
    """Fan triangles of the patch's convex hull, or None if the patch is not exactly its hull."""
    u = np.cross(normal, [1.0, 0, 0] if abs(normal[0]) < 0.9 else [0, 1.0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    P3 = tri.reshape(-1, 3)
    ids, first = np.unique(vid.reshape(-1), return_index=True)
    pts3 = P3[first]
    pts = np.stack([pts3 @ u, pts3 @ v], 1)
    # directed edges, every triangle counter-clockwise in (u, v)
    loc = np.searchsorted(ids, vid)                      # (m,3) into pts
    a, b, c = pts[loc[:, 0]], pts[loc[:, 1]], pts[loc[:, 2]]
    ccw = ((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]) > 0
    loc = np.where(ccw[:, None], loc, loc[:, [0, 2, 1]])
    e = np.stack([loc, np.roll(loc, -1, axis=1)], -1).reshape(-1, 2)
    m = len(ids)
    directed = e[:, 0] * m + e[:, 1]
    if len(np.unique(directed)) != len(directed):
        return None
    und = np.minimum(e[:, 0], e[:, 1]) * m + np.maximum(e[:, 0], e[:, 1])
    uu, cnt = np.unique(und, return_counts=True)
    bnd = uu[cnt == 1]
    ends = np.unique(np.concatenate([bnd // m, bnd % m]))
    # a region lies in the hull of its boundary: only boundary vertices can be corners
    hull = ends[_monotone_chain(pts[ends])]
    if len(hull) < 3:
        return None
    hx, hy = pts[hull, 0], pts[hull, 1]
    hull_area = 0.5 * abs(np.dot(hx, np.roll(hy, -1)) - np.dot(hy, np.roll(hx, -1)))
    if abs(area.sum() - hull_area) > AREA_TOL * hull_area:
        return None
    if not _on_boundary(pts[ends], pts[hull], 1e-9 * diag):
        return None
    # boundary edges must also not cut across the hull: their midpoints on it too
    mids = 0.5 * (pts[bnd // m] + pts[bnd % m])
    if not _on_boundary(mids, pts[hull], 1e-9 * diag):
        return None
    h3 = pts3[hull]
    k = len(hull)
    fan = np.stack([np.broadcast_to(h3[0], (k - 2, 3)), h3[1:-1], h3[2:]], 1)
    a2 = np.linalg.norm(np.cross(fan[:, 1] - fan[:, 0], fan[:, 2] - fan[:, 0]), axis=1)
    w3 = world.reshape(-1, 3)[first][hull]                   # the same corners, world coordinates
    wfan = np.stack([np.broadcast_to(w3[0], (k - 2, 3)), w3[1:-1], w3[2:]], 1)
    return wfan[a2 > 0]         # nearly collinear hull points make slivers: those of zero area go


def _on_boundary(q, poly, tol):
    """Every point of q within tol of the closed polygon's boundary."""
    a = poly
    b = np.roll(poly, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("qkj,kj->qk", q[:, None, :] - a[None], ab) / np.einsum("kj,kj->k", ab, ab), 0, 1)
    d = np.linalg.norm(q[:, None, :] - (a[None] + t[..., None] * ab[None]), axis=2)
    return bool(np.all(d.min(1) <= tol))


def _monotone_chain(p):
    """Indices of the 2-D convex hull, counter-clockwise, collinear points dropped."""
    order = np.lexsort((p[:, 1], p[:, 0]))
    pts = p[order]

    def half(seq):
        h = []
        for i in seq:
            while len(h) >= 2:
                o, a = pts[h[-2]], pts[h[-1]]
                if (a[0] - o[0]) * (pts[i][1] - o[1]) - (a[1] - o[1]) * (pts[i][0] - o[0]) > 0:
                    break
                h.pop()
            h.append(i)
        return h

    lower = half(range(len(pts)))
    upper = half(range(len(pts) - 1, -1, -1))
    return order[np.array(lower[:-1] + upper[:-1], dtype=np.int64)]

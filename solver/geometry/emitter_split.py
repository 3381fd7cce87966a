"""Faces with a lamp just in front of them are split finely.

A lamp hung 1 cm under a one-quad ceiling lights the strip of ceiling right
above it a hundred times more than the rest. One element for the whole
ceiling holds the mean, and spreads that trapped light over the room (the
room came out 40-60% too bright). Splitting the face into elements a
fraction of the lamp's size confines it: the elements above the lamp see
only the lamp's back, the others the room. This module picks, per input
triangle, the k of a k x k split: a receiving triangle with an emitter in
front of it closer than CLOSE of the emitter's size, and which the lamp's
outline crosses (some of its points are under the lamp, some are not), gets
elements of about SIZE of the lamp, within MAX_K and an element budget.
"""
from __future__ import annotations

import numpy as np

from .visibility import quantise

CLOSE = 0.5          # emitter within this many of its diameters in front of the face
SIZE = 0.25          # element edge: this fraction of the lamp's size
GAP_CELLS = 6.0      # ... and at most this many gap heights (the lamp's height in front of the face)
GAP_SHARE = 0.05     # the gap rule adds at most this share of the scene's triangles (with GAP_MIN), scaled down past it
GAP_MIN = 256
SAMPLES_SIDE = 6     # a receiving triangle is tested at ~21 points: under the lamp's outline or not
MAX_K = 32           # at most MAX_K x MAX_K elements from one input triangle
BUDGET = 20_000      # extra elements this may add in all
LAMP_BLOCK = 1 << 13       # (receiver, lamp triangle) pairs per round of the inside test (173k at once: 560 MB)
RECEIVER_BLOCK = 1 << 14   # receivers per round of the grid search (its pairs took 564 MB at once on a 200k floor)


def _sample_bary(m):
    """Barycentric weights (~m^2/2, 3) of points spread over a triangle."""
    i, j = np.meshgrid(np.arange(m), np.arange(m), indexing="ij")
    keep = i + j < m
    u, v = (i[keep] + 1 / 3) / m, (j[keep] + 1 / 3) / m
    return np.stack([1 - u - v, u, v], axis=1)


def _covered(pts, n, lamps, owner):
    """(R,P) bool: point pts[r, p] lies under (along n[r]) one of the lamp triangles
    (L,3,3), lamp l belonging to receiver owner[l] (several receivers at once: one
    per face right above a lamp; 903 on the user box, a Python loop over them
    took 0.2 s).

    Point x is inside the lamp's outline seen along n when the three edge signs
    (x - A) . (n x (B - A)) agree. n x (B - A) is perpendicular to n, so neither
    the lamp nor the points need projecting onto the receiver's plane: three
    (L,P) products, no (L,P,3) temporaries (this took 0.66 s for 173k pairs of a
    200k-face floor when it projected and crossed per point)."""
    out = np.zeros(pts.shape[:2], bool)
    order = np.argsort(owner, kind="stable")           # each block's pairs by receiver: OR-reduced in runs
    owner, lamps = owner[order], lamps[order]
    for lo in range(0, len(owner), LAMP_BLOCK):       # (L,P) temporaries: a block of lamps at a time
        own, lam = owner[lo:lo + LAMP_BLOCK], lamps[lo:lo + LAMP_BLOCK]
        nl, x = n[own], pts[own]                                      # (L,3), (L,P,3)
        sign = []
        for a, b in ((0, 1), (1, 2), (2, 0)):
            w = np.cross(nl, lam[:, b] - lam[:, a])                   # (L,3), in the receiver's plane
            sign.append(np.einsum("lpk,lk->lp", x, w) - np.einsum("lk,lk->l", lam[:, a], w)[:, None])
        s1, s2, s3 = sign
        inside = ((s1 >= 0) & (s2 >= 0) & (s3 >= 0)) | ((s1 <= 0) & (s2 <= 0) & (s3 <= 0))
        rows, first = np.unique(own, return_index=True)
        out[rows] |= np.logical_or.reduceat(inside, first, axis=0)
    return out


def near_pairs(c_r, e_r, c_s, d_s, keep=None):
    """(receiver, source) index pairs whose centres are within the reach of a
    close source (CLOSE d_s in front plus e_r + d_s aside), from a uniform grid
    of cells that size over the sources' centres: the 27 cells around each
    receiver. Every receiver against every lamp triangle was 24 s on a
    200,000-face floor with 2,600 lamp triangles. `keep(r, j)` -> bool mask
    filters each cell offset's pairs as they are found (all of them at once
    took 600 MB on that floor)."""
    reach = 1.01 * ((1 + CLOSE) * d_s.max() + e_r.max())
    lo = np.minimum(c_s.min(0), c_r.min(0))
    cell_s = np.floor((c_s - lo) / reach).astype(np.int64)
    cell_r = np.floor((c_r - lo) / reach).astype(np.int64)
    dims = np.maximum(cell_s.max(0), cell_r.max(0)) + 3
    key = lambda c: (c[:, 0] * dims[1] + c[:, 1]) * dims[2] + c[:, 2]
    order = np.argsort(key(cell_s + 1), kind="stable")
    keys = key(cell_s + 1)[order]
    rs, js = [], []
    for off in np.array(np.meshgrid([0, 1, 2], [0, 1, 2], [0, 1, 2], indexing="ij")).reshape(3, -1).T:
        for lo in range(0, len(c_r), RECEIVER_BLOCK):         # a block of receivers at a time
            kq = key(cell_r[lo:lo + RECEIVER_BLOCK] + off)
            a, b = np.searchsorted(keys, kq, "left"), np.searchsorted(keys, kq, "right")
            n = b - a
            if not n.any():
                continue
            r = lo + np.repeat(np.arange(len(kq)), n)
            start = np.repeat(a - np.concatenate([[0], np.cumsum(n)[:-1]]), n)
            j = order[start + np.arange(len(r))]
            if keep is not None:
                m = keep(r, j)
                r, j = r[m], j[m]
            rs.append(r)
            js.append(j)
    if not rs:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(rs), np.concatenate(js)


def _inside(x, tris, weight, tol=1e-9):
    """(P,) points x (P,3), in the plane of their polygon, inside one of its
    triangles tris (P,2,3,3) of weight > 0."""
    a = tris[:, :, 0]
    u, v, w = tris[:, :, 1] - a, tris[:, :, 2] - a, x[:, None, :] - a
    uu, uv, vv = (np.einsum("ptk,ptk->pt", s, t) for s, t in ((u, u), (u, v), (v, v)))
    wu, wv = np.einsum("ptk,ptk->pt", w, u), np.einsum("ptk,ptk->pt", w, v)
    den = uu * vv - uv * uv
    den = np.where(den != 0, den, 1.0)
    b1, b2 = (vv * wu - uv * wv) / den, (uu * wv - uv * wu) / den
    return ((b1 >= -tol) & (b2 >= -tol) & (b1 + b2 <= 1 + tol) & (weight > 0)).any(1)


def lit_gap(e, heights=False):
    """(n,) elements with an emitter element close in front of them, over its outline
    (with heights: also (n,) the nearest such emitter's height in front, inf if none).

    A lamp hung 5 mm under a ceiling lights the ceiling above it with its
    back, and that light leaves the gap through the slit at grazing angles
    (4.3% of it for a 0.25 x 0.2 m lamp at 5 mm: the catalogue's parallel
    rectangles). One centre-to-centre ray per pair is blocked by the lamp for
    every element above it, so that light was lost from the room (the user
    box's indirect light 3-5% low, issue 11). Such elements are a second
    lamp: their form-factor pairs get the emitters' sigma rays, whose free
    share samples the slit (transport/formfactor.py), and the corners near
    them gather them point by point (transport/corners.py)."""
    n = len(e.area)
    out = np.zeros(n, bool)
    height = np.full(n, np.inf)
    emit = np.flatnonzero(e.emission.max(1) > 0)
    recv = np.flatnonzero(e.emission.max(1) <= 0)
    if not len(emit) or not len(recv):
        return (out, height) if heights else out
    r, j = near_pairs(e.centroid[recv], e.diameter[recv], e.centroid[emit], e.diameter[emit])
    i, j = recv[r], emit[j]
    rel = e.centroid[j] - e.centroid[i]
    h = np.einsum("pk,pk->p", rel, e.normal[i])                 # the emitter's height in front of i
    lateral = np.linalg.norm(rel - h[:, None] * e.normal[i], axis=1)
    faces = np.einsum("pk,pk->p", rel, e.normal[j]) < 0           # i is on the emitter's lit side
    close = (h > 0) & (h < CLOSE * e.diameter[j]) & faces & (lateral < 0.5 * (e.diameter[i] + e.diameter[j]))
    # over the outline: i's centroid, moved onto the emitter's plane, inside one of
    # its triangles (a cell beside it sees the room past the lamp's edge with its
    # centre ray; the rule above alone also took the ring around the lamp: 88
    # cells on the user box, 45 over it)
    k = np.flatnonzero(close)
    x = e.centroid[i[k]] + h[k, None] * e.normal[i[k]]
    close[k] = _inside(x, e.tris[j[k]], e.tri_weight[j[k]])
    out[i[close]] = True
    np.minimum.at(height, i[close], h[close])
    return (out, height) if heights else out


def emitter_split(scene) -> np.ndarray | None:
    """(T,) k per input triangle, or None when no face has a lamp close in front."""
    V, T, tf = scene.vertices, scene.triangles, scene.tri_face
    # decide in the scene's local frame on the 2^-40 grid (visibility.py), so the
    # same scene at any scale gets the same splits (ceil() and the inside tests
    # see the same numbers)
    lo, hi = V.min(0), V.max(0)
    V = quantise((V - 0.5 * (lo + hi)) / (float(np.linalg.norm(hi - lo)) or 1.0))
    tri = V[T]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    a2 = np.linalg.norm(cross, axis=1)
    ok = a2 > 0
    normal = cross / np.where(ok, a2, 1)[:, None]
    centre = (tri[:, 0] + tri[:, 1] + tri[:, 2]) / 3                   # tri.mean(1), its bits, unstrided
    d = tri - tri[:, [2, 0, 1]]
    edge = np.sqrt((d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] + d[..., 2] * d[..., 2]).max(axis=1))
    emits = (np.asarray(scene.face_emission)[tf].max(1) > 0) & ok
    rec = np.ones(scene.n_faces, bool) if scene.face_receiver is None else np.asarray(scene.face_receiver, bool)
    recv = np.flatnonzero(rec[tf] & ~emits & ok)
    src = np.flatnonzero(emits)
    if not len(src) or not len(recv):
        return None
    s_c, s_d = centre[src], edge[src]
    s_area = 0.5 * a2[src]
    # a close source is nearer than CLOSE s_d + edge_r + s_d to the receiver's centre (h^2 +
    # lateral^2 < that squared): receivers farther than that from the box around the sources'
    # centres cannot be close to any (the subdivided room: 9,728 receivers, 512 lamp triangles)
    gap = np.linalg.norm(np.maximum(0, np.maximum(s_c.min(0) - centre[recv], centre[recv] - s_c.max(0))), axis=1)
    recv = recv[gap <= 1.01 * ((1 + CLOSE) * s_d.max() + edge[recv])]
    if not len(recv):
        return None
    bary = _sample_bary(SAMPLES_SIDE)
    k = np.ones(len(T), int)
    def close(r_of, j_of):
        rel = s_c[j_of] - centre[recv[r_of]]
        nr = normal[recv[r_of]]
        h = np.einsum("pk,pk->p", rel, nr)                            # height in front of the face
        lateral = np.linalg.norm(rel - h[:, None] * nr, axis=1)
        return (h > 0) & (h < CLOSE * s_d[j_of]) & (lateral < edge[recv[r_of]] + s_d[j_of])
    r_of, j_of = near_pairs(centre[recv], edge[recv], s_c, s_d, keep=close)   # few: the faces right above a lamp
    if len(r_of):
        rows, owner = np.unique(r_of, return_inverse=True)
        t = recv[rows]
        cover = _covered(np.einsum("sk,tkc->tsc", bary, tri[t]), normal[t], tri[src[j_of]], owner)
        # wholly above the lamp or wholly beside it: no edge to confine
        edge_rows = ~cover.all(1) & cover.any(1)
        d_max = np.zeros(len(rows))
        np.maximum.at(d_max, owner, s_d[j_of])
        lamp = np.maximum(d_max, np.sqrt(np.bincount(owner, s_area[j_of], minlength=len(rows))))
        kk = np.clip(np.ceil(edge[t] / (SIZE * np.where(lamp > 0, lamp, 1)) - 1e-9), 1, MAX_K).astype(int)
        # Along the rim, cells a few gap heights across: light leaves the gap
        # from the strip next to the rim, where the face sees only part of the
        # lamp's back and is about half as bright as a wider cell's mean; one
        # constant cell sent out too much (the user box 1-1.7% too bright with
        # 3.3 cm cells over a 5 mm gap; benchmarks/README.md)
        h_min = np.full(len(rows), np.inf)
        rel = s_c[j_of] - centre[recv[r_of]]
        np.minimum.at(h_min, owner, np.einsum("pk,pk->p", rel, normal[recv[r_of]]))
        kg = np.clip(np.ceil(edge[t] / (GAP_CELLS * h_min) - 1e-9), 1, MAX_K).astype(int)
        kg = np.where(edge_rows, kg, 1)
        extra_g = int((kg ** 2 - 1).sum())
        cap = max(GAP_MIN, int(GAP_SHARE * len(T)))
        if extra_g > cap:
            kg = np.maximum(1, np.floor(kg * np.sqrt(cap / extra_g))).astype(int)
        k[t[edge_rows]] = np.maximum(kk, kg)[edge_rows]
    extra = int((k ** 2 - 1).sum())
    if extra == 0:
        return None
    if extra > BUDGET:                                                # scale the splits down to the budget
        f = np.sqrt(BUDGET / extra)
        k = np.maximum(1, np.floor(k * f)).astype(int)
    return k

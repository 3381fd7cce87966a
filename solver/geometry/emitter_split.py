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
SAMPLES_SIDE = 6     # a receiving triangle is tested at ~21 points: under the lamp's outline or not
MAX_K = 32           # at most MAX_K x MAX_K elements from one input triangle
BUDGET = 20_000      # extra elements this may add in all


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
    took 0.2 s)."""
    # project onto the receiver's plane: drop the normal component
    nl = n[owner]
    q = lamps - np.einsum("lkc,lc->lk", lamps - pts[owner, 0][:, None, :], nl)[..., None] * nl[:, None, :]
    A, B, C = q[:, 0][:, None, :], q[:, 1][:, None, :], q[:, 2][:, None, :]
    x = pts[owner]                                                    # (L,P,3)
    s1 = np.einsum("lpk,lk->lp", np.cross(B - A, x - A), nl)
    s2 = np.einsum("lpk,lk->lp", np.cross(C - B, x - B), nl)
    s3 = np.einsum("lpk,lk->lp", np.cross(A - C, x - C), nl)
    inside = ((s1 >= 0) & (s2 >= 0) & (s3 >= 0)) | ((s1 <= 0) & (s2 <= 0) & (s3 <= 0))
    out = np.zeros(pts.shape[:2], bool)
    np.logical_or.at(out, owner, inside)
    return out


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
    centre = tri.mean(1)
    edge = np.max(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2), axis=1)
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
    bary = _sample_bary(SAMPLES_SIDE)
    k = np.ones(len(T), int)
    for lo in range(0, len(recv), 256):
        r = recv[lo:lo + 256]
        rel = s_c[None] - centre[r][:, None]                         # (R,S,3)
        h = np.einsum("rsk,rk->rs", rel, normal[r])                  # height in front of the face
        lateral = np.linalg.norm(rel - h[..., None] * normal[r][:, None], axis=2)
        close = (h > 0) & (h < CLOSE * s_d[None]) & (lateral < edge[r][:, None] + s_d[None])
        rows = np.flatnonzero(close.any(1))           # few: the faces right above a lamp
        if not len(rows):
            continue
        t = r[rows]
        owner, js = np.nonzero(close[rows])
        cover = _covered(np.einsum("sk,tkc->tsc", bary, tri[t]), normal[t], tri[src[js]], owner)
        # wholly above the lamp or wholly beside it: no edge to confine
        edge_rows = np.flatnonzero(~cover.all(1) & cover.any(1))
        for i in edge_rows:
            c = close[rows[i]]
            lamp = max(s_d[c].max(), np.sqrt(s_area[c].sum()))
            k[t[i]] = int(np.clip(np.ceil(edge[t[i]] / (SIZE * lamp) - 1e-9), 1, MAX_K))
    extra = int((k ** 2 - 1).sum())
    if extra == 0:
        return None
    if extra > BUDGET:                                                # scale the splits down to the budget
        f = np.sqrt(BUDGET / extra)
        k = np.maximum(1, np.floor(k * f)).astype(int)
    return k

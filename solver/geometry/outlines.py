"""Large faces split along the outlines of what stands on them and of lamps hung close in front.

The coarse split (coarse_split.py) cuts a one-quad floor into a regular grid of
triangles that knows nothing of the boxes standing on it: a cell half under a
box and half lit holds one value, and its whole area sends that value into the
room, the hidden half too. The same on a one-quad ceiling over a lamp hung 1 cm
below it: a cell half over the lamp (lit a hundred times more by the lamp's
back) and half beside it sent the gap's light into the room from its open half;
on the room as imported that was about 9% of the lamp's direct light, and every
surface came out 3-5% bright (benchmarks/README.md, session 10). Cut along those
outlines, no cell straddles them.

The outlines, in the plane of each face the coarse split splits:
- contact edges: an edge of another face lying in the plane (both ends within
  TOL of it) whose triangle stands in front (its third vertex in front, none
  behind): a box's sides on a floor. A wall that crosses the plane (its rim
  behind it) is not one: its strip is handled by the far probes
  (transport/far_field.py);
- lamp outlines: the boundary edges of an emitting face whose triangle lies in
  front within emitter_split.CLOSE of its own size, projected onto the plane.

Each of the face's sub-triangles that a segment runs through is cut by the
segment's line (convex pieces, clipped in the face's plane), longest segments
first; a cut that would leave less than MIN_SHARE of a piece on one side is
skipped (no slivers). Each piece becomes one element (a triangle or a convex
quad) or, with more corners, a fan of them two triangles at a time.
"""
from __future__ import annotations

import numpy as np

from .emitter_split import CLOSE
from .visibility import quantise

TOL = 2e-4            # of the scene's diagonal: a vertex this close to a face's plane lies on it
MIN_SHARE = 0.02      # a cut leaving less than this share of a piece's area on one side is skipped
MAXV = 12             # corners a piece may have (a cut adds at most one); pieces at it are not cut again
MAX_WORK = 1 << 26    # (plane, vertex or triangle) tests looked at in all, largest faces first
MAX_TESTS = 1 << 21   # (piece, segment) tests of the cutting rounds in all
MIN_LENGTH = 0.25     # a segment shorter than this share of a cell's longest edge does not cut it
MAX_PAIRS = 1 << 21   # (cell, segment) pairs looked at in all ...
PAIR_BLOCK = 1 << 12  # ... a block of this many cells at a time
BUDGET_SHARE = 0.25   # the cuts add at most this share of the scene's triangles ...
BUDGET_MIN = 4096     # ... or this many pieces, whichever is more ...
BUDGET_MAX = 20_000   # ... and never more than this
EPS = 1e-7            # of the scene's diagonal: a corner this close to a cut's line lies on it


def budget(n_triangles):
    """Pieces the cuts may add to a scene of `n_triangles` input triangles."""
    return min(BUDGET_MAX, max(BUDGET_MIN, int(BUDGET_SHARE * n_triangles)))


def _unit(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1)


def _boundary_edges(T, tf, tris):
    """(E,2) vertex ids of the boundary edges (on one triangle of their face) of triangles `tris`."""
    e = np.concatenate([T[tris][:, [0, 1]], T[tris][:, [1, 2]], T[tris][:, [2, 0]]])
    f = np.tile(tf[tris], 3)
    key = np.stack([f, e.min(1), e.max(1)], 1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return e[cnt[inv.reshape(-1)] == 1]


def local_frame(V):
    """(centre, scale) of the scene's local frame: x_local = (x - centre) / scale."""
    lo, hi = V.min(0), V.max(0)
    return 0.5 * (lo + hi), float(np.linalg.norm(hi - lo)) or 1.0


def to_local(x, frame):
    """Points in the local frame on the 2^-40 grid (visibility.py): the same scene
    at any scale or offset gets the same numbers, so the same cuts."""
    return quantise((x - frame[0]) / frame[1])


def segments(scene, cut_tri):
    """The outline segments in the planes of input triangles `cut_tri`: (tri (S,),
    a (S,3), b (S,3)) in the scene's local frame (local_frame), each segment
    listed under every triangle of `cut_tri` whose box it meets (the cutter
    tests the pieces)."""
    T, tf = scene.triangles, scene.tri_face
    empty = (np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)))
    cut_tri = np.asarray(cut_tri, np.int64)
    if not len(cut_tri):
        return empty
    V = to_local(scene.vertices, local_frame(scene.vertices))
    tol = TOL
    tri = V[T]
    cr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(cr, axis=1)
    normal = _unit(cr)
    emitting = np.asarray(scene.face_emission).max(1) > 0
    etri = np.flatnonzero(emitting[tf] & (area > 0))
    lamp_edges = _boundary_edges(T, tf, etri) if len(etri) else np.zeros((0, 2), np.int64)
    lamp_size = np.zeros(len(V))              # each lamp vertex: its largest triangle's longest edge
    if len(etri):
        edge = np.sqrt(((tri[etri] - tri[etri][:, [1, 2, 0]]) ** 2).sum(-1)).max(1)
        np.maximum.at(lamp_size, T[etri].reshape(-1), np.repeat(edge, 3))
    # one plane per face (faces are planar): the faces to cut, largest first, within MAX_WORK
    faces, first = np.unique(tf[cut_tri], return_index=True)
    face_area = np.bincount(tf[cut_tri], area[cut_tri], minlength=scene.n_faces)[faces]
    order = np.argsort(-face_area, kind="stable")
    work = len(V) + len(T)
    faces, first = faces[order], first[order]
    faces, first = faces[:max(1, MAX_WORK // work)], first[:max(1, MAX_WORK // work)]
    out_t, out_a, out_b = [], [], []
    for f, i0 in zip(faces, first):            # a few faces: the large ones (vectorised over the scene)
        n = normal[cut_tri[i0]]
        d = V @ n - float(tri[cut_tri[i0], 0] @ n)
        on, ahead = np.abs(d) <= tol, d > tol
        dT = d[T]
        stands = (tf != f) & (dT.min(1) >= -tol) & (area > 0)
        segs = []
        for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
            m = stands & on[T[:, i]] & on[T[:, j]] & ahead[T[:, k]]
            segs.append(T[m][:, [i, j]])
        if len(lamp_edges):
            da, db = d[lamp_edges[:, 0]], d[lamp_edges[:, 1]]
            h = CLOSE * np.maximum(lamp_size[lamp_edges[:, 0]], lamp_size[lamp_edges[:, 1]])
            segs.append(lamp_edges[(da > tol) & (db > tol) & (da < h) & (db < h)])
        s = np.concatenate(segs)
        if not len(s):
            continue
        a = V[s[:, 0]] - d[s[:, 0], None] * n          # onto the plane
        b = V[s[:, 1]] - d[s[:, 1], None] * n
        mine = cut_tri[tf[cut_tri] == f]
        lo, hi = tri[mine].min(1) - tol, tri[mine].max(1) + tol          # (m,3) boxes
        slo, shi = np.minimum(a, b), np.maximum(a, b)
        hit = ((slo[None] <= hi[:, None]) & (shi[None] >= lo[:, None])).all(-1)   # (m,S)
        ti, si = np.nonzero(hit)
        out_t.append(mine[ti])
        out_a.append(a[si])
        out_b.append(b[si])
    if not out_t:
        return empty
    return np.concatenate(out_t), np.concatenate(out_a), np.concatenate(out_b)


def _area(poly, nv):
    """Areas of convex polygons (P,MAXV,3) with nv corners."""
    v0 = poly[:, :1]
    cr = np.cross(poly[:, 1:-1] - v0, poly[:, 2:] - v0)          # fan triangles (P,MAXV-2,3)
    live = np.arange(1, poly.shape[1] - 1)[None] < (nv[:, None] - 1)
    return 0.5 * np.linalg.norm((cr * live[..., None]).sum(1), axis=1)


def _clip(poly, nv, s):
    """Sutherland-Hodgman: the part of each convex polygon where s >= 0 (s (P,MAXV)
    its corners' signed distances to the line, 0 within tolerance)."""
    P, M = s.shape
    idx = np.arange(M)
    valid = idx[None] < nv[:, None]
    nxt = (idx[None] + 1) % np.maximum(nv[:, None], 1)
    s1 = np.take_along_axis(s, nxt, 1)
    v1 = np.take_along_axis(poly, nxt[..., None], 1)
    keep = valid & (s >= 0)
    cross = valid & (((s > 0) & (s1 < 0)) | ((s < 0) & (s1 > 0)))
    t = np.where(cross, s / np.where(cross, s - s1, 1), 0)
    x = poly + t[..., None] * (v1 - poly)
    cand = np.stack([poly, x], 2).reshape(P, 2 * M, 3)
    mask = np.stack([keep, cross], 2).reshape(P, 2 * M)
    order = np.argsort(~mask, axis=1, kind="stable")[:, :M]
    return np.take_along_axis(cand, order[..., None], 1), np.minimum(mask.sum(1), M)


def _through(poly, nv, n, a, b, eps):
    """(P,) the segment a-b runs through the inside of each convex polygon (Cyrus-Beck)."""
    M = poly.shape[1]
    idx = np.arange(M)
    valid = idx[None] < nv[:, None]
    nxt = (idx[None] + 1) % np.maximum(nv[:, None], 1)
    w = np.cross(n[:, None], np.take_along_axis(poly, nxt[..., None], 1) - poly)   # inward (counter-clockwise about n)
    num = np.einsum("pmk,pmk->pm", a[:, None] - poly, w)
    den = np.einsum("pk,pmk->pm", b - a, w)
    lo = np.where(valid & (den > 0), -num / np.where(den > 0, den, 1), -np.inf).max(1)
    hi = np.where(valid & (den < 0), -num / np.where(den < 0, den, 1), np.inf).min(1)
    parallel_out = (valid & (den == 0) & (num < 0)).any(1)
    lo, hi = np.maximum(lo, 0.0), np.minimum(hi, 1.0)
    return ~parallel_out & ((hi - lo) * np.linalg.norm(b - a, axis=1) > eps)


def _candidates(sub, owner, seg, eps):
    """For each sub-triangle, the segments of its input triangle that may cut it:
    their boxes overlap, and the segment is at least MIN_LENGTH of the cell's
    longest edge (a small foot inside a big cell hides little of it; cutting the
    cell along its lines would only make slivers). CSR (start, count, segment
    ids), longest segments first; at most MAX_PAIRS pairs looked at."""
    m = len(sub)
    st, sa, sb = seg
    length = np.linalg.norm(sb - sa, axis=1)
    order = np.lexsort((-length, st))                          # by triangle, longest first
    T = int(max(st.max(), owner.max())) + 1
    t_count = np.bincount(st, minlength=T)
    t_start = np.concatenate([[0], np.cumsum(t_count)[:-1]])
    cnt = np.minimum(t_count[owner], max(1, MAX_PAIRS // max(m, 1)))
    edge = np.sqrt(((sub - sub[:, [1, 2, 0]]) ** 2).sum(-1).max(1))
    lo, hi = sub.min(1) - eps, sub.max(1) + eps
    slo, shi = np.minimum(sa, sb), np.maximum(sa, sb)
    keep_i, keep_j = [], []
    first = np.cumsum(cnt) - cnt
    for b0 in range(0, m, PAIR_BLOCK):                         # a block of cells at a time (bounded temporaries)
        c = cnt[b0:b0 + PAIR_BLOCK]
        i = b0 + np.repeat(np.arange(len(c)), c)
        j = order[t_start[owner[i]] + np.arange(len(i)) - np.repeat(first[b0:b0 + PAIR_BLOCK] - first[b0], c)]
        ok = (slo[j] <= hi[i]).all(1) & (shi[j] >= lo[i]).all(1) & (length[j] >= MIN_LENGTH * edge[i])
        keep_i.append(i[ok])
        keep_j.append(j[ok])
    i, j = np.concatenate(keep_i), np.concatenate(keep_j)
    count = np.bincount(i, minlength=m)
    return np.concatenate([[0], np.cumsum(count)[:-1]]), count, j


def cut(sub, owner, normal, seg, eps, budget):
    """Cut sub-triangles `sub` (m,3,3) of input triangles `owner` (m,) along the
    segments `seg` = (tri, a, b) of their input triangles (normal (T,3) per input
    triangle). Returns (polygons (P,MAXV,3), corner counts (P,), owner (P,)).
    Each piece is tested only against the segments of the cell it came from
    (_candidates), one a round; at most MAX_TESTS piece tests in all."""
    m = len(sub)
    poly = np.zeros((m, MAXV, 3))
    poly[:, :3] = sub
    nv = np.full(m, 3)
    st, sa, sb = seg
    if not len(st) or not m:
        return poly, nv, owner
    start, count, cand = _candidates(sub, owner, seg, eps)
    root = np.arange(m)                                        # the cell each piece came from
    added = work = 0
    for r in range(int(count.max()) if m else 0):              # one candidate segment per cell a round
        act = np.flatnonzero((count[root] > r) & (nv < MAXV))
        work += len(act)
        if not len(act) or added >= budget or work > MAX_TESTS:
            break
        k = cand[start[root[act]] + r]
        a, b, n = sa[k], sb[k], normal[owner[act]]
        line = _unit(np.cross(n, b - a))
        s = np.einsum("pmk,pk->pm", poly[act] - a[:, None], line)
        s = np.where(np.abs(s) <= eps, 0.0, s)
        s = np.where(np.arange(MAXV)[None] < nv[act, None], s, 0.0)
        go = (s > 0).any(1) & (s < 0).any(1)
        go[go] = _through(poly[act[go]], nv[act[go]], n[go], a[go], b[go], eps)
        g = act[go]
        if not len(g):
            continue
        pos, npos = _clip(poly[g], nv[g], s[go])
        neg, nneg = _clip(poly[g], nv[g], -s[go])
        ap, an = _area(pos, npos), _area(neg, nneg)
        ok = np.minimum(ap, an) >= MIN_SHARE * (ap + an)
        ok &= np.cumsum(ok) <= budget - added
        g, pos, npos, neg, nneg = g[ok], pos[ok], npos[ok], neg[ok], nneg[ok]
        poly[g], nv[g] = pos, npos
        poly = np.concatenate([poly, neg])
        nv = np.concatenate([nv, nneg])
        owner = np.concatenate([owner, owner[g]])
        root = np.concatenate([root, root[g]])
        added += len(g)
    return poly, nv, owner


def elements_of(poly, nv, owner):
    """Pieces as elements of at most two triangles, a fan from each piece's first
    corner: (tris (n,2,3,3), weights (n,2), owner (n,)). Zero-area fan triangles
    are left out."""
    fans = []
    for j in range(MAXV - 2):                                # fan triangle j: corners 0, j + 1, j + 2
        live = nv - 2 > j
        t = np.stack([poly[:, 0], poly[:, j + 1], poly[:, j + 2]], 1)
        a = 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
        fans.append((t, live & (a > 0)))
    tris, wts, own = [], [], []
    for j in range(0, MAXV - 2, 2):                          # fan triangles j and j + 1 make one element
        t0, l0 = fans[j]
        t1, l1 = fans[j + 1] if j + 1 < len(fans) else (t0, np.zeros(len(nv), bool))
        first = np.where(l0[:, None, None], t0, t1)
        second = np.where((l0 & l1)[:, None, None], t1, first)
        keep = l0 | l1
        tris.append(np.stack([first, second], 1)[keep])
        wts.append(np.stack([np.ones(keep.sum()), (l0 & l1)[keep].astype(float)], 1))
        own.append(owner[keep])
    return np.concatenate(tris), np.concatenate(wts), np.concatenate(own)


def holding(points, owner, tris, wts, el_owner):
    """(P,) index into `tris` (n,2,3,3) of the element, among those of input
    triangle owner[p] (el_owner (n,)), whose triangles hold each point (in
    their plane); -1 if none."""
    order = np.argsort(el_owner, kind="stable")
    lo = np.searchsorted(el_owner[order], owner, "left")
    hi = np.searchsorted(el_owner[order], owner, "right")
    cnt = hi - lo
    q = np.repeat(np.arange(len(owner)), cnt)                # (pairs,) query point
    e = order[np.repeat(lo, cnt) + np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)]
    x = points[q]
    inside = np.zeros(len(q), bool)
    for s in range(2):
        A, B, C = tris[e, s, 0], tris[e, s, 1], tris[e, s, 2]
        n = np.cross(B - A, C - A)
        w = [np.einsum("pk,pk->p", np.cross(Q - P, x - P), n) for P, Q in ((A, B), (B, C), (C, A))]
        inside |= (w[0] >= 0) & (w[1] >= 0) & (w[2] >= 0) & (wts[e, s] > 0)
    hit = np.full(len(owner), -1)
    np.maximum.at(hit, q[inside], e[inside])
    return hit


def corner_elements(tri_pts, owner_tri, tris, wts, el_owner, first_id):
    """(t,3) the element (first_id + index into tris) holding each corner of input
    triangles tri_pts (t,3,3) (ids owner_tri (t,)): the element among those of the
    same input triangle that contains the corner moved a hair towards the centre."""
    c = tri_pts.mean(1, keepdims=True)
    p = tri_pts + 1e-6 * (c - tri_pts)                       # (t,3,3)
    out = np.full((len(owner_tri), 3), -1)
    for corner in range(3):
        hit = holding(p[:, corner], owner_tri, tris, wts, el_owner)
        out[:, corner] = np.where(hit >= 0, first_id + hit, -1)
    return out

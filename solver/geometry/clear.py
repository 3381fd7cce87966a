"""Segments decided without Embree in scenes of few planes.

A room of a few planes (walls, a floor, boxes standing on it) is a few dozen
occluder triangles, and each segment still costs Embree's full traversal
through embreex's single-ray API, more than the plane tests below take
(figures: benchmarks/README.md, session 9). With that few triangles a
segment is decided here instead, where the answer is certain:

- the triangles are grouped by their plane (`plane_groups`); a group is
  skipped when the segment stays outside its slab (the band of offsets its
  vertices span along its normal) or the part inside the slab misses the
  group's bounding box, both widened by TOL;
- otherwise each of the group's triangles: a segment whose end points lie
  more than TOL apart on either side of the triangle's plane, crossing it more
  than TOL inside all three edges, is blocked; one that stays TOL off the plane
  or crosses it more than TOL outside an edge misses it;
- anything closer than TOL to deciding (grazing an edge, ending on the plane,
  along it) is left to Embree.

TOL is 1e-6 of the scene's diagonal: ~16 float32 ulps of the local frame,
where Embree's own rounding lives, and 20 times below the rays' end offset.
So the answers are Embree's, bit for bit (tested on every ray of the bakes),
and most rays are never traced. A blocked answer beats an unsure one, an
unsure one beats free: the order of the triangles does not matter.

Above MAX_TRIANGLES occluder triangles (a furnished room) the loop would cost
more than Embree: no filter then.

RADIOSITY_NO_JIT=1 forces the numpy path (the same decisions, tested).
"""
from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np

MAX_TRIANGLES = 128   # more occluder triangles than this: every ray goes to Embree
TOL = 1e-6            # local units (the occluders' diagonal is 1)
NORMAL_DIGITS = 4     # planes grouped by their unit normal and offset rounded to 1e-4
_CHUNK = 1 << 16      # segments per numpy batch
FREE, BLOCKED, UNSURE = 0, 1, 2

try:
    if os.environ.get("RADIOSITY_NO_JIT"):
        raise ImportError("disabled by RADIOSITY_NO_JIT")
    from numba import njit
    AVAILABLE = True
except Exception:            # not installed, or built for another numpy
    AVAILABLE = False


class Groups(NamedTuple):
    """box (G,11): [nx, ny, nz, dmin, dmax, lox, loy, loz, hix, hiy, hiz] per plane
    (slab and box already widened by TOL); start (G+1,): each group's triangles
    tri[start[g]:start[g+1]]; tri (m,16): [n (3), offset, then per edge k its
    inward in-plane unit normal (3) and offset] (n = 0: a degenerate triangle,
    never decided)."""
    box: np.ndarray
    start: np.ndarray
    tri: np.ndarray


def plane_groups(tri):
    """Groups of float32 triangles (m,3,3) in the local frame, by plane (unit
    normal up to sign and offset, rounded), or None when there are more than
    MAX_TRIANGLES (or none)."""
    tri = np.asarray(tri, np.float64).reshape(-1, 3, 3)
    if not len(tri) or len(tri) > MAX_TRIANGLES:
        return None
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ln = np.linalg.norm(nrm, axis=1)
    ok = ln > 1e-300
    nrm = nrm / np.where(ok, ln, 1.0)[:, None]
    # one sign per plane: the first clearly non-zero component positive
    lead = np.argmax(np.abs(nrm) > 1e-6, axis=1)
    sign = np.where(nrm[np.arange(len(nrm)), lead] < 0, -1.0, 1.0)
    key_n = nrm * sign[:, None]
    off = np.einsum("ij,ij->i", key_n, tri.mean(1))
    key = np.round(np.column_stack([key_n, off]), NORMAL_DIGITS)
    key[~ok] = np.inf                         # degenerate triangles: one group of their own
    _, g = np.unique(key, axis=0, return_inverse=True)
    g = g.reshape(-1)
    order = np.argsort(g, kind="stable")
    G = int(g.max()) + 1
    start = np.searchsorted(g[order], np.arange(G + 1)).astype(np.int64)
    box = np.empty((G, 11))
    for k in range(G):                        # G <= MAX_TRIANGLES: a short loop
        m = order[start[k]:start[k + 1]]
        n = key_n[m[0]] if ok[m[0]] else np.array([1.0, 0.0, 0.0])
        v = tri[m].reshape(-1, 3)
        d = v @ n
        box[k, :3] = n
        box[k, 3], box[k, 4] = d.min() - TOL, d.max() + TOL
        box[k, 5:8], box[k, 8:] = v.min(0) - TOL, v.max(0) + TOL
    t = tri[order]
    out = np.zeros((len(t), 16))
    for k in range(3):                        # each edge's inward normal in the triangle's plane
        a, b, c = t[:, k], t[:, (k + 1) % 3], t[:, (k + 2) % 3]
        m_ = np.cross(nrm[order], b - a)
        lm = np.linalg.norm(m_, axis=1)
        m_ = m_ / np.where(lm > 0, lm, 1.0)[:, None]
        m_ *= np.where(np.einsum("ij,ij->i", m_, c - a) < 0, -1.0, 1.0)[:, None]
        out[:, 4 + 4 * k:7 + 4 * k] = m_
        out[:, 7 + 4 * k] = np.einsum("ij,ij->i", m_, a)
    out[:, :3] = nrm[order]
    out[:, 3] = np.einsum("ij,ij->i", nrm[order], t[:, 0])
    out[~ok[order]] = 0.0
    return Groups(box, start, out)


def decide(groups, o, d, tmax=None):
    """(k,) int8: FREE, BLOCKED or UNSURE (Embree decides) for the segments
    o + s d, s in [0, tmax] (tmax None: [0, 1]); o, d float32 (k,3) in the local frame."""
    k = len(o)
    out = np.empty(k, np.int8)
    if k == 0:
        return out
    t = np.ones(k, np.float32) if tmax is None else np.asarray(tmax, np.float32)
    if AVAILABLE:
        _decide_jit(groups.box, groups.start, groups.tri, o, d, t, out)
        return out
    for lo in range(0, k, _CHUNK):
        sl = slice(lo, lo + _CHUNK)
        out[sl] = _decide_numpy(groups, np.asarray(o[sl], np.float64), np.asarray(d[sl], np.float64),
                                np.asarray(t[sl], np.float64))
    return out


def _decide_numpy(groups, o, d, t):
    """decide's arithmetic over a batch (float64), the compiled kernel's reference."""
    e = o + d * t[:, None]
    blocked = np.zeros(len(o), bool)
    unsure = np.zeros(len(o), bool)
    lo_, hi_ = np.minimum(o, e), np.maximum(o, e)
    for g, row in enumerate(groups.box):
        n, lo_s, hi_s, blo, bhi = row[:3], row[3], row[4], row[5:8], row[8:]
        near = np.all((hi_ >= blo) & (lo_ <= bhi), axis=1)
        s0, s1 = _dot(o, n), _dot(e, n)
        near &= ~((np.maximum(s0, s1) < lo_s) | (np.minimum(s0, s1) > hi_s))
        ds = s1 - s0
        flat = np.abs(ds) <= 1e-300
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = np.where(flat, 0.0, (lo_s - s0) / np.where(flat, 1.0, ds))
            tb = np.where(flat, 1.0, (hi_s - s0) / np.where(flat, 1.0, ds))
        u0 = np.minimum(np.maximum(np.minimum(ta, tb), 0.0), 1.0)
        u1 = np.minimum(np.maximum(np.maximum(ta, tb), 0.0), 1.0)
        seg = e - o
        p0, p1 = o + u0[:, None] * seg, o + u1[:, None] * seg
        near &= np.all((np.maximum(p0, p1) >= blo) & (np.minimum(p0, p1) <= bhi), axis=1)
        for row_t in groups.tri[groups.start[g]:groups.start[g + 1]]:
            b, u = _triangle_numpy(row_t, o, e)
            blocked |= near & b
            unsure |= near & u
    return np.where(blocked, BLOCKED, np.where(unsure, UNSURE, FREE)).astype(np.int8)


def _dot(x, n):
    """x (k,3) . n (3,) summed in the compiled kernel's order (no BLAS)."""
    return x[:, 0] * n[0] + x[:, 1] * n[1] + x[:, 2] * n[2]


def _triangle_numpy(row, o, e):
    """(blocked, unsure) of segments o -> e against one triangle row of Groups.tri."""
    n, off = row[:3], row[3]
    if not np.any(n):
        return np.zeros(len(o), bool), np.ones(len(o), bool)
    s0, s1 = _dot(o, n) - off, _dot(e, n) - off
    off_plane = ((s0 > TOL) & (s1 > TOL)) | ((s0 < -TOL) & (s1 < -TOL))
    ds = s0 - s1
    flat = np.abs(ds) <= 1e-300
    with np.errstate(divide="ignore", invalid="ignore"):
        ua = np.where(flat, 0.0, (s0 - TOL) / np.where(flat, 1.0, ds))
        ub = np.where(flat, 1.0, (s0 + TOL) / np.where(flat, 1.0, ds))
        uc = np.where(flat, 0.0, s0 / np.where(flat, 1.0, ds))
    u0 = np.minimum(np.maximum(np.minimum(ua, ub), 0.0), 1.0)
    u1 = np.minimum(np.maximum(np.maximum(ua, ub), 0.0), 1.0)
    seg = e - o
    x0, x1, xc = o + u0[:, None] * seg, o + u1[:, None] * seg, o + uc[:, None] * seg
    out = np.zeros(len(o), bool)
    inside = np.ones(len(o), bool)
    for k in range(3):
        m, c = row[4 + 4 * k:7 + 4 * k], row[7 + 4 * k]
        out |= (_dot(x0, m) - c < -TOL) & (_dot(x1, m) - c < -TOL)
        inside &= _dot(xc, m) - c > TOL
    miss = off_plane | out
    cross = ~flat & inside & (np.abs(s0) > TOL) & (np.abs(s1) > TOL) & ((s0 > 0) != (s1 > 0))
    return ~miss & cross, ~miss & ~cross


if AVAILABLE:
    @njit(cache=True, nogil=True)
    def _decide_jit(box, start, tri, o, d, t, out):
        G = box.shape[0]
        bt = np.ascontiguousarray(box.T)          # (11,G): the boxes' first pass reads rows
        near = np.empty(G, np.bool_)
        for i in range(o.shape[0]):
            ox, oy, oz = np.float64(o[i, 0]), np.float64(o[i, 1]), np.float64(o[i, 2])
            tt = np.float64(t[i])
            ex = ox + np.float64(d[i, 0]) * tt
            ey = oy + np.float64(d[i, 1]) * tt
            ez = oz + np.float64(d[i, 2]) * tt
            # the segment's box: most groups (walls the segment does not reach) fail here
            lx, hx = min(ox, ex), max(ox, ex)
            ly, hy = min(oy, ey), max(oy, ey)
            lz, hz = min(oz, ez), max(oz, ez)
            state = 0
            # first every group's box against the segment's, without branches
            # (most fail: walls the segment does not reach); then the few left
            for k in range(G):
                near[k] = ((hx >= bt[5, k]) & (lx <= bt[8, k]) & (hy >= bt[6, k]) & (ly <= bt[9, k])
                           & (hz >= bt[7, k]) & (lz <= bt[10, k]))
            for k in range(G):
                if not near[k]:
                    continue
                nx, ny, nz = box[k, 0], box[k, 1], box[k, 2]
                lo_s, hi_s = box[k, 3], box[k, 4]
                s0 = ox * nx + oy * ny + oz * nz
                s1 = ex * nx + ey * ny + ez * nz
                if max(s0, s1) < lo_s or min(s0, s1) > hi_s:
                    continue
                ds = s1 - s0
                if abs(ds) <= 1e-300:
                    ta, tb = 0.0, 1.0
                else:
                    ta = (lo_s - s0) / ds
                    tb = (hi_s - s0) / ds
                u0 = min(max(min(ta, tb), 0.0), 1.0)
                u1 = min(max(max(ta, tb), 0.0), 1.0)
                sx, sy, sz = ex - ox, ey - oy, ez - oz
                ax, ay, az = ox + u0 * sx, oy + u0 * sy, oz + u0 * sz
                bx, by, bz = ox + u1 * sx, oy + u1 * sy, oz + u1 * sz
                if not (max(ax, bx) >= box[k, 5] and min(ax, bx) <= box[k, 8]
                        and max(ay, by) >= box[k, 6] and min(ay, by) <= box[k, 9]
                        and max(az, bz) >= box[k, 7] and min(az, bz) <= box[k, 10]):
                    continue
                for j in range(start[k], start[k + 1]):
                    r = tri[j]
                    if r[0] == 0.0 and r[1] == 0.0 and r[2] == 0.0:
                        state = 2
                        continue
                    q0 = ox * r[0] + oy * r[1] + oz * r[2] - r[3]
                    q1 = ex * r[0] + ey * r[1] + ez * r[2] - r[3]
                    if (q0 > TOL and q1 > TOL) or (q0 < -TOL and q1 < -TOL):
                        continue                     # stays off its plane
                    # the part of the segment within TOL of the plane, [u0, u1]: outside
                    # one edge by more than TOL at both its ends (so all along it) misses
                    dq = q0 - q1
                    if abs(dq) <= 1e-300:
                        ua, ub, uc = 0.0, 1.0, 0.0
                    else:
                        ua, ub, uc = (q0 - TOL) / dq, (q0 + TOL) / dq, q0 / dq
                    u0 = min(max(min(ua, ub), 0.0), 1.0)
                    u1 = min(max(max(ua, ub), 0.0), 1.0)
                    ax, ay, az = ox + u0 * sx, oy + u0 * sy, oz + u0 * sz
                    bx, by, bz = ox + u1 * sx, oy + u1 * sy, oz + u1 * sz
                    cx, cy, cz = ox + uc * sx, oy + uc * sy, oz + uc * sz
                    miss = False
                    inside = True
                    for m in range(3):
                        mx, my, mz, mc = r[4 + 4 * m], r[5 + 4 * m], r[6 + 4 * m], r[7 + 4 * m]
                        if ax * mx + ay * my + az * mz - mc < -TOL and bx * mx + by * my + bz * mz - mc < -TOL:
                            miss = True
                        if not (cx * mx + cy * my + cz * mz - mc > TOL):
                            inside = False
                    if miss:
                        continue
                    if (abs(dq) > 1e-300 and inside and abs(q0) > TOL and abs(q1) > TOL
                            and ((q0 > 0) != (q1 > 0))):
                        state = 1                    # crosses it well inside, end points well off it
                        break
                    state = 2
                if state == 1:
                    break
            out[i] = state

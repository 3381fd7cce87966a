"""Segments that provably miss every occluder, found without Embree.

A room of a few planes (walls, a floor, boxes standing on it) has most of its
segments, element to element, clear of everything but they cost Embree's
full traversal anyway (~130 ns a ray through embreex's single-ray API, ~25 ns
for a ray that misses the scene's box: benchmarks/README.md). So the
occluder triangles are grouped by their plane (`plane_groups`), and a segment
is declared free here when, for every group, it stays outside the group's
slab (the band of offsets its vertices span along its normal, widened by TOL)
or the part of it inside that slab misses the group's bounding box (widened
by TOL). Every group's triangles lie inside both, so such a segment touches
no triangle: Embree's answer for it can only be "free" (TOL is 1e-6 of the
scene's diagonal, ~16 float32 ulps of the local frame and 20 times below the
rays' end offset). Only the rest go to Embree: the answers are Embree's own,
bit for bit (tested), and fewer rays are traced.

Scenes of many planes (a furnished room) would pay more for the groups than
the rays cost: above MAX_GROUPS there is no filter.

RADIOSITY_NO_JIT=1 forces the numpy path (the same decisions, tested).
"""
from __future__ import annotations

import os

import numpy as np

MAX_GROUPS = 48       # more planes than this: every ray goes to Embree
TOL = 1e-6            # local units (the occluders' diagonal is 1)
NORMAL_DIGITS = 4     # planes grouped by their unit normal and offset rounded to 1e-4
_CHUNK = 1 << 16      # segments per numpy batch

try:
    if os.environ.get("RADIOSITY_NO_JIT"):
        raise ImportError("disabled by RADIOSITY_NO_JIT")
    from numba import njit
    AVAILABLE = True
except Exception:            # not installed, or built for another numpy
    AVAILABLE = False


def plane_groups(tri):
    """(G,11) float64 rows [nx, ny, nz, dmin, dmax, lox, loy, loz, hix, hiy, hiz]
    for float32 triangles (m,3,3) in the local frame, grouped by plane (unit
    normal up to sign, offset, both rounded), or None when there are more than
    MAX_GROUPS planes (or none). Bounds are the groups' own vertices' extents,
    widened by TOL."""
    tri = np.asarray(tri, np.float64).reshape(-1, 3, 3)
    if not len(tri):
        return None
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ln = np.linalg.norm(nrm, axis=1)
    nrm = nrm / np.where(ln > 0, ln, 1.0)[:, None]
    # one sign per plane: the first non-zero component positive
    lead = np.argmax(np.abs(nrm) > 1e-6, axis=1)
    sign = np.where(nrm[np.arange(len(nrm)), lead] < 0, -1.0, 1.0)
    nrm *= sign[:, None]
    off = np.einsum("ij,ij->i", nrm, tri.mean(1))
    key = np.round(np.column_stack([nrm, off]), NORMAL_DIGITS)
    key[ln == 0] = np.inf                     # degenerate triangles: one group (a box, no slab to speak of)
    _, g = np.unique(key, axis=0, return_inverse=True)
    g = g.reshape(-1)
    G = int(g.max()) + 1
    if G > MAX_GROUPS:
        return None
    out = np.empty((G, 11))
    for k in range(G):                        # G <= MAX_GROUPS: a short loop
        m = g == k
        n = nrm[m][0] if ln[m][0] > 0 else np.array([1.0, 0.0, 0.0])
        v = tri[m].reshape(-1, 3)
        d = v @ n
        out[k, :3] = n
        out[k, 3], out[k, 4] = d.min() - TOL, d.max() + TOL
        out[k, 5:8], out[k, 8:] = v.min(0) - TOL, v.max(0) + TOL
    return out


def maybe_blocked(groups, o, d, tmax=None):
    """(k,) bool: False where the segment o + t d, t in [0, tmax] (tmax None:
    [0, 1]) provably misses every group's triangles, True where Embree must
    decide. o, d float32 (k,3) in the local frame."""
    k = len(o)
    out = np.empty(k, np.bool_)
    if k == 0:
        return out
    t = np.ones(k, np.float32) if tmax is None else np.asarray(tmax, np.float32)
    if AVAILABLE:
        _maybe_jit(groups, o, d, t, out)
        return out
    for lo in range(0, k, _CHUNK):
        sl = slice(lo, lo + _CHUNK)
        out[sl] = _maybe_numpy(groups, np.asarray(o[sl], np.float64), np.asarray(d[sl], np.float64),
                               np.asarray(t[sl], np.float64))
    return out


def _maybe_numpy(groups, o, d, t):
    """maybe_blocked's arithmetic over a batch (float64), the compiled kernel's reference."""
    e = o + d * t[:, None]
    hit = np.zeros(len(o), bool)
    for g in groups:
        n, lo_s, hi_s, blo, bhi = g[:3], g[3], g[4], g[5:8], g[8:]
        s0, s1 = o @ n, e @ n
        cross = ~((np.maximum(s0, s1) < lo_s) | (np.minimum(s0, s1) > hi_s))
        ds = s1 - s0
        flat = np.abs(ds) <= 1e-300
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = np.where(flat, 0.0, (lo_s - s0) / np.where(flat, 1.0, ds))
            tb = np.where(flat, 1.0, (hi_s - s0) / np.where(flat, 1.0, ds))
        u0 = np.clip(np.minimum(ta, tb), 0.0, 1.0)
        u1 = np.clip(np.maximum(ta, tb), 0.0, 1.0)
        seg = e - o
        p0 = o + u0[:, None] * seg
        p1 = o + u1[:, None] * seg
        box = np.all((np.maximum(p0, p1) >= blo) & (np.minimum(p0, p1) <= bhi), axis=1)
        hit |= cross & box
    return hit


if AVAILABLE:
    @njit(cache=True, nogil=True)
    def _maybe_jit(groups, o, d, t, out):
        G = groups.shape[0]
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
            hit = False
            for k in range(G):
                if (hx < groups[k, 5] or lx > groups[k, 8] or hy < groups[k, 6] or ly > groups[k, 9]
                        or hz < groups[k, 7] or lz > groups[k, 10]):
                    continue
                nx, ny, nz = groups[k, 0], groups[k, 1], groups[k, 2]
                lo_s, hi_s = groups[k, 3], groups[k, 4]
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
                if (max(ax, bx) >= groups[k, 5] and min(ax, bx) <= groups[k, 8]
                        and max(ay, by) >= groups[k, 6] and min(ay, by) <= groups[k, 9]
                        and max(az, bz) >= groups[k, 7] and min(az, bz) <= groups[k, 10]):
                    hit = True
                    break
            out[i] = hit

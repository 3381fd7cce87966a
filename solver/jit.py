"""Compiled pair kernels (numba), used when numba imports; numpy otherwise.

The form-factor matrix spends most of its numpy time outside Embree: the T2
kernel over every pair, the tier masks, and building one float32 ray per
live pair (measured single-threaded on the 5,188-element Cornell box: T2
0.78 s, masks and ray building 0.55 s, Embree 1.25 s). One compiled pass per
block does all three without temporaries. It releases the GIL, so the
visibility pool's two threads run it side by side as they run Embree.

The arithmetic is the same float32 sequence as `geometry.t2_kernel` (no
fastmath, so no reassociation or fused multiply-adds: every pair gets the
same bits however the loop is vectorised), which keeps G exactly symmetric
between a row computed alone and the whole matrix. The two backends agree
to float32 rounding, not bit for bit (tested).

RADIOSITY_NO_JIT=1 in the environment forces the numpy path.
"""
from __future__ import annotations

import os

import numpy as np

try:
    if os.environ.get("RADIOSITY_NO_JIT"):
        raise ImportError("disabled by RADIOSITY_NO_JIT")
    import numba
    from numba import njit
    AVAILABLE = True
    WHY_NOT = ""
except Exception as exc:            # not installed, or built for another numpy
    AVAILABLE = False
    WHY_NOT = f"{type(exc).__name__}: {exc}"


def backend() -> str:
    return f"numba {numba.__version__}" if AVAILABLE else "numpy"


if AVAILABLE:
    _f32 = np.float32

    @njit(nogil=True, cache=True)
    def _p16(f, a, b):
        """`geometry.p16_kernel` for one pair, source = the smaller area (ties: a), float64."""
        if f[13, b] < f[13, a]:
            a, b = b, a
        h = np.sqrt(2.0)
        acc = 0.0
        for i in range(4):
            sgn_i = 1.0 if i < 2 else -1.0
            ki = 6 + 3 * (i % 2)
            dax = h * sgn_i * np.float64(f[ki, a])
            day = h * sgn_i * np.float64(f[ki + 1, a])
            daz = h * sgn_i * np.float64(f[ki + 2, a])
            for j in range(4):
                sgn_j = 1.0 if j < 2 else -1.0
                kj = 6 + 3 * (j % 2)
                rx = np.float64(f[0, b]) - np.float64(f[0, a]) + h * sgn_j * np.float64(f[kj, b]) - dax
                ry = np.float64(f[1, b]) - np.float64(f[1, a]) + h * sgn_j * np.float64(f[kj + 1, b]) - day
                rz = np.float64(f[2, b]) - np.float64(f[2, a]) + h * sgn_j * np.float64(f[kj + 2, b]) - daz
                d2 = rx * rx + ry * ry + rz * rz
                al = rx * f[3, a] + ry * f[4, a] + rz * f[5, a]
                be = -(rx * f[3, b] + ry * f[4, b] + rz * f[5, b])
                if al > 0.0 and be > 0.0:
                    acc += al * be / (np.pi * d2 * d2)
        return acc / 16.0

    @njit(nogil=True, cache=True)
    def classify_pairs(f, rows, cols, rp, near_r2, mid_r2, val, live, mid, near, o, d):
        """T2 value, tier and ray of each pair (rows[r], cols[c]) with rows[r] < cols[c].

        f: (15, n) float32 fields (centroid, normal, s1, s2, q, open area,
        diameter); rp: (n, 3) float32 ray end points. Writes val (R, C)
        float32 (A_a A_b <K>, 0 unless live: T2, or P16 for the mid tier,
        where mid[k] = 1); the flat indices r*C + c of live pairs into live,
        and their rays o -> o + d; the flat indices of near pairs into near.
        Returns (number live, number near).
        """
        inv_pi = _f32(1.0 / np.pi)
        c4, c24, c8, half, one, zero = _f32(4.0), _f32(24.0), _f32(8.0), _f32(0.5), _f32(1.0), _f32(0.0)
        R, C = len(rows), len(cols)
        nl = 0
        nn = 0
        for r in range(R):
            a = rows[r]
            cxa, cya, cza = f[0, a], f[1, a], f[2, a]
            nxa, nya, nza = f[3, a], f[4, a], f[5, a]
            qa, Aa, Da = f[12, a], f[13, a], f[14, a]
            for c in range(C):
                b = cols[c]
                if b <= a:
                    val[r, c] = zero
                    continue
                rx = f[0, b] - cxa
                ry = f[1, b] - cya
                rz = f[2, b] - cza
                nxb, nyb, nzb = f[3, b], f[4, b], f[5, b]
                d2 = rx * rx + ry * ry + rz * rz
                al = rx * nxa + ry * nya + rz * nza
                be = -(rx * nxb + ry * nyb + rz * nzb)
                span = Da + f[14, b]
                span2 = span * span
                if d2 < near_r2 * span2:
                    val[r, c] = zero
                    near[nn] = r * C + c
                    nn += 1
                    continue
                if not (al > zero and be > zero):
                    val[r, c] = zero
                    continue
                inv = one / d2
                ca = -c4 * qa * be
                cb = -c4 * f[12, b] * al
                for k in range(2):
                    sx, sy, sz = f[6 + 3 * k, a], f[7 + 3 * k, a], f[8 + 3 * k, a]
                    ra = rx * sx + ry * sy + rz * sz
                    ga = nxb * sx + nyb * sy + nzb * sz
                    ca = ca + (c24 * ra * ra * inv) * be + c8 * ga * ra
                    sx, sy, sz = f[6 + 3 * k, b], f[7 + 3 * k, b], f[8 + 3 * k, b]
                    rb = -(rx * sx + ry * sy + rz * sz)
                    gb = nxa * sx + nya * sy + nza * sz
                    cb = cb + (c24 * rb * rb * inv) * al + c8 * gb * rb
                v = (al * be + half * (al * ca + be * cb) * inv) * (inv * inv) * inv_pi
                if v < zero:
                    v = zero
                val[r, c] = v * (Aa * f[13, b])
                live[nl] = r * C + c
                mid[nl] = 0
                if d2 < mid_r2 * span2:
                    mid[nl] = 1
                    val[r, c] = _p16(f, a, b) * (Aa * f[13, b])
                for x in range(3):
                    o[nl, x] = rp[a, x]
                    d[nl, x] = rp[b, x] - rp[a, x]
                nl += 1
        return nl, nn

    @njit(nogil=True, cache=True)
    def point_polygons_factor(pts, nrm, poly, weight, out):
        """sum_k weight[p,k] F(pts[p,s] -> poly[p,k]): Lambert's contour formula.

        pts (P,S,3), nrm (P,3), poly (P,K,M,3), weight (P,K), out (P,S);
        float64, the same formula as `geometry.point_polygon_factor`.
        """
        P, S = pts.shape[0], pts.shape[1]
        K, M = poly.shape[1], poly.shape[2]
        u = np.empty((M, 3))
        inv2pi = 1.0 / (2.0 * np.pi)
        for p in range(P):
            nx, ny, nz = nrm[p, 0], nrm[p, 1], nrm[p, 2]
            for s in range(S):
                px, py, pz = pts[p, s, 0], pts[p, s, 1], pts[p, s, 2]
                acc = 0.0
                for k in range(K):
                    for m in range(M):
                        rx, ry, rz = poly[p, k, m, 0] - px, poly[p, k, m, 1] - py, poly[p, k, m, 2] - pz
                        ln = np.sqrt(rx * rx + ry * ry + rz * rz)
                        if ln == 0.0:
                            ln = 1.0
                        u[m, 0], u[m, 1], u[m, 2] = rx / ln, ry / ln, rz / ln
                    tot = 0.0
                    for m in range(M):
                        q = m + 1 if m + 1 < M else 0
                        ux, uy, uz = u[m, 0], u[m, 1], u[m, 2]
                        vx, vy, vz = u[q, 0], u[q, 1], u[q, 2]
                        cx = uy * vz - uz * vy
                        cy = uz * vx - ux * vz
                        cz = ux * vy - uy * vx
                        sn = np.sqrt(cx * cx + cy * cy + cz * cz)
                        if sn > 0.0:
                            tot += (cx * nx + cy * ny + cz * nz) / sn * np.arctan2(sn, ux * vx + uy * vy + uz * vz)
                    acc += weight[p, k] * abs(tot) * inv2pi
                out[p, s] = acc

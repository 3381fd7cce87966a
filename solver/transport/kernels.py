"""Compiled pair kernels (numba), used when numba imports; numpy otherwise.

The form-factor matrix spends most of its numpy time outside Embree: the T2
kernel over every pair, the tier masks, and building one float32 ray per
live pair (profiles of both paths: benchmarks/README.md, "Form factors").
One compiled pass per block does all three without temporaries. It releases the GIL, so the
visibility pool's two threads run it side by side as they run Embree.

The arithmetic is the same float32 sequence as `analytic.t2_kernel` (no
fastmath, so no reassociation or fused multiply-adds: every pair gets the
same bits however the loop is vectorised), which keeps G exactly symmetric
between a row computed alone and the whole matrix. Against the numpy path
the far tier is bit for bit the same; the mid (P16, float64 from the
float32 fields) and near tiers (sums in another order) differ by ~1e-8
relative (tested within 1e-5).

The corners' final gather (corners.py) has its own kernels at the end: the
pairs' factors, their visibility rays and the far probes, built with the same
float64 arithmetic as its numpy path and the same float32 rays as
`Visibility.visible` (tested: every compiled ray is one the numpy path casts).

Kernels are cached on disk (numba's cache=True, next to this file): a
fresh install compiles them once, a new process loads them (both timed in
benchmarks/README.md); `solver.warm_up` does that ahead of the first bake.

RADIOSITY_NO_JIT=1 in the environment forces the numpy path.
"""
from __future__ import annotations

import os

import numpy as np

from .fields import AREA, CX, CY, CZ, DIAM, NX, NY, NZ, Q, S1X, S1Y, S1Z, S2X, S2Y, S2Z

# Near pairs' visibility (nearfield.py): each source point's one ray goes to a
# receiver point drawn from the receiver's level-VIS_LEVEL midpoints by the
# point-to-point kernel cos cos / r^2, at the fixed fraction (0.5 + s VIS_STEP)
# mod 1 for the s-th source point (a Weyl sequence: not tied to where on the
# source the point lies). Cycling over the receiver's points evenly instead
# counted points behind a box face as blocked and let far, hidden parts of a
# large receiver weigh as much as the part next to the source.
# (The compiled kernels take both as constants when they are compiled: setting
# the attributes at run time changes the numpy path only.)
VIS_LEVEL = 4
VIS_STEP = 0.6180339887498949

try:
    if os.environ.get("RADIOSITY_NO_JIT"):
        raise ImportError("disabled by RADIOSITY_NO_JIT")
    import numba
    from numba import njit
    AVAILABLE = True
    WHY_NOT = REASON = ""
except Exception as exc:            # not installed, or built for another numpy
    AVAILABLE = False
    WHY_NOT = f"{type(exc).__name__}: {exc}"
    # For people (panel, report, CLI): "numba not installed", numba's own "Numba needs NumPy 2.3
    # or less. Got NumPy 2.5.", "disabled by RADIOSITY_NO_JIT".
    REASON = f"{exc.name} not installed" if isinstance(exc, ModuleNotFoundError) and exc.name else str(exc) or WHY_NOT


def backend() -> str:
    return f"numba {numba.__version__}" if AVAILABLE else "numpy"


def status() -> str:
    """One line: whether the compiled kernels are in use, and why not."""
    return f"compiled kernels (numba {numba.__version__})" if AVAILABLE else f"numpy, no compiled kernels: {REASON}"


def cache_by_module(file, name):
    """Points numba's on-disk cache at module `name`'s own directory for the
    kernels decorated next (the directory is fixed when a kernel is decorated),
    and returns the setting to put back after them. Call only when AVAILABLE.
    numba keys its cache by source file, but a cached kernel rebuilds its
    globals by module name: the same file imported as
    `interleaved_radiosity.solver.transport.kernels` (the venv, the CLI) and as
    `bl_ext.<repo>.interleaved_radiosity.solver.transport.kernels` (an installed
    extension) would load each other's entries and fail with "No module named
    ..." where only one name imports. The directory is under NUMBA_CACHE_DIR if
    the user set one, else next to `file`."""
    before = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = os.path.join(
        before or os.path.join(os.path.dirname(os.path.abspath(file)), "__pycache__", "numba"), name)
    return before


if AVAILABLE:
    _f32 = np.float32
    _cache_dir_before = cache_by_module(__file__, __name__)

    @njit(nogil=True, cache=True)
    def _p16(f, a, b):
        """`analytic.p16_kernel` for one pair, source = the smaller area (ties: a), float64."""
        if f[AREA, b] < f[AREA, a]:
            a, b = b, a
        h = np.sqrt(2.0)
        acc = 0.0
        for i in range(4):
            sgn_i = 1.0 if i < 2 else -1.0
            ki = S1X + 3 * (i % 2)
            dax = h * sgn_i * np.float64(f[ki, a])
            day = h * sgn_i * np.float64(f[ki + 1, a])
            daz = h * sgn_i * np.float64(f[ki + 2, a])
            for j in range(4):
                sgn_j = 1.0 if j < 2 else -1.0
                kj = S1X + 3 * (j % 2)
                rx = np.float64(f[CX, b]) - np.float64(f[CX, a]) + h * sgn_j * np.float64(f[kj, b]) - dax
                ry = np.float64(f[CY, b]) - np.float64(f[CY, a]) + h * sgn_j * np.float64(f[kj + 1, b]) - day
                rz = np.float64(f[CZ, b]) - np.float64(f[CZ, a]) + h * sgn_j * np.float64(f[kj + 2, b]) - daz
                d2 = rx * rx + ry * ry + rz * rz
                al = rx * f[NX, a] + ry * f[NY, a] + rz * f[NZ, a]
                be = -(rx * f[NX, b] + ry * f[NY, b] + rz * f[NZ, b])
                if al > 0.0 and be > 0.0:
                    acc += al * be / (np.pi * d2 * d2)
        return acc / 16.0

    @njit(nogil=True, cache=True, error_model="numpy")
    def _t2_row(f, a, c0, C, near_r2, mid_r2, out, code):
        """T2 of pairs (a, c0 + c), c < C, all with c0 > a, into out (times A_a A_b); tier into code.

        Branch-free over 1-D slices so that LLVM vectorises it (8 pairs an
        AVX2 instruction; written with 2-D indexing and branches it was an
        order of magnitude slower: see benchmarks/README.md). code: 0 no contribution (facing away), 1 far,
        2 mid, 3 near. Same float32 operation sequence as `analytic.t2_kernel`.
        """
        inv_pi = _f32(1.0 / np.pi)
        c4, c24, c8, half, one, zero = _f32(4.0), _f32(24.0), _f32(8.0), _f32(0.5), _f32(1.0), _f32(0.0)
        cxa, cya, cza = f[CX, a], f[CY, a], f[CZ, a]
        nxa, nya, nza = f[NX, a], f[NY, a], f[NZ, a]
        s1xa, s1ya, s1za, s2xa, s2ya, s2za = f[S1X, a], f[S1Y, a], f[S1Z, a], f[S2X, a], f[S2Y, a], f[S2Z, a]
        qa, Aa, Da = f[Q, a], f[AREA, a], f[DIAM, a]
        e = c0 + C
        X, Y, Z = f[CX, c0:e], f[CY, c0:e], f[CZ, c0:e]
        NX_, NY_, NZ_ = f[NX, c0:e], f[NY, c0:e], f[NZ, c0:e]
        S1X_, S1Y_, S1Z_ = f[S1X, c0:e], f[S1Y, c0:e], f[S1Z, c0:e]
        S2X_, S2Y_, S2Z_ = f[S2X, c0:e], f[S2Y, c0:e], f[S2Z, c0:e]
        Q_, A_, D_ = f[Q, c0:e], f[AREA, c0:e], f[DIAM, c0:e]
        for c in range(C):
            rx = X[c] - cxa
            ry = Y[c] - cya
            rz = Z[c] - cza
            nxb, nyb, nzb = NX_[c], NY_[c], NZ_[c]
            d2 = rx * rx + ry * ry + rz * rz
            al = rx * nxa + ry * nya + rz * nza
            be = -(rx * nxb + ry * nyb + rz * nzb)
            span = Da + D_[c]
            span2 = span * span
            inv = one / d2
            ca = -c4 * qa * be
            cb = -c4 * Q_[c] * al
            ra = rx * s1xa + ry * s1ya + rz * s1za
            ga = nxb * s1xa + nyb * s1ya + nzb * s1za
            ca = ca + (c24 * ra * ra * inv) * be + c8 * ga * ra
            rb = -(rx * S1X_[c] + ry * S1Y_[c] + rz * S1Z_[c])
            gb = nxa * S1X_[c] + nya * S1Y_[c] + nza * S1Z_[c]
            cb = cb + (c24 * rb * rb * inv) * al + c8 * gb * rb
            ra = rx * s2xa + ry * s2ya + rz * s2za
            ga = nxb * s2xa + nyb * s2ya + nzb * s2za
            ca = ca + (c24 * ra * ra * inv) * be + c8 * ga * ra
            rb = -(rx * S2X_[c] + ry * S2Y_[c] + rz * S2Z_[c])
            gb = nxa * S2X_[c] + nya * S2Y_[c] + nza * S2Z_[c]
            cb = cb + (c24 * rb * rb * inv) * al + c8 * gb * rb
            v = (al * be + half * (al * ca + be * cb) * inv) * (inv * inv) * inv_pi
            v = max(v, zero) * (Aa * A_[c])
            is_near = d2 < near_r2 * span2
            live = (al > zero) and (be > zero) and not is_near
            out[c] = v if live else zero
            tier = _f32(3.0) if is_near else (_f32(2.0) if d2 < mid_r2 * span2 else one)
            code[c] = tier if (live or is_near) else zero

    @njit(nogil=True, cache=True)
    def classify_pairs(f, rows, c0, C, rp, near_r2, mid_r2, val, live, mid, near, o, d,
                       emit, sig, em_k, oe, de):
        """T2 value, tier and ray of each pair (rows[r], c0 + c) with rows[r] < c0 + c.

        f: (15, n) float32 fields (centroid, normal, s1, s2, q, open area,
        diameter); rp: (n, 3) float32 ray end points. Writes val (R, C)
        float32 (A_a A_b <K>, 0 unless live: T2, or P16 for the mid tier,
        where mid[k] = 1); the flat indices r*C + c of live pairs into live,
        and their rays o -> o + d; the flat indices of near pairs into near.
        A live pair with an emitter (emit[a] or emit[b]) also gets 4 rays
        between the sigma points sig (n,4,3) of both (as
        `FormFactors._fraction_free`): em_k[j] is its index among the live
        pairs, oe/de[4j:4j+4] its rays.
        Returns (number live, number near, number of emitter pairs).
        """
        R = len(rows)
        code = np.zeros(C, np.float32)
        vrow = np.zeros(C, np.float32)      # contiguous: the T2 loop vectorises
        nl = 0
        nn = 0
        ne = 0
        for r in range(R):
            a = rows[r]
            skip = min(C, max(0, a + 1 - c0))      # pairs with b <= a: not canonical here
            for c in range(skip):
                vrow[c] = 0
                code[c] = 0
            _t2_row(f, a, c0 + skip, C - skip, near_r2, mid_r2, vrow[skip:], code[skip:])
            val[r, :] = vrow
            for c in range(skip, C):
                k = int(code[c])
                if k == 0:
                    continue
                if k == 3:
                    near[nn] = r * C + c
                    nn += 1
                    continue
                b = c0 + c
                live[nl] = r * C + c
                mid[nl] = 0
                if k == 2:
                    mid[nl] = 1
                    val[r, c] = _p16(f, a, b) * (f[AREA, a] * f[AREA, b])
                for x in range(3):
                    o[nl, x] = rp[a, x]
                    d[nl, x] = rp[b, x] - rp[a, x]
                if emit[a] or emit[b]:
                    em_k[ne] = nl
                    for k in range(4):
                        q = (k + 1) % 4    # shifted: not mirror images
                        for x in range(3):
                            oe[4 * ne + k, x] = sig[a, k, x]
                            de[4 * ne + k, x] = sig[b, q, x] - sig[a, k, x]
                    ne += 1
                nl += 1
        return nl, nn, ne

    @njit(nogil=True, cache=True)
    def apply_visibility(val, live, free, em_k, free_e, valid_e):
        """val.flat[live[k]] *= visible fraction; emitter pairs average their centre
        ray and those of their 4 sigma rays that join points in front of each
        other (valid_e 1, else 0)."""
        C = val.shape[1]
        for j in range(len(em_k)):
            k = em_k[j]
            s = np.float64(free[k])
            cnt = 1.0
            for m in range(4):
                s += valid_e[4 * j + m] * free_e[4 * j + m]
                cnt += valid_e[4 * j + m]
            free[k] = s / cnt
        for k in range(len(live)):
            r, c = divmod(live[k], C)
            val[r, c] *= free[k]

    @njit(nogil=True, cache=True)
    def mirror_tiles(G, t0, t1, T, sums):
        """Lower triangle from the upper one, for tile rows t0 <= bi < t1 of size T.

        Adds each pair to sums[i] and sums[j] (float64) on the way: the row
        sums come for free while the matrix passes through the cache.

        Square tiles keep each pass inside a few hundred pages: row by row,
        the transpose touched a new page per element and TLB misses
        dominated (see benchmarks/README.md). Tile rows write
        disjoint columns of the lower triangle, so threads can share G.
        """
        n = G.shape[0]
        for bi in range(t0, t1):
            i0 = bi * T
            i1 = min(n, i0 + T)
            for j0 in range(i0, n, T):
                j1 = min(n, j0 + T)
                for i in range(i0, i1):
                    acc = 0.0
                    for j in range(max(j0, i + 1), j1):
                        v = G[i, j]
                        G[j, i] = v
                        acc += v
                        sums[j] += v
                    sums[i] += acc

    @njit(nogil=True, cache=True)
    def _bary(L):
        """Barycentric (b1, b2) of the L^2 midpoints of `analytic.subtriangle_points`."""
        out = np.empty((L * L, 2))
        m = 0
        for i in range(L):
            for j in range(L - i):
                out[m, 0], out[m, 1] = (i + 1.0 / 3) / L, (j + 1.0 / 3) / L
                m += 1
                if i + j < L - 1:
                    out[m, 0], out[m, 1] = (i + 2.0 / 3) / L, (j + 2.0 / 3) / L
                    m += 1
        return out

    @njit(nogil=True, cache=True, inline="always")   # inlined: a third faster in the corners' pairs
    def _contour(px, py, pz, nx, ny, nz, poly, weight, p, u):
        """sum_k weight[p,k] F(point -> poly[p,k]): Lambert's contour formula, as
        `analytic.point_polygon_factor` (float64; u: (M,3) scratch)."""
        K, M = poly.shape[1], poly.shape[2]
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
            acc += weight[p, k] * abs(tot) / (2.0 * np.pi)
        return acc

    @njit(nogil=True, cache=True)
    def point_polygons_factor(pts, nrm, poly, weight, out):
        """out[p,s] = sum_k weight[p,k] F(pts[p,s] -> poly[p,k]) (`_contour` per point).

        pts (P,S,3), nrm (P,3), poly (P,K,M,3), weight (P,K), out (P,S).
        """
        u = np.empty((poly.shape[2], 3))
        for p in range(pts.shape[0]):
            for s in range(pts.shape[1]):
                out[p, s] = _contour(pts[p, s, 0], pts[p, s, 1], pts[p, s, 2],
                                     nrm[p, 0], nrm[p, 1], nrm[p, 2], poly, weight, p, u)

    @njit(nogil=True, cache=True)
    def level_sum(tris, tri_w, nrm, poly, weight, L, out):
        """out[p] = sum over the level-L midpoints s of the source triangles of w_s F(s -> receiver).

        tris (P,T,3,3) source triangles with weights tri_w (P,T), nrm (P,3);
        poly/weight the clipped receiver as in point_polygons_factor. The
        points are those of `analytic.subtriangle_points` (L^2 per triangle,
        weight area / L^2), generated here instead of stored: the level-2L
        partner of the Richardson step needs only this sum.
        """
        P, T = tris.shape[0], tris.shape[1]
        u = np.empty((poly.shape[2], 3))
        nb = L * L
        bary = _bary(L)
        for p in range(P):
            acc = 0.0
            for t in range(T):
                tw = tri_w[p, t]
                if tw == 0.0:
                    continue
                ax, ay, az = tris[p, t, 0, 0], tris[p, t, 0, 1], tris[p, t, 0, 2]
                ex, ey, ez = tris[p, t, 1, 0] - ax, tris[p, t, 1, 1] - ay, tris[p, t, 1, 2] - az
                gx, gy, gz = tris[p, t, 2, 0] - ax, tris[p, t, 2, 1] - ay, tris[p, t, 2, 2] - az
                cx, cy, cz = ey * gz - ez * gy, ez * gx - ex * gz, ex * gy - ey * gx
                w = 0.5 * np.sqrt(cx * cx + cy * cy + cz * cz) / nb * tw
                for s in range(nb):
                    b1, b2 = bary[s, 0], bary[s, 1]
                    px, py, pz = ax + b1 * ex + b2 * gx, ay + b1 * ey + b2 * gy, az + b1 * ez + b2 * gz
                    acc += w * _contour(px, py, pz, nrm[p, 0], nrm[p, 1], nrm[p, 2], poly, weight, p, u)
            out[p] = acc

    @njit(nogil=True, cache=True)
    def _vis_draw(s):
        return (0.5 + s * VIS_STEP) % 1.0

    @njit(nogil=True, cache=True)
    def near_points(tris_s, tw_s, n_s, poly, pw, tris_r, tw_r, n_r, L, eps, f, w, v, o, d, t, ray_of):
        """The level-L source points of near pairs: factors, weights and visibility rays.

        Per pair p and source point s (2 L^2 of them, triangle by triangle):
        f[p,s] the point-to-receiver factor (`_contour`), w[p,s] its weight
        (area / L^2 x triangle weight). Live points (f, w > 0) get a ray to a
        receiver point (one of the receiver's level-max(L, VIS_LEVEL)
        midpoints, real triangles only, drawn by the point-to-point kernel:
        `nearfield.vis_targets`), both ends eps off their surfaces, as
        `nearfield._quadrature` builds them for `Visibility.visible`; v[p,s]
        is 1 where the two ends are closer than 2 eps (no ray needed), else 0
        until the ray's answer is filled in. Returns the number of rays.
        """
        P = tris_s.shape[0]
        bs = _bary(L)
        Lr = max(L, VIS_LEVEL)
        br = _bary(Lr)
        nb, nr = L * L, Lr * Lr
        S = 2 * nb
        u = np.empty((poly.shape[2], 3))
        real = np.empty(2, np.int64)
        cand = np.empty((2 * nr, 3))
        cw = np.empty(2 * nr)
        cum = np.empty(2 * nr)
        k = 0
        for p in range(P):
            nreal = 0
            for q in range(2):
                if tw_r[p, q] > 0:
                    real[nreal] = q
                    nreal += 1
            # the ray targets' candidates: the receiver's level-Lr midpoints, real triangles only
            nc = 0
            for q in range(nreal):
                rt = real[q]
                qx0, qy0, qz0 = tris_r[p, rt, 0, 0], tris_r[p, rt, 0, 1], tris_r[p, rt, 0, 2]
                ex, ey, ez = tris_r[p, rt, 1, 0] - qx0, tris_r[p, rt, 1, 1] - qy0, tris_r[p, rt, 1, 2] - qz0
                gx, gy, gz = tris_r[p, rt, 2, 0] - qx0, tris_r[p, rt, 2, 1] - qy0, tris_r[p, rt, 2, 2] - qz0
                cx, cy, cz = ey * gz - ez * gy, ez * gx - ex * gz, ex * gy - ey * gx
                a = 0.5 * np.sqrt(cx * cx + cy * cy + cz * cz) / nr * tw_r[p, rt]
                for rb in range(nr):
                    cand[nc, 0] = qx0 + br[rb, 0] * ex + br[rb, 1] * gx
                    cand[nc, 1] = qy0 + br[rb, 0] * ey + br[rb, 1] * gy
                    cand[nc, 2] = qz0 + br[rb, 0] * ez + br[rb, 1] * gz
                    cw[nc] = a
                    nc += 1
            for s in range(S):
                tri, b = s // nb, s % nb
                ax, ay, az = tris_s[p, tri, 0, 0], tris_s[p, tri, 0, 1], tris_s[p, tri, 0, 2]
                ex, ey, ez = tris_s[p, tri, 1, 0] - ax, tris_s[p, tri, 1, 1] - ay, tris_s[p, tri, 1, 2] - az
                gx, gy, gz = tris_s[p, tri, 2, 0] - ax, tris_s[p, tri, 2, 1] - ay, tris_s[p, tri, 2, 2] - az
                cx, cy, cz = ey * gz - ez * gy, ez * gx - ex * gz, ex * gy - ey * gx
                ww = 0.5 * np.sqrt(cx * cx + cy * cy + cz * cz) / nb * tw_s[p, tri]
                px = ax + bs[b, 0] * ex + bs[b, 1] * gx
                py = ay + bs[b, 0] * ey + bs[b, 1] * gy
                pz = az + bs[b, 0] * ez + bs[b, 1] * gz
                ff = _contour(px, py, pz, n_s[p, 0], n_s[p, 1], n_s[p, 2], poly, pw, p, u)
                f[p, s] = ff
                w[p, s] = ww
                v[p, s] = 0.0
                if not (ff > 0 and ww > 0) or nreal == 0:
                    continue
                # the target drawn by the point-to-point kernel cos cos / r^2 over
                # the candidates (one fixed draw per source point): its visibility
                # is then the point's visible share in expectation
                tot = 0.0
                for c in range(nc):
                    dx, dy, dz = cand[c, 0] - px, cand[c, 1] - py, cand[c, 2] - pz
                    cs = dx * n_s[p, 0] + dy * n_s[p, 1] + dz * n_s[p, 2]
                    cr = -(dx * n_r[p, 0] + dy * n_r[p, 1] + dz * n_r[p, 2])
                    r2 = dx * dx + dy * dy + dz * dz
                    if cs > 0 and cr > 0 and r2 > 0:
                        tot += cs * cr / (r2 * r2) * cw[c]
                    cum[c] = tot
                j = s % nc
                if tot > 0:
                    x = _vis_draw(s) * tot
                    j = 0
                    while j < nc - 1 and cum[j] <= x:
                        j += 1
                qx, qy, qz = cand[j, 0], cand[j, 1], cand[j, 2]
                ox, oy, oz = px + eps * n_s[p, 0], py + eps * n_s[p, 1], pz + eps * n_s[p, 2]
                dx = qx + eps * n_r[p, 0] - ox
                dy = qy + eps * n_r[p, 1] - oy
                dz = qz + eps * n_r[p, 2] - oz
                dist = np.sqrt(dx * dx + dy * dy + dz * dz)
                if dist <= 2 * eps:
                    v[p, s] = 1.0
                    continue
                o[k, 0], o[k, 1], o[k, 2] = ox, oy, oz
                d[k, 0], d[k, 1], d[k, 2] = dx / dist, dy / dist, dz / dist
                t[k] = dist - eps
                ray_of[k] = p * S + s
                k += 1
        return k

    @njit(nogil=True, cache=True)
    def link_transfer(p, q, coef, centre, W, M, H, Gr):
        """The hierarchy's links both ways (hierarchy/matrix.py `_field`, looped):
        H[r] += h and Gr[r] += g for every link's receiver r, from its source's
        monopole W and dipole M. Float64 throughout, but for the separation
        centre[q] - centre[p], rounded to float32 (hierarchy/links.separations)."""
        C = W.shape[2]
        for l in range(len(p)):
            k = coef[l]
            e0 = np.float64(np.float32(centre[q[l], 0] - centre[p[l], 0]))
            e1 = np.float64(np.float32(centre[q[l], 1] - centre[p[l], 1]))
            e2 = np.float64(np.float32(centre[q[l], 2] - centre[p[l], 2]))
            for way in range(2):
                if way == 0:
                    src, rec, sg = p[l], q[l], 1.0
                else:
                    src, rec, sg = q[l], p[l], -1.0
                d0, d1, d2 = sg * e0, sg * e1, sg * e2
                r2 = d0 * d0 + d1 * d1 + d2 * d2
                i4 = 1.0 / (r2 * r2)
                i6 = i4 / r2
                for c in range(C):
                    w0, w1, w2 = W[src, 0, c], W[src, 1, c], W[src, 2, c]
                    dW = d0 * w0 + d1 * w1 + d2 * w2
                    m0 = M[src, 0, 0, c] * d0 + M[src, 1, 0, c] * d1 + M[src, 2, 0, c] * d2
                    m1 = M[src, 0, 1, c] * d0 + M[src, 1, 1, c] * d1 + M[src, 2, 1, c] * d2
                    m2 = M[src, 0, 2, c] * d0 + M[src, 1, 2, c] * d1 + M[src, 2, 2, c] * d2
                    tr = M[src, 0, 0, c] + M[src, 1, 1, c] + M[src, 2, 2, c]
                    dMd = m0 * d0 + m1 * d1 + m2 * d2
                    a = dW * i4
                    b = 4.0 * dMd * i6
                    H[rec, 0, c] -= k * (d0 * a - ((m0 + d0 * tr) * i4 - d0 * b))
                    H[rec, 1, c] -= k * (d1 * a - ((m1 + d1 * tr) * i4 - d1 * b))
                    H[rec, 2, c] -= k * (d2 * a - ((m2 + d2 * tr) * i4 - d2 * b))
                    e = 4.0 * dW * i6
                    dd = (d0, d1, d2)
                    ww = (w0, w1, w2)
                    for i in range(3):
                        for j in range(3):
                            g = dd[i] * ww[j] * i4 - e * dd[i] * dd[j]
                            if i == j:
                                g += a
                            Gr[rec, i, j, c] -= k * g


    # ------------------------------------------------ the dense matrix's products
    @njit(nogil=True, cache=True, fastmath=True)
    def rows_times3(G, lo, hi, Xt, out):
        """out[i - lo, c] = sum_j G[i, j] Xt[c, j] for lo <= i < hi, c < 3, in float64.

        G (n,n) float32 or float64, Xt (3,n) float64. fastmath lets LLVM
        reassociate the sums (vectorised: 2x the float32 sgemm of a 256-row
        block by 3 columns); the sums are float64 throughout, so within ~1e-15
        of the exact product, where sgemm's float32 sums are ~3e-7 off.
        """
        n = G.shape[1]
        x0, x1, x2 = Xt[0], Xt[1], Xt[2]
        for i in range(lo, hi):
            row = G[i]
            a0, a1, a2 = 0.0, 0.0, 0.0
            for j in range(n):
                g = np.float64(row[j])
                a0 += g * x0[j]
                a1 += g * x1[j]
                a2 += g * x2[j]
            out[i - lo, 0] = a0
            out[i - lo, 1] = a1
            out[i - lo, 2] = a2

    # ------------------------------------------------ grouping (hierarchy/gather.py)
    @njit(nogil=True, cache=True)
    def group_order(keys, start, out):
        """out (int32): indices of `keys` grouped by key, stable (argsort(kind="stable")'s
        order), given start = the groups' offsets (cumsum of bincount, n + 1). A
        counting pass: no int64 argsort result (8 bytes a link) to hold."""
        pos = start[:-1].copy()
        for i in range(len(keys)):
            k = keys[i]
            out[pos[k]] = i
            pos[k] += 1

    numba.config.CACHE_DIR = _cache_dir_before

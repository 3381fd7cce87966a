"""Compiled kernels of the corners' final gather (transport/corners.py), used
when numba imports (kernels.AVAILABLE); corners.py keeps the numpy path.

Same float64 arithmetic as the numpy path, and rays built as
`Visibility.visible` builds them (local frame on the 2^-40 grid, then
float32), so both paths cast the same rays (tests/test_solver_corners_compiled.py).
Cached on disk like kernels.py, each module name in its own cache directory
(kernels.py says why).
"""
from __future__ import annotations

import numpy as np

from .kernels import AVAILABLE, cache_by_module

if AVAILABLE:
    import numba
    from numba import njit

    from .kernels import _contour

    _cache_dir_before = cache_by_module(__file__, __name__)

    _GRID = 2.0 ** 40

    @njit(nogil=True, cache=True, inline="always")
    def _grid(x):
        return np.rint(x * _GRID) / _GRID

    @njit(nogil=True, cache=True, inline="always")
    def _origin(p, n, centre, unit, eps, o):
        """`Visibility.visible`'s float32 ray origin: p (local frame) eps off along n."""
        for c in range(3):
            o[c] = np.float32(_grid(_grid((p[c] - centre[c]) / unit) + eps * _grid(n[c])))

    @njit(nogil=True, cache=True, inline="always")
    def _segment(o, qx, qy, qz, nq, centre, unit, eps, k, ro, rd, rt):
        """The ray from origin o (float32, `_origin`) to q, eps off q's surface along
        nq (a surface point), as `Visibility.visible`; into row k of ro/rd/rt.
        False where the ends are within 2 eps (free, no ray)."""
        e32 = np.float32(eps)
        q = (qx, qy, qz)
        for c in range(3):
            tg = _grid(_grid((q[c] - centre[c]) / unit) + eps * _grid(nq[c]))
            rd[k, c] = np.float32(tg) - o[c]
        dx, dy, dz = rd[k, 0], rd[k, 1], rd[k, 2]
        dist = np.sqrt(dx * dx + dy * dy + dz * dz)
        if not dist > np.float32(2.0) * e32:
            return False
        rd[k, 0], rd[k, 1], rd[k, 2] = dx / dist, dy / dist, dz / dist
        ro[k, 0], ro[k, 1], ro[k, 2] = o[0], o[1], o[2]
        rt[k] = dist - e32
        return True

    @njit(nogil=True, cache=True, inline="always")
    def _clip(p, n, tris, j, rec):
        """`analytic.clip_triangles` of element j's 2 triangles to p's half-space, into rec (1,2,4,3)."""
        d = np.empty(3)
        for t in range(2):
            count = 0
            lone_in, lone_out = -1, -1
            for v in range(3):
                d[v] = (tris[j, t, v, 0] - p[0]) * n[0] + (tris[j, t, v, 1] - p[1]) * n[1] \
                    + (tris[j, t, v, 2] - p[2]) * n[2]
                if d[v] > 0:
                    count += 1
                    if lone_in < 0:
                        lone_in = v
                elif lone_out < 0:
                    lone_out = v
            if count == 3:
                for m in range(4):
                    for c in range(3):
                        rec[0, t, m, c] = tris[j, t, min(m, 2), c]
                continue
            if count == 0:
                for m in range(4):
                    for c in range(3):
                        rec[0, t, m, c] = p[c]
                continue
            s0 = (lone_out + 1) % 3 if count == 2 else lone_in
            ia, ib, ic = s0, (s0 + 1) % 3, (s0 + 2) % 3
            da, db, dc = d[ia], d[ib], d[ic]
            if count == 1:                                  # a inside: a, ab, ca, ca
                s_ab = da / (da - db if da - db != 0 else 1.0)
                s_ca = dc / (dc - da if dc - da != 0 else 1.0)
                for c in range(3):
                    a, b, cc = tris[j, t, ia, c], tris[j, t, ib, c], tris[j, t, ic, c]
                    rec[0, t, 0, c] = a
                    rec[0, t, 1, c] = a + s_ab * (b - a)
                    rec[0, t, 2, c] = cc + s_ca * (a - cc)
                    rec[0, t, 3, c] = rec[0, t, 2, c]
            else:                                           # a, b inside: a, b, bc, ca
                s_bc = db / (db - dc if db - dc != 0 else 1.0)
                s_ca = dc / (dc - da if dc - da != 0 else 1.0)
                for c in range(3):
                    a, b, cc = tris[j, t, ia, c], tris[j, t, ib, c], tris[j, t, ic, c]
                    rec[0, t, 0, c] = a
                    rec[0, t, 1, c] = b
                    rec[0, t, 2, c] = b + s_bc * (cc - b)
                    rec[0, t, 3, c] = cc + s_ca * (a - cc)

    @njit(nogil=True, cache=True, inline="always")
    def _facing(p, n, tris, centroid, normal, j, tol):
        """`corners._point_factors`' test: some of j in front of p, p in front of j."""
        hmax = -np.inf
        for t in range(2):
            for v in range(3):
                h = (tris[j, t, v, 0] - p[0]) * n[0] + (tris[j, t, v, 1] - p[1]) * n[1] \
                    + (tris[j, t, v, 2] - p[2]) * n[2]
                hmax = max(hmax, h)
        behind = (p[0] - centroid[j, 0]) * normal[j, 0] + (p[1] - centroid[j, 1]) * normal[j, 1] \
            + (p[2] - centroid[j, 2]) * normal[j, 2] <= tol
        return hmax > tol and not behind

    @njit(nogil=True, cache=True)
    def corner_factors(p, n, pi, pj, kind, tris, tri_w, centroid, normal, area, tol, far_slots, f, nslot):
        """Unoccluded F(p[pi[m]], pj[m]) of each pair into f, its number of visibility
        targets into nslot (0 where f = 0).

        kind 0 a near element (clipped contour, 8 targets), 1 an emitter near
        the point (clipped contour, 18 targets: `corners._targets`), 2 a far
        emitter (point kernel, far_slots targets: `corners._far_factors`);
        tol: the facing test's tolerance (1e-9 of the scene diagonal).
        """
        rec = np.empty((1, 2, 4, 3))
        rw = np.empty((1, 2))
        u = np.empty((4, 3))
        for m in range(len(pi)):
            i, j = pi[m], pj[m]
            f[m] = 0.0
            nslot[m] = 0
            if kind[m] == 2:
                rx, ry, rz = centroid[j, 0] - p[i, 0], centroid[j, 1] - p[i, 1], centroid[j, 2] - p[i, 2]
                d2 = rx * rx + ry * ry + rz * rz
                d = np.sqrt(d2)
                cp = (rx * n[i, 0] + ry * n[i, 1] + rz * n[i, 2]) / d
                cj = -(rx * normal[j, 0] + ry * normal[j, 1] + rz * normal[j, 2]) / d
                if cp > 0 and cj > 0:
                    f[m] = area[j] * cp * cj / (np.pi * d2)
                if f[m] > 0:
                    nslot[m] = far_slots
                continue
            if not _facing(p[i], n[i], tris, centroid, normal, j, tol):
                continue
            _clip(p[i], n[i], tris, j, rec)
            rw[0, 0], rw[0, 1] = tri_w[j, 0], tri_w[j, 1]
            f[m] = _contour(p[i, 0], p[i, 1], p[i, 2], n[i, 0], n[i, 1], n[i, 2], rec, rw, 0, u)
            if f[m] > 0:
                nslot[m] = 18 if kind[m] == 1 else 8

    @njit(nogil=True, cache=True)
    def corner_rays(p, n, pi, pj, kind, tris, tri_w, centroid, normal, off, nslot, bary, bary_far,
                    centre, unit, eps, w, v, ro, rd, rt, ray_slot):
        """The visibility targets of the pairs with nslot > 0, at slots off[m]...:
        weights w, v = 1 where no ray is needed (ends within 2 eps) else 0; the
        rays (local frame, float32) of the others, ray_slot their slot. `bary`,
        `bary_far`: the subtriangle midpoints (`analytic.subtriangle_points`) on
        emitters near and far. Returns the number of rays."""
        rec = np.empty((1, 2, 4, 3))
        o = np.empty(3, np.float32)
        k = 0
        for m in range(len(pi)):
            if nslot[m] == 0:
                continue
            i, j, s0 = pi[m], pj[m], off[m]
            _origin(p[i], n[i], centre, unit, eps, o)
            if kind[m] == 0:                   # halfway from each clipped polygon's centre to its vertices
                _clip(p[i], n[i], tris, j, rec)
                for t in range(2):
                    cx = (rec[0, t, 0, 0] + rec[0, t, 1, 0] + rec[0, t, 2, 0] + rec[0, t, 3, 0]) / 4
                    cy = (rec[0, t, 0, 1] + rec[0, t, 1, 1] + rec[0, t, 2, 1] + rec[0, t, 3, 1]) / 4
                    cz = (rec[0, t, 0, 2] + rec[0, t, 1, 2] + rec[0, t, 2, 2] + rec[0, t, 3, 2]) / 4
                    ax, ay, az = rec[0, t, 0, 0], rec[0, t, 0, 1], rec[0, t, 0, 2]
                    e1x, e1y, e1z = rec[0, t, 1, 0] - ax, rec[0, t, 1, 1] - ay, rec[0, t, 1, 2] - az
                    e2x, e2y, e2z = rec[0, t, 2, 0] - ax, rec[0, t, 2, 1] - ay, rec[0, t, 2, 2] - az
                    e3x, e3y, e3z = rec[0, t, 3, 0] - ax, rec[0, t, 3, 1] - ay, rec[0, t, 3, 2] - az
                    x = (e1y * e2z - e1z * e2y) + (e2y * e3z - e2z * e3y)
                    y = (e1z * e2x - e1x * e2z) + (e2z * e3x - e2x * e3z)
                    z = (e1x * e2y - e1y * e2x) + (e2x * e3y - e2y * e3x)
                    ww = tri_w[j, t] * (0.5 * np.sqrt(x * x + y * y + z * z))
                    for q in range(4):
                        s = s0 + 4 * t + q
                        w[s] = ww
                        v[s] = 0.0
                        if ww == 0.0:
                            continue
                        if _segment(o, 0.5 * (rec[0, t, q, 0] + cx), 0.5 * (rec[0, t, q, 1] + cy),
                                    0.5 * (rec[0, t, q, 2] + cz), normal[j], centre, unit, eps, k, ro, rd, rt):
                            ray_slot[k] = s
                            k += 1
                        else:
                            v[s] = 1.0
            else:                              # emitters: subtriangle midpoints, the part in front of p
                bb = bary if kind[m] == 1 else bary_far
                L2 = len(bb)
                for t in range(2):
                    t0, t1, t2 = tris[j, t, 0], tris[j, t, 1], tris[j, t, 2]
                    ex, ey, ez = t1[0] - t0[0], t1[1] - t0[1], t1[2] - t0[2]
                    gx, gy, gz = t2[0] - t0[0], t2[1] - t0[1], t2[2] - t0[2]
                    cx, cy, cz = ey * gz - ez * gy, ez * gx - ex * gz, ex * gy - ey * gx
                    ww = 0.5 * np.sqrt(cx * cx + cy * cy + cz * cz) / L2 * tri_w[j, t]
                    for b in range(L2):
                        s = s0 + L2 * t + b
                        b1, b2 = bb[b, 0], bb[b, 1]
                        b0 = 1 - b1 - b2
                        qx = b0 * t0[0] + b1 * t1[0] + b2 * t2[0]
                        qy = b0 * t0[1] + b1 * t1[1] + b2 * t2[1]
                        qz = b0 * t0[2] + b1 * t1[2] + b2 * t2[2]
                        rx, ry, rz = qx - p[i, 0], qy - p[i, 1], qz - p[i, 2]
                        cp = rx * n[i, 0] + ry * n[i, 1] + rz * n[i, 2]
                        w[s] = ww if cp > 0 else 0.0
                        if kind[m] == 2 and cp > 0:    # far: the point kernel at this target
                            cj = -(rx * normal[j, 0] + ry * normal[j, 1] + rz * normal[j, 2])
                            r2 = rx * rx + ry * ry + rz * rz
                            w[s] = ww * cp * cj / (np.pi * r2 * r2) if cj > 0 else 0.0
                        v[s] = 0.0
                        if w[s] == 0.0:
                            continue
                        if _segment(o, qx, qy, qz, normal[j], centre, unit, eps, k, ro, rd, rt):
                            ray_slot[k] = s
                            k += 1
                        else:
                            v[s] = 1.0
        return k

    @njit(nogil=True, cache=True)
    def corner_shares(f, kind, off, nslot, w, v):
        """f[m] *= the weighted free share of its targets; far emitters (kind 2,
        whose weights are the point kernel at each target) f[m] = the free sum."""
        for m in range(len(f)):
            if nslot[m] == 0:
                continue
            s0 = off[m]
            num, den = 0.0, 0.0
            for s in range(s0, s0 + nslot[m]):
                num += v[s] * w[s]
                den += w[s]
            if kind[m] == 2:
                f[m] = num
            else:
                f[m] *= num / den if den > 0 else 0.0

    @njit(nogil=True, cache=True)
    def scatter_rows(out, i, f, B, j):
        """out[i[m]] += f[m] B[j[m]] (np.add.at, in the same order)."""
        for m in range(len(i)):
            for c in range(out.shape[1]):
                out[i[m], c] += f[m] * B[j[m], c]

    @njit(nogil=True, cache=True)
    def far_probes(G, rows, elem, rmax, skip, emit, start, members, top, w):
        """Each element's strongest far sources (`far_field.far_openness`): of row
        G[rows[b]] (element elem[b]; self, the emitters emit (skip[j]) and the
        element's near partners members[start[e]:start[e+1]] left out), the
        top.shape[1] largest factors rounded to 2^-20 of the largest of them
        (ties: the lower index), sorted by index, into top[b] with their rounded
        values w[b]. rmax[b]: the row's largest entry, left-out ones included
        (numpy's max); NaN: found here, in the row's own scan (rather than a
        numpy pass over the whole matrix on one thread, once per block of corners)."""
        nn = G.shape[1]
        k = top.shape[1]
        kv = np.empty(k)
        ki = np.empty(k, np.int64)
        near = np.zeros(nn, np.bool_)        # the element's near partners, marked for the row's pass
        for b in range(len(rows)):
            r, e = rows[b], elem[b]
            for z in range(start[e], start[e + 1]):
                near[members[z]] = True
            if rmax[b] != rmax[b]:
                m = G[r, 0]
                for x in range(1, nn):
                    m = max(m, G[r, x])
                rmax[b] = np.float64(m)
            mx = max(rmax[b], 0.0)
            hit = np.float64(G[r, e]) >= mx
            for x in emit:
                hit = hit or np.float64(G[r, x]) >= mx
            for z in range(start[e], start[e + 1]):
                hit = hit or np.float64(G[r, members[z]]) >= mx
            if hit:                          # the largest is left out: the largest of the rest
                mx = 0.0
                for x in range(nn):
                    if x != e and not skip[x] and not near[x]:
                        mx = max(mx, np.float64(G[r, x]))
            mx = max(mx, 1e-300)
            cnt = 0
            lo = 0                           # position of the smallest key held
            cut = -np.inf                    # below this factor a key cannot beat kv[lo] (margin 0.5)
            for x in range(nn):
                if G[r, x] < cut:
                    continue
                c = 0.0 if (x == e or skip[x] or near[x]) else np.float64(G[r, x])
                key = np.rint(c / mx * 2.0 ** 20) + (nn - x) / (nn + 1.0)
                if cnt < k:
                    kv[cnt], ki[cnt] = key, x
                    cnt += 1
                    if cnt < k:
                        continue
                elif key > kv[lo]:
                    kv[lo], ki[lo] = key, x
                else:
                    continue
                lo = 0
                for y in range(k):
                    if kv[y] < kv[lo]:
                        lo = y
                cut = (kv[lo] - 2.0) * mx / 2.0 ** 20
            order = np.argsort(ki)
            for y in range(k):
                x = ki[order[y]]
                top[b, y] = x
                c = 0.0 if (x == e or skip[x] or near[x]) else np.float64(G[r, x])
                w[b, y] = np.rint(c / mx * 2.0 ** 20)
            for z in range(start[e], start[e + 1]):
                near[members[z]] = False

    @njit(nogil=True, cache=True)
    def probe_rays(p, n, inv, top, w, centroid, normal, centre, unit, eps, v, ro, rd, rt, ray_slot):
        """Rays from each corner to the centroids of its element's probes with w > 0
        (slot i * k + t); v = 1 where no ray is needed. Returns the number of rays."""
        k = top.shape[1]
        o = np.empty(3, np.float32)
        r = 0
        for i in range(len(p)):
            u = inv[i]
            _origin(p[i], n[i], centre, unit, eps, o)
            for t in range(k):
                s = i * k + t
                v[s] = 0.0
                if w[u, t] <= 0:
                    continue
                j = top[u, t]
                if _segment(o, centroid[j, 0], centroid[j, 1], centroid[j, 2], normal[j], centre, unit, eps,
                            r, ro, rd, rt):
                    ray_slot[r] = s
                    r += 1
                else:
                    v[s] = 1.0
        return r

    @njit(nogil=True, cache=True)
    def emitter_kernels(p, n, emit, pick, centroid, normal, area, diameter, B, ratio, kB, ks, near):
        """`corners._many_emitters` per corner: kB[i] = sum over the emitters beyond
        `ratio` of their diameters of the point kernel times B; ks[i, s] the
        kernel of emitter pick[s] (0 within ratio); near[i] how many are within.
        Every corner against every emitter, so the emitters' fields are
        gathered into contiguous arrays first (1.7x on the 50k floor's 648
        emitters; area / pi once an emitter: the kernels' rounding changes,
        1e-16). Not fastmath: the near test must stay emitter_near_pairs' own
        arithmetic, whose count it sizes."""
        M = len(emit)
        ex, ey, ez = np.empty(M), np.empty(M), np.empty(M)
        fx, fy, fz = np.empty(M), np.empty(M), np.empty(M)
        ea, lim2 = np.empty(M), np.empty(M)
        eb = np.zeros((3, M))          # B is (n,3)
        for m in range(M):
            j = emit[m]
            ex[m], ey[m], ez[m] = centroid[j, 0], centroid[j, 1], centroid[j, 2]
            fx[m], fy[m], fz[m] = normal[j, 0], normal[j, 1], normal[j, 2]
            ea[m] = area[j] / np.pi
            lim = ratio * diameter[j]
            lim2[m] = lim * lim
            for c in range(3):
                eb[c, m] = B[j, c]
        kall = np.empty(M)
        for i in range(len(p)):
            px, py, pz = p[i, 0], p[i, 1], p[i, 2]
            nx, ny, nz = n[i, 0], n[i, 1], n[i, 2]
            cnt = 0
            s0, s1, s2 = 0.0, 0.0, 0.0
            for m in range(M):
                rx, ry, rz = ex[m] - px, ey[m] - py, ez[m] - pz
                d2 = rx * rx + ry * ry + rz * rz
                cp = rx * nx + ry * ny + rz * nz
                cj = -(rx * fx[m] + ry * fy[m] + rz * fz[m])
                far = d2 >= lim2[m]
                kk = ea[m] * cp * cj / (d2 * d2) if (cp > 0.0 and cj > 0.0 and far) else 0.0
                cnt += 0 if far else 1
                s0 += kk * eb[0, m]
                s1 += kk * eb[1, m]
                s2 += kk * eb[2, m]
                kall[m] = kk
            kB[i, 0], kB[i, 1], kB[i, 2] = s0, s1, s2
            for s in range(len(pick)):
                ks[i, s] = kall[pick[s]]
            near[i] = cnt

    @njit(nogil=True, cache=True)
    def emitter_near_pairs(p, emit, centroid, diameter, ratio, off, pi, pj):
        """The (corner, emitter) pairs within `ratio` diameters, at off[i]... (emitter_kernels' near:
        the same arithmetic, so the same count; corners with none are not scanned again)."""
        for i in range(len(p)):
            k = off[i]
            if off[i + 1] == k:
                continue
            for m in range(len(emit)):
                j = emit[m]
                rx, ry, rz = centroid[j, 0] - p[i, 0], centroid[j, 1] - p[i, 1], centroid[j, 2] - p[i, 2]
                lim = ratio * diameter[j]
                if rx * rx + ry * ry + rz * rz < lim * lim:
                    pi[k], pj[k] = i, j
                    k += 1

    @njit(nogil=True, cache=True, inline="always")
    def _tri_area(poly, i, j, k):
        """Area x 2 of the triangle of poly[0, 0]'s vertices i, j, k."""
        ux = poly[0, 0, j, 0] - poly[0, 0, i, 0]
        uy = poly[0, 0, j, 1] - poly[0, 0, i, 1]
        uz = poly[0, 0, j, 2] - poly[0, 0, i, 2]
        vx = poly[0, 0, k, 0] - poly[0, 0, i, 0]
        vy = poly[0, 0, k, 1] - poly[0, 0, i, 1]
        vz = poly[0, 0, k, 2] - poly[0, 0, i, 2]
        cx, cy, cz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
        return np.sqrt(cx * cx + cy * cy + cz * cz)

    @njit(nogil=True, cache=True)
    def seen_offsets(p, n, pi, pj, tris, tri_w, centroid, out):
        """out[k] = x - centroid[pj[k]]: element pj[k]'s centroid as point pi[k]
        sees it (near_slope.seen_centroids: each triangle cut in 4 at its edge
        midpoints, clipped to the point's hemisphere as analytic.clip_triangles
        clips, weighted by its contour factor; the clipped polygon's area centroid).
        0 where the point sees none of it."""
        sub = np.empty((4, 3, 3))
        tri = np.empty((3, 3))
        poly = np.empty((1, 1, 4, 3))
        wt = np.ones((1, 1))
        u = np.empty((4, 3))
        d = np.empty(3)
        cc = np.empty(3)
        for k in range(pi.shape[0]):
            i, j = pi[k], pj[k]
            px, py, pz = p[i, 0], p[i, 1], p[i, 2]
            nx, ny, nz = n[i, 0], n[i, 1], n[i, 2]
            ftot, sx, sy, sz = 0.0, 0.0, 0.0, 0.0
            for t in range(2):
                w = tri_w[j, t]
                if w == 0.0:
                    continue
                for c in range(3):
                    a, b, m = tris[j, t, 0, c], tris[j, t, 1, c], tris[j, t, 2, c]
                    ab, bc, ca = 0.5 * (a + b), 0.5 * (b + m), 0.5 * (m + a)
                    sub[0, 0, c], sub[0, 1, c], sub[0, 2, c] = a, ab, ca
                    sub[1, 0, c], sub[1, 1, c], sub[1, 2, c] = ab, b, bc
                    sub[2, 0, c], sub[2, 1, c], sub[2, 2, c] = ca, bc, m
                    sub[3, 0, c], sub[3, 1, c], sub[3, 2, c] = ab, bc, ca
                for q in range(4):
                    cnt = 0
                    for v in range(3):
                        d[v] = (sub[q, v, 0] - px) * nx + (sub[q, v, 1] - py) * ny + (sub[q, v, 2] - pz) * nz
                        if d[v] > 0:
                            cnt += 1
                    if cnt == 0:
                        continue
                    lone_in, lone_out = 0, 0
                    for v in range(2, -1, -1):
                        if d[v] > 0:
                            lone_in = v
                        else:
                            lone_out = v
                    st = (lone_out + 1) % 3 if cnt == 2 else lone_in
                    if cnt == 3:
                        st = 0
                    for v in range(3):
                        for c in range(3):
                            tri[v, c] = sub[q, (st + v) % 3, c]
                    da, db, dc = d[st], d[(st + 1) % 3], d[(st + 2) % 3]
                    for c in range(3):
                        a, b, m = tri[0, c], tri[1, c], tri[2, c]
                        if cnt == 3:
                            poly[0, 0, 0, c], poly[0, 0, 1, c], poly[0, 0, 2, c], poly[0, 0, 3, c] = a, b, m, m
                        elif cnt == 1:
                            ab = a + (da / (da - db if da - db != 0 else 1.0)) * (b - a)
                            ca = m + (dc / (dc - da if dc - da != 0 else 1.0)) * (a - m)
                            poly[0, 0, 0, c], poly[0, 0, 1, c], poly[0, 0, 2, c], poly[0, 0, 3, c] = a, ab, ca, ca
                        else:
                            bc = b + (db / (db - dc if db - dc != 0 else 1.0)) * (m - b)
                            ca = m + (dc / (dc - da if dc - da != 0 else 1.0)) * (a - m)
                            poly[0, 0, 0, c], poly[0, 0, 1, c], poly[0, 0, 2, c], poly[0, 0, 3, c] = a, b, bc, ca
                    f = w * _contour(px, py, pz, nx, ny, nz, poly, wt, 0, u)
                    ftot += f
                    # the area centroid (near_slope._area_centroid: fan from vertex 0)
                    a1 = _tri_area(poly, 0, 1, 2)
                    a2 = _tri_area(poly, 0, 2, 3)
                    tot = a1 + a2
                    for c in range(3):
                        r0, r1, r2, r3 = poly[0, 0, 0, c], poly[0, 0, 1, c], poly[0, 0, 2, c], poly[0, 0, 3, c]
                        if tot > 0:
                            cc[c] = (a1 * (r0 + r1 + r2) + a2 * (r0 + r2 + r3)) / (3 * tot)
                        else:
                            cc[c] = 0.25 * (r0 + r1 + r2 + r3)
                    sx += f * cc[0]
                    sy += f * cc[1]
                    sz += f * cc[2]
            if ftot > 0:
                out[k, 0] = sx / ftot - centroid[j, 0]
                out[k, 1] = sy / ftot - centroid[j, 1]
                out[k, 2] = sz / ftot - centroid[j, 2]
            else:
                out[k, 0], out[k, 1], out[k, 2] = 0.0, 0.0, 0.0

    numba.config.CACHE_DIR = _cache_dir_before

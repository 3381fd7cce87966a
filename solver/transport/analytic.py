"""Analytic kernels: point-to-polygon form factors (Lambert's contour formula).

The factor from a differential area at p (normal n) to a polygon is
    F = 1/(2 pi) * sum_edges  n . (u_k x u_k+1)/|u_k x u_k+1| * angle(u_k, u_k+1)
with u_k the unit vectors from p to the vertices. It is exact for any polygon
entirely in front of p; triangles that cross p's tangent plane are clipped
to it first, so partly hidden receivers are counted correctly.
"""
from __future__ import annotations

import numpy as np


def clip_triangles(p, n, tri):
    """Clip triangles to the half-space (x - p).n >= 0.

    p, n: (...,3); tri: (...,3,3). Returns (...,4,3) polygons (a triangle
    repeats its last vertex; an empty result collapses onto p).
    """
    d = np.einsum("...kj,...j->...k", tri - p[..., None, :], n)
    inside = d > 0
    count = inside.sum(-1)
    # roll so that vertex 0 is the odd one out: the lone inside vertex
    # (count 1) or the one after the lone outside vertex (count 2)
    lone_in = np.argmax(inside, axis=-1)
    lone_out = np.argmax(~inside, axis=-1)
    start = np.where(count == 2, (lone_out + 1) % 3, lone_in)
    idx = (start[..., None] + np.arange(3)) % 3
    t = np.take_along_axis(tri, idx[..., None], axis=-2)
    dd = np.take_along_axis(d, idx, axis=-1)
    a, b, c = t[..., 0, :], t[..., 1, :], t[..., 2, :]
    da, db, dc = dd[..., 0:1], dd[..., 1:2], dd[..., 2:3]

    def cut(x, dx, y, dy):
        s = dx / np.where(dx - dy == 0, 1, dx - dy)
        return x + s * (y - x)

    out = np.empty(tri.shape[:-2] + (4, 3))
    full = count == 3
    out[full] = np.concatenate([tri[full], tri[full][..., 2:3, :]], axis=-2)
    one = count == 1  # a inside: a, ab, ca
    if one.any():
        ab = cut(a[one], da[one], b[one], db[one])
        ca = cut(c[one], dc[one], a[one], da[one])
        out[one] = np.stack([a[one], ab, ca, ca], axis=-2)
    two = count == 2  # a, b inside, c outside: a, b, bc, ca
    if two.any():
        bc = cut(b[two], db[two], c[two], dc[two])
        ca = cut(c[two], dc[two], a[two], da[two])
        out[two] = np.stack([a[two], b[two], bc, ca], axis=-2)
    none = count == 0
    if none.any():
        out[none] = np.broadcast_to(p[..., None, :], out.shape)[none]
    return out


def point_polygon_factor(p, n, poly):
    """Unoccluded form factor from a point (normal n) to polygons (...,m,3)."""
    r = poly - p[..., None, :]
    length = np.linalg.norm(r, axis=-1, keepdims=True)
    u = r / np.where(length > 0, length, 1)
    v = np.roll(u, -1, axis=-2)
    cr = np.cross(u, v)
    s = np.linalg.norm(cr, axis=-1)
    ang = np.arctan2(s, np.einsum("...j,...j->...", u, v))
    proj = np.einsum("...kj,...j->...k", cr, n)
    contrib = np.where(s > 0, proj / np.where(s > 0, s, 1) * ang, 0.0)
    return np.abs(contrib.sum(-1)) / (2 * np.pi)


def point_triangles_factor(p, n, tri):
    """Form factor from points to triangles, clipped to p's hemisphere."""
    return point_polygon_factor(p, n, clip_triangles(p, n, tri))


def subtriangle_points(tri, level):
    """Centroids and areas of a level x level barycentric split of triangles.

    tri: (...,3,3) -> points (..., level^2, 3), weights (..., level^2) that sum
    to each triangle's area.
    """
    L = int(level)
    bary = []
    for i in range(L):
        for j in range(L - i):
            bary.append(((i + 1 / 3), (j + 1 / 3)))          # upward triangle
            if i + j < L - 1:
                bary.append(((i + 2 / 3), (j + 2 / 3)))      # downward triangle
    bary = np.asarray(bary) / L
    w = np.stack([1 - bary[:, 0] - bary[:, 1], bary[:, 0], bary[:, 1]], axis=1)  # (L^2,3)
    pts = np.einsum("sk,...kj->...sj", w, tri)
    area = 0.5 * np.linalg.norm(np.cross(tri[..., 1, :] - tri[..., 0, :], tri[..., 2, :] - tri[..., 0, :]), axis=-1)
    weights = np.broadcast_to(area[..., None] / (L * L), pts.shape[:-1])
    return pts, weights


# ---------------------------------------------------------------- far field
# Tiered kernels for element pairs that are not in contact. Measured on a
# 3,322-element Cornell box against a Richardson-extrapolated 6/12-level
# quadrature (G-weighted relative error | bias), by distance ratio
# d / (diam_i + diam_j):
#   ratio     point kernel       T2 (below)          C4 (below)
#   [1.5,2)   1.2e-2 | +7e-3     8.7e-4 | -5.5e-4    1.2e-4 | +1.4e-5
#   [2,3)     6.3e-3 | +1e-3     4.7e-4 | -3.6e-4    3.6e-5 | +6e-6
#   [3,4)     3.4e-3 | +5e-4     1.8e-4 | -1.6e-4    1.0e-5 | +5e-7
#   [4,6)     1.6e-3 | +6e-4     6.2e-5 | -5.6e-5    2.4e-6 | +3e-7
#   [8,12)    5.1e-4 | +4e-4     5.9e-6 | -4.7e-6
# T2's bias is negative (row sums approach 1 from below, never above).


# In-plane eigenvalues closer than this (relative) are one double eigenvalue.
ISOTROPIC_GAP = 1e-6
# s1's components along u and w equal to this (relative) are a tie, decided for u.
AXIS_TIE = 1e-6


def sigma_vectors(tris, tri_weight, centroid, area):
    """(n,2,3) in-plane vectors s_k with sum_k s_k s_k^T = the element's covariance.

    The second moment of a triangle about the origin is
    A/12 (sum_k v_k v_k^T + S S^T), S = sum_k v_k; principal axes scaled by
    their standard deviations make the sigma points of a degree-3 rule.
    """
    n = len(area)
    M = np.zeros((n, 3, 3))
    for k in range(tris.shape[1]):
        v = tris[:, k] - centroid[:, None, :]
        a = 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1) * tri_weight[:, k]
        S = v.sum(1)
        M += (a / 12)[:, None, None] * (np.einsum("nki,nkj->nij", v, v) + np.einsum("ni,nj->nij", S, S))
    C = M / area[:, None, None]
    ev, vec = np.linalg.eigh(C)
    s1 = vec[:, :, 2] * np.sqrt(np.maximum(ev[:, 2], 0))[:, None]
    s2 = vec[:, :, 1] * np.sqrt(np.maximum(ev[:, 1], 0))[:, None]
    # The eigenvectors' signs, and for a (near) isotropic element (a square
    # cell: a double eigenvalue) the axes themselves, are whatever LAPACK's
    # rounding makes them, and so change with the scene's scale: the sigma
    # points then turned 45 degrees between a box at 1 m and at 1 mm, and a
    # ray between them flipped (issue 12). Made canonical from the element's
    # own geometry: u along its first edge, w = n x u.
    e0 = tris[:, 0, 1] - tris[:, 0, 0]
    nrm = np.cross(e0, tris[:, 0, 2] - tris[:, 0, 0])
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1), 1e-300)[:, None]
    u = e0 - np.einsum("ij,ij->i", e0, nrm)[:, None] * nrm
    u /= np.maximum(np.linalg.norm(u, axis=1), 1e-300)[:, None]
    w = np.cross(nrm, u)
    iso = (ev[:, 2] - ev[:, 1]) <= ISOTROPIC_GAP * np.maximum(ev[:, 2], 1e-300)
    if iso.any():
        # any square root of C will do: the Cholesky factor in the (u, w) basis
        Cu = np.einsum("ni,nij,nj->n", u[iso], C[iso], u[iso])
        Cuw = np.einsum("ni,nij,nj->n", u[iso], C[iso], w[iso])
        Cw = np.einsum("ni,nij,nj->n", w[iso], C[iso], w[iso])
        a = np.sqrt(np.maximum(Cu, 0))
        b = np.where(a > 0, Cuw / np.where(a > 0, a, 1), 0.0)
        c = np.sqrt(np.maximum(Cw - b * b, 0))
        s1[iso] = a[:, None] * u[iso] + b[:, None] * w[iso]
        s2[iso] = c[:, None] * w[iso]
    su, sw = np.einsum("ij,ij->i", s1, u), np.einsum("ij,ij->i", s1, w)
    # against the axis s1 is nearer to; at 45 degrees (a right isosceles triangle's
    # long axis, to a leg) a tie goes to u: compared exactly, rounding decided it and
    # the sigma points turned 180 degrees with the scale (test_solver_scale.py)
    nearer_u = np.abs(su) >= (1.0 - AXIS_TIE) * np.abs(sw)
    flip1 = np.where(nearer_u, su, sw) < 0
    s1[flip1] *= -1
    flip2 = np.einsum("ij,ij->i", np.cross(s1, s2), nrm) < 0
    s2[flip2] *= -1
    return np.stack([s1, s2], axis=1)


def t2_kernel(r, na, nb, sa, sb, qa, qb):
    """Point kernel plus its second-order (covariance) correction, elementwise.

    r: tuple of 3 arrays c_b - c_a; na, nb: tuples of 3 (normals); sa, sb:
    tuples of 2 sigma vectors, each a tuple of 3; qa, qb: sum |s_k|^2. All
    broadcastable, any float dtype. Returns <K> over both elements (multiply
    by A_a A_b), 0 where the centroids face away. Exact up to degree 3 of the
    kernel's Taylor expansion: the error falls as (diam/d)^4. Written as
    plain elementwise ufuncs in a fixed order so that the pair (a, b) gives
    bit-identical values whatever the array shapes (exact reciprocity).
    """
    rx, ry, rz = r
    d2 = rx * rx + ry * ry + rz * rz
    al = rx * na[0] + ry * na[1] + rz * na[2]
    be = -(rx * nb[0] + ry * nb[1] + rz * nb[2])
    inv = 1.0 / d2
    ca = -4.0 * qa * be
    cb = -4.0 * qb * al
    for k in range(2):
        s = sa[k]
        ra = rx * s[0] + ry * s[1] + rz * s[2]
        ga = nb[0] * s[0] + nb[1] * s[1] + nb[2] * s[2]
        ca = ca + (24.0 * ra * ra * inv) * be + 8.0 * ga * ra
        s = sb[k]
        rb = -(rx * s[0] + ry * s[1] + rz * s[2])
        gb = na[0] * s[0] + na[1] * s[1] + na[2] * s[2]
        cb = cb + (24.0 * rb * rb * inv) * al + 8.0 * gb * rb
    k0 = al * be
    val = (k0 + 0.5 * (al * ca + be * cb) * inv) * (inv * inv) * (1.0 / np.pi)
    return np.where((al > 0) & (be > 0), np.maximum(val, 0.0), 0.0), d2, al, be


def p16_kernel(ca, na, sa, cb, nb, sb):
    """Mean point kernel over 4 x 4 sigma points (c +- sqrt(2) s_k on each side).

    (P,3) centroids/normals, (P,2,3) sigma vectors. The product of two
    degree-3 rules: ~4x more accurate than T2 at 1.5-3 diameters, with pure
    kernel evaluations (no contour).
    """
    h = np.sqrt(2.0)
    da = h * np.concatenate([sa, -sa], axis=1)          # (P,4,3) offsets on a
    db = h * np.concatenate([sb, -sb], axis=1)
    r = (cb - ca)[:, None, None, :] + db[:, None, :, :] - da[:, :, None, :]   # (P,4,4,3)
    d2 = np.einsum("pijc,pijc->pij", r, r)
    al = np.einsum("pijc,pc->pij", r, na)
    be = -np.einsum("pijc,pc->pij", r, nb)
    k = np.where((al > 0) & (be > 0), al * be / (np.pi * d2 * d2), 0.0)
    return k.mean((1, 2))

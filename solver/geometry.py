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

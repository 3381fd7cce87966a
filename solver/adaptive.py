"""Adaptive meshing: split elements only where the radiosity changes fast.

Solve on a coarse mesh, find elements whose radiosity differs strongly from
an element that touches them (shadow edges, corners, near lights), split the
input triangles under them in four (k -> 2k), solve again. Uniform regions
stay coarse. Bounds: a minimum element size and a maximum element count; when
the budget cannot take every candidate, the highest contrast goes first.
"""
from __future__ import annotations

import numpy as np

from .geometry.outlines import holding
from .geometry.visibility import Visibility
from .options import SolveOptions
from .solve import Solver
from .transport.analytic import point_triangles_factor

LUMA = np.array([0.2126, 0.7152, 0.0722])  # Rec. 709 weights: contrast as a viewer sees it


def _corner_keys(el, keep=None):
    """Every element-triangle corner (of elements in `keep`) as (owner element,
    vid): vid numbers the distinct (position quantised to 1e-7 of the scene
    diagonal, plane orientation) keys, so corners of neighbours in the same
    plane share a vid and a red wall meeting a white floor does not."""
    tv = el.tri_vertices.reshape(-1, 3)
    owner = np.repeat(el.tri_element, 3)
    if keep is not None:
        sel = keep[owner]
        tv, owner = tv[sel], owner[sel]
    q = np.round(tv / (1e-7 * el.diagonal)).astype(np.int64)
    nq = np.round(el.normal[owner] * 8).astype(np.int64)
    _, vid = np.unique(np.concatenate([q, nq], axis=1), axis=0, return_inverse=True)
    return owner, vid.reshape(-1)


def vertex_contrast(elements, B) -> np.ndarray:
    """Per element: the largest relative step of incident light to a neighbour.

    Neighbours share a vertex (matched by position, quantised to 1e-7 of the
    scene diagonal) and lie in the same plane orientation, so a red wall
    meeting a white floor is not a "change"; the incident light
    H = (B - E) / rho is compared, not B, so material colour is not either.
    What remains is shadow edges, penumbrae, and the fall-off near lights
    and corners.
    """
    el = elements
    rho_y = el.reflectance @ LUMA
    lit = ~el.back & (rho_y > 0)
    H = np.where(lit, ((B - el.emission) @ LUMA) / np.where(rho_y > 0, rho_y, 1), 0.0)
    owner, vid = _corner_keys(el, lit)
    out = np.zeros(el.n)
    if len(vid) == 0:
        return out
    nv = int(vid.max()) + 1
    vmax = np.full(nv, -np.inf)
    vmin = np.full(nv, np.inf)
    np.maximum.at(vmax, vid, H[owner])
    np.minimum.at(vmin, vid, H[owner])
    floor = 1e-3 * max(float((H * el.area).sum() / el.area.sum()), 1e-300)
    step = (vmax - vmin) / (vmax + vmin + floor)
    np.maximum.at(out, owner, step[vid])
    return out


def isolated(elements) -> np.ndarray:
    """Front elements with no neighbour in the same plane orientation (a block's
    face as one element): vertex contrast cannot see inside them."""
    el = elements
    owner, vid = _corner_keys(el)
    # distinct owners per vertex key: count via unique (vertex, owner) pairs
    pairs = np.unique(np.stack([vid, owner], axis=1), axis=0)
    owners_at = np.bincount(pairs[:, 0])
    shared = np.zeros(el.n, bool)
    np.logical_or.at(shared, pairs[:, 1], owners_at[pairs[:, 0]] > 1)
    return ~shared & ~el.back


def interior_contrast(elements, B, vis, which) -> np.ndarray:
    """Relative spread of irradiance over points near each element's corners.

    A gather at a few points per element (Lambert's formula to every other
    element, one shadow ray each): costly, so only for `which`.
    """
    el = elements
    out = np.zeros(el.n)
    rho_y = el.reflectance @ LUMA
    Bl = B @ LUMA
    tris_all = el.tris                                      # (n,2,3,3)
    wts = el.tri_weight
    for i in np.flatnonzero(which):
        corners = el.tris[i][wts[i] > 0].reshape(-1, 3)
        pts = 0.75 * corners + 0.25 * el.centroid[i]
        H = np.zeros(len(pts))
        for k, p in enumerate(pts):
            m = len(tris_all)
            f = point_triangles_factor(np.broadcast_to(p, (m, 2, 3)),
                                       np.broadcast_to(el.normal[i], (m, 2, 3)), tris_all)
            f = (f * wts).sum(1)
            facing = (el.centroid - p) @ el.normal[i] > 0
            facing &= np.einsum("ij,ij->i", p - el.centroid, el.normal) > 0
            live = np.flatnonzero((f > 0) & facing & (Bl > 0))
            v = vis.visible(np.broadcast_to(p, (len(live), 3)), np.broadcast_to(el.normal[i], (len(live), 3)),
                            el.centroid[live], el.normal[live])
            H[k] = (f[live] * v * Bl[live]).sum()
        if rho_y[i] > 0 and H.max() > 0:
            out[i] = (H.max() - H.min()) / (H.max() + H.min())
    return out


def next_split(elements, contrast, threshold, min_element_size, max_elements):
    """The split (T,) for the next level, or None when nothing more is worth splitting."""
    el = elements
    split = el.split.copy()
    T = len(split)
    # contrast of each input triangle: the highest among its elements
    tri_c = np.zeros(T)
    for col in range(2):
        s = el.source_tri[:, col]
        ok = s >= 0
        np.maximum.at(tri_c, s[ok], contrast[ok])
    cand = np.flatnonzero(tri_c > threshold)
    if len(cand) == 0:
        return None
    edge = el.tri_edge[cand] / (2 * split[cand])
    cand = cand[edge >= min_element_size]
    if len(cand) == 0:
        return None
    cand = cand[np.argsort(-tri_c[cand], kind="stable")]
    # growth of the element count: a whole face of two triangles (1 element)
    # becomes 8; a k-split triangle (k^2 elements) becomes 4 k^2
    sides = 1 + el.two_sided_tri[cand].astype(int)
    grow = np.where(split[cand] == 1, 4, 3 * split[cand] ** 2) * sides
    room = max_elements - el.n
    take = cand[np.cumsum(grow) <= room]
    if len(take) == 0:
        return None
    split[take] *= 2
    return split


def solve_adaptive(scene, options: SolveOptions, levels: int = 3, threshold: float = 0.1,
                   min_element_size: float = 0.0, max_elements: int = 20_000, callback=None):
    """Solve, refine where contrast > threshold, re-solve; up to `levels` refinements.

    Returns the last level's Result; `stats["adaptive"]` lists every level's
    element count, stop reason and seconds.
    """
    scene = scene.validated()
    split = None
    vis = None
    levels_done = []
    res = solver = None
    for level in range(levels + 1):
        solver = Solver(scene, options, split)
        solver.advance(callback=callback)
        res = solver.result()
        levels_done.append({"level": level, "elements": res.elements.n,
                            "stop_reason": res.stop_reason, "seconds": res.timings["total"]})
        if res.stop_reason == "cancelled" or level == levels:
            break
        el = res.elements
        contrast = vertex_contrast(el, res.radiosity)
        lone = isolated(el)
        if lone.any():
            if vis is None:
                vis = Visibility(scene.vertices[scene.triangles], threads=options.threads)
            contrast = np.maximum(contrast, interior_contrast(el, res.radiosity, vis, lone))
        split = next_split(el, contrast, threshold, min_element_size, max_elements)
        if split is None:
            break
    if res.stop_reason != "cancelled":
        res = solver.result(corners=True)          # the final gather on the last level only
    res.stats["adaptive"] = levels_done
    return res


# --------------------------------------------------------------- measuring

def _template_lookup(k):
    """(k,k,2) template index of the up (0) / down (1) sub-triangle of cell (i,j)."""
    table = np.full((k, k, 2), -1)
    n = 0
    for i in range(k):
        for j in range(k - i):
            table[i, j, 0] = n
            n += 1
            if i + j < k - 1:
                table[i, j, 1] = n
                n += 1
    return table


def locate(elements, tri, points):
    """Front element of `elements` holding each point, given its input triangle."""
    el = elements
    V = el.input_vertices
    t = el.input_triangles[tri]
    v0, e1, e2 = V[t[:, 0]], V[t[:, 1]] - V[t[:, 0]], V[t[:, 2]] - V[t[:, 0]]
    d = points - v0
    a, b, c = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    p, q = (d * e1).sum(1), (d * e2).sum(1)
    det = a * c - b * b
    u = (c * p - b * q) / det
    v = (a * q - b * p) / det
    out = el.corner_element[tri, 0].copy()          # whole faces: the face's element
    k = el.split[tri]
    first = np.full(len(el.split), -1)
    split_el = (el.source_tri[:, 1] < 0) & ~el.back & (el.split[np.maximum(el.source_tri[:, 0], 0)] > 1)
    ids = np.flatnonzero(split_el)
    first[:] = np.iinfo(np.int64).max
    np.minimum.at(first, el.source_tri[ids, 0], ids)
    for kk in np.unique(k[k > 1]):
        m = k == kk
        table = _template_lookup(int(kk))
        uk, vk = np.clip(u[m] * kk, 0, kk - 1e-9), np.clip(v[m] * kk, 0, kk - 1e-9)
        i, j = np.floor(uk).astype(int), np.floor(vk).astype(int)
        j = np.minimum(j, kk - 1 - i)
        down = ((uk - i) + (vk - j) > 1) & (i + j < kk - 1)
        out[m] = first[tri[m]] + table[i, j, down.astype(int)]
    # triangles cut along outlines (geometry/outlines.py) do not follow the template:
    # their points are looked up among their own elements
    per_tri = np.bincount(el.source_tri[ids, 0], minlength=len(el.split))
    cut = (k > 1) & (per_tri[tri] != k * k)
    if cut.any():
        hit = holding(points[cut], tri[cut], el.tris[ids], el.tri_weight[ids], el.source_tri[ids, 0])
        out[np.flatnonzero(cut)[hit >= 0]] = ids[hit[hit >= 0]]
    return out


def error_on(coarse, fine) -> dict:
    """Errors of a coarse result sampled on a fine result's front elements.

    Both must come from the same scene (the same input triangles, fine splits
    multiples of the coarse ones); the fine result stands in for the exact
    solution of the continuous problem. "perror": area-weighted mean |p|
    (floor 1e-3 of the mean; dominated by light leaking onto elements that
    are dark in the fine mesh, such as floor under a block); "l1": area-weighted
    mean |B - B_fine| over the mean of B_fine.
    """
    fe = fine.elements
    front = np.flatnonzero(~fe.back)
    tri = fe.source_tri[front, 0]
    where = locate(coarse.elements, tri, fe.centroid[front])
    ref = fine.radiosity[front]
    got = coarse.radiosity[where]
    mean = (ref * fe.area[front, None]).sum(0) / fe.area[front].sum()
    a = fe.area[front]
    p = np.abs(got - ref) / np.maximum(ref, 1e-3 * mean)
    l1 = (np.abs(got - ref) * a[:, None]).sum(0) / (ref * a[:, None]).sum(0)
    return {"perror": float((p.mean(1) * a).sum() / a.sum()), "l1": float(l1.mean())}


__all__ = ["vertex_contrast", "next_split", "solve_adaptive", "locate", "error_on", "isolated",
           "interior_contrast"]

"""Elements: faces split to a maximum size, and the way back to the input corners.

A face that needs no split is one element (a quad stays one element). A face
with an edge longer than `max_element_size` has each of its triangles split
into k x k sub-triangles, each its own element. Faces of more than two
triangles (n-gons) are split per triangle, so every element has one or two
triangles (`tris` is padded by repeating the first). Two-sided faces get a
back element with the opposite normal.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..scene import SceneArrays
from . import outlines

# Relative to the scene diagonal squared: triangles smaller than this are
# degenerate (zero area, collinear or repeated vertices) and get no element.
DEGENERATE_AREA_REL = 1e-14


@dataclass
class Elements:
    area: np.ndarray            # (n,)
    normal: np.ndarray          # (n,3) unit
    centroid: np.ndarray        # (n,3)
    diameter: np.ndarray        # (n,) longest edge
    tris: np.ndarray            # (n,2,3,3) the element's triangles (second may repeat the first, weight 0)
    tri_weight: np.ndarray      # (n,2) 1 for a real triangle, 0 for padding
    face: np.ndarray            # (n,) input face
    back: np.ndarray            # (n,) bool: back side of a two-sided face
    reflectance: np.ndarray     # (n,3)
    emission: np.ndarray        # (n,3)
    tri_vertices: np.ndarray    # (Ts,3,3) every element triangle, for element-level copies
    tri_element: np.ndarray     # (Ts,)
    corner_element: np.ndarray  # (T,3) front element at each input triangle corner, -1 if none
    input_triangles: np.ndarray  # (T,3) vertex ids of the input triangles
    source_tri: np.ndarray      # (n,2) input triangle(s) of each element (-1: none)
    split: np.ndarray           # (T,) k of the k x k split of each input triangle (1: whole face)
    tri_edge: np.ndarray        # (T,) longest edge of each input triangle
    two_sided_tri: np.ndarray   # (T,) bool: the triangle's face is two-sided
    input_vertices: np.ndarray  # (V,3)
    diagonal: float             # scene bounding-box diagonal
    degenerate: int             # input triangles skipped as degenerate

    @property
    def n(self) -> int:
        return len(self.area)

    def without(self, drop: np.ndarray) -> "Elements":
        """These elements less the `drop` (n,) bool ones, indices remapped; the input
        side (triangles, corners) is unchanged. Only back elements may be dropped:
        corners belong to front elements."""
        assert not (drop & ~self.back).any(), "only back elements can be dropped"
        keep = ~drop
        new_id = np.cumsum(keep) - 1
        tri_keep = keep[self.tri_element]
        ce = self.corner_element
        per_el = {k: getattr(self, k)[keep] for k in (
            "area", "normal", "centroid", "diameter", "tris", "tri_weight", "face", "back",
            "reflectance", "emission", "source_tri")}
        return replace(self, **per_el, tri_vertices=self.tri_vertices[tri_keep],
                       tri_element=new_id[self.tri_element[tri_keep]],
                       corner_element=np.where(ce >= 0, new_id[np.maximum(ce, 0)], -1))


def _sq(d):
    """Squared lengths of vectors d (..., 3), summed x, y, z in that order (as
    np.linalg.norm does: the same bits after the square root)."""
    return (d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) + d[..., 2] * d[..., 2]


def _tri_area_normal(tri):
    cr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    a2 = np.linalg.norm(cr, axis=1)
    return 0.5 * a2, cr / np.where(a2 > 0, a2, 1)[:, None]


def _split_template(k):
    """Barycentric corners (k^2,3,3) of a k x k split, and which sub-triangle holds each corner."""
    tris = []
    for i in range(k):
        for j in range(k - i):
            tris.append([(i, j), (i + 1, j), (i, j + 1)])
            if i + j < k - 1:
                tris.append([(i + 1, j), (i + 1, j + 1), (i, j + 1)])
    ij = np.asarray(tris, float) / k                      # (k^2,3,2) in (u,v)
    bary = np.stack([1 - ij[..., 0] - ij[..., 1], ij[..., 0], ij[..., 1]], axis=-1)
    corner_sub = [int(np.argmax(np.isclose(bary[:, :, c], 1).any(1))) for c in range(3)]
    return bary, corner_sub


def build_elements(scene: SceneArrays, max_element_size: float = np.inf, split=None, cuts=None) -> Elements:
    """Elements of `scene`; `split` (T,) forces at least that k per input triangle;
    `cuts` (outlines.segments: tri, a, b) cuts the split triangles it names along
    its segments (geometry/outlines.py)."""
    V, T, tf = scene.vertices, scene.triangles, scene.tri_face
    tri = V[T]                                            # (T,3,3)
    lo, hi = V.min(0), V.max(0)
    diagonal = float(np.linalg.norm(hi - lo)) or 1.0
    area, normal = _tri_area_normal(tri)
    edge = np.sqrt(_sq(tri - tri[:, [2, 0, 1]]).max(axis=1))
    good = area > DEGENERATE_AREA_REL * diagonal ** 2
    receiver = scene.face_receiver[tf] & good
    nF = scene.n_faces

    k_tri = np.ones(len(T), int)
    if np.isfinite(max_element_size):
        k_tri = np.maximum(1, np.ceil(edge / max_element_size - 1e-9)).astype(int)
    if split is not None:
        k_tri = np.maximum(k_tri, np.asarray(split, int))
    tri_count = np.bincount(tf[receiver], minlength=nF)
    face_k = np.zeros(nF, int)
    np.maximum.at(face_k, tf[receiver], k_tri[receiver])
    whole = (face_k == 1) & (tri_count <= 2) & (tri_count > 0)   # faces that are one element

    # --- whole faces: one element each, one or two triangles
    wf = np.flatnonzero(whole)
    wt = np.flatnonzero(receiver & whole[tf])
    order = np.argsort(tf[wt], kind="stable")
    wt = wt[order]
    face_to_el = np.full(nF, -1)
    face_to_el[wf] = np.arange(len(wf))
    el_of_wt = face_to_el[tf[wt]]
    first = np.ones(len(wt), bool)
    first[1:] = el_of_wt[1:] != el_of_wt[:-1]
    slot = np.where(first, 0, 1)
    w_tris = np.zeros((len(wf), 2, 3, 3))
    w_wt = np.zeros((len(wf), 2))
    w_tris[el_of_wt, slot] = tri[wt]
    w_wt[el_of_wt, slot] = 1
    single = w_wt[:, 1] == 0
    w_tris[single, 1] = w_tris[single, 0]
    w_src = np.full((len(wf), 2), -1)
    w_src[el_of_wt, slot] = wt
    corner_element = np.full((len(T), 3), -1)
    corner_element[wt] = el_of_wt[:, None]
    w_face = wf

    # --- split triangles: k x k sub-triangles each, grouped by k
    s_tris, s_face, s_src = [], [], []
    st = np.flatnonzero(receiver & ~whole[tf])
    n_el = len(wf)
    cut_here = np.zeros(len(T), bool)
    if cuts is not None and len(cuts[0]):
        cut_here[cuts[0]] = True
        frame = outlines.local_frame(V)
    c_sub, c_own = [], []
    for k in np.unique(k_tri[st]) if len(st) else []:
        sel = st[k_tri[st] == k]
        bary, corner_sub = _split_template(int(k))
        sub = np.einsum("skc,tcj->tskj", bary, tri[sel])  # (t,k^2,3,3)
        c = cut_here[sel]
        if c.any():                # cut along outlines below, in the local frame the segments are in
            c_sub.append(np.einsum("skc,tcj->tskj", bary, outlines.to_local(tri[sel[c]], frame)).reshape(-1, 3, 3))
            c_own.append(np.repeat(sel[c], len(bary)))
            sel, sub = sel[~c], sub[~c]
        ids = n_el + np.arange(len(sel) * len(bary)).reshape(len(sel), len(bary))
        corner_element[sel] = ids[:, corner_sub]
        s_tris.append(sub.reshape(-1, 3, 3))
        s_face.append(np.repeat(tf[sel], len(bary)))
        s_src.append(np.repeat(sel, len(bary)))
        n_el += ids.size
    if s_tris:
        s_tris = np.concatenate(s_tris)
        s_face = np.concatenate(s_face)
        s_src = np.concatenate(s_src)
    else:
        s_tris, s_face, s_src = np.zeros((0, 3, 3)), np.zeros(0, int), np.zeros(0, int)
    s_pair = np.stack([s_tris, s_tris], axis=1)
    s_w = np.tile([1.0, 0.0], (len(s_tris), 1))
    if c_sub:                      # the pieces of the triangles cut along outlines
        lt = outlines.to_local(tri, frame)
        _, l_normal = _tri_area_normal(lt)
        poly, nv, own = outlines.cut(np.concatenate(c_sub), np.concatenate(c_own), l_normal, cuts,
                                     outlines.EPS, outlines.budget(len(T)))
        c_tris, c_w, c_own = outlines.elements_of(poly, nv, own)
        c_tris = c_tris * frame[1] + frame[0]                 # back to the scene's frame
        ct = np.flatnonzero(cut_here & receiver & ~whole[tf])
        corner_element[ct] = outlines.corner_elements(tri[ct], ct, c_tris, c_w, c_own, n_el)
        s_pair, s_w = np.concatenate([s_pair, c_tris]), np.concatenate([s_w, c_w])
        s_face, s_src = np.concatenate([s_face, tf[c_own]]), np.concatenate([s_src, c_own])
    src = np.concatenate([w_src, np.stack([s_src, np.full(len(s_src), -1)], axis=1)])

    tris = np.concatenate([w_tris, s_pair])
    tri_weight = np.concatenate([w_wt, s_w])
    face = np.concatenate([w_face, s_face]).astype(np.int64)
    back = np.zeros(len(face), bool)

    # --- back sides of two-sided faces
    two = scene.face_two_sided[face]
    if two.any():
        bt = tris[two][:, :, ::-1].copy()
        tris = np.concatenate([tris, bt])
        tri_weight = np.concatenate([tri_weight, tri_weight[two]])
        face = np.concatenate([face, face[two]])
        src = np.concatenate([src, src[two]])
        back = np.concatenate([back, np.ones(int(two.sum()), bool)])

    flat = tris.reshape(-1, 3, 3)
    ta, tn = _tri_area_normal(flat)
    ta = ta.reshape(-1, 2) * tri_weight
    el_area = ta.sum(1)
    el_normal = (tn.reshape(-1, 2, 3) * ta[..., None]).sum(1)
    el_normal /= np.linalg.norm(el_normal, axis=1, keepdims=True)
    tc = flat.mean(axis=1).reshape(-1, 2, 3)
    el_centroid = (tc * ta[..., None]).sum(1) / el_area[:, None]
    diam2 = _sq(tris - tris[:, :, [1, 2, 0]]).max(axis=(1, 2))
    # one-element faces of two triangles: the diameter is the longest span of the
    # quad, which is an edge or a distance from one triangle's vertex to the other's
    two = np.flatnonzero(tri_weight[:, 1] > 0)
    for lo in range(0, len(two), 1 << 16):      # (m,3,3,3) temporaries: 216 bytes an element
        b = tris[two[lo:lo + (1 << 16)]]
        diam2[two[lo:lo + len(b)]] = np.maximum(
            diam2[two[lo:lo + len(b)]], _sq(b[:, 0, :, None] - b[:, 1, None]).max(axis=(1, 2)))
    diam = np.sqrt(diam2)

    real = tri_weight.reshape(-1) > 0
    tri_vertices = flat[real]
    tri_element = np.repeat(np.arange(len(face)), 2)[real]

    degenerate = int((~good).sum())
    return Elements(
        area=el_area, normal=el_normal, centroid=el_centroid, diameter=diam, tris=tris,
        tri_weight=tri_weight, face=face, back=back,
        reflectance=scene.face_reflectance[face], emission=scene.face_emission[face],
        tri_vertices=tri_vertices, tri_element=tri_element, corner_element=corner_element,
        input_triangles=T, source_tri=src, split=np.where(whole[tf], 1, k_tri),
        tri_edge=edge, two_sided_tri=scene.face_two_sided[tf], input_vertices=V,
        diagonal=diagonal, degenerate=degenerate)


def corner_exitance(result, smooth: bool = True) -> np.ndarray:
    """Exitance at each input triangle corner, (T,3,3); zeros where no element.

    With the final gather (Result.corners) each corner has its own value.
    Otherwise, flat: the element holding the corner. Smooth: the area-weighted mean over
    every element that holds a corner at the same input vertex (vertex ids are
    shared within an object and distinct across objects, so smoothing never
    crosses objects).
    """
    if getattr(result, "corners", None) is not None:
        return result.corners          # the final gather: each corner at its own point
    el = result.elements
    B = result.display_radiosity()
    ce = el.corner_element
    has = ce >= 0
    out = np.zeros(ce.shape + (3,))
    out[has] = B[ce[has]]
    if not smooth:
        return out
    vid = el.input_triangles[has]
    e = ce[has]
    nv = int(el.input_triangles.max()) + 1
    w = el.area[e]
    acc = np.zeros((nv, 3))
    wsum = np.zeros(nv)
    np.add.at(acc, vid, B[e] * w[:, None])
    np.add.at(wsum, vid, w)
    out[has] = acc[vid] / wsum[vid][:, None]
    return out

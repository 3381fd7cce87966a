"""The cluster hierarchy over the elements: a binary tree as arrays.

Elements are sorted by one 63-bit key: their orientation class (which of the
six axis directions their normal is closest to) in the top bits, then the
Morton code of their centroid. Each node covers a contiguous range of that
order and splits where the highest differing key bit flips (as a linear BVH
does), or at the middle when all keys are equal. So the first splits separate
orientations, and below them nodes are compact face clusters whose normals
stay within a cone: the links (links.py) treat such a cluster as one emitter
and one receiver, with the exact cosine of every member, as long as the
direction to the other end of the link keeps every member on one side.

Per node (structure of arrays, nodes numbered level by level from the root):
  lo, hi            the range of sorted elements it covers
  child             (N,2) children, -1 for a leaf (one element)
  area              sum of the members' open areas
  normal, cone      the unit mean normal and a bound on the angle between it
                    and any member's normal
  slab              (N,2) bounds of normal . x over the members' points
  centre, radius    bounding-box centre and half diagonal
Built bottom-up from the children, so the cost is O(n log n) vectorised.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Normals this close (1 - dot) are the same direction: a plane's elements.
SAME_NORMAL = 1e-12
_BITS = 20                    # Morton bits per axis: 3 * 20 + 3 class bits + 1 emitter bit = 64


# what the links' refinement reads and nothing after it (Tree.release_refinement)
REFINEMENT_FIELDS = ("area", "normal", "cone", "slab", "half", "radius", "apart", "even", "bmax", "bmin", "rho")


@dataclass
class Tree:
    order: np.ndarray          # (n,) element ids in key order
    lo: np.ndarray             # (N,)
    hi: np.ndarray             # (N,)
    child: np.ndarray          # (N,2) int64, -1 at leaves
    parent: np.ndarray         # (N,) -1 at the root
    levels: list               # node ids of each depth, root first
    area: np.ndarray           # (N,) open area
    normal: np.ndarray         # (N,3) unit mean normal
    cone: np.ndarray           # (N,) radians
    slab: np.ndarray           # (N,2) min, max of normal . x
    centre: np.ndarray         # (N,3)
    half: np.ndarray           # (N,3) bounding-box half extents
    radius: np.ndarray         # (N,)
    leaf_of: np.ndarray        # (n,) the leaf node of each element
    apart: np.ndarray = None   # (N,) bool: every member is clustered apart (sort_keys' special)
    even: np.ndarray = None    # (N,) bool: every member has the same open area (within 1e-9)
    bmax: np.ndarray = None    # (N,) largest estimated exitance of a member (refinement oracle)
    bmin: np.ndarray = None    # (N,) smallest
    rho: np.ndarray = None     # (N,) largest reflectance of a member

    def with_estimates(self, b_est, rho):
        """Per-node bounds of an exitance estimate (n,) and reflectance (n,), bottom-up."""
        N = self.n_nodes
        self.bmax, self.bmin, self.rho = np.zeros(N), np.zeros(N), np.zeros(N)
        e = self.order[self.lo[self.child[:, 0] < 0]]
        leaf = np.flatnonzero(self.child[:, 0] < 0)
        self.bmax[leaf], self.bmin[leaf], self.rho[leaf] = b_est[e], b_est[e], rho[e]
        for ids in reversed(self.levels):
            p = ids[self.child[ids, 0] >= 0]
            c0, c1 = self.child[p, 0], self.child[p, 1]
            self.bmax[p] = np.maximum(self.bmax[c0], self.bmax[c1])
            self.bmin[p] = np.minimum(self.bmin[c0], self.bmin[c1])
            self.rho[p] = np.maximum(self.rho[c0], self.rho[c1])
        return self

    def release_refinement(self):
        """Let go of what only the refinement reads (REFINEMENT_FIELDS): the product
        and the corners' gather read the structure and the centres alone (114
        bytes a node, 44 MB on the 200k floor, held through the iterations and
        the corners otherwise)."""
        for name in REFINEMENT_FIELDS:
            setattr(self, name, None)
        return self

    @property
    def n_nodes(self) -> int:
        return len(self.lo)

    def is_leaf(self, k):
        return self.child[k, 0] < 0

    def extent(self, k, m):
        """(lo, hi) of m . x over node k's bounding box, m (k,3)."""
        c = np.einsum("ij,ij->i", self.centre[k], m)
        h = np.einsum("ij,ij->i", self.half[k], np.abs(m))
        return c - h, c + h

    def planar(self, k, eps):
        """Nodes whose members all lie in one plane, facing one way."""
        return (self.cone[k] <= 1e-6) & (self.slab[k, 1] - self.slab[k, 0] <= eps)


def _spread(v):
    """Morton spread: bit i of v (20 bits) to bit 3i."""
    v = v.astype(np.uint64) & np.uint64(0x1FFFFF)
    for shift, mask in ((32, 0x1F00000000FFFF), (16, 0x1F0000FF0000FF), (8, 0x100F00F00F00F00F),
                        (4, 0x10C30C30C30C30C3), (2, 0x1249249249249249)):
        v = (v | (v << np.uint64(shift))) & np.uint64(mask)
    return v


def sort_keys(centroid, normal, special=None):
    """(n,) uint64: a 1-bit group, orientation class (3 bits), then the
    centroid's Morton code. `special` (n,) bool puts emitters and elements in
    contact with other geometry in clusters of their own: a cluster's
    visibility is a few rays between members drawn by area, and such members
    see the room differently from their neighbours (a lamp hanging just under
    a ceiling sees the room where the ceiling around it does not; a floor
    element half under a block sees half of it), so mixed in with them they
    would take their neighbours' visibility."""
    axis = np.argmax(np.abs(normal), axis=1)
    neg = normal[np.arange(len(normal)), axis] < 0
    cls = (2 * axis + neg).astype(np.uint64)
    lo, hi = centroid.min(0), centroid.max(0)
    span = max(float((hi - lo).max()), 1e-300)
    q = np.clip(((centroid - lo) / span * (2 ** _BITS - 1)).astype(np.int64), 0, 2 ** _BITS - 1)
    code = _spread(q[:, 0]) | (_spread(q[:, 1]) << np.uint64(1)) | (_spread(q[:, 2]) << np.uint64(2))
    key = (cls << np.uint64(3 * _BITS)) | code
    if special is not None:
        key |= np.asarray(special, bool).astype(np.uint64) << np.uint64(3 * _BITS + 3)
    return key


def _splits(keys, lo, hi):
    """Split points of the ranges [lo, hi) (each of size >= 2) of sorted keys."""
    a, b = keys[lo], keys[hi - 1]
    diff = a ^ b
    mid = (lo + hi) // 2
    split = mid.copy()
    d = diff > 0
    if d.any():
        # highest differing bit, then the first key whose prefix above it is larger
        bit = np.floor(np.log2(diff[d].astype(np.float64))).astype(np.int64)
        # float log2 can round up at 2^k - 1: fix by checking the bit is set
        over = (diff[d] >> bit.astype(np.uint64)) == 0
        bit[over] -= 1
        prefix = (a[d] >> bit.astype(np.uint64)) + np.uint64(1)
        bound = prefix << bit.astype(np.uint64)
        s = np.searchsorted(keys, bound, side="left")
        split[d] = np.clip(s, lo[d] + 1, hi[d] - 1)
    return split


def build_tree(centroid, normal, area_open, points, special=None) -> Tree:
    """The hierarchy over n elements; `points` (n,k,3) are each element's vertices,
    `special` (n,) bool the elements clustered apart (sort_keys)."""
    n = len(centroid)
    keys = sort_keys(centroid, normal, special)
    order = np.argsort(keys, kind="stable")
    keys = keys[order]
    # top-down: ranges level by level
    lo_l, hi_l, par_l = [np.array([0])], [np.array([n])], [np.array([-1])]
    first = 0
    levels = [np.array([0])]
    child_pairs = []
    count = 1
    while True:
        lo, hi = lo_l[-1], hi_l[-1]
        inner = np.flatnonzero(hi - lo >= 2)
        if len(inner) == 0:
            break
        s = _splits(keys, lo[inner], hi[inner])
        k = len(inner)
        ids = count + np.arange(2 * k)
        parents = first + inner
        child_pairs.append((parents, ids[0::2], ids[1::2]))
        nlo = np.empty(2 * k, np.int64)
        nhi = np.empty(2 * k, np.int64)
        nlo[0::2], nhi[0::2] = lo[inner], s
        nlo[1::2], nhi[1::2] = s, hi[inner]
        first = count
        count += 2 * k
        lo_l.append(nlo)
        hi_l.append(nhi)
        par_l.append(np.repeat(parents, 2))
        levels.append(ids)
    lo = np.concatenate(lo_l)
    hi = np.concatenate(hi_l)
    parent = np.concatenate(par_l)
    N = len(lo)
    child = np.full((N, 2), -1, np.int64)
    for p, c0, c1 in child_pairs:
        child[p, 0], child[p, 1] = c0, c1

    area = np.zeros(N)
    an = np.zeros((N, 3))
    nrm = np.zeros((N, 3))
    cone = np.zeros(N)
    slab = np.zeros((N, 2))
    bmin = np.zeros((N, 3))
    bmax = np.zeros((N, 3))
    leaf = np.flatnonzero(child[:, 0] < 0)
    e = order[lo[leaf]]
    leaf_of = np.empty(n, np.int64)
    leaf_of[e] = leaf
    area[leaf] = area_open[e]
    nrm[leaf] = normal[e]
    an[leaf] = area_open[e][:, None] * normal[e]
    pts = points[e]
    proj = np.einsum("lkc,lc->lk", pts, normal[e])
    slab[leaf, 0], slab[leaf, 1] = proj.min(1), proj.max(1)
    bmin[leaf], bmax[leaf] = pts.min(1), pts.max(1)
    corners = np.array([[i & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], float)
    for p, c0, c1 in reversed(child_pairs):      # deepest first
        area[p] = area[c0] + area[c1]
        an[p] = an[c0] + an[c1]
        bmin[p] = np.minimum(bmin[c0], bmin[c1])
        bmax[p] = np.maximum(bmax[c0], bmax[c1])
        length = np.linalg.norm(an[p], axis=1)
        m = np.where(length[:, None] > 0, an[p] / np.maximum(length, 1e-300)[:, None], nrm[c0])
        nrm[p] = m
        lo_s = np.full(len(p), np.inf)
        hi_s = np.full(len(p), -np.inf)
        cmax = np.zeros(len(p))
        for c in (c0, c1):
            dot = np.einsum("ij,ij->i", m, nrm[c])
            ang = np.arccos(np.clip(dot, -1.0, 1.0))
            cmax = np.maximum(cmax, ang + cone[c])
            same = (1.0 - dot <= SAME_NORMAL) & (cone[c] <= 1e-6)
            box = bmin[c][:, None, :] + corners[None] * (bmax[c] - bmin[c])[:, None, :]
            bp = np.einsum("lkc,lc->lk", box, m)
            clo = np.where(same, slab[c, 0], bp.min(1))
            chi = np.where(same, slab[c, 1], bp.max(1))
            lo_s = np.minimum(lo_s, clo)
            hi_s = np.maximum(hi_s, chi)
        cone[p] = np.minimum(cmax, np.pi)
        slab[p, 0], slab[p, 1] = lo_s, hi_s
    amin, amax = area.copy(), area.copy()        # leaves: the element's open area
    for p, c0, c1 in reversed(child_pairs):
        amin[p] = np.minimum(amin[c0], amin[c1])
        amax[p] = np.maximum(amax[c0], amax[c1])
    even = amax - amin <= 1e-9 * np.maximum(amax, 1e-300)
    special = np.zeros(n, bool) if special is None else np.asarray(special, bool)
    cum = np.concatenate([[0], np.cumsum(special[order])])
    apart = (cum[hi] - cum[lo]) == (hi - lo)
    centre = 0.5 * (bmin + bmax)
    radius = 0.5 * np.linalg.norm(bmax - bmin, axis=1)
    return Tree(order=order, lo=lo, hi=hi, child=child, parent=parent, levels=levels,
                area=area, normal=nrm, cone=cone, slab=slab, centre=centre,
                half=0.5 * (bmax - bmin), radius=radius, apart=apart, even=even,
                leaf_of=leaf_of)

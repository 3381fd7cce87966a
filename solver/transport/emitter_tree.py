"""The emitters' clusters for the first bounce (first_bounce.py), as a tree.

Level 0 is the coarsest grid (cells a side: 64, halved until there are at
most MAX_CLUSTERS clusters) crossed with the dominant axis of the normal and
its sign, as the flat clusters always were. A big scene needs a coarse grid
(the 1M floor: 16 cells over 90 m, clusters 3-4 m wide holding up to 280
lamp elements), and a receiver within NEAR radii of such a cluster took all
its members one by one, without rays: the work grew with the receivers near
a cluster times its members, and light went through the walls between
rooms. So a cluster with more than LEAF members, or wider than SPREAD of
its largest member's diameters (lamps in two rooms), is split on the grid
of twice as many cells (the same cell and side key), again until neither
holds or the grid has MAX_CELLS; a receiver near a node descends to its children, takes far
children as clusters (with rays, like the level-0 ones) and near leaves
member by member.

Nodes are numbered in pre-order (a node before its children, children in
order of their key) and the members sorted by their leaf, so every node's
members are one contiguous run of `members`. When no level-0 cluster is
split the tree is the flat clusters, numbered and summed as
before: the first bounce is then the same bit for bit (the furnished floor
up to 200k elements: at most 25 members and 2.5 diameters a cluster).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MAX_CLUSTERS = 256      # level-0 clusters at most
LEAF = 32               # a node with more members than this is split,
SPREAD = 3.0            # ... or wider (radius) than this many of its largest member's diameters,
MAX_CELLS = 1024        # ... unless its grid has this many cells a side


@dataclass
class EmitterTree:
    """Per node (N,): centre, nrm (N,3), area, P (N,3), Ps, radius; lo, hi: its
    members' run in `members` (emitter element ids); child_start (N+1) and
    child: CSR of children (leaves have none); parent (-1 at roots), level;
    roots: level-0 node ids, ascending."""
    centre: np.ndarray
    nrm: np.ndarray
    area: np.ndarray
    P: np.ndarray
    Ps: np.ndarray
    radius: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    members: np.ndarray
    child_start: np.ndarray
    child: np.ndarray
    parent: np.ndarray
    level: np.ndarray
    roots: np.ndarray

    @property
    def n(self):
        return len(self.Ps)

    @property
    def leaf(self):
        return self.child_start[1:] == self.child_start[:-1]


def _keys(c, side, lo, span, cells):
    g = np.floor((c - lo) / span * cells).clip(0, cells - 1).astype(np.int64)
    return ((g[:, 0] * cells + g[:, 1]) * cells + g[:, 2]) * 6 + side


def level_ids(el, emit):
    """Per level, the node id of each emitter at that level (-1: its cluster was
    not split that far), ids ascending by (parent, key)."""
    c = el.centroid[emit]
    axis = np.argmax(np.abs(el.normal[emit]), axis=1)
    side = axis * 2 + (el.normal[emit][np.arange(len(emit)), axis] > 0)
    lo = c.min(0)
    span = max(float((c.max(0) - lo).max()), 1e-12)
    cells = 64
    while True:
        _, cid = np.unique(_keys(c, side, lo, span, cells), return_inverse=True)
        cid = cid.reshape(-1)
        k = int(cid.max()) + 1 if len(cid) else 0
        if k <= MAX_CLUSTERS or cells == 1:
            break
        cells //= 2
    levels = [cid]
    pw = (el.area[emit, None] * el.emission[emit]).sum(1)
    diam = el.diameter[emit]
    while cells < MAX_CELLS:
        cur = levels[-1]
        has = cur >= 0
        ids = cur[has]
        k = int(ids.max()) + 1
        wsum = np.maximum(np.bincount(ids, pw[has], k), 1e-300)
        centre = np.stack([np.bincount(ids, pw[has] * c[has, j], k) for j in range(3)], 1) / wsum[:, None]
        radius, dmax = np.zeros(k), np.zeros(k)
        np.maximum.at(radius, ids, np.linalg.norm(c[has] - centre[ids], axis=1) + 0.5 * diam[has])
        np.maximum.at(dmax, ids, diam[has])
        cnt = np.bincount(ids, minlength=k)
        big = (cnt > 1) & ((cnt > LEAF) | (radius > SPREAD * dmax))
        split = has & big[np.maximum(cur, 0)]
        if not split.any():
            break
        cells *= 2
        key = _keys(c[split], side[split], lo, span, cells)
        _, inv = np.unique(cur[split] * (6 * cells ** 3) + key, return_inverse=True)
        nxt = np.full(len(emit), -1, np.int64)
        nxt[split] = inv.reshape(-1)
        levels.append(nxt)
    return levels


def emitter_tree(el, emit) -> EmitterTree:
    levels = level_ids(el, emit)
    L = len(levels)
    counts = [int(ids.max()) + 1 for ids in levels]
    # each node's path (its ids at levels 0..l, -1 below): pre-order by lexsort
    path = np.full((sum(counts), L), -1, np.int64)
    level = np.repeat(np.arange(L), counts)
    base = np.concatenate([[0], np.cumsum(counts)])
    for l, ids in enumerate(levels):
        has = ids >= 0
        for k in range(l + 1):
            path[base[l] + ids[has], k] = levels[k][has]
    order = np.lexsort(path.T[::-1])
    gid_of = np.empty(len(order), np.int64)
    gid_of[order] = np.arange(len(order))
    N = len(order)
    level = level[order]
    gid = [np.where(ids >= 0, gid_of[base[l] + np.maximum(ids, 0)], -1) for l, ids in enumerate(levels)]
    leaf_of = gid[0].copy()
    for g in gid[1:]:
        leaf_of = np.where(g >= 0, g, leaf_of)
    srt = np.argsort(leaf_of, kind="stable")
    members = emit[srt]
    pos = np.empty(len(emit), np.int64)
    pos[srt] = np.arange(len(emit))

    power = el.area[emit, None] * el.emission[emit]                  # (m,3)
    pw = power.sum(1)
    centre, nrm, P = np.zeros((N, 3)), np.zeros((N, 3)), np.zeros((N, 3))
    area, radius = np.zeros(N), np.zeros(N)
    lo, hi = np.full(N, len(emit), np.int64), np.zeros(N, np.int64)
    parent = np.full(N, -1, np.int64)
    for l, g in enumerate(gid):
        has = np.flatnonzero(g >= 0)
        ids = levels[l][has]
        k = counts[l]
        nodes = gid_of[base[l] + np.arange(k)]
        Pl = np.zeros((k, 3))
        np.add.at(Pl, ids, power[has])
        wsum = np.maximum(np.bincount(ids, pw[has], k), 1e-300)
        cl = np.stack([np.bincount(ids, pw[has] * el.centroid[emit[has], j], k) for j in range(3)], 1) / wsum[:, None]
        nl = np.stack([np.bincount(ids, el.area[emit[has]] * el.normal[emit[has], j], k) for j in range(3)], 1)
        nl /= np.maximum(np.linalg.norm(nl, axis=1), 1e-300)[:, None]
        rl = np.zeros(k)
        np.maximum.at(rl, ids, np.linalg.norm(el.centroid[emit[has]] - cl[ids], axis=1) + 0.5 * el.diameter[emit[has]])
        P[nodes], centre[nodes], nrm[nodes] = Pl, cl, nl
        area[nodes], radius[nodes] = np.bincount(ids, el.area[emit[has]], k), rl
        np.minimum.at(lo, g[has], pos[has])
        np.maximum.at(hi, g[has], pos[has] + 1)
        if l:
            parent[g[has]] = gid[l - 1][has]
    kids = np.flatnonzero(parent >= 0)
    child = kids[np.argsort(parent[kids], kind="stable")]
    child_start = np.concatenate([[0], np.cumsum(np.bincount(parent[kids], minlength=N))]).astype(np.int64)
    return EmitterTree(centre, nrm, area, P, P.sum(1), radius, lo, hi, members, child_start, child,
                       parent, level, np.flatnonzero(level == 0))

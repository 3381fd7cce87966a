"""What the corners' final gather (transport/corners.py) reads from the hierarchy.

The gather evaluates each corner at its own point: the near field and the
emitters pair by pair, the rest of its element's incident light rescaled by
how much of it the corner sees. With the full matrix it reads single entries
and whole rows; the hierarchy has neither cheaply, so it gives:

- `near_pairs`: its element links that the full matrix would call near
  (transport/nearfield.py's criterion: closer than NEAR_RATIO times the two
  diameters, and facing), the pairs gathered point by point;
- `entries(a, b)`: G for element pairs, from the element links (the solve's
  own values), computed afresh by the matrix's rules for a pair the links
  hold inside a cluster link;
- `far_sources`: each element's strongest far sources, the rays the corners
  probe their element's far field with. Candidates are the element's own
  element links (near pairs and emitters left out) and every cluster link of
  its leaf and of the leaf's ancestors, weighed by the link's G from the
  element to the node (A_e (n_e . D) V / pi (-N_q . D) / |D|^4, N_q the
  node's summed area-weighted normal) and aimed at the node's middle member.
"""
from __future__ import annotations

import numpy as np

from ..transport.nearfield import NEAR_RATIO, facing
from . import link_kernels as lk
from .links import element_pairs


def area_normals(tree, an):
    """(N,3) sum of A_j n_j over each node's members, an (n,3) per element."""
    out = np.zeros((tree.n_nodes, 3))
    out[tree.leaf_of] = an
    for ids in reversed(tree.levels):
        p = ids[tree.child[ids, 0] >= 0]
        out[p] = out[tree.child[p, 0]] + out[tree.child[p, 1]]
    return out


def _by(keys, n):
    """(start, order) of links grouped by `keys` in [0, n): links order[start[k]:start[k+1]]
    have key k (int32 order: 4 bytes a link, where a CSR copy of the links took 24)."""
    order = np.argsort(keys, kind="stable").astype(np.int32)
    start = np.zeros(n + 1, np.int64)
    np.cumsum(np.bincount(keys, minlength=n), out=start[1:])
    return start, order


class GatherView:
    """The gather's reads (module docstring) over a HierarchyMatrix's links."""

    def __init__(self, H, el, ff):
        self.H, self.el, self.ff = H, el, ff
        L, n = H.links, el.n
        a, b = L.a.astype(np.int64), L.b.astype(np.int64)
        order = np.argsort(a * n + b)
        self._key = (a * n + b)[order]
        self._g = L.g[order].astype(np.float64)
        # near: the matrix's near tier among the element links, facing
        d2 = ((el.centroid[a] - el.centroid[b]) ** 2).sum(1)
        span = el.diameter[a] + el.diameter[b]
        near = d2 < (NEAR_RATIO * span) ** 2
        k = np.flatnonzero(near)
        if len(k):
            k = k[facing(el, ff._pts, ff._plane_d, a[k], b[k])]
        self._near = np.zeros(len(a), bool)
        self._near[k] = True
        self.near_pairs = (a[k], b[k])
        self._groups = None           # far_sources' link orderings, made on first use

    entry_access = False      # entries() serves the near pairs only; far_sources() replaces rows
    whole = True

    def times(self, X):
        return self.H.times(X)

    def entries(self, a, b):
        a, b = np.asarray(a, np.int64), np.asarray(b, np.int64)
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        key = lo * self.el.n + hi
        pos = np.clip(np.searchsorted(self._key, key), 0, max(len(self._key) - 1, 0))
        found = (self._key[pos] == key) if len(self._key) else np.zeros(len(key), bool)
        g = np.where(found, self._g[pos] if len(self._key) else 0.0, 0.0)
        miss = np.flatnonzero(~found & (lo != hi))
        if len(miss):
            g[miss] = element_pairs(self.ff, lo[miss], hi[miss])
        c = self.H.c
        return g * c[a] * c[b]

    def far_sources(self, ue, k, skip):
        """(len(ue), k) element ids (sorted, -1 padded to the first) and their
        weights (0 where padded): each element's k strongest far sources."""
        H, el = self.H, self.el
        t, L = H.tree, H.links
        ue = np.asarray(ue, np.int64)
        if self._groups is None:      # once: the gather asks block by block
            self._groups = (_by(L.a, el.n) + _by(L.b, el.n) + _by(L.p, t.n_nodes) + _by(L.q, t.n_nodes),
                            area_normals(t, el.area[:, None] * el.normal), t.order[(t.lo + t.hi) // 2])
        (ga, oa, gb, ob, gp, op, gq, oq), an, rep = self._groups
        top = np.full((len(ue), k), -1, np.int64)
        w = np.zeros((len(ue), k))
        args = (t.leaf_of, t.parent, L.a, L.b, L.g, self._near, ga, oa, gb, ob,
                L.p, L.q, L.coef, gp, op, gq, oq, el.centroid, el.normal, el.area,
                an, t.centre, rep, np.asarray(skip, bool))
        run = lk.far_sources if lk.AVAILABLE else _far_sources_numpy
        # on the ray threads (the kernel releases the GIL), a share of the elements each
        cuts = np.linspace(0, len(ue), self.ff.vis.threads + 1).astype(np.int64)
        self.ff.vis.map(lambda ab: run(ue[ab[0]:ab[1]], *args, top[ab[0]:ab[1]], w[ab[0]:ab[1]]),
                        [(a, b) for a, b in zip(cuts[:-1], cuts[1:]) if b > a])
        return top, w


def _expand(start, order, keys):
    """(row, link) for every link grouped under each of `keys` (rows 0..len(keys)-1)."""
    cnt = start[keys + 1] - start[keys]
    row = np.repeat(np.arange(len(keys)), cnt)
    pos = np.repeat(start[keys], cnt) + np.arange(len(row)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    return row, order[pos].astype(np.int64)


def _far_sources_numpy(ue, leaf_of, parent, La, Lb, Lg, near, ga, oa, gb, ob, Lp, Lq, Lc, gp, op, gq, oq,
                       cen, nrm, area, an, centre, rep, skip, top, w):
    """link_kernels.far_sources in numpy, a block of elements at a time."""
    k = top.shape[1]
    for lo in range(0, len(ue), 4096):
        e = ue[lo:lo + 4096]
        rows, js, vals = [], [], []
        # element links: the other end, near pairs left out
        for start, order, other in ((ga, oa, Lb), (gb, ob, La)):
            r, l = _expand(start, order, e)
            keep = ~near[l]
            rows.append(r[keep]), js.append(other[l[keep]].astype(np.int64)), vals.append(Lg[l[keep]].astype(np.float64))
        # cluster links of the leaf and every ancestor, either end
        node = leaf_of[e].copy()
        live = np.arange(len(e))
        while len(live):
            nd = node[live]
            for start, order, other in ((gp, op, Lq), (gq, oq, Lp)):
                r, l = _expand(start, order, nd)
                r = live[r]
                qn = other[l].astype(np.int64)
                D = centre[qn] - cen[e[r]]
                r2 = np.einsum("ij,ij->i", D, D)
                ca = np.einsum("ij,ij->i", nrm[e[r]], D)
                cb = -np.einsum("ij,ij->i", an[qn], D)
                ok = (ca > 0) & (cb > 0)
                val = area[e[r]] * Lc[l].astype(np.float64) * ca * cb / np.maximum(r2 * r2, 1e-300)
                rows.append(r[ok]), js.append(rep[qn][ok]), vals.append(val[ok])
            node[live] = parent[nd]
            live = live[node[live] >= 0]
        r, j, v = np.concatenate(rows), np.concatenate(js), np.concatenate(vals)
        keep = ~skip[j] & (v > 0)
        r, j, v = r[keep], j[keep], v[keep]
        o = np.lexsort((j, -v, r))            # by element, strongest first (ties: the lower id)
        r, j, v = r[o], j[o], v[o]
        rank = np.arange(len(r)) - np.searchsorted(r, r, side="left")
        m = rank < k
        tt = np.full((len(e), k), -1, np.int64)
        ww = np.zeros((len(e), k))
        tt[r[m], rank[m]], ww[r[m], rank[m]] = j[m], v[m]
        # sorted by element id, the padding (-1, weight 0) first, as the compiled kernel leaves them
        s = np.argsort(tt, axis=1, kind="stable")
        top[lo:lo + len(e)] = np.take_along_axis(tt, s, 1)
        w[lo:lo + len(e)] = np.take_along_axis(ww, s, 1)

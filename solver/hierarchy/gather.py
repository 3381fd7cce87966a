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
from ..transport import kernels
from . import link_kernels as lk
from . import product_kernels as pk
from .links import element_pairs


def area_normals(tree, an):
    """(N,3) sum of A_j n_j over each node's members, an (n,3) per element."""
    out = np.zeros((tree.n_nodes, 3))
    out[tree.leaf_of] = an
    for ids in reversed(tree.levels):
        p = ids[tree.child[ids, 0] >= 0]
        out[p] = out[tree.child[p, 0]] + out[tree.child[p, 1]]
    return out


NEAR_CHUNK = 1 << 18       # element links per pass of the near test (its temporaries: ~100 bytes a link)


def group_by(keys, n):
    """(start, order) of links grouped by `keys` in [0, n): links order[start[k]:start[k+1]]
    have key k. int32 order: 4 bytes a link, where a CSR copy of the links took 24;
    compiled, a counting pass (argsort's int64 result took 8 bytes a link more)."""
    start = np.zeros(n + 1, np.int64)
    np.cumsum(np.bincount(keys, minlength=n), out=start[1:])
    if kernels.AVAILABLE:
        order = np.empty(len(keys), np.int32)
        kernels.group_order(keys, start, order)
    else:
        order = np.argsort(keys, kind="stable").astype(np.int32)
    return start, order


def _starts(keys, n):
    """The offsets (n + 1,) of sorted `keys` in [0, n)."""
    start = np.zeros(n + 1, np.int64)
    np.cumsum(np.bincount(keys, minlength=n), out=start[1:])
    return start


def _find(start, b, lo, hi):
    """Positions of the element links (lo, hi) among links sorted by (a, b) with
    a's offsets `start`, and whether each is there: a binary search of hi inside
    lo's run of b, all queries at once (the runs are a few hundred links);
    compiled, one loop (the numpy rounds were the largest main-thread part of
    the 50k floor's corners, benchmarks/README.md, session 7)."""
    if pk.AVAILABLE:
        lo, hi = np.ascontiguousarray(lo, np.int64), np.ascontiguousarray(hi, np.int64)
        pos, found = np.empty(len(lo), np.int64), np.empty(len(lo), bool)
        pk.find_pairs(start, b, lo, hi, pos, found)
        return pos, found
    left, right = start[lo], start[lo + 1]
    end = right.copy()
    act = np.flatnonzero(left < right)
    while len(act):
        mid = (left[act] + right[act]) // 2
        go = b[mid] < hi[act]
        left[act[go]] = mid[go] + 1
        right[act[~go]] = mid[~go]
        act = act[left[act] < right[act]]
    found = left < end
    found[found] = b[left[found]] == hi[found]
    return left, found


class GatherView:
    """The gather's reads (module docstring) over a HierarchyMatrix's links."""

    def __init__(self, H, el, ff):
        self.H, self.el, self.ff = H, el, ff
        L, n = H.links, el.n
        # the element links are sorted by (a, b) (HierarchyMatrix): entries() searches
        # them in place, where a sorted int64 key and a float64 copy of G took 16 bytes a link
        self._start = _starts(L.a, n)
        # near: the matrix's near tier among the element links, facing (in passes:
        # int64 ids and float64 distances of every link at once took ~50 bytes a link)
        self._near = np.zeros(len(L.a), bool)
        for lo in range(0, len(L.a), NEAR_CHUNK):
            a = L.a[lo:lo + NEAR_CHUNK].astype(np.int64)
            b = L.b[lo:lo + NEAR_CHUNK].astype(np.int64)
            d2 = ((el.centroid[a] - el.centroid[b]) ** 2).sum(1)
            span = el.diameter[a] + el.diameter[b]
            k = np.flatnonzero(d2 < (NEAR_RATIO * span) ** 2)
            if len(k):
                k = k[facing(el, ff._pts, ff._plane_d, a[k], b[k])]
            self._near[lo + k] = True
        self._groups = None           # far_sources' link orderings, made on first use
        self._table = None            # every element's far sources (prepare_far_sources)

    @property
    def near_pairs(self):
        """(a, b) int32: the element links marked near, in the links' order (made
        when asked, not held: 8 bytes a pair, ~30 MB on the 200k floor)."""
        L = self.H.links
        return L.a[self._near], L.b[self._near]

    def neighbours(self, chunk=1 << 20):
        """CSR (start, members) of each element's near partners both ways, int32
        members: corners._neighbours(n, near_pairs) entry for entry (each
        element's partners where it is the a end, in the links' order, then
        where it is the b end, in the links' order), built a chunk at a time
        without its concatenated copies and int64 argsort (~120 MB passing
        through on the 200k floor). The links are sorted by (a, b), so each
        a end's run is contiguous; the b ends are grouped by a counting pass."""
        n = self.el.n
        a, b = self.near_pairs
        m = len(a)
        ca = np.bincount(a, minlength=n)
        start = np.zeros(n + 1, np.int64)
        np.cumsum(ca + np.bincount(b, minlength=n), out=start[1:])
        members = np.empty(2 * m, np.int32)
        ga = _starts(a, n)
        for lo in range(0, m, chunk):
            x = a[lo:lo + chunk].astype(np.int64)
            members[start[x] + np.arange(lo, lo + len(x)) - ga[x]] = b[lo:lo + chunk]
        gb, ob = group_by(b, n)
        for lo in range(0, m, chunk):
            k = ob[lo:lo + chunk]
            x = b[k].astype(np.int64)
            members[start[x] + ca[x] + np.arange(lo, lo + len(k)) - gb[x]] = a[k]
        return start, members

    entry_access = False      # entries() serves the near pairs only; far_sources() replaces rows
    whole = True

    def times(self, X):
        return self.H.times(X)

    def entries(self, a, b):
        a, b = np.asarray(a, np.int64), np.asarray(b, np.int64)
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        L = self.H.links
        pos, found = _find(self._start, L.b, lo, hi)
        g = np.zeros(len(lo))
        g[found] = L.g[pos[found]]
        miss = np.flatnonzero(~found & (lo != hi))
        if len(miss):
            g[miss] = element_pairs(self.ff, lo[miss], hi[miss])
        c = self.H.c
        return g * c[a] * c[b]

    def release_groups(self):
        """Let go of far_sources' link orderings and table (made again on a later
        call): the gather reads them in its blocks only, and the orderings are 4
        bytes a link (~90 MB with their offsets on the 200k floor)."""
        self._groups = self._table = None

    def prepare_far_sources(self, k, skip, chunk=1 << 15):
        """Every element's far sources at once (far_sources over all elements, a
        chunk at a time), kept as an (n, k) table of int32 ids and float64
        weights (12 bytes an entry: 38 MB on the 200k floor at k = 16), and the
        link orderings let go: the corners' blocks then read the table, not the
        orderings (90 MB there). Each element's sources are its own whoever
        asks, so the blocks get the same rows bit for bit."""
        n = self.el.n
        skip = np.asarray(skip, bool)
        top, w = np.empty((n, k), np.int32), np.empty((n, k))
        for lo in range(0, n, chunk):
            t, ww = self.far_sources(np.arange(lo, min(n, lo + chunk)), k, skip)
            top[lo:lo + len(t)], w[lo:lo + len(t)] = t, ww
        self._groups = None
        self._table = (k, skip.copy(), top, w)

    def far_sources(self, ue, k, skip):
        """(len(ue), k) element ids (sorted, -1 padded to the first) and their
        weights (0 where padded): each element's k strongest far sources."""
        H, el = self.H, self.el
        t, L = H.tree, H.links
        ue = np.asarray(ue, np.int64)
        tab = self._table
        if tab is not None and tab[0] == k and np.array_equal(tab[1], skip):
            return tab[2][ue].astype(np.int64), tab[3][ue]
        if self._groups is None:      # once: the gather asks block by block
            # (the element links are sorted by a, and the cluster links by p
            # (matrix.sort_cluster_links): those sides need only the offsets, an
            # empty order; 4 bytes a cluster link, 48 MB on the 200k floor)
            by_p = ((_starts(L.p, t.n_nodes), np.zeros(0, np.int32)) if np.all(L.p[1:] >= L.p[:-1])
                    else group_by(L.p, t.n_nodes))
            self._groups = ((self._start,) + group_by(L.b, el.n) + by_p + group_by(L.q, t.n_nodes),
                            area_normals(t, el.area[:, None] * el.normal), t.order[(t.lo + t.hi) // 2])
        (ga, gb, ob, gp, op, gq, oq), an, rep = self._groups
        top = np.full((len(ue), k), -1, np.int64)
        w = np.zeros((len(ue), k))
        args = (t.leaf_of, t.parent, L.a, L.b, L.g, self._near, ga, gb, ob,
                L.p, L.q, L.coef, gp, op, gq, oq, el.centroid, el.normal, el.area,
                an, t.centre, rep, np.asarray(skip, bool))
        run = lk.far_sources if lk.AVAILABLE else _far_sources_numpy
        # on the ray threads (the kernel releases the GIL), a share of the elements each
        cuts = np.linspace(0, len(ue), self.ff.vis.threads + 1).astype(np.int64)
        self.ff.vis.map(lambda ab: run(ue[ab[0]:ab[1]], *args, top[ab[0]:ab[1]], w[ab[0]:ab[1]]),
                        [(a, b) for a, b in zip(cuts[:-1], cuts[1:]) if b > a])
        return top, w


def _expand(start, order, keys):
    """(row, link) for every link grouped under each of `keys` (rows 0..len(keys)-1);
    order None: the links are sorted by key."""
    cnt = start[keys + 1] - start[keys]
    row = np.repeat(np.arange(len(keys)), cnt)
    pos = np.repeat(start[keys], cnt) + np.arange(len(row)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    return row, pos if order is None else order[pos].astype(np.int64)


def _far_sources_numpy(ue, leaf_of, parent, La, Lb, Lg, near, ga, gb, ob, Lp, Lq, Lc, gp, op, gq, oq,
                       cen, nrm, area, an, centre, rep, skip, top, w):
    """link_kernels.far_sources in numpy, a block of elements at a time."""
    k = top.shape[1]
    for lo in range(0, len(ue), 4096):
        e = ue[lo:lo + 4096]
        rows, js, vals = [], [], []
        # element links: the other end, near pairs left out
        for start, order, other in ((ga, None, Lb), (gb, ob, La)):
            r, l = _expand(start, order, e)
            keep = ~near[l]
            rows.append(r[keep]), js.append(other[l[keep]].astype(np.int64)), vals.append(Lg[l[keep]].astype(np.float64))
        # cluster links of the leaf and every ancestor, either end
        node = leaf_of[e].copy()
        live = np.arange(len(e))
        while len(live):
            nd = node[live]
            for start, order, other in ((gp, op if len(op) else None, Lq), (gq, oq, Lp)):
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

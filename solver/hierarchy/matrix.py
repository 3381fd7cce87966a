"""The hierarchy as a row storage: G @ X through the links by pull, transfer, push.

For a cluster link (p, q) with unit direction d (centre p -> centre q), every
member of each end faces the other (links.py), so the throughput of a member
pair is linear in both normals:

    G_ij = A_i (n_i . d) * V / (pi r^2) * A_j (-n_j . d)          i in p, j in q

and the sum over j in q of G_ij X_j needs only W_q = sum_j A_j n_j X_j, the
node's area-weighted normal times X (a 3 x c "vector power", pulled up the tree
from the leaves). Each link adds coef * d (x) (-d . W_q) to an irradiance
vector at p (and the mirror term at q); pushed down the tree, element i gets
A_i n_i . H. Element pairs at the leaves add their own G_ab. So one product
costs O(links + nodes), and G stays exactly symmetric.

The closure scaling and the row cap are a diagonal c (G' = C G C), applied
around the product.
"""
from __future__ import annotations

import numpy as np

from ..iterate.rows import Rows
from ..iterate.sweeps import conjugate_gradients
from ..transport import kernels
from ..transport.closure import sinkhorn
from ..transport.gap import SlitOperator, set_cover_pairs
from .apart import clustered_apart
from .gather import GatherView, group_by
from . import product_kernels as pk
from .links import refine, separations
from .tree import build_tree


LINK_CHUNK = 1 << 18


def _field(d, k, W, M):
    """What sources (monopole W, dipole M; (L,3,c), (L,3,3,c)) send along links
    of separation d (L,3) and visibility / pi `k` (L,): the irradiance vector h
    at the receiver's centre and its gradient g, to first order in the members'
    offsets. G_ij = -A_i A_j k n_i^T T(D) n_j with T(D) = D D^T / |D|^4 and
    D = d + v_j - u_i expanded about d (docs/solver.md, "Hierarchy")."""
    r2 = np.einsum("la,la->l", d, d)
    i4 = 1.0 / (r2 * r2)
    i6 = i4 / r2
    dW = np.einsum("la,lac->lc", d, W)                              # d . W
    TW = d[:, :, None] * (dW * i4[:, None])[:, None, :]             # T W
    MTd = np.einsum("lakc,la->lkc", M, d)                           # M^T d
    trM = M[:, 0, 0] + M[:, 1, 1] + M[:, 2, 2]
    dMd = np.einsum("lkc,lk->lc", MTd, d)
    S = (MTd + d[:, :, None] * trM[:, None, :]) * i4[:, None, None] \
        - 4.0 * d[:, :, None] * (dMd * i6[:, None])[:, None, :]     # sum_k dT/dk M[:, k]
    h = -k[:, None, None] * (TW - S)
    eye = np.eye(3)[None, :, :, None]
    g = (dW[:, None, None, :] * eye + d[:, :, None, None] * W[:, None, :, :]) * i4[:, None, None, None] \
        - 4.0 * (dW * i6[:, None])[:, None, None, :] * (d[:, :, None] * d[:, None, :])[:, :, :, None]
    return h, -k[:, None, None, None] * g


def _scatter(acc, idx, val):
    """acc[idx] += val for repeated idx, one bincount per component."""
    N = len(acc)
    flat = val.reshape(len(idx), -1)
    out = acc.reshape(N, -1)
    for j in range(flat.shape[1]):
        out[:, j] += np.bincount(idx, flat[:, j], minlength=N)


def sort_element_links(links):
    """The element links sorted by (a, b), in place: the corners' gather then finds
    a pair by a search in a's run (gather.py) and groups them by a with offsets
    alone. Compiled, two stable counting passes (by b, then by a) with int32
    orders; else numpy's lexsort. The product sums them in another order, so
    its rounding (1e-16) changes, not its value."""
    a, b = links.a, links.b
    if len(a) == 0:
        return
    if kernels.AVAILABLE:
        _, by_b = group_by(b, int(b.max()) + 1)
        _, by_a = group_by(a[by_b], int(a.max()) + 1)
        order = by_b[by_a]
        del by_a, by_b
    else:
        order = np.lexsort((b, a))
    links.a = a[order]
    del a
    links.b = b[order]
    del b
    links.g = links.g[order]


def sort_cluster_links(links):
    """The cluster links sorted by p, stable, in place: the compiled product's
    transfer then reads and writes each p once a run (product_kernels.py) and
    the corners' gather groups them by p with offsets alone. Compiled, a
    counting pass and each array permuted in place (no copy, 4 bytes a link an
    array); else numpy's argsort."""
    p = links.p
    if len(p) == 0:
        return
    if kernels.AVAILABLE:
        _, order = group_by(p, int(p.max()) + 1)
        seen = np.zeros(len(p), bool)
        for x in (links.p, links.q, links.coef):
            seen[:] = False
            pk.permute_rows(x.reshape(len(p), -1), order, seen)
        return
    order = np.argsort(p, kind="stable")
    links.p, links.q, links.coef = (x[order] for x in (links.p, links.q, links.coef))


TRANSFER_SPLIT = 1 << 16      # cluster links from which the compiled transfer runs on the pool's threads
PER_CHANNEL_NODES = 1 << 18   # trees with more nodes (the 200k floor's 403k) take the product a channel at a time:
                              # its pull and push arrays (W, M, H, Gr: 192 bytes a node a channel) are then 77 MB
                              # there, not 232; compiled, a channel at a time costs 1.43x the CPU of all three at
                              # once (50k floor, benchmarks/README.md, session 7)


class HierarchyMatrix(Rows):
    whole = True              # times() and sweeps() work
    entry_access = False      # no cheap single entries: the corners' gather needs a matrix

    def __init__(self, tree, links, area_open, normal, centroid, pool=None):
        """`pool`: the ray threads (geometry.visibility.Visibility, its `map` and
        `threads`), which the compiled transfer shares out between (None: one thread)."""
        self.tree = tree
        self.links = links
        self.pool = pool
        sort_element_links(links)
        sort_cluster_links(links)
        self.n = n = len(area_open)
        self.rows_computed = 0
        self.c = np.ones(n)
        self.slits = None         # gap.SlitOperator once open_slits() ran
        t = tree
        # per leaf node: its element's open area times normal
        self._leaf = t.leaf_of
        self._an = area_open[:, None] * normal          # (n,3)
        self._offset = centroid - tree.centre[tree.leaf_of]   # element centroid about its leaf's centre
        self._inner_levels = []
        for ids in t.levels:
            inner = ids[t.child[ids, 0] >= 0]
            if len(inner):
                self._inner_levels.append(inner)
        # the compiled pull and push walk the inner nodes in one array each
        self._inner_down = np.concatenate(self._inner_levels) if self._inner_levels else np.zeros(0, np.int64)
        self._inner_up = (np.concatenate(self._inner_levels[::-1]) if self._inner_levels
                          else np.zeros(0, np.int64))

    @property
    def nbytes(self):
        return self.links.nbytes

    # ------------------------------------------------------------ product
    def _raw_times(self, X):
        t, L = self.tree, self.links
        X = np.asarray(X, float)
        if X.ndim == 2 and X.shape[1] > 1 and t.n_nodes > PER_CHANNEL_NODES:
            # a channel at a time: the pull, transfer and push arrays for one
            # channel, not three (PER_CHANNEL_NODES); the same sums per channel
            return np.stack([self._raw_times(X[:, j]) for j in range(X.shape[1])], 1)
        one = X.ndim == 1
        if one:
            X = X[:, None]
        c = X.shape[1]
        N = t.n_nodes
        if pk.AVAILABLE:
            out = self._compiled_times(X)
            return out[:, 0] if one else out
        # pull: monopole W = sum A n X and dipole M = sum A X n (x) u about each centre
        W = np.zeros((N, 3, c))
        M = np.zeros((N, 3, 3, c))
        w = self._an[:, :, None] * X[:, None, :]                     # (n,3,c)
        W[self._leaf] = w
        M[self._leaf] = w[:, :, None, :] * self._offset[:, None, :, None]
        for inner in reversed(self._inner_levels):                  # deepest first
            for k in (0, 1):
                ch = t.child[inner, k]
                shift = t.centre[ch] - t.centre[inner]
                W[inner] += W[ch]
                M[inner] += M[ch] + W[ch][:, :, None, :] * shift[:, None, :, None]
        # transfer: each link both ways, in chunks (temporaries of ~100 bytes a link)
        H = np.zeros((N, 3, c))
        Gr = np.zeros((N, 3, 3, c))
        if kernels.AVAILABLE:
            kernels.link_transfer(L.p, L.q, L.coef, t.centre, W, M, H, Gr)
        else:
            for lo in range(0, len(L.p), LINK_CHUNK):
                sl = slice(lo, lo + LINK_CHUNK)
                p, q = L.p[sl], L.q[sl]
                k, d = L.coef[sl].astype(np.float64), separations(t.centre, p, q).astype(np.float64)
                for src, rec, sign in ((p, q, 1.0), (q, p, -1.0)):
                    h, g = _field(sign * d, k, W[src], M[src])
                    _scatter(H, rec, h)
                    _scatter(Gr, rec, g)
        for inner in self._inner_levels:                            # push: root first
            for k in (0, 1):
                ch = t.child[inner, k]
                shift = t.centre[ch] - t.centre[inner]
                H[ch] += H[inner] + np.einsum("lakc,lk->lac", Gr[inner], shift)
                Gr[ch] += Gr[inner]
        Hl = H[self._leaf] + np.einsum("lakc,lk->lac", Gr[self._leaf], self._offset)
        out = np.einsum("ik,ikc->ic", self._an, Hl)
        if len(L.a):
            for ch in range(c):
                out[:, ch] += np.bincount(L.a, L.g * X[L.b, ch], minlength=self.n)
                out[:, ch] += np.bincount(L.b, L.g * X[L.a, ch], minlength=self.n)
        return out[:, 0] if one else out

    def _compiled_times(self, X):
        """_raw_times' pull, transfer, push and element links in the compiled
        kernels (product_kernels.py): the same sums in another order."""
        t, L = self.tree, self.links
        N, c = t.n_nodes, X.shape[1]
        X = np.ascontiguousarray(X)
        W = np.zeros((N, 3, c))
        M = np.zeros((N, 3, 3, c))
        pk.pull(self._inner_up, t.child, t.centre, self._leaf, self._an, self._offset, X, W, M)
        H, Gr = self._transfer(W, M, N, c)
        del W, M
        out = np.empty((self.n, c))
        pk.push(self._inner_down, t.child, t.centre, self._leaf, self._an, self._offset, H, Gr, out)
        if len(L.a):
            pk.element_links(L.a, L.b, L.g, X, out)
        return out

    def _transfer(self, W, M, N, c):
        """H, Gr of every cluster link (pk.transfer). On the pool's threads each
        takes a contiguous range of the links into arrays of its own (the q side
        lands anywhere), summed at the end: the same terms, summed in another
        order (within rounding of one thread's). Each thread past the first holds
        96 bytes a node a channel more while it runs."""
        L = self.links
        threads = 1 if self.pool is None else self.pool.threads
        if threads == 1 or len(L.p) < TRANSFER_SPLIT:
            H, Gr = np.zeros((N, 3, c)), np.zeros((N, 3, 3, c))
            pk.transfer(L.p, L.q, L.coef, self.tree.centre, W, M, H, Gr)
            return H, Gr
        b = np.linspace(0, len(L.p), threads + 1).astype(np.int64)

        def run(k):
            H, Gr = np.zeros((N, 3, c)), np.zeros((N, 3, 3, c))
            lo, hi = b[k], b[k + 1]
            pk.transfer(L.p[lo:hi], L.q[lo:hi], L.coef[lo:hi], self.tree.centre, W, M, H, Gr)
            return H, Gr
        parts = self.pool.map(run, range(threads))
        H, Gr = parts[0]
        for h, g in parts[1:]:
            H += h
            Gr += g
        return H, Gr

    def times(self, X):
        X = np.asarray(X, float)
        cX = X * (self.c if X.ndim == 1 else self.c[:, None])
        if self.slits is not None:
            out = self.slits.times(cX, self._raw_times)
        else:
            out = self._raw_times(cX)
        return out * (self.c if out.ndim == 1 else self.c[:, None])

    def open_slits(self, el, cav):
        """The lamp gaps' slits (transport/gap.py): the cavity pairs' G from the
        graded rule into the element links, then the slit operator beside the
        product. Before the closure and the cap (they scale the whole)."""
        L = self.links
        L.a, L.b, L.g = set_cover_pairs(el, cav, L.a, L.b, L.g)
        sort_element_links(L)          # pairs appended at the end: sorted again for the gather's searches
        self.slits = SlitOperator(el, cav, L.a, L.b, L.g, self._raw_times)
        return len(self.slits.c), self.slits.share

    def row(self, i):
        """G_i. by a product with a unit vector: O(links), for the rare caller."""
        e = np.zeros(self.n)
        e[i] = 1.0
        self.rows_computed += 1
        return self.times(e)

    def gather_view(self, el, ff):
        """What the corners' final gather reads (gather.py), built once."""
        if getattr(self, "_view", None) is None:
            self._view = GatherView(self, el, ff)
        return self._view

    def sweeps(self, st):
        """Preconditioned conjugate gradients, one product a step (`conjugate_gradients`)."""
        return conjugate_gradients(st, self.times)

    # -------------------------------------------- closure and the row-sum cap
    def row_sums(self, area):
        return self.times(np.ones(self.n)) / area

    def normalise_closed(self, area, active=None):
        d = sinkhorn(lambda v: self.times(v), area, active, iterations=50)
        self.c *= d

    def scale_symmetric(self, c):
        self.c *= c


def exitance_estimate(el, initial):
    """(n,) what each element will roughly send: its first bounce plus an ambient
    term (Cohen et al.'s: mean exitance times rho over 1 - mean rho), summed
    over channels. Only its ratios matter (the refinement oracle)."""
    A = el.area[:, None]
    rho = el.reflectance
    mean_b = (A * initial).sum(0) / A.sum()
    mean_rho = np.minimum((A * rho).sum(0) / A.sum(), 0.95)
    amb = rho * (mean_b / (1 - mean_rho))[None, :]
    est = (initial + amb).sum(1)
    return np.maximum(est, 1e-6 * max(float(est.max()), 1e-300))


def build(el, ff, initial, theta=0.5, tol=5e-4, rays=4, max_bytes=None, progress=None, shadow_factor=1.0):
    """The hierarchy over elements `el` with form factors `ff` (FormFactors);
    `initial` (n,3) the first-bounce exitance the oracle weighs links by.
    `progress(stats)`: links.refine's hook; None when it stopped the links.
    `shadow_factor`: links.refine's (SolveOptions.link_shadow_factor)."""
    tree = build_tree(el.centroid, el.normal, ff._area_open, el.tris.reshape(el.n, 6, 3),
                      special=clustered_apart(el, ff.vis, ff.open_frac))
    tree.with_estimates(exitance_estimate(el, initial), el.reflectance.max(1))
    links = refine(tree, ff, theta=theta, tol=tol, rays=rays, max_bytes=max_bytes, progress=progress,
                   shadow_factor=shadow_factor)
    if links is None:
        return None
    tree.release_refinement()
    return HierarchyMatrix(tree, links, ff._area_open, el.normal, el.centroid, pool=ff.vis)

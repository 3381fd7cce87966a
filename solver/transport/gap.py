"""Light that leaves the thin gap between a lamp and the ceiling it hangs under.

A lamp 1 cm under a ceiling and the ceiling above it form a cavity that is
closed but for a slit around the lamp's rim. Each face of the cavity sees
the other with F_cover (0.968 for 0.6 m squares 1 cm apart: the catalogue's
parallel rectangles), and the rest of its hemisphere, 1 - F_cover, is the
slit: light that leaves for the room at grazing angles. The form factors
sample that with a few rays between points of the two elements, and from
points 10-30 cm in from the rim every ray to the room meets the lamp: the
cells above a lamp had no row to the room at all, and a lamp's back a
third of its share (the furnished floor's rooms 3-5% dark against Cycles).

The near field gives F_cover well; what is missing is the slit. Each cavity
element c (a face with a close parallel face in front of it over its
outline, one of the two an emitter) misses m_c = 1 - F_cover(c) - R_c,
R_c being what its row already sends beyond the cover. It is sent where the
slit sends light: along the room row of the cavity's emitter element s (its
rays that passed the slit are a sample of the slit's directions), scaled to
m_c; G stays symmetric (G_ck += m_c A_c W_sk and G_kc likewise, with W_s
the room row of s over its sum).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry.emitter_split import CLOSE, near_pairs
from . import kernels
from .analytic import point_polygon_factor
from .nearfield import outlines

GRADED_POINTS = 16     # per side of a cavity pair's graded quadrature (cover_G)
PARALLEL = 0.99        # -n_c . n_j at least this: the two faces of a cavity are parallel and face each other
COVERED = 0.5          # a cavity element's cover takes at least this much of its hemisphere
FAILED = 0.1           # ... and its rays found less than this share of the slit: the slit term is for it
MIN_SHARE = 1e-3       # ... and it misses at least this share of its row
FILL_MARGIN = 1e-5     # the row is filled to 1 less this
ROOM_FLOOR = 1e-3      # a hierarchy row sending less than this share outside the cavities sends nothing


@dataclass
class Cavities:
    c: np.ndarray         # (P,) cavity elements, one entry per covering element
    j: np.ndarray         # (P,) the element covering c (close in front, facing it)
    source: np.ndarray    # (C,) per cavity element (unique c, sorted): the emitter whose room row is the slit's
    elements: np.ndarray  # (C,) the cavity elements, sorted
    twin_of: np.ndarray = None   # (T,) sorted emitter elements with a twin: the other side of a two-sided lamp
    twins: np.ndarray = None     # (T,) that twin

    @property
    def empty(self):
        return len(self.elements) == 0


def find_cavities(el) -> Cavities:
    """Pairs (c, j): j close in front of c (nearer than CLOSE of the larger
    diameter), parallel and facing it, over its outline (lateral offset under
    half the two diameters), one of the two an emitter and the other not."""
    none = Cavities(*(np.zeros(0, np.int64) for _ in range(6)))
    emits = el.emission.max(1) > 0
    if not emits.any():
        return none
    # receivers near emitters (every element against every element took 0.8 s
    # on the 4,802-element user box), then both ways round
    emit, recv = np.flatnonzero(emits), np.flatnonzero(~emits)
    if not len(recv):
        return none
    r, j = near_pairs(el.centroid[recv], el.diameter[recv], el.centroid[emit], el.diameter[emit])
    r, j = recv[r], emit[j]
    # parallel and facing first: the same test both ways round (the same products, so
    # the same bits), and many pairs fail it (a finely split lamp has 100k's of near
    # pairs: benchmarks/README.md, "The coarse levels' seconds")
    facing = np.einsum("pk,pk->p", el.normal[r], el.normal[j]) <= -PARALLEL
    r, j = r[facing], j[facing]
    r, j = np.concatenate([r, j]), np.concatenate([j, r])
    rel = el.centroid[j] - el.centroid[r]
    h = np.einsum("pk,pk->p", rel, el.normal[r])
    lateral = np.linalg.norm(rel - h[:, None] * el.normal[r], axis=1)
    dmax = np.maximum(el.diameter[r], el.diameter[j])
    # h > 0 with room to spare: the two sides of a two-sided lamp (one place,
    # opposite normals) are no cavity. The lateral bound with a margin: grid
    # neighbours sit exactly on it, and rounding decided them differently for
    # the same box at 1 mm and at 1 m
    reach = 0.5 * (el.diameter[r] + el.diameter[j]) * (1 - 1e-6)
    ok = (h > 1e-6 * dmax) & (h < CLOSE * dmax) & (lateral < reach)
    c, j = r[ok], j[ok]
    if not len(c):
        return none
    cells = np.unique(c)
    # the slit's emitter: c itself when it emits, else its covering emitter (the first)
    source = np.where(emits[cells], cells, -1)
    cov_emit = emits[j]
    first = np.full(el.n, -1)
    first[c[cov_emit][::-1]] = j[cov_emit][::-1]
    source = np.where(source >= 0, source, first[cells])
    ok = source >= 0
    twin_of, twins = _twins(el, np.unique(source[ok]))
    return Cavities(c, j, source[ok], cells[ok], twin_of, twins)


def _twins(el, src):
    """The other side of each two-sided emitter in `src` (the same centroid, the
    opposite normal): sorted (src with a twin, its twin)."""
    emit = np.flatnonzero(el.emission.max(1) > 0)
    r, j = near_pairs(el.centroid[src], el.diameter[src], el.centroid[emit], el.diameter[emit])
    s, t = src[r], emit[j]
    same = (np.linalg.norm(el.centroid[s] - el.centroid[t], axis=1) <= 1e-9 * el.diagonal) \
        & (np.einsum("pk,pk->p", el.normal[s], el.normal[t]) <= -PARALLEL)
    s, t = s[same], t[same]
    first = np.unique(s, return_index=True)[1]
    return s[first], t[first]


def _twin(cav: Cavities, s):
    """The other side of emitters s (array), -1 where none."""
    if not len(cav.twin_of):
        return np.full(len(s), -1)
    pos = np.clip(np.searchsorted(cav.twin_of, s), 0, len(cav.twin_of) - 1)
    return np.where(cav.twin_of[pos] == s, cav.twins[pos], -1)


def _share(sums, f_cover):
    """The missing share 1 - S of rows summing to S, at most the slit's own
    1 - cover (a row's sum also carries its quadrature's error, and on the
    hierarchy its links', which are not the slit's), 0 under MIN_SHARE: a slit that narrow (the Cornell box's lamp 0.1 mm
    under its ceiling: 5e-4) moves nothing, and 1 - S there is mostly float32
    rounding of the row (the same box at 1 mm and at 1 m differed by 3e-4 of
    it)."""
    m = np.minimum(1.0 - np.asarray(sums, float), 1.0 - np.asarray(f_cover, float))
    # filled to 1 - FILL_MARGIN, not 1: a row sum of exactly 1 sits on the
    # row-sum cap's edge, where float32 rounding decides (the box at 1 mm and
    # 1 m capped 2 and 3 rows)
    return np.where(m >= MIN_SHARE, m - FILL_MARGIN, 0.0)


def _needs_slit(f_cover, room, emits):
    """Cavity elements the slit term is for: over the lamp or under the
    ceiling (their cover at least COVERED of their hemisphere), and for a
    ceiling cell only where its rays missed the slit (it sends under FAILED
    of 1 - cover beyond the cavity). Where cells are a few gap heights across
    their rays do pass it (the user box's 3 cm cells 5 mm over the lamp found
    0.18-0.24 of 0.26-0.31 at the rim, 0.2 of it one row in), and what their
    rows still lack is not the slit's alone: a cell's slit looks down and out,
    and the user box is open at the front, so sending the whole deficit into
    the room made its walls 1-2% brighter, away from Cycles (3.6% -> 3.9% per
    corner with FAILED 0.5, 4.6% with no test). A lamp's back looks up
    through the slit at the ceiling beyond the rim, which is there in any
    room: its whole deficit is the slit's."""
    return (f_cover >= COVERED) & (emits | (room < FAILED * (1.0 - f_cover)))


def choose_views(cav: Cavities, room, emits):
    """Per cavity element, the element whose room row the slit's light from it
    follows, or -1 (`room` (n,): what each row sends outside the cavities).
    A lamp's back: its own rays through the slit (up, to the ceiling just
    beyond the rim, where its light goes), else its other side. A ceiling
    cell: the lamp's other side, which sees the room where the lamp is, else
    its own rays. Not its own first: it gets the term only where its rays
    missed the slit, and the few that passed are a poor sample (scaled up 5x
    they lit single elements; which of them pass a slit that thin flips with
    rounding). Never the back's: they go up, to the ceiling beyond the rim,
    which the cell's light, going down, never reaches (that took the user
    box's ceiling corners by the rim 3.7x too bright)."""
    c = cav.elements
    twin = _twin(cav, cav.source)          # the source is c itself where c emits
    t_ok = (twin >= 0) & (room[np.maximum(twin, 0)] > 0)
    own = room[c] > 0
    first = np.where(emits[c], np.where(own, c, -1), np.where(t_ok, twin, -1))
    second = np.where(emits[c], np.where(t_ok, twin, -1), np.where(own, c, -1))
    return np.where(first >= 0, first, second)


def slit_terms(G_rows, area, cav: Cavities):
    """What the slits add, from the rows of G (a callable i -> float64 row G_i.):
    per cavity element its missing share m (C,) (0 where its cover is under
    COVERED of its hemisphere: a face beside the lamp, not over it, or where
    no view has a room row), the views (V,) and their room rows over their
    sums W (V,n), and `which` (C,): each cavity element's view."""
    order = np.argsort(cav.c, kind="stable")
    cs, js = cav.c[order], cav.j[order]
    cover_of = lambda i: js[np.searchsorted(cs, i, "left"):np.searchsorted(cs, i, "right")]
    inside = np.unique(np.concatenate([cav.c, cav.j]))      # the cavities: the slits' light goes elsewhere
    rows, f_cover = {}, np.zeros(len(cav.elements))
    room = np.zeros(len(area))

    def room_row(i):
        if i not in rows:
            r = G_rows(i) / area[i]
            r[inside] = 0.0
            r[i] = 0.0
            rows[i] = r
            room[i] = r.sum()
        return rows[i]

    sums = np.zeros(len(cav.elements))
    for k, c in enumerate(cav.elements.tolist()):
        full = G_rows(c) / area[c]
        f_cover[k] = full[cover_of(c)].sum()
        sums[k] = full.sum()
        room_row(c)
    for t in _twin(cav, cav.source):
        if t >= 0:
            room_row(int(t))
    emits = np.zeros(len(area), bool)
    emits[cav.elements[cav.source == cav.elements]] = True     # a cavity element emitting is its own source
    view = choose_views(cav, room, emits)
    m = np.where(_needs_slit(f_cover, room[cav.elements], emits[cav.elements]) & (view >= 0), _share(sums, f_cover), 0.0)
    views, which = np.unique(np.where(view >= 0, view, cav.elements), return_inverse=True)
    W = np.stack([rows[int(v)] / room[v] if room[v] > 0 else np.zeros(len(area)) for v in views])
    return m, views, W, which


def _graded(N=GRADED_POINTS):
    """Nodes and weights on [0, 1] crowded towards both ends (Gauss-Legendre
    through s = t^3 / (t^3 + (1 - t)^3)): the point factor to a polygon 1 cm
    away falls from 1 to 1/2 within a centimetre of its outline, a layer the
    uniform midpoints of the near field step over (F 0.974 for 0.1 m cells
    3.3 mm from the lamp, against the catalogue's 0.968)."""
    x, w = np.polynomial.legendre.leggauss(N)
    t = 0.5 * (x + 1)
    a, b = t ** 3, (1 - t) ** 3
    s = a / (a + b)
    ds = 3 * t * t * (1 - t) ** 2 / (a + b) ** 2
    return s, 0.5 * w * ds


def cover_G(el, c, j, chunk=256):
    """G_cj for cavity pairs, unoccluded (nothing stands in a gap this thin),
    integrated over the smaller element of each pair with graded points and
    exactly (Lambert's contour formula) over the other."""
    small = np.where(el.area[c] <= el.area[j], c, j)
    other = np.where(el.area[c] <= el.area[j], j, c)
    ends, inv = np.unique(np.concatenate([small, other]), return_inverse=True)
    poly = outlines(el, ends)[0]               # the pairs' elements only (all of them: 15 ms at 4.8k)
    small, other = np.split(inv, 2)
    s, ws = _graded()
    S, T = np.meshgrid(s, s, indexing="ij")
    WST = np.outer(ws, ws).reshape(-1)
    S, T = S.reshape(-1), T.reshape(-1)
    out = np.zeros(len(c))
    for lo in range(0, len(c), chunk):
        q = poly[small[lo:lo + chunk]]                                 # (P,4,3) bilinear patches
        pts, jac = _patch_points(q, S, T)
        n = el.normal[ends[small[lo:lo + chunk]]]
        f = _factors(pts, n, poly[other[lo:lo + chunk]])
        out[lo:lo + chunk] = (f * jac * WST[None, :]).sum(1)
    return out


def _patch_points(q, S, T):
    """The bilinear patches q (P,4,3) at the parameters (S, T) (K,): points (P,K,3)
    and the area element |du x dv| (P,K), which collapses on a triangle's repeated
    vertex. Compiled when numba is there (the numpy was most of cover_G's time on
    a finely split lamp: benchmarks/README.md, "The coarse levels' seconds"), the
    same arithmetic in the same order either way, so the same bits."""
    if _COMPILED:
        pts, jac = np.empty((len(q), len(S), 3)), np.empty((len(q), len(S)))
        _patch_points_jit(np.ascontiguousarray(q, np.float64), np.ascontiguousarray(S, np.float64),
                          np.ascontiguousarray(T, np.float64), pts, jac)
        return pts, jac
    v0, v1, v2, v3 = q[:, 0, None], q[:, 1, None], q[:, 2, None], q[:, 3, None]
    Sx, Tx = S[None, :, None], T[None, :, None]
    pts = (1 - Sx) * (1 - Tx) * v0 + Sx * (1 - Tx) * v1 + Sx * Tx * v2 + (1 - Sx) * Tx * v3
    du = (1 - Tx) * (v1 - v0) + Tx * (v2 - v3)
    dv = (1 - Sx) * (v3 - v0) + Sx * (v2 - v1)
    return pts, np.linalg.norm(np.cross(du, dv), axis=-1)


_COMPILED = kernels.AVAILABLE
if _COMPILED:
    import numba
    from numba import njit

    _cache_dir_before = kernels.cache_by_module(__file__, __name__)

    @njit(nogil=True, cache=True)
    def _patch_points_jit(q, S, T, pts, jac):
        # numpy's order of operations exactly (its cross: a1 b2 - a2 b1, a2 b0 - a0 b2,
        # a0 b1 - a1 b0; its norm: the squares summed in order); numba contracts no
        # multiply-add without fastmath
        du = np.empty(3)
        dv = np.empty(3)
        for p in range(q.shape[0]):
            for k in range(S.shape[0]):
                s, t = S[k], T[k]
                w0, w1, w2, w3 = (1 - s) * (1 - t), s * (1 - t), s * t, (1 - s) * t
                for i in range(3):
                    pts[p, k, i] = w0 * q[p, 0, i] + w1 * q[p, 1, i] + w2 * q[p, 2, i] + w3 * q[p, 3, i]
                    du[i] = (1 - t) * (q[p, 1, i] - q[p, 0, i]) + t * (q[p, 2, i] - q[p, 3, i])
                    dv[i] = (1 - s) * (q[p, 3, i] - q[p, 0, i]) + s * (q[p, 2, i] - q[p, 1, i])
                c0 = du[1] * dv[2] - du[2] * dv[1]
                c1 = du[2] * dv[0] - du[0] * dv[2]
                c2 = du[0] * dv[1] - du[1] * dv[0]
                jac[p, k] = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)

    numba.config.CACHE_DIR = _cache_dir_before


def _factors(pts, n, poly):
    """(P,K) point factors from pts (P,K,3) with normals n (P,3) to polygons
    poly (P,4,3): compiled when numba is there (the numpy contour took 0.1 s
    of the user box's 4.8k-element bake for its 48 cavity pairs' 256 points
    each), the same formula either way (kernels._contour)."""
    if not kernels.AVAILABLE:
        return point_polygon_factor(pts, n[:, None, :], poly[:, None, :, :])
    f = np.empty(pts.shape[:2])
    kernels.point_polygons_factor(np.ascontiguousarray(pts, np.float64), np.ascontiguousarray(n, np.float64),
                                  np.ascontiguousarray(poly[:, None], np.float64), np.ones((len(poly), 1)), f)
    return f


def open_slits_packed(P, area, cav: Cavities, el):
    """open_slits_dense on the float16 tiles (packed.PackedMatrix), through its
    entries, rows and add_pairs, before any scaling (w = 1)."""
    if cav.empty:
        return 0, 0.0
    lo, hi = np.minimum(cav.c, cav.j), np.maximum(cav.c, cav.j)
    key, first = np.unique(lo.astype(np.int64) * el.n + hi, return_index=True)
    lo, hi = lo[first], hi[first]
    P.add_pairs(lo, hi, cover_G(el, lo, hi) - P.entries(lo, hi))
    m, src, W, which = slit_terms(P.row, area, cav)
    for k in np.flatnonzero(m > 0):
        c = int(cav.elements[k])
        add = (m[k] * area[c]) * W[which[k]]
        nz = np.flatnonzero(add)
        P.add_pairs(np.full(len(nz), c), nz, add[nz])
    return int((m > 0).sum()), float((m * area[cav.elements]).sum())


def open_slits_dense(G, area, cav: Cavities, el=None):
    """Add the slits' share to a dense G in place, symmetrically (with `el`, the
    cavity pairs' own G first, from cover_G). Returns (cavity elements given a
    share, sum of m_c A_c)."""
    if cav.empty:
        return 0, 0.0
    if el is not None:
        g = cover_G(el, cav.c, cav.j).astype(G.dtype)
        G[cav.c, cav.j] = g
        G[cav.j, cav.c] = g
    m, src, W, which = slit_terms(lambda i: G[i].astype(np.float64), area, cav)
    for k in np.flatnonzero(m > 0):
        c = int(cav.elements[k])
        add = ((m[k] * area[c]) * W[which[k]]).astype(G.dtype)
        G[c] += add
        G[:, c] += add
    return int((m > 0).sum()), float((m * area[cav.elements]).sum())


class SlitOperator:
    """The slits' share beside a product without cheap rows (the hierarchy's).

    G' x = G x + sum_c m_c A_c (e_c (W_v . x) + W_v x_c), with W_v = G_v. / N_v
    over the room (not inside any cavity) and N_v its sum, costs one product:
    with u_v = sum_{c: v(c) = v} m_c A_c x_c / N_v, G (x + u) holds G x plus
    the scatter G u, and the gather W_v . x comes from its row v. The parts
    of G u and of row v inside the cavities are taken from the element pairs
    there (`E`); cluster links of those few elements are left out of them.
    """

    def __init__(self, el, cav: Cavities, a, b, g, raw_times):
        """`a`, `b`, `g`: the element pairs (a < b) and their G, with the cavity
        pairs' G already set (set_cover_pairs); raw_times(X): G X."""
        n = el.n
        self.n = n
        inside = np.zeros(n, bool)
        inside[cav.c] = inside[cav.j] = True
        twin = _twin(cav, cav.source)
        keep = np.zeros(n, bool)
        keep[inside] = True
        keep[twin[twin >= 0]] = True
        m = keep[a] & keep[b]
        ea, eb, eg = a[m].astype(np.int64), b[m].astype(np.int64), g[m].astype(np.float64)
        self._E = (np.concatenate([ea, eb]), np.concatenate([eb, ea]), np.concatenate([eg, eg]))
        self.inside = inside
        sums = raw_times(np.ones(n))
        room = sums - self._E_times(inside.astype(float))          # what each row sends outside the cavities
        # under a thousandth of the row: the links' rounding, not rays that passed the slit
        room[inside & (room < ROOM_FLOOR * np.maximum(sums, 1e-300))] = 0.0
        emits = el.emission.max(1) > 0
        view = choose_views(cav, np.maximum(room, 0.0), emits)
        S = sums[cav.elements] / el.area[cav.elements]
        f_cover = self._E_times(np.ones(n), rows=cav.elements, cols=inside) / el.area[cav.elements]
        m_c = np.where(_needs_slit(f_cover, room[cav.elements] / el.area[cav.elements], emits[cav.elements])
                       & (view >= 0),
                       _share(S, f_cover), 0.0)
        live = m_c > 0
        self.c = cav.elements[live]
        self.v = view[live]
        self.mA = (m_c * el.area[cav.elements])[live]
        self.N = room[self.v]
        self.share = float(self.mA.sum())

    def _E_times(self, x, rows=None, cols=None):
        """(E x) over every element (or at `rows`), E's columns limited to the mask `cols`."""
        r, k, g = self._E
        if cols is not None:
            m = cols[k]
            r, k, g = r[m], k[m], g[m]
        x = np.asarray(x, float)
        if x.ndim == 1:
            out = np.bincount(r, g * x[k], minlength=self.n)
        else:
            out = np.stack([np.bincount(r, g * x[k, j], minlength=self.n) for j in range(x.shape[1])], 1)
        return out if rows is None else out[rows]

    def times(self, X, raw_times):
        """G' X from one raw product."""
        X = np.asarray(X, float)
        one = X.ndim == 1
        X2 = X[:, None] if one else X
        u = np.zeros_like(X2)
        np.add.at(u, self.v, (self.mA / self.N)[:, None] * X2[self.c])
        y = raw_times(X2 + u)
        Eu = self._E_times(u)
        Gx_v = y[self.v] - Eu[self.v]
        in_v = self._E_times(X2, rows=self.v, cols=self.inside)
        out = y
        out[self.inside] -= Eu[self.inside]                # slit light lands outside the cavities
        np.add.at(out, self.c, (self.mA / self.N)[:, None] * (Gx_v - in_v))
        return out[:, 0] if one else out


def set_cover_pairs(el, cav: Cavities, a, b, g):
    """The element pairs (a < b, G) with each cavity pair's G from cover_G,
    where the pair is an element link."""
    lo, hi = np.minimum(cav.c, cav.j), np.maximum(cav.c, cav.j)
    key_new = lo.astype(np.int64) * el.n + hi
    key_new, first = np.unique(key_new, return_index=True)
    lo, hi = lo[first], hi[first]
    val = cover_G(el, lo, hi)
    key = a.astype(np.int64) * el.n + b
    order = np.argsort(key, kind="stable")
    pos = np.searchsorted(key[order], key_new)
    pos_c = np.clip(pos, 0, len(key) - 1)
    found = (pos < len(key)) & (key[order][pos_c] == key_new) if len(key) else np.zeros(len(key_new), bool)
    g = g.copy()
    g[order[pos_c[found]]] = val[found].astype(g.dtype)
    # a cavity pair that is no element link is carried by a cluster link of
    # its ends' ancestors: adding it as well counted it twice (the Cornell
    # box's hierarchy went from 0.47% to 0.74% off the dense solve)
    return a, b, g

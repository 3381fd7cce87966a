"""The final gather: radiosity at each input corner's own point.

An element holds one value, its mean; Cycles bakes each corner at the corner's
point. Where light changes within an element (a concave edge, a contact line,
a shadow boundary, a lamp just under a surface) the mean is far from the value
at the corner. So each corner p of element e gets

    H(p) = D(p) + sum_{j in S} F(p, j) B_j + o(p) / o_e (H_e - D_e - sum_{j in S} F_ej B_j)

with H_e the element's incident irradiance from the solve, D the direct light
of the scene's lamps (at the element's samples, and at p), and S the elements
near e (the near-field pairs of the form-factor pass) plus every emitter
(a lamp split into more than POINT_EMITTERS elements: _many_emitters).
F(p, j) is the point-to-polygon contour factor (exact for an unoccluded
polygon, concave edges included) times the fraction of free rays from p to
points on the part of j in front of p (8 on a near quad, 18 on an emitter;
far emitters: the point kernel at each of the same 18 points whose ray is free). The far field (the last term)
keeps the element's own factors, which are accurate there, rescaled from the
element's open fraction o_e to o(p), the share of its strongest far sources
that the corner itself sees (far_field.far_openness): a corner under a block, or on a
wall's rim behind the wall it overlaps, gets none of it; and by the part of the
hemisphere the corner's near field leaves to it, over the element's
(far_field.far_share): on a concave edge the adjacent wall's near cells fill half the
corner's hemisphere, so it sees less of the far field than its element. The corner's
radiosity is then E_e + rho_e H(p).

Two refinements. A lamp hung just under a ceiling makes the ceiling over it a
second, very bright source whose light leaves the gap through the slit at
grazing angles and lands on the walls below the lamp's plane; an element that
straddles that plane holds it in its far term, which its corners above the
plane must not get: those corners gather the gap's cells point by point, as
near elements (extra_pairs.gap_corners, with_gap_pairs). And a near element is taken
linear in its plane rather than flat at its mean: after the first pass, each
element's slope is fitted to its own corners' values and each near pair reads
the element at its centroid as the corner sees it (near_slope.py; two passes,
reusing the first pass's factors and rays).

Each corner point is nudged into its face first (corner_points), as Cycles
nudges the corners it bakes.

With numba the geometry (factors, targets, rays, probes) runs in compiled
kernels (corner_kernels.py, `_compiled`: 2.4 M rays on the 4,801-quad user box, one
batch per ray thread); the numpy functions below are the fallback and the
reference both are tested against.
"""
from __future__ import annotations

import numpy as np

from .. import allocator
from . import corner_kernels, corner_select, emitter_picks, emitter_sums, extra_pairs, kernels, near_slope
from .extra_pairs import gap_corners, wide_sources, with_gap_pairs, with_wide_pairs
from .far_donor import buried_values, far_donors
from .far_field import FAR_PROBES, SEEN_NEAR, far_openness, far_share
from .analytic import clip_triangles, point_polygon_factor, subtriangle_points
from .direct import irradiance_at

INSET = 1e-4            # corner nudge into its face, of the scene diagonal (Cycles: 1e-4 m on a ~1 m scene)
EMITTER_LEVEL = 3       # 9 ray targets a triangle on an emitter (its shadows are the sharpest)
FAR_RATIO = 3.0         # an emitter this many of its diameters away: point kernel and rays to it
POINT_EMITTERS = 16     # up to this many emitter elements: each gathered at every corner
EMITTER_SAMPLES = 32    # more: rays to this many of them give each corner its share of the lamp
KERNEL_RATIO = 6.0      # ... and beyond this many of its diameters an emitter element is a point kernel
                        # (summed over hundreds, a kernel's 1e-3 error at 3 diameters shows)
CHUNK = 1 << 15         # (point, element) pairs per batch (numpy path)
POINTS_PER_BLOCK = 1 << 14   # corners gathered at a time (bounds the pairs' memory: ~100 MB a block on the floor)
PAIRS_PER_BLOCK = 1 << 17    # ... and their near pairs (_blocks; the 200k floor's 16k-corner blocks had 272k on average)
PICK_CHUNK = 2048        # corners whose many-emitter picks (3 x 32 x 3 floats each) and rays are held at once
JOB_SLOTS = 1 << 18     # ray targets per job of the compiled path (bounds its buffers: ~52 bytes a target, 13 MB a job)
SLOPE_TOL = 1e-2        # ... for the pairs whose slope can change their point's light by this much
SLOPE_MAX_PAIRS = 1 << 20  # ... on scenes with at most this many corner-cell pairs (the user box has
                           # 287k; the 50k floor's corners peaked at 1.0 GB with them, 0.53 GB without)
SLOPE_PASSES = 2        # near cells linear in their plane from their corners' values (near_slope.py); 0: flat
FAR_DONORS = True       # a corner that cannot see its element's centroid takes a neighbour's far field (far_donor.py)
FAR_LEVEL = 3           # 9 ray targets a triangle on a far emitter too (user box mean corner error:
                        # 6 points halfway to its corners 4.8%, level 2 4.5%, 3 4.3%, 4 4.3%)


def corner_points(el):
    """Unique (input vertex, element) corners: their points and elements, and the
    (T,3) index of each input triangle corner into them (-1: no element).

    As Cycles does for a corner, the point is nudged from the vertex towards the
    inside of its face, by INSET of the scene's diagonal (at most to the element's
    centroid): corners of one vertex on two faces see different light (the floor
    corner at a block's foot is lit on the open side, dark under the block), and
    exactly on the face's boundary an adjacent perpendicular wall would be seen
    edge-on (factor 0 instead of its limit)."""
    ce = el.corner_element
    has = ce >= 0
    key = el.input_triangles.astype(np.int64) * (el.n + 1) + ce
    uniq, inv = np.unique(key[has], return_inverse=True)
    index = np.full(ce.shape, -1)
    index[has] = inv.reshape(-1)
    vid, e = np.divmod(uniq, el.n + 1)
    p = el.input_vertices[vid]
    to_c = el.centroid[e] - p
    dist = np.linalg.norm(to_c, axis=1)
    step = np.minimum(dist, INSET * el.diagonal) / np.where(dist > 0, dist, 1)
    return p + step[:, None] * to_c, e, index


def _neighbours(n, pairs):
    """CSR (start, members) of each element's near-field partners, both directions."""
    a, b = pairs
    src = np.concatenate([a, b])
    dst = np.concatenate([b, a])
    order = np.argsort(src, kind="stable")
    start = np.zeros(n + 1, np.int64)
    np.add.at(start, src + 1, 1)
    return np.cumsum(start), dst[order]


def _pair_lists(el, e, start, members, point_emitters=POINT_EMITTERS):
    """(point index, element) pairs: each point's element's near partners (CSR
    start, members of `_neighbours`), and every emitter when there are at most
    `point_emitters` of them."""
    count = start[e + 1] - start[e]
    pi = np.repeat(np.arange(len(e)), count)
    offs = np.arange(len(pi)) - np.repeat(np.cumsum(count) - count, count)
    pj = members[np.repeat(start[e], count) + offs]
    emit = np.flatnonzero(el.emission.max(1) > 0)
    if len(emit):
        other = el.emission[pj].max(1) <= 0
        pi, pj = pi[other], pj[other]
    if 0 < len(emit) <= point_emitters:  # emitters once each, near or far
        pi = np.concatenate([pi, np.repeat(np.arange(len(e)), len(emit))])
        pj = np.concatenate([pj, np.tile(emit, len(e))])
    # more emitter elements than that (a lamp split finely): _many_emitters
    keep = e[pi] != pj
    return pi[keep], pj[keep]


def _targets(el, j, rec, rw, emitter):
    """Ray targets on elements j, within the part of j in front of the point
    (`rec` (P,2,4,3), j's triangles clipped to the point's hemisphere, weights rw):
    a target behind the point's plane would only test the point's own surface.
    Near elements: halfway from each clipped polygon's centre to its 4 vertices;
    emitters (the sharpest shadows): 9 points a triangle, behind ones weighted 0."""
    if not emitter:
        c = rec.mean(2, keepdims=True)                                       # (P,2,1,3)
        q = 0.5 * (rec + c)                                                   # (P,2,4,3)
        w = np.repeat(rw * _poly_area(rec), 4, axis=1)
        return q.reshape(len(j), -1, 3), w
    q, w = subtriangle_points(el.tris[j], EMITTER_LEVEL)                      # (P,2,s,3)
    w = w * el.tri_weight[j][:, :, None]
    return q.reshape(len(j), -1, 3), w.reshape(len(j), -1)


def _poly_area(poly):
    """Areas of (..., 4, 3) polygons (a repeated vertex for triangles)."""
    a = poly[..., 0, :]
    cr = np.cross(poly[..., 1, :] - a, poly[..., 2, :] - a) + np.cross(poly[..., 2, :] - a, poly[..., 3, :] - a)
    return 0.5 * np.linalg.norm(cr, axis=-1)


def _far_factors(el, vis, p, n, j):
    """F(p, j) for an emitter element far from p (distance >= FAR_RATIO of its
    diameter): the point kernel summed over the FAR_LEVEL subtriangle midpoints
    of the part of j in front of p (each weighted by its area), those with a
    free ray; pairs whose centroid kernel is 0 get 0."""
    r = el.centroid[j] - p
    d2 = np.einsum("ij,ij->i", r, r)
    d = np.sqrt(d2)
    cp = np.einsum("ij,ij->i", r, n) / d
    cj = -np.einsum("ij,ij->i", r, el.normal[j]) / d
    f = np.where((cp > 0) & (cj > 0), el.area[j] * cp * cj / (np.pi * d2), 0.0)
    live = np.flatnonzero(f > 0)
    if not len(live):
        return f
    jl = j[live]
    q, w = subtriangle_points(el.tris[jl], FAR_LEVEL)                         # (L,2,s,3)
    w = (w * el.tri_weight[jl][:, :, None]).reshape(len(jl), -1)
    q = q.reshape(len(jl), -1, 3)
    rq = q - p[live][:, None, :]
    cq = np.einsum("lkc,lc->lk", rq, n[live])
    cjq = -np.einsum("lkc,lc->lk", rq, el.normal[jl])
    r2 = np.einsum("lkc,lkc->lk", rq, rq)
    # the point kernel at each target (the centroid's alone was 0.8% high under
    # the user box's lamp, 3 of its diameters away: the floor's direct light)
    w = np.where((cq > 0) & (cjq > 0), w * cq * cjq / (np.pi * r2 * r2), 0.0)
    k = q.shape[1]
    v = vis.visible(np.repeat(p[live], k, axis=0), np.repeat(n[live], k, axis=0), q.reshape(-1, 3),
                    np.repeat(el.normal[jl], k, axis=0)).reshape(-1, k)
    f[live] = (v * w).sum(1)
    return f


def _many_emitters(el, vis, p, n, B):
    """(P,3) irradiance at the corners from emitter elements that are many (a lamp
    split finely, or many lamps). Those within KERNEL_RATIO of their diameter:
    point by point, as near elements. The rest: the point kernel summed over
    them, times the free share of rays to EMITTER_SAMPLES of them picked per
    corner in proportion to what each brings it (emitter_picks.py)."""
    emit = np.flatnonzero(el.emission.max(1) > 0)
    out = np.zeros((len(p), 3))
    m = min(EMITTER_SAMPLES, len(emit))
    order = emitter_picks.member_order(el, emit)          # the tree once, not once a batch of corners
    for lo in range(0, len(p), 512):
        P, N = p[lo:lo + 512], n[lo:lo + 512]
        r = el.centroid[emit][None] - P[:, None]                      # (c,m,3)
        d2 = np.einsum("cmk,cmk->cm", r, r)
        cp = np.einsum("cmk,ck->cm", r, N)
        cj = -np.einsum("cmk,mk->cm", r, el.normal[emit])
        k = np.where((cp > 0) & (cj > 0), el.area[emit] * cp * cj / (np.pi * d2 * d2), 0.0)
        near = d2 < (KERNEL_RATIO * el.diameter[emit]) ** 2
        k[near] = 0.0
        j, col = emitter_picks.flat_picks(emit, order, k, B, m)
        out[lo:lo + 512] = emitter_picks.picked_light(vis, P, N, k @ B[emit], el.centroid[j], el.normal[j], col)
        a, b = np.nonzero(near)
        if len(a):
            f = _point_factors(el, vis, P[a], N[a], emit[b], True)
            np.add.at(out[lo:lo + 512], a, f[:, None] * B[emit[b]])
    return out


def _point_factors(el, vis, p, n, j, emitter):
    """F(p, j) with visibility for pairs (p (P,3), normal n (P,3), element j (P,))."""
    f = np.zeros(len(j))
    # elements wholly behind or in p's plane (coplanar neighbours: most near pairs)
    # see nothing, and p behind an element's own plane sees its back: not its light
    h = np.einsum("pkc,pc->pk", el.tris[j].reshape(len(j), 6, 3) - p[:, None, :], n)
    behind = np.einsum("pc,pc->p", p - el.centroid[j], el.normal[j]) <= 1e-9 * el.diagonal
    front = np.flatnonzero((h.max(1) > 1e-9 * el.diagonal) & ~behind)
    if not len(front):
        return f
    f[front] = _facing_factors(el, vis, p[front], n[front], j[front], emitter)
    return f


def _facing_factors(el, vis, p, n, j, emitter):
    rec = clip_triangles(p[:, None, :], n[:, None, :], el.tris[j])           # (P,2,4,3)
    rw = el.tri_weight[j]
    if kernels.AVAILABLE:
        f = np.empty((len(j), 1))
        kernels.point_polygons_factor(np.ascontiguousarray(p[:, None, :], np.float64), np.ascontiguousarray(n),
                                      np.ascontiguousarray(rec, np.float64), np.ascontiguousarray(rw, np.float64), f)
        f = f[:, 0]
    else:
        f = (point_polygon_factor(p[:, None, :], n[:, None, :], rec) * rw).sum(-1)
    live = np.flatnonzero(f > 0)
    if not len(live):
        return f
    q, w = _targets(el, j[live], rec[live], rw[live], emitter)                # (L,k,3), (L,k)
    if emitter:                          # only the part of the emitter in front of the point
        w = w * (np.einsum("lkc,lc->lk", q - p[live][:, None, :], n[live]) > 0)
    k = q.shape[1]
    v = vis.visible(np.repeat(p[live], k, axis=0), np.repeat(n[live], k, axis=0), q.reshape(-1, 3),
                    np.repeat(el.normal[j[live]], k, axis=0)).reshape(-1, k)
    wsum = w.sum(1)
    f[live] *= np.where(wsum > 0, (v * w).sum(1) / np.where(wsum > 0, wsum, 1), 0.0)
    return f


def _chunks(n, parts):
    """`parts` contiguous (lo, hi) ranges over n items."""
    b = np.linspace(0, n, max(1, parts) + 1).astype(np.int64)
    return list(zip(b[:-1], b[1:]))


def _compiled(el, vis, rows, p, n, e, pi, pj, kind, start, members, B, many):
    """The gather's geometry with the compiled kernels (corner_kernels.py): the far
    openness `seen` (P,), the many emitters' far kernels Hmany (P,3) (when
    `many`), and the pairs (pi, pj) with their factors f (the many emitters'
    near pairs appended). Same arithmetic and rays as the numpy path
    (`far_field.far_openness`, `_many_emitters`, `_point_factors`, `_far_factors`).

    The work is split into contiguous ranges, one per ray thread: each builds
    its rays and traces them itself (the kernels and Embree release the GIL)."""
    P = len(p)
    T = vis.threads
    p = np.ascontiguousarray(p, np.float64)
    n = np.ascontiguousarray(n, np.float64)
    tris, tri_w = np.ascontiguousarray(el.tris, np.float64), np.ascontiguousarray(el.tri_weight, np.float64)
    cen, nrm = np.ascontiguousarray(el.centroid, np.float64), np.ascontiguousarray(el.normal, np.float64)
    area, diam = np.ascontiguousarray(el.area, np.float64), np.ascontiguousarray(el.diameter, np.float64)
    Bc = np.ascontiguousarray(B, np.float64)
    centre, unit, eps = np.asarray(vis.centre, np.float64), float(vis.unit), float(vis.eps_local)
    emit = np.flatnonzero(el.emission.max(1) > 0)
    skip = el.emission.max(1) > 0

    # each element's far probes (its strongest far sources)
    ue, inv = np.unique(e, return_inverse=True)
    inv = inv.reshape(-1).astype(np.int64)
    k = min(FAR_PROBES, el.n - 1)
    top = np.zeros((len(ue), k), np.int64)
    wtop = np.zeros((len(ue), k))
    G = getattr(rows, "G", None)
    if hasattr(rows, "far_sources"):             # the hierarchy's (hierarchy/gather.py)
        top, wtop = rows.far_sources(ue, k, skip)
    elif G is not None and G.ndim == 2 and G.flags.c_contiguous:
        rmax = np.full(len(ue), np.nan)        # each row's largest: found by far_probes, on the ray threads
        vis.map(lambda r: corner_kernels.far_probes(G, ue[r[0]:r[1]], ue[r[0]:r[1]], rmax[r[0]:r[1]], skip, emit, start,
                                             members, top[r[0]:r[1]], wtop[r[0]:r[1]]), _chunks(len(ue), T))
    else:
        for lo in range(0, len(ue), 256):
            blk = ue[lo:lo + 256]
            c = np.stack([rows.row(int(x)) for x in blk])
            corner_kernels.far_probes(c, np.arange(len(blk)), blk, c.max(1), skip, emit, start, members,
                               top[lo:lo + 256], wtop[lo:lo + 256])

    # the many emitters: their far kernels summed, and the near (corner, emitter) pairs
    if many:
        kB = np.zeros((P, B.shape[1]))
        cnt = np.zeros(P, np.int64)
        # through the emitters' tree (emitter_sums.py: every corner against every
        # emitter grew as n^2), built once a gather; the numpy path (_many_emitters)
        # sums every emitter: the two differ by the far nodes' one-kernel error
        # (none where every emitter is within 1/THETA node radii, as on the tests' box)
        tr = emitter_sums.cached_tree(el, emit, B, KERNEL_RATIO)
        nopick = np.zeros(0, np.int64)
        vis.map(lambda r: emitter_sums.tree_kernels(p[r[0]:r[1]], n[r[0]:r[1]], emit, nopick, cen, nrm, area, diam,
                                                    Bc, KERNEL_RATIO, emitter_sums.THETA, *tr, kB[r[0]:r[1]],
                                                    np.zeros((r[1] - r[0], 0)), cnt[r[0]:r[1]]),
                _chunks(P, T))
        off = np.concatenate([[0], np.cumsum(cnt)])
        ni, nj = np.empty(off[-1], np.int64), np.empty(off[-1], np.int64)
        centre_, _, radius_, lim_, _, *walk = tr
        emitter_sums.tree_near_pairs(p, emit, cen, diam, KERNEL_RATIO, centre_, radius_, lim_, *walk, off, ni, nj)
        pi, pj = np.concatenate([pi, ni]), np.concatenate([pj, nj])
        kind = np.concatenate([kind, np.ones(len(ni), np.int8)])

    # the pairs: factors, rays to their targets, the free share
    pi, pj = np.ascontiguousarray(pi, np.int64), np.ascontiguousarray(pj, np.int64)
    f = np.empty(len(pi))
    nslot = np.empty(len(pi), np.int64)
    most = np.array([4 * 2, EMITTER_LEVEL ** 2 * 2, FAR_LEVEL ** 2 * 2])[kind]     # targets a pair may need
    soff = np.concatenate([[0], np.cumsum(most)])
    tol = 1e-9 * el.diagonal

    def pairs(r):
        lo, hi = r
        sl = slice(lo, hi)
        corner_kernels.corner_factors(p, n, pi[sl], pj[sl], kind[sl], tris, tri_w, cen, nrm, area, tol, 2 * FAR_LEVEL ** 2,
                               f[sl], nslot[sl])
        m = int(soff[hi] - soff[lo])
        off = soff[sl] - soff[lo]              # this job's own slots
        sw, sv = np.empty(m), np.empty(m)
        ro, rd, rt, rs = (np.empty((m, 3), np.float32), np.empty((m, 3), np.float32),
                          np.empty(m, np.float32), np.empty(m, np.int64))
        c = corner_kernels.corner_rays(p, n, pi[sl], pj[sl], kind[sl], tris, tri_w, cen, nrm, off, nslot[sl],
                                _bary(EMITTER_LEVEL), _bary(FAR_LEVEL), centre, unit, eps, sw, sv, ro, rd, rt, rs)
        sv[rs[:c][vis.segments_run(ro[:c], rd[:c], rt[:c])]] = 1.0
        corner_kernels.corner_shares(f[sl], kind[sl], off, nslot[sl], sw, sv)

    def probes(r, top, w, inv, v):
        lo, hi = r
        kk = top.shape[1]
        m = (hi - lo) * kk
        ro, rd, rt, rs = (np.empty((m, 3), np.float32), np.empty((m, 3), np.float32),
                          np.empty(m, np.float32), np.empty(m, np.int64))
        c = corner_kernels.probe_rays(p[lo:hi], n[lo:hi], inv[lo:hi], top, w, cen, nrm, centre, unit, eps,
                               v[lo * kk:hi * kk], ro, rd, rt, rs)
        v[lo * kk + rs[:c][vis.segments_run(ro[:c], rd[:c], rt[:c])]] = 1.0

    pv = np.empty(P * k)
    # jobs of equal target counts, at least one per ray thread and at most
    # JOB_SLOTS targets each (a job's rays and targets take ~50 bytes a target)
    parts = max(T, -(-int(soff[-1]) // JOB_SLOTS))
    cuts = np.searchsorted(soff, np.linspace(0, soff[-1], parts + 1)).clip(0, len(pi))
    cuts[0], cuts[-1] = 0, len(pi)
    jobs = [lambda r=r: pairs(r) for r in zip(cuts[:-1], cuts[1:]) if r[1] > r[0]]
    corner_parts = _chunks(P, max(T, -(-P * k // JOB_SLOTS)))
    jobs += [lambda r=r: probes(r, top, wtop, inv, pv) for r in corner_parts]
    vis.map(lambda job: job(), jobs)

    wp = wtop[inv]
    tot = wp.sum(1)
    seen = np.where(tot > 0, (wp * pv.reshape(P, k)).sum(1) / np.where(tot > 0, tot, 1), 1.0)
    Hmany = None
    if many:
        m = min(EMITTER_SAMPLES, len(emit))
        Hmany = np.zeros_like(kB)
        emitter_picks.tree_light(vis, p, n, emit, m, (cen, nrm, area, diam, Bc), KERNEL_RATIO, tr, kB,
                                 (centre, unit, eps), Hmany, PICK_CHUNK)
    return seen, Hmany, pi, pj, f


def _bary(L):
    """(L^2, 2) barycentric (b1, b2) of `analytic.subtriangle_points`' midpoints."""
    return np.asarray([((i + 1 / 3), (j + 1 / 3)) if up else ((i + 2 / 3), (j + 2 / 3))
                       for i in range(L) for j in range(L - i) for up in (True, False) if up or i + j < L - 1]) / L


def _gather_points(el, vis, rows, lights, B, H, direct, open_frac, p, e, start, members, point_emitters,
                   emitter_share, gap=None, ef=None, wide=None):
    """(P,3) incident irradiance at points p (nudged corners) of elements e:
    gather_corners' work for one block of corners. `emitter_share` (n,3) or
    None: each element's light from every emitter, for storages without cheap
    entries (the hierarchy), whose emitters are then left out of the pairs'
    entries and of both near shares (far_field.far_share), as with many emitters.
    gap: None or (cells, their lamps' heights, wants) from extra_pairs.gap_corners:
    the lit gap's cells, gathered as near elements (with_gap_pairs).
    ef: (P,) the element each point takes its far field from (far_donor.py;
    None: its own). wide: None or extra_pairs.wide_sources' (elements, sources)."""
    n = el.normal[e]
    ef = e if ef is None else ef
    pi, pj = _pair_lists(el, e, start, members, point_emitters)
    if gap is not None:
        pi, pj = with_gap_pairs(el, p, e, pi, pj, *gap)
    if wide is not None:
        pi, pj = with_wide_pairs(el, e, pi, pj, *wide)
    # the far field: what the element gathers beyond S, rescaled to the corner's
    # own openness (a covered corner gets none, an open corner of a partly
    # covered element all of it)
    far = H[ef] - direct[ef]
    is_emitter = el.emission.max(1) > 0
    emit = np.flatnonzero(is_emitter)
    many = len(emit) > point_emitters
    apart = many or emitter_share is not None         # emitters out of the near shares
    sub = np.ones(len(pi), bool) if emitter_share is None else ~is_emitter[pj]
    g = -(rows.entries(ef[pi[sub]], pj[sub]) / el.area[ef[pi[sub]]])
    # the near field's share of the element's hemisphere (far_field.far_share); with many
    # emitters those are gathered apart (Hmany) and left out of both shares
    cnt = ~is_emitter[pj[sub]] if apart else np.ones(int(sub.sum()), bool)
    near_e = np.bincount(pi[sub][cnt], weights=-g[cnt], minlength=len(e))
    if kernels.AVAILABLE:
        corner_kernels.scatter_rows(far, pi[sub], g, np.ascontiguousarray(B, np.float64), pj[sub])
    else:
        np.add.at(far, pi[sub], g[:, None] * B[pj[sub]])
    if emitter_share is not None:
        far -= emitter_share[ef]
    elif many:                           # every emitter is gathered at the corner: none in the far field
        ue, inv = np.unique(ef, return_inverse=True)
        for lo in range(0, len(ue), 2048):
            ee = ue[lo:lo + 2048]
            g = rows.entries(np.repeat(ee, len(emit)), np.tile(emit, len(ee))).reshape(len(ee), -1)
            ue_far = (g / el.area[ee][:, None]) @ B[emit]
            at = (inv >= lo) & (inv < lo + 2048)
            far[at] -= ue_far[inv[at] - lo]
    to_emitter = is_emitter[pj]
    dist = np.linalg.norm(el.centroid[pj] - p[pi], axis=1)
    far_emitter = to_emitter & (dist >= FAR_RATIO * el.diameter[pj])
    if kernels.AVAILABLE:
        kind = to_emitter.astype(np.int8) + far_emitter
        seen, Hmany, pi, pj, f = _compiled(el, vis, rows, p, n, ef, pi, pj, kind, start, members, B, many)
    else:
        # the probes leave out the donor's own near partners (as corner_kernels.far_probes does)
        seen = far_openness(el, vis, rows, p, n, ef, *_pair_lists(el, ef, start, members, 0))
        f = np.empty(len(pi))
        for lo in range(0, len(pi), CHUNK):
            i, j = pi[lo:lo + CHUNK], pj[lo:lo + CHUNK]
            em, fe = to_emitter[lo:lo + CHUNK], far_emitter[lo:lo + CHUNK]
            fc = np.empty(len(i))
            if fe.any():
                fc[fe] = _far_factors(el, vis, p[i[fe]], n[i[fe]], j[fe])
            for mask, emitter in ((em & ~fe, True), (~em, False)):
                if mask.any():
                    fc[mask] = _point_factors(el, vis, p[i[mask]], n[i[mask]], j[mask], emitter)
            f[lo:lo + CHUNK] = fc
    scale = np.where(open_frac[ef] > 0, seen / np.maximum(open_frac[ef], 1e-12), 0.0)
    cnt = ~is_emitter[pj] if apart else np.ones(len(pj), bool)
    near_p = np.bincount(pi[cnt], weights=f[cnt], minlength=len(e))
    scale = scale * far_share(near_e, near_p, near_p >= SEEN_NEAR * near_e)
    Hp = np.maximum(far, 0.0) * scale[:, None]
    if lights:
        Hp += irradiance_at(p, n, vis, lights, el.diagonal)
    if many:
        Hp += Hmany if kernels.AVAILABLE else _many_emitters(el, vis, p, n, B)
    if kernels.AVAILABLE:
        corner_kernels.scatter_rows(Hp, pi, f, np.ascontiguousarray(B, np.float64), pj)
    else:
        np.add.at(Hp, pi, f[:, None] * B[pj])
    # the pairs a slope can change (near_slope): lit, not emitters
    link = np.flatnonzero((f > 0) & ~is_emitter[pj])
    return np.maximum(Hp, 0.0), (pi[link], pj[link], f[link])


def _blocks(start, e):
    """(lo, hi) ranges of the corner points: at most POINTS_PER_BLOCK points and,
    past the first point, PAIRS_PER_BLOCK near pairs each (their elements' near
    partners, CSR `start`): a block's buffers grow with its pairs, which crowded
    corners (books on a shelf) have many more of."""
    cum = np.cumsum(start[e + 1] - start[e])
    out, lo = [], 0
    while lo < len(e):
        base = cum[lo - 1] if lo else 0
        hi = min(lo + POINTS_PER_BLOCK, int(np.searchsorted(cum, base + PAIRS_PER_BLOCK, "right")))
        hi = max(hi, lo + 1)
        out.append((lo, hi))
        lo = hi
    return out


def gather_corners(el, vis, rows, lights, B, H, direct, pairs, open_frac, point_emitters=POINT_EMITTERS,
                   on_block=None, near_span=None, stats=None):
    """(T,3,3) radiosity and (T,3,3) incident irradiance at the input triangle
    corners (zeros where no element), or None when `on_block` stopped it.

    B (n,3) the solved radiosity, H (n,3) each element's incident irradiance,
    direct (n,3) its lamp irradiance, rows a whole storage (iterate/rows.py),
    pairs the (a, b) near-field pairs of the form-factor pass, open_frac (n,) the
    elements' open fractions (the far field of an element is scaled by it).
    point_emitters: up to this many emitter elements are gathered at every
    corner one by one, more take the many-emitter path (_many_emitters).
    With numba (kernels.AVAILABLE) the geometry runs in compiled kernels
    (_compiled), else in numpy; both give the same numbers (tested).
    on_block(done, total): called before each block of corner points and after
    the last (a big scene's gather takes a minute); True stops the gather.
    near_span (the Draft quality): only the corners within that many element
    diameters of a near partner outside their plane are gathered, the others
    take the elements' values smoothed at their vertex (corner_select.py).
    stats: a dict given the corner points' count and how many were gathered.
    """
    is_emitter = el.emission.max(1) > 0
    # storages without cheap entries (the hierarchy, hierarchy/gather.py) give
    # every emitter's share of an element's light in one product; first, so that
    # the product's own buffers come before the table and the corner arrays, not on top of them
    emitter_share = None
    if not getattr(rows, "entry_access", True) and is_emitter.any():
        emitter_share = rows.times(B * is_emitter[:, None]) / el.area[:, None]
    # the hierarchy's: a table for the blocks, its orderings let go (first: its peak under no
    # corner array); Draft asks for its few gathered corners' elements only, in the blocks
    if hasattr(rows, "prepare_far_sources") and near_span is None:
        rows.prepare_far_sources(min(FAR_PROBES, el.n - 1), is_emitter)
    p, e, index = corner_points(el)
    # the hierarchy's view gives its near pairs' CSR itself (GatherView.neighbours, int32)
    start, members = rows.neighbours() if hasattr(rows, "neighbours") else _neighbours(el.n, pairs)
    # the corners in blocks: each block's pairs, targets and rays are freed
    # before the next (every corner's sums are its own: the same numbers)
    gap = gap_corners(el, rows, B, H, direct) if extra_pairs.GAP_SHARE is not None else None
    ef = far_donors(el, vis, p, e, index) if FAR_DONORS else e
    # Draft: the points gathered (`at`), the rest smoothed (corner_select.py); None: every point
    at = None
    if near_span is not None:
        Bs = corner_select.smoothed(el, index, B)
        at = np.flatnonzero(corner_select.near_corners(el, p, e, start, members, near_span)
                            | corner_select.uneven(B[e], Bs))
    wide = wide_sources(el, e) if at is None or corner_select.WIDE else None
    passes = SLOPE_PASSES if at is None else corner_select.SLOPE_PASSES
    Hp = np.zeros((len(p), 3)) if at is None else corner_select.smoothed(el, index, H)
    links, kept = [], 0
    todo = len(p) if at is None else len(at)
    if stats is not None:
        stats["corner_points"], stats["corner_points_gathered"] = int(len(p)), int(todo)
    for lo, hi in _blocks(start, e if at is None else e[at]):
        if on_block is not None and on_block(lo, todo):
            return None
        allocator.trim()     # the last block's small buffers, freed into the heaps between live ones
        sl = slice(lo, hi) if at is None else at[lo:hi]
        Hp[sl], (li, lj, lf) = _gather_points(el, vis, rows, lights, B, H, direct, open_frac, p[sl], e[sl], start,
                                              members, point_emitters, emitter_share, gap, ef[sl], wide)
        li = li + lo if at is None else at[lo + li]
        if passes and kept <= SLOPE_MAX_PAIRS:    # compact: a big scene's near pairs are millions
            kept += len(li)      # over the cap the slopes are not used: let go now, not after the last block
            links = [] if kept > SLOPE_MAX_PAIRS else links + [(li.astype(np.int32), lj.astype(np.int32),
                                                                 lf.astype(np.float32))]
    if on_block is not None:
        on_block(todo, todo)
    if hasattr(rows, "release_groups"):      # the hierarchy's far-source orderings: read in the blocks only
        rows.release_groups()
    Bp = el.emission[e] + el.reflectance[e] * Hp
    rest = None
    if at is not None:                 # the points not gathered keep the smoothed radiosity itself
        rest = np.ones(len(p), bool)
        rest[at] = False
        Bp[rest] = Bs[rest]
    # (over SLOPE_MAX_PAIRS `links` is empty: a big scene's cells are small against their light's slope, kept flat)
    if passes and links:
        # the near cells linear, from the corners' own values (near_slope.py);
        # only the pairs whose correction can reach SLOPE_TOL of their point's light
        li, lj, lf = (np.concatenate(x) for x in zip(*links))
        g = near_slope.slopes(el, p, e, Bp)
        buried, _ = buried_values(el, e, ef, Bp, H)
        bound = lf * np.abs(g[lj]).max((1, 2)) * 0.5 * el.diameter[lj]
        keep = np.flatnonzero((bound > SLOPE_TOL * np.maximum(Hp[li].max(1), 1e-30)) | buried[lj])
        li, lj, lf = li[keep], lj[keep], lf[keep]
        dx = near_slope.seen_offsets(el, p, el.normal[e], li, lj, vis.map, vis.threads)
        H0 = Hp
        for k in range(passes):
            if k:
                g = near_slope.slopes(el, p, e, Bp)
            # elements buried at their centroid: seen at their open corners' mean, flat
            buried, Bvis = buried_values(el, e, ef, Bp, H)
            g[buried] = 0.0
            Bn = np.where(buried[:, None], Bvis, B)
            Hp = np.maximum(H0 + near_slope.correction(B, g, len(p), li, lj, lf, dx, Bn), 0.0)
            Bp = el.emission[e] + el.reflectance[e] * Hp
            if rest is not None:
                Bp[rest] = Bs[rest]
    # indexed whole, then zeroed where no element (index -1 reads the last corner):
    # filling zeros through a mask took a masked copy of each and of the index (27 + 27 + 9 MB at 200k)
    none = index < 0
    out = []
    for x in (Bp, Hp):
        y = x[index] if len(x) else np.zeros(index.shape + (3,))
        y[none] = 0.0
        out.append(y)
    return out[0], out[1]

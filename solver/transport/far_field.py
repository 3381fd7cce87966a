"""How much of its element's far field a corner gets (transport/corners.py).

A corner's far term is its element's far field, what the element gathers
beyond its near partners, scaled twice: by the share of that far field the
corner itself sees (`far_openness`: rays to the sources its element sees
most; a corner under a block, or on a wall a neighbour cuts through, sees
none of them) and by the part of its hemisphere the near field leaves it
against the element's (`far_share`: on a concave edge the adjacent wall's
near cells fill half the corner's hemisphere).
"""
from __future__ import annotations

import numpy as np

FAR_PROBES = 16         # rays per corner that test how much of its element's far field it sees
SEEN_NEAR = 0.5         # a corner seeing less of its element's near field than this is hidden, not open (far_share)
FAR_REST = 1e-3         # elements whose near field leaves less of their hemisphere keep their far term as it is


def far_probes_numpy(el, rows, ue, k, near_u=None, near_j=None):
    """Each element's k strongest far sources from its row (ranked on values
    rounded to 2^-20 of the largest of them), sorted by index, with their
    rounded values. Left out: the element itself, the emitters, and its near
    partners (near_j[t] of ue[near_u[t]]), which the corner gathers point by
    point: the probes must look past them (a wall's rim behind the wall it
    overlaps has only near partners among its strongest sources)."""
    top = np.zeros((len(ue), k), np.int64)
    w = np.zeros((len(ue), k))
    near_u = np.zeros(0, np.int64) if near_u is None else near_u
    near_j = np.zeros(0, np.int64) if near_j is None else near_j
    for lo in range(0, len(ue), 256):            # a block of rows at a time: (256, n) floats
        blk = ue[lo:lo + 256]
        c = np.stack([rows.row(int(x)) for x in blk])
        c[np.arange(len(blk)), blk] = 0
        c[:, el.emission.max(1) > 0] = 0
        at = (near_u >= lo) & (near_u < lo + 256)
        c[near_u[at] - lo, near_j[at]] = 0
        # rank on values rounded to 2^-20 of the row's largest, ties to the lower index: the
        # same choice at every scale (equal factors of a symmetric room differ by rounding)
        q = np.rint(c / np.maximum(c.max(1, keepdims=True), 1e-300) * 2.0**20)
        key = q + (el.n - np.arange(el.n)) / (el.n + 1.0)          # unique: ties to the lower index
        # the k largest keys, ordered by element (as corner_kernels.far_probes orders them)
        top[lo:lo + 256] = np.sort(np.argpartition(-key, k - 1, axis=1)[:, :k], axis=1)
        w[lo:lo + 256] = np.take_along_axis(q, top[lo:lo + 256], 1)
    return top, w


def far_openness(el, vis, rows, p, n, e, near_i, near_j):
    """(P,) share of its element's far field that each corner sees: rays from the
    corner to the FAR_PROBES elements its element sees most (largest F_ej, near
    partners and emitters left out: geometry, not brightness), weighted by F_ej. An open
    corner sees them all (1); one under a block or behind a wall that cuts
    through its element sees none of them (0)."""
    ue, inv = np.unique(e, return_inverse=True)
    inv = inv.reshape(-1)
    k = min(FAR_PROBES, el.n - 1)
    # near partners are gathered point by point: not here
    key = np.unique(inv[near_i] * el.n + near_j) if len(near_i) else np.zeros(0, np.int64)
    if hasattr(rows, "far_sources"):             # the hierarchy's (hierarchy/gather.py)
        top, w = rows.far_sources(ue, k, el.emission.max(1) > 0)
    else:
        top, w = far_probes_numpy(el, rows, ue, k, key // el.n, key % el.n)
    near = np.isin(np.arange(len(ue))[:, None] * el.n + top, key)
    w = np.where(near, 0.0, w)
    j = top[inv]                                                     # (P,k)
    wp = w[inv]
    live = wp > 0
    P = len(p)
    v = np.zeros((P, k))
    if live.any():
        rep = np.broadcast_to(np.arange(P)[:, None], (P, k))[live]
        v[live] = vis.visible(p[rep], n[rep], el.centroid[j[live]], el.normal[j[live]])
    tot = wp.sum(1)
    return np.where(tot > 0, (wp * v).sum(1) / np.where(tot > 0, tot, 1), 1.0)


def far_share(near_e, near_p, open_):
    """(P,) the part of its hemisphere a corner leaves to the far field, over its
    element's: (1 - sum_S F(p, j)) / (1 - sum_S F_ej).

    The far term is what the element gathers beyond S; a corner whose near
    elements fill more of its hemisphere than they fill the element's sees less
    of it. On a concave edge the adjacent wall's near cells fill half the
    corner's hemisphere, so the part of that wall beyond S, which the element
    sees (~0.07 of its hemisphere on the user box), is seen by the corner
    through them: counted twice, the edges came out 6-9% too bright in a
    closed box of uniform radiosity (and 10-36% against Cycles, issue 11).
    Elements whose near field fills (almost) their whole hemisphere keep 1.
    Above 1 only for corners that see at least SEEN_NEAR of their element's near
    share (open_): one whose near elements are hidden from it (a wall's rim
    behind the wall it overlaps) sees less near light, not more far light (the
    subdivided room's 816 rim corners went from 47% to 97% error with the ratio
    unbounded there; their far probes are all near partners, so the openness
    test does not catch them)."""
    rest_e = 1.0 - near_e
    ok = rest_e > FAR_REST
    r = np.clip((1.0 - near_p) / np.where(ok, rest_e, 1.0), 0.0, None)
    return np.where(ok, np.where(open_, r, np.minimum(r, 1.0)), 1.0)

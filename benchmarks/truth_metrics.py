"""Per-corner comparison of a colour attribute with a Cycles truth (numpy only).

Corners are read object by object in the Scene's fixed order, in Blender's
loop order, so a corner of ours and of Cycles' are the same mesh corner.
"""
from __future__ import annotations

import numpy as np

FLOOR = 0.01          # radiance below which the relative error uses this instead
EDGE_MM = 5.0         # "near an edge": within this of a boundary or crease
CREASE_DEG = 30.0


def _world(obj, co):
    m = np.array(obj.matrix_world, np.float64)
    return co @ m[:3, :3].T + m[:3, 3]


def corner_geometry(objs):
    """World position and object index of every corner, and the scene's feature edges.

    Feature edges (world segments): boundary edges (one face), non-manifold
    edges (3+ faces) and creases (adjacent face normals more than CREASE_DEG
    apart). They mark room corners, block edges and contact lines.
    """
    pos, which, segs = [], [], []
    cos_half = np.cos(np.radians(CREASE_DEG) / 2)
    for k, o in enumerate(objs):
        m = o.data
        nv, nl, npoly, ne = len(m.vertices), len(m.loops), len(m.polygons), len(m.edges)
        co = np.empty(nv * 3)
        m.vertices.foreach_get("co", co)
        co = _world(o, co.reshape(-1, 3))
        lv, le = np.empty(nl, np.int32), np.empty(nl, np.int32)
        m.loops.foreach_get("vertex_index", lv)
        m.loops.foreach_get("edge_index", le)
        total = np.empty(npoly, np.int32)
        m.polygons.foreach_get("loop_total", total)
        normal = np.empty(npoly * 3)
        m.polygons.foreach_get("normal", normal)
        lp = np.repeat(np.arange(npoly), total)          # loops are stored polygon by polygon
        faces = np.bincount(le, minlength=ne)
        nsum = np.zeros((ne, 3))
        np.add.at(nsum, le, normal.reshape(-1, 3)[lp])
        # two unit normals theta apart sum to length 2 cos(theta / 2)
        crease = (faces == 2) & (np.linalg.norm(nsum, axis=1) < 2 * cos_half)
        ev = np.empty(ne * 2, np.int32)
        m.edges.foreach_get("vertices", ev)
        ev = ev.reshape(-1, 2)[(faces == 1) | (faces > 2) | crease]
        segs.append(np.stack([co[ev[:, 0]], co[ev[:, 1]]], 1))
        pos.append(co[lv])
        which.append(np.full(nl, k, np.int32))
    return np.concatenate(pos), np.concatenate(which), np.concatenate(segs)


def edge_distance(points, segs, chunk=1024):
    """Distance of each point to the nearest segment (chunked: points x segments)."""
    a, b = segs[:, 0], segs[:, 1]
    ab = b - a
    ab2 = np.maximum((ab * ab).sum(1), 1e-30)
    out = np.empty(len(points))
    for s in range(0, len(points), chunk):
        p = points[s:s + chunk, None, :] - a[None]
        t = np.clip((p * ab[None]).sum(2) / ab2, 0.0, 1.0)
        d = p - t[..., None] * ab[None]
        out[s:s + chunk] = np.sqrt((d * d).sum(2).min(1))
    return out


def corner_errors(x, truth):
    """Per corner: mean over channels of |x - t| / max(t, FLOOR), and the signed version."""
    den = np.maximum(truth, FLOOR)
    return (np.abs(x - truth) / den).mean(1), ((x - truth) / den).mean(1)


def _summ(e, s, mask):
    if not mask.any():
        return None
    return {"n": int(mask.sum()), "mean": float(e[mask].mean()), "median": float(np.median(e[mask])),
            "p90": float(np.percentile(e[mask], 90)), "signed_mean": float(s[mask].mean())}


def summarise(x, truth, geo, names, emitters, weights):
    """Headline and per-object statistics of one bake against the truth.

    Emitters are left out of the headline (their value is their emission,
    right by construction, and would dilute the mean); they are listed per object.
    """
    which, dist = geo["which"], geo["edge_distance"]
    e, s = corner_errors(x, truth)
    recv = ~np.isin(which, [k for k, n in enumerate(names) if n in emitters])
    dark = truth.mean(1) < FLOOR
    near = dist <= EDGE_MM * 1e-3
    out = {"all": _summ(e, s, recv), "near_edge": _summ(e, s, recv & near),
           "away_from_edges": _summ(e, s, recv & ~near), "lit": _summ(e, s, recv & ~dark),
           "dark": _summ(e, s, recv & dark), "objects": {}}
    if (recv & dark).any():
        # what we put where Cycles sees (almost) nothing: hidden or contact corners
        out["dark"]["ours_mean_radiance"] = float(x[recv & dark].mean())
    for k, n in enumerate(names):
        m = which == k
        w = weights[m][:, None]
        ours_m, tru_m = (x[m] * w).sum(0) / w.sum(), (truth[m] * w).sum(0) / w.sum()
        out["objects"][n] = {**_summ(e, s, m), "near_edge": (_summ(e, s, m & near) or {}).get("mean"),
                             "away": (_summ(e, s, m & ~near) or {}).get("mean"),
                             "dark_corners": int((m & dark).sum()),
                             "truth_mean": tru_m.tolist(), "ours_mean": ours_m.tolist(),
                             # area-weighted object mean, relative to the truth's, per channel
                             "mean_rel": (ours_m / np.maximum(tru_m, 1e-9) - 1).tolist()}
    return out


def seconds_to_reach(points, target):
    """Cycles: interpolate log(error) against log(seconds) between the bracketing sample counts.

    Returns (seconds, how): how = "interp", "first" (the first point already
    reaches it: at most that many seconds) or None when never reached.
    """
    pts = sorted(points, key=lambda p: p["seconds"])
    if pts[0]["error"] <= target:
        return pts[0]["seconds"], "first"
    for a, b in zip(pts, pts[1:]):
        if b["error"] <= target < a["error"]:
            f = np.log(a["error"] / target) / np.log(a["error"] / b["error"])
            return float(np.exp(np.log(a["seconds"]) + f * np.log(b["seconds"] / a["seconds"]))), "interp"
    return None, None

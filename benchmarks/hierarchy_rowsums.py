"""Where the hierarchy's energy goes: each receiver's row sum against outside oracles.

    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.hierarchy_rowsums --size 10000 --dense
    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.hierarchy_rowsums --size 50000

A row sum sum_j F_ij (the transport of a vector of ones, rho = 1, pull,
transfer and push included, divided by the receiver's area) is what the
links let each element see. Two oracles nobody here wrote:

- Monte Carlo: from uniform points on a sample of elements, cosine-weighted
  directions traced by Embree; the share that reaches the front of an element
  (nothing in between) is the element's exact row sum to all geometry.
  Elements partly covered (open_frac < 1) are reported apart (their G counts
  the open area only).
- `--dense`: the full matrix of the same elements (FormFactors.dense, the
  matrix path's own form factors). Every element pair is covered by exactly
  one link or by none (culled, or dropped as blocked), so the dense row sum
  splits by the kind of link that covers each pair, and each kind's
  approximation is told apart from the energy of the pairs no link covers.

Kinds: cluster-cluster (both ends inner nodes), cluster-element (one end a
leaf), element pairs far and near ((R_a + R_b) / r >= link_theta). Means are
area-weighted, over the elements that take part. Lamp gaps' slits are off
(open_slits=False): the links alone.
"""
from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from interleaved_radiosity.solver.hierarchy.links import Links
from interleaved_radiosity.solver.hierarchy.matrix import HierarchyMatrix
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.solve import Solver

from .floor_scene import furnished_floor

KINDS = ("cluster-cluster", "cluster-element", "element far", "element near")


def link_kinds(tree, links, el, theta):
    """(cluster kind (L,) 0/1, element kind (K,) 2/3)."""
    leaf = tree.child[:, 0] < 0
    ck = np.where(leaf[links.p] | leaf[links.q], 1, 0)
    r = np.linalg.norm(el.centroid[links.a] - el.centroid[links.b], axis=1)
    ratio = 0.5 * (el.diameter[links.a] + el.diameter[links.b]) / np.maximum(r, 1e-300)
    ek = np.where(ratio >= theta, 3, 2)
    return ck, ek


def _subset(links, cmask, emask):
    return Links(p=links.p[cmask].copy(), q=links.q[cmask].copy(), coef=links.coef[cmask].copy(),
                 a=links.a[emask].copy(), b=links.b[emask].copy(), g=links.g[emask].copy())


def row_sums_by_kind(s, theta):
    """(n, 4) row sums of F through the links of each kind (raw: no closure scale)."""
    el, rows = s.elements, s.rows
    ck, ek = link_kinds(rows.tree, rows.links, el, theta)
    out = np.zeros((el.n, 4))
    for k in range(4):
        sub = _subset(rows.links, ck == k, ek == k)
        m = HierarchyMatrix(rows.tree, sub, s.ff._area_open, el.normal, el.centroid)
        out[:, k] = m._raw_times(np.ones(el.n)) / el.area
    return out


def monte_carlo(el, vis, idx, rays, label, n_labels, value=None, seed=1, chunk=1 << 20):
    """(len(idx), n_labels) share of cosine-weighted rays from uniform points of
    elements idx that reach the front of an element of each label (label (n,) ints),
    and (len(idx),) the mean of `value` (n,) at what they reach (0 for a miss)."""
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh
    rng = np.random.default_rng(seed)
    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene, np.ascontiguousarray(vis.local(el.tri_vertices), np.float32))
    two_sided = np.zeros(int(el.face.max()) + 1, bool)
    two_sided[el.face[el.back]] = True
    hits = np.zeros((len(idx), n_labels))
    gathered = np.zeros(len(idx))
    value = np.zeros(el.n) if value is None else value
    per = max(1, chunk // rays)
    for lo in range(0, len(idx), per):
        e = np.repeat(idx[lo:lo + per], rays)
        m = len(e)
        # a point on the element: a triangle by area, then uniform barycentrics
        tw = el.tri_weight[e] * 0.5 * np.linalg.norm(np.cross(el.tris[e, :, 1] - el.tris[e, :, 0],
                                                              el.tris[e, :, 2] - el.tris[e, :, 0]), axis=2)
        second = rng.random(m) * tw.sum(1) > tw[:, 0]
        T = el.tris[e, second.astype(int)]
        u, v = rng.random(m), rng.random(m)
        flip = u + v > 1
        u, v = np.where(flip, 1 - u, u), np.where(flip, 1 - v, v)
        x = T[:, 0] + u[:, None] * (T[:, 1] - T[:, 0]) + v[:, None] * (T[:, 2] - T[:, 0])
        nrm = el.normal[e]
        a = np.where(np.abs(nrm[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        t = np.cross(nrm, a)
        t /= np.linalg.norm(t, axis=1, keepdims=True)
        b = np.cross(nrm, t)
        r1, r2 = rng.random(m), rng.random(m)
        rr, phi = np.sqrt(r1), 2 * np.pi * r2
        d = (rr * np.cos(phi))[:, None] * t + (rr * np.sin(phi))[:, None] * b + np.sqrt(1 - r1)[:, None] * nrm
        o = np.ascontiguousarray(vis.local(x) + vis.eps_local * nrm, np.float32)
        d = np.ascontiguousarray(d, np.float32)
        hit = scene.run(o, d, query="INTERSECT", output=1)
        prim = np.asarray(hit["primID"])
        got = prim >= 0
        he = el.tri_element[np.where(got, prim, 0)]
        facing = (np.einsum("ij,ij->i", el.normal[he], d) < 0) | two_sided[el.face[he]]
        tfar = np.asarray(hit["tfar"], np.float32)
        reach = np.where(got, np.maximum(tfar - np.float32(2 * vis.eps_local), 0), 0).astype(np.float32)
        free = vis.segments_free(o, np.ascontiguousarray(d * reach[:, None], np.float32))
        ok = got & facing & free
        k = len(e) // rays
        row = np.repeat(np.arange(k), rays)
        h = np.zeros((k, n_labels))
        np.add.at(h, (row[ok], label[he[ok]]), 1.0)
        hits[lo:lo + k] = h / rays
        gathered[lo:lo + k] = np.bincount(row[ok], value[he[ok]], minlength=k) / rays
    return hits, gathered


def dense_by_kind(s, G, theta):
    """(n, 5) the dense G's row sums of F split by the kind of link covering each
    pair (KINDS, then 'no link'); works in the tree's order."""
    el, tree, L = s.elements, s.rows.tree, s.rows.links
    n = el.n
    ck, ek = link_kinds(tree, L, el, theta)
    pos = np.empty(n, np.int64)
    pos[tree.order] = np.arange(n)
    cov = np.full((n, n), 4, np.int8)
    lo, hi = tree.lo, tree.hi
    for p, q, k in zip(L.p, L.q, ck):
        cov[lo[p]:hi[p], lo[q]:hi[q]] = k
        cov[lo[q]:hi[q], lo[p]:hi[p]] = k
    pa, pb = pos[L.a], pos[L.b]
    cov[pa, pb] = ek
    cov[pb, pa] = ek
    Gs = G[np.ix_(tree.order, tree.order)]
    out = np.zeros((n, 5))
    for k in range(5):
        out[tree.order, k] = np.where(cov == k, Gs, 0.0).sum(1) / el.area[tree.order]
    return out


def wmean(x, w):
    return float((w * x).sum() / w.sum())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=10000)
    ap.add_argument("--sample", type=int, default=4000, help="elements the Monte Carlo oracle traces from")
    ap.add_argument("--rays", type=int, default=1024, help="rays per sampled element")
    ap.add_argument("--dense", action="store_true", help="also the full matrix (10k: ~1.5 GB)")
    ap.add_argument("--opt", default="", help="more SolveOptions, e.g. link_tolerance=5e-5")
    ap.add_argument("--gather", action="store_true",
                    help="solve, then compare what each sampled receiver gathers of the solution")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    opts = {}
    for kv in filter(None, a.opt.split(",")):
        k, v = kv.split("=")
        opts[k] = type(getattr(SolveOptions(), k))(v)
    t0 = time.perf_counter()
    floor = furnished_floor(a.size)
    o = SolveOptions(storage="hierarchy", corner_gather=False, open_slits=False, **opts)
    s = Solver(floor.arrays, o)
    el = s.elements
    L = s.rows.links
    print(f"load {os.getloadavg()[0]:.1f}; {el.n:,} elements, {len(L.p):,} cluster and {len(L.a):,} element links, "
          f"setup {time.perf_counter() - t0:.1f} s", flush=True)
    rs = row_sums_by_kind(s, o.link_theta)
    total = rs.sum(1)
    part = total > 1e-3
    open_ = s.ff.open_frac >= 1
    kinds = np.array(floor.object_kind)[floor.face_object[el.face]]
    rng = np.random.default_rng(0)
    names, label = np.unique(kinds, return_inverse=True)
    per_kind = a.sample // len(names)
    idx = []
    for i in range(len(names)):      # the same number of elements of each object kind (all, if fewer)
        cand = np.flatnonzero(part & open_ & (label == i))
        idx.append(rng.choice(cand, min(per_kind, len(cand)), replace=False))
    idx = np.sort(np.concatenate(idx))
    t = time.perf_counter()
    b = None
    if a.gather:
        # the bake's own solution: what each receiver gathers of it, through the links and by rays
        s.advance()
        b = s.state.B.sum(1)
    mck, mcb = monte_carlo(el, s.visibility, idx, a.rays, label, len(names), b)
    mc = mck.sum(1)
    print(f"monte carlo: {len(idx):,} elements x {a.rays} rays, {time.perf_counter() - t:.1f} s", flush=True)
    A = el.area
    to_kind = np.stack([s.rows._raw_times((label == i).astype(float)) / A for i in range(len(names))], 1)
    res = {"size": a.size, "elements": el.n, "cluster_links": int(len(L.p)), "element_links": int(len(L.a)),
           "opts": opts}
    share = {k: wmean(rs[part, i], A[part]) for i, k in enumerate(KINDS)}
    res["row_sum_by_link_kind"] = share
    print("row sum by link kind (all taking part):", json.dumps({k: round(v, 4) for k, v in share.items()}))
    d = total[idx] - mc
    res["mc"] = {"hier": wmean(total[idx], A[idx]), "mc": wmean(mc, A[idx]), "diff": wmean(d, A[idx]),
                 "rel": wmean(d, A[idx]) / wmean(mc, A[idx]),
                 "mc_se": float(np.sqrt((mc * (1 - mc) / a.rays).mean() / len(idx)))}
    print("sampled: hierarchy %.4f, monte carlo %.4f, diff %+.4f (%+.2f%%), MC s.e. of the mean %.4f" % (
        res["mc"]["hier"], res["mc"]["mc"], res["mc"]["diff"], 100 * res["mc"]["rel"], res["mc"]["mc_se"]))
    over = total > 1.0
    res["over_one"] = {"share": float(over[part].mean()), "mean_excess": wmean(np.maximum(total - 1, 0)[part], A[part]),
                       "max": float(total.max()), "p99": float(np.percentile(total[part], 99))}
    print("row sums over 1: %.1f%% of the elements taking part, mean excess %.5f, p99 %.5f, max %.4f" % (
        100 * res["over_one"]["share"], res["over_one"]["mean_excess"], res["over_one"]["p99"], res["over_one"]["max"]))
    res["by_object_kind"] = {}
    print("| object kind | sampled | hierarchy | monte carlo | diff | rel | " + " | ".join(KINDS) + " |")
    for k in np.unique(kinds):
        m = kinds[idx] == k
        if not m.any():
            continue
        w = A[idx][m]
        row = {"n": int(m.sum()), "hier": wmean(total[idx][m], w), "mc": wmean(mc[m], w)}
        row["rel"] = (row["hier"] - row["mc"]) / max(row["mc"], 1e-12)
        row["kinds"] = [wmean(rs[idx][m, i], w) for i in range(4)]
        row["to_kind_hier"] = dict(zip(names.tolist(), (w @ to_kind[idx][m] / w.sum()).tolist()))
        row["to_kind_mc"] = dict(zip(names.tolist(), (w @ mck[m] / w.sum()).tolist()))
        res["by_object_kind"][k] = row
        print(f"| {k} | {row['n']} | {row['hier']:.4f} | {row['mc']:.4f} | {row['hier'] - row['mc']:+.4f} | "
              f"{row['rel']:+.2%} | " + " | ".join(f"{x:.4f}" for x in row["kinds"]) + " |", flush=True)
    if a.gather:
        hb_raw = s.rows._raw_times(b)[idx] / A[idx]
        hb = s.rows.times(b)[idx] / A[idx]
        res["gather"] = {}
        print("| object kind | gathered, links raw | links as solved (closure, cap) | monte carlo | raw rel | solved rel |")
        for k in res["by_object_kind"]:
            m = kinds[idx] == k
            w = A[idx][m]
            g = [wmean(x[m], w) for x in (hb_raw, hb, mcb)]
            res["gather"][k] = g
            print(f"| {k} | {g[0]:.5g} | {g[1]:.5g} | {g[2]:.5g} | {g[0] / g[2] - 1:+.2%} | {g[1] / g[2] - 1:+.2%} |")
    print("F from each kind (rows) to each kind (columns), hierarchy - monte carlo:")
    print("| from \\ to | " + " | ".join(names) + " |")
    for k, row in res["by_object_kind"].items():
        print(f"| {k} | " + " | ".join(f"{row['to_kind_hier'][c] - row['to_kind_mc'][c]:+.4f}" for c in names) + " |")
    if a.dense:
        from interleaved_radiosity.solver.transport.formfactor import FormFactors
        t = time.perf_counter()
        G = FormFactors(el, s.visibility, cache_memory_mb=0).dense()
        print(f"dense G {time.perf_counter() - t:.1f} s", flush=True)
        dk = dense_by_kind(s, G, o.link_theta)
        del G
        res["dense"] = {}
        print("| link kind | hierarchy | dense, same pairs | diff | rel |")
        for i, k in enumerate(KINDS + ("no link",)):
            h = wmean(rs[part, i], A[part]) if i < 4 else 0.0
            g = wmean(dk[part, i], A[part])
            res["dense"][k] = {"hier": h, "dense": g}
            print(f"| {k} | {h:.5f} | {g:.5f} | {h - g:+.5f} | {(h - g) / max(g, 1e-12):+.2%} |")
        dt = dk.sum(1)
        res["dense"]["total"] = {"hier": wmean(total[part], A[part]), "dense": wmean(dt[part], A[part])}
        print("total: hierarchy %.5f dense %.5f; dense vs monte carlo on the sample: %+.4f" % (
            res["dense"]["total"]["hier"], res["dense"]["total"]["dense"], wmean(dt[idx] - mc, A[idx])))
        res["dense"]["by_object_kind"] = {}
        for k in np.unique(kinds):
            m = part & (kinds == k)
            row = [wmean(rs[m, i] - dk[m, i], A[m]) for i in range(4)] + [-wmean(dk[m, 4], A[m])]
            res["dense"]["by_object_kind"][k] = row
            print(f"  {k:<9} hierarchy - dense by kind: " + " ".join(f"{x:+.5f}" for x in row))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()

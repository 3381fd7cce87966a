"""Every object's mean on the furnished floor: our hierarchy bake against Cycles (issue 13).

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.floor_cycles --target 50000 --samples 64 --seeds 1,2

The floor (benchmarks/floor_scene.py) is solved by our solver straight from its
arrays (`--opt`, default the hierarchy to the default tolerance, no corner
gather: element values), and brought into Blender through the OBJ importer
(floor_import.import_floor: one object per floor object, purely diffuse) and
baked by Cycles (operators/bridge/oracle.cycles_bake: COMBINED into a corner
FLOAT_COLOR attribute, 64 diffuse bounces, no clamping, no denoising, no
adaptive sampling) once per seed in `--seeds`.

Per object: ours = the area-weighted mean of its front elements' exitance / pi
(radiance, what both bakes store); Cycles = the mean of its corners weighted by
area / 3 of every triangle at them (corner_weights). With `--corners` ours is
what the bake writes: the final gather at each corner's point, weighted the
same way as Cycles' corners (area / 3 of each triangle at each of its corners),
so both sides are the same quadrature of the object's radiance; for small
objects at these element sizes that differs from the element mean by several
per cent (the element mean is the energy-consistent one, the corner mean is
what the user sees and what Cycles stores). Compared per channel:
rel = ours / Cycles - 1; an object's figure is the channel mean of rel, and
its worst channel. Two seeds give each object's Cycles noise: the mean of the
two has a standard error of |a - b| / 2. Lamps (emitters) are left out.

Each stage is cached in `--out` (floor_cycles_<what><target>...npz) and reused
unless `--fresh`; timings are wall seconds of the bake calls.
Output: <out>/floor_cycles<target>.json (every object) and a summary on stdout.
"""
from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.solve import Solver

from .common import machine
from .floor_scene import furnished_floor
from .run_hierarchy import parse_opts


def _object_means(O, obj, w, values):
    """(O,3) weighted mean of `values` (N,3) per object `obj` (N,), radiance (/ pi)."""
    num = np.zeros((O, 3))
    np.add.at(num, obj, values * w[:, None])
    den = np.bincount(obj, weights=w, minlength=O)
    return num / np.where(den > 0, den, 1.0)[:, None] / np.pi


def corner_means(floor, result):
    """(O,3) per-object mean radiance of the corners the bake writes (Result.corners,
    (T,3,3) exitance at each input triangle's corners), each corner weighted by a
    third of its triangle's area, as oracle.corner_weights weights Cycles' corners."""
    el = result.elements
    T = el.input_triangles
    V = el.input_vertices
    area = 0.5 * np.linalg.norm(np.cross(V[T[:, 1]] - V[T[:, 0]], V[T[:, 2]] - V[T[:, 0]]), axis=1)
    has = el.corner_element >= 0                                   # (T,3): a corner with a front element
    obj = np.repeat(floor.face_object[floor.arrays.tri_face][:, None], 3, axis=1)
    w = np.repeat(area[:, None] / 3.0, 3, axis=1)
    return _object_means(len(floor.object_names), obj[has], w[has], result.corners[has])


def ours(floor, opts: dict, corners: bool = False):
    """(O,3) per-object mean radiance of our bake, and the run's facts. `corners`:
    the means of the written corners (the final gather) instead of the elements'."""
    t = time.perf_counter()
    s = Solver(floor.arrays, SolveOptions(corner_gather=corners, **opts))
    s.advance()
    r = s.result(corners=corners)
    wall = time.perf_counter() - t
    el = r.elements
    front = ~el.back
    means = _object_means(len(floor.object_names), floor.face_object[el.face[front]], el.area[front],
                          r.radiosity[front])
    facts = {"seconds": wall, "elements": r.stats["elements"], "storage": r.stats["storage"],
             "stop": r.stop_reason, "links": r.stats.get("links"), "unshot": r.history[-1]["unshot"],
             "timings": {k: v for k, v in r.timings.items() if v is not None}}
    if corners:
        if r.corners is None:
            raise RuntimeError("the bake returned no corners")
        facts["element_means"] = means.tolist()
        means = corner_means(floor, r)
    return means, facts


def cycles(floor, samples: int, seed: int, workdir: str):
    """(O,3) per-object mean radiance of a Cycles bake of the imported floor, and seconds."""
    import bpy

    from interleaved_radiosity.operators.bridge.oracle import attribute_colours, corner_weights, cycles_bake

    from .floor_import import import_floor
    import_floor(floor, workdir, name=f"floor_cycles{floor.params['target_faces']}")
    objs = [o for o in bpy.context.scene.objects if o.type == "MESH"]
    seconds = cycles_bake(objs, samples=samples, seed=seed)
    index = {n: k for k, n in enumerate(floor.object_names)}
    means = np.full((len(floor.object_names), 3), np.nan)
    for o in objs:
        w = corner_weights(o.data)
        c = attribute_colours(o, "Cycles")[:, :3].astype(float)
        means[index[o.name]] = (w @ c) / w.sum()
    return means, seconds


def _cached(path, fresh, make):
    if os.path.exists(path) and not fresh:
        z = np.load(path, allow_pickle=True)
        return z["means"], json.loads(str(z["facts"]))
    means, facts = make()
    np.savez(path, means=means, facts=json.dumps(facts))
    return means, facts


def compare(floor, mine, cyc, samples=None):
    """Per-object relative difference against the Cycles seeds' mean, and its noise.
    samples (len(cyc),): each seed's sample count (None: equal). The seeds are
    weighted by their samples (a seed of n samples has variance sigma^2 / n);
    the noise is the weighted mean's standard error, sqrt(s^2 / sum n) with
    s^2 = sum n_i (x_i - mean)^2 / (seeds - 1): |a - b| / 2 for two equal seeds."""
    n = np.ones(len(cyc)) if samples is None else np.asarray(samples, float)
    w = n[:, None, None]
    c = (w * cyc).sum(0) / n.sum()
    rel = mine / c - 1.0                                   # (O,3)
    if len(cyc) > 1:
        s2 = (w * (cyc - c) ** 2).sum(0) / (len(cyc) - 1)
        noise = np.sqrt(s2 / n.sum()) / c
    else:
        noise = np.full_like(c, np.nan)
    keep = np.asarray(floor.object_strength) == 0
    area = np.bincount(floor.face_object, weights=floor.face_area(), minlength=len(floor.object_names))
    faces = np.bincount(floor.face_object, minlength=len(floor.object_names))
    rows = []
    for k in np.flatnonzero(keep):
        rows.append({"object": floor.object_names[k], "kind": floor.object_kind[k], "faces": int(faces[k]),
                     "area": float(area[k]), "ours": mine[k].tolist(), "cycles": c[k].tolist(),
                     "rel": float(rel[k].mean()), "rel_worst_channel": float(rel[k][np.argmax(np.abs(rel[k]))]),
                     "cycles_noise": float(noise[k].mean())})
    return rows


def summary(rows):
    a = np.array([abs(r["rel"]) for r in rows])
    wc = np.array([abs(r["rel_worst_channel"]) for r in rows])
    nz = np.array([r["cycles_noise"] for r in rows])
    kinds = sorted({r["kind"] for r in rows})
    per_kind = {}
    for k in kinds:
        sel = [r for r in rows if r["kind"] == k]
        v = np.array([r["rel"] for r in sel])
        z = np.array([r["cycles_noise"] for r in sel])
        per_kind[k] = {"objects": len(sel), "mean_rel": float(v.mean()), "max_abs_rel": float(np.abs(v).max()),
                       "over_3pct": int((np.abs(v) > 0.03).sum()),
                       "over_3pct_beyond_2_noise": int((np.abs(v) > 0.03 + 2 * z).sum())}
    worst = sorted(rows, key=lambda r: -abs(r["rel"]))[:12]
    return {"objects": len(rows),
            "abs_rel_percentiles": {q: float(np.percentile(a, q)) for q in (50, 90, 99, 100)},
            "over_3pct": int((a > 0.03).sum()), "over_3pct_worst_channel": int((wc > 0.03).sum()),
            # over 3% by more than the Cycles mean's own noise (one and two standard errors):
            # with 16-sample seeds the noise alone puts many small objects past 3%
            "over_3pct_beyond_1_noise": int((a > 0.03 + nz).sum()),
            "over_3pct_beyond_2_noise": int((a > 0.03 + 2 * nz).sum()),
            "cycles_noise_median": float(np.nanmedian(nz)), "cycles_noise_max": float(np.nanmax(nz)),
            "per_kind": per_kind, "worst": worst}


def seed_list(spec: str, samples: int):
    """[(seed, samples)] from '1,2,3@64' (a seed without @ takes `samples`)."""
    out = []
    for item in spec.split(","):
        seed, _, n = item.strip().partition("@")
        out.append((int(seed), int(n) if n else samples))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--target", type=int, default=50000)
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--seeds", default="1,2",
                    help="Cycles seeds, each SEED or SEED@SAMPLES (default --samples), e.g. 1,2,3@64; "
                         "the seeds' mean is weighted by their samples")
    ap.add_argument("--opt", default="storage=hierarchy", help="our SolveOptions, e.g. 'link_tolerance=1e-3'")
    ap.add_argument("--corners", action="store_true",
                    help="ours from the written corners (the final gather), weighted as Cycles' corners")
    ap.add_argument("--stage", default="all", choices=("all", "ours", "cycles"))
    ap.add_argument("--out", default="benchmarks/out")
    ap.add_argument("--fresh", action="store_true", help="recompute cached stages")
    a = ap.parse_args(argv)
    os.makedirs(a.out, exist_ok=True)
    floor = furnished_floor(a.target)
    opts = parse_opts(a.opt)
    tag = a.opt.replace("=", "").replace(",", "_") + ("_corners" if a.corners else "")
    report = {"machine": machine(), "target": a.target, "faces": floor.n_faces,
              "objects": len(floor.object_names), "options": opts}
    if a.stage in ("all", "ours"):
        mine, facts = _cached(os.path.join(a.out, f"floor_cycles_ours{a.target}_{tag}.npz"), a.fresh,
                              lambda: ours(floor, opts, a.corners))
        report["ours"] = facts
        print("ours", json.dumps(facts, default=str), flush=True)
    cyc = []
    if a.stage in ("all", "cycles"):
        report["cycles"] = []
        for seed, n in seed_list(a.seeds, a.samples):
            def bake(seed=seed, n=n):
                m, sec = cycles(floor, n, seed, a.out)
                return m, {"seconds": sec, "samples": n, "seed": seed}
            m, facts = _cached(os.path.join(a.out, f"floor_cycles_cycles{a.target}_s{n}_seed{seed}.npz"),
                               a.fresh, bake)
            cyc.append(m)
            report["cycles"].append(facts)
            print("cycles", json.dumps(facts), flush=True)
    if a.stage == "all":
        ns = [f["samples"] for f in report["cycles"]]
        rows = compare(floor, mine, np.array(cyc), ns)
        report["summary"] = summary(rows)
        report["rows"] = rows
        print(json.dumps(report["summary"], indent=1))
        if a.corners and "element_means" in report["ours"]:
            # the same objects with the element means, for the comparison of the two
            el_rows = compare(floor, np.array(report["ours"]["element_means"]), np.array(cyc), ns)
            report["summary_element_means"] = summary(el_rows)
            print("element means:", json.dumps({k: report["summary_element_means"][k]
                                                for k in ("over_3pct", "abs_rel_percentiles")}))
        stag = f"s{a.samples}" if len(set(ns)) == 1 and ns[0] == a.samples else "s" + "+".join(map(str, ns))
        with open(os.path.join(a.out, f"floor_cycles{a.target}_{tag}_{stag}.json"), "w") as f:
            json.dump(report, f, indent=1)


if __name__ == "__main__":
    main()

"""Cycles against our bake on the Cornell box, both to a colour attribute.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.run_cycles --out benchmarks/out

Cycles bakes COMBINED to a corner colour attribute at 16..1024 samples and a
high-sample reference; our bake (the full pipeline: export, solve, write
back) is run converged. Error = area-weighted mean over polygons and
channels of |c - ref| / max(ref, 1e-3 mean(ref)), c = a polygon's mean
corner colour (ours written back flat), same meshes. The error of our converged bake is our discretisation error
(element means against Cycles' per-vertex radiance) plus the reference's
noise; "Cycles seconds to our error" interpolates Cycles' error curve.
Writes cycles.json and cycles.md.
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

from .common import machine, save

SAMPLES = (16, 32, 64, 128, 256, 512, 1024)


def _attr(obj, name):
    from interleaved_radiosity.operators.bridge.oracle import attribute_colours
    return attribute_colours(obj, name)[:, :3].astype(np.float64)


def _face_means(obj, name):
    """Mean of each polygon's corner colours, and polygon areas.

    Cycles samples radiance at the vertices, we store element means: corner
    by corner they differ by the discretisation at every vertex (a room
    corner is dark for Cycles, an average of its elements for us), so both
    are compared per polygon (= per element here, written back flat).
    """
    m = obj.data
    c = _attr(obj, name)
    n = len(m.polygons)
    start = np.empty(n, np.int32)
    total = np.empty(n, np.int32)
    area = np.empty(n, np.float32)
    m.polygons.foreach_get("loop_start", start)
    m.polygons.foreach_get("loop_total", total)
    m.polygons.foreach_get("area", area)
    return np.add.reduceat(c, start, axis=0) / total[:, None], area.astype(np.float64)


def gather(objs, name):
    parts = [_face_means(o, name) for o in objs]
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


def cycles_bake(bpy, objs, name, samples):
    """The shared oracle bake (operators/oracle.py), seeded by the sample count."""
    from interleaved_radiosity.operators.bridge.oracle import cycles_bake as bake
    return bake(objs, name, samples, seed=samples)


def error(x, ref, w):
    floor = 1e-3 * (ref * w[:, None]).sum(0) / w.sum()
    e = np.abs(x - ref) / np.maximum(ref, floor)
    return float((e.mean(1) * w).sum() / w.sum())


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="benchmarks/out")
    ap.add_argument("--cell", type=float, default=0.1)
    ap.add_argument("--reference-samples", type=int, default=4096)
    ap.add_argument("--samples", default=",".join(map(str, SAMPLES)))
    args = ap.parse_args(argv)
    import bpy

    from interleaved_radiosity.operators.bake import pipeline
    from interleaved_radiosity.operators.bake.settings import BakeSettings

    from interleaved_radiosity.operators.bridge import build
    objs = build.new_cornell_scene(args.cell)
    # the first bake of a session also loads the compiled kernels (numba's
    # cache) once; the second is what every later bake costs. Cycles is
    # timed warm as well (its reference bake runs first).
    t = time.perf_counter()
    out = pipeline.run_bake(BakeSettings(method="gathering", tolerance=1e-6, smooth=False))
    ours_first_s = time.perf_counter() - t
    t = time.perf_counter()
    out = pipeline.run_bake(BakeSettings(method="gathering", tolerance=1e-6, smooth=False))
    ours_s = time.perf_counter() - t
    t_ref = cycles_bake(bpy, objs, "Ref", args.reference_samples)
    ref, w = gather(objs, "Ref")
    ours, _ = gather(objs, "Radiosity")
    res = {"machine": machine(), "cell": args.cell, "elements": out.result.stats["elements"],
           "polygons": int(len(w)), "ours_seconds": ours_s, "ours_seconds_first_bake": ours_first_s,
           "ours_error": error(ours, ref, w),
           "reference_samples": args.reference_samples, "reference_seconds": t_ref, "cycles": []}
    for s in map(int, args.samples.split(",")):
        dt = cycles_bake(bpy, objs, f"C{s}", s)
        x, _ = gather(objs, f"C{s}")
        res["cycles"].append({"samples": s, "seconds": dt, "error": error(x, ref, w)})
        print(res["cycles"][-1], flush=True)
    cyc = res["cycles"]
    e_ours = res["ours_error"]
    hit = next((c for c in cyc if c["error"] <= e_ours), None)
    res["cycles_seconds_to_our_error"] = None if hit is None else hit["seconds"]
    # Monte Carlo error ~ 1/sqrt(samples): extrapolate from the last point when not reached
    last = cyc[-1]
    res["cycles_seconds_to_our_error_extrapolated"] = last["seconds"] * (last["error"] / e_ours) ** 2
    save(os.path.join(args.out, "cycles.json"), res)
    md = [f"Cornell box, cell {args.cell} m: {res['elements']} elements, {res['polygons']} polygons (error per polygon, area-weighted); "
          f"reference Cycles {args.reference_samples} samples ({t_ref:.1f} s).", "",
          "| bake | seconds | error vs reference |", "|---|---|---|",
          f"| ours (gathering, converged, export + solve + write-back; first bake of the session "
          f"{ours_first_s:.2f} s) | {ours_s:.2f} | {e_ours:.4f} |"]
    md += [f"| Cycles {c['samples']} samples | {c['seconds']:.2f} | {c['error']:.4f} |" for c in cyc]
    reached = "not reached" if hit is None else f"{hit['seconds']:.2f}"
    md += ["", f"Cycles seconds to our bake's error: {reached} (1/sqrt(samples) extrapolation: "
           f"{res['cycles_seconds_to_our_error_extrapolated']:.1f} s) against our {ours_s:.2f} s."]
    with open(os.path.join(args.out, "cycles.md"), "w") as f:
        f.write("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()

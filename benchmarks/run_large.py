"""End to end at ~20,000 elements (issue 4's "1% within 10 s"), where the dense reference does not fit.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.run_large --out benchmarks/out

The exact solve of 20k elements needs three 20k x 20k float64 matrices
(9.6 GB, over the solver's memory budget) and ~10 minutes of LU, so
run_methods cannot take this size. Here the reference is the block
Gauss-Seidel solution of the same matrix iterated to 1e-7 unshot (float32 products: about as far as it goes; its
residual bound is printed). Each configuration runs the public Solver
without `reference`; the callback snapshots B (float32, paused, so not
counted) at most every --snap seconds, and p-error of every snapshot is
computed afterwards. Seconds are the solver's own clock (everything since
Solver() was created). Configurations (method:cache_memory_mb) at 20k:
gathering and auto at 3072 (the default: the float32 matrix, 1.6 GB, built
up front), gathering at 1024 (the float32 matrix does not fit, the float16
tiles of packed.py, 0.8 GB, do), auto at 256 (nothing fits: rows on demand).
At 50k (--target 50000) the float32 reference needs ~10 GB, so it runs in
its own process (--reference-out, then --reference-in) and the timed run is
the default budget (float16 tiles, 2.5 GB). Runs stop at 1e-6 unshot or
--time-limit seconds of iteration (rows on demand).
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

from interleaved_radiosity.solver import SolveOptions, Solver
from interleaved_radiosity.solver.iterate.error import perror_stats

from .common import THRESHOLDS, machine, save
from .scenes import scene_for


def run(arrays, method, cache_mb, time_limit, snap, tolerance=0.0, max_steps=10**7):
    opts = SolveOptions(method=method, cache_memory_mb=cache_mb, tolerance=tolerance, time_limit=time_limit,
                        max_steps=max_steps, history_limit=100000)
    s = Solver(arrays, opts)
    snaps = [(s.elapsed(), 0, s.state.B.astype(np.float32))]
    last = [snaps[0][0]]

    def cb(p):
        if p.seconds - last[0] >= snap:
            s._pause()
            snaps.append((p.seconds, p.step, s.state.B.astype(np.float32)))
            last[0] = p.seconds
            s._resume()
        return False

    s.advance(callback=cb)
    res = s.result()
    snaps.append((s.elapsed(), s.step, s.state.B.astype(np.float32)))
    return s, res, snaps


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="benchmarks/out")
    ap.add_argument("--target", type=int, default=20000)
    ap.add_argument("--time-limit", type=float, default=120.0, help="cap for rows-on-demand runs (s)")
    ap.add_argument("--snap", type=float, default=0.05)
    ap.add_argument("--configs", default="gathering:3072,auto:3072,gathering:1024,auto:256")
    ap.add_argument("--reference-out", help="compute the reference only, save it here (.npz) and stop")
    ap.add_argument("--reference-in", help="load the reference from here instead of computing it")
    ap.add_argument("--tag", default="", help="suffix of the output JSON name")
    args = ap.parse_args(argv)
    arrays, n, cell = scene_for("cornell", args.target)
    out = {"machine": machine(), "target": args.target, "cell_size": cell, "runs": []}
    if args.reference_in:
        z = np.load(args.reference_in, allow_pickle=True)
        ref, area = z["radiosity"], z["area"]
        out["reference"] = dict(z["meta"].item(), file=args.reference_in)
    else:
        # reference: block GS on the float32 matrix in memory to 1e-7 unshot (not timed for the table)
        t = time.perf_counter()
        s_ref, r_ref, _ = run(arrays, "gathering", max(2048.0, 4 * 1.2 * n * n / 2**20), np.inf, np.inf,
                              tolerance=1e-7, max_steps=60 * n)
        ref = r_ref.radiosity
        area = r_ref.elements.area
        out["reference"] = {"elements": r_ref.stats["elements"], "steps": r_ref.stats["steps"],
                            "sweeps": r_ref.stats["steps"] / r_ref.stats["elements"],
                            "stop": r_ref.stop_reason, "wall_s": time.perf_counter() - t, "timings": r_ref.timings,
                            "error_bound": {k: v for k, v in (r_ref.error_bound or {}).items() if k != "absolute"},
                            "peak_rss_mb_process": __import__("resource").getrusage(
                                __import__("resource").RUSAGE_SELF).ru_maxrss / 1024,
                            "load_avg_1m_after": os.getloadavg()[0]}
        print("reference", out["reference"], flush=True)
        del s_ref
        if args.reference_out:
            np.savez(args.reference_out, radiosity=ref, area=area, meta=np.array(out["reference"], dtype=object))
            return
    for cfg in args.configs.split(","):
        method, cache = cfg.split(":")
        load0 = os.getloadavg()[0]
        s, res, snaps = run(arrays, method, float(cache), args.time_limit, args.snap, tolerance=1e-6)
        hist = []
        for sec, step, B in snaps:
            p = perror_stats(B.astype(np.float64), ref, area)["all"]
            hist.append({"seconds": sec, "step": step, **p})
        reach = {}
        for stat in ("mean", "p95", "max"):
            for th in THRESHOLDS:
                hit = next((h for h in hist if h[stat] <= th), None)
                reach[f"{stat}<={th:g}"] = hit and {"seconds": hit["seconds"], "step": hit["step"]}
        r = {"method": method, "cache_memory_mb": float(cache), "elements": res.stats["elements"],
             "auto_choice": res.stats.get("auto_choice"), "stop_reason": res.stop_reason,
             "timings": res.timings, "stats": res.stats, "reach": reach, "history": hist,
             "load_avg_1m_before": load0, "load_avg_1m_after": os.getloadavg()[0],
             "peak_rss_mb_process": __import__("resource").getrusage(__import__("resource").RUSAGE_SELF).ru_maxrss / 1024}
        out["runs"].append(r)
        tm = res.timings
        print(f"{method} cache={cache}: choice={r['auto_choice']} stop={res.stop_reason} "
              f"elements {tm['elements']:.2f} bvh {tm['bvh']:.2f} light {tm['direct_light']:.2f} "
              f"ff {tm['form_factors']:.2f} iter {tm['iterations']:.2f} total {tm['total']:.2f}; "
              f"10%: {reach['mean<=0.1']} 1%: {reach['mean<=0.01']} final mean {hist[-1]['mean']:.4f}", flush=True)
        save(os.path.join(args.out, f"large{args.target}{args.tag}.json"), out)
        del s, res, snaps


if __name__ == "__main__":
    main()

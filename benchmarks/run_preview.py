"""The preview before the links, and the time to converge, on the furnished floor (issue 13).

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.run_preview --size 50000 --methods auto,interleaved

One process per call; per method: `Solver(defer=True)` (elements, BVH,
direct light, the first bounce of the emitters: solver/transport/first_bounce.py),
the preview's seconds (the solver's clock, and wall seconds since the scene
was built), then `build()` (the links) and the iteration to `--tolerance`.
The preview's error is measured against the converged result of the same run
(perror_stats: area-weighted mean, rms, p95 of the relative error per
element), and against the exact first bounce through the links (E + rho
(H_direct + F E), one product), which separates the estimator's noise from
the bounces a preview cannot have. The iteration's error against the
converged result is sampled at every callback: the seconds at which its
mean first falls under 2% and 1%. With several methods the first one's
final result is the "converged" reference of the others.
"""
from __future__ import annotations

import argparse
import json
import resource
import time

import numpy as np

from interleaved_radiosity.solver.iterate.error import perror_stats
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.solve import Solver
import importlib

solve_module = importlib.import_module("interleaved_radiosity.solver.solve")

from .floor_scene import furnished_floor


def run(arrays, method, tolerance, every, time_limit=np.inf, ref=None):
    t = time.perf_counter()
    s = Solver(arrays, SolveOptions(method=method, storage="hierarchy", corner_gather=False,
                                    tolerance=tolerance, max_steps=10**9, time_limit=time_limit), defer=True)
    wall_preview = time.perf_counter() - t
    pv = s.result()
    s.build()
    wall_built = time.perf_counter() - t
    el = s.elements
    E = np.where(el.emission.max(1, keepdims=True) > 0, el.emission, 0.0)
    first = s.initial + el.reflectance * (s.rows.times(E) / el.area[:, None])
    seen, last = [], [-np.inf]

    def cb(p):
        now = time.perf_counter() - t
        if now - last[0] >= every:
            last[0] = now
            seen.append((now, p.radiosity.copy()))
        return False
    s.advance(callback=cb)
    r = s.result()
    total = time.perf_counter() - t
    A = el.area
    ref = r.radiosity if ref is None else ref
    trace = [(round(x, 2), perror_stats(B, ref, A)["all"]["mean"]) for x, B in seen]
    reach = {f"{int(100 * q)}%": next((x for x, e in trace if e <= q), None) for q in (0.02, 0.01)}
    rnd = lambda d: {k: round(v, 4) for k, v in d.items()}
    return {"method": method, "warm_start": solve_module.WARM_START, "elements": el.n, "preview_s": round(pv.timings["total"], 2),
            "preview_wall_s": round(wall_preview, 2),
            "preview_stages": {k: round(v, 2) for k, v in pv.timings.items()},
            "preview_vs_converged": rnd(perror_stats(pv.radiosity, ref, A)["all"]),
            "first_bounce_vs_converged": rnd(perror_stats(first, ref, A)["all"]),
            "final_vs_converged": rnd(perror_stats(r.radiosity, ref, A)["all"]),
            "preview_vs_first_bounce": rnd(perror_stats(pv.radiosity, first, A)["all"]),
            # reflected power (B - E, area-weighted, all channels) of the preview over the reference's
            "preview_power_ratio": round(float((A[:, None] * (pv.radiosity - el.emission)).sum()
                                               / (A[:, None] * (ref - el.emission)).sum()), 4),
            "built_wall_s": round(wall_built, 2), "converged_wall_s": round(total, 2),
            "stop": r.stop_reason, "steps": r.stats["steps"], "shots": r.stats["shots"],
            "gathers": r.stats["gathers"], "reach_wall_s": reach, "trace": trace[:: max(1, len(trace) // 12)],
            "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)}, r.radiosity


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=50000, help="target faces of the furnished floor")
    ap.add_argument("--methods", default="auto")
    ap.add_argument("--tolerance", type=float, default=1e-5)
    ap.add_argument("--every", type=float, default=1.0, help="seconds between error samples")
    ap.add_argument("--time-limit", type=float, default=np.inf, help="seconds of iteration per method")
    ap.add_argument("--cold", action="store_true",
                    help="conjugate gradients from the direct light, not from the preview (solve.WARM_START)")
    ap.add_argument("--json", help="append the rows here")
    a = ap.parse_args(argv)
    if a.cold:
        solve_module.WARM_START = False
    floor = furnished_floor(a.size)
    ref = None
    for m in a.methods.split(","):
        # the first method's final result is the others' "converged" reference
        row, B = run(floor.arrays, m, a.tolerance, a.every, a.time_limit, ref)
        ref = B if ref is None else ref
        print(json.dumps(row), flush=True)
        if a.json:
            with open(a.json, "a") as f:
                f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()

"""The preview before the links, and the time to converge, on the furnished floor (issue 13).

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.run_preview --size 50000 --methods auto,auto-cold,interleaved:2000:500

One process per call: `Solver(defer=True)` (elements, BVH, direct light,
the first bounce of the emitters: solver/transport/first_bounce.py), the
preview's seconds (the solver's clock, and wall seconds since the scene was
built), then `build()` (the links) once, and per method the iteration from
its start on the same links, the first method to `--tolerance` (the
reference), the others also up to `--time-limit` seconds.
The preview's error is measured against that reference
(perror_stats: area-weighted mean, rms, p95 of the relative error per
element), and against the exact first bounce through the links (E + rho
(H_direct + F E), one product), which separates the estimator's noise from
the bounces a preview cannot have. The iteration's error against the
reference is sampled every `--every` seconds: the iteration's seconds
(after the links) at which its mean first falls under 2% and 1%.
"""
from __future__ import annotations

import argparse
import json
import resource
import time

import numpy as np

from interleaved_radiosity.solver.iterate import methods
from interleaved_radiosity.solver.iterate.error import perror_stats
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.solve import Solver
import importlib

solve_module = importlib.import_module("interleaved_radiosity.solver.solve")

from .floor_scene import furnished_floor


def iterate(s, spec, tolerance, every, time_limit, ref):
    """One method on the built solver `s` from the iteration's start; `spec` is
    name[:S:G] (sessions), or name-cold (conjugate gradients without the preview)."""
    name, *sg = spec.split(":")
    cold = name.endswith("-cold")
    name = name.removesuffix("-cold")
    o = s.options
    o.method, o.tolerance, o.time_limit = name, tolerance, time_limit
    if sg:
        o.shots_per_session, o.gathers_per_session = int(sg[0]), int(sg[1])
    o.validate()
    solve_module.WARM_START = not cold
    s._start_iteration()
    seen, last = [], [-np.inf]
    t = time.perf_counter()

    def cb(p):
        now = time.perf_counter() - t
        if now - last[0] >= every:
            last[0] = now
            seen.append((now, p.radiosity.copy()))
        return False
    s.advance(callback=cb)
    r = s.result()
    A = s.elements.area
    ref = r.radiosity if ref is None else ref
    trace = [(round(x, 2), round(perror_stats(B, ref, A)["all"]["mean"], 5)) for x, B in seen]
    reach = {f"{int(100 * q)}%": next((x for x, e in trace if e <= q), None) for q in (0.02, 0.01)}
    return {"method": spec, "iteration_s": round(time.perf_counter() - t, 2), "stop": r.stop_reason,
            "steps": r.stats["steps"], "shots": r.stats["shots"], "gathers": r.stats["gathers"],
            "final_vs_reference": {k: round(v, 4) for k, v in perror_stats(r.radiosity, ref, A)["all"].items()},
            "iteration_s_to": reach, "trace": trace[:: max(1, len(trace) // 12)]}, r.radiosity


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=50000, help="target faces of the furnished floor")
    ap.add_argument("--methods", default="auto", help="name[:S:G] or name-cold, comma separated; the first is the reference")
    ap.add_argument("--tolerance", type=float, default=1e-5)
    ap.add_argument("--every", type=float, default=1.0, help="seconds between error samples")
    ap.add_argument("--time-limit", type=float, default=np.inf, help="seconds of iteration per method (not the first)")
    ap.add_argument("--preview-only", type=int, default=0, metavar="K",
                    help="only the preview, K times in this process (seconds per stage, then the medians)")
    ap.add_argument("--json", help="append the rows here")
    a = ap.parse_args(argv)
    floor = furnished_floor(a.size)
    if a.preview_only:
        runs = []
        for _ in range(a.preview_only):
            pv = Solver(floor.arrays, SolveOptions(storage="hierarchy", corner_gather=False), defer=True).result()
            runs.append({k: round(v, 2) for k, v in pv.timings.items()})
            print(json.dumps(runs[-1]), flush=True)
        print(json.dumps({"median": {k: float(np.median([r[k] for r in runs])) for k in runs[0]}}))
        return
    t = time.perf_counter()
    s = Solver(floor.arrays, SolveOptions(storage="hierarchy", corner_gather=False, tolerance=a.tolerance,
                                          max_steps=10**9), defer=True)
    wall_preview = time.perf_counter() - t
    pv = s.result()
    st = methods.State(None, s.elements.area, s.elements.reflectance, s.initial)
    st.U = pv.unshot
    ambient = st.ambient()
    s.build()
    wall_built = time.perf_counter() - t
    el = s.elements
    A = el.area
    E = np.where(el.emission.max(1, keepdims=True) > 0, el.emission, 0.0)
    first = s.initial + el.reflectance * (s.rows.times(E) / A[:, None])
    rnd = lambda d: {k: round(v, 4) for k, v in d.items()}
    ref, rows = None, []
    for i, m in enumerate(a.methods.split(",")):
        row, B = iterate(s, m, a.tolerance, a.every, np.inf if i == 0 else a.time_limit, ref)
        ref = B if ref is None else ref
        rows.append(row)
    head = {"elements": el.n, "preview_s": round(pv.timings["total"], 2), "preview_wall_s": round(wall_preview, 2),
            "preview_stages": {k: round(v, 2) for k, v in pv.timings.items()},
            "preview_rays": pv.history[0]["rays"],
            "preview_vs_reference": rnd(perror_stats(pv.radiosity, ref, A)["all"]),
            "first_bounce_vs_reference": rnd(perror_stats(first, ref, A)["all"]),
            "preview_vs_first_bounce": rnd(perror_stats(pv.radiosity, first, A)["all"]),
            # reflected power (B - E, area-weighted, all channels) of the preview over the reference's
            "preview_power_ratio": round(float((A[:, None] * (pv.radiosity - el.emission)).sum()
                                               / (A[:, None] * (ref - el.emission)).sum()), 4),
            # Cohen's ambient term on the preview's unshot (what ambient=True would display)
            "preview_ambient_vs_reference": rnd(perror_stats(pv.radiosity + ambient, ref, A)["all"]),
            "built_wall_s": round(wall_built, 2), "links_s": round(s.timings["links"], 2),
            "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)}
    out = {**head, "methods": rows}
    print(json.dumps(out), flush=True)
    if a.json:
        with open(a.json, "a") as f:
            f.write(json.dumps(out) + "\n")


if __name__ == "__main__":
    main()

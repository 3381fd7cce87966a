"""Shared helpers: run one method with a reference, summarise, write JSON."""
from __future__ import annotations

import json
import os
import platform
import time

import numpy as np

from interleaved_radiosity.solver import SolveOptions, Solver

THRESHOLDS = (0.10, 0.05, 0.01, 0.001)
CH = ("r", "g", "b", "all")

METHODS = [  # (label, method, S, G)
    ("gathering", "gathering", 100, 25),
    ("shooting", "shooting", 100, 25),
    ("overshooting", "overshooting", 100, 25),
    ("interleaved S=100 G=25", "interleaved", 100, 25),
    ("interleaved S=100 G=100", "interleaved", 100, 100),
    ("interleaved S=400 G=100", "interleaved", 400, 100),
    ("interleaved S=25 G=25", "interleaved", 25, 25),
    ("auto (session balance)", "auto", 100, 25),
]


def machine():
    from interleaved_radiosity.solver.transport import kernels
    load = os.getloadavg()
    return {"cpus": os.cpu_count(), "python": platform.python_version(), "load_avg_1m": load[0],
            "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS"), "pair_kernels": kernels.backend()}


def run_method(arrays, method, S=100, G=25, stop_mean=3e-4, max_steps=80_000, time_limit=90.0, **opt):
    """Run to `stop_mean` mean p-error (or the caps); history with p-error per entry.

    Seconds are the solver's own: everything since the Solver was created
    (elements, BVH, direct light, form factors, iterations), minus the
    reference solve and p-error bookkeeping, which it pauses.
    """
    opts = SolveOptions(method=method, shots_per_session=S, gathers_per_session=G, max_steps=max_steps,
                        tolerance=0.0, time_limit=time_limit, reference=True, history_limit=3000, **opt)
    t_wall = time.perf_counter()
    s = Solver(arrays, opts)

    def cb(_):
        h = s.history[-1].get("perror")
        return h is not None and h["all"]["mean"] <= stop_mean

    s.advance(callback=cb)
    res = s.result()
    hist = res.history
    start = hist[0]["seconds"]
    rows = []
    for h in hist:
        p = h["perror"]
        rows.append({"step": h["step"], "kind": h["kind"], "seconds": h["seconds"], "shots": h["shots"],
                     "gathers": h["gathers"], "rays": h["rays"],
                     **{f"{c}_{k}": p[c][k] for c in CH for k in ("mean", "p95", "max")}})
    out = {"method": method, "S": S, "G": G, "elements": res.stats["elements"], "timings": res.timings,
           "stats": res.stats, "stop_reason": res.stop_reason, "setup_seconds": start,
           "wall_seconds_incl_reference": time.perf_counter() - t_wall, "history": rows,
           "final_perror": res.perror}
    out["reach"] = reach_table(rows, start)
    return out, res


def reach_table(rows, start):
    """Steps and seconds (total and iteration only) to reach each mean p-error."""
    table = {}
    for stat in ("mean", "p95", "max"):
        for c in CH:
            for t in THRESHOLDS:
                hit = next((r for r in rows if r[f"{c}_{stat}"] <= t), None)
                table[f"{c}_{stat}<={t:g}"] = None if hit is None else {
                    "step": hit["step"], "seconds": hit["seconds"], "iter_seconds": hit["seconds"] - start}
    return table


def save(path, obj):
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=1, default=_default)
    os.replace(tmp, path)


def _default(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def fmt(x, digits=3):
    return "-" if x is None else f"{x:.{digits}f}"

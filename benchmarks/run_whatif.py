"""What the 1-second target needs: whole-matrix sweeps (solver/sweeps.py, not wired into solve.py).

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.run_whatif --out benchmarks/out

The solver's methods take one row per step in Python (~0.1-0.3 ms a step
at 5,000 elements): shooting needs ~3n steps to 1% mean p-error on the
Cornell box, so its iterations alone exceed the 1 s budget. With the matrix
in memory a Jacobi or Gauss-Seidel sweep is one matrix product. This
measures, for the benchmark scenes: elements + BVH + form factors, then
Jacobi sweeps (float32 matrix, float64 radiosity) and block Gauss-Seidel,
timed to 10/5/1/0.1% mean p-error against the dense direct solve.
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

from interleaved_radiosity.solver.iterate.error import perror_stats
from interleaved_radiosity.solver.transport.formfactor import FormFactors
from interleaved_radiosity.solver.transport.direct import direct_irradiance
from interleaved_radiosity.solver.iterate.methods import State, exact
from interleaved_radiosity.solver.geometry.elements import build_elements
from interleaved_radiosity.solver.iterate.sweeps import BLOCK_ROWS, block_gauss_seidel, jacobi
from interleaved_radiosity.solver.geometry.visibility import Visibility

from .common import THRESHOLDS, machine, save
from .scenes import scene_for

SCENES = {"cornell1300": ("cornell", 1300), "cornell5000": ("cornell", 5000), "room5000": ("room", 5000)}


def sweeps(G, rho, E, ref, area, kind, max_sweeps=60):
    """Sweeps of solver/sweeps.py, p-error after each (its bookkeeping not timed)."""
    st = State(None, area, rho, E)
    n = len(area)
    steps = jacobi(st, G) if kind == "jacobi" else block_gauss_seidel(st, G)
    per_sweep = 1 if kind == "jacobi" else -(-n // BLOCK_ROWS)
    t0 = time.perf_counter()
    out, paused = [], 0.0
    for k in range(1, max_sweeps + 1):
        for _ in range(per_sweep):
            next(steps)
        t = time.perf_counter()
        elapsed = t - t0 - paused           # p-error bookkeeping is not counted
        p = perror_stats(st.B, ref, area)["all"]
        paused += time.perf_counter() - t
        out.append({"sweep": k, "seconds": elapsed, **p})
        if p["mean"] < 1e-4:
            break
    return out


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="benchmarks/out")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    res = {"machine": machine(), "scenes": {}}
    md = ["| scene | elements | elements+BVH+light s | form factors s (median; CPU-s of both threads) | method | sweeps / s to "
          + " / ".join(f"{t:g}" for t in THRESHOLDS) + " (iteration only) | total s to 1% |", "|---" * 7 + "|"]
    for name, (kind, target) in SCENES.items():
        arrays, n, _ = scene_for(kind, target)
        setup, ffs, cpus = [], [], []
        for _ in range(args.repeats):
            t = time.perf_counter()
            a = arrays.validated()
            el = build_elements(a)
            vis = Visibility(a.vertices[a.triangles], threads=2)
            E = el.emission + el.reflectance * direct_irradiance(el, vis, a.lights)
            t1, c1 = time.perf_counter(), time.process_time()
            G = FormFactors(el, vis, cache_memory_mb=0)._compute_dense()
            t2, c2 = time.perf_counter(), time.process_time()
            setup.append(t1 - t)
            ffs.append(t2 - t1)
            cpus.append(c2 - c1)
        ref = exact(G.astype(np.float64) / el.area[:, None], el.reflectance, E)
        entry = {"elements": el.n, "setup_s": float(np.median(setup)), "form_factors_s": float(np.median(ffs)),
                 "form_factors_s_all": ffs, "form_factors_cpu_s": float(np.median(cpus)),
                 "load_avg_1m": os.getloadavg()[0]}
        for kind_ in ("jacobi", "block-gs"):
            h = sweeps(G, el.reflectance, E, ref, el.area, kind_)
            entry[kind_] = h
            cells = []
            for t in THRESHOLDS:
                hit = next((x for x in h if x["mean"] <= t), None)
                cells.append("-" if hit is None else f"{hit['sweep']} / {hit['seconds']:.3f}")
            hit = next((x for x in h if x["mean"] <= 0.01), None)
            total = None if hit is None else entry["setup_s"] + entry["form_factors_s"] + hit["seconds"]
            entry[f"{kind_}_total_to_1pct"] = total
            md.append(f"| {name} | {el.n} | {entry['setup_s']:.3f} | {entry['form_factors_s']:.2f} ({entry['form_factors_cpu_s']:.2f} CPU-s, load {entry['load_avg_1m']:.1f}) | {kind_} | "
                      + " ; ".join(cells) + f" | {'-' if total is None else f'{total:.2f}'} |")
        res["scenes"][name] = entry
        print(md[-2], md[-1], sep="\n", flush=True)
        save(os.path.join(args.out, "whatif.json"), res)
    with open(os.path.join(args.out, "whatif.md"), "w") as f:
        f.write("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()

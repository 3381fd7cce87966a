"""Adaptive vs uniform meshing at equal element budgets (issue 4, "model only
what the scene requires").

Both meshings refine the same input triangles by powers of two, so a uniform
split of k = 8 nests every coarser mesh and serves as the reference for the
continuous problem; each mesh is solved exactly (its own discrete optimum) and
sampled on the reference's elements. Figures: area-weighted mean |p| (floor
1e-3 x mean) and relative L1, per element count.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.run_adaptive --out benchmarks/out
"""
from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from interleaved_radiosity.solver import SolveOptions, solve
from interleaved_radiosity.solver.adaptive import error_on, solve_adaptive
from interleaved_radiosity.solver.scenes import cornell_box, to_arrays


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="benchmarks/out")
    ap.add_argument("--cell-size", type=float, default=0.2)
    ap.add_argument("--reference-split", type=int, default=8)
    a = ap.parse_args(argv)
    os.makedirs(a.out, exist_ok=True)
    arr = to_arrays(cornell_box(a.cell_size))
    T = len(arr.triangles)
    exact = SolveOptions(method="exact")
    t = time.perf_counter()
    ref = solve(arr, exact, split=np.full(T, a.reference_split))
    rows = {"reference": {"elements": ref.elements.n, "seconds": time.perf_counter() - t}, "uniform": [],
            "adaptive": []}
    k = 1
    while k < a.reference_split:
        r = solve(arr, exact, split=np.full(T, k))
        rows["uniform"].append({"split": k, "elements": r.elements.n, **error_on(r, ref)})
        k *= 2
    for threshold in (0.1, 0.2, 0.4):
        for levels in range(1, int(np.log2(a.reference_split))):
            r = solve_adaptive(arr, exact, levels=levels, threshold=threshold)
            rows["adaptive"].append({"threshold": threshold, "levels": levels,
                                     "elements": r.elements.n, **error_on(r, ref)})
    with open(os.path.join(a.out, "adaptive.json"), "w") as f:
        json.dump(rows, f, indent=1)
    print(f"reference: uniform split {a.reference_split}, {ref.elements.n} elements")
    print("| meshing | elements | mean abs p | relative L1 |\n|---|---|---|---|")
    for u in rows["uniform"]:
        print(f"| uniform k={u['split']} | {u['elements']} | {u['perror']:.3f} | {u['l1']:.3f} |")
    for u in rows["adaptive"]:
        print(f"| adaptive t={u['threshold']} levels={u['levels']} | {u['elements']} | "
              f"{u['perror']:.3f} | {u['l1']:.3f} |")


if __name__ == "__main__":
    main()

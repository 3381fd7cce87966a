"""The hierarchy against the dense exact solve of the same elements, on the Cornell box.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.hierarchy_small --cells 0.05,0.03 --tolerances 1.25e-3,5e-4
"""
from __future__ import annotations

import argparse
import time

from interleaved_radiosity.solver.iterate.error import perror
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.scenes import cornell_box, to_arrays
from interleaved_radiosity.solver.solve import solve


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cells", default="0.05,0.03")
    ap.add_argument("--tolerances", default="1.25e-3,5e-4")
    a = ap.parse_args(argv)
    print("| cell m | elements | link tolerance | mean p-error | signed | p95 | links s | rays | cluster links | "
          "element links |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for cell in map(float, a.cells.split(",")):
        sc = to_arrays(cornell_box(cell_size=cell))
        for tol in map(float, a.tolerances.split(",")):
            t = time.perf_counter()
            # reference_kind "exact": "auto" measures a hierarchy bake against the tight hierarchy
            r = solve(sc, SolveOptions(storage="hierarchy", link_tolerance=tol, reference=True, reference_kind="exact",
                                       tolerance=1e-6, corner_gather=False))
            L = r.stats["links"]
            A = r.elements.area
            signed = float((A / A.sum()) @ perror(r.radiosity, r.reference, A).mean(1))
            print(f"| {cell} | {r.stats['elements']:,} | {tol:g} | {r.perror['all']['mean']:.2%} | {signed:+.2%} | "
                  f"{r.perror['all']['p95']:.2%} | {r.timings['links']:.2f} | {L['rays']:,} | "
                  f"{L['cluster_links']:,} | {L['element_links']:,} |", flush=True)


if __name__ == "__main__":
    main()

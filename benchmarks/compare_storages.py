"""The hierarchy against the full matrix on the furnished floor, one process.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.compare_storages --size 10000 --storages hierarchy,matrix

For each storage: setup seconds (elements, visibility, links or form
factors), first preview, total to the tolerance, the solver's timings and
link counts, and the peak RSS of the process so far (ru_maxrss: run one
storage per process for a clean memory figure). With both storages, the
hierarchy's area-weighted mean relative error per element against the
matrix's converged result (the error's evolution over the iteration, the
final statistics, and the error per object kind).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import time

import numpy as np

from interleaved_radiosity.solver.iterate.error import perror, perror_stats
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.solve import Solver

from .floor_scene import furnished_floor


def run(arrays, storage, opts):
    t = time.perf_counter()
    s = Solver(arrays, SolveOptions(storage=storage, corner_gather=False, **opts))
    setup = time.perf_counter() - t
    seen = []

    def cb(p):
        seen.append((time.perf_counter() - t, p.radiosity.copy()))
        return False
    s.advance(callback=cb)
    r = s.result()
    row = {"storage": storage, "elements": r.stats["elements"], "setup_s": round(setup, 2),
           "first_preview_s": round(seen[0][0], 2) if seen else None,
           "total_s": round(time.perf_counter() - t, 2), "stop": r.stop_reason,
           "timings": {k: round(v, 2) for k, v in r.timings.items()},
           "links": r.stats.get("links"),
           "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)}
    return r, seen, row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=10000, help="target faces of the furnished floor")
    ap.add_argument("--storages", default="hierarchy,matrix")
    ap.add_argument("--tolerance", type=float, default=1e-5)
    ap.add_argument("--opt", default="", help="more SolveOptions, e.g. link_tolerance=1e-3")
    ap.add_argument("--json", help="write the rows here")
    a = ap.parse_args(argv)
    opts = {"tolerance": a.tolerance}
    for kv in filter(None, a.opt.split(",")):
        k, v = kv.split("=")
        opts[k] = type(getattr(SolveOptions(), k))(v)
    floor = furnished_floor(a.size)
    out = {}
    rows = []
    for storage in a.storages.split(","):
        r, seen, row = run(floor.arrays, storage, opts)
        out[storage] = (r, seen)
        rows.append(row)
        print(json.dumps(row), flush=True)
    if "hierarchy" in out and "matrix" in out:
        ref, A = out["matrix"][0].radiosity, out["matrix"][0].elements.area
        for t, B in out["hierarchy"][1][::3]:
            print(f"hierarchy at {t:.1f} s: mean error against the matrix {perror_stats(B, ref, A)['all']['mean']:.4f}")
        final = perror_stats(out["hierarchy"][0].radiosity, ref, A)["all"]
        print("final against the matrix", json.dumps({k: round(v, 4) for k, v in final.items()}))
        ps = perror(out["hierarchy"][0].radiosity, ref, A).mean(1)
        p = np.abs(perror(out["hierarchy"][0].radiosity, ref, A)).mean(1)
        el = out["matrix"][0].elements
        kinds = np.array(floor.object_kind)[floor.face_object[el.face]]
        w = A / A.sum()
        for k in np.unique(kinds):
            m = kinds == k
            print(f"  {k:<10} area {w[m].sum():.3f}  mean error {(w[m] @ p[m]) / w[m].sum():.4f}"
                  f"  signed {(w[m] @ ps[m]) / w[m].sum():+.4f}")
        rows.append({"final_against_matrix": final})
    if a.json:
        os.makedirs(os.path.dirname(os.path.abspath(a.json)), exist_ok=True)
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()

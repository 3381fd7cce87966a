"""The closure's cost at one size: main's close_or_cap against this tree's, from the same rows.

    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.closure_cost 50000 \
        --main /tmp/mainpkg/interleaved_radiosity/solver/transport/closure.py [--repeats 3] [--passes 3]

Builds `Solver(storage="hierarchy")` on the furnished floor once, then, in one
process and alternating (so that the load falls on all alike), the rows'
treatment from the rows before it (the diagonal `c` reset each time): the
`close_or_cap` of another tree's closure.py (`--main`, e.g. an archive of
main's; its probes: 64 rays on every element) against this tree's, and with
`--passes`, this tree's with that many Sinkhorn passes. Prints process CPU
and wall seconds (medians), the products taken, the rows scaled to 1 and
capped, the area-weighted mean row sum after, and how far each scale is
from the first's.
"""
from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import sys
import time

import numpy as np

from interleaved_radiosity.solver.geometry.enclosed import enclosed
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.transport import closure as C

from .floor_scene import furnished_floor

S = importlib.import_module("interleaved_radiosity.solver.solve")


def _load(path):
    spec = importlib.util.spec_from_file_location("other_closure", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["other_closure"] = mod          # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("faces", type=int)
    ap.add_argument("--main", required=True, help="another tree's solver/transport/closure.py")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--passes", type=int, default=None, help="also this tree's with this many Sinkhorn passes")
    a = ap.parse_args(argv)
    MC = _load(a.main)
    keep = {}
    orig = S.Solver._close_or_cap

    def before(self, rows):
        keep["c0"] = rows.c.copy()
        orig(self, rows)
    S.Solver._close_or_cap = before
    s = S.Solver(furnished_floor(a.faces).arrays, SolveOptions(storage="hierarchy", corner_gather=False))
    rows, el, vis = s.rows, s.elements, s.visibility
    openf = s.ff_open_frac >= 1.0
    tol = S.HIERARCHY_CLOSED_TOL
    count = [0]
    times = rows.times

    def counted(X):
        count[0] += 1
        return times(X)
    rows.times = counted

    def branch(passes=None):
        d = C.close_enclosed.__defaults__
        if passes is not None:
            C.close_enclosed.__defaults__ = (passes,) + d[1:]
        try:
            return C.close_or_cap(rows, el.area, True, tol, lambda among: enclosed(el, vis, among=among & openf))
        finally:
            C.close_enclosed.__defaults__ = d
    runs = {"main": lambda: MC.close_or_cap(rows, el.area, True, tol,
                                            lambda active: enclosed(el, vis, rays=64) & openf & active),
            "this tree": branch}
    if a.passes is not None:
        runs[f"{a.passes} passes"] = lambda: branch(a.passes)
    res, out = {k: [] for k in runs}, {}
    for r in range(a.repeats):
        for name, f in runs.items():
            rows.c, count[0] = keep["c0"].copy(), 0
            w, c = time.perf_counter(), time.process_time()
            tr = f()
            res[name].append((time.process_time() - c, time.perf_counter() - w, count[0], tr.enclosed, tr.capped))
            out[name] = rows.c.copy()
            print(f"{name} {r}: CPU {res[name][-1][0]:.2f} s, wall {res[name][-1][1]:.2f} s; "
                  f"load {os.getloadavg()[0]:.1f}", flush=True)
    A = el.area
    first = next(iter(runs))
    for name, v in res.items():
        rows.c = out[name]
        sm = rows.row_sums(A)
        print(f"{name}: median CPU {np.median([x[0] for x in v]):.2f} s, wall {np.median([x[1] for x in v]):.2f} s, "
              f"products {v[0][2]}, rows scaled to 1 {v[0][3]}, capped {v[0][4]}, mean row sum "
              f"{np.average(sm, weights=A):.6f}, max |c / c_{first} - 1| {np.abs(out[name] / out[first] - 1).max():.2e}")


if __name__ == "__main__":
    main()

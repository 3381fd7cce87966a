"""What each storage's transport gathers of a solution, against Monte Carlo rays.

    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.oracle_gather --size 50000 --mc 4000

The full matrix (float16 tiles where float32 does not fit: the 50k oracle) and
the default hierarchy, both without the closure (as benchmarks.oracle_sweep),
each converged (1e-5). For K fully open elements i sampled at random, the
gather sum_j F_ij B_j of a fixed B (the matrix's own solution, the lamps'
elements set to 0 so that no emitter's treatment enters) is computed three
ways: through the storage after the cap (what the solve used), through the
storage without the cap (its quadrature), and by cosine-weighted rays from
uniform points of i (benchmarks.hierarchy_rowsums.monte_carlo: what is
really seen). Area-weighted relative differences, all and per kind; for the
tiles also `--rows R` rows recomputed on demand in float64 (FormFactors.row)
against the tiles' stored rows (float16 quantisation alone). Errors do not
depend on the load.
"""
from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.solve import Solver
from interleaved_radiosity.solver.transport.packed import SCALE, PackedMatrix

from .floor_scene import furnished_floor
from .hierarchy_rowsums import monte_carlo

BASE = dict(tolerance=1e-5, corner_gather=False, closure_correction=False)


def rel(kind, w, x, ref):
    """area-weighted sum x / sum ref - 1, all and per kind."""
    out = {"all": round(float(w @ x / (w @ ref) - 1), 5)}
    for k in sorted(set(kind)):
        m = kind == k
        if (w[m] @ ref[m]) > 0:
            out[k] = round(float(w[m] @ x[m] / (w[m] @ ref[m]) - 1), 5)
    return out


def uncapped(rows, X):
    """The storage's product without the cap's scale."""
    if isinstance(rows, PackedMatrix):
        w, rows.w = rows.w, np.ones(rows.n)
        try:
            return rows.times(X)
        finally:
            rows.w = w
    if not hasattr(rows, "c"):                         # DenseMatrix: the cap is written into G
        return None
    c, rows.c = rows.c, np.ones_like(rows.c)          # HierarchyMatrix
    try:
        return rows.times(X)
    finally:
        rows.c = c


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=50000)
    ap.add_argument("--mc", type=int, default=4000)
    ap.add_argument("--rays", type=int, default=1024)
    ap.add_argument("--rows", type=int, default=200, help="tiles' rows recomputed in float64")
    a = ap.parse_args(argv)
    floor = furnished_floor(a.size)
    B0 = idx = None
    for storage in ("matrix", "hierarchy"):
        t = time.perf_counter()
        s = Solver(floor.arrays, SolveOptions(storage=storage, **BASE), defer=True)
        E = s.initial.sum(1)          # the lamps' exitance: its gather is the first bounce
        s.build()
        s.advance()
        el, rows = s.elements, s.rows
        A = el.area
        kind = np.asarray(floor.object_kind)[floor.face_object[el.face]]
        B = s.result().radiosity.sum(1)
        if B0 is None:
            B0 = np.where(kind == "lamps", 0.0, B)
            rng = np.random.default_rng(0)
            cand = np.flatnonzero((s.ff_open_frac >= 1) & (kind != "lamps"))
            idx = np.sort(rng.choice(cand, min(a.mc, len(cand)), replace=False))
            names, label = np.unique(kind, return_inverse=True)
            mc = monte_carlo(el, s.visibility, idx, a.rays, label, len(names), B0)[1]
            mcE = monte_carlo(el, s.visibility, idx, a.rays, label, len(names), E, seed=2)[1]
        w = A[idx]
        capped = rows.times(B0)[idx] / A[idx]
        raw = uncapped(rows, B0)
        raw = None if raw is None else raw[idx] / A[idx]
        capE = rows.times(E)[idx] / A[idx]
        rawE = uncapped(rows, E)
        out = {"first_bounce_capped_vs_mc": rel(kind[idx], w, capE, mcE),
               "first_bounce_uncapped_vs_mc": None if rawE is None else rel(kind[idx], w, rawE[idx] / A[idx], mcE)}
        out = {**out, "size": a.size, "storage": type(rows).__name__, "elements": el.n, "sampled": len(idx),
               "rays": a.rays, "gather_capped_vs_mc": rel(kind[idx], w, capped, mc),
               "gather_uncapped_vs_mc": None if raw is None else rel(kind[idx], w, raw, mc)}
        if isinstance(rows, PackedMatrix) and a.rows:
            pick = np.random.default_rng(1).choice(idx, min(a.rows, len(idx)), replace=False)
            g64 = np.array([s.ff.row(int(i)) for i in pick])
            g16 = np.array([rows._v_row(int(i)) * rows.sqrtA[i] * rows.sqrtA / SCALE for i in pick])
            out["tiles_rows_vs_float64"] = {
                "rowsum": round(float(g16.sum() / g64.sum() - 1), 7),
                "gather": round(float((g16 @ B0).sum() / (g64 @ B0).sum() - 1), 7),
                "max_entry_rel": round(float(np.max(np.abs(g16 - g64) / np.maximum(np.abs(g64), 1e-30) * (g64 > 0))), 5),
                "rows": len(pick)}
        out["seconds"] = round(time.perf_counter() - t, 1)
        out["load"] = round(os.getloadavg()[0], 1)
        print(json.dumps(out), flush=True)
        del s, rows


if __name__ == "__main__":
    main()

"""Is the full-matrix oracle dark? Its storages and the hierarchy side by side, per kind.

    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.oracle_storage --size 10000 \\
        --runs dense,tiles,hierarchy
    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.oracle_storage --size 50000 \\
        --runs tiles,hierarchy --mc 2000

The same furnished floor, each run without the closure (as benchmarks.oracle_sweep):
`dense` the full matrix as float32 (the 10k oracle), `tiles` the full matrix as
float16 tiles (packed.py; the 50k oracle; forced at any size by a cache just
big enough for them), `hierarchy` the default links. For each run: the row
sums of F after the cap (per kind, area-weighted), the rows capped, the
tiles' clipped entries, and the converged radiosity (tolerance 1e-5). Every run
is compared with the first, signed: row sums, per-element p-error, per-kind
energy, and the same split by quarters of the area, darkest first by the
first run's radiosity (`--quarters NPZ` computes that split of a saved run
without running anything). `--mc K`: a Monte Carlo row sum (cosine rays by Embree, the same
sampler as benchmarks.hierarchy_rowsums) on K fully open elements, each run's
row sums compared with it on those elements. Errors and counts do not depend
on the load.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace

import numpy as np

import interleaved_radiosity.solver.solve  # noqa: F401  (the module, not the package's function of that name)
from interleaved_radiosity.solver.iterate.error import perror
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.solve import Solver
from interleaved_radiosity.solver.transport.packed import packed_bytes

from .floor_scene import furnished_floor
from .hierarchy_rowsums import monte_carlo

_TREATED = []


def _recording(orig):
    def close_or_cap(*args, **kw):
        tr = orig(*args, **kw)
        _TREATED.append(tr)
        return tr
    return close_or_cap


SV = sys.modules["interleaved_radiosity.solver.solve"]
SV.close_or_cap = _recording(SV.close_or_cap)      # the raw row sums, before the cap

BASE = dict(tolerance=1e-5, corner_gather=False, closure_correction=False)


def options(run, n):
    if run == "dense":
        return SolveOptions(storage="matrix", **BASE)
    if run == "tiles":
        # over the tiles' bytes, under the float32 matrix's: FormFactors picks the tiles
        mb = packed_bytes(n) / 2**20 * 1.05 + 1
        assert mb * 2**20 < 4 * n * n, "too small for the tiles to be chosen over float32"
        return SolveOptions(storage="matrix", cache_memory_mb=mb, **BASE)
    if run == "hierarchy":
        return SolveOptions(storage="hierarchy", **BASE)
    raise ValueError(run)


def by_kind(kind, w, x):
    return {k: round(float((w[kind == k] * x[kind == k]).sum() / w[kind == k].sum()), 5) for k in sorted(set(kind))}


def quarters(A, B, R, kind):
    """Signed p-error (channel mean) of B against R by quarters of the area,
    darkest first by R (lamps aside): each quarter's own mean, its share of the
    whole mean, its energy; and the darkest quarter's shares per kind."""
    p = perror(B, R, A).mean(1)
    m = kind != "lamps"
    lum = R.sum(1)
    o = np.argsort(lum[m])
    cw = np.cumsum(A[m][o])
    cw /= cw[-1]
    band = np.digitize(lum, [lum[m][o][np.searchsorted(cw, q)] for q in (0.25, 0.5, 0.75)])
    tot = (A * m).sum()
    out = []
    for b in range(4):
        w = A * (m & (band == b))
        out.append({"signed": round(float(w @ p / w.sum()), 5), "share": round(float(w @ p / tot), 5),
                    "energy": round(float((w[:, None] * B).sum() / (w[:, None] * R).sum() - 1), 5)})
    d = m & (band == 0)
    return {"quarters": out,
            "darkest_kinds_share": {k: round(float((A * d * (kind == k)) @ p / tot), 5) for k in sorted(set(kind[m]))}}


def from_saved(size, path, against):
    """quarters() of a saved run (--save) against another of its runs."""
    floor = furnished_floor(size)
    s = Solver(floor.arrays, options("hierarchy", size), defer=True)     # the same elements, no links
    el = s.elements
    kind = np.asarray(floor.object_kind)[floor.face_object[el.face]]
    d = np.load(path)
    print(json.dumps({"size": size, "saved": path, "against": against,
                      **quarters(el.area, d["hierarchy_B"], d[f"{against}_B"], kind)}))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=10000)
    ap.add_argument("--runs", default="dense,tiles,hierarchy")
    ap.add_argument("--mc", type=int, default=0, help="elements for the Monte Carlo row sums (0: none)")
    ap.add_argument("--rays", type=int, default=1024)
    ap.add_argument("--save", help="npz of each run's row sums and radiosity")
    ap.add_argument("--link-tolerance", type=float, help="the hierarchy run's link_tolerance")
    ap.add_argument("--quarters", help="a saved npz: the hierarchy's quarters() against --against, nothing run")
    ap.add_argument("--against", default="tiles")
    a = ap.parse_args(argv)
    if a.quarters:
        return from_saved(a.size, a.quarters, a.against)
    floor = furnished_floor(a.size)
    first = None
    mc_idx = mc = None
    saved = {}
    for run in a.runs.split(","):
        t = time.perf_counter()
        o = options(run, a.size if first is None else first["n"])
        if run == "hierarchy" and a.link_tolerance:
            o = replace(o, link_tolerance=a.link_tolerance)
        s = Solver(floor.arrays, o)
        s.advance()
        el = s.elements
        A = el.area
        kind = np.asarray(floor.object_kind)[floor.face_object[el.face]]
        sums = s.rows.row_sums(A)
        B = s.result().radiosity
        raw = _TREATED[-1].raw
        out = {"size": a.size, "run": run, "elements": el.n, "storage_class": type(s.rows).__name__,
               "rows_capped": int(s.rows_capped), "clipped": int(getattr(s.rows, "clipped", 0)),
               "rowsum_mean": round(float(A @ sums / A.sum()), 6), "rowsum_kinds": by_kind(kind, A, sums),
               "raw_mean": round(float(A @ raw / A.sum()), 6), "raw_kinds": by_kind(kind, A, raw),
               "raw_over_1_share": round(float(A[raw > 1].sum() / A.sum()), 4),
               "raw_excess_mean": round(float(A @ np.maximum(raw - 1, 0) / A.sum()), 6)}
        if a.mc and mc_idx is None:
            rng = np.random.default_rng(0)
            cand = np.flatnonzero((s.ff_open_frac >= 1) & (sums > 1e-3))
            mc_idx = np.sort(rng.choice(cand, min(a.mc, len(cand)), replace=False))
            names, label = np.unique(kind, return_inverse=True)
            mc = monte_carlo(el, s.visibility, mc_idx, a.rays, label, len(names))[0].sum(1)
            out["mc_mean"] = round(float(A[mc_idx] @ mc / A[mc_idx].sum()), 6)
            saved["mc_idx"], saved["mc"] = mc_idx, mc
        if mc_idx is not None:
            w = A[mc_idx]
            d = sums[mc_idx] - mc
            out["rowsum_minus_mc"] = round(float(w @ d / w.sum()), 6)
            out["rowsum_minus_mc_kinds"] = by_kind(kind[mc_idx], w, d)
        if first is None:
            first = {"n": el.n, "A": A, "B": B, "sums": sums, "kind": kind, "run": run}
        else:
            assert el.n == first["n"] and np.allclose(A, first["A"]), "the runs' elements differ"
            W = A / A.sum()
            out["against"] = first["run"]
            out["rowsum_minus_first"] = round(float(W @ (sums - first["sums"])), 7)
            out["rowsum_minus_first_kinds"] = by_kind(kind, A, sums - first["sums"])
            p = perror(B, first["B"], A).mean(1)
            out["signed"] = round(float(W @ p), 5)
            out["mean"] = round(float(W @ np.abs(perror(B, first["B"], A)).mean(1)), 5)
            w = A[:, None]
            lit = A * (kind != "lamps")          # the lamps' own exitance would dilute it
            out["energy"] = round(float((lit @ B).sum() / (lit @ first["B"]).sum() - 1), 5)
            out.update(quarters(A, B, first["B"], kind))
            out["energy_kinds"] = {k: round(float((w[kind == k] * B[kind == k]).sum()
                                                  / (w[kind == k] * first["B"][kind == k]).sum() - 1), 5)
                                   for k in sorted(set(kind))}
        saved[f"{run}_sums"], saved[f"{run}_B"] = sums, B
        out["seconds"] = round(time.perf_counter() - t, 1)
        out["load"] = round(os.getloadavg()[0], 1)
        print(json.dumps(out), flush=True)
        del s
    if a.save:
        np.savez(a.save, **saved)


if __name__ == "__main__":
    main()

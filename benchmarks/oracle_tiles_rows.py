"""The float16 tiles' stored rows against the same rows recomputed in float64 (FormFactors.row).

    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.oracle_tiles_rows --size 50000 --rows 200 [--slits]

The full matrix of the furnished floor forced into tiles, without the lamp gaps'
slits unless `--slits` (they are added to the tiles only, not to rows on demand).
For R random fully open rows outside the lamps: the relative difference of
their sums, of their gather of the lamps' exitance (the first bounce), and
the largest entries' relative differences. Counts and errors do not depend on the load.
"""
from __future__ import annotations

import argparse
import json
import os

import numpy as np

from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.solve import Solver
from interleaved_radiosity.solver.transport.packed import SCALE, packed_bytes

from .floor_scene import furnished_floor


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=50000)
    ap.add_argument("--rows", type=int, default=200)
    ap.add_argument("--slits", action="store_true")
    a = ap.parse_args(argv)
    floor = furnished_floor(a.size)
    mb = packed_bytes(a.size * 11 // 10) / 2**20 + 1
    s = Solver(floor.arrays, SolveOptions(storage="matrix", tolerance=1e-5, corner_gather=False,
                                          closure_correction=False, open_slits=a.slits, cache_memory_mb=mb),
               defer=True)
    el = s.elements
    kind = np.asarray(floor.object_kind)[floor.face_object[el.face]]
    E = s.initial.sum(1)      # the lamps' exitance (taken before the build): the first bounce
    s.build()
    P = s.rows
    cand = np.flatnonzero((s.ff_open_frac >= 1) & (kind != "lamps"))
    pick = np.random.default_rng(1).choice(cand, min(a.rows, len(cand)), replace=False)
    g64 = np.array([s.ff.row(int(i)) for i in pick])
    g16 = np.array([P._v_row(int(i)) * P.sqrtA[i] * P.sqrtA / SCALE for i in pick])
    nans = int(np.isnan(g64).sum() + np.isnan(g16).sum())
    g64, g16 = np.nan_to_num(g64), np.nan_to_num(g16)
    d = np.abs(g16 - g64)
    r, c = np.unravel_index(np.argmax(d), d.shape)
    print(json.dumps({"size": a.size, "storage": type(P).__name__, "slits": a.slits, "rows": len(pick), "nan_entries": nans,
                      "rowsum": round(float(g16.sum() / g64.sum() - 1), 7),
                      "gather_direct": round(float((g16 @ E).sum() / (g64 @ E).sum() - 1), 7),
                      "per_row_gather_abs_max": round(float(np.max(np.abs(g16 @ E / np.maximum(g64 @ E, 1e-30) - 1))), 5),
                      "largest_abs_diff": {"row_kind": str(kind[pick[r]]), "col_kind": str(kind[c]),
                                           "g64": float(g64[r, c]), "g16": float(g16[r, c])},
                      "load": round(os.getloadavg()[0], 1)}), flush=True)


if __name__ == "__main__":
    main()

"""The first bounce (solver/transport/first_bounce.py) on the furnished floor: its
seconds, its near-field work and its error against a brute-force sum, per
cluster layout.

    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.first_bounce_scale --size 500000 \\
        --layouts tree,flat --samples 3000

Layouts: `tree` (emitter_tree.py as it is), `flat` (no split: the level-0
clusters alone, main's estimator before session 8, bit for bit), `fine` (no
split and no coarsening: one cluster per cell of the 64-cell grid, n x C
kernel terms). The truth at `--samples` random receivers: every emitter
element, one centroid-to-centroid ray each, first_bounce._near_factors'
kernel (what the estimators approximate per member), so its figures are the
estimator's error, not the kernel's. Seeds 0 and 1 per layout.
"""
from __future__ import annotations

import argparse
import importlib
import os
import time

import numpy as np

from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.transport import emitter_tree as ET
from interleaved_radiosity.solver.transport import first_bounce as FB

from .floor_scene import furnished_floor

S = importlib.import_module("interleaved_radiosity.solver.solve")
LAYOUTS = {"tree": {}, "flat": {"MAX_CELLS": 1}, "fine": {"MAX_CELLS": 1, "MAX_CLUSTERS": 10**9}}


def truth(el, vis, samp):
    emit = np.flatnonzero(el.emission.max(1) > 0)
    ref = np.zeros((len(samp), 3))
    step = max(1, 2_000_000 // len(emit))
    for lo in range(0, len(samp), step):
        r = samp[lo:lo + step]
        ia, j = np.repeat(np.arange(len(r)), len(emit)), np.tile(emit, len(r))
        x, nx = el.centroid[r][ia], el.normal[r][ia]
        f = FB._near_factors(el, x, nx, j)
        f[r[ia] == j] = 0
        live = f > 0
        v = np.zeros(len(f))
        v[live] = vis.visible(x[live], nx[live], el.centroid[j[live]], el.normal[j[live]])
        np.add.at(ref, lo + ia, (f * v)[:, None] * el.emission[j])
    return ref


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=200000)
    ap.add_argument("--layouts", default="tree,flat")
    ap.add_argument("--samples", type=int, default=0, help="receivers of the brute-force truth (0: none)")
    a = ap.parse_args(argv)
    got = {}
    real = S.emitter_bounce

    def keep(el, vis, **k):            # the solver's own elements and visibility, its bounce skipped
        got["el"], got["vis"] = el, vis
        return np.zeros((el.n, 3))
    S.emitter_bounce = keep
    floor = furnished_floor(a.size)
    S.Solver(floor.arrays, SolveOptions(storage="hierarchy", corner_gather=False), defer=True)
    S.emitter_bounce = real
    el, vis = got["el"], got["vis"]
    emit = np.flatnonzero(el.emission.max(1) > 0)
    print(f"elements {el.n:,}, emitter elements {len(emit):,}, load {os.getloadavg()[0]:.1f}", flush=True)
    samp = ref = None
    if a.samples:
        rec = np.flatnonzero(el.reflectance.max(1) > 0)
        samp = np.sort(np.random.default_rng(5).choice(rec, a.samples, replace=False))
        t = time.perf_counter()
        ref = truth(el, vis, samp)
        print(f"truth at {a.samples} receivers: {time.perf_counter() - t:.1f} s", flush=True)
    select = FB._select_compiled
    for name in a.layouts.split(","):
        saved = {k: getattr(ET, k) for k in LAYOUTS[name]}
        for k, v in LAYOUTS[name].items():
            setattr(ET, k, v)
        T = ET.emitter_tree(el, emit)
        work = {"pairs": 0, "members": 0}

        def counted(*args):
            out = select(*args)
            work["pairs"] += len(out[-1])
            work["members"] += int((T.hi - T.lo)[out[-1]].sum())
            return out
        FB._select_compiled = counted
        for seed in (0, 1):
            work.update(pairs=0, members=0)
            t = time.perf_counter()
            H = FB.emitter_bounce(el, vis, seed=seed)
            line = (f"{name} seed {seed}: {time.perf_counter() - t:.2f} s, nodes {T.n} (top {len(T.roots)}), "
                    f"near leaves {work['pairs']:,}, their members {work['members']:,}")
            if ref is not None:
                A = el.area[samp]
                lit = ref.max(1) > 1e-3 * ref.max()
                h = H[samp]
                rel = np.abs(h - ref)[lit].sum(1) / ref[lit].sum(1)
                line += (f"; power/truth {(h * A[:, None]).sum() / (ref * A[:, None]).sum():.4f}, "
                         f"|error| area-weighted mean {np.average(rel, weights=A[lit]):.4f}, median {np.median(rel):.4f}")
            print(line + f", load {os.getloadavg()[0]:.1f}", flush=True)
        FB._select_compiled = select
        for k, v in saved.items():
            setattr(ET, k, v)


if __name__ == "__main__":
    main()

"""The corners' many-emitter kernels on the furnished floor: every corner against
every emitter (corner_kernels.emitter_kernels / emitter_near_pairs, main before
session 8) against the emitter tree's walk (transport/emitter_sums.py).

    PYTHONPATH=. .venv/bin/python -m benchmarks.corner_emitters 200000 1000000 [--corners 20000] [--theta 0.05]

Per size: the seconds of each on the same random corners (the numbers for
all corners scale by their count), and the tree's differences: the far sum
kB (sum |difference| over sum, and the 99th percentile per corner of those
with kB above 1e-3 of the median), and whether the near counts, near pairs
and picked kernels are equal. B is E + 0.3 rho (any B: the kernels are linear).
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

from interleaved_radiosity.solver.geometry.elements import build_elements
from interleaved_radiosity.solver.geometry.emitter_split import emitter_split
from interleaved_radiosity.solver.transport import corner_kernels as ck
from interleaved_radiosity.solver.transport import corners as C
from interleaved_radiosity.solver.transport import emitter_sums as ES

from .floor_scene import furnished_floor


def run(el, p, pn, emit, pick, B, tree, theta):
    kB, ks, cnt = np.zeros((len(p), 3)), np.zeros((len(p), len(pick))), np.zeros(len(p), np.int64)
    args = (emit, pick, el.centroid, el.normal, el.area, el.diameter, B, C.KERNEL_RATIO)
    tr = ES.tree_arrays(el, emit, B, C.KERNEL_RATIO)
    t = time.perf_counter()
    if tree:
        ES.tree_kernels(p, pn, *args, theta, *tr, kB, ks, cnt)
    else:
        ck.emitter_kernels(p, pn, *args, kB, ks, cnt)
    t1 = time.perf_counter() - t
    off = np.concatenate([[0], np.cumsum(cnt)])
    ni, nj = np.empty(off[-1], np.int64), np.empty(off[-1], np.int64)
    t = time.perf_counter()
    if tree:
        c, _, r, lim, _, *walk = tr
        ES.tree_near_pairs(p, emit, el.centroid, el.diameter, C.KERNEL_RATIO, c, r, lim, *walk, off, ni, nj)
    else:
        ck.emitter_near_pairs(p, emit, el.centroid, el.diameter, C.KERNEL_RATIO, off, ni, nj)
    return (kB, ks, cnt, ni, nj), t1, time.perf_counter() - t


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("sizes", type=int, nargs="+")
    ap.add_argument("--corners", type=int, default=20000)
    ap.add_argument("--theta", type=float, default=ES.THETA)
    a = ap.parse_args(argv)
    for size in a.sizes:
        sc = furnished_floor(size).arrays.validated()
        el = build_elements(sc, np.inf, emitter_split(sc))
        p, e, _ = C.corner_points(el)
        emit = np.flatnonzero(el.emission.max(1) > 0)
        s = np.sort(np.random.default_rng(0).choice(len(p), min(a.corners, len(p)), replace=False))
        pp, pn = np.ascontiguousarray(p[s]), np.ascontiguousarray(el.normal[e[s]])
        spread = emit[np.lexsort(el.centroid[emit].T[::-1])]
        pick = np.searchsorted(emit, spread[np.linspace(0, len(emit) - 1, min(C.EMITTER_SAMPLES, len(emit))).astype(int)])
        B = np.ascontiguousarray(el.emission + 0.3 * el.reflectance, np.float64)
        for tree in (False, True):          # compiled once on a few corners, then timed
            run(el, pp[:8], pn[:8], emit, pick, B, tree, a.theta)
        old, o1, o2 = run(el, pp, pn, emit, pick, B, False, a.theta)
        new, n1, n2 = run(el, pp, pn, emit, pick, B, True, a.theta)
        k0, k1 = old[0].sum(1), new[0].sum(1)
        live = k0 > 1e-3 * np.median(k0)
        rel = np.abs(new[0] - old[0]).sum(1)[live] / k0[live]
        same = all(np.array_equal(x, y) for x, y in zip(old[1:], new[1:]))
        print(f"{size}: elements {el.n:,}, corners {len(p):,}, emitters {len(emit):,}; per {len(s):,} corners: "
              f"all emitters {o1:.2f} + {o2:.2f} s (kernels + near pairs), tree {n1:.2f} + {n2:.2f} s; "
              f"kB |diff|/sum {np.abs(new[0] - old[0]).sum() / k0.sum():.1e}, p99 {np.percentile(rel, 99):.1e}; "
              f"near counts, pairs, picks equal: {same}; load {os.getloadavg()[0]:.1f}", flush=True)


if __name__ == "__main__":
    main()

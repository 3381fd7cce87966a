"""Resident memory of a hierarchy bake of the furnished floor, stage by stage.

    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.memory_stages 50000 [--save PREFIX] [--inventory]

A thread reads the process's resident set (/proc/self/statm) every 20 ms; each
stage (the solver's own functions, wrapped here) prints its seconds, the
resident memory at its start and end, and its peak. Nested stages (the element
pairs inside the links, the far sources inside the corners) print first. The
bake is `Solver(storage="hierarchy", corner_gather=True)`, advanced to its
tolerance, then `result(corners=True)`. The last line gives ru_maxrss, the
peak over the whole process. Linux only (it reads /proc).
"""
from __future__ import annotations

import argparse
import importlib
import os
import resource
import threading
import time

import numpy as np

from interleaved_radiosity.solver.hierarchy import gather as HG
from interleaved_radiosity.solver.hierarchy import links as HL
from interleaved_radiosity.solver.hierarchy import matrix as HM
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.transport import corners as TC

from .floor_scene import furnished_floor

S = importlib.import_module("interleaved_radiosity.solver.solve")
PAGE = os.sysconf("SC_PAGE_SIZE")
_state = {"peak": 0.0}


def resident_mb():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * PAGE / 2**20


def _poll():
    while True:
        _state["peak"] = max(_state["peak"], resident_mb())
        time.sleep(0.02)


def _wrap(owner, name, label):
    f = getattr(owner, name, None)
    if f is None:            # a stage the code run does not have (an older main)
        return

    def timed(*a, **k):
        t, r0 = time.perf_counter(), resident_mb()
        outer, _state["peak"] = _state["peak"], r0
        try:
            return f(*a, **k)
        finally:
            r1 = resident_mb()
            peak = max(_state["peak"], r1)
            print(f"  {label:<22s} {time.perf_counter() - t:7.1f} s  rss {r0:6.0f} -> {r1:6.0f} MB, "
                  f"peak {peak:6.0f} MB", flush=True)
            _state["peak"] = max(outer, peak)
    setattr(owner, name, timed)


STAGES = [(S, "build_elements", "elements"), (S, "Visibility", "visibility (bvh)"),
          (S, "direct_irradiance", "direct light"), (S, "blind_backs", "blind backs"),
          (S, "emitter_bounce", "preview bounce"), (S, "FormFactors", "form factors' fields"),
          (HM, "clustered_apart", "apart probes"), (HM, "build_tree", "tree"),
          (HM, "refine", "links (refine)"), (HL, "element_pairs", "  element pairs"),
          (S.Solver, "_close_or_cap", "closure"), (S.Solver, "_start_iteration", "iteration start"),
          (S.Solver, "advance", "iterations"), (HG.GatherView, "far_sources", "  far sources"),
          (HG.GatherView, "prepare_far_sources", "  far-source table"),
          (HM, "GatherView", "gather view"), (HG.GatherView, "times", "  emitter share"),
          (S, "gather_corners", "corners")]


def inventory(root, top=25, least=1 << 20):
    """(total MB, [(MB, path)]) of the numpy buffers reachable from `root` through
    attributes, dicts, lists and tuples, each buffer counted once (at its first
    path). What numba, Embree and the heaps hold is not in it: compare with the
    resident set."""
    seen, found, stack = set(), {}, [(root, "solver")]
    while stack:
        x, path = stack.pop()
        if id(x) in seen or len(path) > 200:
            continue
        seen.add(id(x))
        if isinstance(x, np.ndarray):
            base = x
            while isinstance(base.base, np.ndarray):
                base = base.base
            if id(base) not in found and base.nbytes >= least:
                found[id(base)] = (base.nbytes / 2**20, path)
            continue
        if isinstance(x, (str, bytes, int, float, bool, type(None), type)) or callable(x) and not hasattr(x, "__dict__"):
            continue
        if isinstance(x, dict):
            items = x.items()
        elif isinstance(x, (list, tuple)):
            items = enumerate(x)
        elif hasattr(x, "__dict__") and not isinstance(x, type):
            items = vars(x).items()
        else:
            continue
        for k, v in items:
            stack.append((v, f"{path}.{k}"))
    rows = sorted(found.values(), reverse=True)
    return sum(mb for mb, _ in rows), rows[:top]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("faces", type=int)
    ap.add_argument("--save", default=None, help="write PREFIX_B.npy and PREFIX_corners.npy")
    ap.add_argument("--inventory", action="store_true",
                    help="before the corners, list the solver's numpy buffers of 1 MB or more (inventory())")
    a = ap.parse_args(argv)
    threading.Thread(target=_poll, daemon=True).start()
    t0 = time.perf_counter()
    floor = furnished_floor(a.faces)
    print(f"load {os.getloadavg()[0]:.1f}; scene built {time.perf_counter() - t0:.1f} s, "
          f"rss {resident_mb():.0f} MB", flush=True)
    for owner, name, label in STAGES:
        _wrap(owner, name, label)
    blocks = getattr(TC, "_blocks", None)     # (older code: none)

    def counted(start, e):          # the corners' blocks: how many, and their near pairs
        b = blocks(start, e)
        cum = np.concatenate([[0], np.cumsum(start[e + 1] - start[e])])
        pairs = [int(cum[hi] - cum[lo]) for lo, hi in b]
        print(f"  corner blocks: {len(b)} over {len(e):,} corners, near pairs a block: mean {np.mean(pairs):,.0f}, "
              f"max {max(pairs):,} (PAIRS_PER_BLOCK {TC.PAIRS_PER_BLOCK:,}, POINTS_PER_BLOCK {TC.POINTS_PER_BLOCK:,})",
              flush=True)
        return b
    if blocks is not None:
        TC._blocks = counted
    s = S.Solver(floor.arrays, SolveOptions(storage="hierarchy", corner_gather=True))
    s.advance()
    if a.inventory:
        total, rows = inventory(s)
        print(f"inventory before the corners: {total:.0f} MB in numpy buffers of 1 MB or more "
              f"(resident {resident_mb():.0f} MB)")
        for mb, path in rows:
            print(f"  {mb:8.1f} MB  {path}")
    r = s.result(corners=True)
    L = s.rows.links
    print(f"elements {s.elements.n:,}, nodes {s.rows.tree.n_nodes:,}, cluster links {len(L.p):,}, "
          f"element links {len(L.a):,}, links {L.nbytes / 2**20:.0f} MB")
    print(f"total {time.perf_counter() - t0:.1f} s, ru_maxrss "
          f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB, steps {s.step}, "
          f"stop {s.stop_reason}, load {os.getloadavg()[0]:.1f}")
    if a.save:
        np.save(f"{a.save}_B.npy", r.radiosity)
        np.save(f"{a.save}_corners.npy", r.corners)


if __name__ == "__main__":
    main()

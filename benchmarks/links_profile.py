"""Where the links' time goes: thread-seconds by kind of work, on every thread.

    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.links_profile 50000

The links' refinement (hierarchy/links.refine) runs its rays, draws,
classification, proofs and element pairs on the visibility pool's threads,
where a profile of the main thread sees only the waits. Here the functions
that do that work are wrapped, and each call's CPU time on its own thread
(time.thread_time) is added to its kind, less the time of wrapped calls
inside it (so the kinds do not overlap: "near field" excludes nothing, the
element pairs' "T2 and rays" excludes their near field and Embree). Also
printed: the refinement's wall and process CPU seconds, the main thread's
own CPU, the main thread's wall inside each kind of pool call, and the
links' counts (rays by what they were cast for, candidates, links). The
wrapping costs a little (about a microsecond a call, a few thousand calls).
CPU seconds depend less on the load than wall seconds, but not nothing:
the threads share caches with whatever else runs.
"""
from __future__ import annotations

import argparse
import collections
import importlib
import sys
import threading
import time

from interleaved_radiosity.solver.geometry import visibility as GV
from interleaved_radiosity.solver.hierarchy import blockers as HB
from interleaved_radiosity.solver.hierarchy import link_kernels as LK
from interleaved_radiosity.solver.hierarchy import link_rays as LR
from interleaved_radiosity.solver.hierarchy import links as HL
from interleaved_radiosity.solver.hierarchy import matrix as HM
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.transport import formfactor as FF

from .floor_scene import furnished_floor

_local = threading.local()
_lock = threading.Lock()
seconds = collections.defaultdict(float)
calls = collections.Counter()
_on = [False]


def _wrap(kind, f):
    def g(*a, **k):
        if not _on[0]:
            return f(*a, **k)
        stack = getattr(_local, "stack", None)
        if stack is None:
            stack = _local.stack = []
        t0 = time.thread_time()
        stack.append(0.0)
        try:
            return f(*a, **k)
        finally:
            spent = time.thread_time() - t0
            inner = stack.pop()
            with _lock:
                seconds[kind] += spent - inner
                calls[kind] += 1
            if stack:
                stack[-1] += spent
    return g


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("size", type=int, help="target faces of the furnished floor")
    a = ap.parse_args(argv)
    floor = furnished_floor(a.size)
    LK.link_rays = _wrap("draws (link_rays)", LK.link_rays)
    LK.classify = _wrap("classification", LK.classify)
    HB.Blockers.closed = _wrap("proof (blockers)", HB.Blockers.closed)
    GV.Visibility.segments_free = _wrap("Embree (segments_free)", GV.Visibility.segments_free)
    FF.FormFactors._pairs = _wrap("element pairs: T2 and rays' set-up", FF.FormFactors._pairs)
    FF.FormFactors._finish_live = _wrap("element pairs: mid tier, emitter rays", FF.FormFactors._finish_live)
    FF.FormFactors._near_pairs = _wrap("element pairs: facing test", FF.FormFactors._near_pairs)
    FF.FormFactors._near = _wrap("element pairs: near field (its rays too)", FF.FormFactors._near)
    LR.Sampler.__call__ = _wrap("sampler's own numpy", LR.Sampler.__call__)
    waits = collections.defaultdict(float)
    pool_map = GV.Visibility.map

    def vmap(self, fn, items):
        if not _on[0]:
            return pool_map(self, fn, items)
        caller = sys._getframe(1).f_code.co_name
        t = time.perf_counter()
        out = pool_map(self, _wrap("pool jobs' own Python", fn), items)
        waits[caller] += time.perf_counter() - t
        return out
    GV.Visibility.map = vmap
    refine = HL.refine
    got = {}

    def timed(*args, **kw):
        _on[0] = True
        t, c, m = time.perf_counter(), time.process_time(), time.thread_time()
        try:
            return refine(*args, **kw)
        finally:
            got.update(wall=time.perf_counter() - t, cpu=time.process_time() - c, main=time.thread_time() - m)
            _on[0] = False
    HM.refine = timed
    solve = importlib.import_module("interleaved_radiosity.solver.solve")
    with open("/proc/loadavg") as f:
        load0 = f.read().split()[:3]
    s = solve.Solver(floor.arrays, SolveOptions(storage="hierarchy", corner_gather=False))
    with open("/proc/loadavg") as f:
        load1 = f.read().split()[:3]
    print(f"load {' '.join(load0)} -> {' '.join(load1)}")
    print(f"links: {got['wall']:.2f} s wall, {got['cpu']:.2f} s process CPU, main thread's own CPU {got['main']:.2f} s")
    print("| kind | thread-seconds | calls |")
    print("|---|---|---|")
    for k, v in sorted(seconds.items(), key=lambda kv: -kv[1]):
        print(f"| {k} | {v:.2f} | {calls[k]:,} |")
    for k, v in sorted(waits.items(), key=lambda kv: -kv[1]):
        print(f"main thread's wall in pool calls from {k}: {v:.2f} s")
    st = s.rows.links.stats
    print({k: v for k, v in st.items()})


if __name__ == "__main__":
    main()

"""The hierarchy's product and its conjugate-gradient steps, compiled against numpy.

    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.product_speed 50000 [--repeats 5]

Builds `Solver(storage="hierarchy")` on the furnished floor (the links: most of
the run), then, in one process and alternating so that the load falls on both
alike: one product G X of an (n,3) X with the compiled kernels
(hierarchy/product_kernels.py) and with the numpy path (product_kernels.AVAILABLE
off: main's pull and push, its compiled `link_transfer`), all channels at once and
a channel at a time; the compiled product's parts; and 8 conjugate-gradient steps
from the same start on each path. Wall and thread CPU seconds (the machine is
shared: CPU is the steadier figure), medians over --repeats.
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

from interleaved_radiosity.solver.hierarchy import matrix as hm
from interleaved_radiosity.solver.hierarchy import product_kernels as pk
from interleaved_radiosity.solver.iterate import methods
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.solve import Solver

from .floor_scene import furnished_floor


def _clock(f):
    w, c = time.perf_counter(), time.thread_time()
    out = f()
    return out, time.perf_counter() - w, time.thread_time() - c


def _steps(s, k=8):
    st = methods.State(s.rows, s.elements.area, s.elements.reflectance, s.initial, active=s.takes_part)
    st.B = s.state.B.copy()
    gen = methods.make_steps("auto", st)
    _, w, c = _clock(lambda: [next(gen) for _ in range(k)])
    return w, c, st.unshot_fraction()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("faces", type=int)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args(argv)
    t = time.perf_counter()
    s = Solver(furnished_floor(a.faces).arrays, SolveOptions(storage="hierarchy", corner_gather=False))
    H, L = s.rows, s.rows.links
    print(f"built {time.perf_counter() - t:.1f} s: {s.elements.n:,} elements, {H.tree.n_nodes:,} nodes, "
          f"{len(L.p):,} cluster links, {len(L.a):,} element links; load {os.getloadavg()[0]:.1f}", flush=True)
    X = np.random.default_rng(0).random((H.n, 3))
    compiled, per_channel = pk.AVAILABLE, hm.PER_CHANNEL_NODES
    runs = {}
    for r in range(a.repeats + 1):                 # the first round warms up (kernels loaded from the cache)
        for path in ("compiled", "numpy"):
            for per in ("all channels", "per channel"):
                pk.AVAILABLE = compiled and path == "compiled"
                hm.PER_CHANNEL_NODES = 0 if per == "per channel" else 1 << 40
                y, w, c = _clock(lambda: H.times(X))
                if r:
                    runs.setdefault((path, per), []).append((w, c))
                if path == "compiled" and per == "all channels":
                    ref = y
                elif r == 0:
                    print(f"  {path}, {per}: max relative difference to the compiled product "
                          f"{np.abs(y - ref).max() / np.abs(ref).max():.1e}")
    pk.AVAILABLE, hm.PER_CHANNEL_NODES = compiled, 1 << 40
    print(f"one product (medians of {a.repeats}, wall / thread CPU s):")
    for (path, per), v in runs.items():
        v = np.array(v)
        print(f"  {path:<9s} {per:<13s} {np.median(v[:, 0]):6.3f} / {np.median(v[:, 1]):6.3f}")
    if compiled:
        t_ = H.tree
        N, c = t_.n_nodes, 3
        parts = {}
        for _ in range(a.repeats):
            W, M = np.zeros((N, 3, c)), np.zeros((N, 3, 3, c))
            parts.setdefault("pull", []).append(_clock(lambda: pk.pull(H._inner_up, t_.child, t_.centre, H._leaf,
                                                                        H._an, H._offset, X, W, M))[2])
            Hh, Gr = np.zeros((N, 3, c)), np.zeros((N, 3, 3, c))
            parts.setdefault("transfer", []).append(_clock(lambda: pk.transfer(L.p, L.q, L.coef, t_.centre, W, M,
                                                                                Hh, Gr))[2])
            out = np.empty((H.n, c))
            parts.setdefault("push", []).append(_clock(lambda: pk.push(H._inner_down, t_.child, t_.centre, H._leaf,
                                                                        H._an, H._offset, Hh, Gr, out))[2])
            parts.setdefault("element links", []).append(_clock(lambda: pk.element_links(L.a, L.b, L.g, X,
                                                                                          out))[2])
        print("the compiled product's parts (thread CPU s, medians): " +
              ", ".join(f"{k} {np.median(v):.3f}" for k, v in parts.items()))
    hm.PER_CHANNEL_NODES = per_channel
    for r in range(2):
        for path in ("compiled", "numpy"):
            pk.AVAILABLE = compiled and path == "compiled"
            w, c, u = _steps(s)
            print(f"8 steps, {path}: {w:.2f} s wall, {c:.2f} s thread CPU, unshot {u:.2e}; "
                  f"load {os.getloadavg()[0]:.1f}", flush=True)
    pk.AVAILABLE = compiled


if __name__ == "__main__":
    main()

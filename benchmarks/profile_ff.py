"""Where the form-factor matrix spends its time, and what the occlusion mesh buys.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.profile_ff [--target 5000] [--scene cornell]

1. cProfile of one whole matrix on one thread (traced against the occlusion
   mesh, as Solver does), top functions by own time.
2. Raw Embree rays/s on one thread for the same kind of segments (random
   facing element pairs, centre to centre) against the input mesh, the
   occlusion mesh, and segments that miss the scene's bounding box (what a
   ray costs when it touches no node at all).
3. The whole matrix on two threads, median of 3, input mesh against
   occlusion mesh, and whether the two matrices are the same bit for bit.
"""
from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import time

import numpy as np

from interleaved_radiosity.solver.transport import kernels
from interleaved_radiosity.solver.transport.formfactor import FormFactors
from interleaved_radiosity.solver.geometry.elements import build_elements
from interleaved_radiosity.solver.geometry.visibility import Visibility
from interleaved_radiosity.solver.geometry.occluders import simplify

from .scenes import scene_for


def rays_per_s(vis, o, d):
    best = np.inf
    for _ in range(3):
        t = time.perf_counter()
        vis.segments_free(o, d)
        best = min(best, time.perf_counter() - t)
    return len(o) / best


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--target", type=int, default=5000)
    ap.add_argument("--scene", default="cornell")
    args = ap.parse_args(argv)
    arrays, _, _ = scene_for(args.scene, args.target)
    el = build_elements(arrays.validated())
    tri = arrays.vertices[arrays.triangles]
    occ, stats = simplify(tri)
    print(f"{el.n} elements; pair kernels: {kernels.backend()}; occlusion mesh {stats}")

    vis1 = Visibility(occ, threads=1)
    FormFactors(el, vis1, cache_memory_mb=0)._compute_dense()        # load the kernels first
    ff = FormFactors(el, vis1, cache_memory_mb=0)
    pr = cProfile.Profile()
    t = time.perf_counter()
    pr.enable()
    ff._compute_dense()
    pr.disable()
    print(f"\n1. one thread: {time.perf_counter() - t:.3f} s")
    out = io.StringIO()
    pstats.Stats(pr, stream=out).sort_stats("tottime").print_stats(12)
    print("\n".join(line for line in out.getvalue().splitlines() if line.strip())[:4000])

    rng = np.random.default_rng(0)
    a, b = rng.integers(0, el.n, 3_000_000), rng.integers(0, el.n, 3_000_000)
    r = el.centroid[b] - el.centroid[a]
    keep = (np.einsum("ij,ij->i", r, el.normal[a]) > 0) & (np.einsum("ij,ij->i", r, el.normal[b]) < 0)
    a, b = a[keep], b[keep]
    print(f"\n2. raw Embree, one thread, {len(a):,} facing centre-to-centre segments:")
    for name, mesh in (("input mesh", tri), ("occlusion mesh", occ)):
        v = Visibility(mesh, threads=1)
        p = (v.local(el.centroid) + v.eps_local * el.normal).astype(np.float32)   # Embree's frame
        o, d = np.ascontiguousarray(p[a]), np.ascontiguousarray(p[b] - p[a])
        print(f"   {name} ({len(mesh):,} triangles): {rays_per_s(v, o, d) / 1e6:.1f} M rays/s")
    far = np.array([[[1e3, 1e3, 1e3], [1e3 + 1, 1e3, 1e3], [1e3, 1e3 + 1, 1e3]]])
    v = Visibility(far, threads=1)
    o = np.ascontiguousarray(v.local(rng.random((2_000_000, 3))), np.float32)
    d = np.ascontiguousarray(rng.random((2_000_000, 3)) / v.unit, np.float32)
    print(f"   segments missing the scene's box (one far triangle): {rays_per_s(v, o, d) / 1e6:.1f} M rays/s")

    print("\n3. whole matrix, two threads, median of 3:")
    G = {}
    for name, mesh in (("input mesh", tri), ("occlusion mesh", occ)):
        v = Visibility(mesh, threads=2)
        ts = []
        for _ in range(3):
            f = FormFactors(el, v, cache_memory_mb=0)
            t = time.perf_counter()
            G[name] = f._compute_dense()
            ts.append(time.perf_counter() - t)
        print(f"   {name}: {np.median(ts):.3f} s ({', '.join(f'{x:.3f}' for x in ts)})")
    diff = int(np.count_nonzero(G["input mesh"] != G["occlusion mesh"]))
    print(f"   entries that differ: {diff} of {G['input mesh'].size:,}")


if __name__ == "__main__":
    main()

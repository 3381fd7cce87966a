"""Cost growth: form-factor throughput against raw Embree, rows, memory.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.run_speed --out benchmarks/out

Each size runs in its own process (peak RSS is per size). Per size: scene
and BVH build; raw embreex occlusion throughput on pre-built float32
segments between element centres (1 and 2 threads, the ceiling for us);
the whole matrix in blocks (sizes up to --dense-max) with its rays/s as a
fraction of the raw 2-thread rate; one row on demand (what a shot or a
gather costs without a cache); one shot and one gather with the matrix in
memory. Writes speed.json and speed.md; a log-log fit of time against n.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

import numpy as np

from .common import machine, save

SIZES = (1000, 5000, 20000, 50000)


def raw_embree(vis, el, k, threads, rng):
    """Rays/s on pre-built segments of the kind the matrix traces.

    Rows of random elements against all columns, in order, facing pairs
    only, centre to centre: the same ray distribution and coherence as
    formfactor.py's blocks, so the ratio measures our overhead, not a
    different workload.
    """
    p = (vis.local(el.centroid) + vis.eps_local * el.normal).astype(np.float32)   # Embree's frame
    rows = rng.permutation(el.n)
    o_l, d_l, total = [], [], 0
    for i in rows:
        r = el.centroid - el.centroid[i]
        ok = (r @ el.normal[i] > 0) & (np.einsum("ij,ij->i", r, el.normal) < 0)
        j = np.flatnonzero(ok)
        o_l.append(np.broadcast_to(p[i], (len(j), 3)))
        d_l.append(p[j] - p[i])
        total += len(j)
        if total >= k:
            break
    o = np.ascontiguousarray(np.concatenate(o_l)[:k])
    d = np.ascontiguousarray(np.concatenate(d_l)[:k])
    bounds = np.linspace(0, len(o), threads + 1).astype(int)
    chunks = [(np.ascontiguousarray(o[a:b]), np.ascontiguousarray(d[a:b])) for a, b in zip(bounds[:-1], bounds[1:])]
    best = np.inf
    for _ in range(3):
        t = time.perf_counter()
        if threads == 1:
            vis.segments_free(*chunks[0])
        else:
            list(vis.pool().map(lambda c: vis.segments_free(*c), chunks))
        best = min(best, time.perf_counter() - t)
    return len(o) / best


def child(target, dense_max, repeats):
    from interleaved_radiosity.solver.transport import kernels
    from interleaved_radiosity.solver.transport.formfactor import FormFactors
    from interleaved_radiosity.solver.geometry.elements import build_elements
    from interleaved_radiosity.solver.geometry.occluders import simplify
    from interleaved_radiosity.solver.iterate.methods import State
    from interleaved_radiosity.solver.geometry.visibility import Visibility

    from .scenes import scene_for
    rng = np.random.default_rng(0)
    arrays, n, cell = scene_for("cornell", target)
    t = time.perf_counter()
    el = build_elements(arrays.validated())
    t_el = time.perf_counter() - t
    tri = arrays.vertices[arrays.triangles]
    t = time.perf_counter()
    occ, occ_stats = simplify(tri)       # what Solver traces (solver/vismesh.py)
    t_simplify = time.perf_counter() - t
    vis = Visibility(occ, threads=2)
    t_bvh = time.perf_counter() - t
    out = {"target": target, "elements": el.n, "cell_size": cell, "elements_s": t_el, "bvh_s": t_bvh,
           "simplify_s": t_simplify, "occluders": occ_stats, "jit": kernels.backend()}
    # raw Embree on the input mesh too: the ratio against it includes what
    # the occlusion mesh saves, the ratio against the traced mesh does not
    vis_input = Visibility(tri, threads=2)
    out["raw_embree_input_mesh_rays_per_s_2threads"] = float(np.median(
        [raw_embree(vis_input, el, 2_000_000, 2, rng) for _ in range(repeats)]))
    del vis_input
    raw2 = [raw_embree(vis, el, 2_000_000, 2, rng) for _ in range(repeats)]
    out["raw_embree_rays_per_s_1thread"] = raw_embree(vis, el, 1_000_000, 1, rng)
    out["raw_embree_rays_per_s_2threads"] = float(np.median(raw2))
    ff = FormFactors(el, vis, cache_memory_mb=0, prefetch="never")
    rows = rng.choice(el.n, size=min(40, el.n), replace=False)
    r0 = vis.rays_cast
    t = time.perf_counter()
    for i in rows:
        ff.row(int(i))
    dt = time.perf_counter() - t
    out["row_on_demand_s"] = dt / len(rows)
    out["row_on_demand_rays_per_s"] = (vis.rays_cast - r0) / dt
    if el.n <= dense_max:
        times, rays = [], 0
        for _ in range(repeats if el.n <= 6000 else 1):   # one run of the 20k matrix is a minute
            ff = FormFactors(el, vis, cache_memory_mb=0)
            r0 = vis.rays_cast
            t = time.perf_counter()
            G = ff._compute_dense()
            times.append(time.perf_counter() - t)
            rays = vis.rays_cast - r0
        dt = float(np.median(times))
        raw_same_run = raw_embree(vis, el, 2_000_000, 2, rng)
        out.update({"dense_s": dt, "dense_s_all": times, "dense_rays": rays, "dense_rays_per_s": rays / dt,
                    "raw_embree_rays_per_s_2threads_after": raw_same_run,
                    "dense_fraction_of_raw": rays / dt / np.median(raw2 + [raw_same_run]),
                    "dense_fraction_of_raw_input_mesh": rays / dt / out["raw_embree_input_mesh_rays_per_s_2threads"],
                    "pairs": ff.pairs, "dense_bytes": G.nbytes})
        ff._dense = G
        st = State(ff, el.area, el.reflectance, np.where(el.emission > 0, el.emission, 0.0) + 0.0)
        st.U[:] = 1.0
        t = time.perf_counter()
        for i in rows:
            st.shoot(int(i))
        out["shot_dense_s"] = (time.perf_counter() - t) / len(rows)
        t = time.perf_counter()
        for i in rows:
            st.gather(int(i))
        out["gather_dense_s"] = (time.perf_counter() - t) / len(rows)
        del G, ff, st
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(out))


def fit(ns, ts):
    k, c = np.polyfit(np.log(ns), np.log(ts), 1)
    return float(k), float(np.exp(c))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="benchmarks/out")
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)))
    ap.add_argument("--dense-max", type=int, default=21000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--child", type=int)
    args = ap.parse_args(argv)
    if args.child:
        return child(args.child, args.dense_max, args.repeats)
    res = {"machine": machine(), "sizes": []}
    for s in map(int, args.sizes.split(",")):
        cmd = [sys.executable, "-m", "benchmarks.run_speed", "--child", str(s),
               "--dense-max", str(args.dense_max), "--repeats", str(args.repeats)]
        p = subprocess.run(cmd, capture_output=True, text=True)
        if p.returncode:
            res["sizes"].append({"target": s, "error": p.stderr[-2000:]})
            print(p.stderr[-2000:], file=sys.stderr)
            continue
        r = json.loads(p.stdout.strip().splitlines()[-1])
        res["sizes"].append(r)
        print(json.dumps(r), flush=True)
        save(os.path.join(args.out, "speed.json"), res)
    ok = [r for r in res["sizes"] if "error" not in r]
    md = ["| elements | occluder triangles (input) | simplify + BVH s | raw Embree Mrays/s, traced mesh (1 thr / 2 thr) | "
          "raw, input mesh (2 thr) | matrix s (median) | matrix Mrays/s | fraction of raw (traced / input mesh) | "
          "near / mid / far pairs | row on demand ms | shot / gather with matrix ms | peak RSS MB |",
          "|---" * 12 + "|"]
    for r in ok:
        dense = "dense_s" in r
        pairs = r.get("pairs", {})
        occ = r["occluders"]
        md.append(
            f"| {r['elements']} | {occ['triangles_out']} ({occ['triangles_in']}) | {r['bvh_s']:.3f} | "
            f"{r['raw_embree_rays_per_s_1thread'] / 1e6:.1f} / {r['raw_embree_rays_per_s_2threads'] / 1e6:.1f} | "
            f"{r['raw_embree_input_mesh_rays_per_s_2threads'] / 1e6:.1f} | "
            + (f"{r['dense_s']:.2f} | {r['dense_rays_per_s'] / 1e6:.1f} | {r['dense_fraction_of_raw']:.2f} / "
               f"{r['dense_fraction_of_raw_input_mesh']:.2f} | "
               f"{pairs.get('near', 0)} / {pairs.get('mid', 0)} / {pairs.get('far', 0)} | " if dense else "- | - | - | - | ")
            + f"{1e3 * r['row_on_demand_s']:.1f} | "
            + (f"{1e3 * r['shot_dense_s']:.2f} / {1e3 * r['gather_dense_s']:.2f} | " if dense else "- | ")
            + f"{r['peak_rss_mb']:.0f} |")
    dn = [r for r in ok if "dense_s" in r]
    if len(dn) >= 2:
        k, _ = fit([r["elements"] for r in dn], [r["dense_s"] for r in dn])
        res["fit_dense_exponent"] = k
        md.append(f"\nWhole matrix: time ~ n^{k:.2f}.")
    if len(ok) >= 2:
        k, _ = fit([r["elements"] for r in ok], [r["row_on_demand_s"] for r in ok])
        res["fit_row_exponent"] = k
        md.append(f"Row on demand: time ~ n^{k:.2f}.")
    save(os.path.join(args.out, "speed.json"), res)
    with open(os.path.join(args.out, "speed.md"), "w") as f:
        f.write("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()

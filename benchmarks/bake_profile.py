"""The default bake's solver seconds on a user scene, wall and CPU, stage by stage.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.bake_profile --scene user_cornell --repeats 3
    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.bake_profile --scene user_cornell --check-rays
    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.bake_profile --scene user_cornell --ray-costs
    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.bake_profile --scene user_cornell --parts
    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.bake_profile --parts --set storage=hierarchy --set link_tolerance=5e-2

The scene is built as run_truth builds it (benchmarks/user_scenes.py) and
exported as the Bake operator exports it, with the default settings; then the
solver alone (no Blender calls) runs `--repeats` times after the kernels'
warm-up: wall and process CPU seconds (both ray threads) of the build
(elements, BVH, direct light, form factors), the iterations and the corners'
final gather, the rays answered and how many of them were decided without
Embree (geometry/clear.py). --check-rays also traces every ray through Embree
and counts the answers that differ (none should). --ray-costs records the
rays of one bake and times, on one thread (thread CPU, best of 3, the first
2 M rays), clear.py's decisions against Embree tracing them all, and Embree
on the rays clear.py leaves to it. --parts: thread CPU seconds and calls of
the solver's parts (PARTS, wrapped; inclusive: a part's time holds the parts
it calls on its own thread), summed over the last repeat. --set NAME=VALUE
(repeatable) changes one SolveOptions field of the default (numbers, true/false
or a word), --settings NAME=VALUE one BakeSettings field (the options then come
from those settings). Put another package first on PYTHONPATH to time it (an
archive of main's tree, say).
"""
from __future__ import annotations

import argparse
import importlib
import os
import time

import bpy  # noqa: F401  (user_scenes builds with it)

from . import user_scenes


def _value(text):
    """A --set value: true/false, a number, else the word itself."""
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text


def _pairs(items):
    out = {}
    for it in items or ():
        k, _, v = it.partition("=")
        out[k.strip()] = _value(v.strip())
    return out


def _export(key, settings=None, options=None):
    import dataclasses
    user_scenes.BUILDERS[key]()
    from interleaved_radiosity.operators.bake.settings import BakeSettings
    from interleaved_radiosity.operators.bridge import export as export_mod
    s = BakeSettings(**(settings or {}))
    ex = export_mod.export_scene(bpy.context.evaluated_depsgraph_get(), receivers=s.receivers,
                                 two_sided=s.two_sided)
    return ex.arrays, dataclasses.replace(s.solve_options(), **(options or {})).validate()


# module:attribute (Class.method) of the parts --parts times; missing ones are skipped
PARTS = (
    "geometry.visibility:Visibility._run", "geometry.visibility:Visibility.segments_free", "geometry.clear:decide", "transport.kernels:classify_pairs",
    "transport.kernels:apply_visibility", "transport.kernels:mirror_tiles", "transport.kernels:rows_times3",
    "transport.formfactor:FormFactors._pairs_jit", "transport.formfactor:FormFactors._near",
    "transport.formfactor:FormFactors._sigma_rays_valid", "transport.formfactor:FormFactors._near_pairs",
    "transport.nearfield:_quadrature", "transport.corner_kernels:corner_factors",
    "transport.corner_kernels:corner_rays", "transport.corner_kernels:far_probes",
    "transport.corners:_gather_points", "transport.corners:_compiled", "transport.corners:_pair_lists",
    "transport.extra_pairs:wide_sources", "transport.extra_pairs:gap_corners", "transport.far_donor:far_donors",
    "transport.near_slope:slopes", "transport.dense:DenseMatrix.entries", "geometry.blind:blind_backs",
    "geometry.occluders:simplify", "geometry.emitter_split:emitter_split", "geometry.elements:build_elements",
    "transport.gap:open_slits_dense", "transport.closure:close_or_cap",
    # the stages and the hierarchy's parts (what a Draft bake spends)
    "solve:Solver._build_elements", "solve:Solver._build_visibility", "solve:Solver._direct_light",
    "solve:Solver._drop_blind_backs", "solve:Solver._preview", "solve:Solver._whole_matrix",
    "solve:Solver._close_or_cap", "solve:Solver.advance", "solve:Solver.result",
    "geometry.coarse_split:coarse_split", "geometry.enclosed:enclosed", "transport.first_bounce:emitter_bounce",
    "transport.formfactor:FormFactors.__init__", "hierarchy.matrix:build", "hierarchy.links:refine",
    "hierarchy.matrix:HierarchyMatrix.gather_view", "hierarchy.gather:GatherView.__init__",
    "hierarchy.gather:GatherView.prepare_far_sources", "hierarchy.gather:GatherView.neighbours",
    "hierarchy.gather:GatherView.entries", "hierarchy.matrix:HierarchyMatrix.times",
    "transport.corners:gather_corners", "transport.corners:corner_points", "transport.far_donor:buried_values",
    "transport.near_slope:seen_offsets", "transport.near_slope:correction", "transport.direct:irradiance_at",
    "transport.extra_pairs:with_wide_pairs", "transport.gap:find_cavities",
    "hierarchy.gather:GatherView.far_sources", "hierarchy.link_kernels:far_sources",
    "geometry.visibility:Visibility.segments_run", "transport.corner_kernels:probe_rays",
    "transport.corner_kernels:corner_shares", "transport.corner_select:near_corners",
    "transport.corner_select:smoothed", "transport.corner_select:uneven", "solve:Solver.incident",
    "solve:Solver.error_bound", "transport.emitter_sums:cached_tree", "transport.emitter_sums:tree_kernels",
    # the lamp gaps' set-up (session 11)
    "hierarchy.matrix:HierarchyMatrix.open_slits", "transport.gap:set_cover_pairs", "transport.gap:cover_G",
    "hierarchy.apart:clustered_apart",
)


def _wrap_parts():
    """Wrap PARTS (every module holding the same function too): {name: [thread CPU, calls]}."""
    import sys
    acc = {}

    def wrap(name, fn):
        acc[name] = [0.0, 0]

        def w(*a, **k):
            c = time.thread_time()
            try:
                return fn(*a, **k)
            finally:
                acc[name][0] += time.thread_time() - c
                acc[name][1] += 1
        return w
    for spec in PARTS:
        mod, attr = spec.split(":")
        try:
            m = importlib.import_module("interleaved_radiosity.solver." + mod)
        except ImportError:
            continue
        if "." in attr:
            cls, meth = attr.split(".")
            C = getattr(m, cls, None)
            if C is not None and hasattr(C, meth):
                setattr(C, meth, wrap(attr, getattr(C, meth)))
        elif hasattr(m, attr):
            fn = getattr(m, attr)
            w = wrap(mod.split(".")[-1] + "." + attr, fn)
            for mm in list(sys.modules.values()):
                if getattr(mm, "__name__", "").startswith("interleaved_radiosity.") and getattr(mm, attr, None) is fn:
                    setattr(mm, attr, w)
    return acc


def _check_rays():
    """Wrap Visibility._run: every ray also through Embree; [rays, differing]."""
    import numpy as np
    from interleaved_radiosity.solver.geometry import visibility as V
    count = [0, 0]
    run = V.Visibility._run

    def checked(self, o, d, t):
        hit = run(self, o, d, t)
        ref = np.asarray(self._scene.run(o, d, query="OCCLUDED", dists=t))
        count[0] += len(o)
        count[1] += int(((hit != 0) != (ref != 0)).sum())
        return hit
    V.Visibility._run = checked
    return count


def _ray_costs(solve_mod, arrays, opts, n=2_000_000):
    import numpy as np
    from interleaved_radiosity.solver.geometry import clear, visibility as V
    rec = []
    run = V.Visibility._run

    def keep(self, o, d, t):
        rec.append((o.copy(), d.copy(), np.array(t, np.float32)))
        return run(self, o, d, t)
    V.Visibility._run = keep
    s = solve_mod.Solver(arrays, opts)
    s.advance()
    s.result(corners=True)
    V.Visibility._run = run
    vis = s.visibility
    o, d, t = (np.ascontiguousarray(np.concatenate([r[k] for r in rec])[:n]) for k in range(3))
    best = {"decide": np.inf, "embree_all": np.inf, "embree_unsure": np.inf}
    for _ in range(3):
        c = time.thread_time()
        code = clear.decide(vis._groups, o, d, t)
        best["decide"] = min(best["decide"], time.thread_time() - c)
        c = time.thread_time()
        hit = np.asarray(vis._scene.run(o, d, query="OCCLUDED", dists=t))
        best["embree_all"] = min(best["embree_all"], time.thread_time() - c)
        u = np.flatnonzero(code == clear.UNSURE)
        c = time.thread_time()
        vis._scene.run(np.ascontiguousarray(o[u]), np.ascontiguousarray(d[u]), query="OCCLUDED", dists=t[u])
        best["embree_unsure"] = min(best["embree_unsure"], time.thread_time() - c)
    blocked = hit == 0
    k = len(o)
    print(f"{k:,} rays of the bake ({len(rec)} calls; {blocked.mean():.1%} blocked, {len(u) / k:.2%} left to "
          f"Embree): clear.decide {best['decide'] / k * 1e9:.1f} ns a ray; Embree {best['embree_all'] / k * 1e9:.1f} "
          f"ns a ray tracing them all; Embree on the unsure ones "
          f"{best['embree_unsure'] / max(1, len(u)) * 1e9:.1f} ns each")


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="user_cornell", choices=sorted(user_scenes.BUILDERS))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--check-rays", action="store_true")
    ap.add_argument("--ray-costs", action="store_true")
    ap.add_argument("--parts", action="store_true")
    ap.add_argument("--set", action="append", metavar="NAME=VALUE", help="a SolveOptions field (repeatable)")
    ap.add_argument("--settings", action="append", metavar="NAME=VALUE", help="a BakeSettings field (repeatable)")
    args = ap.parse_args(argv)
    import interleaved_radiosity
    from interleaved_radiosity.solver.warm_up import warm_up
    solve_mod = importlib.import_module("interleaved_radiosity.solver.solve")
    arrays, opts = _export(args.scene, _pairs(args.settings), _pairs(args.set))
    warm_up()
    print(f"{args.scene}, package {os.path.dirname(interleaved_radiosity.__file__)}; "
          f"settings {_pairs(args.settings)}, options {_pairs(args.set)}")
    if args.ray_costs:
        return _ray_costs(solve_mod, arrays, opts)
    check = _check_rays() if args.check_rays else None
    parts = _wrap_parts() if args.parts else None
    for r in range(args.repeats):
        if parts:
            for x in parts.values():
                x[:] = [0.0, 0]
        load = os.getloadavg()[0]
        t0, c0 = time.perf_counter(), time.process_time()
        s = solve_mod.Solver(arrays, opts)
        t1, c1 = time.perf_counter(), time.process_time()
        s.advance()
        t2, c2 = time.perf_counter(), time.process_time()
        res = s.result(corners=True)
        t3, c3 = time.perf_counter(), time.process_time()
        v = s.visibility
        untraced = getattr(v, "rays_untraced", 0)
        tm = " ".join(f"{k} {x:.3f}" for k, x in res.timings.items() if x is not None)
        print(f"run {r}: load {load:.1f} | wall {t3 - t0:.3f} s (build {t1 - t0:.3f}, iterations {t2 - t1:.3f}, "
              f"corners {t3 - t2:.3f}) | CPU {c3 - c0:.3f} s (build {c1 - c0:.3f}, iterations {c2 - c1:.3f}, "
              f"corners {c3 - c2:.3f}) | {s.elements.n} elements, rays {v.rays_cast:,}, untraced {untraced:,} "
              f"({untraced / max(v.rays_cast, 1):.2%}) | {tm}", flush=True)
    if parts:
        for name, (c, n) in sorted(parts.items(), key=lambda kv: -kv[1][0]):
            if n:
                print(f"  {name:40s} {c:7.3f} thread-CPU s  {n:5d} calls")
    if check is not None:
        print(f"every ray also traced: {check[0]:,} rays, {check[1]} answers differ")


if __name__ == "__main__":
    main()

"""The links' error against their rays: a sweep of the refinement's settings against an exact oracle.

    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.oracle_sweep --scene cornell:0.03 \\
        "link_tolerance=1e-3,link_shadow_factor=1" "link_tolerance=1e-3,link_shadow_factor=0.1"
    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.oracle_sweep --scene floor:10000 \\
        "link_tolerance=5e-4,link_shadow_factor=1"

Each argument is one run of the hierarchy (SolveOptions, comma-separated, over
storage=hierarchy, no corner gather), and prints one JSON line: the
area-weighted mean |p-error| (and p95, and the signed mean) against the oracle,
the links' rays, cluster and element links. The oracle is computed once per
scene and cached in `--cache`:

- `cornell:CELL`: the dense exact solve of the same elements (the bake's own
  discrete system, reference_kind "exact"), both to 1e-6 unshot;
- `floor:SIZE`: the full matrix's converged result (tolerance 1e-5) on the
  furnished floor, both without the closure (closure_correction False: the
  hierarchy's enclosed-row scaling has no counterpart in the matrix path, so
  with it on the comparison measures that difference, not the links); rows
  over 1 are capped on both.

The errors, links and rays do not depend on the machine's load; the links'
seconds do.
"""
from __future__ import annotations

import argparse
import json
import os

import numpy as np

from interleaved_radiosity.solver.hierarchy import links as HL
from interleaved_radiosity.solver.hierarchy import matrix as HM
from interleaved_radiosity.solver.iterate.error import perror, perror_stats
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.scenes import cornell_box, to_arrays
from interleaved_radiosity.solver.solve import Solver, solve

from .floor_scene import furnished_floor
from .run_hierarchy import parse_opts


def _oracle(kind, arg, cache):
    """(scene arrays, reference (n,3), the options every run shares)."""
    path = os.path.join(cache, f"oracle_{kind}_{arg}.npz")
    if kind == "cornell":
        arrays = to_arrays(cornell_box(cell_size=float(arg)))
        base = dict(tolerance=1e-6, corner_gather=False)
        if not os.path.exists(path):
            r = solve(arrays, SolveOptions(storage="hierarchy", reference=True, reference_kind="exact", **base))
            np.savez(path, reference=r.reference)
    else:
        floor = furnished_floor(int(arg))
        arrays = floor.arrays
        base = dict(tolerance=1e-5, corner_gather=False, closure_correction=False)
        if not os.path.exists(path):
            s = Solver(arrays, SolveOptions(storage="matrix", **base))
            s.advance()
            np.savez(path, reference=s.result().radiosity)
    return arrays, np.load(path)["reference"], base, (floor if kind == "floor" else None)


def kind_energy(floor, el, b, ref):
    """{kind: sum A b / sum A ref - 1} per kind of the floor's objects (channel
    sums): where the links' energy goes missing or comes extra."""
    kind = np.asarray(floor.object_kind)[floor.face_object[el.face]]
    w = el.area[:, None]
    return {k: round(float((w[kind == k] * b[kind == k]).sum() / (w[kind == k] * ref[kind == k]).sum() - 1), 5)
            for k in sorted(set(kind))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default="cornell:0.03", help="cornell:CELL or floor:SIZE")
    ap.add_argument("--cache", default="benchmarks/out", help="where the oracle is kept")
    ap.add_argument("--rule", default=HL.KEPT_RULE, choices=("fresh", "thresholds", "none"),
                    help="hierarchy.links.KEPT_RULE (none: the kept links as before it)")
    ap.add_argument("--seed", type=int, default=0, help="the links' ray seed (run-to-run noise)")
    ap.add_argument("runs", nargs="+", help="SolveOptions of each run, e.g. link_tolerance=1e-3,link_shadow_factor=0.1")
    a = ap.parse_args(argv)
    os.makedirs(a.cache, exist_ok=True)
    kind, arg = a.scene.split(":")
    HL.KEPT_RULE = a.rule
    if a.seed:
        # the links' rays from another counter (links.refine's seed; the bake's is 0)
        orig = HM.refine
        HM.refine = lambda *args, **kw: orig(*args, seed=a.seed, **kw)
    arrays, ref, base, floor = _oracle(kind, arg, a.cache)
    for spec in a.runs:
        opts = dict(base, **parse_opts(spec))
        s = Solver(arrays, SolveOptions(storage="hierarchy", **opts))
        s.advance()
        r = s.result()
        A = r.elements.area
        st = perror_stats(r.radiosity, ref, A)["all"]
        L = r.stats["links"]
        print(json.dumps({"scene": a.scene, "run": spec, "elements": r.stats["elements"],
                          "mean": round(st["mean"], 5), "p95": round(st["p95"], 5),
                          "signed": round(float((A / A.sum()) @ perror(r.radiosity, ref, A).mean(1)), 5),
                          "rays": L["rays"], "cluster_links": L["cluster_links"], "element_links": L["element_links"],
                          "rays_links_fresh": L.get("rays_links_fresh", 0), "rule": a.rule, "seed": a.seed,
                          "rays_shafts_confirm": L["rays_shafts_confirm"],
                          **({"kinds": kind_energy(floor, r.elements, r.radiosity, ref)} if floor else {}),
                          "links_s": round(r.timings["links"], 2), "load": round(os.getloadavg()[0], 1)}), flush=True)


if __name__ == "__main__":
    main()

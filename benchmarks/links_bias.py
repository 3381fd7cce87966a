"""Do the links' ray rules bias what the kept links carry? An instrumented refinement.

    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.links_bias --target 10000

The furnished floor's links are refined as a bake refines them (SolveOptions
over storage=hierarchy, `--opt`), and every accepted cluster link is recorded
as decided: its oracle bound m, its rays' free fraction and count, and what
became of it (dropped: every ray blocked; kept at 1: every ray free; kept
partly visible; refined: the partial rule). Each link that was not refined
then gets `--check` fresh rays (independent draws of the same sampler), whose
free fraction stands for its true visibility V. Per outcome and band of m
(in units of the tolerance), printed as JSON lines:

- links: how many;
- energy: their share of the cluster links' transfer, sum w V over sum w V
  of every kept link, with w the link's unoccluded transfer at its centres
  (A_p A_q cos cos / (pi r^2) times rho_q bmax_p + rho_p bmax_q, the
  oracle's exitance bounds: a scale, not the bake's energy);
- bias: sum w (kept V - V) over the same denominator (negative: the kept
  links carry less than their true visibility lets through).

Refined links are left out: their children estimate V again. Counts and
fractions do not depend on the load.
"""
from __future__ import annotations

import argparse
import json

import numpy as np

from interleaved_radiosity.solver.hierarchy import links as HL
from interleaved_radiosity.solver.hierarchy import matrix as HM
from interleaved_radiosity.solver.hierarchy.link_rays import Sampler
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.solve import Solver

from .floor_scene import furnished_floor
from .run_hierarchy import parse_opts

BANDS = (0.0, 0.2, 0.4, 1.0, 2.0, 4.0, np.inf)      # m / tol


def _weights(tree, p, q):
    d = tree.centre[q] - tree.centre[p]
    r2 = np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)
    dh = d / np.sqrt(r2)[:, None]
    cp = np.clip(np.einsum("ij,ij->i", tree.normal[p], dh), 0, 1)
    cq = np.clip(-np.einsum("ij,ij->i", tree.normal[q], dh), 0, 1)
    g = tree.area[p] * tree.area[q] * cp * cq / (np.pi * r2)
    return g * (tree.rho[q] * tree.bmax[p] + tree.rho[p] * tree.bmax[q])


def run(target, opt, check, rule="fresh", seed=12345):
    """(rows, stats): per outcome and band, and the links' stats of the run;
    `rule`: links.KEPT_RULE for the run."""
    rec = []
    out = {}
    orig = HM.refine

    shafts = []

    def keep(what, *a):
        (rec if what == "link" else shafts).append(a)

    def refine(tree, ff, **kw):
        kw["record"] = keep
        links = orig(tree, ff, **kw)
        fresh = Sampler(tree, ff, ff.vis, seed)

        def truth(ip, iq, todo):
            v = np.full(len(ip), np.nan)
            for lo in range(0, len(todo), 1 << 15):
                t = todo[lo:lo + (1 << 15)]
                v[t] = fresh(ip[t], iq[t], check)[0]
            return v
        ip, iq, mv, free, k, partial = (np.concatenate(x) for x in zip(*rec))
        out.update(mv=mv / kw["tol"], free=free, k=k, partial=partial, w=_weights(tree, ip, iq),
                   v=truth(ip, iq, np.flatnonzero(~partial)), stats=links.stats)
        if shafts:
            sp, sq, smv, sfree, sk, opened = (np.concatenate(x) for x in zip(*shafts))
            out["shafts"] = dict(mv=smv / kw["tol"], k=sk, opened=opened, w=_weights(tree, sp, sq),
                                 v=truth(sp, sq, np.flatnonzero(~opened)))
        return links
    HM.refine, was = refine, HL.KEPT_RULE
    HL.KEPT_RULE = rule
    try:
        floor = furnished_floor(target)
        s = Solver(floor.arrays, SolveOptions(storage="hierarchy", corner_gather=False, **parse_opts(opt)))
    finally:
        HM.refine, HL.KEPT_RULE = orig, was
    del s
    mv, free, partial, w, v = out["mv"], out["free"], out["partial"], out["w"], out["v"]
    kept = ~partial
    total = float((w[kept] * v[kept]).sum())
    outcome = np.where(partial, "refined", np.where(free == 0, "dropped", np.where(free == 1, "kept_at_1",
                                                                                   "kept_partly")))
    rows = []
    for lo, hi in zip(BANDS[:-1], BANDS[1:]):
        b = (mv >= lo) & (mv < hi)
        for name in ("dropped", "kept_at_1", "kept_partly", "refined"):
            s_ = b & (outcome == name)
            row = {"band": f"{lo}-{hi} tol", "outcome": name, "links": int(s_.sum())}
            if name != "refined":
                row["mean_rays"] = float(out["k"][s_].mean()) if s_.any() else 0.0
                row["energy"] = round(float((w[s_] * v[s_]).sum()) / total, 5)
                row["bias"] = round(float((w[s_] * (free[s_] - v[s_])).sum()) / total, 5)
            rows.append(row)
    allb = {"band": "all", "links": int(len(mv)), "refined": int(partial.sum()),
            "bias": round(float((w[kept] * (free[kept] - v[kept])).sum()) / total, 5)}
    rows.append(allb)
    if "shafts" in out:
        # shaft tests dropped on their rays: what they would have let through
        sh = out["shafts"]
        for name, sel in (("shaft_dropped_4_rays", ~sh["opened"] & (sh["k"] <= 4)),
                          ("shaft_dropped_confirmed", ~sh["opened"] & (sh["k"] > 4)),
                          ("shaft_opened", sh["opened"])):
            row = {"band": "shafts", "outcome": name, "pairs": int(sel.sum())}
            if name != "shaft_opened":
                row["lost_energy"] = round(float((sh["w"][sel] * sh["v"][sel]).sum()) / total, 5)
                row["with_a_free_check_ray"] = int((sel & (sh["v"] > 0)).sum())
            rows.append(row)
    return rows, out["stats"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--target", type=int, default=10000)
    ap.add_argument("--opt", default="", help="SolveOptions over storage=hierarchy, e.g. link_shadow_factor=1")
    ap.add_argument("--rule", default=HL.KEPT_RULE, choices=("fresh", "thresholds", "none"),
                    help="links.KEPT_RULE (none: the rules before this benchmark)")
    ap.add_argument("--check", type=int, default=64, help="fresh rays per link for its true visibility")
    a = ap.parse_args(argv)
    rows, stats = run(a.target, a.opt, a.check, a.rule)
    for r in rows:
        print(json.dumps(r))
    print(json.dumps({"rule": a.rule, **{k: v for k, v in stats.items() if k.startswith("rays") or k in
                      ("cluster_links", "element_links", "partial_refined", "occluded", "links_fresh")}}))


if __name__ == "__main__":
    main()

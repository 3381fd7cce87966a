"""Where the hierarchy's error sits on the Cornell box: each receiver's gather error by the kind of link.

    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.oracle_kinds --cell 0.03 \\
        --opt link_tolerance=5e-4,link_shadow_factor=1

The dense G of the same elements (FormFactors.dense, the matrix path's form
factors, no lamp-gap slits) and its exact solution B. Every element pair is
covered by one link or by none, so G splits by the kind of link covering each
pair (cluster-cluster, cluster-element, element pairs far and near, none). For
each kind k: the receiver's first-bounce error rho (H_k B - G_k B) (H_k: the
product through that kind's links alone, no closure), relative to B, and that
error propagated through the exact system, (I - rho F)^-1 rho (H_k - G_k) B / B;
area-weighted means of |.| and signed. Also the bake's own converged error
against B (with its closure and cap). Minutes at 2,600 elements (n x n dense).
"""
from __future__ import annotations

import argparse

import numpy as np

from interleaved_radiosity.solver.hierarchy.links import Links
from interleaved_radiosity.solver.hierarchy.matrix import HierarchyMatrix
from interleaved_radiosity.solver.iterate.error import floors, perror
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.scenes import cornell_box, to_arrays
from interleaved_radiosity.solver.solve import Solver
from interleaved_radiosity.solver.transport.formfactor import FormFactors

from .run_hierarchy import parse_opts

NAMES = ("cluster-cluster", "cluster-element", "element far", "element near", "no link")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cell", type=float, default=0.03)
    ap.add_argument("--opt", default="", help="SolveOptions over storage=hierarchy, e.g. link_tolerance=1e-3")
    a = ap.parse_args(argv)
    sc = to_arrays(cornell_box(cell_size=a.cell))
    s = Solver(sc, SolveOptions(storage="hierarchy", tolerance=1e-6, corner_gather=False, **parse_opts(a.opt)))
    s.advance()
    el, tree, L = s.elements, s.rows.tree, s.rows.links
    A, rho, n = el.area, el.reflectance, el.n
    G = FormFactors(el, s.visibility, cache_memory_mb=0).dense()
    Bx = s._exact(G)
    w = A / A.sum()
    pe = perror(s.state.B, Bx, A)
    print(f"{n} elements, {len(L.p):,} cluster and {len(L.a):,} element links, {L.stats['rays']:,} rays; "
          f"the bake against B: mean |p| {w @ np.abs(pe).mean(1):.2%}, signed {w @ pe.mean(1):+.2%}")
    leaf = tree.child[:, 0] < 0
    ck = np.where(leaf[L.p] | leaf[L.q], 1, 0)
    r = np.linalg.norm(el.centroid[L.a] - el.centroid[L.b], axis=1)
    ek = np.where(0.5 * (el.diameter[L.a] + el.diameter[L.b]) / np.maximum(r, 1e-300) >= s.options.link_theta, 3, 2)
    pos = np.empty(n, np.int64)
    pos[tree.order] = np.arange(n)
    cov = np.full((n, n), 4, np.int8)                 # in the tree's order: a node's members are one range
    for p, q, k in zip(L.p, L.q, ck):
        cov[tree.lo[p]:tree.hi[p], tree.lo[q]:tree.hi[q]] = k
        cov[tree.lo[q]:tree.hi[q], tree.lo[p]:tree.hi[p]] = k
    cov[pos[L.a], pos[L.b]] = ek
    cov[pos[L.b], pos[L.a]] = ek
    cov = cov[np.ix_(pos, pos)]                       # back to element order
    den = np.maximum(Bx, floors(Bx, A)[None, :])
    F = G / A[:, None]
    gath = (G @ Bx).sum(1)
    print("| link kind | share of the gather | first bounce mean abs | signed | propagated mean abs | signed |")
    print("|---|---|---|---|---|---|")
    for k, name in enumerate(NAMES):
        Gk = np.where(cov == k, G, 0.0)
        if k < 4:
            cm, em = ck == k, ek == k
            sub = Links(p=L.p[cm].copy(), q=L.q[cm].copy(), coef=L.coef[cm].copy(), a=L.a[em].copy(),
                        b=L.b[em].copy(), g=L.g[em].copy())
            Hk = HierarchyMatrix(tree, sub, s.ff._area_open, el.normal, el.centroid)._raw_times(Bx)
        else:
            Hk = np.zeros_like(Bx)
        e = rho * (Hk - Gk @ Bx) / A[:, None]
        prop = np.stack([np.linalg.solve(np.eye(n) - rho[:, c:c + 1] * F, e[:, c]) for c in range(3)], 1) / den
        e = e / den
        share = w @ ((Gk @ Bx).sum(1) / np.maximum(gath, 1e-30))
        print(f"| {name} | {share:.3f} | {w @ np.abs(e).mean(1):.2%} | {w @ e.mean(1):+.2%} | "
              f"{w @ np.abs(prop).mean(1):.2%} | {w @ prop.mean(1):+.2%} |", flush=True)


if __name__ == "__main__":
    main()

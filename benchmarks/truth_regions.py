"""Where the per-corner error sits: read run_truth's corner dumps (no Blender needed).

    .venv/bin/python -m benchmarks.truth_regions benchmarks/out/truth_user_cornell_corners.npz [bake]

For every object, corners in bands of distance to the nearest feature edge
(boundary, crease, contact line), split into corners Cycles has dark
(truth < 0.01: hidden under a block or behind a wall) and lit ones; and the
receivers' corners straight above an emitter (a ceiling over its lamp).
Prints mean error and signed mean (+ = ours too bright) per cell.
"""
from __future__ import annotations

import sys

import numpy as np

from .truth_metrics import FLOOR, corner_errors

BANDS = ((0.0, 0.005), (0.005, 0.05), (0.05, np.inf))


def regions(z, bake):
    names = [str(n) for n in z["names"]]
    x, t, which, d, pos = z[bake], z["truth"], z["which"], z["edge_distance"], z["pos"]
    e, s = corner_errors(x.astype(np.float64), t)
    dark = t.mean(1) < FLOOR
    rows = []
    for k, n in enumerate(names):
        for lo, hi in BANDS:
            for label, m in (("dark", dark), ("lit", ~dark)):
                sel = (which == k) & (d >= lo) & (d < hi) & m
                if sel.any():
                    rows.append((n, f"{lo * 1e3:g}-{hi * 1e3:g} mm", label, int(sel.sum()),
                                 e[sel].mean(), s[sel].mean()))
    # receivers straight above an emitter: emitters are the objects whose truth is the brightest
    lum = np.array([t[which == k].mean() for k in range(len(names))])
    for k in np.flatnonzero(lum > 10 * np.median(lum)):
        p = pos[which == k]
        lo, hi = p.min(0), p.max(0)
        above = ((which != k) & np.all((pos[:, :2] >= lo[:2]) & (pos[:, :2] <= hi[:2]), 1)
                 & (pos[:, 2] > hi[2]))
        if above.any():
            rows.append((f"above {names[k]}", "-", "all", int(above.sum()), e[above].mean(), s[above].mean()))
    return rows


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    z = np.load(argv[0])
    bakes = argv[1:] or [k for k in z.files if k.startswith(("ours_", "cycles_"))]
    for b in bakes:
        print(f"\n{b}\n| object | edge distance | truth | corners | mean error | signed mean |")
        print("|---|---|---|---|---|---|")
        for n, band, lab, cnt, e, s in regions(z, b):
            print(f"| {n} | {band} | {lab} | {cnt} | {100 * e:.1f}% | {100 * s:+.1f}% |")


if __name__ == "__main__":
    main()

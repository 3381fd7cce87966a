"""The paper's figures redone on our scenes.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.run_paper --out benchmarks/out

Fig. 1/3: p-error per channel over the run, pure shooting (dashed) against
interleaving (solid); read from methods.json (run_methods first).
Fig. 2/4: p-error of every element against its covered form-factor sum
(ffa) after k pure shots; plus numbers for the claim "elements with small
ffa have the large p-errors" (rank correlation, error of the least-covered
decile against the rest). Writes paper.json, paper.md, fig1_*.png, fig2_*.png.
"""
from __future__ import annotations

import argparse
import json
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from interleaved_radiosity.solver import SolveOptions, Solver  # noqa: E402
from interleaved_radiosity.solver.iterate.error import perror  # noqa: E402

from .common import machine, save  # noqa: E402
from .scenes import scene_for  # noqa: E402

# (scene, shot counts) as in the paper: A = computer room, B = simple room
FIG2 = {"room5000": (("room", 5000), (400, 600, 800)), "cornell1300": (("cornell", 1300), (600, 800, 1000))}
COMPARE_AT = (400, 800, 1000, 1400, 2000, 4000)


def _rank(x):
    r = np.empty(len(x))
    r[np.argsort(x, kind="stable")] = np.arange(len(x))
    return r


def spearman(x, y):
    return float(np.corrcoef(_rank(x), _rank(y))[0, 1])


def fig2(name, spec, shots, out):
    (kind, target) = spec
    arrays, n, _ = scene_for(kind, target)
    s = Solver(arrays, SolveOptions(method="shooting", max_steps=max(shots), tolerance=0.0, reference=True))
    snaps = {}

    def cb(p):
        if p.step in shots:
            snaps[p.step] = (s.state.B.copy(), s.state.ffa.copy())
        return False

    s.advance(callback=cb)
    ref, area = s.reference, s.elements.area
    lit = s.elements.emission.max(1) <= 0            # the paper plots non-emitters
    fig, ax = plt.subplots(1, len(shots), figsize=(5 * len(shots), 4), sharey=True)
    stats = {}
    for a, k in zip(ax, shots):
        B, ffa = snaps[k]
        p = perror(B, ref, area)[lit]
        f = ffa[lit]
        for c, col in enumerate(("r", "g", "b")):
            a.scatter(f, p[:, c], s=2, c=col, alpha=0.35, lw=0)
        a.set_xscale("symlog", linthresh=1e-3)
        a.set_title(f"{name}: after {k} shots")
        a.set_xlabel("ffa (covered form-factor sum)")
        a.grid(True, alpha=0.3)
        absp = np.abs(p).mean(1)
        order = np.argsort(f)
        dec = order[: max(1, len(f) // 10)]
        rest = order[len(dec):]
        w = area[lit]
        stats[k] = {"spearman_ffa_vs_abs_p": spearman(f, absp),
                    "mean_abs_p_lowest_ffa_decile": float((absp[dec] * w[dec]).sum() / w[dec].sum()),
                    "mean_abs_p_other_90pct": float((absp[rest] * w[rest]).sum() / w[rest].sum()),
                    "share_of_worst_decile_in_lowest_ffa_decile": float(
                        np.isin(np.argsort(-absp)[: len(dec)], dec).mean()),
                    "overlit_fraction": float((p > 0).mean())}
    ax[0].set_ylabel("p-error per element and channel (signed)")
    fig.tight_layout()
    fig.savefig(os.path.join(out, f"fig2_{name}.png"), dpi=110)
    plt.close(fig)
    return {"elements": n, "shots": list(shots), "stats": stats}


def fig1(methods, name, out):
    runs = methods["scenes"][name]["runs"]
    shoot = next(r for r in runs if r["method"] == "shooting")
    inter = [r for r in runs if r["method"] == "interleaved"]
    fig, ax = plt.subplots(1, 3, figsize=(15, 4), sharey=True)
    for a, c in zip(ax, "rgb"):
        h = shoot["history"]
        a.semilogy([x["step"] for x in h], [x[f"{c}_mean"] for x in h], "k--", label="shooting (mean)")
        a.semilogy([x["step"] for x in h], [x[f"{c}_max"] for x in h], "k:", lw=0.8, label="shooting (max)")
        for r in inter:
            h = r["history"]
            line, = a.semilogy([x["step"] for x in h], [x[f"{c}_mean"] for x in h], label=f"{r['label']} (mean)")
            a.semilogy([x["step"] for x in h], [x[f"{c}_max"] for x in h], ls=":", lw=0.8, color=line.get_color())
        a.set_title(f"{name}, channel {c}")
        a.set_xlabel("steps (shots + gathers)")
        a.set_xlim(0, min(8000, max(x["step"] for x in shoot["history"])))
        a.grid(True, which="both", alpha=0.3)
    ax[0].set_ylabel("p-error")
    ax[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(os.path.join(out, f"fig1_{name}.png"), dpi=110)
    plt.close(fig)
    cmp = {}
    for k in COMPARE_AT:
        row = {}
        for r in [shoot] + inter:
            h = [x for x in r["history"] if x["step"] <= k]
            if h and r["history"][-1]["step"] >= k:
                x = h[-1]
                row[r["label"]] = {s: x[f"all_{s}"] for s in ("mean", "p95", "max")}
        cmp[k] = row
    return cmp


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="benchmarks/out")
    args = ap.parse_args(argv)
    res = {"machine": machine(), "fig2": {}, "fig1": {}}
    with open(os.path.join(args.out, "methods.json")) as f:
        methods = json.load(f)
    md = ["\n#### Equal steps: shooting against interleaving (all channels: mean / p95 / max p-error)\n"]
    for name in methods["scenes"]:
        cmp = fig1(methods, name, args.out)
        res["fig1"][name] = cmp
        labels = sorted({lab for row in cmp.values() for lab in row}, key=lambda s: (s != "shooting", s))
        md += [f"\n{name}:\n", "| steps | " + " | ".join(labels) + " |", "|---" * (len(labels) + 1) + "|"]
        for k, row in cmp.items():
            md.append(f"| {k} | " + " | ".join(
                (lambda v: "-" if v is None else f"{v['mean']:.4f} / {v['p95']:.4f} / {v['max']:.3f}")(row.get(lab))
                for lab in labels) + " |")
    md.append("\n#### p-error against ffa after k pure shots (non-emitters)\n")
    md.append("| scene | shots | Spearman(ffa, abs p) | mean abs p, lowest-ffa 10% | mean abs p, other 90% "
              "| worst 10% that are in the lowest-ffa 10% | over-lit share |")
    md.append("|---|---|---|---|---|---|---|")
    for name, (spec, shots) in FIG2.items():
        r = fig2(name, spec, shots, args.out)
        res["fig2"][name] = r
        for k, st in r["stats"].items():
            md.append(f"| {name} | {k} | {st['spearman_ffa_vs_abs_p']:.2f} | {st['mean_abs_p_lowest_ffa_decile']:.3f} "
                      f"| {st['mean_abs_p_other_90pct']:.3f} | {st['share_of_worst_decile_in_lowest_ffa_decile']:.2f} "
                      f"| {st['overlit_fraction']:.3f} |")
        save(os.path.join(args.out, "paper.json"), res)
    with open(os.path.join(args.out, "paper.md"), "w") as f:
        f.write("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()

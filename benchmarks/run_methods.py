"""Every method on every benchmark scene: p-error against steps and seconds.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.run_methods --out benchmarks/out

Repeated runs of a few methods (medians printed and stored under "medians"):

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.run_methods --out benchmarks/out/repeat \
        --scenes cornell5000 --methods gathering,"auto (session balance)" --repeats 5

Writes methods.json (every history row), methods.md (the tables) and
perror_<scene>.png (mean and p95 against steps and against seconds).
"""
from __future__ import annotations

import argparse
import os

import numpy as np

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .common import METHODS, THRESHOLDS, fmt, machine, run_method, save  # noqa: E402
from .scenes import scene_for  # noqa: E402

SCENES = {"cornell1300": ("cornell", 1300), "cornell5000": ("cornell", 5000), "room5000": ("room", 5000)}


def table(scene, runs):
    lines = [f"\n#### {scene} ({runs[0]['elements']} elements)\n",
             "| method | setup s (elements+BVH+light+FF) | " + " | ".join(
                 f"{t:g} mean: steps / s" for t in THRESHOLDS) + " | 1% p95: s | 1% max: s | stop |",
             "|---" * (5 + len(THRESHOLDS)) + "|"]
    for r in runs:
        cells = []
        for t in THRESHOLDS:
            h = r["reach"][f"all_mean<={t:g}"]
            cells.append("not reached" if h is None else f"{h['step']} / {h['seconds']:.2f}")
        p95 = r["reach"]["all_p95<=0.01"]
        mx = r["reach"]["all_max<=0.01"]
        lines.append(f"| {r['label']} | {r['setup_seconds']:.2f} | " + " | ".join(cells)
                     + f" | {fmt(p95 and p95['seconds'], 2)} | {fmt(mx and mx['seconds'], 2)} | {r['stop_reason']} |")
    per = ["", "Per channel, seconds to 1% mean p-error (r / g / b):", ""]
    for r in runs:
        v = [r["reach"][f"{c}_mean<=0.01"] for c in "rgb"]
        per.append(f"- {r['label']}: " + " / ".join(fmt(x and x["seconds"], 2) for x in v))
    return "\n".join(lines + per) + "\n"


def plot(scene, runs, path):
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.5))
    for r in runs:
        h = r["history"]
        steps = [x["step"] for x in h]
        secs = [x["seconds"] - r["setup_seconds"] for x in h]   # setup varies with machine load
        line, = ax[0].semilogy(steps, [x["all_mean"] for x in h], label=r["label"])
        ax[0].semilogy(steps, [x["all_p95"] for x in h], ls=":", color=line.get_color())
        ax[1].semilogy(secs, [x["all_mean"] for x in h], color=line.get_color())
        ax[1].semilogy(secs, [x["all_p95"] for x in h], ls=":", color=line.get_color())
    for a, xl in zip(ax, ("steps (shots + gathers)", "iteration seconds (setup in the table)")):
        a.set_xlabel(xl)
        a.set_ylabel("p-error (solid: area-weighted mean, dotted: p95)")
        a.axhline(0.01, color="k", lw=0.5)
        a.grid(True, which="both", alpha=0.3)
    ax[0].set_xscale("log")
    ax[0].legend(fontsize=7)
    fig.suptitle(f"{scene}: {runs[0]['elements']} elements")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="benchmarks/out")
    ap.add_argument("--scenes", default=",".join(SCENES))
    ap.add_argument("--plot-only", action="store_true", help="redraw from methods.json")
    ap.add_argument("--methods", default="", help="comma-separated method labels (default: all of METHODS)")
    ap.add_argument("--repeats", type=int, default=1, help="run each method this many times (medians printed)")
    args = ap.parse_args(argv)
    if args.plot_only:
        with open(os.path.join(args.out, "methods.json")) as f:
            import json
            result = json.load(f)
        md = []
        for name, sc in result["scenes"].items():
            plot(name, sc["runs"], os.path.join(args.out, f"perror_{name}.png"))
            md.append(table(name, sc["runs"]))
        with open(os.path.join(args.out, "methods.md"), "w") as f:
            f.write("".join(md))
        return
    os.makedirs(args.out, exist_ok=True)
    result = {"machine": machine(), "scenes": {}}
    md = []
    for name in args.scenes.split(","):
        kind, target = SCENES[name]
        arrays, n, cell = scene_for(kind, target)
        runs = []
        wanted = [m for m in METHODS if not args.methods or m[0] in args.methods.split(",")]
        for label, method, S, G in wanted:
            for k in range(args.repeats):
                r, _ = run_method(arrays, method, S, G)
                r["label"] = label if args.repeats == 1 else f"{label} #{k + 1}"
                r["load_avg_1m"] = os.getloadavg()[0]
                runs.append(r)
                print(f"{name} {r['label']}: setup {r['setup_seconds']:.2f}s, 1%: {r['reach']['all_mean<=0.01']}",
                      flush=True)
            if args.repeats > 1:
                mine = runs[-args.repeats:]
                hits = [x["reach"]["all_mean<=0.01"] for x in mine]
                if all(hits):
                    med = {"total_s_to_1pct": float(np.median([h["seconds"] for h in hits])),
                           "iter_s_to_1pct": float(np.median([h["iter_seconds"] for h in hits])),
                           "form_factors_s": float(np.median([x["timings"]["form_factors"] for x in mine])),
                           "setup_s": float(np.median([x["setup_seconds"] for x in mine]))}
                    result.setdefault("medians", {}).setdefault(name, {})[label] = med
                    print(f"{name} {label}: medians of {args.repeats}: {med}", flush=True)
        result["scenes"][name] = {"elements": n, "cell_size": cell, "runs": runs}
        md.append(table(name, runs))
        plot(name, runs, os.path.join(args.out, f"perror_{name}.png"))
        save(os.path.join(args.out, "methods.json"), result)
    with open(os.path.join(args.out, "methods.md"), "w") as f:
        f.write("".join(md))
    print("".join(md))


if __name__ == "__main__":
    main()

"""Distance to the truth: our bake and Cycles against a high-sample Cycles bake, per corner.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.run_truth --out benchmarks/out
    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.run_truth --quick --scenes user_cornell
    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.run_truth --scenes user_cornell --also-truth 8192

Scenes are built as users build them (benchmarks/user_scenes.py). The truth is
a Cycles COMBINED bake (>= 2,048 samples, unbiased settings) into a corner
colour attribute, cached in <out>/truth_cache/ keyed by the scene's geometry,
materials and the sample count, so reruns skip it. Then Cycles at 16..1,024
samples and our bake (`bpy.ops.radiosity.bake`, default settings and a few
variants) into corner attributes of the same meshes. Both store radiance
(B / pi), so corners compare directly: error per corner =
mean over channels of |x - truth| / max(truth, 0.01) (truth_metrics.py).
Seconds: wall time of the bake call (ours: export, solve, write-back; and
the process's CPU seconds over it, `cpu_seconds`, both ray threads).
--also-truth N,...: every bake (and the main truth) also against further
truths (cached the same way, each with its own seed), which measures the main
truth's own noise directly. Writes truth.json, truth.md and truth_<scene>_corners.npz (every corner's
position, object, edge distance, truth and bakes, for digging in).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import time

import bpy
import numpy as np

from . import floor_import
from . import truth_metrics as tm
from . import user_scenes
from .common import machine, save

SAMPLES = (16, 32, 64, 128, 256, 512, 1024)
TARGETS = (0.20, 0.10, 0.07, 0.05, 0.035, 0.025)
TRUTH_SEED = 7919                 # not a sample count: Cycles points are seeded by their count
# a truth of another sample count gets its own seed: with one seed Cycles' sample
# sequence is progressive, so an 8,192-sample truth would repeat the 2,048 one's
# first samples and their noises would not be independent
TRUTH_SEEDS = {2048: TRUTH_SEED}


def truth_seed(samples):
    return TRUTH_SEEDS.get(samples, TRUTH_SEED + samples)
CACHE_VERSION = 1                 # bump when the truth settings change

# our bake's configurations: operator keyword arguments (property names of
# radiosity.bake); "default" is what a user gets by pressing Bake
CONFIGS = {
    "default": {},
    "draft": {"quality": "DRAFT"},        # the Draft quality (SolveOptions.for_quality, corner_select.py)
    "draft_matrix": {"quality": "DRAFT", "storage": "matrix"},   # its corners and stop on the full matrix
    "auto": {"method": "auto"},
    "auto_never": {"method": "auto", "two_sided": "NEVER"},
    "auto_never_adaptive1": {"method": "auto", "two_sided": "NEVER", "adaptive_levels": 1},
    "auto_size0.25": {"method": "auto", "max_element_size": 0.25},
    "auto_size0.125": {"method": "auto", "max_element_size": 0.125},
    "hierarchy": {"storage": "hierarchy"},
}
SCENE_CONFIGS = {
    "user_cornell": ("default", "draft", "auto", "auto_never", "auto_never_adaptive1"),
    "imported_room": ("default", "draft", "auto", "auto_never", "auto_size0.25", "auto_size0.125"),
    "imported_room_sub15": ("default", "draft", "auto", "auto_never", "auto_never_adaptive1"),
    "imported_floor2k": ("default", "hierarchy"),
    "imported_floor10k": ("default",),
    "imported_floor10k_dim": ("default",),
}
QUICK_CONFIGS = ("auto", "auto_never")
# every scene run_truth knows; `--scenes` defaults to the user scenes only
SCENES = {**user_scenes.BUILDERS, **floor_import.BUILDERS}


def _oracle():
    """The add-on's internal Cycles oracle and attribute readers (the one place to repoint)."""
    from interleaved_radiosity.operators.bridge.oracle import attribute_colours, corner_weights, cycles_bake
    return cycles_bake, attribute_colours, corner_weights


_WARM = []


def register_addon():
    """As the tests do: the package's own register() gives bpy.ops.radiosity.*.

    Then one throw-away bake per process: the first bake also loads (on a
    fresh checkout: compiles) the numba kernels, which a Blender session does
    at start-up in a thread (solver/warm_up.py, called here too: the
    throw-away bake takes the matrix path, and Draft's hierarchy kernels would
    otherwise load inside the first Draft bake). Returns that first bake's
    seconds (None later).
    """
    if _WARM:
        return None
    import interleaved_radiosity
    from interleaved_radiosity.solver.warm_up import warm_up
    interleaved_radiosity.register()
    warm_up()
    t = time.perf_counter()
    bpy.ops.radiosity.bake(attribute="RWarm", method="auto", two_sided="NEVER", tolerance=1e-2)
    _WARM.append(time.perf_counter() - t)
    drop_attribute([o for o in bpy.context.scene.objects if o.type == "MESH"], "RWarm")
    return _WARM[0]


def read_corners(objs, name):
    _, colours, _ = _oracle()
    return np.concatenate([colours(o, name)[:, :3].astype(np.float64) for o in objs])


def drop_attribute(objs, name):
    for o in objs:
        a = o.data.color_attributes.get(name)
        if a is not None:
            o.data.color_attributes.remove(a)


def _material_key(obj):
    out = []
    for mat in obj.data.materials:
        bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
        out.append([list(bsdf.inputs[k].default_value)[:3] if k.endswith("Color")
                    else bsdf.inputs[k].default_value
                    for k in ("Base Color", "Emission Color", "Emission Strength", "Specular IOR Level")])
    return out


def truth_key(scene, geo, samples):
    h = hashlib.sha1()
    h.update(json.dumps([CACHE_VERSION, scene.name, scene.params, samples, truth_seed(samples), bpy.app.version_string,
                         [o.name for o in scene.objects], [_material_key(o) for o in scene.objects]],
                        default=str).encode())
    h.update(np.round(geo["pos"], 5).astype(np.float32).tobytes())
    return h.hexdigest()[:16]


def truth(scene, geo, samples, cache_dir):
    """Cached Cycles truth: (corners x 3 radiance, seconds it took, cached?)."""
    path = os.path.join(cache_dir, f"{scene.name}_{samples}_{truth_key(scene, geo, samples)}.npz")
    if os.path.exists(path):
        z = np.load(path)
        return z["truth"], float(z["seconds"]), True
    bake, _, _ = _oracle()
    print(f"  truth: Cycles {samples} samples ...", flush=True)
    dt = bake(scene.objects, "Truth", samples, seed=truth_seed(samples))
    t = read_corners(scene.objects, "Truth")
    drop_attribute(scene.objects, "Truth")
    os.makedirs(cache_dir, exist_ok=True)
    np.savez_compressed(path, truth=t, seconds=dt)
    return t, dt, False


def bake_ours(name, kwargs, report_dir):
    """bpy.ops.radiosity.bake into attribute `name`; wall seconds and the report."""
    os.makedirs(report_dir, exist_ok=True)
    report = os.path.join(report_dir, f"truth_report_{name}.json")
    t, c = time.perf_counter(), time.process_time()
    res = bpy.ops.radiosity.bake(attribute=name, report_path=report, **kwargs)
    dt, cpu = time.perf_counter() - t, time.process_time() - c
    if res != {"FINISHED"}:
        raise RuntimeError(f"radiosity.bake({kwargs}) returned {res}")
    with open(report) as f:
        rep = json.load(f)
    rep["cpu_seconds"] = cpu           # the process's CPU time over the call (both ray threads)
    return dt, rep


def build_with_truth(key, args):
    """Build scene `key`; its corner geometry, corner weights and (cached) truth."""
    scene = SCENES[key]()
    _, _, weights_of = _oracle()
    pos, which, segs = tm.corner_geometry(scene.objects)
    geo = {"pos": pos, "which": which, "edge_distance": tm.edge_distance(pos, segs)}
    weights = np.concatenate([weights_of(o.data) for o in scene.objects])
    t, sec, cached = truth(scene, geo, args.truth_samples, os.path.join(args.out, "truth_cache"))
    return scene, geo, weights, t, sec, cached


def object_means(scene, geo, weights, x):
    """{object: area-weighted mean radiance (3,)} over its corners."""
    out = {}
    for k, o in enumerate(scene.objects):
        m = geo["which"] == k
        out[o.name] = (x[m] * weights[m][:, None]).sum(0) / weights[m].sum()
    return out


def _summariser(key, args):
    """Build scene `key` (and its finer object-mean truth, if any); a function bake -> stats."""
    finer = SCENES[key]().object_truth_from
    ref_means = None
    if finer:      # the finer scene's truth first (building it empties the file)
        fs, fg, fw, ft, _, _ = build_with_truth(finer, args)
        ref_means = object_means(fs, fg, fw, ft)
    scene, geo, weights, t_true, t_sec, cached = build_with_truth(key, args)
    names = [o.name for o in scene.objects]

    def summ(x):
        st = tm.summarise(x, t_true, geo, names, scene.emitters, weights)
        if ref_means is not None:
            mine = object_means(scene, geo, weights, x)
            for n in names:
                st["objects"][n]["mean_rel_vs_" + finer] = (mine[n] / np.maximum(ref_means[n], 1e-9) - 1).tolist()
        return st
    return scene, geo, t_true, t_sec, cached, finer, summ


def run_scene(key, args, samples, configs):
    scene, geo, t_true, t_sec, cached, finer, summ = _summariser(key, args)
    objs, names = scene.objects, [o.name for o in scene.objects]
    bake, _, _ = _oracle()
    pos = geo["pos"]
    quads = sum(len(o.data.polygons) for o in objs)
    print(f"{key}: {len(objs)} objects, {quads} polygons, {len(pos)} corners", flush=True)
    res = {"scene": key, "params": scene.params, "objects": names, "emitters": sorted(scene.emitters),
           "object_truth_from": finer, "polygons": quads, "corners": int(len(pos)),
           "truth_samples": args.truth_samples, "truth_seconds": t_sec, "truth_cached": cached,
           "cycles": [], "ours": []}
    corners = {"pos": pos, "which": geo["which"], "edge_distance": geo["edge_distance"], "truth": t_true}
    bake(objs, "CWarm", 1, seed=1)         # Cycles' first bake of a file also builds its BVH and kernels
    drop_attribute(objs, "CWarm")
    for s in samples:
        dt = bake(objs, f"C{s}", s, seed=s)
        x = read_corners(objs, f"C{s}")
        st = summ(x)
        res["cycles"].append({"samples": s, "seconds": dt, "error": st["all"]["mean"], "stats": st})
        corners[f"cycles_{s}"] = x.astype(np.float32)
        print(f"  Cycles {s:5d}: {dt:7.2f} s  mean {st['all']['mean']:.4f}", flush=True)
    res["ours_first_bake_seconds"] = register_addon()
    for c in configs:
        dt, rep = bake_ours(f"R_{c}", CONFIGS[c], args.out)
        x = read_corners(objs, f"R_{c}")
        st = summ(x)
        res["ours"].append({"config": c, "kwargs": CONFIGS[c], "seconds": dt, "error": st["all"]["mean"],
                            "elements": rep["scene"]["elements"], "stop_reason": rep["result"]["stop_reason"],
                            "method": rep.get("settings", {}).get("method"), "timings": rep.get("timings"),
                            "cpu_seconds": rep["cpu_seconds"],
                            "stats": st})
        corners[f"ours_{c}"] = x.astype(np.float32)
        print(f"  ours {c:22s}: {dt:7.2f} s ({rep['cpu_seconds']:.2f} CPU-s)  {rep['scene']['elements']} elements  "
              f"mean {st['all']['mean']:.4f}", flush=True)
    res["reach"] = reach_table(res)
    res["truth_noise"] = truth_noise(res["cycles"], args.truth_samples)
    res["other_truths"] = other_truths(scene, geo, t_true, corners, args)
    np.savez_compressed(os.path.join(args.out, f"truth_{key}_corners.npz"), names=np.array(names), **corners)
    return res


def other_truths(scene, geo, t_true, corners, args):
    """Every bake of the scene (and the truth itself) against each --also-truth
    truth (cached like the main one, baked if missing): {samples: {bake: stats}}.

    Two truths of N1 < N2 samples with independent seeds differ per corner by
    their two noises in quadrature, n1^2 (1 + N1 / N2) for noise falling as
    1 / sqrt(N): so the main truth's own noise is that difference over
    sqrt(1 + N1 / N2) (in the 'noise' entry, and the other truth's n1 sqrt(N1 / N2))."""
    if not args.also_truth:
        return {}
    names = [o.name for o in scene.objects]
    _, _, weights_of = _oracle()
    weights = np.concatenate([weights_of(o.data) for o in scene.objects])
    out = {}
    for n2 in args.also_truth:
        t2, sec, cached = truth(scene, geo, n2, os.path.join(args.out, "truth_cache"))
        corners[f"truth_{n2}"] = t2.astype(np.float32)
        def brief(x):
            st = tm.summarise(x.astype(np.float64), t2, geo, names, scene.emitters, weights)
            return {**st["all"], "near_edge": (st["near_edge"] or {}).get("mean"),
                    "away_from_edges": (st["away_from_edges"] or {}).get("mean")}
        rows = {k: brief(v) for k, v in corners.items() if k.startswith(("ours_", "cycles_"))}
        rows["truth"] = brief(t_true)
        st = {"all": rows["truth"]}
        n1 = args.truth_samples
        noise = st["all"]["mean"] / np.sqrt(1 + n1 / n2)
        out[str(n2)] = {"seconds": sec, "cached": cached, "bakes": rows,
                        "noise": {str(n1): noise, str(n2): noise * np.sqrt(n1 / n2)}}
    return out


def restat(res, args):
    """Recompute every statistic of a finished scene from its corner dump (seconds kept)."""
    _, geo, t_true, _, _, _, summ = _summariser(res["scene"], args)
    path = os.path.join(args.out, f"truth_{res['scene']}_corners.npz")
    z = dict(np.load(path))
    assert np.allclose(z["truth"], t_true), "the corner dump is from another truth"
    for c in res["cycles"]:
        c["stats"] = summ(z[f"cycles_{c['samples']}"].astype(np.float64))
        c["error"] = c["stats"]["all"]["mean"]
    for o in res["ours"]:
        o["stats"] = summ(z[f"ours_{o['config']}"].astype(np.float64))
        o["error"] = o["stats"]["all"]["mean"]
    res["reach"] = reach_table(res)
    res["truth_noise"] = truth_noise(res["cycles"], res["truth_samples"])
    z.update(pos=geo["pos"], which=geo["which"], edge_distance=geo["edge_distance"])
    np.savez_compressed(path, **z)


def truth_noise(cycles, truth_samples):
    """The truth's own per-corner noise, from how Cycles' error falls with samples.

    Independent noise adds in quadrature: error(N)^2 ~ k^2 (1/N + 1/T); a
    least-squares k gives the truth's share k / sqrt(T) (for the mean absolute
    error this holds exactly for Gaussian noise, roughly otherwise).
    """
    n = np.array([c["samples"] for c in cycles], float)
    e2 = np.array([c["error"] for c in cycles]) ** 2
    a = 1 / n + 1 / truth_samples
    k2 = float((a * e2).sum() / (a * a).sum())
    return {"k": k2 ** 0.5, "truth_noise": (k2 / truth_samples) ** 0.5}


def reach_table(res):
    """Seconds to reach each mean per-corner error: Cycles interpolated, ours the fastest config there."""
    rows = []
    for x in TARGETS:
        sec, how = tm.seconds_to_reach(res["cycles"], x)
        hit = [o for o in res["ours"] if o["error"] <= x]
        best = min(hit, key=lambda o: o["seconds"]) if hit else None
        rows.append({"target": x, "cycles_seconds": sec, "cycles_how": how,
                     "ours_seconds": best and best["seconds"], "ours_config": best and best["config"]})
    return rows


def _pct(v):
    return "-" if v is None else f"{100 * v:.1f}%"


def markdown(res):
    md = [f"### {res['scene']}", "",
          f"{res['polygons']} polygons, {res['corners']} corners; truth: Cycles {res['truth_samples']} samples "
          f"({res['truth_seconds']:.1f} s{', cached' if res['truth_cached'] else ''}). "
          f"Error per corner against it, emitters ({', '.join(res['emitters'])}) left out; the truth's own "
          f"noise, fitted from Cycles' points as error^2 = k^2 (1/N + 1/T): {_pct(res['truth_noise']['truth_noise'])}.",
          "",
          "| bake | elements | seconds | mean | median | p90 | signed mean | within 5 mm of an edge | elsewhere |"
          " lit corners | dark corners (truth < 0.01): n, error | worst object mean |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    finer = res.get("object_truth_from")
    rel_key = f"mean_rel_vs_{finer}" if finer else "mean_rel"
    if finer:
        md[1:1] = ["", f"One quad per wall: every wall corner lies behind a neighbouring wall (the 5 mm overlap), "
                   f"so Cycles' corners are black there and the per-corner columns say little; the object means "
                   f"are compared with the truth of {finer} (the same surfaces subdivided)."]

    def worst(st):
        rel = {n: np.mean(v[rel_key]) for n, v in st["objects"].items() if n not in res["emitters"]}
        n = max(rel, key=lambda k: abs(rel[k]))
        return f"{n} {100 * rel[n]:+.1f}%"

    def row(label, elems, sec, st):
        a, d = st["all"], st["dark"]
        dark = "-" if d is None else f"{d['n']}: {_pct(d['mean'])}"
        md.append(f"| {label} | {elems} | {sec:.2f} | {_pct(a['mean'])} | {_pct(a['median'])} | {_pct(a['p90'])} "
                  f"| {_pct(a['signed_mean'])} | {_pct((st['near_edge'] or {}).get('mean'))} "
                  f"| {_pct((st['away_from_edges'] or {}).get('mean'))} | {_pct((st['lit'] or {}).get('mean'))} "
                  f"| {dark} | {worst(st)} |")
    for o in res["ours"]:
        row(f"ours {o['config']}", o["elements"], o["seconds"], o["stats"])
    for c in res["cycles"]:
        row(f"Cycles {c['samples']}", "-", c["seconds"], c["stats"])
    ref = next((c for c in res["cycles"] if c["samples"] == 256), res["cycles"][-1])
    cols = res["ours"] + [ref]
    label = [o.get("config", f"Cycles {o.get('samples')}") for o in cols]
    md += ["", "Per object: mean per-corner error / area-weighted object mean relative to the truth's "
           f"(mean over channels{f'; object means against the truth of {finer}' if finer else ''}).", "",
           "| object | truth mean (corners) | " + " | ".join(label) + " |", "|---|---|" + "---|" * len(cols)]
    for n in res["objects"]:
        t = np.mean(cols[0]["stats"]["objects"][n]["truth_mean"])

        def cell(o):
            ob = o["stats"]["objects"][n]
            rel = "-" if t < tm.FLOOR and not finer else f"{100 * np.mean(ob[rel_key]):+.1f}%"
            return f"{_pct(ob['mean'])} / {rel}"
        md.append(f"| {n} | {t:.4f} | " + " | ".join(cell(o) for o in cols) + " |")
    md += ["", "Seconds to reach a mean per-corner error (Cycles: log-log interpolation between sample counts; "
           "ours: the fastest configuration that reaches it).", "",
           "| error | Cycles s | ours s (config) |", "|---|---|---|"]
    for r in res["reach"]:
        cs = "not reached" if r["cycles_seconds"] is None else (
            f"<= {r['cycles_seconds']:.2f}" if r["cycles_how"] == "first" else f"{r['cycles_seconds']:.2f}")
        ours = "not reached" if r["ours_seconds"] is None else f"{r['ours_seconds']:.2f} ({r['ours_config']})"
        md.append(f"| {_pct(r['target'])} | {cs} | {ours} |")
    for n2, o in (res.get("other_truths") or {}).items():
        nz = o["noise"]
        cached = ", cached" if o["cached"] else ""
        md += ["", f"Against a second truth, Cycles {n2} samples ({o['seconds']:.1f} s{cached}; "
               f"seed {truth_seed(int(n2))}). The two truths differ by {_pct(o['bakes']['truth']['mean'])} per corner: "
               f"the {res['truth_samples']}-sample truth's own noise {_pct(nz[str(res['truth_samples'])])}, "
               f"this one's {_pct(nz[n2])} (noise falling as 1 / sqrt(samples)).", "",
               f"| bake | mean vs {res['truth_samples']} | mean vs {n2} | median | p90 | signed "
               "| within 5 mm | elsewhere |",
               "|---|---|---|---|---|---|---|---|"]
        first = {f"ours_{x['config']}": x["stats"]["all"] for x in res["ours"]}
        first.update({f"cycles_{x['samples']}": x["stats"]["all"] for x in res["cycles"]})
        for k, st in o["bakes"].items():
            a = first.get(k)
            md.append(f"| {k} | {_pct(a['mean']) if a else '-'} | {_pct(st['mean'])} | {_pct(st['median'])} "
                      f"| {_pct(st['p90'])} | {_pct(st['signed_mean'])} | {_pct(st['near_edge'])} "
                      f"| {_pct(st['away_from_edges'])} |")
    return md + [""]


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="benchmarks/out")
    ap.add_argument("--scenes", default=",".join(user_scenes.BUILDERS),
                    help=f"comma-separated, of: {', '.join(SCENES)}")
    ap.add_argument("--quick", action="store_true", help="256-sample truth, Cycles 16/64, auto configs only")
    ap.add_argument("--truth-samples", type=int, default=None)
    ap.add_argument("--also-truth", default="",
                    help="sample counts of further truths (e.g. 8192), comma-separated: every bake is also "
                         "measured against each, and the truths against each other (their noise)")
    ap.add_argument("--samples", default=None, help="Cycles sample counts, comma-separated")
    ap.add_argument("--configs", default=None, help="our configurations (names in CONFIGS), comma-separated")
    ap.add_argument("--render", action="store_true", help="only rewrite truth*.md from truth*.json")
    ap.add_argument("--restat", action="store_true",
                    help="recompute the statistics of truth*.json from the corner dumps (no bakes), rewrite both")
    args = ap.parse_args(argv)
    if args.truth_samples is None:
        args.truth_samples = 256 if args.quick else 2048
    args.also_truth = [int(x) for x in args.also_truth.split(",") if x]
    samples = [int(s) for s in args.samples.split(",")] if args.samples else ([16, 64] if args.quick else SAMPLES)
    os.makedirs(args.out, exist_ok=True)
    tag = "_quick" if args.quick else ""
    if args.render or args.restat:
        with open(os.path.join(args.out, f"truth{tag}.json")) as f:
            out = json.load(f)
        if args.restat:
            for r in out["scenes"]:
                args.truth_samples = r["truth_samples"]
                restat(r, args)
            save(os.path.join(args.out, f"truth{tag}.json"), out)
        return write_markdown(out, args.out, tag)
    t0 = time.perf_counter()
    out = {"machine_start": machine(), "quick": args.quick, "scenes": []}
    for key in args.scenes.split(","):
        configs = args.configs.split(",") if args.configs else (QUICK_CONFIGS if args.quick else SCENE_CONFIGS[key])
        out["scenes"].append(run_scene(key, args, samples, configs))
        save(os.path.join(args.out, f"truth{tag}.json"), out)
    out["machine_end"], out["wall_seconds"] = machine(), time.perf_counter() - t0
    save(os.path.join(args.out, f"truth{tag}.json"), out)
    write_markdown(out, args.out, tag)


def write_markdown(out, out_dir, tag):
    md = [f"Load {out['machine_start']['load_avg_1m']:.2f} at the start, {out['machine_end']['load_avg_1m']:.2f} "
          f"at the end; {out['wall_seconds'] / 60:.1f} min.", ""]
    for r in out["scenes"]:
        r.setdefault("truth_noise", truth_noise(r["cycles"], r["truth_samples"]))
        md += markdown(r)
    with open(os.path.join(out_dir, f"truth{tag}.md"), "w") as f:
        f.write("\n".join(md))
    print("\n".join(md))


if __name__ == "__main__":
    main()

"""Large scenes (issue 13): the furnished floor at several sizes, one process per size.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.run_hierarchy --sizes 10000,50000 \\
        --method auto --reference tight --max-seconds 300 --out benchmarks/out

For each target face count (`--sizes`) the floor is built (benchmarks/floor_scene.py,
`--walls`, `--sun`, `--seed`) and solved with `SolveOptions(method=--method, **--opt)`
in a child process of its own, so every size's peak memory (ru_maxrss, the RSS
high-water mark, read by the parent with wait4) is its own. Recorded per size:
build seconds, faces, elements, setup seconds (the "start" history entry: elements,
BVH, direct light, form factors), first preview (the first history entry after
"start", and the first callback), the seconds at which the area-weighted mean
relative error per element (solver/iterate/error.py's p-error, "all" mean) first
reaches each of `--levels` against the reference, the final error, the stop reason
and the solver's timings and stats.

Seconds are the solver's own clock (since `Solver(...)` was created) less the
harness's error evaluations, which run in the callback at most every `--snap`
solver seconds and are timed and subtracted. The run stops when the last level is
reached, or at the solver's own stop (tolerance, `time_limit`, which defaults to
--max-seconds).

The reference (`--reference`):
  * `tight` (default): the same scene solved in its own process with the run's
    options overridden by `--ref-opt` (default: block Gauss-Seidel to 1e-7
    unshot; only a converged one is kept), saved as `<out>/hierarchy_ref<size><tag>.npz`
    and reused by later runs only with `--reuse-reference`. For the new solver,
    a tighter refinement threshold goes in `--ref-opt`;
  * a path to an `.npz` with `radiosity` (n,3) and `area` (n,) per element,
    `{size}` replaced by the target (e.g. benchmarks/out/ref_{size}.npz);
  * `none`: no error levels.
Both runs must make the same elements (same scene and element options); a
reference whose element areas differ is refused.

Robustness: a child stops iterating 15% (at least 15 s) before `--max-seconds` of wall time
(`stopped_at_wall_cap`, and reports), and is killed at it ("did not finish": the
setup was longer) or when its RSS passes `--max-rss-mb` ("over memory cap");
a solver that refuses the scene (SceneError, e.g. the exact solve over its
memory budget) is recorded as "refused" with its message. What the child had
measured before (build, elements, setup, levels reached) is kept.

Output: `<out>/hierarchy<tag>.json` (everything) and `<out>/hierarchy<tag>.md`.
"""
from __future__ import annotations

import argparse
import ast
import json
import math
import os
import resource
import subprocess
import sys
import time

import numpy as np

from interleaved_radiosity.solver import SceneError, SolveOptions, Solver
from interleaved_radiosity.solver.iterate.error import perror

from .common import machine, save
from .floor_scene import furnished_floor

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LEVELS = (0.05, 0.02, 0.01)
REF_OPTS = "method=gathering,tolerance=1e-7"
WALL_MARGIN = 0.15      # a child stops iterating this share of its wall cap (at least 15 s) before it, to report
T_START = time.perf_counter()


def mean_perror(B, reference, area) -> float:
    """Area-weighted mean |p-error| over elements and channels: perror_stats(...)["all"]["mean"]
    without its percentiles (no sort: cheap enough to call during a run)."""
    return float((area / area.sum()) @ np.abs(perror(B, reference, area)).mean(1))


def parse_opts(text: str) -> dict:
    """'a=1,b=x' -> {'a': 1, 'b': 'x'} (values as Python literals where they parse; inf allowed)."""
    out = {}
    for item in filter(None, (s.strip() for s in (text or "").split(","))):
        k, _, v = item.partition("=")
        if v in ("inf", "+inf"):
            out[k] = math.inf
        else:
            try:
                out[k] = ast.literal_eval(v)
            except (ValueError, SyntaxError):
                out[k] = v
        if isinstance(out[k], int) and k in ("tolerance", "time_limit", "max_element_size"):
            out[k] = float(out[k])
    return out


def _rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _options(args, reference: bool) -> SolveOptions:
    kw = {"method": args.method, "tolerance": 0.0, "max_steps": 10**9, "time_limit": float(args.max_seconds),
          "history_limit": 5000}
    kw.update(parse_opts(args.opt))
    if reference:
        kw["time_limit"] = float(args.ref_max_seconds)
        kw.update(parse_opts(args.ref_opt))
    return SolveOptions(**kw)


def _scene(args, size):
    t = time.perf_counter()
    floor = furnished_floor(size, args.seed, walls=args.walls, sun=args.sun)
    return floor, time.perf_counter() - t


# --------------------------------------------------------------------------- children

def child(args):
    """One size in this process; writes its record to --child-out as it goes."""
    rec = {"size": args.size, "role": args.child, "status": "running", "rss_mb_after_imports": _rss_mb()}

    def write():
        rec["peak_rss_mb_self"] = _rss_mb()
        save(args.child_out, rec)

    ref = area_ref = None
    if args.child == "run" and args.reference_file:
        z = np.load(args.reference_file, allow_pickle=True)
        ref, area_ref = z["radiosity"], z["area"]
        rec["reference_file"] = args.reference_file
    floor, rec["build_seconds"] = _scene(args, args.size)
    rec["faces"] = floor.n_faces
    rec["scene"] = floor.params
    opts = _options(args, args.child == "reference")
    rec["options"] = opts.as_dict()
    write()
    try:
        s = Solver(floor.arrays, opts)
    except (SceneError, MemoryError) as e:
        rec.update(status="refused", error=f"{type(e).__name__}: {e}")
        write()
        return
    area = s.elements.area
    rec["elements"] = int(s.elements.n)
    rec["setup_seconds"] = s.history[0]["seconds"] if s.history else None
    if ref is not None and (ref.shape != (len(area), 3) or not np.allclose(area_ref, area, rtol=1e-9, atol=0)):
        rec.update(status="error", error=f"the reference has {len(ref)} elements, this run {len(area)} "
                   "(or other areas): not the same scene and element options")
        write()
        return
    write()

    levels = sorted(args.levels, reverse=True)
    reached = {}
    trace = []
    st = {"overhead": 0.0, "first_callback": None, "last_eval": -math.inf}

    def cb(p):
        t0 = time.perf_counter()
        sec = p.seconds - st["overhead"]
        if st["first_callback"] is None:       # the first preview, kept even if the child is killed later
            st["first_callback"] = rec["first_callback_seconds"] = sec
            hist = getattr(s, "history", [])
            if len(hist) > 1:
                rec["first_history_seconds"], rec["first_history_kind"] = hist[1]["seconds"], hist[1]["kind"]
            write()
        # stop in time to report, before the parent's wall cap kills this process
        cap = args.ref_max_seconds if args.child == "reference" else args.max_seconds
        stop = time.perf_counter() - T_START > cap - max(15.0, WALL_MARGIN * cap)
        if stop:
            rec["stopped_at_wall_cap"] = True
            write()
        if ref is not None and sec - st["last_eval"] >= args.snap:
            st["last_eval"] = sec
            err = mean_perror(np.asarray(p.radiosity, float), ref, area)
            trace.append((sec, p.step, err))
            new = [lv for lv in levels if lv not in reached and err <= lv]
            for lv in new:
                reached[lv] = {"seconds": sec, "step": p.step, "error": err}
            if new:
                rec["reached"] = {f"{k:g}": v for k, v in reached.items()}
                write()
            stop = stop or (len(reached) == len(levels) and args.child == "run")
        st["overhead"] += time.perf_counter() - t0
        return stop

    s.advance(callback=cb)
    res = s.result()
    hist = res.history
    final_sec = res.timings["total"] - st["overhead"]
    rec.update(
        status="finished", stop_reason=res.stop_reason, elements=int(res.stats["elements"]),
        timings=res.timings, stats=res.stats, warnings=res.warnings[:10], harness_overhead_seconds=st["overhead"],
        first_history_seconds=hist[1]["seconds"] if len(hist) > 1 else None,
        first_history_kind=hist[1]["kind"] if len(hist) > 1 else None,
        first_callback_seconds=st["first_callback"], solver_seconds=final_sec,
        auto_choice=res.stats.get("auto_choice"))
    if ref is not None:
        err = mean_perror(res.radiosity, ref, area)
        trace.append((final_sec, res.stats["steps"], err))
        for lv in levels:
            if lv not in reached and err <= lv:
                reached[lv] = {"seconds": final_sec, "step": res.stats["steps"], "error": err}
        rec["final_error"] = err
        rec["reached"] = {f"{k:g}": v for k, v in reached.items()}
        rec["trace"] = trace[:: max(1, len(trace) // 500)]
    if args.child == "reference":
        eb = res.error_bound or {}
        meta = {"options": opts.as_dict(), "stop_reason": res.stop_reason, "elements": int(res.stats["elements"]),
                "steps": res.stats["steps"], "unshot": hist[-1]["unshot"], "solver_seconds": final_sec,
                "error_bound_mean": eb.get("mean"), "error_bound_max": eb.get("max"), "scene": floor.params}
        rec["reference_meta"] = meta
        if res.stop_reason == "converged":       # a reference cut short is no reference
            np.savez(args.reference_file, radiosity=res.radiosity, area=area, meta=np.array(meta, dtype=object))
        else:
            rec["status"] = f"reference not converged ({res.stop_reason}): not saved"
    write()


def spawn(args, role, size, out_json, reference_file, timeout):
    """Run a child; (record, wall seconds, peak RSS MB from wait4, how it ended)."""
    cmd = [sys.executable, "-m", "benchmarks.run_hierarchy", "--child", role, "--size", str(size),
           "--child-out", out_json, "--method", args.method, "--opt", args.opt, "--ref-opt", args.ref_opt,
           "--max-seconds", str(args.max_seconds), "--ref-max-seconds", str(args.ref_max_seconds),
           "--snap", str(args.snap), "--levels", ",".join(f"{x:g}" for x in args.levels),
           "--seed", str(args.seed), "--walls", args.walls] + (["--sun"] if args.sun else []) + \
          (["--reference-file", reference_file] if reference_file else [])
    if os.path.exists(out_json):
        os.remove(out_json)
    t0 = time.perf_counter()
    load0 = os.getloadavg()[0]
    p = subprocess.Popen(cmd, cwd=REPO)
    ended, rusage, status = None, None, 0
    while True:
        pid, status, rusage = os.wait4(p.pid, os.WNOHANG)
        if pid:
            break
        if time.perf_counter() - t0 > timeout:
            ended = f"did not finish (killed after {timeout:g} s)"
        elif _child_rss_mb(p.pid) > args.max_rss_mb:
            ended = f"over memory cap (RSS above {args.max_rss_mb:g} MB, killed)"
        if ended:
            p.kill()
            _, status, rusage = os.wait4(p.pid, 0)
            break
        time.sleep(0.2)
    p.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - t0
    try:
        with open(out_json) as f:
            rec = json.load(f)
    except (OSError, ValueError):
        rec = {"size": size, "role": role}
    if ended:
        rec["status"] = ended
    elif p.returncode != 0:
        rec["status"] = f"crashed (exit code {p.returncode})"
    rec["wall_seconds"] = wall
    rec["load_avg_1m"] = [load0, os.getloadavg()[0]]      # before / after: other work on the machine
    rec["peak_rss_mb"] = rusage.ru_maxrss / 1024
    return rec


def _child_rss_mb(pid):
    try:
        with open(f"/proc/{pid}/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        return 0.0


# --------------------------------------------------------------------------- report

def _f(x, d=2):
    return "-" if x is None else f"{x:.{d}f}"


def median_record(reps, levels):
    """One row of medians over repeated runs of a size (a level counts when every run reached it)."""
    def med(key):
        v = [r.get(key) for r in reps]
        return None if any(x is None for x in v) else float(np.median(v))
    out = {"size": reps[0]["size"], "faces": reps[0].get("faces"), "elements": reps[0].get("elements")}
    for key in ("build_seconds", "setup_seconds", "first_history_seconds", "final_error", "peak_rss_mb"):
        out[key] = med(key)
    reached = {}
    for lv in levels:
        hits = [(r.get("reached") or {}).get(f"{lv:g}") for r in reps]
        if all(hits):
            reached[f"{lv:g}"] = {"seconds": float(np.median([h["seconds"] for h in hits]))}
    out["reached"] = reached
    stops = sorted({r.get("stop_reason", "-") for r in reps})
    out["stop_reason"] = "/".join(stops)
    out["status"] = f"median of {len(reps)}: " + "/".join(sorted({r.get("status", "-") for r in reps}))
    return out


def table(runs, levels):
    head = ("| target faces | faces | elements | build s | setup s | first preview s | "
            + " | ".join(f"{lv:.0%} s" for lv in levels) + " | final error | stop | peak RSS MB | load before/after | status |")
    rows = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in runs:
        reached = r.get("reached") or {}
        cells = [str(r["size"]), str(r.get("faces", "-")), str(r.get("elements", "-")),
                 _f(r.get("build_seconds")), _f(r.get("setup_seconds")), _f(r.get("first_history_seconds"))]
        for lv in levels:
            hit = reached.get(f"{lv:g}")
            cells.append(_f(hit["seconds"]) if hit else ("not reached" if r.get("final_error") is not None else "-"))
        load = r.get("load_avg_1m")
        cells += [_f(r.get("final_error"), 4), r.get("stop_reason", "-"), _f(r.get("peak_rss_mb"), 0),
                  "-" if not load else f"{load[0]:.1f} / {load[1]:.1f}",
                  r.get("status", "-") + (f": {r['error']}" if r.get("error") else "")]
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="10000,50000,200000,1000000", help="target face counts")
    ap.add_argument("--method", default="auto", help="SolveOptions.method")
    ap.add_argument("--opt", default="", help="more SolveOptions, e.g. 'cache_memory_mb=3072,threads=2'")
    ap.add_argument("--reference", default="tight", help="'tight', a .npz path ({size} is replaced), or 'none'")
    ap.add_argument("--ref-opt", default=REF_OPTS, help="the tight reference's options over the run's")
    ap.add_argument("--reuse-reference", action="store_true", help="reuse an existing tight reference file")
    ap.add_argument("--levels", default=",".join(f"{x:g}" for x in LEVELS), help="mean error levels to time")
    ap.add_argument("--max-seconds", type=float, default=300.0, help="wall cap per child (and the solver's time_limit)")
    ap.add_argument("--ref-max-seconds", type=float, default=600.0, help="wall cap of a reference child")
    ap.add_argument("--max-rss-mb", type=float, default=8192.0, help="kill a child above this RSS")
    ap.add_argument("--snap", type=float, default=0.25, help="solver seconds between error evaluations")
    ap.add_argument("--repeats", type=int, default=1, help="timed runs per size (one reference); medians too")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--walls", default="rooms", choices=("rooms", "planes"))
    ap.add_argument("--sun", action="store_true")
    ap.add_argument("--out", default="benchmarks/out")
    ap.add_argument("--tag", default="")
    # internal: one size in a child process
    ap.add_argument("--child", choices=("run", "reference"), help=argparse.SUPPRESS)
    ap.add_argument("--size", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--child-out", help=argparse.SUPPRESS)
    ap.add_argument("--reference-file", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    args.levels = [float(x) for x in args.levels.split(",") if x]
    if args.child:
        return child(args)

    os.makedirs(args.out, exist_ok=True)
    command = "OPENBLAS_NUM_THREADS=1 python -m benchmarks.run_hierarchy " + " ".join(sys.argv[1:] if argv is None else argv)
    out = {"machine": machine(), "command": command, "args": {k: v for k, v in vars(args).items() if v is not None},
           "runs": [], "medians": []}
    path_json = os.path.join(args.out, f"hierarchy{args.tag}.json")
    for size in (int(s) for s in args.sizes.split(",")):
        ref_file, ref_rec = None, None
        if args.reference == "tight":
            ref_file = os.path.join(args.out, f"hierarchy_ref{size}{args.tag}.npz")
            if not (args.reuse_reference and os.path.exists(ref_file)):
                if os.path.exists(ref_file):
                    os.remove(ref_file)
                ref_rec = spawn(args, "reference", size, os.path.join(args.out, f".hierarchy_ref{size}.json"),
                                ref_file, args.ref_max_seconds)
                print(f"reference {size}: {ref_rec.get('status')} {ref_rec.get('stop_reason', '')} "
                      f"{ref_rec.get('wall_seconds', 0):.1f} s, {ref_rec.get('peak_rss_mb', 0):.0f} MB", flush=True)
            if not os.path.exists(ref_file):
                ref_file = None
        elif args.reference != "none":
            ref_file = args.reference.replace("{size}", str(size))
        reps = []
        for k in range(args.repeats):
            rec = spawn(args, "run", size, os.path.join(args.out, f".hierarchy_run{size}.json"), ref_file,
                        args.max_seconds)
            rec["reference"] = ref_rec if ref_rec is not None and k == 0 else ref_file
            rec["repeat"] = k
            if args.reference != "none" and ref_file is None and rec.get("status") == "finished":
                rec["status"] = "finished (no reference: the reference did not finish)"
            out["runs"].append(rec)
            reps.append(rec)
            print(f"{size}: {rec.get('status')} faces {rec.get('faces')} elements {rec.get('elements')} "
                  f"build {_f(rec.get('build_seconds'))} s setup {_f(rec.get('setup_seconds'))} s "
                  f"first {_f(rec.get('first_history_seconds'))} s reached {rec.get('reached')} "
                  f"final {_f(rec.get('final_error'), 4)} peak {rec.get('peak_rss_mb', 0):.0f} MB", flush=True)
            save(path_json, out)
        if len(reps) > 1:
            out["medians"].append(median_record(reps, args.levels))
            save(path_json, out)
        md = (f"# Furnished floor (`{command}`)\n\n"
              f"method `{args.method}`, options `{args.opt}`, reference `{args.reference}` "
              f"(`{args.ref_opt}`), load {out['machine']['load_avg_1m']:.2f} at the start\n\n"
              + table(out["runs"], sorted(args.levels, reverse=True))
              + (f"\nMedians of {args.repeats} runs:\n\n" + table(out["medians"], sorted(args.levels, reverse=True))
                 if out["medians"] else ""))
        with open(os.path.join(args.out, f"hierarchy{args.tag}.md"), "w") as f:
            f.write(md)
    return out


if __name__ == "__main__":
    main()

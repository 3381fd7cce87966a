"""Command line: one parser for ``python -m interleaved_radiosity`` and
``blender --command radiosity``.

    bake IN.blend --out OUT.blend [solver flags] [--report REPORT.json]
    demo [--out-dir DIR] [--cell-size M] [solver flags]

Exit status: 0 on success; 2 with one line on stderr for bad flags, unreadable
input, unwritable output, nothing to bake or no light. Outputs are written to a
temporary file and moved into place, so a failed run leaves no output file.
"""
from __future__ import annotations

import argparse
import math
import os
import sys

import bpy

from ..solver.options import METHODS, STORAGES
from ..solver.scene import SceneError
from .bake.pipeline import ProgressPrinter, atomic_write, collapse_warnings, run_bake, write_report
from .bake.settings import QUALITY_NAMES, BakeSettings
from .bridge import build
from .bridge.export import ExportError
from .bridge.writeback import WritebackError
from .show import views

EXIT_OK, EXIT_USAGE = 0, 2


class CLIError(Exception):
    """Exit 2 with this one-line message."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise CLIError(message)


def _positive_int(s):
    v = int(s)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {s}")
    return v


def _nonneg_int(s):
    v = int(s)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {s}")
    return v


def _positive_float(s):
    v = float(s)
    if not (v > 0) or math.isinf(v):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {s}")
    return v


def _nonneg_float(s):
    v = float(s)
    if not (v >= 0) or math.isnan(v):
        raise argparse.ArgumentTypeError(f"must be a number >= 0, got {s}")
    return v


def _add_solver_args(p, reference_default=False):
    d = BakeSettings()
    g = p.add_argument_group("solver")
    g.add_argument("--quality", type=str.upper, choices=QUALITY_NAMES, default=d.quality,
                   help="FULL (default): every corner gathered at its own point; DRAFT: faster and rougher, "
                        "the corners gathered only near other geometry, the rest smoothed")
    g.add_argument("--method", choices=METHODS, default=d.method)
    g.add_argument("--storage", choices=STORAGES, default=d.storage,
                   help="matrix: every pair's form factor; hierarchy: cluster links (large scenes); "
                        "auto (default): the hierarchy where the full matrix does not fit (about 55,000 elements)")
    g.add_argument("--shots-per-session", type=_positive_int, default=d.shots_per_session, metavar="S")
    g.add_argument("--gathers-per-session", type=_nonneg_int, default=d.gathers_per_session, metavar="G")
    g.add_argument("--max-steps", type=_nonneg_int, default=d.max_steps, metavar="N")
    g.add_argument("--tolerance", type=_nonneg_float, default=d.tolerance, metavar="X",
                   help="stop when unshot / emitted energy <= X")
    g.add_argument("--time-limit", type=_nonneg_float, default=0.0, metavar="SEC",
                   help="seconds of iteration (0 = none)")
    g.add_argument("--max-element-size", type=_nonneg_float, default=0.0, metavar="M",
                   help="longest element edge in scene units (0 = faces as they are)")
    g.add_argument("--split-large-faces", type=_nonneg_float, default=d.coarse_divisions, metavar="D",
                   help="split faces longer than the scene's diagonal / D (default %(default)s; 0 = off)")
    g.add_argument("--adaptive-levels", type=_nonneg_int, default=d.adaptive_levels, metavar="N",
                   help="adaptive meshing: refine where the light changes fast and solve again, N times "
                        "(0 = off)")
    g.add_argument("--adaptive-threshold", type=_positive_float, default=d.adaptive_threshold, metavar="X",
                   help="split elements whose relative step of incident light to a neighbour exceeds X")
    g.add_argument("--min-element-size", type=_nonneg_float, default=d.min_element_size, metavar="M",
                   help="adaptive splits stop at this edge length (scene units)")
    g.add_argument("--max-elements", type=_positive_int, default=d.max_elements, metavar="N",
                   help="adaptive element budget")
    g.add_argument("--memory-budget", dest="memory_budget_mb", type=_positive_float,
                   default=d.memory_budget_mb, metavar="MB",
                   help="refuse an exact solve that needs more memory than this (--reference then "
                        "falls back to the tight hierarchy)")
    g.add_argument("--receivers", type=str.upper, choices=("ALL", "SELECTED"), default=d.receivers,
                   help="SELECTED: only objects selected in the file get light; the rest cast shadows")
    g.add_argument("--two-sided", type=str.upper, choices=("AUTO", "ALWAYS", "NEVER"), default=d.two_sided,
                   help="AUTO: open surfaces (with boundary edges) two-sided, closed meshes one-sided")
    g.add_argument("--single-user", action="store_true",
                   help="objects sharing a mesh each get their own copy before writing")
    g.add_argument("--attribute", default=d.attribute, metavar="NAME")
    g.add_argument("--flat", action="store_true", help="one colour per element (default: smooth)")
    g.add_argument("--to-new-meshes", action="store_true",
                   help="write element-level copies into the 'Radiosity Bake' collection")
    if reference_default:
        g.add_argument("--no-reference", dest="reference", action="store_false",
                       help="skip the reference solution (no p-error history)")
    else:
        g.add_argument("--reference", action="store_true",
                       help="also compute a reference (the exact solve where it fits, else the hierarchy "
                            "at a tenfold tighter link tolerance); history entries carry the p-error")
    g.add_argument("--report", metavar="REPORT.json", help="write a JSON report")


def build_parser(prog="python -m interleaved_radiosity"):
    p = _Parser(prog=prog, description="Bake radiosity into colour attributes.")
    sub = p.add_subparsers(dest="command", metavar="{bake,demo}")
    sub.required = True
    b = sub.add_parser("bake", help="bake a .blend file")
    b.add_argument("input", metavar="IN.blend")
    b.add_argument("--out", required=True, metavar="OUT.blend")
    _add_solver_args(b)
    d = sub.add_parser("demo", help="bake the built-in Cornell box, render it, plot convergence")
    d.add_argument("--out-dir", default="out", metavar="DIR")
    d.add_argument("--cell-size", type=_positive_float, default=0.05, metavar="M",
                   help="grid size of the Cornell box quads in metres")
    d.add_argument("--resolution", type=_positive_int, default=400)
    d.add_argument("--samples", type=_positive_int, default=16, help="Cycles samples of the PNG render")
    d.add_argument("--no-render", action="store_true")
    _add_solver_args(d, reference_default=True)
    return p


def settings_from_args(a):
    s = BakeSettings(
        quality=a.quality, method=a.method, storage=a.storage, shots_per_session=a.shots_per_session,
        gathers_per_session=a.gathers_per_session, max_steps=a.max_steps,
        tolerance=a.tolerance, time_limit=a.time_limit, max_element_size=a.max_element_size,
        coarse_divisions=a.split_large_faces,
        attribute=a.attribute, smooth=not a.flat, to_new_meshes=a.to_new_meshes,
        reference=a.reference, memory_budget_mb=a.memory_budget_mb, receivers=a.receivers,
        two_sided=a.two_sided, single_user=a.single_user, adaptive_levels=a.adaptive_levels,
        adaptive_threshold=a.adaptive_threshold, min_element_size=a.min_element_size,
        max_elements=a.max_elements)
    if not s.attribute.strip():
        raise CLIError("--attribute must not be empty")
    try:
        s.validate()
    except ValueError as e:
        raise CLIError(str(e)) from None
    return s


def _writable_target(path, flag):
    d = os.path.dirname(os.path.abspath(path))
    if os.path.exists(d) and not os.path.isdir(d):
        raise CLIError(f"{flag} {path}: {d} is not a directory")
    if not os.path.isdir(d):
        raise CLIError(f"{flag} {path}: directory {d} does not exist")
    if not os.access(d, os.W_OK):
        raise CLIError(f"{flag} {path}: directory {d} is not writable")
    if os.path.isdir(path):
        raise CLIError(f"{flag} {path}: is a directory")


def _one_line(e):
    return " ".join(str(e).split()) or type(e).__name__


def _save_outputs(blend_path, report_path, report):
    """Write the .blend and the report to temporary files, then move both into place."""
    def save(tmp):
        bpy.ops.wm.save_as_mainfile(filepath=tmp, copy=True, check_existing=False)

    if report_path is None:
        atomic_write(blend_path, save, ".blend")
        return
    # Both or neither: the blend is moved into place only once the report is written.
    atomic_write(blend_path, lambda tmp: (save(tmp), write_report(report_path, report)), ".blend")


def _summary(report, out=None):
    out = sys.stdout if out is None else out       # the stream at call time (captured in tests)
    sc, r, t = report["scene"], report["result"], report["timings"]
    err = r.get("perror")
    kind = ((r.get("stats") or {}).get("reference") or {}).get("kind")
    err_s = (f"final p-error mean {err['all']['mean']:.3e} (against the {'tight hierarchy' if kind == 'hierarchy' else 'exact solve'})"
             if err else "final p-error n/a (no --reference)")
    unshot = r.get("final_unshot")
    tol = r.get("tolerance")
    tol_s = "" if tol is None else f" of tolerance {tol:.0e}"
    print(f"elements {sc['elements']}, triangles {sc['triangles']}, objects {sc['objects']}; "
          f"time {t['total']:.2f} s ({r['stop_reason']} after {r['steps']} steps, unshot "
          f"{unshot if unshot is None else format(unshot, '.2e')}{tol_s}); {err_s}", file=out, flush=True)
    stats = r.get("stats") or {}
    links = stats.get("links")
    solver = ("full matrix" if stats.get("storage") != "hierarchy" else
              f"hierarchy ({links['cluster_links']:,} cluster links, {links['element_links']:,} element links, "
              f"{links['bytes'] / 2**20:,.0f} MB)")
    gathered = stats.get("corner_points_gathered")
    corners = ("" if gathered is None else
               f"; corners gathered at their point: {gathered:,} of {stats['corner_points']:,}")
    quality = report["settings"].get("quality", "FULL").lower()
    print(f"quality: {quality}; solver: {solver}{corners}; form factors: {report['kernels']['status']}",
          file=out, flush=True)
    for w in collapse_warnings(sc["warnings"]):    # repeats as one line with a count; the report has all
        print(f"warning: {w}", file=sys.stderr)


def cmd_bake(a):
    settings = settings_from_args(a)
    src = os.path.abspath(a.input)
    if not os.path.isfile(src):
        raise CLIError(f"cannot read {a.input}: no such file")
    if not os.access(src, os.R_OK):
        raise CLIError(f"cannot read {a.input}: permission denied")
    _writable_target(a.out, "--out")
    if a.report:
        _writable_target(a.report, "--report")
    try:
        bpy.ops.wm.open_mainfile(filepath=src, load_ui=False)
    except Exception as e:   # RuntimeError from Blender: not a .blend, corrupt, ...
        raise CLIError(f"cannot read {a.input}: {_one_line(e)}") from None
    try:
        outcome = run_bake(settings, callback=ProgressPrinter(stream=sys.stdout))
    except (ExportError, WritebackError, SceneError, ValueError) as e:
        raise CLIError(f"{a.input}: {_one_line(e)}") from None
    except MemoryError:
        raise CLIError(f"{a.input}: out of memory (lower --memory-budget or raise --max-element-size)") from None
    try:
        _save_outputs(a.out, a.report, outcome.report)
    except Exception as e:
        raise CLIError(f"cannot write {a.out}: {_one_line(e)}") from None
    _summary(outcome.report)
    return EXIT_OK


def cmd_demo(a):
    settings = settings_from_args(a)
    out_dir = os.path.abspath(a.out_dir)
    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as e:
        raise CLIError(f"--out-dir {a.out_dir}: {_one_line(e)}") from None
    if not os.access(out_dir, os.W_OK):
        raise CLIError(f"--out-dir {a.out_dir}: not writable")
    if not (a.cell_size > 0):
        raise CLIError("--cell-size must be > 0")
    build.new_cornell_scene(a.cell_size)
    try:
        outcome = run_bake(settings, callback=ProgressPrinter(stream=sys.stdout))
    except (ExportError, WritebackError, SceneError, ValueError) as e:
        raise CLIError(f"demo: {_one_line(e)}") from None
    report = outcome.report
    blend = os.path.join(out_dir, "cornell_box.blend")
    atomic_write(blend, lambda tmp: bpy.ops.wm.save_as_mainfile(filepath=tmp, copy=True, check_existing=False),
                 ".blend")
    written = [blend]
    if not a.no_render:
        png = os.path.join(out_dir, "cornell_box.png")
        atomic_write(png, lambda tmp: views.render_attribute(tmp, settings.attribute, a.resolution, a.samples),
                     ".png")
        written.append(png)
    plot = os.path.join(out_dir, "convergence.png")
    atomic_write(plot, lambda tmp: views.convergence_plot(
        tmp, report["history"], f"Cornell box, {settings.method}, {report['scene']['elements']} elements"),
        ".png")
    written.append(plot)
    rep = a.report or os.path.join(out_dir, "report.json")
    write_report(rep, report)
    written.append(rep)
    _summary(report)
    print("wrote " + ", ".join(os.path.relpath(p) for p in written))
    return EXIT_OK


def main(argv=None, prog="python -m interleaved_radiosity"):
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        a = build_parser(prog).parse_args(argv)
        return cmd_bake(a) if a.command == "bake" else cmd_demo(a)
    except CLIError as e:
        print(f"radiosity: error: {e}", file=sys.stderr, flush=True)
        return EXIT_USAGE


def blender_command(argv):
    """Entry for ``blender --command radiosity ...`` (bpy.utils.register_cli_command)."""
    return main(argv, prog="blender --command radiosity")

"""One bake, start to end: prepare (export) -> solve -> finish (write back, record, report).

Every bake path goes through `prepare` and `finish`: the blocking operator, the
CLI and subset bakes via `run_bake` (prepare + Solver.advance + finish), the live
modal bake (live.py) via prepare + time slices + finish.
"""
from __future__ import annotations

import json
import math
import os
import re
import sys
import time
import uuid
from dataclasses import asdict, dataclass, field

import bpy

from ...solver.adaptive import solve_adaptive
from ...solver.options import SolveOptions
from ...solver.scene import SceneError
from ...solver.solve import Solver
from ...solver.transport import kernels
from ..bridge import export as export_mod
from ..bridge import writeback
from ..bridge.records import GENERATED, record_bake, record_written
from .settings import BakeSettings

REPORT_SCHEMA = 1


class BakeCancelled(writeback.WritebackError):
    """The callback asked to stop: nothing was written (a WritebackError so that
    callers that already catch it report it instead of crashing)."""


# What a bake can raise for bad input or resources: reported, never a traceback.
BAKE_ERRORS = (export_mod.ExportError, writeback.WritebackError, SceneError, ValueError, OSError, MemoryError)


@dataclass
class BakeOutcome:
    report: dict
    result: object
    export: object
    written: list = field(default_factory=list)
    warnings: list = field(default_factory=list)


class ProgressPrinter:
    """Progress callback: one line at most every `every` seconds (background mode)."""

    def __init__(self, stream=sys.stdout, every=1.0, enabled=True):
        self.stream, self.every, self.enabled = stream, every, enabled
        self._last = -math.inf

    def __call__(self, p):
        if not self.enabled:
            return False
        now = time.perf_counter()
        if now - self._last >= self.every:
            self._last = now
            print(f"radiosity: step {p.step} ({p.kind}) unshot {p.unshot:.3e} at {p.seconds:.1f} s",
                  file=self.stream, flush=True)
        return False

    def corners(self, done, total):
        """The final gather's progress (Solver.result's on_block): at most a line
        every `every` seconds, and the last block's."""
        now = time.perf_counter()
        if self.enabled and total and (now - self._last >= self.every or done == total):
            self._last = now
            print(f"radiosity: final gather at the corners, {done:,} of {total:,}", file=self.stream, flush=True)
        return False


def _finite(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if hasattr(x, "tolist"):
        return _finite(x.tolist())
    return x


def leave_edit_mode():
    """Leave Edit Mode (edits are flushed to the mesh, not lost) on every object in it.

    Write-back goes to the object's mesh; while in Edit Mode Blender keeps the
    edits elsewhere (BMesh) and would overwrite the mesh, dropping the new
    attribute, on leaving. Returns the names of the objects that were in Edit Mode."""
    vl = bpy.context.view_layer
    editing = [o for o in vl.objects if o.mode == "EDIT"]
    if not editing:
        return []
    active = vl.objects.active
    try:
        vl.objects.active = editing[0]
        bpy.ops.object.mode_set(mode="OBJECT")
    except (RuntimeError, ReferenceError) as e:
        raise export_mod.ExportError(f"cannot leave Edit Mode on {editing[0].name!r} ({e}): "
                                     "leave Edit Mode and bake again") from None
    finally:
        if active is not None and active.name in vl.objects:
            vl.objects.active = active
    still = [o.name for o in editing if o.mode == "EDIT"]
    if still:
        raise export_mod.ExportError(f"objects {', '.join(still)} are still in Edit Mode: "
                                     "leave Edit Mode and bake again")
    return [o.name for o in editing]


def _single_user_plan(ex, planned):
    """Objects that get their own mesh copy.

    When every user of a shared mesh is written, the first keeps the original
    mesh and the others get copies. When some users are not written (hidden,
    not receivers, instances' sources), every written one gets a copy and the
    others keep the original mesh untouched."""
    out = []
    for mesh, users in ex.shared.items():
        written = [p.object_name for p in planned if p.object_name in users]   # export order
        out += written[1:] if len(written) == len(users) else written
    return sorted(out)


def _shared_written(ex):
    """Shared meshes that will be written: after the subset filter, a mesh all of
    whose users are outside the subset is not written, so it cannot be wrong."""
    writing = {om.mesh_name for om in ex.objects if om.writable}
    return {m: users for m, users in ex.shared.items() if m in writing}


@dataclass
class Prepared:
    """Everything between export and write-back: what both bake paths share."""
    settings: BakeSettings
    options: SolveOptions
    export: object
    left_edit: list
    t0: float
    t_export: float
    solver: object = None          # solver.solve.Solver; None for adaptive (one solve per level)
    record: dict = field(default_factory=dict)   # records.record_bake keywords


def prepare(settings: BakeSettings, depsgraph=None, write_only=None, record=None,
            build_solver=True) -> Prepared:
    """Validate, leave Edit Mode, export, apply the subset, refuse linked duplicates
    and build the solver (elements, BVH, form factors: the long blocking stage;
    `build_solver=False` leaves that to make_solver(), e.g. on another thread).
    Raises ExportError / SceneError / ValueError with the scene as it was."""

    t0 = time.perf_counter()
    settings.validate()
    options = settings.solve_options()
    left_edit = leave_edit_mode()
    if left_edit or depsgraph is None:
        depsgraph = bpy.context.evaluated_depsgraph_get()   # sees the flushed edits
    ex = export_mod.export_scene(depsgraph, receivers=settings.receivers, two_sided=settings.two_sided)
    if write_only is not None:
        # Subset bake (operators/bake_record.py): every object takes part in the
        # light transport, only the named ones are written; the rest keep their bake.
        for om in ex.objects:
            if om.writable and om.name not in write_only:
                om.writable, om.reason = False, "not in the baked subset (keeps its previous bake)"
    shared = _shared_written(ex)
    if shared and not settings.to_new_meshes and not settings.single_user:
        desc = "; ".join(f"mesh {m!r} is shared by {', '.join(repr(o) for o in objs)}"
                         for m, objs in sorted(shared.items()))
        raise export_mod.ExportError(
            f"Linked duplicates: {desc}; they are lit differently but a mesh holds one attribute: "
            "turn on Single User to give each its own mesh, or Bake to New Meshes "
            "(CLI: --single-user, --to-new-meshes)")
    ex.shared = shared
    t_export = time.perf_counter() - t0
    prep = Prepared(settings, options, ex, left_edit, t0, t_export, None, dict(record or {}))
    if build_solver and settings.adaptive_levels <= 0:
        prep.solver = make_solver(prep)
    return prep


def make_solver(prep: Prepared, defer: bool = False):
    """The solver of a prepared bake: numpy and Embree only, no bpy, so it may run
    on a worker thread while Blender's UI stays responsive. `defer`: stop after
    the preview (Solver.build() does the rest)."""
    return Solver(prep.export.arrays, prep.options, defer=defer)


def solve_blocking(prep: Prepared, callback=None):
    """Run the prepared solve to its end (adaptive: every level) and return its Result."""
    s = prep.settings
    if prep.solver is None:
        return solve_adaptive(prep.export.arrays, prep.options, int(s.adaptive_levels),
                              float(s.adaptive_threshold), float(s.min_element_size),
                              int(s.max_elements), callback)
    prep.solver.advance(callback=callback)
    # a callback with a `corners` method (ProgressPrinter) also hears the final gather
    return prep.solver.result(corners=prep.solver.stop_reason != "cancelled",
                              on_block=getattr(callback, "corners", None))


def _write(prep: Prepared, result, defer=None):
    """The transactional write-back. `defer(planned, attribute)` takes the objects
    in Edit Mode at this moment (the live bake: they entered it mid-bake)."""
    s, ex = prep.settings, prep.export
    if s.to_new_meshes:
        plans = writeback.plan_new_meshes(ex, result, s.smooth)
        return writeback.apply_new_meshes(plans, s.attribute), [], [], []
    planned, skipped = writeback.plan_corner_colours(ex, result, s.smooth)
    single = _single_user_plan(ex, planned) if s.single_user else []
    later = []
    if defer is not None:
        later = [p for p in planned if getattr(bpy.data.objects.get(p.object_name), "mode", "") == "EDIT"]
        planned = [p for p in planned if p not in later]
    written = writeback.apply_corner_colours(planned, s.attribute, set(single))
    if single:
        # The export's map follows the objects to their own meshes, so every later
        # write from it (error views, light only) finds the mesh it checks for.
        for om in ex.objects:
            if om.name in single:
                om.mesh_name = bpy.data.objects[om.name].data.name
    if later:
        defer(later, s.attribute)
    return written, skipped, single, [p.object_name for p in later]


def _record_for_clear(written, settings):
    """Mark what this bake wrote (every path: operator, live, CLI), so Clear removes
    exactly that and the shipping tools find the bake in a reopened file."""

    for name in written:
        ob = bpy.data.objects.get(name)
        if ob is not None and ob.type == "MESH":
            record_written(ob.data, settings.attribute)
            if settings.to_new_meshes:
                ob[GENERATED] = True


def finish(prep: Prepared, result, defer=None) -> BakeOutcome:
    """Write back (a transaction), make single-user, record the bake on the written
    objects (records.py), collect the warnings and build the report. A cancelled
    result is written as it is (the live bake's Stop keeps the partial result);
    run_bake refuses one before calling this."""
    s = prep.settings
    t1 = time.perf_counter()
    written, skipped, single, deferred = _write(prep, result, defer)
    _record_for_clear(written, s)
    t_write = time.perf_counter() - t1
    notes = [f"left Edit Mode on {', '.join(prep.left_edit)} (edits kept)"] if prep.left_edit else []
    if single:
        notes.append(f"made single-user (own copy of the mesh): {', '.join(single)}")
    notes += [f"not written yet (in Edit Mode): {n}" for n in deferred]
    short = _not_converged(prep.options, result)
    if short:
        notes.append(short)
    # The solver's warnings start with the export's (SceneArrays.warnings carries
    # them, for callers of the solver alone): each once, in order.
    warnings = list(dict.fromkeys(list(prep.export.warnings) + [f"not written: {x}" for x in skipped]
                                  + list(getattr(result, "warnings", [])) + notes))
    record = record_bake(written, s, result, **prep.record)
    report = _report(prep, result, written, single, warnings, t_write)
    report["baked"] = {n: record for n in written}
    return BakeOutcome(_finite(report), result, prep.export, written, warnings)


def _not_converged(options, result):
    """How close a bake that stopped early got, in one line (None when it converged
    or was stopped on purpose)."""
    why = {"max_steps": f"the step limit ({options.max_steps:,} steps)",
           "time_limit": f"the time limit ({options.time_limit:g} s)"}.get(result.stop_reason)
    if why is None:
        return None
    unshot = result.history[-1]["unshot"] if result.history else float("nan")
    return (f"not converged: stopped at {why} with {unshot:.2e} of the emitted energy still unshot "
            f"(tolerance {options.tolerance:.0e}); raise the limit or the tolerance, or use a larger element size")


def _report(prep, result, written, single, warnings, t_write):
    ex, t_export = prep.export, prep.t_export
    st = dict(result.timings)
    timings = {
        "export": t_export,
        "elements": st.get("elements"),
        "bvh": st.get("bvh"),
        "form_factors": st.get("form_factors"),
        "links": st.get("links"),
        "enclosed": st.get("enclosed"),
        "direct_light": st.get("direct_light"),
        "preview": st.get("preview"),
        "iterations": st.get("iterations"),
        "corners": st.get("corners"),
        "reference": st.get("reference"),
        "solve": st.get("total"),
        "writeback": t_write,
        "total": time.perf_counter() - prep.t0,
    }
    history = []
    for h in result.history:
        row = {"step": int(h["step"]), "kind": h["kind"],
               "seconds": t_export + float(h["seconds"]), "unshot": float(h["unshot"])}
        if h.get("perror") is not None:
            row["perror"] = h["perror"]
            row["reference"] = h.get("reference")
        history.append(row)
    return {
        "schema": REPORT_SCHEMA,
        "scene": {
            **ex.stats,
            "elements": int(result.elements.n),
            "degenerate_triangles": ex.degenerate + int(result.stats.get("degenerate_triangles", 0)),
            "nonfinite_triangles": int(getattr(ex, "nonfinite", 0)),
            # objects whose modifiers changed the topology, written on their own corners:
            # corners that lost their counterpart (merged away) and took the nearest value
            "modifier_corners": {om.name: {"corners": om.corners.corners,
                                           "nearest": om.corners.nearest}
                                 for om in ex.objects if om.corners is not None and om.name in written},
            "written": written,
            "single_user": single,
            "left_edit_mode": prep.left_edit,
            "warnings": warnings,
        },
        "settings": asdict(prep.settings),
        "solver_options": prep.options.as_dict(),
        "kernels": {"compiled": kernels.AVAILABLE, "status": kernels.status(), "reason": kernels.REASON},
        "result": {
            "stop_reason": result.stop_reason,
            "steps": int(history[-1]["step"]) if history else 0,
            "final_unshot": history[-1]["unshot"] if history else None,
            "tolerance": prep.options.tolerance,
            "converged": result.stop_reason == "converged",
            "perror": result.perror,
            "stats": dict(result.stats),
        },
        "timings": timings,
        "history": history,
    }


def run_bake(settings: BakeSettings, depsgraph=None, callback=None, write_only=None,
             record=None) -> BakeOutcome:
    """Bake the active scene, blocking: prepare -> solve -> finish. Raises ExportError /
    WritebackError (BakeCancelled) / SceneError / ValueError; on any of them the
    scene is as it was (apart from leaving Edit Mode, which keeps the edits)."""
    prep = prepare(settings, depsgraph, write_only, record)
    result = solve_blocking(prep, callback)
    if result.stop_reason == "cancelled":
        steps = result.history[-1]["step"] if result.history else 0
        raise BakeCancelled(f"bake cancelled at step {steps}: nothing written")
    return finish(prep, result)


def atomic_write(path, write, suffix=""):
    """Call write(tmp_path) with a fresh (not yet existing) path beside `path`,
    then move it onto `path`; on failure no file is left behind."""
    path = os.path.abspath(path)
    d, base = os.path.split(path)
    tmp = os.path.join(d, f".{base}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}{suffix}")
    try:
        write(tmp)
        if not os.path.exists(tmp):
            raise OSError(f"could not write {path}")
        os.replace(tmp, path)
    except BaseException:
        for junk in (tmp, tmp + "1"):       # Blender's .blend1 backup, should it appear
            if os.path.exists(junk):
                os.unlink(junk)
        raise


def write_report(path, report):
    def w(tmp):
        with open(tmp, "w") as f:
            json.dump(report, f, indent=1)
            f.write("\n")
    atomic_write(path, w, ".json")


_NAMES = re.compile(r"'[^']*'|\"[^\"]*\"|\([^()]*\)|-?\d[\d.,e+-]*")


def collapse_warnings(warnings, keep=1):
    """The Info editor's lines for `warnings`: warnings that differ only in quoted
    names and numbers (one per texture-averaged material, say) become the first
    `keep` of them and one summary line with the count; the report keeps them all."""
    groups = {}
    for w in warnings:
        groups.setdefault(_NAMES.sub("#", w), []).append(w)
    out = []
    for ws in groups.values():
        out += ws[:keep]
        if len(ws) > keep:
            out.append(f"Radiosity: {len(ws) - keep} more warning(s) like the one above")
    return out

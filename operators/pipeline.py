"""One bake, start to end: prepare (export) -> solve -> finish (write back, record, report).

Every bake path goes through `prepare` and `finish`: the blocking operator, the
CLI and subset bakes via `run_bake` (prepare + Solver.advance + finish), the live
modal bake (operators/live.py) via prepare + time slices + finish.
"""
from __future__ import annotations

import json
import math
import os
import sys
import time
import uuid
from dataclasses import asdict, dataclass, field

from ..solver.options import SolveOptions
from . import export as export_mod
from . import writeback

REPORT_SCHEMA = 1


@dataclass
class BakeSettings:
    method: str = "interleaved"
    shots_per_session: int = 100
    gathers_per_session: int = 25
    max_steps: int = 200_000
    tolerance: float = 1e-4
    time_limit: float = 0.0            # seconds, 0 = none
    max_element_size: float = 0.0      # scene units, 0 = no subdivision
    attribute: str = "Radiosity"
    smooth: bool = True
    to_new_meshes: bool = False
    reference: bool = False
    threads: int = 2
    memory_budget_mb: float = 8192.0   # refuse an exact solve / reference that needs more
    receivers: str = "ALL"             # ALL | SELECTED (others: shadow casters only)
    two_sided: str = "AUTO"            # AUTO (open surfaces) | ALWAYS | NEVER; emitters always
    single_user: bool = False          # linked duplicates: give each written object its own mesh
    adaptive_levels: int = 0           # solver.adaptive refinements after the first solve, 0 = off
    adaptive_threshold: float = 0.2    # split where the relative step of incident light exceeds this
    min_element_size: float = 0.0      # scene units: adaptive splits stop above this edge length
    max_elements: int = 20_000         # adaptive element budget (highest contrast split first)

    def solve_options(self) -> SolveOptions:
        return SolveOptions(
            method=self.method,
            shots_per_session=int(self.shots_per_session),
            gathers_per_session=int(self.gathers_per_session),
            max_steps=int(self.max_steps),
            tolerance=float(self.tolerance),
            time_limit=float(self.time_limit) if self.time_limit > 0 else math.inf,
            max_element_size=float(self.max_element_size) if self.max_element_size > 0 else math.inf,
            reference=bool(self.reference),
            threads=int(self.threads),
            memory_budget_mb=float(self.memory_budget_mb),
        ).validate()

    def validate(self) -> "BakeSettings":
        """Raise ValueError naming the first bad setting."""
        from .export import RECEIVERS, TWO_SIDED
        self.solve_options()
        if self.receivers not in RECEIVERS:
            raise ValueError(f"receivers must be one of {', '.join(RECEIVERS)}, got {self.receivers!r}")
        if self.two_sided not in TWO_SIDED:
            raise ValueError(f"two_sided must be one of {', '.join(TWO_SIDED)}, got {self.two_sided!r}")
        if not str(self.attribute).strip():
            raise ValueError("attribute name must not be empty")
        if int(self.adaptive_levels) != self.adaptive_levels or self.adaptive_levels < 0:
            raise ValueError(f"adaptive_levels must be an integer >= 0, got {self.adaptive_levels!r}")
        if not (0 < self.adaptive_threshold < math.inf):
            raise ValueError(f"adaptive_threshold must be a finite number > 0, got {self.adaptive_threshold!r}")
        if not (0 <= self.min_element_size < math.inf):
            raise ValueError(f"min_element_size must be a finite number >= 0, got {self.min_element_size!r}")
        if int(self.max_elements) != self.max_elements or self.max_elements < 1:
            raise ValueError(f"max_elements must be an integer >= 1, got {self.max_elements!r}")
        return self


class BakeCancelled(writeback.WritebackError):
    """The callback asked to stop: nothing was written (a WritebackError so that
    callers that already catch it report it instead of crashing)."""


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
    import bpy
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
    record: dict = field(default_factory=dict)   # bake_record.record_bake keywords


def prepare(settings: BakeSettings, depsgraph=None, write_only=None, record=None,
            build_solver=True) -> Prepared:
    """Validate, leave Edit Mode, export, apply the subset, refuse linked duplicates
    and build the solver (elements, BVH, form factors: the long blocking stage;
    `build_solver=False` leaves that to make_solver(), e.g. on another thread).
    Raises ExportError / SceneError / ValueError with the scene as it was."""
    import bpy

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
            f"linked duplicates: {desc}; they are lit differently but a mesh holds one attribute: "
            "bake with single_user=True (--single-user) to give each its own mesh, or bake to new meshes")
    ex.shared = shared
    t_export = time.perf_counter() - t0
    prep = Prepared(settings, options, ex, left_edit, t0, t_export, None, dict(record or {}))
    if build_solver and settings.adaptive_levels <= 0:
        prep.solver = make_solver(prep)
    return prep


def make_solver(prep: Prepared):
    """The solver of a prepared bake: numpy and Embree only, no bpy, so it may run
    on a worker thread while Blender's UI stays responsive."""
    from ..solver.solve import Solver    # imported late: the solver may be absent at register time
    return Solver(prep.export.arrays, prep.options)


def solve_blocking(prep: Prepared, callback=None):
    """Run the prepared solve to its end (adaptive: every level) and return its Result."""
    s = prep.settings
    if prep.solver is None:
        from ..solver.adaptive import solve_adaptive
        return solve_adaptive(prep.export.arrays, prep.options, int(s.adaptive_levels),
                              float(s.adaptive_threshold), float(s.min_element_size),
                              int(s.max_elements), callback)
    prep.solver.advance(callback=callback)
    return prep.solver.result()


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
        import bpy
        later = [p for p in planned if getattr(bpy.data.objects.get(p.object_name), "mode", "") == "EDIT"]
        planned = [p for p in planned if p not in later]
    written = writeback.apply_corner_colours(planned, s.attribute, set(single))
    if single:
        # The export's map follows the objects to their own meshes, so every later
        # write from it (error views, light only) finds the mesh it checks for.
        import bpy
        for om in ex.objects:
            if om.name in single:
                om.mesh_name = bpy.data.objects[om.name].data.name
    if later:
        defer(later, s.attribute)
    return written, skipped, single, [p.object_name for p in later]


def _record_for_clear(written, settings):
    """Mark what this bake wrote (every path: operator, live, CLI), so Clear removes
    exactly that and the shipping tools find the bake in a reopened file."""
    import bpy

    from .clear import record_written
    for name in written:
        ob = bpy.data.objects.get(name)
        if ob is not None and ob.type == "MESH":
            record_written(ob.data, settings.attribute)
            if settings.to_new_meshes:
                ob["radiosity_generated"] = True


def finish(prep: Prepared, result, defer=None) -> BakeOutcome:
    """Write back (a transaction), make single-user, record the bake on the written
    objects (bake_record), collect the warnings and build the report. A cancelled
    result is written as it is (the live bake's Stop keeps the partial result);
    run_bake refuses one before calling this."""
    from . import bake_record
    s = prep.settings
    t1 = time.perf_counter()
    written, skipped, single, deferred = _write(prep, result, defer)
    _record_for_clear(written, s)
    t_write = time.perf_counter() - t1
    notes = [f"left Edit Mode on {', '.join(prep.left_edit)} (edits kept)"] if prep.left_edit else []
    if single:
        notes.append(f"made single-user (own copy of the mesh): {', '.join(single)}")
    notes += [f"not written yet (in Edit Mode): {n}" for n in deferred]
    warnings = (list(prep.export.warnings) + [f"not written: {x}" for x in skipped]
                + list(getattr(result, "warnings", [])) + notes)
    record = bake_record.record_bake(written, s, result, **prep.record)
    report = _report(prep, result, written, single, warnings, t_write)
    report["baked"] = {n: record for n in written}
    return BakeOutcome(_finite(report), result, prep.export, written, warnings)


def _report(prep, result, written, single, warnings, t_write):
    ex, t_export = prep.export, prep.t_export
    st = dict(result.timings)
    timings = {
        "export": t_export,
        "elements": st.get("elements"),
        "bvh": st.get("bvh"),
        "form_factors": st.get("form_factors"),
        "direct_light": st.get("direct_light"),
        "iterations": st.get("iterations"),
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
        history.append(row)
    return {
        "schema": REPORT_SCHEMA,
        "scene": {
            **ex.stats,
            "elements": int(result.elements.n),
            "degenerate_triangles": ex.degenerate + int(result.stats.get("degenerate_triangles", 0)),
            "written": written,
            "single_user": single,
            "left_edit_mode": prep.left_edit,
            "warnings": warnings,
        },
        "settings": asdict(prep.settings),
        "solver_options": prep.options.as_dict(),
        "result": {
            "stop_reason": result.stop_reason,
            "steps": int(history[-1]["step"]) if history else 0,
            "final_unshot": history[-1]["unshot"] if history else None,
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

"""A bake in progress, driven in time slices: export -> Solver -> partial writes -> final write.

The modal operator (bake.py) calls `step()` from a timer; the blocking path
calls `run()`. Both end in `finish()`, which writes the final colours, records
what was written (clear.py removes exactly that) and keeps the last result in
`SESSIONS` for the error views. Solver state lives here, in Python, never in
Blender properties (DESIGN.md section 6); only settings and statistics do.
"""
from __future__ import annotations

import inspect
import math
import time
from dataclasses import dataclass, field

import bpy
import numpy as np

from . import export as export_mod
from . import writeback
from .clear import record_written

WRITE_EVERY = 0.5        # seconds between live colour writes: writing costs, the eye needs ~2 Hz
SLICE = 0.1              # seconds of solver work per timer tick: keeps the UI responsive


@dataclass
class Run:
    """One bake's trace for the convergence plot (one line per run)."""
    label: str
    steps: list = field(default_factory=list)
    seconds: list = field(default_factory=list)
    unshot: list = field(default_factory=list)
    estimated: list = field(default_factory=list)   # area-weighted mean estimated |p|
    perror: list = field(default_factory=list)      # true mean |p| (None without reference)


@dataclass
class Session:
    """What the views need from the last bake of one scene."""
    export: object = None
    result: object = None
    settings: object = None
    reference: np.ndarray | None = None   # exact B* of the same elements (reference.py)
    runs: list = field(default_factory=list)


SESSIONS: dict = {}      # scene name -> Session
ACTIVE: dict = {}        # scene name -> LiveBake running modally (Stop finds it here)
MAX_RUNS = 8             # convergence plot keeps the last few runs


def session(scene) -> Session:
    return SESSIONS.setdefault(scene.name, Session())


def edit_mode_objects(scene):
    return [o.name for o in scene.objects if o.type == "MESH" and o.mode == "EDIT"]


def export_kwargs(settings):
    """The exporter options pipeline.run_bake passes too (those the exporter has)."""
    params = inspect.signature(export_mod.export_scene).parameters
    return {k: getattr(settings, k) for k in ("receivers", "two_sided")
            if k in params and hasattr(settings, k)}


def mean_estimated(result):
    from ..solver.error import estimated_perror
    el = result.elements
    est = estimated_perror(result.radiosity, result.unshot, el.area, el.reflectance)
    return float((el.area / el.area.sum()) @ est.mean(1))


class LiveBake:
    def __init__(self, context, settings, printer=None):
        self.scene = context.scene
        self.settings = settings
        self.printer = printer        # callable(str) for background progress lines
        self.t0 = time.perf_counter()
        self.export = None
        self.solver = None
        self.last_write = -math.inf
        self.written = []
        self.warnings = []
        self.stop_requested = False   # set by Esc or radiosity.stop; honoured at the next tick
        self.deferred = []            # object names in Edit Mode at a write: written on leaving
        self.run = Run(f"{settings.method}"
                       + (f" S={settings.shots_per_session} G={settings.gathers_per_session}"
                          if settings.method == "interleaved" else ""))

    # ------------------------------------------------------------- stages
    def start(self, depsgraph):
        """Export and build the solver (elements, BVH, form factors): the one long
        blocking stage; the solver cannot be sliced before its matrix exists.
        Same checks as pipeline.run_bake (the blocking path)."""
        from ..solver.solve import Solver
        s = self.settings
        s.validate()
        self.export = ex = export_mod.export_scene(depsgraph, **export_kwargs(s))
        if getattr(ex, "shared", None) and not s.to_new_meshes and not getattr(s, "single_user", False):
            desc = "; ".join(f"mesh {m!r} is shared by {', '.join(map(repr, objs))}"
                             for m, objs in sorted(ex.shared.items()))
            raise export_mod.ExportError(f"linked duplicates: {desc}; bake with Single User "
                                         "or to new meshes")
        self.t_export = time.perf_counter() - self.t0
        self.solver = Solver(ex.arrays, s.solve_options())
        self.update_stats(self.solver.result())

    def step(self, seconds=SLICE):
        """Advance one slice; write colours at a bounded rate. True when done."""
        done = self.solver.advance(seconds)
        now = time.perf_counter()
        if not done and now - self.last_write >= WRITE_EVERY:
            # Solver.result() copies and bounds the error (a dense matvec): only when writing
            self.last_write = now
            res = self.solver.result()
            self.update_stats(res)
            self.write(res, final=False)
        elif not done:
            self.update_stats(None)
        return done

    def run_blocking(self, depsgraph, every=1.0):
        self.start(depsgraph)
        while not self.step(every):
            pass

    def cancel(self):
        if self.solver is not None:
            self.solver.cancel()

    def finish(self):
        res = self.solver.result()
        self.update_stats(res)
        self.write(res, final=True)
        ses = session(self.scene)
        ses.export, ses.result, ses.settings = self.export, res, self.settings
        ses.reference = res.reference
        ses.runs = (ses.runs + [self.run])[-MAX_RUNS:]
        self.warnings = (list(self.export.warnings) + list(res.warnings)
                         + [f"not written yet (in Edit Mode): {n}" for n in self.deferred])
        return res

    # ------------------------------------------------------------- writing
    def write(self, res, final):
        s = self.settings
        if s.to_new_meshes:
            if not final:
                return        # new meshes are rebuilt whole: only once, at the end
            plans = writeback.plan_new_meshes(self.export, res, s.smooth)
            self.written = writeback.apply_new_meshes(plans, s.attribute)
            for name in self.written:
                ob = bpy.data.objects.get(name)
                if ob is not None:
                    ob["radiosity_generated"] = True
                    record_written(ob.data, s.attribute)
            return
        planned, skipped = writeback.plan_corner_colours(self.export, res, s.smooth)
        single = set()
        if getattr(s, "single_user", False) and getattr(self.export, "shared", None):
            if not final:
                return        # linked duplicates get their mesh copies once, at the end
            from .pipeline import _single_user_plan
            single = set(_single_user_plan(self.export, planned))
        ready, later = [], []
        for p in planned:
            ob = bpy.data.objects.get(p.object_name)
            (later if ob is not None and ob.mode == "EDIT" else ready).append(p)
        if ready:
            writeback.apply_corner_colours(ready, s.attribute, single)
            for p in ready:
                record_written(bpy.data.objects[p.object_name].data, s.attribute)
        if final:
            self.written = [p.object_name for p in ready]
            self.deferred = [p.object_name for p in later]
            if later:
                defer_write(later, s.attribute)
            self.skipped = skipped

    # ------------------------------------------------------------- statistics
    def update_stats(self, res=None):
        """From a Result, or (res None, between writes) from the solver's live state:
        O(n), no copies."""
        st = getattr(self.scene, "radiosity_stats", None)
        sv = self.solver
        unshot = float(sv.state.unshot_fraction())
        if res is None:
            from ..solver.error import estimated_perror
            el = sv.elements
            stats = {"elements": el.n, "triangles": int(len(el.input_triangles)), "steps": sv.step,
                     "shots": sv.state.shots, "gathers": sv.state.gathers,
                     "rays": sv.visibility.rays_cast}
            est_el = estimated_perror(sv.state.B, sv.state.U, el.area, el.reflectance)
            est = float((el.area / el.area.sum()) @ est_el.mean(1))
            pe, stop = None, sv.stop_reason or "running"
            h = sv.history[-1] if sv.history else {}
            if h.get("perror") and h.get("step") == sv.step:
                pe = h["perror"]["all"]["mean"]
        else:
            stats, stop = res.stats, res.stop_reason
            est = mean_estimated(res)
            pe = res.perror["all"]["mean"] if res.perror else None
        secs = time.perf_counter() - self.t0
        r = self.run
        if not r.steps or r.steps[-1] != stats["steps"]:
            r.steps.append(stats["steps"])
            r.seconds.append(secs)
            r.unshot.append(unshot)
            r.estimated.append(est)
            r.perror.append(pe)
        if st is None:
            return
        for k in ("elements", "triangles", "steps", "shots", "gathers"):
            setattr(st, k, int(stats.get(k, 0)))
        st.rays = float(stats.get("rays", 0))
        st.seconds = secs
        st.unshot = unshot
        st.estimated_error = est
        st.has_perror = pe is not None
        st.perror = pe if pe is not None else 0.0
        st.stop_reason = stop
        tol = max(self.settings.tolerance, 1e-12)
        # progress: unshot falls geometrically, so log scale gives an even bar
        st.progress = 1.0 if stop != "running" else float(np.clip(
            math.log(max(unshot, 1e-300)) / math.log(tol) if unshot < 1 else 0.0, 0.0, 1.0))

    def progress_line(self):
        st = self.scene.radiosity_stats
        return (f"radiosity: step {st.steps} ({st.shots} shots, {st.gathers} gathers) "
                f"unshot {st.unshot:.3e} est. error {st.estimated_error:.3e} at {st.seconds:.1f} s")


def adopt(scene, settings, outcome):
    """Bookkeeping after a blocking bake (pipeline.run_bake): the record for Clear,
    the session for the views, the panel statistics, the convergence trace."""
    res = outcome.result
    for name in outcome.written:
        ob = bpy.data.objects.get(name)
        if ob is not None and ob.type == "MESH":
            record_written(ob.data, settings.attribute)
            if settings.to_new_meshes:
                ob["radiosity_generated"] = True
    t_export = float(outcome.report["timings"].get("export") or 0.0)
    run = Run(settings.method)
    for h in res.history:
        run.steps.append(int(h["step"]))
        run.seconds.append(t_export + float(h["seconds"]))
        run.unshot.append(float(h["unshot"]))
        run.estimated.append(None)
        run.perror.append(h["perror"]["all"]["mean"] if h.get("perror") else None)
    est = mean_estimated(res)
    if run.estimated:
        run.estimated[-1] = est
    ses = session(scene)
    ses.export, ses.result, ses.settings, ses.reference = outcome.export, res, settings, res.reference
    ses.runs = (ses.runs + [run])[-MAX_RUNS:]
    st = getattr(scene, "radiosity_stats", None)
    if st is None:
        return
    for k in ("elements", "triangles", "steps", "shots", "gathers"):
        setattr(st, k, int(res.stats.get(k, 0)))
    st.rays = float(res.stats.get("rays", 0))
    st.seconds = float(outcome.report["timings"]["total"])
    st.unshot = run.unshot[-1] if run.unshot else 0.0
    st.estimated_error = est
    st.has_perror = res.perror is not None
    st.perror = res.perror["all"]["mean"] if res.perror else 0.0
    st.stop_reason = res.stop_reason
    st.progress = 1.0


def defer_write(planned, attribute, register=None):
    """Meshes in Edit Mode would lose an attribute written now (leaving Edit Mode
    rewrites the mesh from its edit copy): write once they are back in Object Mode."""
    pending = list(planned)

    def tick():
        for p in list(pending):
            ob = bpy.data.objects.get(p.object_name)
            if ob is None:
                pending.remove(p)
            elif ob.mode != "EDIT":
                try:
                    writeback.apply_corner_colours([p], attribute)
                    record_written(ob.data, attribute)
                except (writeback.WritebackError, KeyError) as e:
                    print(f"radiosity: {p.object_name} not written: {e}")
                pending.remove(p)
        return 0.5 if pending else None

    (register or bpy.app.timers.register)(tick, first_interval=0.5)
    return tick

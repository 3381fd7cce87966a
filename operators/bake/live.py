"""A bake in progress, driven in time slices: pipeline.prepare -> Solver slices
(with lightweight colour updates) -> the corners' final gather -> pipeline.finish.

The modal operator (operator.py) calls `start()`, then `step()` from a timer,
then `step_finish()` until it returns True; the write-back, bake record and
report are the pipeline's, as in the blocking path. The long stages run on
worker threads (the form factors or links, and the final gather at the
corners: a minute on a 200k-face scene), so Blender stays responsive; Esc
during the gather writes the element values instead. `adopt()` does the Blender bookkeeping
after either path: the last result in `state.SESSIONS` for the error views and
the convergence trace.
"""
from __future__ import annotations

import contextlib
import math
import threading
import time

import bpy
import numpy as np

from ..bridge import writeback
from ..bridge.records import record_written
from . import pipeline
from .state import MAX_RUNS, Run, mean_estimated, session, set_stats

CANCEL_WAIT = 1.0        # seconds Esc waits for a worker past its last stop check (form factors, element pairs)
WRITE_EVERY = 0.5        # seconds between live colour writes: writing costs, the eye needs ~2 Hz
SLICE = 0.1              # seconds of solver work per timer tick: keeps the UI responsive


class LiveBake:
    """The modal path of one bake: pipeline.prepare, then time slices of the
    solver, then pipeline.finish (the same write-back, record and report as the
    blocking path)."""

    def __init__(self, context, settings, report_path=None, subset=None):
        self.scene = context.scene
        self.settings = settings
        self.subset = subset                # subset.SubsetPlan, or None: every object
        self.report_path = report_path      # absolute path, or None: written by finish()
        self.t0 = time.perf_counter()
        self.prepared = None
        self.export = None
        self.solver = None
        self.adaptive_result = None   # adaptive levels run blocking in start(): no slices
        self.outcome = None
        self.last_write = -math.inf
        self.written = []
        self.live_written = set()     # objects a live (non-final) write has coloured: data changed
        self.warnings = []
        self.stop_requested = False   # set by Esc or radiosity.stop; honoured at the next tick
        self.deferred = []            # object names in Edit Mode at the final write: written on leaving
        self._finisher = None         # the worker of the corners' final gather (begin_finish)
        self._final = self._final_error = None
        self._corners_stop = threading.Event()
        self.corner_progress = None   # (corners done, total) of the final gather
        self.run = Run(f"{settings.method}"
                       + (f" S={settings.shots_per_session} G={settings.gathers_per_session}"
                          if settings.method == "interleaved" else ""))

    @property
    def adaptive(self):
        return self.settings.adaptive_levels > 0

    # ------------------------------------------------------------- stages
    def start(self, depsgraph):
        """pipeline.prepare (checks, Edit Mode, export: they touch Blender data, so
        here, on the main thread), then the solver (elements, BVH, form factors,
        the long stage: pure numpy and Embree, which release the GIL) on a worker
        thread, so the UI stays responsive while it runs. Adaptive meshing
        re-meshes between whole solves, so its levels run here, blocking, and
        the slices are skipped."""
        sp = self.subset
        with (sp.selection(self.scene) if sp is not None else contextlib.nullcontext()):
            self.prepared = prep = pipeline.prepare(
                self.settings, depsgraph, build_solver=False,
                write_only=sp.write_only if sp is not None else None,
                record=sp.record(self.settings) if sp is not None else None)
        self.export = prep.export
        self.t_export = prep.t_export
        if self.adaptive:
            self.adaptive_result = pipeline.solve_blocking(prep)
            self.update_stats(self.adaptive_result)
            return
        self._built = self._build_error = None
        self._preview = None            # the worker's solver once its preview is ready
        self._preview_written = False

        def build():
            try:
                s = pipeline.make_solver(prep, defer=True)
                self._preview = s
                s.build()                # False when cancel() stopped it: the preview is its result
                self._built = s
            except BaseException as e:   # re-raised on the main thread by _adopt_solver
                self._build_error = e

        self._builder = threading.Thread(target=build, name="radiosity-form-factors", daemon=True)
        self._builder.start()

    @property
    def building(self):
        return self.solver is None and not self.adaptive and self.prepared is not None

    def _adopt_solver(self, wait=None):
        """Take the worker's solver once it is done (waiting up to `wait` s, None =
        until done); False while it still runs. Its errors surface here."""
        pv = self._preview
        if pv is not None and not self._preview_written and pv.preview["row"]["kind"] == "preview":
            # the links build on: show the preview (Solver.result reads only what
            # the preview stage set, so the worker may go on meanwhile)
            self._preview_written = True
            res = pv.result()
            self.update_stats(res)
            self.write(res, final=False)
            self.last_write = time.perf_counter()
        self._builder.join(wait)
        if self._builder.is_alive():
            return False
        if self._build_error is not None:
            raise self._build_error
        self.solver = self.prepared.solver = self._built
        self.update_stats(self.solver.result())
        return True

    def step(self, seconds=SLICE):
        """Advance one slice; write colours at a bounded rate. True when done."""
        if self.building:
            self._adopt_solver(wait=seconds)
            return False
        if self.solver is None:
            return True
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

    @property
    def finishing(self):
        return self._finisher is not None

    def begin_finish(self):
        """The final result, with the corners' final gather, on a worker thread
        (numpy and Embree only: it reads the stopped solver, which nothing on the
        main thread changes meanwhile). A stop request from here on stops the
        gather at its next block of corners."""
        self.stop_requested = False      # an earlier one was honoured: the solver stopped

        def on_block(done, total):
            self.corner_progress = (done, total)
            return self._corners_stop.is_set()

        def work():
            try:
                self._final = self.result(corners=True, on_block=on_block)
            except BaseException as e:   # re-raised on the main thread by step_finish
                self._final_error = e

        self._finisher = threading.Thread(target=work, name="radiosity-corners", daemon=True)
        self._finisher.start()

    def step_finish(self, seconds=SLICE):
        """Begin the final result if not begun, wait up to `seconds` for it, and
        when it is there, write it (finish()). True when the bake is over."""
        if self._finisher is None:
            self.begin_finish()
        if self.stop_requested:
            self._corners_stop.set()
        self._finisher.join(seconds)
        if self._finisher.is_alive():
            return False
        if self._final_error is not None:
            raise self._final_error
        self.finish(self._final)
        return True

    def cancel(self):
        """Stop at a consistent state. While the worker builds: wait for its
        preview (elements, BVH, direct light, first bounce: seconds), stop the
        links at their next round, and give the worker CANCEL_WAIT to notice;
        a worker still busy past it (the matrix's form factors have no stop
        check; the links' element pairs check between batches) is left to
        finish alone, its work dropped. The preview is then the result."""
        if self.building:
            while self._preview is None and self._builder.is_alive():
                self._builder.join(0.05)
            if self._preview is not None:
                self._preview.cancel()
            if not self._adopt_solver(wait=CANCEL_WAIT):
                self.solver = self.prepared.solver = self._preview
        if self.solver is not None:
            self.solver.cancel()

    def abandon(self):
        """Blender ends the bake (a file is opened, the window closes): stop without
        waiting for the form factors (the worker's result is dropped) and without
        the final write; live writes already made stay, recorded, for Clear."""
        self.stop_requested = True
        self._corners_stop.set()
        for s in (self.solver, getattr(self, "_preview", None)):
            if s is not None:
                s.cancel()

    def result(self, corners=False, on_block=None):
        if self.solver is None:
            return self.adaptive_result
        return self.solver.result(corners=corners, on_block=on_block)

    def finish(self, res=None):
        """The final write (pipeline.finish), the session for the views, the report.
        `res`: the final result (step_finish's), else computed here, blocking."""
        if res is None:
            res = self.result(corners=True)      # a stopped bake is written too: its corners as well
        self.update_stats(res)
        self.write(res, final=True)
        adopt(self.scene, self.settings, self.outcome, run=self.run)
        if self.subset is not None:
            self.subset.after(self.scene, self.settings, self.outcome)
        self.written, self.warnings = self.outcome.written, self.outcome.warnings
        if self.report_path:
            pipeline.write_report(self.report_path, self.outcome.report)
        return res

    # ------------------------------------------------------------- writing
    def write(self, res, final):
        """final: pipeline.finish (transactional, single-user, record, report), with
        meshes that entered Edit Mode mid-bake deferred. Otherwise a lightweight
        colour update of the meshes written in place (new meshes and mesh copies
        for linked duplicates are made once, at the end)."""
        s = self.settings
        if final:
            def defer(later, attribute):
                self.deferred = [p.object_name for p in later]
                defer_write(later, attribute)
            self.outcome = pipeline.finish(self.prepared, res, defer=defer)
            return
        if s.to_new_meshes or (s.single_user and self.export.shared):
            return
        planned, _ = writeback.plan_corner_colours(self.export, res, s.smooth)
        ready = [p for p in planned
                 if getattr(bpy.data.objects.get(p.object_name), "mode", "") != "EDIT"]
        if ready:
            writeback.apply_corner_colours(ready, s.attribute)
            for p in ready:
                record_written(bpy.data.objects[p.object_name].data, s.attribute)
                self.live_written.add(p.object_name)

    # ------------------------------------------------------------- statistics
    def update_stats(self, res=None):
        """From a Result, or (res None, between writes) from the solver's live state:
        O(n), no copies."""
        st = getattr(self.scene, "radiosity_stats", None)
        sv = self.solver
        if sv is not None and sv.built:
            unshot = float(sv.state.unshot_fraction())
        else:       # adaptive, or the preview: the Result is all there is
            unshot = float(res.history[-1]["unshot"]) if res.history else 0.0
        if res is None:
            el = sv.elements
            stats = {"elements": el.n, "triangles": int(len(el.input_triangles)), "steps": sv.step,
                     "shots": sv.state.shots, "gathers": sv.state.gathers,
                     "rays": sv.visibility.rays_cast}
            est = mean_estimated(sv.state.B, sv.state.U, el)
            pe, stop = None, sv.stop_reason or "running"
            h = sv.history[-1] if sv.history else {}
            if h.get("perror") and h.get("step") == sv.step:
                pe = h["perror"]["all"]["mean"]
        else:
            stats, stop = res.stats, res.stop_reason
            est = mean_estimated(res.radiosity, res.unshot, res.elements)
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
        tol = max(self.settings.tolerance, 1e-12)
        # progress: unshot falls geometrically, so log scale gives an even bar
        progress = 1.0 if stop != "running" else float(np.clip(
            math.log(max(unshot, 1e-300)) / math.log(tol) if unshot < 1 else 0.0, 0.0, 1.0))
        set_stats(st, stats, secs, unshot, est, pe, stop, progress)

    def progress_line(self):
        if self.finishing:
            done, total = self.corner_progress or (0, 0)
            what = (f"{done:,} of {total:,} corners" if total else "starting")
            return f"radiosity: final gather at the corners, {what} ({time.perf_counter() - self.t0:.1f} s)"
        if self.building:
            what = "preview shown, computing links" if self._preview_written else "computing form factors"
            return f"radiosity: {what} ({time.perf_counter() - self.t0:.1f} s)"
        st = self.scene.radiosity_stats
        return (f"radiosity: step {st.steps} ({st.shots} shots, {st.gathers} gathers) "
                f"unshot {st.unshot:.3e} est. error {st.estimated_error:.3e} at {st.seconds:.1f} s")


def adopt(scene, settings, outcome, run=None):
    """Bookkeeping after a bake in this Blender session (pipeline.finish already
    recorded what it wrote, for Clear): the session for the views, the
    convergence trace (`run`: the live bake's own, else built from the history)
    and, for a blocking bake, the panel statistics (a live bake kept them
    current itself)."""
    res = outcome.result
    ses = session(scene)
    ses.export, ses.result, ses.settings, ses.reference = outcome.export, res, settings, res.reference
    ses.reference_kind = (res.stats.get("reference") or {}).get("kind")
    live_run = run is not None
    if not live_run:
        t_export = float(outcome.report["timings"].get("export") or 0.0)
        run = Run(settings.method)
        for h in res.history:
            run.steps.append(int(h["step"]))
            run.seconds.append(t_export + float(h["seconds"]))
            run.unshot.append(float(h["unshot"]))
            run.estimated.append(None)
            run.perror.append(h["perror"]["all"]["mean"] if h.get("perror") else None)
        est = mean_estimated(res.radiosity, res.unshot, res.elements)
        if run.estimated:
            run.estimated[-1] = est
    ses.runs = (ses.runs + [run])[-MAX_RUNS:]
    st = getattr(scene, "radiosity_stats", None)
    if st is None or live_run:
        return
    set_stats(st, res.stats, float(outcome.report["timings"]["total"]),
              run.unshot[-1] if run.unshot else 0.0, est,
              res.perror["all"]["mean"] if res.perror else None, res.stop_reason, 1.0)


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

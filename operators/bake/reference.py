"""Compute reference: a reference solution B* of the last bake's discrete system,
so the p-error view and statistics show the error.

It re-solves the bake's own exported arrays with the same element size (element
building is deterministic, so the elements match one for one). Which solve is
solver/reference.py's choice: the dense direct solve (n^2 memory, n^3 time)
where it fits the memory budget and the bake used the full matrix; otherwise
(large scenes, hierarchy bakes) a run of the hierarchical solver with a tenfold
tighter link tolerance, converged far past the bake's tolerance. On large
scenes invoke() asks first, with an estimate of the memory and time.

From the panel it runs like the bake: on a worker thread (numpy and Embree
release the GIL), with the progress bar and status text kept by a timer, and
Esc or Stop cancels it. Nothing is stored until it is done, so a cancelled
reference leaves the last one (or none) as it was. A stage already under way
(the form factors, one channel's solve) finishes on its thread and is dropped.
From scripts and in background mode it blocks.
"""
from __future__ import annotations

import dataclasses
import threading
import time

import bpy
import numpy as np

from ...solver.iterate.error import perror_stats
from ...solver.iterate.methods import exact
from ...solver.reference import choose_kind, tight_options
from ...solver.scene import SceneError
from ...solver.solve import Solver
from . import state
from .operator import end_modal, redraw, status_text
from .preferences import solve_resources

CONFIRM_ELEMENTS = 2000      # above this, ask before spending the memory and time
FLOPS = 5e9                  # LU speed assumed for the time estimate (2 cores, numpy BLAS)
ERRORS = (SceneError, ValueError, MemoryError)
# the tight hierarchy against the bake's links (benchmarks/README.md, "The tight
# reference"): links memory 1.63x at 10k faces, 2.9x at 50k; rays 2.2x and 2.8x
# (the seconds under load were too noisy to use): the larger ratios
TIGHT_BYTES = 2.9
TIGHT_SECONDS = 2.8
TIGHT_BYTES_PER_ELEMENT = 6050   # a matrix bake has no links to scale: the 50k floor's tight links / elements
KIND_NAMES = {"exact": "exact solve", "hierarchy": "tight hierarchy"}


def _options(ses, resources=None):
    return dataclasses.replace(ses.settings.solve_options(), reference=False,
                               **(resources if resources is not None else solve_resources()))


def kind(ses, resources=None):
    """"exact" or "hierarchy": the reference this session's bake gets."""
    return choose_kind(_options(ses, resources), int(ses.result.elements.n), ses.result.stats.get("storage", "matrix"))


def cost(ses, resources=None):
    """(n, MB, seconds) estimate for the session's reference."""
    n, mb, first, rest = _cost_parts(ses, resources)
    return n, mb, first + rest


def _cost_parts(ses, resources=None):
    """(n, MB, seconds of the first stage, seconds of the rest): the form factors
    and the three channels' LU for the exact solve, the links and the iteration
    for the tight hierarchy."""
    res = ses.result
    n = int(res.elements.n)
    if kind(ses, resources) == "hierarchy":
        links = res.stats.get("links") or {}
        mb = (TIGHT_BYTES * float(links["bytes"]) if links.get("bytes") else TIGHT_BYTES_PER_ELEMENT * n) / 2**20
        t_links = float(res.timings.get("links") or res.timings.get("form_factors") or 0.0)
        return n, mb, TIGHT_SECONDS * t_links, 3 * float(res.timings.get("iterations") or 0.0)
    mb = 3 * 8 * n * n / 2**20           # G, F and the LU copy, float64 (as the solver counts)
    ff = float(res.timings.get("form_factors") or 0.0)
    rows = max(int(res.stats.get("rows_computed") or 0), 1)
    ff_all = ff if ff > 0 and rows <= 1 else ff * max(1.0, n / rows)
    return n, mb, ff_all, (2 / 3) * n**3 / FLOPS


def solve_exact(ses, resources=None, cancelled=lambda: False, stage=lambda name, i: None):
    """B* of the session's elements, or None when `cancelled()` turned true between
    stages. `stage(name, i)` is told each stage as it starts (exact: 0 form
    factors, 1-3 the channels; tight hierarchy: 0 links, 1 solving). `resources`:
    threads and memory budget (default: the add-on preferences)."""
    if kind(ses, resources) == "hierarchy":
        return _solve_tight(ses, resources, cancelled, stage)
    opts = dataclasses.replace(_options(ses, resources), method="exact")
    stage("form factors", 0)
    # the bake's own split: an adaptive bake refined some triangles beyond max_element_size
    s = Solver(ses.export.arrays, opts, split=getattr(ses.result.elements, "split", None))
    if s.elements.n != ses.result.elements.n:
        raise ValueError("The scene's elements changed since the bake: bake again, then Compute Reference")
    F = s.rows.G / s.elements.area[:, None]
    rho, e = s.elements.reflectance, s.initial
    B = np.empty_like(np.asarray(e, float))
    for c in range(B.shape[1]):       # one channel at a time: a chance to stop between them
        if cancelled():
            return None
        stage("solving", c + 1)
        B[:, c] = exact(F, rho[:, c:c + 1], e[:, c:c + 1])[:, 0]
    return B


def _solve_tight(ses, resources, cancelled, stage):
    """The tight hierarchy as a whole Solver run (solver/reference.py tight_options),
    advanced in slices so Esc stops it between them."""
    stage("links", 0)
    s = Solver(ses.export.arrays, tight_options(_options(ses, resources)),
               split=getattr(ses.result.elements, "split", None))
    if s.elements.n != ses.result.elements.n:
        raise ValueError("The scene's elements changed since the bake: bake again, then Compute Reference")
    stage("solving", 1)
    while not s.advance(seconds=0.2):
        if cancelled():
            return None
    return s.state.B.copy()


def store(ses, ref, resources=None):
    """Keep the reference in the session; the p-error statistics of the bake against it."""
    ses.reference = ref
    ses.reference_kind = kind(ses, resources)
    el = ses.result.elements
    return perror_stats(ses.result.radiosity, ref, el.area)


def compute_reference(ses, resources=None):
    """Blocking: solve, store, return the p-error statistics."""
    ref = solve_exact(ses, resources)
    return store(ses, ref, resources)


class ReferenceJob:
    """The exact solve on a worker thread; the modal operator polls it. In
    state.ACTIVE while it runs, so the bake, Clear and the views wait and Stop
    finds it."""
    label = "Computing Reference"
    refusal = "The reference is being computed: press Esc or Stop"

    def __init__(self, ses, resources=None):
        self.ses = ses
        self.resources = resources
        n, mb, first, rest = _cost_parts(ses, resources)
        total = max(first + rest, 1e-6)
        parts = 1 if kind(ses, resources) == "hierarchy" else 3
        # progress weights of the stages (time estimates: the bar moves by time within each)
        self.weights = [first / total] + [rest / total / parts] * parts
        self.estimates = [max(first, 1e-3)] + [max(rest / parts, 1e-3)] * parts
        self.stop_requested = False          # Esc or radiosity.stop
        self.stage, self.stage_name, self.stage_t0 = 0, "form factors", time.perf_counter()
        self.t0 = time.perf_counter()
        self._cancel = threading.Event()
        self._ref = self._error = None
        self._thread = threading.Thread(target=self._run, args=(resources,), name="radiosity-reference",
                                        daemon=True)

    def start(self):
        self._thread.start()
        return self

    def _on_stage(self, name, i):
        self.stage, self.stage_name, self.stage_t0 = i, name, time.perf_counter()

    def _run(self, resources):
        try:
            self._ref = solve_exact(self.ses, resources, self._cancel.is_set, self._on_stage)
        except BaseException as e:       # re-raised on the main thread by take()
            self._error = e

    @property
    def done(self):
        return not self._thread.is_alive()

    def progress(self):
        """0..1: the finished stages' weights plus the running one's share by time (at most 95%)."""
        if self.done:
            return 1.0
        i = self.stage
        within = min((time.perf_counter() - self.stage_t0) / self.estimates[i], 0.95)
        return float(sum(self.weights[:i]) + self.weights[i] * within)

    def progress_line(self):
        return (f"Radiosity: computing the reference, {self.stage_name} "
                f"({100 * self.progress():.0f}%, {time.perf_counter() - self.t0:.1f} s)")

    def abandon(self):
        """Stop at the next stage; nothing is stored."""
        self.stop_requested = True
        self._cancel.set()

    def take(self, wait=None):
        """The p-error statistics once done (stored in the session), None if cancelled.
        The worker's errors are raised here."""
        self._thread.join(wait)
        if self._error is not None:
            raise self._error
        if self._ref is None or self._cancel.is_set():
            return None
        return store(self.ses, self._ref, self.resources)


def _show(context, ses, stats):
    st = context.scene.radiosity_stats
    st.has_perror, st.perror = True, stats["all"]["mean"]
    if ses.runs:
        ses.runs[-1].perror[-1] = stats["all"]["mean"]


class RADIOSITY_OT_reference(bpy.types.Operator):
    """Reference solve of the last bake's elements (exact where it fits, else a tight hierarchy), for the p-error; Esc cancels"""
    bl_idname = "radiosity.reference"
    bl_label = "Compute Reference"

    live: bpy.props.BoolProperty(name="Live", default=False, options={"HIDDEN", "SKIP_SAVE"},
                                 description="Run on a worker thread with progress, Esc cancels "
                                             "(set by the button; scripts block)")

    @classmethod
    def poll(cls, context):
        return state.allow(cls, state.session_refusal(
            context.scene, "the reference is computed for the last bake of this session"))

    def invoke(self, context, event):
        self.live = not bpy.app.background and context.window is not None
        ses = state.SESSIONS[context.scene.name]
        n, mb, secs = cost(ses, solve_resources(context))
        if n <= CONFIRM_ELEMENTS:
            return self.execute(context)
        what = KIND_NAMES[kind(ses, solve_resources(context))]
        return context.window_manager.invoke_confirm(   # title, message: Blender 4.1+
            self, event, title="Compute Reference?",
            message=f"{n:,} elements, {what}: about {mb:,.0f} MB and {secs:,.0f} s (Esc cancels)",
            confirm_text="Compute")

    def execute(self, context):
        ses = state.SESSIONS[context.scene.name]
        if self.live:
            return self._start(context, ses)
        try:
            stats = compute_reference(ses, solve_resources(context))
        except ERRORS as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        return self._done(context, ses, stats)

    def _done(self, context, ses, stats):
        _show(context, ses, stats)
        what = KIND_NAMES.get(getattr(ses, "reference_kind", None), "reference")
        self.report({"INFO"}, f"Radiosity: reference computed ({what}), p-error mean {stats['all']['mean']:.3e}, "
                              f"max {stats['all']['max']:.3e}")
        return {"FINISHED"}

    # ------------------------------------------------------------ modal
    def _start(self, context, ses):
        self._job = ReferenceJob(ses, solve_resources(context)).start()
        state.ACTIVE[context.scene.name] = self._job
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.modal_handler_add(self)
        wm.progress_begin(0, 1000)
        status_text(context, self._job.progress_line() + "  (Esc to cancel)")
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        job = self._job
        if event.type == "ESC" and event.value == "PRESS":
            job.stop_requested = True
        if event.type != "TIMER" or event.timer != getattr(self, "_timer", None):
            return {"PASS_THROUGH"}
        if job.stop_requested:
            job.abandon()
            self._end(context)
            self.report({"INFO"}, "Radiosity: reference cancelled; nothing was stored")
            return {"CANCELLED"}
        if not job.done:
            context.window_manager.progress_update(int(1000 * job.progress()))
            status_text(context, job.progress_line() + "  (Esc to cancel)")
            redraw(context)
            return {"RUNNING_MODAL"}
        self._end(context)
        try:
            stats = job.take()
        except ERRORS as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        return self._done(context, job.ses, stats)

    def cancel(self, context):
        """Blender ends it (a file is opened, the window closes): drop the job."""
        job = getattr(self, "_job", None)
        if job is not None:
            job.abandon()
        self._end(context)

    def _end(self, context):
        end_modal(self, context, getattr(self, "_job", None))


classes = (RADIOSITY_OT_reference,)


# Blender's own helper: registers in order, unregisters in reverse.
register, unregister = bpy.utils.register_classes_factory(classes)

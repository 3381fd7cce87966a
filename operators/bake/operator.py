"""The bake operator ``bpy.ops.radiosity.bake()`` and ``radiosity.stop``.

It takes its settings from the scene (``Scene.radiosity``, the panel), as
Blender's own bake does: there is no redo panel that would bake again. Its
properties are for scripts: a property the caller sets overrides the scene's
for that call only (``bpy.ops.radiosity.bake(method="shooting")``); threads and
the memory budget come from the add-on preferences (preferences.py).

Called from Python or in ``--background`` (execute), it runs to completion and
prints progress lines. Invoked from the UI (the panel's button), it runs
modally: a timer gives the solver 0.1 s slices (live.py), colours are written
at most every 0.5 s, Esc or Stop ends it with the partial result kept; the
corners' final gather then runs on a worker thread too (Esc during it writes
the element values instead); it returns FINISHED either way, so the whole
bake is one undo step. When Blender
ends it (a file is opened, the window closes) cancel() stops the solver and
removes the timer, progress and status text; live writes already made stay.
Both paths honour the subset (Objects: All, Selected Only, Collection;
subset.py).
"""

import sys

import bpy
from bpy.props import EnumProperty, StringProperty

from . import live, state
from .pipeline import BAKE_ERRORS, ProgressPrinter, collapse_warnings, write_report
from .preferences import solve_resources
from .properties import BAKE_KEYS, with_bake_properties
from .settings import BakeSettings
from .subset import OTHERS, SUBSETS, SubsetError, plan_subset, run_plan

OUTPUT_ITEMS = [("FULL", "Full Result", "Write the bake (B / pi) only"),
                ("LIGHT", "Also Light Only", "Also write the incident light H / pi as '<attribute> Light'")]
# the subset's settings: on the operator as on the scene, the scene's used unless set
SUBSET_KEYS = ("subset", "collection", "others", "output")


@with_bake_properties(skip_save=True)      # the bake settings: the same table as Scene.radiosity
class RADIOSITY_OT_bake(bpy.types.Operator):
    """Bake diffuse radiosity of the scene into a color attribute, with the scene's Radiosity settings"""
    bl_idname = "radiosity.bake"
    bl_label = "Bake Radiosity"
    bl_options = {"UNDO"}      # one undo step; no REGISTER: no redo panel that would bake again

    subset: EnumProperty(name="Objects", items=SUBSETS, default="ALL", options={"SKIP_SAVE"},
                         description="Which objects the bake writes (unset: the scene's Objects)")
    collection: StringProperty(name="Collection", default="", options={"SKIP_SAVE"},
                               description="The collection baked when Objects is Collection "
                                           "(unset: the scene's Collection)")
    others: EnumProperty(name="Others", items=OTHERS, default="REFLECT", options={"SKIP_SAVE"},
                         description="How the objects outside the subset take part (unset: the scene's Others)")
    output: EnumProperty(name="Output", items=OUTPUT_ITEMS, default="FULL", options={"SKIP_SAVE"},
                         description="Also write the light-only attribute (unset: the scene's See and Ship "
                                     "Output)")
    report_path: StringProperty(name="Report", default="", subtype="FILE_PATH", options={"SKIP_SAVE"},
                                description="Write the JSON report here when the bake ends (empty: none)")

    @classmethod
    def poll(cls, context):
        return state.allow(cls, state.running_refusal(context.scene))

    def _set(self, key):
        return self.properties.is_property_set(key)

    def settings(self, context) -> BakeSettings:
        """The scene's settings, each property the caller set instead of the scene's."""
        sc = getattr(context.scene, "radiosity", None)
        values = {k: getattr(self if sc is None or self._set(k) else sc, k) for k in BAKE_KEYS}
        return BakeSettings(**values, **solve_resources(context))

    def subset_args(self, context):
        """(subset, collection, others, output): set on the call, else the scene's."""
        sc = getattr(context.scene, "radiosity", None)
        out = getattr(context.scene, "radiosity_output", None)
        coll = getattr(sc, "collection", None)
        scene_values = {"subset": getattr(sc, "subset", "ALL"),
                        "collection": coll.name if coll is not None else "",
                        "others": getattr(sc, "others", "REFLECT"),
                        "output": "LIGHT" if getattr(out, "output", "FULL") == "LIGHT" else "FULL"}
        return tuple(getattr(self, k) if self._set(k) else scene_values[k] for k in SUBSET_KEYS)

    def _refusal(self, context, settings):
        if not settings.attribute.strip():
            return "The attribute name is empty: type a name in Attribute"
        return state.running_refusal(context.scene)     # a bake or the reference is running

    # ------------------------------------------------------------ blocking
    def execute(self, context):
        settings = self.settings(context)
        why = self._refusal(context, settings)
        if why:
            self.report({"ERROR"}, why)
            return {"CANCELLED"}
        background = bpy.app.background
        printer = ProgressPrinter(stream=sys.stdout, enabled=background)   # the stream of now, not of import time
        wm = context.window_manager

        def progress(p):
            printer(p)
            if not background:     # blocking: the cursor's progress number only
                wm.progress_update(int(100 * (1.0 - min(1.0, max(0.0, p.unshot)))))
            return False
        progress.corners = printer.corners      # the final gather's lines (pipeline.solve_blocking)

        if not background:
            wm.progress_begin(0, 100)
        args = self.subset_args(context)
        try:
            plan = plan_subset(context, settings, *args)
            outcome = run_plan(context, settings, plan, progress)   # live.adopt included
            if self.report_path:
                write_report(bpy.path.abspath(self.report_path), outcome.report)
        except BAKE_ERRORS as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        finally:
            if not background:
                wm.progress_end()
        for w in collapse_warnings(plan.warnings(outcome.warnings)):
            self.report({"WARNING"}, w)
        r = outcome.report
        self.report({"INFO"}, f"Radiosity: {r['scene']['elements']} elements, "
                              f"{r['timings']['total']:.2f} s, {r['result']['stop_reason']}{plan.summary(outcome)}")
        return {"FINISHED"}

    # ------------------------------------------------------------ modal
    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)    # no event loop: run to completion
        settings = self.settings(context)
        why = self._refusal(context, settings)
        try:
            plan = None if why else plan_subset(context, settings, *self.subset_args(context))
        except SubsetError as e:         # nothing selected, no collection: say so before starting
            why = str(e)
        if why:
            self.report({"ERROR"}, why)
            return {"CANCELLED"}
        # Edit Mode, the checks and the export happen in the first tick (pipeline.prepare)
        report = bpy.path.abspath(self.report_path) if self.report_path else None
        self._live = live.LiveBake(context, settings, report_path=report, subset=plan)
        self._started = False
        state.ACTIVE[context.scene.name] = self._live
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.01, window=context.window)
        wm.modal_handler_add(self)
        wm.progress_begin(0, 1000)
        levels = self._live.settings.adaptive_levels
        status_text(context, f"Radiosity: adaptive meshing, {levels} level(s), blocking (no live updates)..."
                if levels else "Radiosity: exporting and computing form factors...")
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        lb = self._live
        if event.type == "ESC" and event.value == "PRESS":
            lb.stop_requested = True
        if event.type != "TIMER" or event.timer != getattr(self, "_timer", None):
            return {"PASS_THROUGH"}
        try:
            if not self._started:
                lb.start(context.evaluated_depsgraph_get())
                self._started = True
                done = False
            elif lb.finishing:           # the corners' final gather runs on a worker
                done = lb.step_finish()
            elif lb.stop_requested:
                lb.cancel()
                done = lb.step_finish()
            else:
                done = lb.step() and lb.step_finish()
        except BAKE_ERRORS as e:      # the final write is transactional: only live writes can be left
            self._end(context)
            self.report({"ERROR"}, _error_text(e, lb))
            # live writes changed the meshes: FINISHED, so the change is one undo step
            return {"FINISHED"} if lb.live_written else {"CANCELLED"}
        context.window_manager.progress_update(int(1000 * context.scene.radiosity_stats.progress))
        esc = "  (Esc: write the element values)" if lb.finishing else "  (Esc to stop)"
        status_text(context, lb.progress_line().replace("radiosity: ", "Radiosity: ") + esc)
        redraw(context)
        if not done:
            return {"RUNNING_MODAL"}
        self._end(context)
        plan = lb.subset
        for w in collapse_warnings(plan.warnings(lb.warnings) if plan is not None else lb.warnings):
            self.report({"WARNING"}, w)
        st = context.scene.radiosity_stats
        tail = plan.summary(lb.outcome) if plan is not None and lb.outcome is not None else ""
        self.report({"INFO"}, f"Radiosity: {st.elements} elements, {st.seconds:.2f} s, {st.stop_reason}{tail}")
        return {"FINISHED"}

    def cancel(self, context):
        """Blender ends the modal bake itself (a file is opened, the window closes):
        stop the solver, remove the timer, progress and status text; live writes
        already made stay on the meshes (recorded: Clear removes them)."""
        lb = getattr(self, "_live", None)
        if lb is not None:
            lb.abandon()
            try:
                st = getattr(lb.scene, "radiosity_stats", None)
                if st is not None:
                    st.stop_reason, st.progress = "cancelled", 0.0
            except ReferenceError:       # the scene went with the old file
                pass
        self._end(context)
        n = len(lb.live_written) if lb is not None else 0
        self.report({"WARNING"}, f"Radiosity: bake stopped by Blender at step {_steps(lb)}; "
                                 + (f"the last live update stays on {n} object(s) (Clear removes it)" if n
                                    else "nothing was written"))

    def _end(self, context):
        """Timer, progress, status text and the running-bake entry: cleaned on every path."""
        end_modal(self, context, getattr(self, "_live", None))


def end_modal(op, context, running):
    """A modal operator's teardown (the bake's, the reference's): its timer,
    the progress bar, the status text, and the running entry `running` in
    state.ACTIVE, matched by identity (the scene may be gone: a file was opened)."""
    wm = context.window_manager
    if getattr(op, "_timer", None) is not None:
        try:
            wm.event_timer_remove(op._timer)
        except (ReferenceError, RuntimeError, ValueError):
            pass
        op._timer = None
    wm.progress_end()
    for name, active in list(state.ACTIVE.items()):
        if active is running:
            del state.ACTIVE[name]
    try:
        status_text(context, None)
        redraw(context)
    except (ReferenceError, AttributeError):
        pass


def _steps(lb):
    sv = getattr(lb, "solver", None)
    return int(sv.step) if sv is not None else 0


def _error_text(e, lb):
    """The error, but not "nothing written" when live writes already coloured meshes."""
    text = str(e)
    if lb is not None and lb.live_written:
        for tail in ("; nothing written", ": nothing written", ", nothing written"):
            text = text.replace(tail, "")
        text += f"; the last live update stays on {len(lb.live_written)} object(s) (Clear removes it)"
    return text


def status_text(context, text):
    """The status bar text (None: Blender's own again)."""
    if context.workspace is not None:
        context.workspace.status_text_set(text)


def redraw(context):
    """Redraw where the panels are: the 3D views and the Properties editors."""
    screen = context.screen
    for area in (screen.areas if screen is not None else ()):
        if area.type in ("VIEW_3D", "PROPERTIES"):
            area.tag_redraw()


class RADIOSITY_OT_stop(bpy.types.Operator):
    """Stop the running bake (keeping its partial result) or the reference being computed"""
    bl_idname = "radiosity.stop"
    bl_label = "Stop"

    @classmethod
    def poll(cls, context):
        return state.allow(cls, None if context.scene is not None and context.scene.name in state.ACTIVE
                           else state.NOT_RUNNING)

    def execute(self, context):
        state.ACTIVE[context.scene.name].stop_requested = True
        return {"FINISHED"}


classes = (RADIOSITY_OT_bake, RADIOSITY_OT_stop)


@bpy.app.handlers.persistent
def _forget_sessions(*_):
    """Another file: the last bake's elements belong to the old one (scene names repeat)."""
    for lb in list(state.ACTIVE.values()):
        lb.stop_requested = True
    state.ACTIVE.clear()
    state.SESSIONS.clear()


def register():
    for c in classes:
        bpy.utils.register_class(c)
    if _forget_sessions not in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.append(_forget_sessions)


def unregister():
    if _forget_sessions in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_forget_sessions)
    for c in reversed(classes):
        bpy.utils.unregister_class(c)

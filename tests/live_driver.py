"""Drives the bake operator's modal() tick by tick with the bpy wheel, which runs no
event loop: a stand-in operator (Driver), window manager and workspace, and the
loops that tick until a stop or the end (used by test_blender_live.py)."""
import time
import types

import bpy

from interleaved_radiosity.operators.bake import live, state
from interleaved_radiosity.operators.bake import operator as bake_op

class FakeWM:
    def __init__(self):
        self.progress = []

    def event_timer_remove(self, t):
        self.removed = t

    def progress_update(self, v):
        self.progress.append(v)

    def progress_end(self):
        self.ended = True


class FakeWorkspace:
    def __init__(self):
        self.status = []

    def status_text_set(self, text):
        self.status.append(text)


class Driver:
    """The operator's modal() and _end() on a stand-in `self`: an operator can only
    be created by Blender's event loop, which the bpy wheel does not run."""
    modal = bake_op.RADIOSITY_OT_bake.modal
    cancel = bake_op.RADIOSITY_OT_bake.cancel
    _end = bake_op.RADIOSITY_OT_bake._end

    def __init__(self, settings):
        self._live = live.LiveBake(bpy.context, settings)
        self._started = False
        self._timer = object()
        self.reports = []
        state.ACTIVE[bpy.context.scene.name] = self._live

    def report(self, kind, msg):
        self.reports.append((kind, msg))


def drive(settings, ticks, stop_with="ESC", after_start=None):
    d = Driver(settings)
    ctx = types.SimpleNamespace(scene=bpy.context.scene, window_manager=FakeWM(),
                                workspace=FakeWorkspace(), screen=None,
                                evaluated_depsgraph_get=bpy.context.evaluated_depsgraph_get)
    timer = types.SimpleNamespace(type="TIMER", value="NOTHING", timer=d._timer)
    outs = [d.modal(ctx, types.SimpleNamespace(type="MOUSEMOVE", value="NOTHING", timer=None))]
    for i in range(ticks):
        outs.append(d.modal(ctx, timer))
        if i == 0:
            # the first tick exported; the form factors run on a worker thread,
            # ticks meanwhile keep the UI live and do no solver work
            while d._live.building:
                assert d.modal(ctx, timer) == {"RUNNING_MODAL"}
            if after_start is not None:
                after_start()                # the bake is prepared (export, solver)
        if outs[-1] != {"RUNNING_MODAL"}:
            return d, ctx, outs
    if stop_with == "ESC":
        d.modal(ctx, types.SimpleNamespace(type="ESC", value="PRESS", timer=None))
    else:
        assert bpy.ops.radiosity.stop.poll()
        assert bpy.ops.radiosity.stop() == {"FINISHED"}
    outs.append(finish_ticks(d, ctx, timer))
    return d, ctx, outs


def finish_ticks(d, ctx, timer, limit=60.0):
    """Ticks until the modal ends (the corners' final gather runs on a worker
    after the stop): its last return value."""

    t = time.perf_counter()
    out = d.modal(ctx, timer)
    while out == {"RUNNING_MODAL"}:
        assert d._live.finishing and time.perf_counter() - t < limit
        out = d.modal(ctx, timer)
    return out


def slow_settings(scene):
    return scene.radiosity.bake_settings(method="shooting", tolerance=1e-12, max_steps=10**9,
                                         max_element_size=0.1)

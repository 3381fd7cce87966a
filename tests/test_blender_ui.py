"""UI with the bpy wheel: registration, polls, property ranges, the live (modal)
bake driven tick by tick, Stop, Edit Mode refusal, Clear, statistics."""
import types

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import FakeLayout, attribute, scene_meshes as meshes  # noqa: E402

import interleaved_radiosity  # noqa: E402
from interleaved_radiosity.operators.bake import live, state  # noqa: E402
from interleaved_radiosity.operators.bake import operator as bake_op  # noqa: E402
from interleaved_radiosity.operators.bridge import records  # noqa: E402

OPS = ("bake", "stop", "clear", "reference", "view", "convergence")


def test_register_unregister_register():
    for _ in range(2):
        interleaved_radiosity.register()
        assert hasattr(bpy.types.Scene, "radiosity") and hasattr(bpy.types.Scene, "radiosity_stats")
        for op in OPS:
            assert getattr(bpy.ops.radiosity, op).get_rna_type() is not None
        assert hasattr(bpy.types, "RADIOSITY_PT_bake")
        interleaved_radiosity.unregister()
        assert not hasattr(bpy.types.Scene, "radiosity")
        assert not hasattr(bpy.types, "RADIOSITY_PT_bake")
        with pytest.raises(Exception):
            bpy.ops.radiosity.bake.get_rna_type()


def test_polls_without_a_bake(ui_scene):
    assert bpy.ops.radiosity.bake.poll()
    assert bpy.ops.radiosity.clear.poll()
    for op in ("stop", "reference", "view", "convergence"):
        assert not getattr(bpy.ops.radiosity, op).poll(), op


def test_property_ranges(ui_scene):
    rna = bpy.ops.radiosity.bake.get_rna_type().properties
    assert rna["shots_per_session"].hard_min == 1
    assert rna["gathers_per_session"].hard_min == 0
    assert rna["max_steps"].hard_min == 0
    assert rna["tolerance"].hard_min == 0 and rna["time_limit"].hard_min == 0
    assert rna["max_element_size"].hard_min == 0
    assert {i.identifier for i in rna["receivers"].enum_items} == {"ALL", "SELECTED"}
    s = ui_scene.radiosity
    s.shots_per_session, s.gathers_per_session, s.tolerance, s.view_scale = 0, -5, -1.0, 0.0
    assert (s.shots_per_session, s.gathers_per_session, s.tolerance) == (1, 0, 0.0)
    assert s.view_scale > 0
    assert set(s.operator_kwargs()) <= set(rna.keys())
    assert bpy.ops.radiosity.view.get_rna_type().properties["view"].enum_items.keys() == \
        ["BAKE", "PERROR", "ESTIMATED", "FFA"]


def test_operator_and_panel_settings_are_one_definition(ui_scene):
    from interleaved_radiosity.ui.props import BAKE_KEYS
    op = bpy.ops.radiosity.bake.get_rna_type().properties
    sc = ui_scene.radiosity.bl_rna.properties
    for k in BAKE_KEYS:
        a, b = op[k], sc[k]
        assert (a.type, a.name, a.description) == (b.type, b.name, b.description), k
        for attr in ("default", "hard_min", "hard_max", "soft_min", "soft_max", "subtype", "unit"):
            assert getattr(a, attr, None) == getattr(b, attr, None), (k, attr)
        if a.type == "ENUM":
            assert [(i.identifier, i.name, i.description) for i in a.enum_items] == \
                [(i.identifier, i.name, i.description) for i in b.enum_items], k


def test_empty_attribute_name_refused(ui_scene):
    with pytest.raises(RuntimeError, match="attribute name is empty"):
        bpy.ops.radiosity.bake(attribute=" ")


# --------------------------------------------------------------------------- modal, driven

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
    import time
    t = time.perf_counter()
    out = d.modal(ctx, timer)
    while out == {"RUNNING_MODAL"}:
        assert d._live.finishing and time.perf_counter() - t < limit
        out = d.modal(ctx, timer)
    return out


def slow_settings(scene):
    return scene.radiosity.bake_settings(method="shooting", tolerance=1e-12, max_steps=10**9,
                                         max_element_size=0.1)


@pytest.mark.parametrize("stop_with", ["ESC", "STOP"])
def test_stop_mid_bake_keeps_a_consistent_partial_result(ui_scene, stop_with, monkeypatch):
    monkeypatch.setattr(live, "SLICE", 0.02)
    monkeypatch.setattr(live, "WRITE_EVERY", 0.0)       # a live write on every tick
    d, ctx, outs = drive(slow_settings(ui_scene), ticks=3, stop_with=stop_with)
    assert outs[0] == {"PASS_THROUGH"} and outs[1:-1] == [{"RUNNING_MODAL"}] * 3
    assert outs[-1] == {"FINISHED"}                     # FINISHED: one undo step, result kept
    st = ui_scene.radiosity_stats
    assert st.stop_reason == "cancelled" and 0 < st.steps and st.unshot > 1e-12
    assert st.elements > 0 and st.rays > 0 and st.estimated_error > 0
    assert ctx.workspace.status[-1] is None and ctx.window_manager.ended
    assert any(s and "Esc to stop" in s for s in ctx.workspace.status)
    assert ui_scene.name not in state.ACTIVE and not bpy.ops.radiosity.stop.poll()
    for o in meshes():
        c = attribute(o)[:, :3]
        assert np.isfinite(c).all() and (c >= 0).all()
    # the scene is usable: views of the partial result, then a full bake
    assert bpy.ops.radiosity.view(view="ESTIMATED") == {"FINISHED"}
    assert bpy.ops.radiosity.bake(tolerance=1e-3) == {"FINISHED"}
    assert ui_scene.radiosity_stats.stop_reason == "converged"


def test_modal_runs_to_the_end_and_writes_live(ui_scene, monkeypatch):
    monkeypatch.setattr(live, "SLICE", 0.01)
    monkeypatch.setattr(live, "WRITE_EVERY", 0.0)
    writes = []
    real = live.LiveBake.write
    monkeypatch.setattr(live.LiveBake, "write", lambda self, res, final: (writes.append(final), real(self, res, final)))
    d, ctx, outs = drive(ui_scene.radiosity.bake_settings(), ticks=10_000)
    assert outs[-1] == {"FINISHED"} and ui_scene.radiosity_stats.stop_reason == "converged"
    assert writes[-1] is True and writes.count(True) == 1
    assert ctx.window_manager.progress and max(ctx.window_manager.progress) <= 1000
    assert all("Radiosity" in o.data.color_attributes for o in meshes())


def test_modal_bake_goes_through_the_pipeline(ui_scene, tmp_path, monkeypatch):
    """The live bake ends in pipeline.finish: bake record on every written object,
    the report when a path is given."""
    import json
    from interleaved_radiosity.operators.bake import pipeline
    monkeypatch.setattr(live, "SLICE", 0.01)
    finished = []
    real = pipeline.finish
    monkeypatch.setattr(pipeline, "finish", lambda *a, **k: finished.append(1) or real(*a, **k))
    d = Driver(ui_scene.radiosity.bake_settings(method="shooting", tolerance=1e-3))
    d._live.report_path = str(tmp_path / "live.json")
    ctx = types.SimpleNamespace(scene=ui_scene, window_manager=FakeWM(), workspace=FakeWorkspace(),
                                screen=None, evaluated_depsgraph_get=bpy.context.evaluated_depsgraph_get)
    timer = types.SimpleNamespace(type="TIMER", value="NOTHING", timer=d._timer)
    for _ in range(10_000):
        if d.modal(ctx, timer) != {"RUNNING_MODAL"}:
            break
    assert finished == [1] and ui_scene.radiosity_stats.stop_reason == "converged"
    rep = json.loads((tmp_path / "live.json").read_text())
    assert rep["result"]["stop_reason"] == "converged" and set(rep["baked"]) == {o.name for o in meshes()}
    for o in meshes():
        assert records.read_record(o)["settings"]["method"] == "shooting"


def test_background_invoke_blocks_and_prints_progress(ui_scene, capsys):
    assert bpy.ops.radiosity.bake("INVOKE_DEFAULT", tolerance=1e-3) == {"FINISHED"}
    assert "radiosity: step" in capsys.readouterr().out
    assert ui_scene.radiosity_stats.stop_reason == "converged"


def test_edit_mode(ui_scene, monkeypatch):
    """Bake leaves Edit Mode first (edits kept, as the pipeline does); Clear and the
    views refuse; a mesh that enters Edit Mode mid-bake is written once it leaves."""
    ob = meshes()[0]
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="EDIT")
    with pytest.raises(RuntimeError, match="Leave Edit Mode first"):
        bpy.ops.radiosity.clear()
    assert bpy.ops.radiosity.bake(tolerance=1e-3) == {"FINISHED"}
    assert ob.mode == "OBJECT" and "Radiosity" in ob.data.color_attributes
    bpy.ops.object.mode_set(mode="EDIT")
    with pytest.raises(RuntimeError, match="Leave Edit Mode first"):
        bpy.ops.radiosity.view(view="FFA")
    # mid-bake: the first tick leaves Edit Mode (pipeline.prepare); the mesh enters
    # it again during the bake, so the final write to it is deferred
    ticks, real = [], live.defer_write
    monkeypatch.setattr(live, "defer_write", lambda planned, name: real(
        planned, name, register=lambda f, first_interval: ticks.append(f)))
    d, ctx, outs = drive(ui_scene.radiosity.bake_settings(attribute="Later"), ticks=10_000,
                         after_start=lambda: (ob.mode == "OBJECT" and bpy.ops.object.mode_set(mode="EDIT")))
    assert outs[-1] == {"FINISHED"} and len(ticks) == 1
    assert any("Edit Mode" in m for _, m in d.reports)
    assert ticks[0]() == 0.5                          # still in Edit Mode: try again later
    bpy.ops.object.mode_set(mode="OBJECT")
    assert "Later" not in ob.data.color_attributes
    assert ticks[0]() is None                         # written, timer ends
    assert "Later" in ob.data.color_attributes
    assert "Later" in records.written_names(ob.data)
    assert all("Later" in o.data.color_attributes for o in meshes())


# --------------------------------------------------------------------------- clear

def test_clear_removes_exactly_what_was_written(ui_scene):
    originals = meshes()
    ob = originals[0]
    mine = ob.data.color_attributes.new("Mine", "BYTE_COLOR", "POINT")
    ob.data.color_attributes.new("Other GI", "FLOAT_COLOR", "CORNER")     # a name we never write
    before = {o.name: set(o.data.color_attributes.keys()) for o in meshes()}
    assert bpy.ops.radiosity.bake(tolerance=1e-3, attribute="GI") == {"FINISHED"}
    assert bpy.ops.radiosity.view(view="FFA") == {"FINISHED"}
    assert bpy.ops.radiosity.bake(tolerance=1e-3, to_new_meshes=True) == {"FINISHED"}
    generated = [o.name for o in bpy.context.scene.objects if o.get(records.GENERATED)]
    assert generated
    for o in originals:
        assert "GI" in o.data.color_attributes and "GI ffa" in o.data.color_attributes
    assert bpy.ops.radiosity.clear() == {"FINISHED"}
    assert not [o for o in bpy.context.scene.objects if o.name in generated]
    assert {o.name: set(o.data.color_attributes.keys()) for o in meshes()} == before
    assert all(records.WRITTEN not in o.data for o in meshes())
    assert ob.data.color_attributes["Mine"] == mine
    assert not bpy.ops.radiosity.view.poll()       # the session went with the bake


def test_loading_a_file_forgets_the_session(ui_scene, tmp_path):
    assert bpy.ops.radiosity.bake(tolerance=1e-3) == {"FINISHED"}
    assert bpy.ops.radiosity.view.poll()
    path = str(tmp_path / "baked.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    assert not state.SESSIONS and not bpy.ops.radiosity.view.poll()
    ob = [o for o in bpy.context.scene.objects if o.type == "MESH"][0]
    assert "Radiosity" in records.written_names(ob.data)      # the record is saved with the file
    assert bpy.ops.radiosity.clear() == {"FINISHED"}
    assert "Radiosity" not in ob.data.color_attributes


def test_record_is_per_mesh_and_deduplicated(ui_scene):
    m = meshes()[0].data
    for name in ("A", "B", "A"):
        records.record_written(m, name)
    assert records.written_names(m) == ["A", "B"]
    m[records.WRITTEN] = "not json"
    assert records.written_names(m) == []


# --------------------------------------------------------------------------- panel draw


def draw_all(scene):
    from interleaved_radiosity.ui import panel
    log = []
    ctx = types.SimpleNamespace(scene=scene)
    for cls in panel.classes:
        if hasattr(cls, "poll") and not cls.poll(ctx):
            continue
        cls.draw(types.SimpleNamespace(layout=FakeLayout(log)), ctx)
    return log


def test_panel_draws_every_setting_and_button(ui_scene):
    log = draw_all(ui_scene)
    props = {k for kind, k in log if kind == "prop"}
    from interleaved_radiosity.ui.props import BAKE_KEYS
    assert set(BAKE_KEYS) <= props
    ops = {k for kind, k in log if kind == "operator"}
    assert {"radiosity.bake", "radiosity.clear", "radiosity.reference", "radiosity.view",
            "radiosity.convergence"} <= ops
    assert bpy.ops.radiosity.bake(tolerance=1e-3) == {"FINISHED"}
    labels = " ".join(t or "" for kind, t in draw_all(ui_scene) if kind == "label")
    for word in ("Elements", "Triangles", "Steps", "shots", "gathers", "Rays", "Seconds",
                 "Unshot", "Estimated error", "p-error", "under-lit", "over-lit"):
        assert word in labels, word
    state.ACTIVE[ui_scene.name] = object()         # while baking: Stop instead of Bake
    try:
        ops = {k for kind, k in draw_all(ui_scene) if kind == "operator"}
        assert "radiosity.stop" in ops and "radiosity.bake" not in ops
    finally:
        state.ACTIVE.clear()


def test_adaptive_live_bake_and_its_reference(ui_scene):
    """Adaptive levels run blocking in the first tick; the reference uses their elements."""
    d, ctx, outs = drive(ui_scene.radiosity.bake_settings(method="shooting", tolerance=1e-3, adaptive_levels=1),
                         ticks=100)
    assert outs[-1] == {"FINISHED"} and ui_scene.radiosity_stats.stop_reason == "converged"
    n = ui_scene.radiosity_stats.elements
    assert n > state.SESSIONS[ui_scene.name].export.stats["faces"]
    assert bpy.ops.radiosity.reference() == {"FINISHED"}
    assert ui_scene.radiosity_stats.has_perror and ui_scene.radiosity_stats.perror < 0.05
    for o in meshes():
        assert np.isfinite(attribute(o)).all()


def test_file_saved_while_a_bake_runs(ui_scene, tmp_path, monkeypatch):
    """Saving mid-bake stores a consistent partial result; the bake goes on."""
    monkeypatch.setattr(live, "SLICE", 0.02)
    monkeypatch.setattr(live, "WRITE_EVERY", 0.0)
    d = Driver(slow_settings(ui_scene))
    ctx = types.SimpleNamespace(scene=ui_scene, window_manager=FakeWM(), workspace=FakeWorkspace(),
                                screen=None, evaluated_depsgraph_get=bpy.context.evaluated_depsgraph_get)
    timer = types.SimpleNamespace(type="TIMER", value="NOTHING", timer=d._timer)
    d.modal(ctx, types.SimpleNamespace(type="MOUSEMOVE", value="NOTHING", timer=None))
    assert d.modal(ctx, timer) == {"RUNNING_MODAL"}          # export; form factors start
    while d._live.building:
        assert d.modal(ctx, timer) == {"RUNNING_MODAL"}
    for _ in range(3):
        assert d.modal(ctx, timer) == {"RUNNING_MODAL"}
    path = str(tmp_path / "mid_bake.blend")
    assert bpy.ops.wm.save_as_mainfile(filepath=path, copy=True) == {"FINISHED"}
    assert d.modal(ctx, timer) == {"RUNNING_MODAL"}          # still baking after the save
    d.modal(ctx, types.SimpleNamespace(type="ESC", value="PRESS", timer=None))
    assert finish_ticks(d, ctx, timer) == {"FINISHED"}
    bpy.ops.wm.open_mainfile(filepath=path)
    saved = [o for o in bpy.context.scene.objects if o.type == "MESH"]
    assert saved
    for o in saved:
        c = attribute(o)[:, :3]
        assert np.isfinite(c).all() and (c >= 0).all()


def test_form_factors_run_off_the_main_thread(ui_scene, monkeypatch):
    """Ticks during the form factors return within a slice (the UI stays live); Esc then
    waits for them and keeps the solver's first state."""
    import threading
    gate = threading.Event()
    real = live.pipeline.make_solver

    def slow(prep, **kw):
        gate.wait(10)
        return real(prep, **kw)

    monkeypatch.setattr(live.pipeline, "make_solver", slow)
    d = Driver(ui_scene.radiosity.bake_settings())
    ctx = types.SimpleNamespace(scene=ui_scene, window_manager=FakeWM(), workspace=FakeWorkspace(),
                                screen=None, evaluated_depsgraph_get=bpy.context.evaluated_depsgraph_get)
    timer = types.SimpleNamespace(type="TIMER", value="NOTHING", timer=d._timer)
    d.modal(ctx, types.SimpleNamespace(type="MOUSEMOVE", value="NOTHING", timer=None))
    assert d.modal(ctx, timer) == {"RUNNING_MODAL"}
    for _ in range(3):
        assert d._live.building and d.modal(ctx, timer) == {"RUNNING_MODAL"}
    assert any(s and "computing form factors" in s for s in ctx.workspace.status)
    d.modal(ctx, types.SimpleNamespace(type="ESC", value="PRESS", timer=None))
    gate.set()
    assert finish_ticks(d, ctx, timer) == {"FINISHED"}
    st = ui_scene.radiosity_stats
    assert st.stop_reason == "cancelled" and st.elements > 0
    for o in meshes():
        c = attribute(o)[:, :3]
        assert np.isfinite(c).all() and (c >= 0).all()


# --------------------------------------------------------------------------- poll messages

def _refusal(op):
    """The reason Blender gives for a greyed-out operator (its poll_message_set), by calling it."""
    with pytest.raises(RuntimeError) as e:
        getattr(bpy.ops.radiosity, op)()
    msg = str(e.value).split(".poll() ", 1)[-1].strip()
    assert "context is incorrect" not in msg, (op, msg)       # Blender's default: no reason given
    assert msg[:1].isupper() and "\n" not in msg, (op, msg)
    return msg


def test_every_disabled_button_says_why(ui_scene, tmp_path):
    # no bake yet, or a file reopened: the in-memory bake is gone
    for op in ("reference", "view", "convergence", "write_light"):
        assert not getattr(bpy.ops.radiosity, op).poll(), op
        assert _refusal(op).startswith("Bake first: "), op
    assert "error views" in _refusal("view") and "reference" in _refusal("reference")
    assert "Bake" in _refusal("stop")
    assert any(kind == "label" and t and t.startswith("Bake first: ") for kind, t in draw_all(ui_scene))
    # while a bake runs: what changes the bake's attributes waits for it
    state.ACTIVE[ui_scene.name] = object()
    try:
        for op in ("bake", "clear", "reference", "view", "write_light"):
            assert not getattr(bpy.ops.radiosity, op).poll(), op
            assert _refusal(op) == state.RUNNING, op
        assert bpy.ops.radiosity.stop.poll()
    finally:
        state.ACTIVE.clear()
    # after a bake, a reopened file says "Bake first" again
    assert bpy.ops.radiosity.bake(tolerance=1e-3) == {"FINISHED"}
    for op in ("reference", "view", "convergence", "write_light"):
        assert getattr(bpy.ops.radiosity, op).poll(), op
    path = str(tmp_path / "baked.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    assert "opening a file forgets" in _refusal("view")


# --------------------------------------------------------------------------- cancel (Blender ends the bake)

def _start(settings):
    d = Driver(settings)
    ctx = types.SimpleNamespace(scene=bpy.context.scene, window_manager=FakeWM(), workspace=FakeWorkspace(),
                                screen=None, evaluated_depsgraph_get=bpy.context.evaluated_depsgraph_get)
    timer = types.SimpleNamespace(type="TIMER", value="NOTHING", timer=d._timer)
    assert d.modal(ctx, timer) == {"RUNNING_MODAL"}
    return d, ctx, timer


def _cleaned(d, ctx, timer):
    assert ctx.window_manager.removed is timer.timer and d._timer is None
    assert ctx.window_manager.ended and ctx.workspace.status[-1] is None
    assert not state.ACTIVE and not bpy.ops.radiosity.stop.poll()
    assert bpy.ops.radiosity.bake.poll()


def test_cancel_after_live_writes_cleans_up_and_keeps_them(ui_scene, monkeypatch):
    monkeypatch.setattr(live, "SLICE", 0.02)
    monkeypatch.setattr(live, "WRITE_EVERY", 0.0)       # a live write on every tick
    d, ctx, timer = _start(slow_settings(ui_scene))
    while d._live.building:
        assert d.modal(ctx, timer) == {"RUNNING_MODAL"}
    for _ in range(3):
        assert d.modal(ctx, timer) == {"RUNNING_MODAL"}
    assert d._live.live_written
    assert d.cancel(ctx) is None                       # Blender ignores cancel's return
    _cleaned(d, ctx, types.SimpleNamespace(timer=timer.timer))
    assert ui_scene.radiosity_stats.stop_reason == "cancelled"
    text = " ".join(m for _, m in d.reports)
    assert "nothing" not in text and "stays on" in text, d.reports
    for o in meshes():
        assert "Radiosity" in records.written_names(o.data)       # Clear finds them
        c = attribute(o)[:, :3]
        assert np.isfinite(c).all() and (c >= 0).all()
    assert bpy.ops.radiosity.bake(tolerance=1e-3) == {"FINISHED"}   # usable again


def test_cancel_during_form_factors_does_not_wait(ui_scene, monkeypatch):
    import threading
    import time
    gate = threading.Event()
    real = live.pipeline.make_solver
    monkeypatch.setattr(live.pipeline, "make_solver", lambda prep, **kw: (gate.wait(10), real(prep, **kw))[1])
    d, ctx, timer = _start(ui_scene.radiosity.bake_settings())
    assert d._live.building
    t = time.perf_counter()
    d.cancel(ctx)
    assert time.perf_counter() - t < 1.0
    _cleaned(d, ctx, timer)
    assert any("nothing was written" in m for _, m in d.reports)
    gate.set()
    d._live._builder.join(10)


def test_the_preview_is_written_while_the_links_build_and_esc_keeps_it(ui_scene, monkeypatch):
    """On the hierarchy the worker's preview (first bounce without links) is
    written live while the links build; Esc stops the links at their next
    round, promptly, and the preview is the bake's result."""
    import threading
    import time
    from interleaved_radiosity.solver.hierarchy import matrix
    gate = threading.Event()
    rounds = []
    real = matrix.refine

    def held(*a, progress=None, **k):
        def hook(stats):              # the links hold here (a long build) until Esc stops them
            rounds.append(1)
            while not gate.is_set():
                if progress(stats):
                    return True
                time.sleep(0.01)
            return progress(stats)
        return real(*a, progress=hook, **k)

    monkeypatch.setattr(matrix, "refine", held)
    monkeypatch.setattr(live, "SLICE", 0.02)
    writes = []
    real_write = live.LiveBake.write
    monkeypatch.setattr(live.LiveBake, "write",
                        lambda self, res, final: (writes.append((final, res.stats["steps"], res.history[-1]["kind"])),
                                                  real_write(self, res, final)))
    d, ctx, timer = _start(ui_scene.radiosity.bake_settings(storage="hierarchy"))
    t = time.perf_counter()
    while not d._live._preview_written:
        assert d.modal(ctx, timer) == {"RUNNING_MODAL"} and time.perf_counter() - t < 60
    assert d._live.building and writes == [(False, 0, "preview")]
    while not rounds:
        assert d.modal(ctx, timer) == {"RUNNING_MODAL"}
    assert any(s and "preview shown" in s for s in ctx.workspace.status)
    d.modal(ctx, types.SimpleNamespace(type="ESC", value="PRESS", timer=None))
    t = time.perf_counter()
    assert finish_ticks(d, ctx, timer) == {"FINISHED"}
    assert time.perf_counter() - t < 1.0
    gate.set()
    st = ui_scene.radiosity_stats
    assert st.stop_reason == "cancelled" and st.steps == 0 and st.elements > 0
    assert writes[-1] == (True, 0, "preview")
    assert not d._live.solver.built
    lit = 0
    for o in meshes():
        c = attribute(o)[:, :3]
        assert np.isfinite(c).all() and (c >= 0).all()
        lit += c.max() > 0
    assert lit >= len(meshes()) - 1      # the first bounce: all but the ceiling (it cannot see the lamp)


def test_modal_error_after_live_writes_does_not_say_nothing_written(ui_scene, monkeypatch):
    from interleaved_radiosity.operators.bridge.writeback import WritebackError
    monkeypatch.setattr(live, "SLICE", 0.02)
    monkeypatch.setattr(live, "WRITE_EVERY", 0.0)

    def fail(*a, **k):
        raise WritebackError("object 'x' changed since the export; nothing written")

    monkeypatch.setattr(live.pipeline, "finish", fail)
    d, ctx, outs = drive(slow_settings(ui_scene), ticks=3)
    assert d._live.live_written
    assert outs[-1] == {"FINISHED"}                   # the meshes changed: one undo step
    (kind, msg), = [r for r in d.reports if r[0] == {"ERROR"}]
    assert "nothing written" not in msg and "changed since the export" in msg and "stays on" in msg
    assert ctx.workspace.status[-1] is None and ctx.window_manager.ended and not state.ACTIVE


# --------------------------------------------------------------------------- UI text

def _ui_strings(scene):
    """Every name, description and label the add-on shows: operators, their and the
    scene's properties and enum items, the panels' labels."""
    out = []
    for name in dir(bpy.ops.radiosity):
        rna = getattr(bpy.ops.radiosity, name).get_rna_type()
        out += [("op", name, rna.name), ("op", name, rna.description)]
        for p in rna.properties:
            out += [("op prop", name, p.name), ("op prop", name, p.description)]
            out += [("item", name, t) for i in getattr(p, "enum_items", ()) for t in (i.name, i.description)]
    for group in ("radiosity", "radiosity_stats", "radiosity_output"):
        owner = getattr(scene, group, None)
        for p in (owner.bl_rna.properties if owner is not None else ()):
            out += [(group, p.identifier, p.name), (group, p.identifier, p.description)]
            out += [("item", p.identifier, t) for i in getattr(p, "enum_items", ()) for t in (i.name, i.description)]
    out += [("label", "", t) for kind, t in draw_all(scene) if kind == "label" and t]
    return out


def test_ui_text_is_us_english_and_names_no_cli_flags(ui_scene):
    assert bpy.ops.radiosity.bake(tolerance=1e-3) == {"FINISHED"}     # the statistics labels too
    texts = _ui_strings(ui_scene)
    assert len(texts) > 100
    bad = [t for t in texts if "colour" in t[2].lower() or " --" in t[2] or "=True" in t[2]]
    assert not bad, bad


def test_refusals_name_the_control(ui_scene):
    with pytest.raises(RuntimeError, match="The attribute name is empty: type a name in Attribute"):
        bpy.ops.radiosity.bake(attribute=" ")


def test_the_final_gather_runs_off_the_main_thread_and_esc_writes_element_values(ui_scene, monkeypatch):
    """The corners' final gather (a minute on a 200k-face scene) runs on a worker:
    ticks meanwhile return at once and show its progress; Esc during it stops it
    at the next block, and the bake ends with the element values written and a
    warning that says so."""
    import threading
    import time
    import importlib
    solve_mod = importlib.import_module("interleaved_radiosity.solver.solve")   # the package exports solve()
    gate = threading.Event()
    real = solve_mod.gather_corners

    def held(*a, on_block=None, **k):
        def hook(done, total):           # every block waits until Esc stops the gather
            while not gate.is_set():
                if on_block(done, total):
                    return True
                time.sleep(0.01)
            return on_block(done, total)
        return real(*a, on_block=hook, **k)

    monkeypatch.setattr(solve_mod, "gather_corners", held)
    monkeypatch.setattr(live, "SLICE", 0.02)
    d, ctx, timer = _start(ui_scene.radiosity.bake_settings(tolerance=1e-3))
    t = time.perf_counter()
    while not d._live.finishing:
        assert d.modal(ctx, timer) == {"RUNNING_MODAL"} and time.perf_counter() - t < 60
    for _ in range(3):
        t = time.perf_counter()
        assert d.modal(ctx, timer) == {"RUNNING_MODAL"}
        assert time.perf_counter() - t < 1.0
    assert any(s and "final gather at the corners" in s and "Esc" in s for s in ctx.workspace.status)
    d.modal(ctx, types.SimpleNamespace(type="ESC", value="PRESS", timer=None))
    assert finish_ticks(d, ctx, timer, limit=5.0) == {"FINISHED"}
    gate.set()
    st = ui_scene.radiosity_stats
    assert st.stop_reason == "converged"                 # the solve itself had finished
    res = state.SESSIONS[ui_scene.name].result
    assert res.corners is None
    assert any("final gather at the corners was stopped" in m for _, m in d.reports), d.reports
    _cleaned(d, ctx, timer)
    for o in meshes():
        c = attribute(o)[:, :3]
        assert np.isfinite(c).all() and (c >= 0).all() and c.max() > 0


def test_background_bake_prints_the_final_gather(ui_scene, capsys):
    assert bpy.ops.radiosity.bake("INVOKE_DEFAULT", tolerance=1e-3) == {"FINISHED"}
    out = capsys.readouterr().out
    assert "radiosity: final gather at the corners" in out and out.index("step") < out.index("final gather")

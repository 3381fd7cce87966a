"""The live (modal) bake with the bpy wheel, driven tick by tick: Stop and Esc,
live writes, the pipeline, Edit Mode, saving during a bake, the form factors,
the links and the final gather off the main thread, cancel and errors."""
import types

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import attribute, scene_meshes as meshes  # noqa: E402
from live_driver import Driver, FakeWM, FakeWorkspace, drive, finish_ticks, slow_settings  # noqa: E402

from interleaved_radiosity.operators.bake import live, state  # noqa: E402
from interleaved_radiosity.operators.bridge import records  # noqa: E402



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

"""Issue 16, the artist's side: the panels laid out after Cycles' Bake panel, in
the Sidebar and in Properties > Render; the menu entries; the add-on
preferences the bake uses; the bake operator that reads the scene's settings
(no redo panel); subsets as an option of the same bake; Compute Reference
cancellable with progress; the properties' names, descriptions, units and limits."""
import json
import threading
import types

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import FakeLayout, attribute, scene_meshes as meshes  # noqa: E402

import interleaved_radiosity  # noqa: E402
from interleaved_radiosity.operators.bake import live, preferences, reference, state, subset  # noqa: E402
from interleaved_radiosity.operators.bake import operator as bake_op  # noqa: E402
from interleaved_radiosity.operators.bridge import records  # noqa: E402
from interleaved_radiosity.ui import menu, panel, panel_output  # noqa: E402


def draw(cls, scene, details=None):
    log = []
    cls.draw(types.SimpleNamespace(layout=FakeLayout(log, details)), types.SimpleNamespace(scene=scene))
    return log


def select_only(*names):
    for o in bpy.context.scene.objects:
        o.select_set(o.name in names)


# --------------------------------------------------------------------------- layout

def test_bake_on_top_then_the_main_settings(ui_scene):
    details = []
    log = draw(panel.RADIOSITY_PT_bake, ui_scene, details)
    ops = [k for kind, k in log if kind == "operator"]
    assert ops[:2] == ["radiosity.bake", "radiosity.clear"]        # Bake (Stop) and Clear first
    assert log.index(("operator", "radiosity.bake")) < min(i for i, (kind, _) in enumerate(log) if kind == "prop")
    (bake_kw,) = [k for kind, name, k in details if name == "radiosity.bake"]
    assert bake_kw["icon"] == "RENDER_STILL"                        # Cycles' Bake icon
    props = [k for kind, k in log if kind == "prop"]
    order = ["method", "max_element_size", "attribute", "subset", "receivers"]
    assert [props.index(k) for k in order] == sorted(props.index(k) for k in order)
    # the rest lives in closed sub-panels
    for k in ("tolerance", "max_steps", "time_limit", "adaptive_levels", "smooth", "to_new_meshes",
              "single_user", "reference", "two_sided"):
        assert k not in props, k
    state.ACTIVE[ui_scene.name] = object()           # while baking: Stop instead of Bake, Clear greyed
    try:
        ops = [k for kind, k in draw(panel.RADIOSITY_PT_bake, ui_scene) if kind == "operator"]
        assert ops[0] == "radiosity.stop" and "radiosity.bake" not in ops
    finally:
        state.ACTIVE.clear()


def test_sub_panels_closed_by_default_and_cover_every_setting(ui_scene):
    from interleaved_radiosity.ui.props import BAKE_KEYS
    subs = {c.bl_label: c for c in panel.classes + panel_output.classes
            if getattr(c, "bl_parent_id", "") == "RADIOSITY_PT_bake"}
    assert list(subs) == ["Stopping", "Adaptive Meshing", "Advanced", "Statistics", "Error Views",
                          "See and Ship"]
    for label in ("Stopping", "Adaptive Meshing", "Advanced", "Error Views", "See and Ship"):
        assert "DEFAULT_CLOSED" in subs[label].bl_options, label
    assert "DEFAULT_CLOSED" not in subs["Statistics"].bl_options     # the results stay in view
    props = {k for kind, k in draw(panel.RADIOSITY_PT_bake, ui_scene) if kind == "prop"}
    for label in ("Stopping", "Adaptive Meshing", "Advanced"):
        props |= {k for kind, k in draw(subs[label], ui_scene) if kind == "prop"}
    assert set(BAKE_KEYS) <= props
    assert {"tolerance", "max_steps", "time_limit"} == {k for kind, k in draw(subs["Stopping"], ui_scene)
                                                        if kind == "prop"}
    assert "radiosity.reference" in {k for kind, k in draw(subs["Error Views"], ui_scene) if kind == "operator"}


def test_subset_controls_show_when_needed(ui_scene):
    s = ui_scene.radiosity
    assert s.subset == "ALL"
    props = {k for kind, k in draw(panel.RADIOSITY_PT_bake, ui_scene) if kind == "prop"}
    assert "subset" in props and "collection" not in props and "others" not in props
    s.subset = "COLLECTION"
    props = {k for kind, k in draw(panel.RADIOSITY_PT_bake, ui_scene) if kind == "prop"}
    assert {"collection", "others"} <= props


def test_properties_render_panel_draws_the_same(ui_scene):
    side, render = panel.RADIOSITY_PT_bake, panel.RADIOSITY_PT_render_bake
    assert (render.bl_space_type, render.bl_region_type, render.bl_context) == ("PROPERTIES", "WINDOW", "render")
    assert hasattr(bpy.types, "RADIOSITY_PT_render_bake")
    assert draw(side, ui_scene) == draw(render, ui_scene)
    by_parent = {}
    for c in panel.classes + panel_output.classes:
        by_parent.setdefault(getattr(c, "bl_parent_id", None), []).append(c)
    side_subs, render_subs = by_parent["RADIOSITY_PT_bake"], by_parent["RADIOSITY_PT_render_bake"]
    assert [c.bl_label for c in side_subs] == [c.bl_label for c in render_subs]
    for a, b in zip(side_subs, render_subs):
        assert b.bl_space_type == "PROPERTIES" and b.bl_context == "render"
        assert a.bl_options == b.bl_options
        ctx = types.SimpleNamespace(scene=ui_scene)
        if hasattr(a, "poll") and not a.poll(ctx):
            assert not b.poll(ctx)
            continue
        assert draw(a, ui_scene) == draw(b, ui_scene), a.bl_label


def test_see_and_ship_is_short(ui_scene):
    assert bpy.ops.radiosity.bake(tolerance=1e-3) == {"FINISHED"}
    assert len(records.records(ui_scene)) > panel_output.RECORDS_SHOWN
    log = draw(panel_output.RADIOSITY_PT_output, ui_scene)
    labels = [t for kind, t in log if kind == "label"]
    assert len(labels) == 1 + panel_output.RECORDS_SHOWN + 1        # count, a few records, "... more"
    assert labels[-1].startswith("... and ")
    assert len(log) <= 20, log
    assert "radiosity.bake_subset" not in {k for kind, k in log if kind == "operator"}
    assert not hasattr(bpy.ops.radiosity, "bake_subset") or \
        "bake_subset" not in dir(bpy.ops.radiosity)                 # subsets are the Bake's option now


# --------------------------------------------------------------------------- menus

def test_menu_entries_reach_bake_and_views(ui_scene):
    log = draw(menu.RADIOSITY_MT_menu, ui_scene)
    ops = [k for kind, k in log if kind == "operator"]
    assert ops[0] == "radiosity.bake"
    assert {"radiosity.stop", "radiosity.clear", "radiosity.reference", "radiosity.convergence",
            "radiosity.show_viewport", "radiosity.show_render"} <= set(ops)
    assert ops.count("radiosity.view") == len(panel.VIEWS)
    for host in menu.HOSTS:
        assert menu.draw_entry in getattr(bpy.types, host).draw._draw_funcs, host
    entry = []
    menu.draw_entry(types.SimpleNamespace(layout=FakeLayout(entry)), bpy.context)
    assert ("menu", "RADIOSITY_MT_menu") in entry


def test_menu_entries_go_with_unregister():
    interleaved_radiosity.register()
    interleaved_radiosity.unregister()
    for host in menu.HOSTS:
        assert menu.draw_entry not in getattr(getattr(bpy.types, host).draw, "_draw_funcs", []), host
    assert not hasattr(bpy.types, "RADIOSITY_MT_menu")
    assert not hasattr(bpy.types, "RADIOSITY_PT_render_bake")


# --------------------------------------------------------------------------- preferences

@pytest.fixture
def as_addon():
    """The add-on enabled as Blender enables it: an entry in Preferences > Add-ons,
    so AddonPreferences has somewhere to live."""
    prefs = bpy.context.preferences
    entry = prefs.addons.new()
    entry.module = preferences.ADDON
    yield entry
    prefs.addons.remove(entry)


def test_preferences_threads_and_memory_reach_the_bake(as_addon, ui_scene, tmp_path):
    from interleaved_radiosity.ui import prefs as prefs_mod
    assert prefs_mod.RadiosityPreferences.bl_idname == interleaved_radiosity.__name__ == preferences.ADDON
    p = as_addon.preferences
    assert p is not None and p.threads == 0 and p.memory_budget_mb == 8192.0
    r = ui_scene.render
    r.threads_mode, r.threads = "FIXED", 1             # 0 = follow Blender's render threads
    report = tmp_path / "r.json"
    assert bpy.ops.radiosity.bake(tolerance=1e-3, report_path=str(report)) == {"FINISHED"}
    opts = json.loads(report.read_text())["solver_options"]
    assert (opts["threads"], opts["memory_budget_mb"]) == (1, 8192.0)
    p.threads, p.memory_budget_mb = 3, 1234.0
    assert bpy.ops.radiosity.bake(tolerance=1e-3, report_path=str(report)) == {"FINISHED"}
    opts = json.loads(report.read_text())["solver_options"]
    assert (opts["threads"], opts["memory_budget_mb"]) == (3, 1234.0)
    assert ui_scene.radiosity.bake_settings().threads == 3            # the panel's settings too
    log = []
    prefs_mod.RadiosityPreferences.draw(types.SimpleNamespace(layout=FakeLayout(log), threads=0, bl_rna=p.bl_rna),
                                        types.SimpleNamespace(scene=ui_scene))
    assert {k for kind, k in log if kind == "prop"} == {"threads", "memory_budget_mb"}
    assert any(kind == "label" and "render threads: 1" in t for kind, t in log)


def test_without_preferences_the_defaults_hold(ui_scene):
    assert preferences.preferences() is None           # registered by a script, not as an add-on
    res = preferences.solve_resources()
    assert res == {"threads": ui_scene.render.threads, "memory_budget_mb": 8192.0}


# --------------------------------------------------------------------------- the bake operator

def test_bake_reads_the_scene_settings_and_has_no_redo_panel(ui_scene):
    rna = bpy.ops.radiosity.bake.get_rna_type()
    assert "REGISTER" not in bake_op.RADIOSITY_OT_bake.bl_options      # no Adjust Last Operation
    assert "UNDO" in bake_op.RADIOSITY_OT_bake.bl_options              # one undo step
    for k in ("method", "tolerance", "attribute", "subset", "report_path"):
        assert rna.properties[k].is_skip_save, k
    s = ui_scene.radiosity
    s.method, s.tolerance, s.attribute = "shooting", 1e-3, "SceneGI"
    assert bpy.ops.radiosity.bake() == {"FINISHED"}                    # as the panel's button
    for o in meshes():
        assert "SceneGI" in o.data.color_attributes
        assert records.read_record(o)["settings"]["method"] == "shooting"
    # a script's argument overrides the scene's setting for that call only
    assert bpy.ops.radiosity.bake(method="gathering") == {"FINISHED"}
    for o in meshes():
        rec = records.read_record(o)["settings"]
        assert rec["method"] == "gathering" and rec["attribute"] == "SceneGI"
        assert rec["tolerance"] == pytest.approx(1e-3)
    assert s.method == "shooting"
    assert bpy.ops.radiosity.bake() == {"FINISHED"}                    # not remembered (SKIP_SAVE)
    assert all(records.read_record(o)["settings"]["method"] == "shooting" for o in meshes())


def test_see_and_ship_output_light_is_written_by_the_bake(ui_scene):
    from interleaved_radiosity.operators.bridge.outputs import light_name
    ui_scene.radiosity_output.output = "LIGHT"
    assert bpy.ops.radiosity.bake(tolerance=1e-3) == {"FINISHED"}
    light = light_name("Radiosity")
    for o in meshes():
        assert light in o.data.color_attributes and light in records.written_names(o.data)
        assert records.read_record(o)["output"] == "LIGHT"
    assert bpy.ops.radiosity.clear() == {"FINISHED"}
    assert not any(light in o.data.color_attributes for o in meshes())


def test_scene_attribute_empty_is_refused(ui_scene):
    ui_scene.radiosity.attribute = "  "
    with pytest.raises(RuntimeError, match="The attribute name is empty: type a name in Attribute"):
        bpy.ops.radiosity.bake()


def test_subset_from_the_scene_in_the_blocking_bake(ui_scene):
    s = ui_scene.radiosity
    s.subset, s.tolerance = "SELECTED", 1e-3
    select_only()
    with pytest.raises(RuntimeError, match="Nothing selected: select the objects to bake, or set Objects to All"):
        bpy.ops.radiosity.bake()
    target = meshes()[0].name
    select_only(target)
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    baked = [o.name for o in meshes() if "Radiosity" in o.data.color_attributes]
    assert baked == [target]
    assert records.read_record(bpy.data.objects[target])["subset"] == "SELECTED"
    assert bpy.ops.radiosity.bake(subset="ALL") == {"FINISHED"}        # a script overrides it
    assert all("Radiosity" in o.data.color_attributes for o in meshes())


# ---- the live bake, driven tick by tick (the bpy wheel runs no event loop)

class FakeWM:
    def __init__(self):
        self.progress, self.timers, self.handlers = [], [], []

    def event_timer_add(self, step, window=None):
        t = object()
        self.timers.append(t)
        return t

    def event_timer_remove(self, t):
        self.removed = t

    def modal_handler_add(self, op):
        self.handlers.append(op)

    def progress_begin(self, a, b):
        self.began = (a, b)

    def progress_update(self, v):
        self.progress.append(v)

    def progress_end(self):
        self.ended = True


def fake_context(scene):
    ws = types.SimpleNamespace(status=[])
    ws.status_text_set = ws.status.append
    return types.SimpleNamespace(scene=scene, window_manager=FakeWM(), workspace=ws, screen=None,
                                 window=object(), view_layer=bpy.context.view_layer,
                                 preferences=bpy.context.preferences,
                                 evaluated_depsgraph_get=bpy.context.evaluated_depsgraph_get)


def timer_event(timer):
    return types.SimpleNamespace(type="TIMER", value="NOTHING", timer=timer)


ESC = types.SimpleNamespace(type="ESC", value="PRESS", timer=None)


class LiveDriver:
    """RADIOSITY_OT_bake's modal path on a stand-in `self` (as in test_blender_live)."""
    modal = bake_op.RADIOSITY_OT_bake.modal
    _end = bake_op.RADIOSITY_OT_bake._end

    def __init__(self):
        self.reports, self._started, self._timer = [], False, object()

    def report(self, kind, msg):
        self.reports.append((kind, msg))


def drive_live(scene, plan, monkeypatch):
    monkeypatch.setattr(live, "SLICE", 0.01)
    monkeypatch.setattr(live, "WRITE_EVERY", 0.0)          # a live write on every tick
    settings = plan[0]
    d = LiveDriver()
    d._live = live.LiveBake(bpy.context, settings, subset=plan[1])
    state.ACTIVE[scene.name] = d._live
    ctx = fake_context(scene)
    out = None
    for _ in range(10_000):
        out = bake_op.RADIOSITY_OT_bake.modal(d, ctx, timer_event(d._timer))
        if out != {"RUNNING_MODAL"}:
            break
    return d, out


@pytest.mark.parametrize("others", ["REFLECT", "SHADOW"])
def test_subset_is_an_option_of_the_live_bake(ui_scene, monkeypatch, others):
    """The live, cancellable bake honours the subset: only the selected object is
    written (live previews too), the others keep what they had."""
    assert bpy.ops.radiosity.bake(tolerance=1e-3, attribute="Before") == {"FINISHED"}
    target, other = meshes()[0].name, meshes()[1].name
    before = attribute(bpy.data.objects[other], "Before").copy()
    select_only(target)
    settings = ui_scene.radiosity.bake_settings(method="shooting", tolerance=1e-3, attribute="Before")
    plan = subset.plan_subset(bpy.context, settings, "SELECTED", others=others)
    d, out = drive_live(ui_scene, (settings, plan), monkeypatch)
    assert out == {"FINISHED"} and ui_scene.radiosity_stats.stop_reason == "converged"
    assert d._live.outcome.written == [target]
    assert d._live.live_written <= {target}
    np.testing.assert_array_equal(attribute(bpy.data.objects[other], "Before"), before)
    rec = records.read_record(bpy.data.objects[target])
    assert rec["subset"] == "SELECTED" and rec["others"] == others
    assert other in d._live.outcome.report["kept"]
    info = [m for kind, m in d.reports if kind == {"INFO"}]
    assert info and "baked 1 object(s)" in info[-1]
    assert not any("not in the baked subset" in m or "not a receiver" in m for _, m in d.reports)


# --------------------------------------------------------------------------- Compute Reference

class RefDriver:
    """RADIOSITY_OT_reference's modal path on a stand-in `self` (see the bake's Driver)."""
    _start = reference.RADIOSITY_OT_reference._start
    modal = reference.RADIOSITY_OT_reference.modal
    cancel = reference.RADIOSITY_OT_reference.cancel
    _end = reference.RADIOSITY_OT_reference._end
    _done = reference.RADIOSITY_OT_reference._done

    def __init__(self):
        self.reports = []

    def report(self, kind, msg):
        self.reports.append((kind, msg))


def test_reference_runs_with_progress(ui_scene):
    assert bpy.ops.radiosity.bake(method="shooting", tolerance=1e-3) == {"FINISHED"}
    ses = state.SESSIONS[ui_scene.name]
    assert ses.reference is None
    d, ctx = RefDriver(), fake_context(ui_scene)
    assert d._start(ctx, ses) == {"RUNNING_MODAL"}
    assert ctx.window_manager.handlers == [d] and ctx.window_manager.began == (0, 1000)
    assert state.ACTIVE[ui_scene.name] is d._job
    assert not bpy.ops.radiosity.bake.poll()                         # the bake waits for it
    with pytest.raises(RuntimeError, match="The reference is being computed: press Esc or Stop"):
        bpy.ops.radiosity.bake()
    assert any(kind == "progress" and t.startswith("Computing Reference")
               for kind, t in draw(bpy.types.RADIOSITY_PT_stats, ui_scene))
    out = None
    for _ in range(100_000):
        out = d.modal(ctx, timer_event(d._timer))
        if out != {"RUNNING_MODAL"}:
            break
        d._job._thread.join(0.01)
    assert out == {"FINISHED"}
    assert ses.reference is not None and ses.reference.shape == ses.result.radiosity.shape
    assert ui_scene.radiosity_stats.has_perror and ui_scene.radiosity_stats.perror < 0.05
    assert all(0 <= p <= 1000 for p in ctx.window_manager.progress)
    assert any(s and "computing the reference" in s for s in ctx.workspace.status)
    assert ctx.workspace.status[-1] is None and ctx.window_manager.ended and not state.ACTIVE
    # the same numbers as the blocking path
    ref = ses.reference.copy()
    reference.compute_reference(ses)
    np.testing.assert_allclose(ses.reference, ref, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("how", ["ESC", "STOP", "BLENDER"])
def test_reference_cancels_and_stores_nothing(ui_scene, monkeypatch, how):
    assert bpy.ops.radiosity.bake(method="shooting", tolerance=1e-3) == {"FINISHED"}
    ses = state.SESSIONS[ui_scene.name]
    gate, real = threading.Event(), reference.Solver
    monkeypatch.setattr(reference, "Solver", lambda *a, **k: (gate.wait(10), real(*a, **k))[1])
    d, ctx = RefDriver(), fake_context(ui_scene)
    d._start(ctx, ses)
    timer = d._timer
    assert d.modal(ctx, timer_event(timer)) == {"RUNNING_MODAL"}
    assert 0 <= d._job.progress() < 1
    if how == "BLENDER":
        assert d.cancel(ctx) is None
    else:
        if how == "ESC":
            assert d.modal(ctx, ESC) == {"PASS_THROUGH"}
        else:
            assert bpy.ops.radiosity.stop.poll() and bpy.ops.radiosity.stop() == {"FINISHED"}
        assert d.modal(ctx, timer_event(timer)) == {"CANCELLED"}
        assert any("nothing was stored" in m for _, m in d.reports)
    gate.set()
    assert d._job.take(wait=30) is None                              # the worker's result is dropped
    assert ses.reference is None and not ui_scene.radiosity_stats.has_perror
    assert ctx.window_manager.removed is timer and ctx.window_manager.ended
    assert ctx.workspace.status[-1] is None and not state.ACTIVE
    assert bpy.ops.radiosity.bake.poll()


def test_reference_errors_are_reported(ui_scene, monkeypatch):
    assert bpy.ops.radiosity.bake(method="shooting", tolerance=1e-3) == {"FINISHED"}
    ses = state.SESSIONS[ui_scene.name]

    def fail(*a, **k):
        raise MemoryError("the exact solve needs more than the Memory Budget")

    monkeypatch.setattr(reference, "Solver", fail)
    d, ctx = RefDriver(), fake_context(ui_scene)
    d._start(ctx, ses)
    d._job._thread.join(10)
    assert d.modal(ctx, timer_event(d._timer)) == {"CANCELLED"}
    assert [m for kind, m in d.reports if kind == {"ERROR"}] == ["the exact solve needs more than the Memory Budget"]
    assert ses.reference is None and not state.ACTIVE


# --------------------------------------------------------------------------- properties

def _all_properties(scene):
    for name in dir(bpy.ops.radiosity):
        for p in getattr(bpy.ops.radiosity, name).get_rna_type().properties:
            yield f"radiosity.{name}", p
    for group in ("radiosity", "radiosity_stats", "radiosity_output"):
        for p in getattr(scene, group).bl_rna.properties:
            yield group, p
    from interleaved_radiosity.ui.prefs import RadiosityPreferences
    for p in RadiosityPreferences.bl_rna.properties:
        yield "preferences", p


def test_every_property_and_item_is_described(ui_scene):
    missing = []
    for owner, p in _all_properties(ui_scene):
        if p.identifier in ("rna_type", "name", "bl_idname"):
            continue
        if not p.description.strip():
            missing.append((owner, p.identifier))
        for item in getattr(p, "enum_items", ()):
            if not item.description.strip():
                missing.append((owner, p.identifier, item.identifier))
    assert not missing, missing


def test_method_labels_units_and_limits(ui_scene):
    rna = ui_scene.radiosity.bl_rna.properties
    items = {i.identifier: (i.name, i.description) for i in rna["method"].enum_items}
    assert items["auto"][0] == "Automatic" and "fastest" in items["auto"][1]
    assert all(name != ident.capitalize() or ident in ("interleaved", "gathering", "overshooting", "exact")
               for ident, (name, _) in items.items())
    assert items["shooting"][0] == "Progressive Shooting"
    tol = rna["tolerance"]
    assert 0 < tol.soft_min < tol.default < tol.soft_max < tol.hard_max
    for k in ("max_element_size", "min_element_size"):
        assert (rna[k].subtype, rna[k].unit) == ("DISTANCE", "LENGTH"), k
        assert rna[k].soft_max > 0
    assert (rna["time_limit"].subtype, rna["time_limit"].unit) == ("TIME_ABSOLUTE", "TIME_ABSOLUTE")
    assert rna["time_limit"].soft_max > 0
    for k in ("max_steps", "max_elements", "adaptive_threshold"):
        assert rna[k].soft_max < rna[k].hard_max, k
    subsets = {i.identifier: i.name for i in rna["subset"].enum_items}
    assert subsets == {"ALL": "All", "SELECTED": "Selected Only", "COLLECTION": "Collection"}


def test_view_transforms_come_from_blender(ui_scene):
    from interleaved_radiosity.operators.show import display
    from interleaved_radiosity.ui import props_output
    vs = ui_scene.view_settings
    current = vs.view_transform
    names = display.view_transforms(ui_scene)
    assert vs.view_transform == current                      # nothing changed
    assert "Standard" in names and current in names and len(names) >= 3
    for v in names:                                          # each one Blender knows, by its own API
        assert bpy.types.UILayout.enum_item_name(vs, "view_transform", v) == v, v
    assert bpy.types.UILayout.enum_item_name(vs, "view_transform", "Not A Transform") == ""
    found = props_output._search_view_transforms(ui_scene.radiosity_output, bpy.context, "agx")
    assert found and all("agx" in v.lower() for v in found)
    assert ui_scene.radiosity_output.view_transform == "Standard"

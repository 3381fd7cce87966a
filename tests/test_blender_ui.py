"""UI with the bpy wheel: registration, polls, property ranges, Clear, the
bake records, the panel's drawing, the greyed-out buttons' reasons and the UI
text. The live (modal) bake is in test_blender_live.py."""
import types

import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import FakeLayout, scene_meshes as meshes  # noqa: E402

import interleaved_radiosity  # noqa: E402
from interleaved_radiosity.operators.bake import state  # noqa: E402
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

"""Bake what changed: subset bakes keep the other objects' results, light from
the whole scene, and leave a record on the objects that a saved .blend keeps."""
import json

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import area_mean, attribute  # noqa: E402

import interleaved_radiosity  # noqa: E402
from interleaved_radiosity.operators.bake import pipeline, state, subset  # noqa: E402
from interleaved_radiosity.operators.bake.settings import BakeSettings  # noqa: E402
from interleaved_radiosity.operators.bridge import build, export, records  # noqa: E402

CELL = 0.3          # coarse Cornell box: a bake takes well under a second


def settings(**kw):
    return BakeSettings(tolerance=1e-4, **kw)


@pytest.fixture(autouse=True)
def cornell():
    build.new_cornell_scene(CELL)
    yield
    state.SESSIONS.clear()        # the subset bake keeps its result for the views: not for other tests
    bpy.ops.wm.read_homefile(use_empty=True)


def select_only(*names):
    for o in bpy.context.scene.objects:
        o.select_set(o.name in names)


def test_reflect_subset_equals_full_bake_and_keeps_the_rest():
    ctx = bpy.context
    full = subset.bake_subset(ctx, settings())
    assert sorted(full.written) == sorted(o.name for o in ctx.scene.objects if o.type == "MESH")
    before = {o.name: attribute(o).copy() for o in ctx.scene.objects if o.type == "MESH"}

    # Change the tall block's colour, bake only it: the others keep their colours
    # bit for bit, the block gets exactly what a full bake of the changed scene gives.
    tall = bpy.data.objects["TallBlock"]
    bsdf = next(n for n in tall.active_material.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Base Color"].default_value = (0.9, 0.1, 0.1, 1.0)
    select_only("TallBlock")
    sub = subset.bake_subset(ctx, settings(), "SELECTED", others="REFLECT")
    assert sub.written == ["TallBlock"]
    for name, c in before.items():
        if name != "TallBlock":
            np.testing.assert_array_equal(attribute(bpy.data.objects[name]), c, err_msg=name)
    assert not np.allclose(attribute(tall), before["TallBlock"])
    subset_colours = attribute(tall).copy()
    subset.bake_subset(ctx, settings())              # reference: everything, changed scene
    np.testing.assert_allclose(subset_colours, attribute(tall), rtol=1e-6, atol=1e-7)

    # the report says what was baked and what was kept
    assert set(sub.report["baked"]) == {"TallBlock"}
    assert "Floor" in sub.report["kept"]
    assert sub.report["baked"]["TallBlock"]["others"] == "REFLECT"


def test_shadow_only_others_still_block_light():
    """Others as shadow casters only: the floor under the blocks is shadowed
    (darker than with the blocks hidden) but gets no bounce from the walls."""
    ctx = bpy.context
    select_only("Floor")
    shadowed = subset.bake_subset(ctx, settings(), "SELECTED", others="SHADOW")
    assert shadowed.written == ["Floor"]
    assert shadowed.report["settings"]["receivers"] == "SELECTED"
    floor = bpy.data.objects["Floor"]
    with_blocks = area_mean(floor, "Radiosity")
    # the selection was restored after the bake
    assert [o.name for o in ctx.scene.objects if o.select_get()] == ["Floor"]
    # reflection off the others missing: darker than the REFLECT bake
    subset.bake_subset(ctx, settings(), "SELECTED", others="REFLECT")
    assert (area_mean(floor, "Radiosity") > 1.2 * with_blocks).all()
    for n in ("TallBlock", "ShortBlock"):
        bpy.data.objects[n].hide_render = True
    subset.bake_subset(ctx, settings(), "SELECTED", others="SHADOW")
    assert (area_mean(floor, "Radiosity") > 1.01 * with_blocks).all()


def test_collection_subset_and_record_survives_save(tmp_path):
    ctx = bpy.context
    coll = bpy.data.collections.new("Blocks")
    ctx.scene.collection.children.link(coll)
    for n in ("TallBlock", "ShortBlock"):
        coll.objects.link(bpy.data.objects[n])
    out = subset.bake_subset(ctx, settings(method="gathering"), "COLLECTION", "Blocks",
                                  output="LIGHT")
    assert sorted(out.written) == ["ShortBlock", "TallBlock"]
    assert "Radiosity" not in bpy.data.objects["Floor"].data.color_attributes
    assert "Radiosity Light" in bpy.data.objects["TallBlock"].data.color_attributes
    path = tmp_path / "subset.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), check_existing=False)
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.wm.open_mainfile(filepath=str(path))
    recs = dict(records.records(bpy.context.scene))
    assert sorted(recs) == ["ShortBlock", "TallBlock"]
    r = recs["TallBlock"]
    assert r["subset"] == "COLLECTION:Blocks" and r["settings"]["method"] == "gathering"
    assert r["attributes"] == ["Radiosity", "Radiosity Light"]
    assert "gathering" in records.describe(r)
    json.dumps(r)


def test_refusals():
    ctx = bpy.context
    select_only()
    with pytest.raises(subset.SubsetError, match="Nothing selected"):
        subset.bake_subset(ctx, settings(), "SELECTED")
    with pytest.raises(subset.SubsetError, match="(?i)collection"):
        subset.bake_subset(ctx, settings(), "COLLECTION", "Nope")
    select_only("Floor")
    with pytest.raises(subset.SubsetError, match="new meshes"):
        subset.bake_subset(ctx, settings(to_new_meshes=True), "SELECTED")


def test_operator_uses_panel_settings(tmp_path):
    interleaved_radiosity.register()
    try:
        ctx = bpy.context
        ctx.scene.radiosity.method = "shooting"
        select_only("Back")
        report = tmp_path / "r.json"
        ctx.scene.radiosity.subset = "SELECTED"         # the panel's Objects: Selected Only
        assert bpy.ops.radiosity.bake(report_path=str(report)) == {"FINISHED"}
        rep = json.loads(report.read_text())
        assert list(rep["baked"]) == ["Back"] and rep["baked"]["Back"]["settings"]["method"] == "shooting"
        assert records.read_record(bpy.data.objects["Back"])["subset"] == "SELECTED"
        assert records.read_record(bpy.data.objects["Floor"]) is None
    finally:
        interleaved_radiosity.unregister()


def test_linked_duplicates_outside_the_subset_do_not_block_it():
    """Only written meshes can be wrong: the refusal runs after the subset filter."""
    short = bpy.data.objects["ShortBlock"]
    twin = bpy.data.objects.new("ShortTwin", short.data)       # a linked duplicate, off to the side
    twin.location = (5.0, 0.0, 0.0)
    bpy.context.scene.collection.objects.link(twin)
    bpy.context.view_layer.update()
    ctx = bpy.context
    with pytest.raises(export.ExportError, match="Linked duplicates"):
        subset.bake_subset(ctx, settings())                  # all: the shared mesh is written
    select_only("TallBlock")
    out = subset.bake_subset(ctx, settings(), "SELECTED", others="REFLECT")
    assert out.written == ["TallBlock"] and short.data is twin.data
    assert "Radiosity" not in short.data.color_attributes
    select_only("ShortBlock")                                     # its mesh is written: refused
    with pytest.raises(export.ExportError, match="Linked duplicates"):
        subset.bake_subset(ctx, settings(), "SELECTED", others="REFLECT")


def test_every_bake_path_leaves_a_record():
    interleaved_radiosity.register()
    try:
        meshes = [o for o in bpy.context.scene.objects if o.type == "MESH"]
        assert bpy.ops.radiosity.bake(tolerance=1e-3, method="shooting") == {"FINISHED"}
        for o in meshes:
            r = records.read_record(o)
            assert r["subset"] == "ALL" and r["settings"]["method"] == "shooting", o.name
        out = pipeline.run_bake(settings(method="gathering"))      # the CLI's path
        assert set(out.report["baked"]) == {o.name for o in meshes}
        assert all(records.read_record(o)["settings"]["method"] == "gathering" for o in meshes)
    finally:
        interleaved_radiosity.unregister()

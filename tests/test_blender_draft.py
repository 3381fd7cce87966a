"""The Draft quality from Blender's side: the panel draws it, the scene's setting
and the operator's argument reach the solver, the report says what it did, and
the command line takes --quality."""
import json
import types

import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import FakeLayout  # noqa: E402

from interleaved_radiosity.operators import cli  # noqa: E402
from interleaved_radiosity.ui import panel  # noqa: E402


def _report(tmp_path, **kw):
    path = tmp_path / "r.json"
    assert bpy.ops.radiosity.bake(tolerance=1e-3, report_path=str(path), **kw) == {"FINISHED"}
    return json.loads(path.read_text())


def test_the_panel_draws_the_quality_first(ui_scene):
    log = []
    panel.draw_bake(FakeLayout(log), types.SimpleNamespace(scene=ui_scene))
    props = [k for kind, k in log if kind == "prop"]
    assert props.index("quality") < props.index("method")
    assert ui_scene.radiosity.quality == "FULL"


def test_draft_from_the_scene_and_the_operator_reaches_the_solver(ui_scene, tmp_path):
    full = _report(tmp_path)
    assert full["settings"]["quality"] == "FULL" and full["solver_options"]["quality"] == "full"
    st = full["result"]["stats"]
    assert st["corner_points_gathered"] == st["corner_points"] > 0
    ui_scene.radiosity.quality = "DRAFT"                 # the panel's setting
    draft = _report(tmp_path)
    assert draft["settings"]["quality"] == "DRAFT"
    o = draft["solver_options"]
    assert (o["quality"], o["storage"], o["link_tolerance"]) == ("draft", "hierarchy", 5e-2)
    st = draft["result"]["stats"]
    assert st["storage"] == "hierarchy" and 0 < st["corner_points_gathered"] < st["corner_points"]
    ui_scene.radiosity.quality = "FULL"
    assert _report(tmp_path, quality="DRAFT")["solver_options"]["quality"] == "draft"    # an argument overrides


def test_the_command_line_takes_the_quality(capsys):
    a = cli.build_parser().parse_args(["bake", "in.blend", "--out", "o.blend", "--quality", "draft"])
    assert cli.settings_from_args(a).quality == "DRAFT"
    a = cli.build_parser().parse_args(["bake", "in.blend", "--out", "o.blend"])
    assert cli.settings_from_args(a).quality == "FULL"
    assert cli.main(["bake", "in.blend", "--out", "o.blend", "--quality", "rough"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--quality" in err[0] and "invalid choice" in err[0], err

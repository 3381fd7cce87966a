"""A closed room of six separate planes in Blender (issue 12): each wall its own
open mesh from bpy's grid primitive, so two_sided AUTO gives every face a back
element that sees nothing. It must bake like one closed mesh."""
import json
import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import attribute  # noqa: E402

from interleaved_radiosity.operators import cli  # noqa: E402
from interleaved_radiosity.operators.bake import pipeline  # noqa: E402
from interleaved_radiosity.operators.bake.settings import BakeSettings  # noqa: E402
from interleaved_radiosity.operators.bridge import build  # noqa: E402

WALLS = {   # name: (location, rotation) of a 1 m grid; the room spans [-0.5, 0.5]^3
    "Floor": ((0, 0, -0.5), (0, 0, 0)),
    "Ceiling": ((0, 0, 0.5), (math.pi, 0, 0)),
    "North": ((0, 0.5, 0), (math.pi / 2, 0, 0)),
    "South": ((0, -0.5, 0), (-math.pi / 2, 0, 0)),
    "East": ((0.5, 0, 0), (0, -math.pi / 2, 0)),
    "West": ((-0.5, 0, 0), (0, math.pi / 2, 0)),
}


@pytest.fixture(autouse=True)
def fresh_file():
    bpy.ops.wm.read_homefile(use_empty=True)
    yield
    bpy.ops.wm.read_homefile(use_empty=True)


def six_planes(rho, strength=1.0, cells=3):
    mat = build.principled_material("Wall", (rho, rho, rho), (1, 1, 1), strength)
    for name, (loc, rot) in WALLS.items():
        bpy.ops.mesh.primitive_grid_add(x_subdivisions=cells, y_subdivisions=cells, size=1.0,
                                        location=loc, rotation=rot)
        ob = bpy.context.object
        ob.name = name
        ob.data.materials.append(mat)
    bpy.context.view_layer.update()
    return [bpy.data.objects[n] for n in WALLS]


def test_six_planes_exact_furnace_at_rho_0999():
    walls = six_planes(0.999)
    out = pipeline.run_bake(BakeSettings(method="exact"))
    assert out.report["result"]["stats"]["closed"] is True
    assert out.report["scene"]["two_sided_faces"] == out.report["scene"]["faces"]   # AUTO: open meshes
    for ob in walls:
        c = attribute(ob)[:, :3]
        assert np.abs(c / (1.0 / (1 - 0.999)) - 1).max() < 1e-3, ob.name


def test_six_planes_default_bake_converges_at_rho_099():
    walls = six_planes(0.99)
    out = pipeline.run_bake(BakeSettings())
    r = out.report["result"]
    assert r["stop_reason"] == "converged" and r["converged"] and r["stats"]["closed"] is True
    assert r["final_unshot"] <= r["tolerance"]
    assert not any("not converged" in w for w in out.warnings)
    for ob in walls:
        c = attribute(ob)[:, :3]
        assert np.abs(c / (1.0 / (1 - 0.99)) - 1).max() < 0.01, ob.name


def test_a_bake_stopped_early_says_how_close_it_got(capsys, tmp_path):
    six_planes(0.99)
    src = tmp_path / "room.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(src), check_existing=False)
    rep = tmp_path / "r.json"
    assert cli.main(["bake", str(src), "--out", str(tmp_path / "o.blend"), "--report", str(rep),
                     "--max-steps", "500"]) == 0
    cap = capsys.readouterr()
    data = json.loads(rep.read_text())
    r = data["result"]
    assert r["stop_reason"] == "max_steps" and r["converged"] is False and r["final_unshot"] > r["tolerance"]
    warn = [ln for ln in cap.err.splitlines() if "not converged" in ln]
    assert len(warn) == 1 and "step limit (500 steps)" in warn[0] and f"{r['final_unshot']:.2e}" in warn[0]
    assert f"max_steps after {r['steps']} steps, unshot {r['final_unshot']:.2e} of tolerance 1e-04" in cap.out

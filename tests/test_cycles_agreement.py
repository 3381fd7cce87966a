"""Oracle: Blender's own Cycles path tracer baking the same scene to a colour attribute.

Cycles' COMBINED bake to a colour attribute stores outgoing radiance, the same
quantity we store (exitance / pi), so the two attributes sit side by side on the
same meshes and are compared as area-weighted means per object.

Measured here (cell 0.1 m, 248 elements, Cycles 64 samples, 2 threads): every
object and channel within 5.5% (floor -3..-4.5%, back wall +4..+5%, red wall
+5%; the light exactly). The gap is the discretisation: Cycles samples radiance
at the vertices, we store area-weighted element means.
"""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import area_mean  # noqa: E402

from interleaved_radiosity.operators.bake import pipeline  # noqa: E402
from interleaved_radiosity.operators.bake.settings import BakeSettings  # noqa: E402

from interleaved_radiosity.operators.bridge import build, oracle  # noqa: E402

pytestmark = pytest.mark.slow

TOLERANCE = 0.08            # relative, per object and channel


@pytest.fixture(autouse=True)
def fresh_file():
    bpy.ops.wm.read_homefile(use_empty=True)
    yield
    bpy.ops.wm.read_homefile(use_empty=True)


def cycles_bake(objs, name="Cycles", samples=64):
    oracle.cycles_bake(objs, name, samples, seed=1)


def test_cornell_box_agrees_with_cycles():
    objs = build.new_cornell_scene(0.1)          # black world, purely diffuse materials
    pipeline.run_bake(BakeSettings(method="interleaved", tolerance=1e-5))
    cycles_bake(objs)
    rows = []
    for o in objs:
        ours, ref = area_mean(o, "Radiosity"), area_mean(o, "Cycles")
        rows.append((o.name, ours, ref, ours / ref - 1))
    table = "\n".join(f"{n:10s} ours {np.round(a, 4)} cycles {np.round(b, 4)} rel {np.round(r, 3)}"
                      for n, a, b, r in rows)
    for name, ours, ref, rel in rows:
        assert np.all(np.abs(rel) < TOLERANCE), f"{name} disagrees with Cycles:\n{table}"


def test_furnace_agrees_with_cycles():
    """Closed box, all faces emitting 1 with reflectance 0.5: both give 1/(1-0.5) = 2."""
    from interleaved_radiosity.solver import scenes
    objs = build.add_scene_objects(scenes.closed_box(1.0, 3, reflectance=0.5, strength=1.0))
    build.black_world(bpy.context.scene)
    pipeline.run_bake(BakeSettings(method="gathering", tolerance=1e-7))
    cycles_bake(objs, samples=32)
    ours, ref = area_mean(objs[0], "Radiosity"), area_mean(objs[0], "Cycles")
    np.testing.assert_allclose(ours, 2.0, rtol=5e-3)
    np.testing.assert_allclose(ref, 2.0, rtol=0.05)


@pytest.mark.parametrize("kind", ["POINT", "AREA"])
def test_blender_lights_agree_with_cycles(kind):
    """Blender lights in Cycles' units: the Cornell box lit by a point or an area light.

    Measured: point within 3.2%, area within 4% per object and channel.
    Spot: Cycles' cone (kernel/light/spot.h: smoothstep((cos - cos_half) /
    ((1 - cos_half) x blend)), intensity P / 4 pi at radius 0) is the formula
    solver/lights.py uses. Measured at 0.1 m: a 70 degree cone with blend 0.3
    within 7% per object; a sharp 40 degree cone (blend 0) within 14%, and which
    object is over or under changes with the mesh (tall block +13% at 0.1 m,
    -13% at 0.05 m; short block -13% -> -1%): the cone edge crossing elements,
    i.e. discretisation, not the formula. Not compared here for that reason.
    The sun is compared on a finer mesh below.
    """
    objs = build.new_cornell_scene(0.1)
    bpy.data.objects.remove(bpy.data.objects["Light"])
    objs = [o for o in bpy.context.scene.objects if o.type == "MESH"]
    bpy.ops.object.light_add(type=kind, location=(0.278, 0.28, 0.45))
    light = bpy.context.object
    light.data.energy = 20.0
    light.data.color = (1.0, 0.9, 0.7)
    light.data.shadow_soft_size = 0.0
    if kind == "AREA":
        light.data.shape = "RECTANGLE"
        light.data.size, light.data.size_y = 0.13, 0.105
        light.location.z = 0.5
    pipeline.run_bake(BakeSettings(method="interleaved", tolerance=1e-5))
    cycles_bake(objs)
    for o in objs:
        ours, ref = area_mean(o, "Radiosity"), area_mean(o, "Cycles")
        rel = ours / ref - 1
        assert np.all(np.abs(rel) < TOLERANCE), f"{o.name}: ours {ours} cycles {ref}"


def test_sun_agrees_with_cycles_on_a_finer_mesh():
    """A sun shining in through the open front, Cycles angle 0 (a parallel light, as ours).

    Measured: cell 0.05 m within 3.1% on every object; at 0.1 m the back wall is
    21% over, because the shadow line of the ceiling's front edge crosses its
    elements (discretisation: the gap shrinks to 2% at 0.05 m). With Blender's
    default sun angle (0.53 degrees) Cycles is 3-6% darker on the directly lit
    floor and back wall (same at 256 samples); the solver ignores the angle.
    """
    import math
    build.new_cornell_scene(0.05)
    bpy.data.objects.remove(bpy.data.objects["Light"])
    objs = [o for o in bpy.context.scene.objects if o.type == "MESH"]
    bpy.ops.object.light_add(type="SUN", rotation=(math.radians(60), 0, 0))
    sun = bpy.context.object
    sun.data.energy, sun.data.angle = 2.0, 0.0
    pipeline.run_bake(BakeSettings(method="interleaved", tolerance=1e-5))
    cycles_bake(objs)
    for o in objs:
        ours, ref = area_mean(o, "Radiosity"), area_mean(o, "Cycles")
        rel = ours / ref - 1
        assert np.all(np.abs(rel) < 0.05), f"{o.name}: ours {ours} cycles {ref}"

"""Cycles as the outside oracle: an unbiased COMBINED bake to a colour attribute,
and the mesh reads that compare it with ours (tests and benchmarks share these).

Cycles' COMBINED bake to a colour attribute stores outgoing radiance, the same
quantity the add-on stores (exitance / pi). Unbiased means: diffuse bounces
high, clamping, denoising and adaptive sampling off (measured here: without
that Cycles is biased by more than the noise).
"""
from __future__ import annotations

import time

import bpy
import numpy as np


def attribute_colours(obj, name="Radiosity") -> np.ndarray:
    """(n_loops,4) float32 colours of a corner colour attribute."""
    attr = obj.data.color_attributes[name]
    buf = np.empty(len(attr.data) * 4, np.float32)
    attr.data.foreach_get("color", buf)
    return buf.reshape(-1, 4)


def corner_weights(mesh) -> np.ndarray:
    """Area/3 of every loop triangle at each of its corners, summed per loop."""
    mesh.calc_loop_triangles()
    nt = len(mesh.loop_triangles)
    loops = np.empty(nt * 3, np.int32)
    mesh.loop_triangles.foreach_get("loops", loops)
    area = np.empty(nt, np.float32)
    mesh.loop_triangles.foreach_get("area", area)
    w = np.zeros(len(mesh.loops))
    np.add.at(w, loops, np.repeat(area / 3.0, 3))
    return w


def cycles_bake(objs, name="Cycles", samples=64, seed=1, threads=2) -> float:
    """Bake `objs` with Cycles into a new FLOAT_COLOR corner attribute; seconds taken."""
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    c = scene.cycles
    c.device, c.samples, c.use_adaptive_sampling, c.use_denoising = "CPU", samples, False, False
    # glossy bounces too: a Principled BSDF's specular layer (Blender's default
    # material) takes its share of each bounce, and with no glossy bounces that
    # share was lost (a closed room of default Principled at 0.7: 2.178 against
    # 2.507 with them, 13% dark; ours, reading the base colour, 2.476)
    c.max_bounces = c.diffuse_bounces = c.glossy_bounces = 64
    c.transmission_bounces = c.transparent_max_bounces = 0
    c.sample_clamp_direct = c.sample_clamp_indirect = 0.0
    c.seed = seed
    scene.render.threads_mode, scene.render.threads = "FIXED", threads
    bpy.ops.object.select_all(action="DESELECT")
    for o in objs:
        attr = o.data.color_attributes.new(name, "FLOAT_COLOR", "CORNER")
        o.data.color_attributes.active_color = attr
        o.select_set(True)
    bpy.context.view_layer.objects.active = objs[0]
    t = time.perf_counter()
    if bpy.ops.object.bake(type="COMBINED", target="VERTEX_COLORS") != {"FINISHED"}:
        raise RuntimeError("Cycles bake failed")
    return time.perf_counter() - t

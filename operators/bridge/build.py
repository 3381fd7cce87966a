"""Built-in scenes (solver/scenes.py) -> Blender objects, and the demo camera."""
from __future__ import annotations

import math

import bpy
import numpy as np

from ...solver import scenes


def principled_material(name, base_color, emission_color=(0, 0, 0), emission_strength=0.0):
    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0) and not mat.use_nodes:   # use_nodes is always on in 5.0+
        mat.use_nodes = True
    bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Base Color"].default_value = (*base_color, 1.0)
    bsdf.inputs["Emission Color"].default_value = (*emission_color, 1.0)
    bsdf.inputs["Emission Strength"].default_value = emission_strength
    bsdf.inputs["Roughness"].default_value = 1.0
    # Purely diffuse, like the radiosity model: no specular layer (its white
    # ~4% reflection would tint the coloured walls' weak channels in Cycles).
    spec = bsdf.inputs.get("Specular IOR Level") or bsdf.inputs.get("Specular")
    if spec is not None:
        spec.default_value = 0.0
    mat.diffuse_color = (*base_color, 1.0)
    return mat


def add_scene_objects(objects, collection=None):
    """One mesh object and one material per `solver.scenes.SceneObject`.

    Each object gets the custom property ``radiosity_two_sided = False``: the
    solver's scenes are one-sided by construction (`scenes.to_arrays`). The
    Cornell room is separate wall planes open at the front, and its blocks have
    no bottom, so the automatic rule (open surfaces are two-sided) would add a
    back element to every face, all of them facing the void or the inside of
    a block where no light arrives: twice the elements for nothing.
    """
    if collection is None:
        collection = bpy.context.scene.collection
    out = []
    for so in objects:
        mesh = bpy.data.meshes.new(so.name)
        faces = [tuple(int(i) for i in (f[:3] if f[3] == f[2] else f)) for f in np.asarray(so.faces)]
        mesh.from_pydata([tuple(map(float, v)) for v in np.asarray(so.vertices)], [], faces)
        mesh.polygons.foreach_set("use_smooth", np.ones(len(mesh.polygons), bool))   # shade smooth
        mesh.update()
        mesh.materials.append(principled_material(
            so.name, so.base_color, so.emission_color, so.emission_strength))
        obj = bpy.data.objects.new(so.name, mesh)
        obj["radiosity_two_sided"] = False
        collection.objects.link(obj)
        out.append(obj)
    return out


def black_world(scene):
    world = scene.world or bpy.data.worlds.new("World")
    scene.world = world
    tree = world.node_tree
    if tree is not None:
        bg = next((n for n in tree.nodes if n.type == "BACKGROUND"), None)
        if bg is not None:
            bg.inputs["Color"].default_value = (0, 0, 0, 1)
            bg.inputs["Strength"].default_value = 0.0
    world.color = (0, 0, 0)
    return world


def cornell_camera(scene):
    """The classic Cornell box camera (35 mm lens, 25 mm film), looking along +Y."""
    cam = bpy.data.cameras.new("Camera")
    cam.lens = 35.0
    cam.sensor_fit = "HORIZONTAL"
    cam.sensor_width = 25.0
    obj = bpy.data.objects.new("Camera", cam)
    obj.location = (0.278, -0.800, 0.273)
    obj.rotation_euler = (math.pi / 2, 0.0, 0.0)
    scene.collection.objects.link(obj)
    scene.camera = obj
    return obj


def cornell_objects(cell_size=0.05, light_strength=15.0, cut_ceiling=True):
    """solver.scenes.cornell_box: with `cut_ceiling` the ceiling is gridded along the
    light's outline (the light hangs 0.1 mm under it and emits from both sides)."""
    return scenes.cornell_box(cell_size, light_strength, cut_ceiling=cut_ceiling)


def new_cornell_scene(cell_size=0.05, light_strength=15.0, cut_ceiling=True):
    """Empty the file, then build the Cornell box with a camera and a black world."""
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    objs = add_scene_objects(cornell_objects(cell_size, light_strength, cut_ceiling))
    black_world(scene)
    cornell_camera(scene)
    return objs

"""Scenes built the way a user builds them, with bpy operators only.

Nothing here imports the add-on: the point is to measure it on geometry it
did not make. Each builder empties the file and returns a `Scene`: the mesh
objects in a fixed order (so corners line up between runs and bakes), the
emitters among them, and the parameters that define it (the truth cache key).

- `user_cornell`: walls, floor and ceiling as separate open planes
  (`primitive_plane_add` + Edit Mode subdivide), two subdivided cubes standing
  on the gridded floor, an emissive quad just under the ceiling. Flat shaded
  (Blender's default), unit scale, a 1 m box open at the front.
- `imported_room`: a room written as OBJ + MTL (one quad per wall, walls
  overlapping 5 mm at the corners, a light quad 1 cm under a one-quad
  ceiling, two boxes), brought in with Blender's own OBJ importer, optionally
  subdivided per object in Edit Mode afterwards.

Materials are Principled BSDF with Specular IOR Level 0 and roughness 1: the
radiosity model is purely diffuse, and Cycles' default specular layer would
add a ~4% reflection the bake cannot have (that would measure the model, not
the bake).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import bpy

WHITE, RED, GREEN = (0.73, 0.73, 0.73), (0.63, 0.065, 0.05), (0.14, 0.45, 0.09)
LAMP = (1.0, 0.85, 0.6)


@dataclass
class Scene:
    name: str
    objects: list            # bpy mesh objects, fixed order
    emitters: set            # names of emitting objects
    params: dict = field(default_factory=dict)
    # one quad per wall: every corner of an overlapping wall is hidden behind its
    # neighbour, so Cycles' corners are black there; object means are then
    # compared with this finer scene's truth (the same surfaces, subdivided)
    object_truth_from: str | None = None


def _empty_file():
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    # black world: the add-on has no sky light, and an open box would let
    # Cycles' grey default world in
    world = bpy.data.worlds.new("World")
    scene.world = world
    world.color = (0, 0, 0)
    bg = next((n for n in world.node_tree.nodes if n.type == "BACKGROUND"), None) if world.node_tree else None
    if bg is not None:
        bg.inputs["Color"].default_value = (0, 0, 0, 1)
        bg.inputs["Strength"].default_value = 0.0
    return scene


def make_diffuse(mat, base=None, emission=None, strength=0.0):
    """Purely diffuse Principled BSDF; emission strength is radiance (W/sr/m2 per unit colour)."""
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    if base is not None:
        bsdf.inputs["Base Color"].default_value = (*base, 1.0)
        mat.diffuse_color = (*base, 1.0)
    bsdf.inputs["Roughness"].default_value = 1.0
    bsdf.inputs["Specular IOR Level"].default_value = 0.0
    if emission is not None:
        bsdf.inputs["Emission Color"].default_value = (*emission, 1.0)
        bsdf.inputs["Emission Strength"].default_value = strength
    return mat


def _material(name, base, emission=None, strength=0.0):
    return make_diffuse(bpy.data.materials.new(name), base, emission, strength)


def _subdivide(obj, cuts):
    """Edit Mode > select all > Subdivide, as a user does it."""
    if cuts <= 0:
        return
    bpy.ops.object.select_all(action="DESELECT")
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    bpy.ops.mesh.subdivide(number_cuts=cuts)
    bpy.ops.object.mode_set(mode="OBJECT")


def _plane(name, location, rotation, scale, cuts, mat):
    bpy.ops.mesh.primitive_plane_add(size=1.0, location=location, rotation=rotation)
    obj = bpy.context.object
    obj.name = obj.data.name = name
    obj.scale = scale
    obj.data.materials.append(mat)
    _subdivide(obj, cuts)
    return obj


def _block(name, centre, size, angle_deg, cuts, mat):
    """A cube scaled in Object Mode (unapplied scale, as users leave it), bottom on z = 0."""
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(centre[0], centre[1], size[2] / 2),
                                    rotation=(0, 0, math.radians(angle_deg)))
    obj = bpy.context.object
    obj.name = obj.data.name = name
    obj.scale = size
    obj.data.materials.append(mat)
    _subdivide(obj, cuts)
    return obj


def user_cornell(cuts: int = 29, block_cuts: int = 4, lamp_gap: float = 0.005, strength: float = 15.0) -> Scene:
    """1 m Cornell-style box, open at the front (-Y); 5 planes of (cuts+1)^2 quads.

    cuts=29: 5 x 900 wall quads + 2 x 150 block quads + the lamp = 4,801 quads.
    """
    _empty_file()
    white, red, green = _material("White", WHITE), _material("Red", RED), _material("Green", GREEN)
    lamp = _material("Lamp", (0, 0, 0), LAMP, strength)
    h = math.pi / 2
    objs = [
        _plane("Floor", (0.5, 0.5, 0.0), (0, 0, 0), (1, 1, 1), cuts, white),
        _plane("Ceiling", (0.5, 0.5, 1.0), (math.pi, 0, 0), (1, 1, 1), cuts, white),
        _plane("Back", (0.5, 1.0, 0.5), (h, 0, 0), (1, 1, 1), cuts, white),
        _plane("Left", (0.0, 0.5, 0.5), (0, h, 0), (1, 1, 1), cuts, red),
        _plane("Right", (1.0, 0.5, 0.5), (0, -h, 0), (1, 1, 1), cuts, green),
        _block("ShortBlock", (0.33, 0.35), (0.3, 0.3, 0.3), -17, block_cuts, white),
        _block("TallBlock", (0.66, 0.65), (0.3, 0.3, 0.6), 17, block_cuts, white),
        # the lamp faces down, `lamp_gap` under the ceiling
        _plane("Lamp", (0.5, 0.5, 1.0 - lamp_gap), (math.pi, 0, 0), (0.25, 0.2, 1), 0, lamp),
    ]
    # obj.scale set from Python leaves matrix_world stale until the next update
    # (the lamp, never edited, would be read at scale 1)
    bpy.context.view_layer.update()
    return Scene("user_cornell", objs, {"Lamp"},
                 {"cuts": cuts, "block_cuts": block_cuts, "lamp_gap": lamp_gap, "strength": strength})


# ---------------------------------------------------------------- OBJ room
ROOM = (4.0, 3.0, 2.5)             # x, y, z metres
OVERLAP = 0.005                    # walls run 5 mm past each other at the corners
LIGHT_GAP = 0.01                   # light quad 1 cm under the one-quad ceiling
_ROOM_MTL = {"Floor": (0.35, 0.30, 0.25), "Wall": (0.75, 0.73, 0.68), "Blue": (0.40, 0.50, 0.70),
             "Box": (0.60, 0.55, 0.45)}


def _room_quads():
    """{object: (material, [quad corners])}, Z up, quads counter-clockwise seen from the front."""
    L, W, H = ROOM
    o = OVERLAP
    quads = {
        "Floor": ("Floor", [[(-o, -o, 0), (L + o, -o, 0), (L + o, W + o, 0), (-o, W + o, 0)]]),
        "Ceiling": ("Wall", [[(-o, -o, H), (-o, W + o, H), (L + o, W + o, H), (L + o, -o, H)]]),
        "WallS": ("Wall", [[(-o, 0, H + o), (L + o, 0, H + o), (L + o, 0, -o), (-o, 0, -o)]]),
        "WallN": ("Wall", [[(L + o, W, H + o), (-o, W, H + o), (-o, W, -o), (L + o, W, -o)]]),
        "WallW": ("Blue", [[(0, W + o, H + o), (0, -o, H + o), (0, -o, -o), (0, W + o, -o)]]),
        "WallE": ("Wall", [[(L, -o, H + o), (L, W + o, H + o), (L, W + o, -o), (L, -o, -o)]]),
    }
    cx, cy, z = L / 2, W / 2, H - LIGHT_GAP
    quads["Light"] = ("Light", [[(cx - 0.5, cy - 0.3, z), (cx - 0.5, cy + 0.3, z),
                                 (cx + 0.5, cy + 0.3, z), (cx + 0.5, cy - 0.3, z)]])   # faces down
    quads["BoxLow"] = ("Box", _box((0.6, 0.5, 0.0), (1.4, 1.3, 0.8)))
    quads["BoxTall"] = ("Box", _box((2.8, 1.8, 0.0), (3.4, 2.4, 1.6)))
    return quads


def _box(lo, hi):
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    c = [(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0),
         (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)]
    faces = ((0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (2, 3, 7, 6), (1, 2, 6, 5), (3, 0, 4, 7))
    return [[c[i] for i in f] for f in faces]


def write_room_obj(path, strength=10.0):
    """OBJ (Y up, as exporters write it) + MTL; the light's emission as Ke."""
    mtl = os.path.splitext(path)[0] + ".mtl"
    with open(mtl, "w") as f:
        for name, kd in _ROOM_MTL.items():
            f.write(f"newmtl {name}\nKd {kd[0]} {kd[1]} {kd[2]}\nKs 0 0 0\nillum 1\n\n")
        f.write("newmtl Light\nKd 0 0 0\nKs 0 0 0\n"
                f"Ke {LAMP[0] * strength} {LAMP[1] * strength} {LAMP[2] * strength}\nillum 1\n")
    lines = [f"mtllib {os.path.basename(mtl)}"]
    nv = 0
    for name, (mat, quads) in _room_quads().items():
        # one vertex per position within an object (a box is closed, as exporters write it)
        index = {}
        for q in quads:
            for v in q:
                index.setdefault(tuple(v), len(index))
        lines += [f"o {name}", f"usemtl {mat}", "s off"]
        # Z up -> Y up: (x, y, z) -> (x, z, -y); the importer's default axes map it back
        lines += [f"v {x:.6f} {z:.6f} {-y:.6f}" for x, y, z in index]
        lines += ["f " + " ".join(str(nv + index[tuple(v)] + 1) for v in q) for q in quads]
        nv += len(index)
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")
    return path


def imported_room(cuts: int = 0, strength: float = 10.0, workdir: str = "benchmarks/out") -> Scene:
    """The OBJ room through `bpy.ops.wm.obj_import`, then `cuts` Edit Mode cuts per object."""
    _empty_file()
    os.makedirs(workdir, exist_ok=True)
    path = write_room_obj(os.path.join(workdir, "truth_room.obj"), strength)
    bpy.ops.wm.obj_import(filepath=path, use_split_objects=True, use_split_groups=True)
    objs = sorted((o for o in bpy.context.scene.objects if o.type == "MESH"), key=lambda o: o.name)
    for mat in bpy.data.materials:
        # the importer maps Ke to Emission Color at strength 1 (radiance = Ke) and
        # sets a specular layer from its defaults: keep the colours, drop the specular
        make_diffuse(mat)
    for o in objs:
        _subdivide(o, cuts)
    bpy.context.view_layer.update()
    name = "imported_room" if cuts == 0 else f"imported_room_sub{cuts}"
    return Scene(name, objs, {"Light"}, {"cuts": cuts, "strength": strength, "room": ROOM,
                                         "overlap": OVERLAP, "light_gap": LIGHT_GAP},
                 object_truth_from=None if cuts else "imported_room_sub15")


BUILDERS = {
    "user_cornell": lambda: user_cornell(),
    "imported_room": lambda: imported_room(0),
    "imported_room_sub15": lambda: imported_room(15),
}

"""Scenes generated in code: the classic Cornell box and simple test enclosures.

Each scene is a list of `SceneObject`s (named quad meshes with one material),
which the Blender side turns into objects and the solver side into arrays with
`to_arrays`. Blender's convention: Z up, metres.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .scene import SceneArrays

# Cornell box data (Cornell University Program of Computer Graphics), in mm,
# with Y up; converted below to metres, Z up.
_WHITE = (0.73, 0.73, 0.73)
_RED = (0.63, 0.065, 0.05)
_GREEN = (0.14, 0.45, 0.091)

_WALLS = {
    "floor": [(552.8, 0, 0), (0, 0, 0), (0, 0, 559.2), (549.6, 0, 559.2)],
    "ceiling": [(556.0, 548.8, 0), (556.0, 548.8, 559.2), (0, 548.8, 559.2), (0, 548.8, 0)],
    "back": [(549.6, 0, 559.2), (0, 0, 559.2), (0, 548.8, 559.2), (556.0, 548.8, 559.2)],
    "right": [(0, 0, 559.2), (0, 0, 0), (0, 548.8, 0), (0, 548.8, 559.2)],
    "left": [(552.8, 0, 0), (549.6, 0, 559.2), (556.0, 548.8, 559.2), (556.0, 548.8, 0)],
}
_WALL_COLOUR = {"floor": _WHITE, "ceiling": _WHITE, "back": _WHITE, "right": _GREEN, "left": _RED}
_LIGHT = [(343.0, 548.7, 227.0), (343.0, 548.7, 332.0), (213.0, 548.7, 332.0), (213.0, 548.7, 227.0)]
_SHORT_BLOCK = [
    [(130.0, 165.0, 65.0), (82.0, 165.0, 225.0), (240.0, 165.0, 272.0), (290.0, 165.0, 114.0)],
    [(290.0, 0.0, 114.0), (290.0, 165.0, 114.0), (240.0, 165.0, 272.0), (240.0, 0.0, 272.0)],
    [(130.0, 0.0, 65.0), (130.0, 165.0, 65.0), (290.0, 165.0, 114.0), (290.0, 0.0, 114.0)],
    [(82.0, 0.0, 225.0), (82.0, 165.0, 225.0), (130.0, 165.0, 65.0), (130.0, 0.0, 65.0)],
    [(240.0, 0.0, 272.0), (240.0, 165.0, 272.0), (82.0, 165.0, 225.0), (82.0, 0.0, 225.0)],
]
_TALL_BLOCK = [
    [(423.0, 330.0, 247.0), (265.0, 330.0, 296.0), (314.0, 330.0, 456.0), (472.0, 330.0, 406.0)],
    [(423.0, 0.0, 247.0), (423.0, 330.0, 247.0), (472.0, 330.0, 406.0), (472.0, 0.0, 406.0)],
    [(472.0, 0.0, 406.0), (472.0, 330.0, 406.0), (314.0, 330.0, 456.0), (314.0, 0.0, 456.0)],
    [(314.0, 0.0, 456.0), (314.0, 330.0, 456.0), (265.0, 330.0, 296.0), (265.0, 0.0, 296.0)],
    [(265.0, 0.0, 296.0), (265.0, 330.0, 296.0), (423.0, 330.0, 247.0), (423.0, 0.0, 247.0)],
]


@dataclass
class SceneObject:
    """A named mesh of planar quads (or triangles, with the last index repeated)."""
    name: str
    vertices: np.ndarray            # (v,3)
    faces: np.ndarray               # (f,4) vertex indices, counter-clockwise seen from the front
    base_color: tuple = (0.8, 0.8, 0.8)
    emission_color: tuple = (0.0, 0.0, 0.0)
    emission_strength: float = 0.0  # Cycles units: radiance; exitance = pi * strength
    meta: dict = field(default_factory=dict)


def _to_blender(p):
    p = np.asarray(p, float) / 1000.0
    return np.stack([p[..., 0], p[..., 2], p[..., 1]], axis=-1)


def grid_quad(corners, cell_size):
    """Split a planar quad into a grid of roughly `cell_size` cells."""
    c = np.asarray(corners, float)
    nu = max(1, int(np.ceil(max(np.linalg.norm(c[1] - c[0]), np.linalg.norm(c[2] - c[3])) / cell_size)))
    nv = max(1, int(np.ceil(max(np.linalg.norm(c[3] - c[0]), np.linalg.norm(c[2] - c[1])) / cell_size)))
    u = np.linspace(0, 1, nu + 1)[None, :, None]
    v = np.linspace(0, 1, nv + 1)[:, None, None]
    pts = ((1 - u) * (1 - v) * c[0] + u * (1 - v) * c[1] + u * v * c[2] + (1 - u) * v * c[3]).reshape(-1, 3)
    idx = np.arange((nu + 1) * (nv + 1)).reshape(nv + 1, nu + 1)
    faces = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], axis=-1).reshape(-1, 4)
    return pts, faces


def _orient(corners, outward_from=None, inward_to=None):
    """Order quad corners so the normal points away from / towards a point."""
    c = np.asarray(corners, float)
    n = np.cross(c[1] - c[0], c[2] - c[0])
    centre = c.mean(axis=0)
    ref = (centre - outward_from) if outward_from is not None else (inward_to - centre)
    return c if np.dot(n, ref) > 0 else c[::-1].copy()


def _mesh_from_quads(name, quads, cell_size, **material):
    verts, faces, off = [], [], 0
    for q in quads:
        p, f = grid_quad(q, cell_size)
        verts.append(p)
        faces.append(f + off)
        off += len(p)
    return SceneObject(name, np.concatenate(verts), np.concatenate(faces), **material)


def _ceiling_cut_around_light(ceiling_quad, light_quad):
    """The ceiling as 3 x 3 rectangles whose edges follow the light's outline.

    The light hangs 0.1 mm under the ceiling and emits from both sides (as
    Cycles' mesh emission does). A ceiling element straddling the light's
    outline would spread the energy trapped in that gap over its whole area
    and leak it into the room (measured against Cycles: benchmarks/README.md);
    cut along the outline, that energy stays above the light.
    """
    c, lq = np.asarray(ceiling_quad), np.asarray(light_quad)
    xs = np.unique(np.round([c[:, 0].min(), lq[:, 0].min(), lq[:, 0].max(), c[:, 0].max()], 9))
    ys = np.unique(np.round([c[:, 1].min(), lq[:, 1].min(), lq[:, 1].max(), c[:, 1].max()], 9))
    z = float(c[:, 2].mean())
    down = np.cross(c[1] - c[0], c[2] - c[0])[2] < 0
    quads = []
    for x0, x1 in zip(xs[:-1], xs[1:]):
        for y0, y1 in zip(ys[:-1], ys[1:]):
            q = np.array([(x0, y0, z), (x1, y0, z), (x1, y1, z), (x0, y1, z)])
            quads.append(q[::-1].copy() if down else q)
    return quads


def cornell_box(cell_size: float = 0.05, light_strength: float = 15.0,
                cut_ceiling: bool = True) -> list[SceneObject]:
    """The classic Cornell box, in metres, Z up, gridded to about `cell_size`.

    `cell_size=0.05` gives 926 quads, 0.025 gives 3,363. The light is a
    quad 0.1 mm under the ceiling with a black base colour, emitting
    `light_strength` (Cycles' Emission Strength) in a warm white. The ceiling
    is cut along the light's outline (see _ceiling_cut_around_light).
    """
    centre = _to_blender((278.0, 274.4, 279.6))
    objs = []
    light = _orient(_to_blender(_LIGHT), inward_to=centre)
    for name, quad in _WALLS.items():
        q = _orient(_to_blender(quad), inward_to=centre)
        quads = _ceiling_cut_around_light(q, light) if name == "ceiling" and cut_ceiling else [q]
        objs.append(_mesh_from_quads(name.capitalize(), quads, cell_size, base_color=_WALL_COLOUR[name]))
    for name, block in (("ShortBlock", _SHORT_BLOCK), ("TallBlock", _TALL_BLOCK)):
        faces = [_to_blender(q) for q in block]
        mid = np.concatenate(faces).mean(axis=0)
        mid[2] = np.concatenate(faces)[:, 2].max() / 2
        quads = [_orient(q, outward_from=mid) for q in faces]
        objs.append(_mesh_from_quads(name, quads, cell_size, base_color=_WHITE))
    objs.append(_mesh_from_quads("Light", [light], cell_size, base_color=(0.0, 0.0, 0.0),
                                 emission_color=(1.0, 0.85, 0.6), emission_strength=light_strength))
    return objs


def closed_box(size: float = 1.0, cells: int = 4, reflectance=0.5, strength: float = 1.0) -> list[SceneObject]:
    """An inward-facing closed cube where every face emits and reflects alike."""
    s = size
    corners = np.array([[0, 0, 0], [s, 0, 0], [s, s, 0], [0, s, 0],
                        [0, 0, s], [s, 0, s], [s, s, s], [0, s, s]], float)
    quads_idx = [(0, 1, 2, 3), (4, 5, 6, 7), (0, 1, 5, 4), (2, 3, 7, 6), (1, 2, 6, 5), (0, 3, 7, 4)]
    centre = np.full(3, s / 2)
    quads = [_orient(corners[list(q)], inward_to=centre) for q in quads_idx]
    rho = tuple(np.broadcast_to(np.asarray(reflectance, float), (3,)))
    return [_mesh_from_quads("Box", quads, s / cells, base_color=rho,
                             emission_color=(1.0, 1.0, 1.0), emission_strength=strength)]


def six_plane_room(size: float = 1.0, cells: int = 4, reflectance=0.5, strength: float = 1.0) -> list[SceneObject]:
    """closed_box as users often model it: each wall its own (open) plane.

    Blender's two_sided AUTO makes every face of an open mesh two-sided, so
    each wall also gets back elements, which face the void and see nothing:
    pass `two_sided=True` to to_arrays for that.
    """
    (box,) = closed_box(size, cells, reflectance, strength)
    per = len(box.faces) // 6
    names = ("Floor", "Ceiling", "Front", "Back", "Right", "Left")
    walls = []
    for k, name in enumerate(names):
        f = box.faces[k * per:(k + 1) * per]
        used, inv = np.unique(f, return_inverse=True)
        walls.append(SceneObject(name, box.vertices[used], inv.reshape(f.shape), box.base_color,
                                 box.emission_color, box.emission_strength))
    return walls


def to_arrays(objects: list[SceneObject], lights=(), two_sided_emitters: bool = True,
              two_sided: bool = False) -> SceneArrays:
    """Triangulate the quads (fan) into solver arrays; one face per quad.

    The face order is object by object, quad by quad. Emitters are two-sided
    by default, as Cycles' mesh emission is; `two_sided=True` makes every face
    two-sided (what two_sided AUTO does to open meshes in Blender).
    """
    verts, tris, tri_face, rho, em = [], [], [], [], []
    voff = foff = 0
    for obj in objects:
        f = np.asarray(obj.faces)
        a = np.stack([f[:, 0], f[:, 1], f[:, 2]], axis=1)
        b = np.stack([f[:, 0], f[:, 2], f[:, 3]], axis=1)
        keep_b = f[:, 3] != f[:, 2]
        tris.append(np.concatenate([a, b[keep_b]]) + voff)
        ids = np.arange(len(f)) + foff
        tri_face.append(np.concatenate([ids, ids[keep_b]]))
        rho.append(np.tile(obj.base_color, (len(f), 1)))
        e = np.pi * obj.emission_strength * np.asarray(obj.emission_color, float)
        em.append(np.tile(e, (len(f), 1)))
        verts.append(np.asarray(obj.vertices, float))
        voff += len(obj.vertices)
        foff += len(f)
    em_all = np.concatenate(em)
    return SceneArrays(
        vertices=np.concatenate(verts), triangles=np.concatenate(tris),
        tri_face=np.concatenate(tri_face), face_reflectance=np.concatenate(rho),
        face_emission=em_all,
        face_two_sided=((em_all.max(axis=1) > 0) & two_sided_emitters) | two_sided,
        lights=list(lights))

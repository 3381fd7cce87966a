"""A furnished floor of a building, built in code at a target face count (issue 13).

    floor = furnished_floor(200_000)          # Floor: .arrays (SceneArrays), .face_object, ...

The floor (Z up, metres): a corridor along X with rooms on both sides, each
room 5 x 6 x 3 m with a door to the corridor (reveals through the 12 cm
wall), four desks with a monitor and a chair each, two bookshelves with
books, four 60 cm ceiling lamps hanging 1 cm under the ceiling (emitting
down, two-sided as Cycles' mesh emission is, black base colour); the
corridor has one lamp per room. Every room, the corridor and every piece of
furniture is its own object with one reflectance, drawn per object from a
range per kind (0.2-0.8; white 0.8 ceilings).

Every surface is a planar rectangle gridded into quads of about `cell`
(what Edit Mode subdivide makes of a plane), each quad one face of two
triangles; ceilings are cut along the lamps' outlines first (as the Cornell
box's ceiling is: solver/scenes.py _ceiling_cut_around_light). The face
count is hit by choosing the number of rooms (more rooms, more furniture:
~ sqrt(target)) and then the cell size (bisection on the exact count,
which is a closed formula per rectangle), within TOLERANCE of the target.

Variants:
- ``walls="rooms"`` (default): each room is an inward-facing closed shell
  (walls, floor, ceiling and the doorway's reveals meet edge to edge); no
  face is hidden inside a wall. Faces are one-sided, emitters two-sided.
- ``walls="planes"``: every wall of every room is its own object, a plane
  running OVERLAP (5 mm) past its neighbours at the corners and through the
  floor and ceiling, as imported data often is; walls are two-sided (what
  Blender's two_sided AUTO makes of open planes).
- ``sun=True``: a window in every room's outer wall (30 cm reveals to the
  outside, which is empty) and a SunLight shining into the south rooms.

Built vectorised: 1M faces take about a second (benchmarks/README.md).
No bpy here; the OBJ writer is `write_obj` (benchmarks/floor_import.py
brings the file into Blender).
"""
from __future__ import annotations

import argparse
import os
import time
from dataclasses import dataclass, field

import numpy as np

from interleaved_radiosity.solver.scene import SceneArrays, SunLight

H = 3.0                 # storey height (floor to ceiling)
ROOM = (5.0, 6.0)       # room interior, x and y
CORRIDOR = 2.4          # corridor interior width
WALL = 0.12             # interior wall thickness (door reveals)
OUTER_WALL = 0.3        # window reveals' depth
DOOR = (0.6, 1.5, 2.1)  # door from / to (along the wall, from the room's west side), height
WINDOW = (1.2, 3.8, 0.9, 2.3)   # window along the outer wall, and from / to height
LAMP = 0.6              # lamp side
LAMP_GAP = 0.01         # lamps hang this far under the ceiling
LAMP_COLOUR = (1.0, 0.95, 0.85)
OVERLAP = 0.005         # walls="planes": walls run this far past each other
TOLERANCE = 0.10        # achieved faces within this of the target
SUN_DIRECTION = (0.25, 0.55, -0.8)   # the way the light travels: from the south, high

# reflectance range per kind (low, high); the ceiling is white
KINDS = {"floor": (0.2, 0.35), "ceiling": (0.8, 0.8), "walls": (0.55, 0.75), "desk": (0.35, 0.6),
         "chair": (0.2, 0.5), "monitor": (0.2, 0.25), "shelf": (0.3, 0.6), "books": (0.2, 0.7),
         "lamps": (0.0, 0.0)}

# box faces: bottom, top, -y, +y, -x, +x
BOTTOM, TOP, FRONT, BACK, LEFT, RIGHT = range(6)


@dataclass
class Floor:
    """The scene, and which object each face belongs to."""
    arrays: SceneArrays
    face_object: np.ndarray         # (F,) object index of each face
    object_names: list              # (O,) unique names, e.g. "S2.desk1", "corridor.walls"
    object_kind: list               # (O,) "floor", "ceiling", "walls", "desk", "chair", ...
    object_colour: np.ndarray       # (O,3) base colour (reflectance)
    object_strength: np.ndarray     # (O,) Cycles emission strength (radiance per unit colour)
    quads: np.ndarray               # (F,4) vertex ids of each face, counter-clockwise seen from its front
    cell: float                     # grid cell size used
    params: dict = field(default_factory=dict)

    @property
    def n_faces(self) -> int:
        return len(self.quads)

    def face_area(self) -> np.ndarray:
        return face_areas(self.arrays)

    def object_means(self, face_values, face_weight=None) -> np.ndarray:
        """(O, ...) area-weighted (or `face_weight`-weighted) mean of a per-face quantity per object."""
        w = self.face_area() if face_weight is None else np.asarray(face_weight, float)
        v = np.asarray(face_values, float).reshape(len(w), -1)
        num = np.zeros((len(self.object_names), v.shape[1]))
        np.add.at(num, self.face_object, v * w[:, None])
        den = np.bincount(self.face_object, weights=w, minlength=len(self.object_names))
        return num / np.where(den > 0, den, 1.0)[:, None]


def face_areas(arrays: SceneArrays) -> np.ndarray:
    """(F,) area of each face (sum of its triangles)."""
    t = np.asarray(arrays.vertices, float)[np.asarray(arrays.triangles)]
    a = 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
    return np.bincount(np.asarray(arrays.tri_face), weights=a, minlength=arrays.n_faces)


# --------------------------------------------------------------------------- rectangles

class _Rects:
    """Rectangles (origin, U, V; front normal U x V), each on one object."""

    def __init__(self):
        self.o, self.u, self.v, self.obj = [], [], [], []
        self.names, self.kinds, self.two_sided = [], [], []

    def object(self, name, kind, two_sided=False):
        self.names.append(name)
        self.kinds.append(kind)
        self.two_sided.append(two_sided)
        return len(self.names) - 1

    def add(self, o, u, v, obj):
        o, u, v = (np.atleast_2d(np.asarray(x, float)) for x in (o, u, v))
        o, u, v = np.broadcast_arrays(o, u, v)
        self.o.append(o)
        self.u.append(u)
        self.v.append(v)
        self.obj.append(np.broadcast_to(np.asarray(obj), (len(o),)))

    def facing(self, o, u, v, normal, obj):
        """Add with U and V swapped where U x V does not point along `normal`."""
        o, u, v = (np.atleast_2d(np.asarray(x, float)) for x in (o, u, v))
        o, u, v = np.broadcast_arrays(o, u, v)
        flip = (np.cross(u, v) @ np.asarray(normal, float)) < 0
        self.add(o, np.where(flip[:, None], v, u), np.where(flip[:, None], u, v), obj)

    def boxes(self, lo, hi, obj, skip=()):
        """Outward faces of axis-aligned boxes (B,3) lo / hi; `skip`: face ids not made
        (a face resting on or touching something)."""
        lo, hi = np.atleast_2d(np.asarray(lo, float)), np.atleast_2d(np.asarray(hi, float))
        s = hi - lo
        ex, ey, ez = s * [1, 0, 0], s * [0, 1, 0], s * [0, 0, 1]
        faces = [(lo, ey, ex), (lo + ez, ex, ey), (lo, ex, ez), (lo + ey, ez, ex), (lo, ez, ey), (lo + ex, ey, ez)]
        obj = np.broadcast_to(np.asarray(obj), (len(lo),))
        for k, (o, u, v) in enumerate(faces):
            if k not in skip:
                self.add(o, u, v, obj)

    def arrays(self):
        return (np.concatenate(self.o), np.concatenate(self.u), np.concatenate(self.v),
                np.concatenate(self.obj).astype(np.int64))


def _cuts(lengths, cell):
    return np.maximum(1, np.ceil(lengths / cell - 1e-9)).astype(np.int64)


def _count(lu, lv, cell):
    return int((_cuts(lu, cell) * _cuts(lv, cell)).sum())


def _grid(o, u, v, nu, nv):
    """Vertices and quads of every rectangle gridded nu x nv, vectorised over rectangles."""
    R = len(o)
    nvert = (nu + 1) * (nv + 1)
    vstart = np.concatenate([[0], np.cumsum(nvert)[:-1]])
    rid = np.repeat(np.arange(R), nvert)
    local = np.arange(nvert.sum()) - vstart[rid]
    i, j = local % (nu[rid] + 1), local // (nu[rid] + 1)
    P = o[rid] + u[rid] * (i / nu[rid])[:, None] + v[rid] * (j / nv[rid])[:, None]
    nface = nu * nv
    fstart = np.concatenate([[0], np.cumsum(nface)[:-1]])
    frid = np.repeat(np.arange(R), nface)
    fl = np.arange(nface.sum()) - fstart[frid]
    row = nu[frid] + 1
    base = vstart[frid] + (fl // nu[frid]) * row + fl % nu[frid]
    quads = np.stack([base, base + 1, base + 1 + row, base + row], axis=1)
    return P, quads, frid


# --------------------------------------------------------------------------- the floor plan

def _wall(R, obj, o, a, n, length, openings=(), reveal=0.0, extend=0.0):
    """A vertical wall from `o` along unit `a` for `length`, height H, front facing `n`,
    with rectangular openings (s0, s1, z0, z1) (s along the wall); each opening gets
    reveals `reveal` deep behind the wall (away from n). `extend`: the wall runs this
    much further at both ends and through the floor and the ceiling."""
    o, a, n = (np.asarray(x, float) for x in (o, a, n))
    ez = np.array([0.0, 0.0, 1.0])
    openings = sorted(openings)
    lo_s, hi_s, lo_z, hi_z = -extend, length + extend, -extend, H + extend
    cuts = [lo_s] + [s for op in openings for s in op[:2]] + [hi_s]
    rects = []      # (s0, s1, z0, z1) in wall coordinates
    for k, (s0, s1) in enumerate(zip(cuts[:-1], cuts[1:])):
        if k % 2 == 1:          # the strip of opening k // 2
            _, _, z0, z1 = openings[k // 2]
            if z0 > 0:
                rects.append((s0, s1, lo_z, z0))
            if z1 < H:
                rects.append((s0, s1, z1, hi_z))
        elif s1 > s0:
            rects.append((s0, s1, lo_z, hi_z))
    r = np.array(rects, float)
    R.facing(o + np.outer(r[:, 0], a) + np.outer(r[:, 2], ez), np.outer(r[:, 1] - r[:, 0], a),
             np.outer(r[:, 3] - r[:, 2], ez), n, obj)
    if reveal > 0:
        depth = -n * reveal
        for s0, s1, z0, z1 in openings:
            p0, p1 = o + a * s0, o + a * s1
            R.facing(p0 + ez * z0, ez * (z1 - z0), depth, a, obj)           # jambs face into the opening
            R.facing(p1 + ez * z0, ez * (z1 - z0), depth, -a, obj)
            R.facing(p0 + ez * z1, a * (s1 - s0), depth, -ez, obj)          # head
            R.facing(p0 + ez * z0, a * (s1 - s0), depth, ez, obj)           # sill / threshold


def _ceiling(R, obj, x0, x1, y0, y1, lamps):
    """The ceiling (facing down) cut along the lamps' outlines (lamps: (k,4) x0 x1 y0 y1)."""
    xs = np.unique(np.round(np.concatenate([[x0, x1], lamps[:, 0], lamps[:, 1]]), 9))
    ys = np.unique(np.round(np.concatenate([[y0, y1], lamps[:, 2], lamps[:, 3]]), 9))
    gx0, gy0 = np.meshgrid(xs[:-1], ys[:-1], indexing="ij")
    gx1, gy1 = np.meshgrid(xs[1:], ys[1:], indexing="ij")
    o = np.stack([gx0.ravel(), gy0.ravel(), np.full(gx0.size, H)], 1)
    u = np.stack([np.zeros(gx0.size), (gy1 - gy0).ravel(), np.zeros(gx0.size)], 1)
    v = np.stack([(gx1 - gx0).ravel(), np.zeros(gx0.size), np.zeros(gx0.size)], 1)
    R.add(o, u, v, obj)                 # u = +y, v = +x: normal -z


def _lamps(R, obj, lamps):
    k = len(lamps)
    o = np.stack([lamps[:, 0], lamps[:, 2], np.full(k, H - LAMP_GAP)], 1)
    R.add(o, np.stack([np.zeros(k), lamps[:, 3] - lamps[:, 2], np.zeros(k)], 1),
          np.stack([lamps[:, 1] - lamps[:, 0], np.zeros(k), np.zeros(k)], 1), obj)   # facing down


def _floor_rect(R, obj, x0, x1, y0, y1):
    R.add((x0, y0, 0.0), (x1 - x0, 0, 0), (0, y1 - y0, 0), obj)


def _lamp_grid(x0, x1, y0, y1, nx, ny):
    cx = x0 + (x1 - x0) * (np.arange(nx) + 0.5) / nx
    cy = y0 + (y1 - y0) * (np.arange(ny) + 0.5) / ny
    cx, cy = (g.ravel() for g in np.meshgrid(cx, cy, indexing="ij"))
    h = LAMP / 2
    return np.stack([cx - h, cx + h, cy - h, cy + h], 1)


def _furniture(R, prefix, x0, y0, y1, corridor_at_y1, rng):
    """Desks, chairs, monitors, shelves and books of one room, laid out in a frame
    with ly measured from the corridor wall (mirrored for the south rooms)."""
    def to_world(lo, hi):
        lo, hi = np.atleast_2d(np.asarray(lo, float)), np.atleast_2d(np.asarray(hi, float))
        wlo, whi = lo + [x0, 0, 0], hi + [x0, 0, 0]
        if corridor_at_y1:
            wlo[:, 1], whi[:, 1] = y1 - hi[:, 1], y1 - lo[:, 1]
        else:
            wlo[:, 1], whi[:, 1] = y0 + lo[:, 1], y0 + hi[:, 1]
        return wlo, whi

    def boxes(obj, lo, hi, skip=()):
        R.boxes(*to_world(lo, hi), obj, skip)

    d = 0
    for dx0 in (1.3, 3.1):
        for dy0 in (1.8, 3.4):
            dx1, dy1 = dx0 + 1.4, dy0 + 0.7
            desk = R.object(f"{prefix}.desk{d}", "desk")
            boxes(desk, (dx0, dy0, 0.72), (dx1, dy1, 0.75))
            legs = np.array([(dx0 + 0.05, dy0 + 0.05), (dx1 - 0.10, dy0 + 0.05),
                             (dx0 + 0.05, dy1 - 0.10), (dx1 - 0.10, dy1 - 0.10)])
            boxes(desk, np.c_[legs, np.zeros(4)], np.c_[legs + 0.05, np.full(4, 0.72)], skip=(BOTTOM, TOP))
            mon = R.object(f"{prefix}.monitor{d}", "monitor")
            mx = dx0 + 0.7
            boxes(mon, (mx - 0.025, dy1 - 0.2, 0.75), (mx + 0.025, dy1 - 0.15, 0.85), skip=(BOTTOM, TOP))
            boxes(mon, (mx - 0.3, dy1 - 0.21, 0.85), (mx + 0.3, dy1 - 0.15, 1.2))
            chair = R.object(f"{prefix}.chair{d}", "chair")
            cx, cy0 = dx0 + 0.7 + rng.uniform(-0.2, 0.2), dy0 - 0.55
            boxes(chair, (cx - 0.225, cy0, 0.43), (cx + 0.225, cy0 + 0.45, 0.48))
            cl = np.array([(cx - 0.21, cy0 + 0.015), (cx + 0.18, cy0 + 0.015),
                           (cx - 0.21, cy0 + 0.405), (cx + 0.18, cy0 + 0.405)])
            boxes(chair, np.c_[cl, np.zeros(4)], np.c_[cl + 0.03, np.full(4, 0.43)], skip=(BOTTOM, TOP))
            boxes(chair, (cx - 0.225, cy0, 0.48), (cx + 0.225, cy0 + 0.03, 0.93), skip=(BOTTOM,))
            d += 1
    for k, sy0 in enumerate((2.2, 3.2)):
        sy1 = sy0 + 0.9
        shelf = R.object(f"{prefix}.shelf{k}", "shelf")
        boxes(shelf, [(0.02, sy0, 0), (0.02, sy1 - 0.02, 0)], [(0.42, sy0 + 0.02, 2.0), (0.42, sy1, 2.0)],
              skip=(BOTTOM,))
        zb = np.array([0.05, 0.45, 0.9, 1.35, 1.8])   # the lowest board 5 cm above the floor
        nb = len(zb)
        boxes(shelf, np.c_[np.full(nb, 0.03), np.full(nb, sy0 + 0.02), zb],
              np.c_[np.full(nb, 0.42), np.full(nb, sy1 - 0.02), zb + 0.02], skip=(FRONT, BACK, LEFT))
        boxes(shelf, (0.02, sy0 + 0.02, 0.0), (0.03, sy1 - 0.02, 2.0), skip=(BOTTOM, FRONT, BACK))
        books = R.object(f"{prefix}.books{k}", "books")
        lo, hi = [], []
        for z in zb[:-1] + 0.02:
            y = sy0 + 0.04
            for _ in range(3):
                w, h, dd = rng.uniform(0.12, 0.24), rng.uniform(0.2, 0.34), rng.uniform(0.2, 0.3)
                lo.append((0.05, y, z))
                hi.append((0.05 + dd, y + w, z + h))
                y += w + 0.03
        boxes(books, lo, hi, skip=(BOTTOM,))


def _plan(n_side, walls, sun, rng):
    """All rectangles of a floor with n_side rooms on each side of the corridor."""
    R = _Rects()
    RX, RY = ROOM
    planes = walls == "planes"
    ext = OVERLAP if planes else 0.0
    step = RX + WALL
    cy0, cy1 = RY + WALL, RY + WALL + CORRIDOR
    doors = [(i * step + DOOR[0], i * step + DOOR[1]) for i in range(n_side)]

    def room_walls(prefix, x0, x1, y0, y1, openings, reveals):
        """openings / reveals: {side: [(s0, s1, z0, z1)], side: depth} with sides S N W E."""
        specs = {"S": ((x0, y0, 0), (1, 0, 0), (0, 1, 0), x1 - x0), "N": ((x0, y1, 0), (1, 0, 0), (0, -1, 0), x1 - x0),
                 "W": ((x0, y0, 0), (0, 1, 0), (1, 0, 0), y1 - y0), "E": ((x1, y0, 0), (0, 1, 0), (-1, 0, 0), y1 - y0)}
        obj = None if planes else R.object(f"{prefix}.walls", "walls")
        for side, (o, a, n, length) in specs.items():
            wobj = R.object(f"{prefix}.wall{side}", "walls", two_sided=True) if planes else obj
            _wall(R, wobj, o, a, n, length, openings.get(side, ()), reveals.get(side, 0.0), ext)

    # corridor
    cx1 = n_side * step - WALL
    room_walls("corridor", 0.0, cx1, cy0, cy1,
               {"S": [(a, b, 0.0, DOOR[2]) for a, b in doors], "N": [(a, b, 0.0, DOOR[2]) for a, b in doors]}, {})
    _floor_rect(R, R.object("corridor.floor", "floor"), 0.0, cx1, cy0, cy1)
    lamps = np.array([((i + 0.5) * step - LAMP / 2, (i + 0.5) * step + LAMP / 2,
                       (cy0 + cy1 - LAMP) / 2, (cy0 + cy1 + LAMP) / 2) for i in range(n_side)])
    _ceiling(R, R.object("corridor.ceiling", "ceiling"), 0.0, cx1, cy0, cy1, lamps)
    _lamps(R, R.object("corridor.lamps", "lamps", two_sided=True), lamps)
    # rooms: south (y < corridor) and north
    for side, (y0, y1) in (("S", (0.0, RY)), ("N", (cy1 + WALL, cy1 + WALL + RY))):
        for i in range(n_side):
            prefix = f"{side}{i}"
            x0, x1 = i * step, i * step + RX
            door = [(DOOR[0], DOOR[1], 0.0, DOOR[2])]
            window = [(WINDOW[0], WINDOW[1], WINDOW[2], WINDOW[3])] if sun else []
            if side == "S":
                room_walls(prefix, x0, x1, y0, y1, {"N": door, "S": window}, {"N": WALL, "S": OUTER_WALL})
            else:
                room_walls(prefix, x0, x1, y0, y1, {"S": door, "N": window}, {"S": WALL, "N": OUTER_WALL})
            _floor_rect(R, R.object(f"{prefix}.floor", "floor"), x0, x1, y0, y1)
            lamps = _lamp_grid(x0, x1, y0, y1, 2, 2)
            _ceiling(R, R.object(f"{prefix}.ceiling", "ceiling"), x0, x1, y0, y1, lamps)
            _lamps(R, R.object(f"{prefix}.lamps", "lamps", two_sided=True), lamps)
            _furniture(R, prefix, x0, y0, y1, side == "S", rng)
    return R


def rooms_for(target_faces: int) -> int:
    """Rooms on each side of the corridor: ~sqrt(target) (2 at 5k, 4 at 50k, 8 at 200k, 18 at 1M)."""
    return max(2, int(round(2 * np.sqrt(target_faces / 12_500))))


def _best_cell(lu, lv, target):
    """The cell size whose exact face count is closest to `target` (bisection in log cell)."""
    lo, hi = 1e-4, 100.0                # count(lo) >= target >= count(hi)
    for _ in range(60):
        mid = np.sqrt(lo * hi)
        if _count(lu, lv, mid) >= target:
            lo = mid
        else:
            hi = mid
    return min((lo, hi), key=lambda c: abs(_count(lu, lv, c) - target))


def furnished_floor(target_faces: int, seed: int = 0, *, walls: str = "rooms", sun: bool = False,
                    lamp_strength: float = 10.0, sun_irradiance: float = 40.0,
                    n_side: int | None = None) -> Floor:
    """A furnished floor of about `target_faces` faces (within TOLERANCE), see the module doc.

    `seed` draws the reflectances and the books and chairs' jitter; `lamp_strength`
    is Cycles' Emission Strength (radiance; exitance = pi x strength x colour);
    `n_side` overrides rooms_for(target). Raises ValueError when the target is too
    small for the furniture (every rectangle is at least one face).
    """
    if walls not in ("rooms", "planes"):
        raise ValueError(f"walls must be 'rooms' or 'planes', got {walls!r}")
    rng = np.random.default_rng(seed)
    n_side = rooms_for(target_faces) if n_side is None else int(n_side)
    R = _plan(n_side, walls, sun, rng)
    o, u, v, robj = R.arrays()
    lu, lv = np.linalg.norm(u, axis=1), np.linalg.norm(v, axis=1)
    cell = _best_cell(lu, lv, target_faces)
    nu, nv = _cuts(lu, cell), _cuts(lv, cell)
    if abs(int((nu * nv).sum()) - target_faces) > TOLERANCE * target_faces:
        raise ValueError(f"{target_faces} faces cannot be hit within {TOLERANCE:.0%} with {n_side} rooms a side: "
                         f"{len(o)} rectangles at least, {int((nu * nv).sum())} at the nearest cell size")
    # faces object by object (objects are contiguous: the OBJ writer relies on it)
    order = np.argsort(robj, kind="stable")
    P, quads, frid = _grid(o[order], u[order], v[order], nu[order], nv[order])
    face_object = robj[order][frid]

    names, kinds = R.names, R.kinds
    O = len(names)
    colour = np.zeros((O, 3))
    for k, (a, b) in KINDS.items():
        sel = np.array([kk == k for kk in kinds])
        base = rng.uniform(a, b, sel.sum())
        tint = rng.uniform(0.85, 1.15, (sel.sum(), 3)) if a != b else np.ones((sel.sum(), 3))
        colour[sel] = np.clip(base[:, None] * tint, a if k == "lamps" else 0.2, b if b > 0 else 0.0)
    strength = np.where(np.array(kinds) == "lamps", lamp_strength, 0.0)
    rho = colour[face_object]
    em = np.pi * strength[face_object, None] * np.asarray(LAMP_COLOUR)[None, :]
    two = np.asarray(R.two_sided, bool)[face_object]
    tris = np.stack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]], axis=1).reshape(-1, 3)
    lights = []
    if sun:
        d = np.asarray(SUN_DIRECTION, float)
        lights.append(SunLight(d / np.linalg.norm(d), sun_irradiance * np.array([1.0, 0.97, 0.9])))
    arrays = SceneArrays(vertices=P, triangles=tris, tri_face=np.repeat(np.arange(len(quads)), 2),
                         face_reflectance=rho, face_emission=em, face_two_sided=two | (em.max(1) > 0),
                         lights=lights)
    params = {"target_faces": int(target_faces), "faces": int(len(quads)), "seed": seed, "walls": walls,
              "sun": sun, "rooms_per_side": n_side, "rooms": 2 * n_side, "objects": O,
              "rectangles": int(len(o)), "cell": float(cell), "lamp_strength": lamp_strength,
              "height": H, "lamp_gap": LAMP_GAP}
    return Floor(arrays, face_object, list(names), list(kinds), colour, strength, quads, float(cell), params)


# --------------------------------------------------------------------------- OBJ

def write_obj(floor: Floor, path: str) -> str:
    """`floor` as OBJ + MTL (Y up, as exporters write: Blender's importer maps it back
    to Z up), one `o` per object with its own material; lamps' emission as Ke
    (Blender's importer: Emission Color = Ke at strength 1, i.e. radiance)."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    mtl = os.path.splitext(path)[0] + ".mtl"
    with open(mtl, "w") as f:
        for name, c, s in zip(floor.object_names, floor.object_colour, floor.object_strength):
            f.write(f"newmtl M.{name}\nKd {c[0]:.6f} {c[1]:.6f} {c[2]:.6f}\nKs 0 0 0\n")
            if s > 0:
                ke = s * np.asarray(LAMP_COLOUR)
                f.write(f"Ke {ke[0]:.6f} {ke[1]:.6f} {ke[2]:.6f}\n")
            f.write("illum 1\n\n")
    V = floor.arrays.vertices
    fo = floor.face_object
    starts = np.flatnonzero(np.r_[True, fo[1:] != fo[:-1]])
    ends = np.r_[starts[1:], len(fo)]
    with open(path, "w") as f:
        f.write(f"mtllib {os.path.basename(mtl)}\n")
        for a, b in zip(starts, ends):
            q = floor.quads[a:b]
            v0, v1 = int(q.min()), int(q.max()) + 1        # an object's vertices are contiguous
            name = floor.object_names[fo[a]]
            f.write(f"o {name}\nusemtl M.{name}\ns off\n")
            p = V[v0:v1]
            yup = np.stack([p[:, 0], p[:, 2], -p[:, 1]], 1)      # (x, y, z) -> (x, z, -y)
            f.write(("v %.6f %.6f %.6f\n" * len(yup)) % tuple(yup.ravel()))
            # OBJ indices are 1-based and global
            f.write(("f %d %d %d %d\n" * len(q)) % tuple((q + 1).ravel()))
    return path


def main(argv=None):
    """Build times: `python -m benchmarks.floor_scene --sizes 50000,200000,1000000 --repeats 3`."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="50000,200000,1000000")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--walls", default="rooms", choices=("rooms", "planes"))
    ap.add_argument("--sun", action="store_true")
    args = ap.parse_args(argv)
    print("| target faces | faces | off target | rooms | objects | rectangles | cell m | area m2 | build s (median) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for size in (int(s) for s in args.sizes.split(",")):
        secs = []
        for _ in range(args.repeats):
            t = time.perf_counter()
            f = furnished_floor(size, walls=args.walls, sun=args.sun)
            secs.append(time.perf_counter() - t)
        p = f.params
        print(f"| {size:,} | {f.n_faces:,} | {f.n_faces / size - 1:+.2%} | {p['rooms']} | {p['objects']} | "
              f"{p['rectangles']:,} | {f.cell:.4f} | {f.face_area().sum():,.0f} | {np.median(secs):.2f} |", flush=True)


if __name__ == "__main__":
    main()

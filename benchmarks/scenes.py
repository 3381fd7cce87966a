"""Benchmark scenes generated in code: Cornell box at a target element count,
a furnished "computer room" (the paper's example A), and a scaling series.

Element counts are hit by searching the grid cell size (elements are counted
with the solver's own mesh builder, so the numbers are what the solver sees).
"""
from __future__ import annotations

import numpy as np

from interleaved_radiosity.solver.geometry.elements import build_elements
from interleaved_radiosity.solver.scenes import SceneObject, _mesh_from_quads, cornell_box, to_arrays

_DESK = (0.62, 0.55, 0.45)
_GREY = (0.45, 0.45, 0.48)
_DARK = (0.08, 0.08, 0.09)
_WALL = (0.75, 0.73, 0.68)
_FLOOR = (0.35, 0.30, 0.25)
_BOOK = ((0.55, 0.12, 0.10), (0.10, 0.25, 0.55), (0.15, 0.45, 0.15), (0.70, 0.60, 0.20))


def _box_quads(lo, hi, skip_bottom=True):
    """Outward quads of an axis-aligned box (bottom face skipped when it rests on something)."""
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    c = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
                  [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]], float)
    faces = {"bottom": (0, 3, 2, 1), "top": (4, 5, 6, 7), "front": (0, 1, 5, 4),
             "back": (2, 3, 7, 6), "right": (1, 2, 6, 5), "left": (3, 0, 4, 7)}
    return [c[list(f)] for k, f in faces.items() if not (skip_bottom and k == "bottom")]


def computer_room(cell_size: float = 0.2) -> tuple[list[SceneObject], dict]:
    """A closed 8 x 6 x 3 m room: 3 rows of desks with monitors and PC towers,
    bookshelves along one wall, 6 ceiling light panels. Z up, metres."""
    L, W, H = 8.0, 6.0, 3.0
    objs = []
    room = [  # inward-facing walls: (corners) counter-clockwise seen from inside
        ("Floor", [(0, 0, 0), (L, 0, 0), (L, W, 0), (0, W, 0)], _FLOOR),
        ("Ceiling", [(0, 0, H), (0, W, H), (L, W, H), (L, 0, H)], _WALL),
        ("WallS", [(0, 0, 0), (0, 0, H), (L, 0, H), (L, 0, 0)], _WALL),
        ("WallN", [(0, W, 0), (L, W, 0), (L, W, H), (0, W, H)], _WALL),
        ("WallW", [(0, 0, 0), (0, W, 0), (0, W, H), (0, 0, H)], (0.55, 0.62, 0.70)),
        ("WallE", [(L, 0, 0), (L, 0, H), (L, W, H), (L, W, 0)], _WALL),
    ]
    for name, q, col in room:
        objs.append(_mesh_from_quads(name, [np.array(q, float)], cell_size, base_color=col))
    quads_desk, quads_dark, quads_grey = [], [], []
    for row, y in enumerate((1.2, 2.8, 4.4)):
        for k, x in enumerate((1.0, 2.8, 4.6)):
            top_lo, top_hi = (x, y, 0.72), (x + 1.4, y + 0.7, 0.75)
            quads_desk += _box_quads(top_lo, top_hi, skip_bottom=False)
            for lx, ly in ((x + 0.05, y + 0.05), (x + 1.3, y + 0.05), (x + 0.05, y + 0.6), (x + 1.3, y + 0.6)):
                quads_grey += _box_quads((lx, ly, 0.0), (lx + 0.05, ly + 0.05, 0.72))
            for m in (0.25, 0.85):   # two monitors per desk, on stands
                quads_dark += _box_quads((x + m, y + 0.5, 0.75), (x + m + 0.05, y + 0.55, 0.9))
                quads_dark += _box_quads((x + m - 0.2, y + 0.48, 0.9), (x + m + 0.25, y + 0.53, 1.2), skip_bottom=False)
            quads_grey += _box_quads((x + 1.15, y + 0.15, 0.0), (x + 1.35, y + 0.6, 0.45))   # tower
    objs.append(_mesh_from_quads("Desks", quads_desk, cell_size, base_color=_DESK))
    objs.append(_mesh_from_quads("Metal", quads_grey, cell_size, base_color=_GREY))
    objs.append(_mesh_from_quads("Monitors", quads_dark, cell_size, base_color=_DARK))
    for s, x in enumerate((6.6, 7.3)):   # two bookshelves against the east wall region
        frame = _box_quads((x, 5.55, 0.0), (x + 0.65, 5.95, 0.04))
        for z in (0.5, 1.0, 1.5, 2.0):
            frame += _box_quads((x, 5.55, z), (x + 0.65, 5.95, z + 0.03), skip_bottom=False)
        frame += _box_quads((x, 5.55, 0.0), (x + 0.03, 5.95, 2.03))
        frame += _box_quads((x + 0.62, 5.55, 0.0), (x + 0.65, 5.95, 2.03))
        objs.append(_mesh_from_quads(f"Shelf{s}", frame, cell_size, base_color=_DESK))
        for lvl, z in enumerate((0.04, 0.53, 1.03, 1.53)):
            books = _box_quads((x + 0.05, 5.6, z), (x + 0.6, 5.9, z + 0.3))
            objs.append(_mesh_from_quads(f"Books{s}{lvl}", books, cell_size, base_color=_BOOK[(s + lvl) % 4]))
    panels = []
    for x in (1.5, 4.0, 6.5):
        for y in (1.8, 4.2):
            panels.append(np.array([(x - 0.6, y - 0.3, H - 0.01), (x - 0.6, y + 0.3, H - 0.01),
                                    (x + 0.6, y + 0.3, H - 0.01), (x + 0.6, y - 0.3, H - 0.01)]))
    objs.append(_mesh_from_quads("Panels", panels, cell_size, base_color=(0.0, 0.0, 0.0),
                                 emission_color=(1.0, 0.95, 0.85), emission_strength=20.0))
    return objs, {"two_sided_emitters": False}


def _count(objs, kw):
    return build_elements(to_arrays(objs, **kw).validated()).n


def _cornell(cell):
    return cornell_box(cell), {}


BUILDERS = {"cornell": (_cornell, 0.05), "room": (computer_room, 0.2)}


def scene_for(kind: str, target: int, tol: float = 0.06):
    """(arrays, elements, cell_size) with about `target` elements (within tol)."""
    build, cell = BUILDERS[kind]
    lo, hi = None, None
    for _ in range(30):
        objs, kw = build(cell)
        n = _count(objs, kw)
        if abs(n - target) <= tol * target:
            break
        if n < target:
            hi = cell
        else:
            lo = cell
        cell = np.sqrt(lo * hi) if lo and hi else cell * (n / target) ** 0.5
    arrays = to_arrays(objs, **kw)
    return arrays, n, float(cell)

"""Back elements that see nothing: the back of a wall facing the void.

Open surfaces are two-sided by default (a single plane lights both its sides),
so a room built from separate planes gets a back element behind every wall
quad, facing out of the room. If nothing at all lies in front of such a back
element, it exchanges no light with anything (reciprocity: nothing sees it
either), and its colour is never written (corners take the front side). It
is pure cost: the matrix would be four times larger for the same bake. A
fixed pattern of cosine-distributed rays from a few points of each back
element finds the ones whose whole hemisphere is empty.
"""
from __future__ import annotations

import numpy as np

from .visibility import quantise

RAYS = 64           # per element: a 1/RAYS-sized solid angle of geometry could be missed


def _directions(k):
    """k cosine-distributed unit directions around +z (a Hammersley set, fixed)."""
    i = np.arange(k)
    u = (i + 0.5) / k
    v = np.array([int(bin(x)[:1:-1].ljust(16, "0"), 2) for x in i]) / 2.0**16   # radical inverse
    r = np.sqrt(u)
    phi = 2 * np.pi * v
    return np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1 - u)], axis=1)


def _frames(normal):
    """Orthonormal (t, b) for each normal."""
    a = np.where(np.abs(normal[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t = np.cross(normal, a)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    return t, np.cross(normal, t)


def blind_backs(el, vis, rays: int = RAYS) -> np.ndarray:
    """(n,) bool: back elements whose every probe ray escapes. An emitting one goes
    too: its light would leave the scene without touching anything."""
    cand = np.flatnonzero(el.back)
    out = np.zeros(el.n, bool)
    if not len(cand):
        return out
    d = _directions(rays)                                             # (k,3) local
    n = el.normal[cand]
    t, b = _frames(n)
    world = d[None, :, 0, None] * t[:, None] + d[None, :, 1, None] * b[:, None] + d[None, :, 2, None] * n[:, None]
    # origins: the element's triangle corners pulled halfway to the centroid, cycled over the rays
    pts = 0.5 * (el.tris[cand].reshape(len(cand), 6, 3) + el.centroid[cand][:, None, :])
    # segments in Embree's local frame (visibility.py): the scene's diagonal is 1
    # (the 6 origins moved to the local frame once, then repeated: the same numbers)
    o = quantise(vis.local(pts) + vis.eps_local * quantise(n)[:, None, :])[:, np.arange(rays) % 6]
    o = np.ascontiguousarray(o.reshape(-1, 3), np.float32)
    seg = np.ascontiguousarray(quantise(2.0 * world).reshape(-1, 3), np.float32)
    # on every ray thread (segments_free traces on the calling thread: 288k rays on
    # the user box's 4,501 backs took 60 ms on one)
    cuts = np.linspace(0, len(o), max(1, vis.threads) + 1).astype(int)
    parts = vis.map(lambda r: vis.segments_free(o[r[0]:r[1]], seg[r[0]:r[1]]), list(zip(cuts[:-1], cuts[1:])))
    free = np.concatenate(list(parts)).reshape(len(cand), rays)
    out[cand[free.all(1)]] = True
    return out

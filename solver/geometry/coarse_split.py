"""Faces that are large against the scene are split, by default.

An imported room is often one quad per wall, floor and ceiling. One element
for a 4 x 3 m floor holds the floor's mean, and every corner near it reads
that mean: the bottom corners of a box standing on the floor, next to the
floor's darkest strip (the box's own shadow), came out far too bright.
Elements at most the scene's diagonal / DIVISIONS across bring the room as
imported to the per-corner error of a 64-sample Cycles bake (figures in
benchmarks/README.md, session 9). A scene modelled finely has no face that
large, and is left as it is.

This picks, per input triangle, the k of a k x k split (geometry/elements.py
splits by the longest edge, as max_element_size does), within an element
budget: past it the size grows until the split fits. The cells of these
triangles are then cut along the outlines of what stands on them and of
lamps close in front (outlines.py), so that none lies half under a box.
"""
from __future__ import annotations

import numpy as np

DIVISIONS = 6.0       # elements at most the scene's diagonal / this across (12 did no better: benchmarks/README.md)
SHARE = 0.25          # the split adds at most this share of the scene's triangles ...
MIN_ADDED = 4096      # ... or this many elements, whichever is more ...
MAX_ADDED = 20_000    # ... and never more than this


def coarse_split(scene, divisions=DIVISIONS):
    """(k, size): the (T,) split per input triangle and the element size it
    aims at (None, None when no triangle needs one or divisions is 0)."""
    if not divisions:
        return None, None
    V, T = scene.vertices, scene.triangles
    if len(T) == 0:
        return None, None
    tri = V[T]
    diagonal = float(np.linalg.norm(V.max(0) - V.min(0)))
    edge = np.sqrt(((tri - tri[:, [2, 0, 1]]) ** 2).sum(-1).max(1))
    # emitters stay as they are: their light is gathered at every corner point
    # (transport/corners.py), and a lamp split past POINT_EMITTERS elements would
    # be sampled there instead (the room's box tops came out 5% bright)
    emitting = scene.face_emission.max(1) > 0
    receiving = (True if scene.face_receiver is None else scene.face_receiver) & ~emitting
    edge = np.where(receiving[scene.tri_face], edge, 0.0)
    size = diagonal / divisions
    if diagonal <= 0 or edge.max() <= size:
        return None, None
    budget = min(MAX_ADDED, max(MIN_ADDED, int(SHARE * len(T))))
    for _ in range(64):                     # grow the size until the split fits the budget
        k = np.maximum(1, np.ceil(edge / size - 1e-9)).astype(np.int64)
        if int((k * k - 1).sum()) <= budget:
            break
        size *= 1.25
    if k.max() == 1:
        return None, None
    return k, size

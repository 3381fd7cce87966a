"""Which elements the tree clusters apart from their neighbours.

A cluster link's visibility is a few rays between members drawn by area
(links.py), so it holds for members that see the room as their neighbours
do. Four kinds do not. They go into a subtree of their own (the top bit of
the tree's sort key), so that a cluster's rays are drawn among its own kind;
a pair with a cluster of them at one end is never dropped on its rays alone
(links.py, the shaft test), and the refinement splits such a cluster first:

- emitters: a lamp just under a ceiling sees the room where the ceiling
  around it does not;
- elements partly covered by geometry lying on them (the form factors' cover
  probes, FormFactors.open_frac < 1);
- elements partly inside other geometry: the floor under a block with no
  bottom face is open to the cover probes, but every ray from it ends on
  the back of the block's walls; a floor element under the block's edge
  sees part of the room its neighbours see whole. A fixed set of
  cosine-distributed rays finds them: more than INSIDE_SHARE of them end on
  the back of a one-sided face or on shadow-only geometry;
- elements boxed in at close range: a book's side a centimetre from the
  next book sees a sliver of the room its cluster sees whole. More than
  NEAR_SHARE of the same probes blocked within NEAR_DIAMETERS element
  diameters.
"""
from __future__ import annotations

import numpy as np

from ..geometry.blind import _directions, _frames
from ..geometry.visibility import quantise

RAYS = 16
INSIDE_SHARE = 0.25
NEAR_DIAMETERS = 2.0
NEAR_SHARE = 0.5


def _probe_rays(el, idx, vis, rays):
    d = _directions(rays)
    nrm = el.normal[idx]
    t, b = _frames(nrm)
    world = d[None, :, 0, None] * t[:, None] + d[None, :, 1, None] * b[:, None] + d[None, :, 2, None] * nrm[:, None]
    o = quantise(vis.local(el.centroid[idx]) + vis.eps_local * quantise(nrm))
    o = np.ascontiguousarray(np.repeat(o, rays, axis=0), np.float32)
    return o, np.ascontiguousarray(world.reshape(-1, 3), np.float32)


def partly_inside(el, vis, rays=RAYS, chunk=1 << 15):
    """(n,) bool: elements whose probes end on a back side more than INSIDE_SHARE."""
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    n = el.n
    out = np.zeros(n, bool)
    front_tri = ~el.back[el.tri_element]
    if n == 0 or not front_tri.any():
        return out
    tri_el = el.tri_element[front_tri]
    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene, np.ascontiguousarray(vis.local(el.tri_vertices[front_tri]), np.float32))
    two_sided = np.zeros(int(el.face.max()) + 1, bool)
    two_sided[el.face[el.back]] = True
    for lo in range(0, n, chunk):
        idx = np.arange(lo, min(n, lo + chunk))
        o, d = _probe_rays(el, idx, vis, rays)
        hit = scene.run(o, d, query="INTERSECT", output=1)
        prim = np.asarray(hit["primID"])
        got = prim >= 0
        e = tri_el[np.where(got, prim, 0)]
        facing = (np.einsum("ij,ij->i", el.normal[e], d) < 0) | two_sided[el.face[e]]
        # anything else (shadow-only geometry) in front of that element? Or, for
        # a ray that reached no element, anything at all (2: the local diagonal is 1)?
        tfar = np.asarray(hit["tfar"], np.float32)
        reach = np.where(got, np.maximum(tfar - np.float32(2 * vis.eps_local), 0), 2).astype(np.float32)
        free = vis.segments_free(o, np.ascontiguousarray(d * reach[:, None], np.float32))
        back = ~free | (got & ~facing)
        out[idx] = back.reshape(len(idx), rays).mean(1) > INSIDE_SHARE
    return out


def boxed_in(el, vis, rays=RAYS, chunk=1 << 15):
    """(n,) bool: more than NEAR_SHARE of the probes blocked within NEAR_DIAMETERS
    element diameters: a book's side between its neighbours, a shelf's back."""
    n = el.n
    out = np.zeros(n, bool)
    for lo in range(0, n, chunk):
        idx = np.arange(lo, min(n, lo + chunk))
        o, d = _probe_rays(el, idx, vis, rays)
        length = np.repeat(NEAR_DIAMETERS * el.diameter[idx] / vis.unit, rays)
        free = vis.segments_free(o, np.ascontiguousarray(d * length[:, None], np.float32))
        out[idx] = (~free).reshape(len(idx), rays).mean(1) > NEAR_SHARE
    return out


def clustered_apart(el, vis, open_frac):
    """(n,) bool: emitters, covered elements and those partly inside geometry (module docstring)."""
    return (el.emission.max(1) > 0) | (open_frac < 1) | partly_inside(el, vis) | boxed_in(el, vis)

"""Elements whose whole hemisphere is geometry: their row of F sums to 1.

An element inside a closed room (a wall, a book between books) sees surfaces
in every direction, so the exact row sum of its form factors is 1 whatever
the discretisation makes of it. The hierarchy's row sums carry its links'
error (a few tenths of a percent either way on room surfaces) and the near
field's quadrature loss (books 4-11% short at 10k-200k); capping the rows
over 1 and leaving the rest turned that two-signed error into a one-signed
loss (benchmarks/README.md, "Energy the hierarchy loses as scenes grow").
The solver scales such rows to 1 (transport/closure.py, close_enclosed).

The test is a fixed pattern of cosine-distributed rays from points spread
over each element: enclosed when every ray reaches the front of an element
with nothing else (shadow-only geometry) in between. A ray that leaves the
scene, or ends on the back of a one-sided face, means the element sees
something that is not a front surface, and its row stays as it is.
"""
from __future__ import annotations

import numpy as np

from .blind import _directions, _frames
from .visibility import quantise

# per element: an opening of under 1/RAYS of the hemisphere's cosine weight may
# pass. Only rows within closure.ENCLOSED_BAND (10%) of 1 are asked about. 32 rays
# answered otherwise on 47 of the 50k floor's 40,856 such rows, 16 left walls of
# the closed test box unenclosed (benchmarks/README.md, session 9)
RAYS = 64
CHUNK = 1 << 12     # elements per traced batch (RAYS x CHUNK rays, ~25 MB of temporaries a ray thread: the 200k
                    # floor's closure peaked 164 MB over its start with 8k elements)

def enclosed(el, vis, rays: int = RAYS, among=None) -> np.ndarray:
    """(n,) bool: elements every probe of which reaches the front of an element.
    `among` (n,) bool: probe only these (the others are False); the closure asks
    only about the rows it may scale (transport/closure.py, close_or_cap)."""
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    n = el.n
    out = np.zeros(n, bool)
    ask = np.arange(n) if among is None else np.flatnonzero(among)
    if len(ask) == 0:
        return out
    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene, np.ascontiguousarray(vis.local(el.tri_vertices), np.float32))
    two_sided = np.zeros(int(el.face.max()) + 1, bool)
    two_sided[el.face[el.back]] = True
    d = _directions(rays)

    def run(r):
        idx = ask[r[0]:r[1]]
        nrm = el.normal[idx]
        t, b = _frames(nrm)
        world = (d[None, :, 0, None] * t[:, None] + d[None, :, 1, None] * b[:, None]
                 + d[None, :, 2, None] * nrm[:, None])
        # origins: the element's triangle corners pulled halfway to the centroid, cycled (as blind.py)
        pts = 0.5 * (el.tris[idx].reshape(len(idx), 6, 3) + el.centroid[idx][:, None, :])
        o = quantise(vis.local(pts) + vis.eps_local * quantise(nrm)[:, None, :])[:, np.arange(rays) % 6]
        o = np.ascontiguousarray(o.reshape(-1, 3), np.float32)
        w = np.ascontiguousarray(world.reshape(-1, 3), np.float32)
        hit = scene.run(o, w, query="INTERSECT", output=1)
        prim = np.asarray(hit["primID"])
        got = prim >= 0
        e = el.tri_element[np.where(got, prim, 0)]
        ok = got & ((np.einsum("ij,ij->i", el.normal[e], w) < 0) | two_sided[el.face[e]])
        # nothing else (shadow-only geometry) in front of the element it reached: traced
        # only for the rays that reached a front, of elements all of whose rays did
        # (a ray that failed already decides its element)
        ok &= np.repeat(ok.reshape(len(idx), rays).all(1), rays)
        k = np.flatnonzero(ok)
        tfar = np.asarray(hit["tfar"], np.float32)[k]
        reach = np.maximum(tfar - np.float32(2 * vis.eps_local), 0).astype(np.float32)
        ok[k] = vis.segments_free(np.ascontiguousarray(o[k]), np.ascontiguousarray(w[k] * reach[:, None], np.float32))
        return ok.reshape(len(idx), rays).all(1)
    # a multiple of the ray threads' count of equal batches of at most CHUNK: every thread busy to the end
    parts = vis.threads * -(-len(ask) // (vis.threads * CHUNK))
    cuts = np.linspace(0, len(ask), parts + 1).astype(np.int64)
    out[ask] = np.concatenate(vis.map(run, [(a, b) for a, b in zip(cuts[:-1], cuts[1:]) if b > a]))
    return out

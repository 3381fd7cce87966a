"""Occlusion queries with Embree (embreex), offsets relative to scene size.

Rays are float32 (what Embree takes); a ray from p to q starts `eps` off p's
surface along its normal and stops `eps` short of q, with eps a fixed fraction
of the scene diagonal, so results do not depend on the units.
"""
from __future__ import annotations

import threading

import numpy as np

# Relative ray offset: large enough to clear float32 rounding of coordinates
# (~6e-8 relative), small enough not to skip real contact geometry.
RAY_EPS_REL = 2e-5
_PARALLEL_MIN = 20_000  # below this, one thread beats the thread start-up


class Visibility:
    def __init__(self, triangles_xyz: np.ndarray, threads: int = 2):
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        tri = np.ascontiguousarray(triangles_xyz, dtype=np.float32)
        lo, hi = tri.reshape(-1, 3).min(0), tri.reshape(-1, 3).max(0)
        self.diagonal = float(np.linalg.norm(hi - lo)) or 1.0
        self.eps = RAY_EPS_REL * self.diagonal
        self.threads = max(1, int(threads))
        self.rays_cast = 0
        self._scene = rtcore_scene.EmbreeScene()
        self._mesh = TriangleMesh(self._scene, tri)

    def _run(self, o, d, t):
        return self._scene.run(o, d, query="OCCLUDED", dists=t)

    def visible(self, p, np_, q, nq=None) -> np.ndarray:
        """1.0 where the segment p -> q is free, else 0.0; shapes (k,3).

        `np_`/`nq` are the surface normals at p and q (offset side); nq=None
        means q is not on a surface (a light), so no end offset beyond eps.
        """
        k = len(p)
        if k == 0:
            return np.zeros(0, np.float32)
        eps = np.float32(self.eps)
        o = (np.asarray(p, np.float32) + eps * np.asarray(np_, np.float32))
        tgt = np.asarray(q, np.float32)
        if nq is not None:
            tgt = tgt + eps * np.asarray(nq, np.float32)
        d = tgt - o
        dist = np.sqrt(np.einsum("ij,ij->i", d, d))
        ok = dist > 2 * eps
        d = d / np.where(ok, dist, 1)[:, None]
        tmax = np.where(ok, dist - eps, 0).astype(np.float32)
        o = np.ascontiguousarray(o, np.float32)
        d = np.ascontiguousarray(d, np.float32)
        self.rays_cast += k
        if self.threads == 1 or k < _PARALLEL_MIN:
            hit = self._run(o, d, tmax)
        else:
            parts = np.array_split(np.arange(k), self.threads)
            out = [None] * len(parts)

            def work(n, idx):
                out[n] = self._run(o[idx[0]:idx[-1] + 1], d[idx[0]:idx[-1] + 1], tmax[idx[0]:idx[-1] + 1])

            ths = [threading.Thread(target=work, args=(n, idx)) for n, idx in enumerate(parts)]
            for th in ths:
                th.start()
            for th in ths:
                th.join()
            hit = np.concatenate(out)
        vis = (np.asarray(hit) != 0).astype(np.float32)  # 0 = occluded, -1 = free
        vis[~ok] = 1.0
        return vis


"""Occlusion queries with Embree (embreex), offsets relative to scene size.

Rays are float32 (what Embree takes); a ray from p to q starts `eps` off p's
surface along its normal and stops `eps` short of q, with eps a fixed fraction
of the scene diagonal, so results do not depend on the units.

Embree works in a local frame: world coordinates less the occluders' bounding
box centre, over their diagonal (`local`), computed in float64 and only then
rounded to float32. The float32 numbers Embree sees are then the same, bit
for bit (up to a float64 ulp landing on a float32 rounding boundary), for
the scene at 1 mm, 1 m or 10 km and wherever it sits: a ray through an edge
exactly (a block's corner on a grid line) is decided the same way at every
scale. In world float32 the rounding pattern changed with the scale and such
rays flipped: up to 66% on one element of a small box (issue 12).

Entry points:
- `visible(p, n_p, q, n_q)`: general segments in world coordinates (lights,
  near-field samples).
- `segments_free(o, d)`: pre-built float32 segments o -> o + d (t in [0, 1])
  in the local frame (build them with `local` and `eps_local`),
  single-threaded, for callers that already run one batch per thread (the
  form-factor blocks): no normalisation, no copies, no thread start-up.
- `segments_run(o, d, tmax)`: pre-built float32 rays in the local frame, as
  `visible` builds them (the corners' compiled kernels), single-threaded too.
embreex releases the GIL while tracing, so Python threads scale on the rays.
Every entry point's rays go through `_run`, where a scene of few occluder
triangles has most of them decided without Embree (clear.py: the same
answers, counted in `rays_untraced`).
"""
from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from . import clear

# Segments whose answer is certain in a scene of few triangles are answered
# without Embree (clear.py; the same answers, fewer traversals). False: every ray is traced.
CLEAR_FILTER = True
# Relative ray offset: large enough to clear float32 rounding of coordinates
# (~6e-8 relative), small enough not to skip real contact geometry.
RAY_EPS_REL = 2e-5
_PARALLEL_MIN = 20_000  # below this, one thread beats handing work to the pool
# Local coordinates are rounded to multiples of 2^-40 (1e-12 of the diagonal)
# before float32: float64 noise (1e-16) of the scaled input would otherwise
# survive next to 0, where float32 keeps it (a ray in a block's top plane,
# which passes through the centre of the frame, was blocked or not by 6e-17).
_GRID = 2.0 ** 40


def quantise(x):
    """Local-frame values (points, normals, offsets) on the 2^-40 grid."""
    return np.rint(np.asarray(x, np.float64) * _GRID) / _GRID


class Visibility:
    def __init__(self, triangles_xyz: np.ndarray, threads: int = 2, indices: np.ndarray | None = None):
        """Occluders `triangles_xyz` (m,3,3), or with `indices` (m,3) the shared
        vertices (V,3) they index: the same triangles and the same answers (the
        frame is the used vertices' box either way). embreex copies vertices into
        Embree one at a time, so a mesh's shared vertices, copied once, build
        faster than its soup of three vertices a triangle (benchmarks/README.md)."""
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        if indices is not None:
            V64 = np.asarray(triangles_xyz, dtype=np.float64).reshape(-1, 3)
            idx = np.ascontiguousarray(indices, dtype=np.int32).reshape(-1, 3)
            used = V64[idx.reshape(-1)]
            if not len(idx):                       # nothing to index: the (empty) soup
                indices, triangles_xyz = None, used.reshape(-1, 3, 3)
        else:
            used = np.asarray(triangles_xyz, dtype=np.float64).reshape(-1, 3)
        if len(used):
            lo, hi = used.min(0), used.max(0)
        else:
            lo = hi = np.zeros(3)
        del used
        self.diagonal = float(np.linalg.norm(hi - lo)) or 1.0
        self.eps = RAY_EPS_REL * self.diagonal          # world units
        self.centre = 0.5 * (lo + hi)
        self.unit = self.diagonal                       # local = (world - centre) / unit
        self.eps_local = RAY_EPS_REL                    # the local diagonal is 1
        self.threads = max(1, int(threads))
        self.rays_cast = 0          # segments answered (traced, or decided by clear.py)
        self.rays_untraced = 0      # ... of which clear.py decided without Embree
        self.trace_seconds = 0.0  # summed over threads (CPU-seconds inside Embree)
        self._lock = threading.Lock()
        self._pool = None
        self._scene = rtcore_scene.EmbreeScene()
        if indices is None:
            tri = np.ascontiguousarray(self.local(np.asarray(triangles_xyz, np.float64).reshape(-1, 3, 3)),
                                       dtype=np.float32)
            self._mesh = TriangleMesh(self._scene, tri)
        else:
            V32 = np.ascontiguousarray(self.local(V64), dtype=np.float32)
            self._mesh = TriangleMesh(self._scene, V32, idx)
            # (a big mesh's soup is not made just to be refused: clear.MAX_TRIANGLES)
            tri = V32[idx] if len(idx) <= clear.MAX_TRIANGLES else None
        # the planes of exactly the float32 triangles Embree holds
        self._groups = clear.plane_groups(tri) if CLEAR_FILTER and tri is not None else None

    def local(self, x):
        """World points (..., 3) in the frame Embree traces in, float64, on its grid."""
        return quantise((np.asarray(x, np.float64) - self.centre) / self.unit)

    # ----------------------------------------------------------- threads
    def pool(self) -> ThreadPoolExecutor:
        """A persistent pool of `threads` workers (thread start-up is not free)."""
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=self.threads)
        return self._pool

    def map(self, fn, items):
        """fn over items, on the pool when there is more than one thread."""
        items = list(items)
        if self.threads == 1 or len(items) <= 1:
            return [fn(x) for x in items]
        return list(self.pool().map(fn, items))

    def _count(self, k, seconds):
        with self._lock:
            self.rays_cast += k
            self.trace_seconds += seconds

    # ------------------------------------------------------------- rays
    def segments_free(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """True where the segment o -> o + d is free; float32 (k,3) C-contiguous.

        The calling thread traces (no pool): callers parallelise by batch.
        """
        import time
        k = len(o)
        if k == 0:
            return np.zeros(0, bool)
        t0 = time.perf_counter()
        hit = self._run(o, d, np.ones(k, np.float32))
        self._count(k, time.perf_counter() - t0)
        return hit != 0  # 0 = occluded, -1 = free

    def segments_run(self, o: np.ndarray, d: np.ndarray, tmax: np.ndarray) -> np.ndarray:
        """True where the ray o + t d, t in [0, tmax], is free: pre-built float32 rays
        in the local frame as `visible` builds them (unit d, tmax eps short of the
        end), C-contiguous. The calling thread traces, as in `segments_free`."""
        import time
        k = len(o)
        if k == 0:
            return np.zeros(0, bool)
        t0 = time.perf_counter()
        hit = self._run(o, d, tmax)
        self._count(k, time.perf_counter() - t0)
        return hit != 0

    def _run(self, o, d, t):
        """Embree's answers (k,) (0 occluded, -1 free) for the rays o + s d, s in
        [0, t]: every ray of every entry point comes through here. Rays whose
        answer clear.py finds certain are answered without being traced."""
        k = len(o)
        if self._groups is None or k == 0:
            return np.asarray(self._scene.run(o, d, query="OCCLUDED", dists=t))
        code = clear.decide(self._groups, o, d, t)
        hit = np.where(code == clear.BLOCKED, 0, -1).astype(np.int32)
        unsure = np.flatnonzero(code == clear.UNSURE)
        if len(unsure):
            hit[unsure] = self._scene.run(np.ascontiguousarray(o[unsure]), np.ascontiguousarray(d[unsure]),
                                          query="OCCLUDED", dists=np.ascontiguousarray(t[unsure], np.float32))
        with self._lock:
            self.rays_untraced += k - len(unsure)
        return hit

    def visible(self, p, np_, q, nq=None, threads=None) -> np.ndarray:
        """1.0 where the segment p -> q is free, else 0.0; shapes (k,3).

        `np_`/`nq` are the surface normals at p and q (offset side); nq=None
        means q is not on a surface (a light), so no end offset beyond eps.
        """
        k = len(p)
        if k == 0:
            return np.zeros(0, np.float32)
        eps = np.float32(self.eps_local)
        o = quantise(self.local(p) + self.eps_local * quantise(np_)).astype(np.float32)
        tgt = self.local(q)
        if nq is not None:
            tgt = quantise(tgt + self.eps_local * quantise(nq))
        d = tgt.astype(np.float32) - o
        dist = np.sqrt(np.einsum("ij,ij->i", d, d))
        ok = dist > 2 * eps
        d = d / np.where(ok, dist, 1)[:, None]
        tmax = np.where(ok, dist - eps, 0).astype(np.float32)
        o = np.ascontiguousarray(o, np.float32)
        d = np.ascontiguousarray(d, np.float32)
        threads = self.threads if threads is None else threads
        import time
        t0 = time.perf_counter()
        if threads == 1 or k < _PARALLEL_MIN:
            hit = self._run(o, d, tmax)
        else:
            bounds = np.linspace(0, k, threads + 1).astype(int)
            parts = list(zip(bounds[:-1], bounds[1:]))
            out = list(self.pool().map(lambda ab: self._run(o[ab[0]:ab[1]], d[ab[0]:ab[1]], tmax[ab[0]:ab[1]]), parts))
            hit = np.concatenate(out)
        self._count(k, time.perf_counter() - t0)
        vis = (np.asarray(hit) != 0).astype(np.float32)
        vis[~ok] = 1.0
        return vis

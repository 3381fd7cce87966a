"""The transfer with the links' separation recomputed against a stored copy of it.

    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.transfer_separation 50000 [--repeats 7]

Builds `Solver(storage="hierarchy")` on the furnished floor, then in one process,
alternating (so that the load falls on both alike): the compiled transfer as
the product runs it (hierarchy/product_kernels.transfer, d = centre[q] -
centre[p] rounded to float32 per link, the p end's centre read once a run of
links); `plain`, below: the same with both centres read per link (its first
form); `stored`, below: the kernel as it was before the separation left
the links, reading a float32 (L,3) copy of d (12 bytes a link); and `packed`:
product_kernels.transfer on `node_rows`' views, W, M and the centres in one
cache-aligned row a node and H, Gr in another (tried in session 9, not kept:
no faster, and 128 bytes a node a channel where the arrays apart take 96).
One channel (as the product runs on trees over PER_CHANNEL_NODES) and three.
Prints thread CPU and wall seconds (medians over --repeats, after one warm-up
round) and whether the two give the same H and Gr bit for bit.
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np
from numba import njit

from interleaved_radiosity.solver.hierarchy import links as hl
from interleaved_radiosity.solver.hierarchy import product_kernels as pk
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.solve import Solver

from .floor_scene import furnished_floor


ROW_ALIGN = 64            # bytes: a cache line


def node_rows(N, c, centre=False):
    """Zeroed views (N,3,c) and (N,3,3,c), and with `centre` an (N,3), all in one
    row a node of a buffer whose rows start on a cache line (rows padded to 64
    bytes): the transfer reads (W, M, centre) or writes (H, Gr) of a link's far
    node together. One channel: 128 bytes a node (96 apart)."""
    width = 12 * c + (3 if centre else 0)
    width = -(-width // (ROW_ALIGN // 8)) * (ROW_ALIGN // 8)
    raw = np.zeros(N * width + ROW_ALIGN // 8)
    off = (-raw.ctypes.data % ROW_ALIGN) // 8
    buf = raw[off:off + N * width].reshape(N, width)
    views = (buf[:, :3 * c].reshape(N, 3, c), buf[:, 3 * c:12 * c].reshape(N, 3, 3, c))
    return views + ((buf[:, 12 * c:12 * c + 3],) if centre else ())


@njit(nogil=True, cache=False)
def stored(p, q, coef, dvec, W, M, H, Gr):
    """product_kernels.transfer reading d from a stored float32 copy (the old links)."""
    C = W.shape[2]
    hp = np.zeros((1, 3, C))
    gp = np.zeros((1, 3, 3, C))
    cur = -1
    for l in range(len(p)):
        u = p[l]
        if u != cur:
            if cur >= 0:
                H[cur] += hp[0]
                Gr[cur] += gp[0]
                hp[:] = 0.0
                gp[:] = 0.0
            cur = u
        k = np.float64(coef[l])
        d0, d1, d2 = np.float64(dvec[l, 0]), np.float64(dvec[l, 1]), np.float64(dvec[l, 2])
        r2 = d0 * d0 + d1 * d1 + d2 * d2
        i4 = 1.0 / (r2 * r2)
        i6 = i4 / r2
        pk._field_add(k, d0, d1, d2, i4, i6, W, M, u, H, Gr, q[l])
        pk._field_add(k, -d0, -d1, -d2, i4, i6, W, M, q[l], hp, gp, 0)
    if cur >= 0:
        H[cur] += hp[0]
        Gr[cur] += gp[0]


@njit(nogil=True, cache=False)
def plain(p, q, coef, centre, W, M, H, Gr):
    """The separation recomputed from the centres' own array (not packed with W, M)."""
    C = W.shape[2]
    hp = np.zeros((1, 3, C))
    gp = np.zeros((1, 3, 3, C))
    cur = -1
    for l in range(len(p)):
        u = p[l]
        if u != cur:
            if cur >= 0:
                H[cur] += hp[0]
                Gr[cur] += gp[0]
                hp[:] = 0.0
                gp[:] = 0.0
            cur = u
        k = np.float64(coef[l])
        v = q[l]
        d0 = np.float64(np.float32(centre[v, 0] - centre[u, 0]))
        d1 = np.float64(np.float32(centre[v, 1] - centre[u, 1]))
        d2 = np.float64(np.float32(centre[v, 2] - centre[u, 2]))
        r2 = d0 * d0 + d1 * d1 + d2 * d2
        i4 = 1.0 / (r2 * r2)
        i6 = i4 / r2
        pk._field_add(k, d0, d1, d2, i4, i6, W, M, u, H, Gr, v)
        pk._field_add(k, -d0, -d1, -d2, i4, i6, W, M, v, hp, gp, 0)
    if cur >= 0:
        H[cur] += hp[0]
        Gr[cur] += gp[0]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("faces", type=int)
    ap.add_argument("--repeats", type=int, default=7)
    a = ap.parse_args(argv)
    t = time.perf_counter()
    s = Solver(furnished_floor(a.faces).arrays, SolveOptions(storage="hierarchy", corner_gather=False))
    H, L = s.rows, s.rows.links
    centre = H.tree.centre
    dvec = hl.separations(centre, L.p, L.q)
    N = H.tree.n_nodes
    print(f"built {time.perf_counter() - t:.1f} s: {s.elements.n:,} elements, {N:,} nodes, "
          f"{len(L.p):,} cluster links; load {os.getloadavg()[0]:.1f}", flush=True)
    rng = np.random.default_rng(0)
    for c in (1, 3):
        W, M = rng.standard_normal((N, 3, c)), rng.standard_normal((N, 3, 3, c))
        times = {"recomputed": [], "plain": [], "stored": [], "packed": []}
        Wp, Mp, cp = node_rows(N, c, centre=True)
        Wp[:], Mp[:], cp[:] = W, M, centre
        same = True
        for r in range(a.repeats + 1):
            out = {}
            for name in ("recomputed", "plain", "stored", "packed"):
                Hh, Gr = node_rows(N, c) if name == "packed" else (np.zeros((N, 3, c)), np.zeros((N, 3, 3, c)))
                w0, c0 = time.perf_counter(), time.thread_time()
                if name == "recomputed":           # as the product runs it
                    pk.transfer(L.p, L.q, L.coef, centre, W, M, Hh, Gr)
                elif name == "packed":
                    pk.transfer(L.p, L.q, L.coef, cp, Wp, Mp, Hh, Gr)
                elif name == "plain":
                    plain(L.p, L.q, L.coef, centre, W, M, Hh, Gr)
                else:
                    stored(L.p, L.q, L.coef, dvec, W, M, Hh, Gr)
                if r:
                    times[name].append((time.thread_time() - c0, time.perf_counter() - w0))
                out[name] = (Hh, Gr)
            same &= all(np.array_equal(x, y) for o in ("recomputed", "plain", "packed") for x, y in zip(out[o], out["stored"]))
        print(f"{c} channel(s), medians of {a.repeats} (thread CPU / wall s): " + ", ".join(
            f"{k} {np.median([x[0] for x in v]):.3f} / {np.median([x[1] for x in v]):.3f}"
            for k, v in times.items()) + f"; bit for bit: {same}; load {os.getloadavg()[0]:.1f}", flush=True)


if __name__ == "__main__":
    main()

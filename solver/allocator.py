"""The C allocator's settings for a bake: glibc's malloc (Linux); elsewhere nothing.

numpy takes its buffers from malloc. glibc serves a request under its mmap
threshold from a heap ("arena": one per thread that allocates, up to eight per
core), and after the first large buffer is freed it raises that threshold to
that buffer's size, up to 32 MB. The links' refinement then takes its chunks
(pairs, rays, links of a round: 1-30 MB each) from the heaps, and what it frees
there stays resident, cut up between live buffers: at 50k elements 140 MB of
the links' stage was memory freed but not returned (benchmarks/README.md,
"Memory"). A fixed threshold of MMAP_THRESHOLD maps every buffer at least that
large on its own, returned whole when freed; ARENA_MAX heaps serve the small
rest of the ray threads' requests. `trim()` hands what the heaps hold free back
between stages.

A setting the user made in the environment (MALLOC_MMAP_THRESHOLD_,
MALLOC_ARENA_MAX) is left as it is. In a process whose malloc is not glibc's
(a build with jemalloc) these calls reach glibc's own unused heap: no effect.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

MMAP_THRESHOLD = 1 << 20      # bytes: a buffer this large or larger is mapped on its own
ARENA_MAX = 2                 # heaps for the main thread and the two ray threads' small requests
_M_MMAP_THRESHOLD = -3        # glibc's mallopt parameters (malloc.h)
_M_ARENA_MAX = -8

_libc = None
configured = False


def _glibc():
    global _libc
    if _libc is None:
        _libc = False
        if sys.platform.startswith("linux"):
            try:
                lib = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
                if hasattr(lib, "mallopt") and hasattr(lib, "malloc_trim"):
                    _libc = lib
            except OSError:
                pass
    return _libc


def configure() -> bool:
    """Set the threshold and the heaps (module docstring), once; True if glibc took them."""
    global configured
    lib = _glibc()
    if not lib:
        return False
    if not configured:
        ok = True
        if "MALLOC_MMAP_THRESHOLD_" not in os.environ:
            ok &= lib.mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1
        if "MALLOC_ARENA_MAX" not in os.environ:
            ok &= lib.mallopt(_M_ARENA_MAX, ARENA_MAX) == 1
        configured = ok
    return configured


def trim() -> None:
    """Return the heaps' free pages to the system (malloc_trim: every arena)."""
    lib = _glibc()
    if lib:
        lib.malloc_trim(0)

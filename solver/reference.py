"""The reference a bake's p-error is measured against: which kind, and the tight hierarchy.

Two kinds (SolveOptions.reference_kind):

- "exact": the dense direct solve of the bake's own discrete system (three
  n x n float64 matrices; refused over the memory budget);
- "hierarchy": for scenes where that does not fit, or whose bake used the
  hierarchy, a run of the same hierarchical solver on the same elements with
  a much tighter refinement threshold (link_tolerance divided by
  reference_link_factor) iterated far past the bake's tolerance. It is not
  exact: its distance from the exact solve shrinks with the threshold
  (benchmarks/README.md, "The tight reference"), so p-errors below that
  distance do not mean anything.

"auto" takes the exact solve where it fits and the bake's storage is the
matrix, and the tight hierarchy otherwise.
"""
from __future__ import annotations

import dataclasses
import math
import time


from .hierarchy import matrix as hierarchy
from .iterate import methods
from .iterate.sweeps import conjugate_gradients
from .options import SolveOptions
from .scene import SceneError
from .geometry.enclosed import enclosed
from .transport.closure import close_or_cap
from .transport.formfactor import FormFactors
from .transport.gap import find_cavities

# the tight hierarchy iterates until the change of a step is this share of the emitted energy
REFERENCE_UNSHOT = 1e-7
REFERENCE_MAX_ITERATIONS = 2000
# closure test of the hierarchy's rows (as the bake's: solve.py HIERARCHY_CLOSED_TOL)
CLOSED_TOL = 0.03


def exact_need_mb(n: int) -> float:
    """Memory of the exact solve: G, F and the LU copy, float64."""
    return 3 * 8 * n * n / 2**20


def check_exact_size(n: int, options: SolveOptions) -> None:
    """Refuse an exact solve of `n` elements over the memory budget: the exact
    method, or a reference that must be exact (reference_kind "exact"). A
    reference of kind "auto" falls back to the tight hierarchy instead."""
    need_mb = exact_need_mb(n)
    must = options.method == "exact" or (options.reference and options.reference_kind == "exact")
    if must and need_mb > options.memory_budget_mb:
        what = "the exact solve" if options.method == "exact" else "the exact reference"
        fix = ("another Method with Reference off" if options.method == "exact"
               else "reference_kind 'auto' (the tight hierarchy)")
        raise SceneError(f"{what} of {n} elements needs about {need_mb:,.3g} MB "
                         f"(three dense {n} x {n} float64 matrices), over the memory budget "
                         f"of {options.memory_budget_mb:,.3g} MB: use a larger Max Element "
                         f"Size, a larger budget, or {fix}")


def choose_kind(options: SolveOptions, n: int, storage: str) -> str:
    """"exact" or "hierarchy" for a bake of `n` elements whose rows were `storage`."""
    if options.reference_kind != "auto":
        return options.reference_kind
    fits = exact_need_mb(n) <= options.memory_budget_mb
    return "exact" if fits and storage != "hierarchy" else "hierarchy"


def tight_tolerance(options: SolveOptions) -> float:
    return options.link_tolerance / options.reference_link_factor


def tight_options(options: SolveOptions) -> SolveOptions:
    """The options of a whole Solver run that is the tight reference (the panel's
    Compute Reference runs one): the hierarchy at the tight threshold, conjugate
    gradients to REFERENCE_UNSHOT, no limits, no reference of its own."""
    return dataclasses.replace(
        options, storage="hierarchy", link_tolerance=tight_tolerance(options), method="gathering",
        tolerance=REFERENCE_UNSHOT, max_steps=REFERENCE_MAX_ITERATIONS, time_limit=math.inf,
        reference=False, corner_gather=False, ambient=False).validate()


def tight_hierarchy(elements, visibility, initial, options: SolveOptions):
    """(B, info): the tight-hierarchy reference of the bake's elements.

    Its own form-factor object (no cache) and links; the rays it traces are
    not counted in the bake's statistics. `info`: kind, link_tolerance,
    links and their bytes, iterations, the last step's change (unshot) and
    seconds."""
    t = time.perf_counter()
    rays_before = visibility.rays_cast
    tol = tight_tolerance(options)
    try:
        ff = FormFactors(elements, visibility, cache_memory_mb=0)
        rows = hierarchy.build(elements, ff, initial, theta=options.link_theta, tol=tol, rays=options.link_rays,
                               max_bytes=options.memory_budget_mb * 2**20,
                               shadow_factor=options.link_shadow_factor)
        t_links = time.perf_counter() - t
        if options.open_slits:          # the same system as the bake's (transport/gap.py)
            cav = find_cavities(elements)
            if not cav.empty:
                rows.open_slits(elements, cav)
        # as the bake treats the hierarchy's rows (solve.py _close_or_cap)
        active = close_or_cap(rows, elements.area, options.closure_correction, CLOSED_TOL,
                              lambda act: enclosed(elements, visibility) & (ff.open_frac >= 1.0) & act).active
        st = methods.State(rows, elements.area, elements.reflectance, initial, active=active)
        steps = conjugate_gradients(st, rows.times)
        iterations = 0
        while st.unshot_fraction() > REFERENCE_UNSHOT and iterations < REFERENCE_MAX_ITERATIONS:
            next(steps)
            iterations += 1
    except SceneError as e:
        n, budget = elements.n, options.memory_budget_mb
        raise SceneError(f"no reference fits: the exact solve of {n} elements needs about {exact_need_mb(n):,.3g} MB "
                         f"and the tight hierarchy (link tolerance {tol:.3g}) stopped ({e}), with a memory "
                         f"budget of {budget:,.3g} MB: use a larger Max Element Size or a larger budget") from e
    finally:
        visibility.rays_cast = rays_before
    links = rows.links.stats
    info = {"kind": "hierarchy", "link_tolerance": tol, "factor": options.reference_link_factor,
            "cluster_links": int(links["cluster_links"]), "element_links": int(links["element_links"]),
            "bytes": int(rows.nbytes), "iterations": iterations, "unshot": st.unshot_fraction(),
            "converged": st.unshot_fraction() <= REFERENCE_UNSHOT,
            "links_seconds": t_links, "seconds": time.perf_counter() - t}
    return st.B.copy(), info

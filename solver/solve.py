"""solve(scene, options, callback) -> Result: the solver's one entry point.

`Solver` holds a bake in progress so a caller can run it in time slices (a
modal operator) and read a consistent partial result between slices; `solve`
runs one to the end. Seconds in the history count everything since the
Solver was created (elements, BVH, direct light, form factors, iterations) but
not the reference solve nor the p-error bookkeeping, which only measure.
"""
from __future__ import annotations

import threading
import time

import numpy as np

from . import allocator
from .geometry.blind import blind_backs
from .geometry.coarse_split import coarse_split
from .geometry.elements import build_elements
from .geometry.emitter_split import emitter_split
from .geometry.enclosed import enclosed
from .geometry.occluders import simplify
from .geometry import outlines
from .geometry.visibility import Visibility
from .hierarchy import matrix as hierarchy
from .iterate import methods
from .iterate.error import floors, perror_stats
from . import reference
from .options import Progress, Result, SolveOptions
from .scene import SceneArrays, SceneError
from .transport.closure import CLOSED_TOL, close_or_cap
from .transport.corner_select import NEAR_SPAN
from .transport.corners import gather_corners
from .transport.gap import find_cavities, open_slits_dense, open_slits_packed
from .transport.dense import DenseMatrix
from .transport.direct import direct_irradiance
from .transport.first_bounce import emitter_bounce
from .transport.formfactor import FormFactors
from .transport.packed import packed_bytes

# Row sums of F above 1 + this are geometry errors, not quadrature error.
ROW_SUM_WARN = 0.02
# The closure scaling makes every row 1 and the cap leaves rows at most 1,
# each up to float32 rounding (~1e-7): the s_max of error_bound.
ROW_SUM_ROUNDING = 1e-6
# storage "auto": the hierarchy when the float32 matrix does not fit the cache
# budget, or above this many elements whatever the budget
HIERARCHY_FROM = 60_000
# closure test of the hierarchy's rows: every element within this of 1
HIERARCHY_CLOSED_TOL = 0.03
# the hierarchy's conjugate gradients start from the preview (benchmarks/README.md)
WARM_START = True
# the coarse split's cells cut along what stands on them and lamps close in front (geometry/outlines.py)
OUTLINE_CUTS = True
# the hierarchy's preview traces the input triangles above this many of them (the
# occluders' simplification then comes after the preview); below, the simplified
# occluders from the start (benchmarks/README.md, "The coarse levels' seconds")
SIMPLIFIED_PREVIEW_UNDER = 20_000


class Solver:
    """`defer=True` stops the constructor after the preview (the stages that need
    no form factors or links); `build()` then does the rest (the long stage,
    interruptible on the hierarchy). Otherwise the constructor does both."""

    def __init__(self, scene: SceneArrays, options: SolveOptions | None = None, split=None,
                 defer: bool = False):
        self.options = opts = (options or SolveOptions()).for_quality().validate()
        allocator.configure()          # large buffers mapped apart, returned when freed (allocator.py)
        self._t0 = time.perf_counter()
        self._paused = 0.0
        self.timings = {}
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.built = False
        self.stop_reason = None
        self.reference = None
        self.preview = None
        scene = scene.validated()
        self.warnings = list(scene.warnings)
        self._build_elements(scene, split)
        self.storage = self._choose_storage()
        # a large scene's preview traces against the input triangles (an Embree build of
        # well under a second), its simplified occluders built after it; a small one
        # builds its simplified occluders first, for the whole bake: no second BVH, and
        # few planes have its preview's rays decided without Embree (geometry/clear.py)
        self._quick_preview = self.storage == "hierarchy" and len(scene.triangles) > SIMPLIFIED_PREVIEW_UNDER
        self._build_visibility(scene, simplified=not self._quick_preview)
        self._direct_light(scene)
        self._drop_blind_backs()
        if opts.reference or opts.method == "exact":
            reference.check_exact_size(self.elements.n, opts)
        self._preview(bounce=self.storage == "hierarchy")
        self._scene = scene
        if not defer:
            self.build()

    def build(self, progress=None) -> bool:
        """Form factors or links, the reference, the iteration's start. False when
        stopped first (cancel(), or `progress(stats)` returning True during the
        links): the preview then stays the result and nothing else is set."""
        if self.built:
            return True
        if self._stop.is_set():
            return False
        opts = self.options
        scene, self._scene = self._scene, None
        if self._quick_preview:
            quick = self.visibility
            self._build_visibility(scene)
            self.visibility.rays_cast += quick.rays_cast
            self.visibility.trace_seconds += quick.trace_seconds
            if quick._pool is not None:
                quick._pool.shutdown(wait=False)
            # the preview's BVH over the input triangles: nothing traces it from here
            # (this frame would otherwise hold it through the links)
            del quick
        allocator.trim()
        ff = FormFactors(self.elements, self.visibility, opts.cache_memory_mb)

        def hook(stats):
            return self._stop.is_set() or bool(progress is not None and progress(stats))
        rows = self._whole_matrix(ff, hook)
        if rows is None or self._stop.is_set():
            self._stop.set()
            self.stop_reason = "cancelled"
            return False
        self.ff, self.rows = ff, rows
        allocator.trim()               # what the closure freed
        self.reference = self._reference() if opts.reference else None
        self._start_iteration()
        with self._lock:       # cancel() from another thread: either before this (stopped) or after (built)
            if self._stop.is_set():
                self.stop_reason = "cancelled"
                return False
            self.built = True
        return True

    # ------------------------------------------------------------- stages
    def _build_elements(self, scene, split):
        t = time.perf_counter()
        if self.options.split_near_emitters:
            near = emitter_split(scene)
            if near is not None:
                split = near if split is None else np.maximum(split, near)
        coarse, self.coarse_size = coarse_split(scene, self.options.coarse_divisions)
        cuts = None
        if coarse is not None:
            split = coarse if split is None else np.maximum(split, coarse)
            if OUTLINE_CUTS:       # the large faces' cells cut along contact lines and lamp outlines
                cuts = outlines.segments(scene, np.flatnonzero(coarse > 1))
        self.elements = el = build_elements(scene, self.options.max_element_size, split, cuts)
        self.timings["elements"] = time.perf_counter() - t
        if el.degenerate:
            self.warnings.append(f"{el.degenerate} degenerate triangle(s) skipped (zero area)")
        if el.n == 0:
            raise SceneError("nothing to bake: the scene has no receiving faces with area")

    def _build_visibility(self, scene, simplified=True):
        t = time.perf_counter()
        tri = scene.vertices[scene.triangles]
        area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        if simplified:
            occluders, self.stats_occluders = simplify(tri[area2 > 0])
            self.visibility = Visibility(occluders, threads=self.options.threads)
        else:              # the input mesh as it is, its shared vertices indexed
            kept = scene.triangles[area2 > 0]
            self.stats_occluders = {"triangles_in": len(kept), "triangles_out": len(kept)}
            self.visibility = Visibility(scene.vertices, threads=self.options.threads, indices=kept)
        self.timings["bvh"] = self.timings.get("bvh", 0.0) + time.perf_counter() - t

    def _preview(self, bounce):
        """What a bake shows before its links or form factors: the direct light
        of the lamps (self.initial) plus, with `bounce` (the hierarchy), the
        first bounce of the emitting elements (first_bounce.py); U is what that
        leaves unshot (docs/solver.md, "The preview"). Kept apart from the
        iteration's state: build() never touches it, so another thread may read
        it while the links build."""
        t = time.perf_counter()
        el = self.elements
        st = methods.State(None, el.area, el.reflectance, self.initial)
        if bounce:
            H1 = emitter_bounce(el, self.visibility)
            B = self.initial + el.reflectance * H1
            U = self.initial - el.emission + el.reflectance * H1
            kind = "preview"
            self.timings["preview"] = time.perf_counter() - t
        else:              # nothing shot yet: the iteration's own start
            H1, B, U, kind = 0.0, self.initial.copy(), self.initial.copy(), "start"
        seconds = self.elapsed()
        st.U = U
        row = {"step": 0, "kind": kind, "seconds": seconds, "unshot": st.unshot_fraction(),
               "shots": 0, "gathers": 0, "rays": self.visibility.rays_cast}
        self.preview = {"B": B, "U": U, "incident": self.irradiance + H1, "row": row,
                        "timings": dict(self.timings, total=seconds), "warnings": list(self.warnings),
                        "occluder_triangles": self.stats_occluders["triangles_out"],
                        "ambient": st.ambient() if self.options.ambient else None}

    def _drop_blind_backs(self):
        """Back elements that see nothing (geometry/blind.py) get none of the work."""
        self.blind_dropped = 0
        if not self.options.skip_blind_backs:
            return
        drop = blind_backs(self.elements, self.visibility)
        if drop.any():       # after the direct light: "no light" counts what reached them too
            self.blind_dropped = int(drop.sum())
            self.elements = self.elements.without(drop)
            self.irradiance = self.irradiance[~drop]
            self.initial = self.initial[~drop]

    def _direct_light(self, scene):
        t = time.perf_counter()
        el = self.elements
        self.lights = scene.lights
        self.irradiance = direct_irradiance(el, self.visibility, scene.lights)
        self.initial = el.emission + el.reflectance * self.irradiance
        self.timings["direct_light"] = time.perf_counter() - t
        if not np.any(self.initial > 0):
            raise SceneError("no light: no face emits and no light reaches any face")

    def _whole_matrix(self, ff, progress=None):
        """The storage the iteration reads: the whole matrix when it fits (the
        fastest route for every method: one batched computation, no recomputed
        rows), as float32 (4 n^2 bytes) or else float16 tiles (packed.py);
        otherwise the form factors' own rows on demand."""
        el, opts = self.elements, self.options
        self.closed = None
        self.rows_capped = 0
        self.rows_enclosed = 0     # the hierarchy's rows scaled to 1 as enclosed (closure.close_or_cap)
        self.slits = {"elements": 0, "share": 0.0}    # transport/gap.py: what the lamp gaps' slits let out
        self.takes_part = None     # rows on demand: no row sums, every element counts
        if self.storage == "hierarchy":
            t = time.perf_counter()
            rows = hierarchy.build(el, ff, self.initial, theta=opts.link_theta, tol=opts.link_tolerance,
                                   rays=opts.link_rays, max_bytes=opts.memory_budget_mb * 2**20,
                                   progress=progress, shadow_factor=opts.link_shadow_factor)
            self.timings["links"] = time.perf_counter() - t
            if rows is None:
                return None
            allocator.trim()           # what the refinement freed, before the closure's products
            if opts.open_slits:
                cav = find_cavities(el)
                if not cav.empty:
                    self.slits["elements"], self.slits["share"] = rows.open_slits(el, cav)
            self.ff_open_frac = ff.open_frac
            self._close_or_cap(rows)
            return rows
        if ff.fits_dense() or opts.method == "exact":
            G = ff.precompute() if ff.fits_dense() else ff.dense()
            ff.release_whole()
            sums = ff.G_row_sums
            if opts.open_slits:
                self.slits["elements"], self.slits["share"] = open_slits_dense(G, el.area, find_cavities(el), el)
                sums = None if self.slits["elements"] else sums
            rows = DenseMatrix(G, sums)
            rows.map = self.visibility.map         # its products on the ray threads
        elif ff.fits_packed():
            rows = ff.packed()
            if opts.open_slits:
                self.slits["elements"], self.slits["share"] = open_slits_packed(rows, el.area, find_cavities(el), el)
            if rows.clipped:
                self.warnings.append(f"{rows.clipped} form factor(s) above the float16 range were clipped")
        else:
            if el.n > 1:
                self.warnings.append(
                    f"the form-factor matrix of {el.n} elements needs {packed_bytes(el.n) / 2**20:,.0f} MB even "
                    f"as float16 tiles, over the form-factor cache ({opts.cache_memory_mb:,.0f} MB): rows are computed "
                    "on demand, which is much slower; use a larger Max Element Size "
                    "(or raise the cache: cache_memory_mb)")
            return ff
        self.ff_open_frac = ff.open_frac
        self._close_or_cap(rows)
        return rows

    def _choose_storage(self):
        """The full matrix wherever it is faster (small scenes), links beyond."""
        opts, n = self.options, self.elements.n
        if opts.method == "exact" or opts.storage == "matrix":
            return "matrix"
        if opts.storage == "hierarchy":
            return "hierarchy"
        # the whole matrix is the faster route while it fits the cache budget
        # (float32 to about 28,000 elements at 3 GB, float16 tiles to about
        # 55,000: at 50,000 the tiles and the links take about as long, the
        # tiles with twice the memory); rows on demand are far slower
        # (benchmarks/README.md, "Large scenes")
        fits_packed = packed_bytes(n) <= int(opts.cache_memory_mb * 2**20)    # FormFactors.fits_packed
        return "hierarchy" if n > HIERARCHY_FROM or not fits_packed else "matrix"

    def _close_or_cap(self, rows):
        """Closed rooms made to sum to 1, the enclosed rows to 1, rows over 1
        scaled down (closure.close_or_cap); the report's counts and the error
        bound's largest row sum from what it did. The enclosed rows' closure
        serves both storages: the cap alone cut only the rows over 1 and their
        neighbours with them, a one-signed loss (benchmarks/README.md, "The full
        matrix's enclosed rows")."""
        el = self.elements

        # `open_frac` < 1 elements (covered: their G counts the open part) are left to the cap
        def find(among):
            return enclosed(el, self.visibility, among=among & (self.ff_open_frac >= 1.0))
        # the hierarchy's row sums carry its links' error (about 1%, docs/solver.md)
        tr = close_or_cap(rows, el.area, self.options.closure_correction,
                          HIERARCHY_CLOSED_TOL if self.storage == "hierarchy" else CLOSED_TOL, find)
        self.takes_part, self.closed = tr.active, tr.closed
        self.rows_enclosed, self.rows_capped = tr.enclosed, tr.capped
        if tr.enclosed_seconds is not None:
            self.timings["enclosed"] = tr.enclosed_seconds
        if tr.normalised:
            self._row_sum_max = 1.0 + ROW_SUM_ROUNDING
            return
        s = tr.raw              # the warning is about the geometry: the sums before the closure
        if s.max() > 1 + ROW_SUM_WARN:
            # quadrature next to contact gives rows slightly over 1; coincident or
            # overlapping copies of geometry up to 2 (each sees the room through the other)
            self.warnings.append(
                f"{int((s > 1 + ROW_SUM_WARN).sum())} element(s) see more than their whole "
                f"hemisphere (form-factor row sums up to {s.max():.3f}): coincident or "
                "overlapping faces? Their form factors were scaled down to sum to 1")
        self._row_sum_max = float(min(tr.sums.max(), 1.0 + ROW_SUM_ROUNDING))

    def _reference(self):
        """The reference solution, timed apart from the bake: the exact solve of the
        same discrete system where it fits, else the tight hierarchy (reference.py)."""
        self._pause()
        t = time.perf_counter()
        kind = reference.choose_kind(self.options, self.elements.n, self.storage)
        if kind == "hierarchy":
            ref, self.reference_info = reference.tight_hierarchy(self.elements, self.visibility, self.initial,
                                                                 self.options)
        else:
            if isinstance(self.rows, DenseMatrix):
                G = self.rows.G
            else:  # rows computed afresh, outside the timed bake and its cache
                G = FormFactors(self.elements, self.visibility, cache_memory_mb=0).dense()
                if self.options.open_slits and self.storage == "hierarchy":   # the bake's system (rows on demand: none)
                    open_slits_dense(G, self.elements.area, find_cavities(self.elements), self.elements)
            ref = self._exact(G)
            self.reference_info = {"kind": "exact"}
        self.timings["reference"] = self.reference_info["seconds"] = time.perf_counter() - t
        self._resume()
        return ref

    def _start_iteration(self):
        opts, el = self.options, self.elements
        self.state = methods.State(self.rows, el.area, el.reflectance, self.initial, active=self.takes_part)
        if WARM_START and self.storage == "hierarchy" and opts.method in ("gathering", "auto"):
            # conjugate gradients may start from any guess: the preview's is nearer
            self.state.B = np.where(el.reflectance > 0, self.preview["B"], self.state.B)
        self.history = []
        self._stride = 1
        self.step = 0
        self.stop_reason = "cancelled" if self._stop.is_set() else None   # cancel() from another thread
        self._iter_seconds = 0.0
        self._ff_seconds_before_iterations = self.ff.seconds
        self._steps = None if opts.method == "exact" else methods.make_steps(
            opts.method, self.state, opts.shots_per_session, opts.gathers_per_session)
        self._record("start")

    # ------------------------------------------------------------- timing
    def elapsed(self) -> float:
        return time.perf_counter() - self._t0 - self._paused

    def _pause(self):
        self._pause_start = time.perf_counter()

    def _resume(self):
        self._paused += time.perf_counter() - self._pause_start

    # --------------------------------------------------------------- exact
    def _exact(self, G):
        F = G / self.elements.area[:, None]
        return methods.exact(F, self.elements.reflectance, self.initial)

    # ------------------------------------------------------------- history
    def _record(self, kind):
        st = self.state
        entry = {"step": self.step, "kind": kind, "seconds": self.elapsed(),
                 "unshot": st.unshot_fraction(),
                 "shots": st.shots, "gathers": st.gathers, "rays": self.visibility.rays_cast}
        if self.reference is not None:
            self._pause()
            entry["perror"] = perror_stats(st.B, self.reference, self.elements.area)
            entry["reference"] = self.reference_info["kind"]
            self._resume()
        self.history.append(entry)
        if len(self.history) > self.options.history_limit:
            # keep the start, thin the rest, and record half as often from now on
            self.history = self.history[:1] + self.history[2::2]
            self._stride *= 2

    # --------------------------------------------------------------- run
    def done(self) -> bool:
        return self.stop_reason is not None

    def advance(self, seconds: float = np.inf, callback=None) -> bool:
        """Run steps for up to `seconds`; True when the bake has finished."""
        if self.done():
            return True
        if not self.built and not self.build():
            return True
        opts = self.options
        if opts.method == "exact":
            t = time.perf_counter()
            self.state.B = self._exact(self.rows.G)
            self.state.U[:] = 0
            self._iter_seconds += time.perf_counter() - t
            self.step = 1
            self.stop_reason = "converged"
            self._record("solve")
            return True
        t_slice = time.perf_counter()
        paused_before = self._paused

        def worked():   # this slice's seconds, without the paused p-error bookkeeping
            return time.perf_counter() - t_slice - (self._paused - paused_before)
        last_kind = "start"
        while True:
            if self.state.unshot_fraction() <= opts.tolerance:
                self.stop_reason = "converged"
            elif self.step >= opts.max_steps:
                self.stop_reason = "max_steps"
            elif self._iter_seconds + worked() >= opts.time_limit:
                self.stop_reason = "time_limit"
            if self.stop_reason:
                break
            out = next(self._steps)
            last_kind, count = (out, 1) if isinstance(out, str) else out
            before = self.step
            self.step += count
            if self.step // self._stride != before // self._stride:
                self._record(last_kind)
            if callback is not None:
                prog = Progress(self.step, last_kind, self.elapsed(), self.state.unshot_fraction(), self.state.B)
                if callback(prog):
                    self.stop_reason = "cancelled"
                    break
            if worked() >= seconds:
                break
        self._iter_seconds += worked()
        if self.stop_reason and self.history[-1]["step"] != self.step:
            self._record(last_kind)
        return self.done()

    def cancel(self):
        """Stop: the iteration at its current step, or, from any thread while
        build() runs, the links at their next round (the preview stays the result)."""
        with self._lock:
            if not self.built:
                self._stop.set()
                self.stop_reason = "cancelled"
                return
        if not self.done():
            self.stop_reason = "cancelled"
            if self.history[-1]["step"] != self.step:
                self._record("cancel")

    def result(self, corners: bool = False, on_block=None) -> Result:
        """A consistent snapshot (copies), finished or not. `corners`: also the final
        gather at the corners (for the final write; previews show element values);
        on_block(done, total) is its progress, per block of corners, and True from
        it stops the gather: the corners then take their element's value (None),
        with a warning.
        Before build() has finished (or when it was stopped) that is the preview:
        it reads only what the preview stage set, so another thread may be
        building meanwhile."""
        if not self.built:
            return self._preview_result()
        st = self.state
        timings = dict(self.timings)
        timings["form_factors"] = self.ff.seconds
        ff_during = self.ff.seconds - self._ff_seconds_before_iterations
        timings["iterations"] = max(self._iter_seconds - ff_during, 0.0)
        timings["total"] = self.elapsed()
        el = self.elements
        stats = {"elements": el.n, "triangles": int(len(el.input_triangles)),
                 "element_triangles": int(len(el.tri_vertices)), "steps": self.step,
                 "shots": st.shots, "gathers": st.gathers, "rays": self.visibility.rays_cast,
                 "rows_computed": self.ff.rows_computed, "rows_cached": self.ff.rows_cached,
                 "degenerate_triangles": el.degenerate,
                 "occluder_triangles": self.stats_occluders["triangles_out"],
                 "blind_backs_skipped": self.blind_dropped, "coarse_split_size": self.coarse_size}
        res = Result(
            radiosity=st.B.copy(), elements=el, history=list(self.history),
            stop_reason=self.stop_reason or "running", timings=timings, stats=stats,
            unshot=st.U.copy(), ffa=st.ffa.copy(), reference=self.reference,
            ambient=st.ambient() if self.options.ambient else None, warnings=list(self.warnings))
        if self.reference is not None:
            res.perror = perror_stats(st.B, self.reference, el.area)
        res.error_bound = self.error_bound()
        res.incident = self.incident()
        if corners and self.options.corner_gather and self.rows.whole:
            t = time.perf_counter()
            if self.rows.entry_access:
                rows, pairs = self.rows, self.ff.near_pairs
            else:                        # the hierarchy: its links stand in for entries and rows
                rows = self.rows.gather_view(el, self.ff)
                pairs = None             # the view gives their CSR itself (GatherView.neighbours)
            pairs = pairs or (np.zeros(0, np.int64), np.zeros(0, np.int64))
            out = gather_corners(el, self.visibility, rows, self.lights, st.B, res.incident,
                                 self.irradiance, pairs, self.ff.open_frac, on_block=on_block,
                                 near_span=NEAR_SPAN if self.options.quality == "draft" else None, stats=stats)
            if out is None:
                res.warnings.append("the final gather at the corners was stopped: "
                                    "the corners show their element's value")
            else:
                res.corners, res.corner_incident = out
            stats["corners_gathered"] = out is not None
            timings["corners"] = time.perf_counter() - t
            allocator.trim()
            timings["total"] = self.elapsed()
        stats["closed"] = self.closed
        stats["storage"] = self.storage
        if self.storage == "hierarchy":
            stats["links"] = dict(self.rows.links.stats, bytes=self.rows.nbytes, nodes=self.rows.tree.n_nodes)
        stats["rows_capped"] = self.rows_capped
        stats["rows_enclosed"] = self.rows_enclosed
        stats["slits"] = dict(self.slits)
        if self.reference is not None:
            stats["reference"] = dict(self.reference_info)
        stats["seeing_nothing"] = 0 if self.takes_part is None else int((~self.takes_part).sum())
        if self.options.method == "auto":
            stats["auto_choice"] = getattr(st, "auto_choice", None)
        return res

    def _preview_result(self):
        pv, el = self.preview, self.elements
        stats = {"elements": el.n, "triangles": int(len(el.input_triangles)),
                 "element_triangles": int(len(el.tri_vertices)), "steps": 0, "shots": 0, "gathers": 0,
                 "rays": pv["row"]["rays"], "rows_computed": 0, "rows_cached": 0,
                 "degenerate_triangles": el.degenerate, "occluder_triangles": pv["occluder_triangles"],
                 "blind_backs_skipped": self.blind_dropped, "closed": None, "storage": self.storage,
                 "rows_capped": 0, "rows_enclosed": 0, "seeing_nothing": 0, "preview": pv["row"]["kind"] == "preview"}
        timings = dict(pv["timings"])
        timings["total"] = self.elapsed()
        return Result(radiosity=pv["B"].copy(), elements=el, history=[dict(pv["row"])],
                      stop_reason=self.stop_reason or "running", timings=timings, stats=stats,
                      unshot=pv["U"].copy(), ffa=np.zeros(el.n), reference=None,
                      ambient=None if pv["ambient"] is None else pv["ambient"].copy(),
                      warnings=list(pv["warnings"]), incident=pv["incident"].copy())

    def incident(self):
        """Irradiance H arriving at each element: direct light plus F B.

        B = E + rho (H_direct + F B), so H = (B - E) / rho wherever rho > 0;
        black elements (lamps) need their own row of F. This is the "light
        only" output: albedo * H / pi is the outgoing radiance without emission.
        """
        st = self.state
        H = np.zeros_like(st.B)
        ok = st.rho > 0
        H[ok] = (st.B - self.elements.emission)[ok] / st.rho[ok]
        black = np.flatnonzero(~ok.all(1))
        if len(black) > 8 and self.rows.whole:      # one product beats many rows
            FB = self.rows.times(st.B)[black] / st.A[black, None]
        else:
            FB = np.array([(self.rows.row(int(i)) / st.A[i]) @ st.B for i in black]).reshape(-1, 3)
        H[black] = np.where(ok[black], H[black], self.irradiance[black] + FB)
        return H

    def error_bound(self):
        """A guaranteed bound on |p-error| from what is left to do, or None.

        The error e = B* - B solves (I - P F) e = r with r the residual, so
        |e|_max <= |r|_max / (1 - rho_max * s_max) (s_max the largest row sum
        of F, <= 1 up to quadrature). With the whole matrix r is computed
        exactly; otherwise |r| <= rho_max |U|_max for the shooting methods
        (r = P F U - K with 0 <= K <= P F U). Relative to max(B, floor): an
        upper bound of |p| wherever B <= B* (every method but overshooting).
        """
        st = self.state
        rho_max = st.rho.max(0)
        if self.rows.whole:                  # float32 or float16 tiles: r exactly
            s_max = self._row_sum_max
            FB = self.rows.times(st.B) / st.A[:, None]
            r = np.abs(st.E + st.rho * FB - st.B).max(0)
        elif self.options.method in ("shooting", "interleaved", "auto", "overshooting"):
            s_max = 1.0 + 2e-4    # the quadrature's measured row-sum tolerance
            r = rho_max * np.abs(st.U).max(0)
        else:
            return None
        gap = 1.0 - rho_max * s_max
        if np.any(gap <= 0):
            return {"max": None, "mean": None}
        e = r / gap
        rel = e[None, :] / np.maximum(st.B, floors(st.B, st.A)[None, :])
        w = st.A / st.A.sum()
        return {"max": float(rel.max()), "mean": float(w @ rel.mean(1)),
                "absolute": e.tolist(), "valid": self.options.method != "overshooting"}


def solve(scene: SceneArrays, options: SolveOptions | None = None, callback=None, split=None) -> Result:
    """Bake `scene` with `options`; `callback(Progress)` may return True to cancel.

    `split` (T,) optionally forces a k x k split per input triangle (adaptive.py).
    The result carries the corners' final gather (options.corner_gather).
    """
    s = Solver(scene, options, split)
    s.advance(callback=callback)
    return s.result(corners=s.stop_reason != "cancelled")

"""Options in, result out: the solver's public types."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

import numpy as np

METHODS = ("interleaved", "auto", "shooting", "overshooting", "gathering", "exact")
STORAGES = ("auto", "matrix", "hierarchy")
REFERENCE_KINDS = ("auto", "exact", "hierarchy")
QUALITIES = ("full", "draft")
# what the Draft quality changes besides the corners it gathers (SolveOptions.for_quality;
# chosen by measurement: benchmarks/README.md, "A Draft quality")
DRAFT_LINK_TOLERANCE = 5e-2
DRAFT_LINK_RAYS = 4
DRAFT_SHADOW_FACTOR = 1.0     # Draft's partly visible links as before the Full default's 0.1 (its coarse links)
DRAFT_TOLERANCE = 1e-3


@dataclass
class SolveOptions:
    method: str = "auto"               # the fastest route; "interleaved" is the paper's sessions
    shots_per_session: int = 100        # S
    gathers_per_session: int = 25       # G
    max_steps: int = 200_000            # shots + gathers (+ row updates for gathering)
    tolerance: float = 1e-4             # stop when unshot energy / emitted energy <= this
    time_limit: float = math.inf        # seconds of iteration
    max_element_size: float = math.inf  # longest element edge, scene units
    cache_memory_mb: float = 3072.0     # memory for the form-factor matrix: built whole up front
                                        # as float32 when 4 n^2 bytes fit (~28,000 elements),
                                        # else as float16 upper-triangle tiles (~n^2 bytes,
                                        # ~55,000), else rows on demand in an LRU cache
    memory_budget_mb: float = 8192.0    # refuse work (exact solve) that needs more than this
    closure_correction: bool = True     # closed rooms: rows of F sum to exactly 1 (closure.py)
    reference: bool = False             # also compute a reference solution and p-error against it
    reference_kind: str = "auto"        # "exact": the dense direct solve (refused over memory_budget_mb);
                                        # "hierarchy": the hierarchy with link_tolerance / reference_link_factor,
                                        # converged tight; "auto": exact where it fits and the bake's storage
                                        # is the matrix, else the tight hierarchy
    reference_link_factor: float = 10.0  # the tight hierarchy's link_tolerance is the bake's divided by this
    ambient: bool = False               # add Cohen's ambient term to the displayed result
    corner_gather: bool = True          # final gather: each corner at its own point (transport/corners.py)
    skip_blind_backs: bool = True       # back elements that see nothing get no work (geometry/blind.py)
    split_near_emitters: bool = True    # faces with a lamp just in front split finely (geometry/emitter_split.py)
    coarse_divisions: float = 6.0       # faces longer than the scene's diagonal / this are split, within a
                                        # budget (geometry/coarse_split.py); 0: off
    open_slits: bool = True             # the gap between a lamp and the ceiling over it lets its light out
                                        # through the slit at its rim (transport/gap.py; the full matrix)
    storage: str = "auto"               # "matrix": every pair's form factor; "hierarchy": links between
                                        # clusters (solver/hierarchy/); "auto": the hierarchy where the matrix does not fit
    link_theta: float = 0.5             # hierarchy: (R_p + R_q) / distance below which two clusters may link
    link_tolerance: float = 1.25e-3     # hierarchy: the oracle's bound on what one link may move, relative
    link_rays: int = 4                  # hierarchy: visibility rays per cluster link
    link_shadow_factor: float = 0.1     # hierarchy: a partly visible link is refined where m min(V, 1 - V)
                                        # is over link_tolerance times this (its shadow falls whole on some
                                        # receivers: benchmarks/README.md, "The links' error per receiver")
    threads: int = 2                    # ray-tracing threads
    history_limit: int = 2000           # at most this many history rows (evenly strided)
    quality: str = "full"               # "draft": the corners gathered only near other geometry
                                        # (transport/corner_select.py), the hierarchy at a looser link
                                        # tolerance (for_quality)

    def validate(self) -> "SolveOptions":
        if self.method not in METHODS:
            raise ValueError(f"unknown method {self.method!r}; choose one of {', '.join(METHODS)}")
        for name in ("shots_per_session", "gathers_per_session", "threads", "history_limit"):
            v = getattr(self, name)
            if int(v) != v or v < (0 if name == "gathers_per_session" else 1):
                raise ValueError(f"{name} must be a positive integer, got {v}")
        if int(self.max_steps) != self.max_steps or self.max_steps < 0:
            raise ValueError(f"max_steps must be a non-negative integer, got {self.max_steps}")
        if self.storage not in STORAGES:
            raise ValueError(f"unknown storage {self.storage!r}; choose one of {', '.join(STORAGES)}")
        if self.quality not in QUALITIES:
            raise ValueError(f"unknown quality {self.quality!r}; choose one of {', '.join(QUALITIES)}")
        if self.reference_kind not in REFERENCE_KINDS:
            raise ValueError(f"unknown reference_kind {self.reference_kind!r}; choose one of {', '.join(REFERENCE_KINDS)}")
        if not (self.reference_link_factor >= 1):
            raise ValueError(f"reference_link_factor must be >= 1, got {self.reference_link_factor}")
        if not (0 < self.link_theta < 1):
            raise ValueError(f"link_theta must be in (0, 1), got {self.link_theta}")
        if not (self.link_shadow_factor > 0):
            raise ValueError(f"link_shadow_factor must be > 0, got {self.link_shadow_factor}")
        if not (self.link_tolerance > 0):
            raise ValueError(f"link_tolerance must be > 0, got {self.link_tolerance}")
        if int(self.link_rays) != self.link_rays or self.link_rays < 1:
            raise ValueError(f"link_rays must be a positive integer, got {self.link_rays}")
        if not (self.tolerance >= 0):
            raise ValueError(f"tolerance must be >= 0, got {self.tolerance}")
        if not (self.time_limit > 0):
            raise ValueError(f"time_limit must be > 0 seconds, got {self.time_limit}")
        if not (self.coarse_divisions >= 0 and np.isfinite(self.coarse_divisions)):
            raise ValueError(f"coarse_divisions must be a finite number >= 0, got {self.coarse_divisions}")
        if not (self.max_element_size > 0):
            raise ValueError(f"max_element_size must be > 0, got {self.max_element_size}")
        if not (self.cache_memory_mb >= 0):
            raise ValueError(f"cache_memory_mb must be >= 0, got {self.cache_memory_mb}")
        if not (self.memory_budget_mb > 0):
            raise ValueError(f"memory_budget_mb must be > 0, got {self.memory_budget_mb}")
        return self

    def for_quality(self) -> "SolveOptions":
        """These options with the quality's own choices (the same options again when
        applied twice): Draft takes the hierarchy where the storage is left to
        "auto" (the links are cheaper than the matrix's form factors on a 5k-element
        scene) at a link tolerance of at least DRAFT_LINK_TOLERANCE (and a shadow factor
        of at least DRAFT_SHADOW_FACTOR), and stops at an
        unshot fraction of DRAFT_TOLERANCE where a tighter one was asked for."""
        if self.quality != "draft":
            return self
        return replace(self, storage="hierarchy" if self.storage == "auto" else self.storage,
                       link_tolerance=max(self.link_tolerance, DRAFT_LINK_TOLERANCE),
                       link_rays=min(self.link_rays, DRAFT_LINK_RAYS),
                       link_shadow_factor=max(self.link_shadow_factor, DRAFT_SHADOW_FACTOR),
                       tolerance=max(self.tolerance, DRAFT_TOLERANCE))

    def as_dict(self) -> dict:
        d = asdict(self)
        return {k: (None if isinstance(v, float) and math.isinf(v) else v) for k, v in d.items()}


@dataclass
class Progress:
    """What the callback sees after each step; return True from it to cancel."""
    step: int
    kind: str
    seconds: float
    unshot: float                 # unshot energy relative to the emitted energy
    radiosity: np.ndarray         # (n,3) current exitance, read-only view


@dataclass
class Result:
    radiosity: np.ndarray         # (n,3) exitance W/m^2 per element
    elements: object              # mesh.Elements
    history: list                 # dicts: step, kind, seconds, unshot[, perror]
    stop_reason: str              # converged | max_steps | time_limit | cancelled
    timings: dict
    stats: dict
    unshot: np.ndarray            # (n,3) what is still unshot (0 for exact)
    ffa: np.ndarray               # (n,) covered form factor sum of the last session
    reference: np.ndarray | None = None
    perror: dict | None = None
    ambient: np.ndarray | None = None   # (n,3) display-only correction, when asked for
    error_bound: dict | None = None     # guaranteed bound on |p-error| (see Solver.error_bound)
    incident: np.ndarray | None = None  # (n,3) irradiance H arriving at each element (W/m^2)
    corners: np.ndarray | None = None   # (T,3,3) radiosity at each input corner's point (final gather)
    corner_incident: np.ndarray | None = None   # (T,3,3) irradiance H there
    warnings: list = field(default_factory=list)

    @property
    def converged(self) -> bool:
        return self.stop_reason == "converged"

    def display_radiosity(self) -> np.ndarray:
        return self.radiosity if self.ambient is None else self.radiosity + self.ambient

"""The bake's settings: what the panel, the operator and the CLI set.

Solver settings take their defaults from `SolveOptions` (each default is
written once, there). Blender properties cannot hold infinity, so "no limit"
is 0 here (time limit, element size) and infinity in `SolveOptions`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ...solver.options import QUALITIES, SolveOptions
from ..bridge.export import RECEIVERS, TWO_SIDED

_SOLVE = SolveOptions()
QUALITY_NAMES = tuple(q.upper() for q in QUALITIES)     # FULL | DRAFT, as Blender enums are spelt


def _none_if_zero(x):
    return float(x) if x > 0 else math.inf


@dataclass
class BakeSettings:
    quality: str = _SOLVE.quality.upper()   # FULL | DRAFT (SolveOptions.quality, for_quality)
    method: str = _SOLVE.method
    storage: str = _SOLVE.storage      # auto | matrix | hierarchy (solver/hierarchy/)
    shots_per_session: int = _SOLVE.shots_per_session
    gathers_per_session: int = _SOLVE.gathers_per_session
    max_steps: int = _SOLVE.max_steps
    tolerance: float = _SOLVE.tolerance
    time_limit: float = 0.0            # seconds, 0 = none
    max_element_size: float = 0.0      # scene units, 0 = no subdivision
    coarse_divisions: float = _SOLVE.coarse_divisions   # faces longer than the scene's diagonal / this
                                                        # are split (geometry/coarse_split.py), 0 = off
    attribute: str = "Radiosity"
    smooth: bool = True
    to_new_meshes: bool = False
    reference: bool = False
    threads: int = _SOLVE.threads
    memory_budget_mb: float = _SOLVE.memory_budget_mb   # refuse an exact solve / reference that needs more
    receivers: str = "ALL"             # ALL | SELECTED (others: shadow casters only)
    two_sided: str = "AUTO"            # AUTO (open surfaces) | ALWAYS | NEVER; emitters always
    single_user: bool = False          # linked duplicates: give each written object its own mesh
    adaptive_levels: int = 0           # solver.adaptive refinements after the first solve, 0 = off
    adaptive_threshold: float = 0.2    # split where the relative step of incident light exceeds this
    min_element_size: float = 0.0      # scene units: adaptive splits stop above this edge length
    max_elements: int = 20_000         # adaptive element budget (highest contrast split first)

    def solve_options(self) -> SolveOptions:
        return SolveOptions(
            method=self.method,
            storage=self.storage,
            shots_per_session=int(self.shots_per_session),
            gathers_per_session=int(self.gathers_per_session),
            max_steps=int(self.max_steps),
            tolerance=float(self.tolerance),
            time_limit=_none_if_zero(self.time_limit),
            max_element_size=_none_if_zero(self.max_element_size),
            coarse_divisions=float(self.coarse_divisions),
            reference=bool(self.reference),
            threads=int(self.threads),
            memory_budget_mb=float(self.memory_budget_mb),
            quality=str(self.quality).lower(),
        ).for_quality().validate()

    def validate(self) -> "BakeSettings":
        """Raise ValueError naming the first bad setting."""
        if self.quality not in QUALITY_NAMES:
            raise ValueError(f"quality must be one of {', '.join(QUALITY_NAMES)}, got {self.quality!r}")
        self.solve_options()
        if self.receivers not in RECEIVERS:
            raise ValueError(f"receivers must be one of {', '.join(RECEIVERS)}, got {self.receivers!r}")
        if self.two_sided not in TWO_SIDED:
            raise ValueError(f"two_sided must be one of {', '.join(TWO_SIDED)}, got {self.two_sided!r}")
        if not str(self.attribute).strip():
            raise ValueError("attribute name must not be empty")
        if int(self.adaptive_levels) != self.adaptive_levels or self.adaptive_levels < 0:
            raise ValueError(f"adaptive_levels must be an integer >= 0, got {self.adaptive_levels!r}")
        if not (0 < self.adaptive_threshold < math.inf):
            raise ValueError(f"adaptive_threshold must be a finite number > 0, got {self.adaptive_threshold!r}")
        if not (0 <= self.min_element_size < math.inf):
            raise ValueError(f"min_element_size must be a finite number >= 0, got {self.min_element_size!r}")
        if int(self.max_elements) != self.max_elements or self.max_elements < 1:
            raise ValueError(f"max_elements must be an integer >= 1, got {self.max_elements!r}")
        return self

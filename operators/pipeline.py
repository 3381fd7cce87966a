"""One bake, start to end: export -> solve -> write back -> report.

Shared by the operator (operators/bake.py) and the CLI (operators/cli.py).
"""
from __future__ import annotations

import json
import math
import os
import sys
import time
import uuid
from dataclasses import asdict, dataclass, field

from ..solver.options import SolveOptions
from . import export as export_mod
from . import writeback

REPORT_SCHEMA = 1


@dataclass
class BakeSettings:
    method: str = "interleaved"
    shots_per_session: int = 100
    gathers_per_session: int = 25
    max_steps: int = 200_000
    tolerance: float = 1e-4
    time_limit: float = 0.0            # seconds, 0 = none
    max_element_size: float = 0.0      # scene units, 0 = no subdivision
    attribute: str = "Radiosity"
    smooth: bool = True
    to_new_meshes: bool = False
    reference: bool = False
    threads: int = 2

    def solve_options(self) -> SolveOptions:
        return SolveOptions(
            method=self.method,
            shots_per_session=int(self.shots_per_session),
            gathers_per_session=int(self.gathers_per_session),
            max_steps=int(self.max_steps),
            tolerance=float(self.tolerance),
            time_limit=float(self.time_limit) if self.time_limit > 0 else math.inf,
            max_element_size=float(self.max_element_size) if self.max_element_size > 0 else math.inf,
            reference=bool(self.reference),
            threads=int(self.threads),
        ).validate()


@dataclass
class BakeOutcome:
    report: dict
    result: object
    export: object
    written: list = field(default_factory=list)
    warnings: list = field(default_factory=list)


class ProgressPrinter:
    """Progress callback: one line at most every `every` seconds (background mode)."""

    def __init__(self, stream=sys.stdout, every=1.0, enabled=True):
        self.stream, self.every, self.enabled = stream, every, enabled
        self._last = -math.inf

    def __call__(self, p):
        if not self.enabled:
            return False
        now = time.perf_counter()
        if now - self._last >= self.every:
            self._last = now
            print(f"radiosity: step {p.step} ({p.kind}) unshot {p.unshot:.3e} at {p.seconds:.1f} s",
                  file=self.stream, flush=True)
        return False


def _finite(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if hasattr(x, "tolist"):
        return _finite(x.tolist())
    return x


def run_bake(settings: BakeSettings, depsgraph=None, callback=None) -> BakeOutcome:
    """Bake the active scene. Raises ExportError / WritebackError / SceneError / ValueError."""
    from ..solver.solve import solve     # imported late: the solver may be absent at register time

    t0 = time.perf_counter()
    options = settings.solve_options()
    ex = export_mod.export_scene(depsgraph)
    t_export = time.perf_counter() - t0
    result = solve(ex.arrays, options, callback)
    t1 = time.perf_counter()
    if settings.to_new_meshes:
        plans = writeback.plan_new_meshes(ex, result, settings.smooth)
        skipped = []
        written = writeback.apply_new_meshes(plans, settings.attribute)
    else:
        planned, skipped = writeback.plan_corner_colours(ex, result, settings.smooth)
        written = writeback.apply_corner_colours(planned, settings.attribute)
    t_write = time.perf_counter() - t1
    warnings = list(ex.warnings) + [f"not written: {s}" for s in skipped] + list(getattr(result, "warnings", []))
    total = time.perf_counter() - t0
    st = dict(result.timings)
    timings = {
        "export": t_export,
        "elements": st.get("elements"),
        "bvh": st.get("bvh"),
        "form_factors": st.get("form_factors"),
        "direct_light": st.get("direct_light"),
        "iterations": st.get("iterations"),
        "reference": st.get("reference"),
        "solve": st.get("total"),
        "writeback": t_write,
        "total": total,
    }
    history = []
    for h in result.history:
        row = {"step": int(h["step"]), "kind": h["kind"],
               "seconds": t_export + float(h["seconds"]), "unshot": float(h["unshot"])}
        if h.get("perror") is not None:
            row["perror"] = h["perror"]
        history.append(row)
    report = {
        "schema": REPORT_SCHEMA,
        "scene": {
            **ex.stats,
            "elements": int(result.elements.n),
            "written": written,
            "warnings": warnings,
        },
        "settings": asdict(settings),
        "solver_options": options.as_dict(),
        "result": {
            "stop_reason": result.stop_reason,
            "steps": int(history[-1]["step"]) if history else 0,
            "final_unshot": history[-1]["unshot"] if history else None,
            "perror": result.perror,
            "stats": dict(result.stats),
        },
        "timings": timings,
        "history": history,
    }
    return BakeOutcome(_finite(report), result, ex, written, warnings)


def atomic_write(path, write, suffix=""):
    """Call write(tmp_path) with a fresh (not yet existing) path beside `path`,
    then move it onto `path`; on failure no file is left behind."""
    path = os.path.abspath(path)
    d, base = os.path.split(path)
    tmp = os.path.join(d, f".{base}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}{suffix}")
    try:
        write(tmp)
        if not os.path.exists(tmp):
            raise OSError(f"could not write {path}")
        os.replace(tmp, path)
    except BaseException:
        for junk in (tmp, tmp + "1"):       # Blender's .blend1 backup, should it appear
            if os.path.exists(junk):
                os.unlink(junk)
        raise


def write_report(path, report):
    def w(tmp):
        with open(tmp, "w") as f:
            json.dump(report, f, indent=1)
            f.write("\n")
    atomic_write(path, w, ".json")

"""The add-on's in-memory state: the last bake of each scene and the bake running now.

Solver state lives here, in Python, never in Blender properties: only
settings and statistics go there (Scene.radiosity_stats). A leaf module:
the bake writes it, the views, Clear and the panel read it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...solver.iterate.error import estimated_perror


@dataclass
class Run:
    """One bake's trace for the convergence plot (one line per run)."""
    label: str
    steps: list = field(default_factory=list)
    seconds: list = field(default_factory=list)
    unshot: list = field(default_factory=list)
    estimated: list = field(default_factory=list)   # area-weighted mean estimated |p|
    perror: list = field(default_factory=list)      # true mean |p| (None without reference)


@dataclass
class Session:
    """What the views need from the last bake of one scene."""
    export: object = None
    result: object = None
    settings: object = None
    reference: np.ndarray | None = None   # reference B* of the same elements (reference.py)
    reference_kind: str | None = None     # "exact" or "hierarchy" (solver/reference.py)
    runs: list = field(default_factory=list)


SESSIONS: dict = {}      # scene name -> Session
ACTIVE: dict = {}        # scene name -> LiveBake running modally (Stop finds it here)
MAX_RUNS = 8             # convergence plot keeps the last few runs


def session(scene) -> Session:
    return SESSIONS.setdefault(scene.name, Session())


def edit_mode_objects(scene):
    return [o.name for o in scene.objects if o.type == "MESH" and o.mode == "EDIT"]


def mean_estimated(B, U, elements):
    """Area-weighted mean of the estimated |p| (solver/iterate/error.py) of radiosity B, unshot U."""
    est = estimated_perror(B, U, elements.area, elements.reflectance)
    return float((elements.area / elements.area.sum()) @ est.mean(1))


def set_stats(st, stats, seconds, unshot, estimated, perror, stop_reason, progress):
    """Fill Scene.radiosity_stats (`stats`: a Result.stats-like dict)."""
    for k in ("elements", "triangles", "steps", "shots", "gathers"):
        setattr(st, k, int(stats.get(k, 0)))
    st.rays = float(stats.get("rays", 0))
    st.seconds = seconds
    st.unshot = unshot
    st.estimated_error = estimated
    st.has_perror = perror is not None
    st.perror = perror if perror is not None else 0.0
    st.stop_reason = stop_reason
    st.progress = progress


def has_session(scene) -> bool:
    """A finished bake of this scene is in memory (the error views and the reference need it)."""
    ses = SESSIONS.get(scene.name) if scene is not None else None
    return ses is not None and ses.result is not None and scene.name not in ACTIVE


# --------------------------------------------------------------------------- poll reasons
#
# Each poll that can say no names why and what to do, in one capitalised line
# (Blender shows it in the greyed-out button's tooltip: Operator.poll_message_set).

RUNNING = "A bake is running: press Esc or Stop"
NOT_RUNNING = "No bake is running: press Bake to start one"


def running_refusal(scene):
    """Why an operator that changes the bake's attributes must wait, or None."""
    if scene is None:
        return "Needs a scene"
    if scene.name not in ACTIVE:
        return None
    return getattr(ACTIVE[scene.name], "refusal", RUNNING)    # a bake, or the reference (reference.py)


def session_refusal(scene, needs):
    """Why an operator that reads the last bake in memory cannot run, or None.
    `needs`: what the last bake is for, e.g. "the error views show the last bake of this session"."""
    why = running_refusal(scene)
    if why:
        return why
    ses = SESSIONS.get(scene.name)
    if ses is None or ses.result is None:
        return f"Bake first: {needs} (opening a file forgets it)"
    return None


def allow(cls, why):
    """poll's answer: True when `why` is None; else False, with `why` as the reason shown."""
    if why:
        cls.poll_message_set(why)
        return False
    return True

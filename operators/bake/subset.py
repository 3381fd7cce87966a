"""Bake what changed: bake a subset, keep the rest, remember what was baked how.

Subset (Objects in the panel, ``Scene.radiosity.subset``, which ``radiosity.bake``
honours in its live and blocking paths): the selected objects or a collection's
objects (nested collections included) are baked; every other render-visible
object stays in the scene for the light transport and keeps its previous bake.
How the others take part (``others``):

* ``REFLECT`` (default): they cast shadows *and* reflect light (the whole scene
  is solved, only the subset is written: ``pipeline.run_bake(write_only=...)``).
  The subset's colours equal those of a full bake of the same scene.
* ``SHADOW``: they only cast shadows (``receivers = SELECTED``: no elements, so
  no reflected light from them; faster on large scenes, the subset is darker
  where light used to bounce off the others).

Record: every object written gets the custom property ``radiosity_bake`` (a
JSON string: ID properties round-trip it, and a saved .blend keeps it) with the
time, the settings, the subset, ``others`` and the attributes written. The
panel lists it; a subset bake's report (``report_path``) adds ``"baked"``
(object -> record) and ``"kept"`` (objects with an earlier record, not rebaked).
"""
from __future__ import annotations

import contextlib
from dataclasses import dataclass

import bpy

from ..bridge.outputs import light_name, write_light_only
from ..bridge.records import records
from . import live, pipeline
from .settings import BakeSettings

RECORD = "radiosity_bake"
SUBSETS = [("ALL", "All", "Bake every render-visible mesh"),
           ("SELECTED", "Selected Only", "Bake the selected objects; the others light the scene and keep their bake"),
           ("COLLECTION", "Collection", "Bake the objects of one collection; the others light the scene and keep their bake")]
OTHERS = [("REFLECT", "Shadows + Reflection",
           "Objects outside the subset cast shadows and reflect light (whole scene solved)"),
          ("SHADOW", "Shadows Only", "Objects outside the subset only cast shadows (faster, no bounce off them)")]


class SubsetError(ValueError):
    """The subset cannot be baked; one-line message."""


def subset_names(scene, subset="ALL", collection=""):
    """Object names to bake, or None for all."""
    if subset == "ALL":
        return None
    if subset == "SELECTED":
        names = [o.name for o in scene.objects if o.select_get()]
        if not names:
            raise SubsetError("Nothing selected: select the objects to bake, or set Objects to All")
        return names
    if subset == "COLLECTION":
        coll = bpy.data.collections.get(collection) if collection else None
        if coll is None:
            raise SubsetError(f"No collection {collection!r}: pick one in Collection" if collection
                              else "No collection chosen: pick one in Collection")
        names = [o.name for o in coll.all_objects if scene.objects.get(o.name) is not None]
        if not names:
            raise SubsetError(f"Collection {collection!r} holds no object of this scene: pick another in Collection")
        return names
    raise SubsetError(f"Objects must be ALL, SELECTED or COLLECTION, got {subset!r}")


class _Selection:
    """Select exactly `names` for the exporter's receivers = SELECTED; restore after."""

    def __init__(self, scene, view_layer, names):
        self.scene, self.view_layer, self.names = scene, view_layer, set(names)

    def __enter__(self):
        self.saved = {o.name: o.select_get(view_layer=self.view_layer) for o in self.scene.objects}
        for o in self.scene.objects:
            try:
                o.select_set(o.name in self.names, view_layer=self.view_layer)
            except RuntimeError:      # not in this view layer: not exported either
                pass
        return self

    def __exit__(self, *exc):
        for name, sel in self.saved.items():
            o = bpy.data.objects.get(name)
            if o is not None:
                try:
                    o.select_set(sel, view_layer=self.view_layer)
                except RuntimeError:
                    pass
        return False


@dataclass
class SubsetPlan:
    """What a bake of a subset does differently, for every bake path (the blocking
    bake_subset below, the live bake in live.py): which objects the export writes
    (`write_only`), the selection it sees (`selection`, for SHADOW), the record,
    and after the write the light-only output and the report's "kept"."""
    subset: str = "ALL"
    collection: str = ""
    others: str = "REFLECT"
    output: str = "FULL"
    names: list | None = None           # objects to bake, None = all
    view_layer: object = None

    @property
    def write_only(self):
        return set(self.names) if self.names is not None and self.others == "REFLECT" else None

    def record(self, settings):
        attrs = [settings.attribute]
        if self.output == "LIGHT" and not settings.to_new_meshes:
            attrs.append(light_name(settings.attribute))
        return dict(subset=self.subset, collection=self.collection, others=self.others, output=self.output,
                    attributes=attrs)

    def selection(self, scene):
        """The export's selection: exactly the subset for SHADOW (receivers = SELECTED)."""
        if self.names is not None and self.others == "SHADOW":
            return _Selection(scene, self.view_layer, self.names)
        return contextlib.nullcontext()

    def warnings(self, warnings):
        """The Info editor's warnings: objects left out on purpose are not news."""
        if self.names is None:
            return list(warnings)
        return [w for w in warnings if "not in the baked subset" not in w and "not a receiver" not in w]

    def after(self, scene, settings, outcome):
        """Light only (when asked) and the report's "kept" (objects with an earlier bake)."""
        if self.output == "LIGHT" and not settings.to_new_meshes:
            write_light_only(scene, outcome.export, outcome.result, settings.attribute, settings.smooth)
        done = set(outcome.written)      # outcome.report["baked"]: pipeline.finish recorded them
        outcome.report["kept"] = sorted(n for n, _ in records(scene) if n not in done)

    def summary(self, outcome):
        """The Info line's tail for a subset bake ('' for a bake of everything)."""
        if self.names is None:
            return ""
        return f"; baked {len(outcome.written)} object(s), kept {len(outcome.report.get('kept', ()))}"


def plan_subset(context, settings, subset="ALL", collection="", others="REFLECT", output="FULL") -> SubsetPlan:
    """Check the subset and set `settings.receivers` for it; raises SubsetError."""
    scene = context.scene
    names = subset_names(scene, subset, collection)
    if names is not None and settings.to_new_meshes:
        raise SubsetError("A subset bake writes onto the objects' own meshes: turn off Bake to New Meshes, "
                          "or set Objects to All (new meshes replace the whole Radiosity Bake collection)")
    if others not in ("REFLECT", "SHADOW"):
        raise SubsetError(f"Others must be REFLECT or SHADOW, got {others!r}")
    if output not in ("FULL", "LIGHT"):
        raise SubsetError(f"Output must be FULL or LIGHT, got {output!r}")
    if names is not None:
        settings.receivers = "SELECTED" if others == "SHADOW" else "ALL"
    return SubsetPlan(subset, collection, others, output, names, context.view_layer)


def bake_subset(context, settings, subset="ALL", collection="", others="REFLECT", output="FULL",
                callback=None):
    """Bake (blocking); pipeline.finish records the subset. Returns the pipeline's
    BakeOutcome, whose report gains "kept". Raises what run_bake raises, or SubsetError."""
    return run_plan(context, settings, plan_subset(context, settings, subset, collection, others, output),
                    callback)


def run_plan(context, settings, plan, callback=None):
    """bake_subset with its plan made (plan_subset)."""
    scene = context.scene
    with plan.selection(scene):
        outcome = pipeline.run_bake(settings, None, callback, write_only=plan.write_only,
                                    record=plan.record(settings))
    live.adopt(scene, settings, outcome)
    plan.after(scene, settings, outcome)
    return outcome


def settings_from_scene(scene):
    """BakeSettings from the panel's settings (Scene.radiosity), defaults where absent."""
    s = getattr(scene, "radiosity", None)
    return s.bake_settings() if s is not None else BakeSettings()

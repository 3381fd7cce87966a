"""Bake what changed: bake a subset, keep the rest, remember what was baked how.

Subset (``radiosity.bake_subset``): the selected objects or a collection's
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
panel lists it; the subset bake's report (``report_path``) adds ``"baked"``
(object -> record) and ``"kept"`` (objects with an earlier record, not rebaked).
"""
from __future__ import annotations

import bpy

from ..bridge.outputs import light_name, write_light_only
from ..bridge.records import records
from . import live, pipeline, state
from .settings import BakeSettings

RECORD = "radiosity_bake"
SUBSETS = [("ALL", "All", "Bake every render-visible mesh"),
           ("SELECTED", "Selected", "Bake the selected objects; the others keep their bake"),
           ("COLLECTION", "Collection", "Bake the objects of one collection; the others keep their bake")]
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
            raise SubsetError("nothing selected: select the objects to bake (or bake All)")
        return names
    if subset == "COLLECTION":
        coll = bpy.data.collections.get(collection) if collection else None
        if coll is None:
            raise SubsetError(f"no collection {collection!r}" if collection else "choose a collection to bake")
        names = [o.name for o in coll.all_objects if scene.objects.get(o.name) is not None]
        if not names:
            raise SubsetError(f"collection {collection!r} holds no object of this scene")
        return names
    raise SubsetError(f"subset must be ALL, SELECTED or COLLECTION, got {subset!r}")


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


def bake_subset(context, settings, subset="ALL", collection="", others="REFLECT", output="FULL",
                callback=None):
    """Bake (blocking); pipeline.finish records the subset. Returns the pipeline's
    BakeOutcome, whose report gains "kept". Raises what run_bake raises, or SubsetError."""
    scene = context.scene
    names = subset_names(scene, subset, collection)
    if names is not None and settings.to_new_meshes:
        raise SubsetError("a subset bake writes onto the objects' own meshes: turn off 'to new meshes' "
                          "(baking to new meshes replaces the whole Radiosity Bake collection)")
    if others not in ("REFLECT", "SHADOW"):
        raise SubsetError(f"others must be REFLECT or SHADOW, got {others!r}")
    written_attrs = [settings.attribute]
    if output == "LIGHT" and not settings.to_new_meshes:
        written_attrs.append(light_name(settings.attribute))
    record = dict(subset=subset, collection=collection, others=others, output=output,
                  attributes=written_attrs)
    if names is None:
        outcome = pipeline.run_bake(settings, None, callback, record=record)
    elif others == "SHADOW":
        settings.receivers = "SELECTED"
        with _Selection(scene, context.view_layer, names):
            outcome = pipeline.run_bake(settings, None, callback, record=record)
    else:
        settings.receivers = "ALL"
        outcome = pipeline.run_bake(settings, None, callback, write_only=set(names), record=record)
    live.adopt(scene, settings, outcome)
    if output == "LIGHT" and not settings.to_new_meshes:
        write_light_only(scene, outcome.export, outcome.result, settings.attribute, settings.smooth)
    done = set(outcome.written)      # outcome.report["baked"]: pipeline.finish recorded them
    outcome.report["kept"] = sorted(n for n, _ in records(scene) if n not in done)
    return outcome


def settings_from_scene(scene):
    """BakeSettings from the panel's settings (Scene.radiosity), defaults where absent."""
    s = getattr(scene, "radiosity", None)
    return s.bake_settings() if s is not None else BakeSettings()


class RADIOSITY_OT_bake_subset(bpy.types.Operator):
    """Bake the selected objects or a collection with the panel's settings; the others light the scene and keep their bake"""
    bl_idname = "radiosity.bake_subset"
    bl_label = "Bake Subset"
    bl_options = {"REGISTER", "UNDO"}

    subset: bpy.props.EnumProperty(name="Subset", items=SUBSETS, default="SELECTED")
    collection: bpy.props.StringProperty(name="Collection", default="")
    others: bpy.props.EnumProperty(name="Others", items=OTHERS, default="REFLECT")
    output: bpy.props.EnumProperty(name="Output", default="FULL",
                                   items=[("FULL", "Full Result", "B / pi only"),
                                          ("LIGHT", "Also Light Only", "Also write H / pi as '<attribute> Light'")])
    report_path: bpy.props.StringProperty(name="Report", default="", subtype="FILE_PATH")

    @classmethod
    def poll(cls, context):
        return state.allow(cls, state.running_refusal(context.scene))

    def execute(self, context):
        settings = settings_from_scene(context.scene)
        printer = pipeline.ProgressPrinter(enabled=bpy.app.background)
        try:
            outcome = bake_subset(context, settings, self.subset, self.collection, self.others,
                                  self.output, lambda p: bool(printer(p)))
            if self.report_path:
                pipeline.write_report(bpy.path.abspath(self.report_path), outcome.report)
        except pipeline.BAKE_ERRORS as e:      # SubsetError is a ValueError: among them
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        for w in pipeline.collapse_warnings([w for w in outcome.warnings
                                             if "not in the baked subset" not in w and "not a receiver" not in w]):
            self.report({"WARNING"}, w)
        kept = outcome.report["kept"]
        self.report({"INFO"}, f"Radiosity: baked {', '.join(outcome.written)} ({settings.method}); "
                              f"kept {len(kept)} other(s)")
        return {"FINISHED"}


classes = (RADIOSITY_OT_bake_subset,)


# Blender's own helper: registers in order, unregisters in reverse.
register, unregister = bpy.utils.register_classes_factory(classes)

"""The add-on preferences the bake uses (Edit > Preferences > Add-ons > Interleaved
Radiosity; the class that draws them is ui/prefs.py): ray threads and the memory
budget. A leaf: the bake operators read them through `solve_resources()`.

Threads 0 (the default) follow Blender's render threads (``scene.render.threads``:
the number of CPUs when Threads Mode is Auto-Detect), as Cycles does.
"""
from __future__ import annotations

import bpy

from .settings import BakeSettings

# The top package (this file is <top>.operators.bake.preferences): the name Blender
# registers the add-on under, "interleaved_radiosity" or "bl_ext.<repo>.interleaved_radiosity"
ADDON = __package__.rsplit(".", 2)[0]
_DEFAULT = BakeSettings()


def preferences(context=None):
    """The AddonPreferences of this add-on, or None (not registered as an add-on,
    e.g. when a script calls register() itself)."""
    prefs = getattr(context or bpy.context, "preferences", None) or bpy.context.preferences
    addon = prefs.addons.get(ADDON)
    return getattr(addon, "preferences", None)


def solve_resources(context=None) -> dict:
    """{"threads": ..., "memory_budget_mb": ...} for BakeSettings, from the preferences."""
    context = context or bpy.context
    prefs = preferences(context)
    threads = int(getattr(prefs, "threads", 0) or 0)
    if threads <= 0:
        scene = getattr(context, "scene", None)
        threads = int(scene.render.threads) if scene is not None else _DEFAULT.threads
    budget = float(getattr(prefs, "memory_budget_mb", 0) or _DEFAULT.memory_budget_mb)
    return {"threads": max(1, threads), "memory_budget_mb": budget}

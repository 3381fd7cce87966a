"""The convergence plot as a Blender Image ("Radiosity Convergence"), one line per
bake of this session: true p-error when the run had a reference, else the
estimated error, against steps and against seconds.

Drawn with numpy (plot.py: Blender ships no matplotlib) straight into
Image.pixels (no temporary file), then packed so it is saved with the .blend.
"""
from __future__ import annotations

import bpy
import numpy as np

from ..bake import state
from . import plot

IMAGE_NAME = "Radiosity Convergence"
WIDTH, HEIGHT = 1000, 420


def _series(run):
    """(label suffix, steps, seconds, values) of the best error measure the run has."""
    for attr, what in (("perror", "p-error"), ("estimated", "estimated"), ("unshot", "unshot")):
        vals = getattr(run, attr)
        keep = [i for i, v in enumerate(vals) if v is not None]
        if len(keep) >= 1 and (attr == "unshot" or len(keep) >= 2):
            return (what, [run.steps[i] for i in keep], [run.seconds[i] for i in keep],
                    [max(vals[i], 1e-12) for i in keep])
    return ("empty", [], [], [])


def render_rgba(runs, width=WIDTH, height=HEIGHT):
    """(height, width, 4) uint8 of the plot, top row first: numpy alone (plot.py),
    so it works in a Blender without matplotlib."""
    series_steps, series_secs = [], []
    for k, run in enumerate(runs):
        what, steps, secs, vals = _series(run)
        if not vals:
            continue
        label = f"{k + 1}: {run.label} ({what})"
        series_steps.append((label, steps, vals, False))
        series_secs.append((label, secs, vals, False))
    panels = [{"xlabel": "steps (shots + gathers)", "ylabel": "mean |p| (area-weighted)",
               "series": series_steps},
              {"xlabel": "seconds since bake start", "series": series_secs}]
    return plot.plot_rgba(panels, "Radiosity convergence", width, height, empty_text="no bake yet")


def convergence_image(runs, name=IMAGE_NAME, width=WIDTH, height=HEIGHT):
    rgba = render_rgba(runs, width, height)
    h, w = rgba.shape[:2]
    img = bpy.data.images.get(name)
    if img is not None and tuple(img.size) != (w, h):
        bpy.data.images.remove(img)
        img = None
    if img is None:
        img = bpy.data.images.new(name, w, h, alpha=True)
    img.colorspace_settings.name = "sRGB"
    # Blender's rows start at the bottom
    img.pixels.foreach_set((rgba[::-1].astype(np.float32) / 255.0).reshape(-1))
    img.update()
    try:
        img.pack()          # keep it with the .blend; generated images are lost otherwise
    except RuntimeError:
        pass
    return img


def show_in_image_editor(context, img):
    screen = context.screen
    for area in (screen.areas if screen is not None else ()):
        if area.type == "IMAGE_EDITOR":
            area.spaces.active.image = img
            area.tag_redraw()
            return True
    return False


class RADIOSITY_OT_convergence(bpy.types.Operator):
    """Plot the convergence of this session's bakes into the image 'Radiosity Convergence'"""
    bl_idname = "radiosity.convergence"
    bl_label = "Convergence Plot"

    @classmethod
    def poll(cls, context):
        ses = state.SESSIONS.get(context.scene.name) if context.scene is not None else None
        return state.allow(cls, None if ses is not None and ses.runs else
                           "Bake first: the plot shows this session's bakes (opening a file forgets them)")

    def execute(self, context):
        img = convergence_image(state.SESSIONS[context.scene.name].runs)
        shown = show_in_image_editor(context, img)
        self.report({"INFO"}, f"Radiosity: image {img.name!r}"
                              + ("" if shown else " (open it in an Image Editor)"))
        return {"FINISHED"}


classes = (RADIOSITY_OT_convergence,)


# Blender's own helper: registers in order, unregisters in reverse.
register, unregister = bpy.utils.register_classes_factory(classes)

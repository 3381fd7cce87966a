"""The convergence plot as a Blender Image ("Radiosity Convergence"), one line per
bake of this session: true p-error when the run had a reference, else the
estimated error, against steps and against seconds.

Drawn with matplotlib's Agg canvas straight into Image.pixels (no temporary
file), then packed so it is saved with the .blend.
"""
from __future__ import annotations

import bpy
import numpy as np

from ..bake import state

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
    """(height, width, 4) uint8 of the plot, top row first."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width / 100, height / 100), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    drawn = False
    for k, run in enumerate(runs):
        what, steps, secs, vals = _series(run)
        if not vals:
            continue
        label = f"{k + 1}: {run.label} ({what})"
        for ax, x in ((axes[0], steps), (axes[1], secs)):
            ax.semilogy(x, vals, marker="." if len(x) < 3 else None, label=label)
        drawn = True
    for ax, lab in ((axes[0], "steps (shots + gathers)"), (axes[1], "seconds since bake start")):
        ax.set_xlabel(lab)
        ax.grid(True, which="both", alpha=0.3)
        if drawn:
            ax.legend(fontsize=7)
        else:
            ax.text(0.5, 0.5, "no bake yet", ha="center", va="center", transform=ax.transAxes)
    axes[0].set_ylabel("mean |p| (area-weighted)")
    fig.suptitle("Radiosity convergence")
    fig.tight_layout()
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba()).copy()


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
        return ses is not None and bool(ses.runs)

    def execute(self, context):
        img = convergence_image(state.SESSIONS[context.scene.name].runs)
        shown = show_in_image_editor(context, img)
        self.report({"INFO"}, f"Radiosity: image {img.name!r}"
                              + ("" if shown else " (open it in an Image Editor)"))
        return {"FINISHED"}


classes = (RADIOSITY_OT_convergence,)


# Blender's own helper: registers in order, unregisters in reverse.
register, unregister = bpy.utils.register_classes_factory(classes)

"""Settings and results stored on the scene: Scene.radiosity (bake settings and
view options) and Scene.radiosity_stats (the last or running bake's statistics).

Only settings and statistics live here; the solver's state stays in Python
(operators/bake/state.py).
"""
import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from ..operators.bake.properties import BAKE_KEYS, settings_of, with_bake_properties
from ..operators.bake.settings import BakeSettings

__all__ = ("BAKE_KEYS", "RadiositySettings", "RadiosityStats")


@with_bake_properties      # the bake settings: the same table as radiosity.bake's properties
class RadiositySettings(bpy.types.PropertyGroup):
    # --- error views (views.py)
    view_channel: EnumProperty(name="Channel", default="ALL",
                               items=[("ALL", "Combined", "The channel with the largest |p| per element"),
                                      ("R", "Red", ""), ("G", "Green", ""), ("B", "Blue", "")])
    view_scale: FloatProperty(name="Full Scale", default=0.1, min=1e-6, max=100.0, soft_max=1.0,
                              precision=4, description="|p| shown at full intensity (0.1 = 10%)")
    view_log: BoolProperty(name="Logarithmic", default=True,
                           description="Intensity by decades of |p| below full scale (3 decades)")

    def operator_kwargs(self):
        """radiosity.bake's keyword arguments (the view options are not bake settings)."""
        return {k: getattr(self, k) for k in BAKE_KEYS}

    def bake_settings(self, **override) -> BakeSettings:
        return settings_of(self, **override)


class RadiosityStats(bpy.types.PropertyGroup):
    """Statistics of the running or last bake (written by operators/live.py)."""
    elements: IntProperty(name="Elements")
    triangles: IntProperty(name="Triangles")
    steps: IntProperty(name="Steps")
    shots: IntProperty(name="Shots")
    gathers: IntProperty(name="Gathers")
    rays: FloatProperty(name="Rays")          # float: ray counts pass 2^31
    seconds: FloatProperty(name="Seconds")
    unshot: FloatProperty(name="Unshot", precision=6)
    estimated_error: FloatProperty(name="Estimated Error", precision=6)
    has_perror: BoolProperty(name="Has p-error")
    perror: FloatProperty(name="p-error", precision=6)
    stop_reason: StringProperty(name="Stop Reason")
    progress: FloatProperty(name="Progress", min=0.0, max=1.0, subtype="FACTOR")
    view: StringProperty(name="View", description="The view shown on the model ('' = the bake)")


classes = (RadiositySettings, RadiosityStats)


def register():
    for c in classes:
        bpy.utils.register_class(c)
    bpy.types.Scene.radiosity = bpy.props.PointerProperty(type=RadiositySettings)
    bpy.types.Scene.radiosity_stats = bpy.props.PointerProperty(type=RadiosityStats)


def unregister():
    del bpy.types.Scene.radiosity_stats
    del bpy.types.Scene.radiosity
    for c in reversed(classes):
        bpy.utils.unregister_class(c)

"""Settings and results stored on the scene: Scene.radiosity (bake settings and
view options) and Scene.radiosity_stats (the last or running bake's statistics).

Only settings and statistics live here; the solver's state stays in Python
(operators/bake/state.py).
"""
import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty, StringProperty

from ..operators.bake.preferences import solve_resources
from ..operators.bake.properties import BAKE_KEYS, settings_of, with_bake_properties
from ..operators.bake.settings import BakeSettings
from ..operators.bake.subset import OTHERS, SUBSETS

__all__ = ("BAKE_KEYS", "RadiositySettings", "RadiosityStats")


@with_bake_properties      # the bake settings: the same table as radiosity.bake's properties
class RadiositySettings(bpy.types.PropertyGroup):
    # --- which objects the bake writes (bake/subset.py; radiosity.bake honours them)
    subset: EnumProperty(name="Objects", items=SUBSETS, default="ALL",
                         description="Bake every object, or only some while the others keep their bake")
    collection: PointerProperty(name="Collection", type=bpy.types.Collection,
                                description="The collection baked when Objects is Collection (nested ones too)")
    others: EnumProperty(name="Others", items=OTHERS, default="REFLECT",
                         description="How the objects outside the subset take part in the light transport")
    # --- error views (views.py)
    view_channel: EnumProperty(name="Channel", default="ALL", description="The color channel the error views show",
                               items=[("ALL", "Combined", "The channel with the largest |p| per element"),
                                      ("R", "Red", "The red channel's error"),
                                      ("G", "Green", "The green channel's error"),
                                      ("B", "Blue", "The blue channel's error")])
    view_scale: FloatProperty(name="Full Scale", default=0.1, min=1e-6, max=100.0, soft_max=1.0,
                              precision=4, description="|p| shown at full intensity (0.1 = 10%)")
    view_log: BoolProperty(name="Logarithmic", default=True,
                           description="Intensity by decades of |p| below full scale (3 decades)")

    def operator_kwargs(self):
        """radiosity.bake's keyword arguments (the view options are not bake settings)."""
        return {k: getattr(self, k) for k in BAKE_KEYS}

    def bake_settings(self, **override) -> BakeSettings:
        """The bake settings, with threads and memory budget from the add-on preferences."""
        return settings_of(self, **{**solve_resources(), **override})


class RadiosityStats(bpy.types.PropertyGroup):
    """Statistics of the running or last bake (written by operators/live.py)."""
    elements: IntProperty(name="Elements", description="Elements (pieces of faces) the bake solved for")
    triangles: IntProperty(name="Triangles", description="Input triangles of the receiving faces")
    steps: IntProperty(name="Steps", description="Shots + gathers so far")
    shots: IntProperty(name="Shots", description="Elements that shot their unshot energy")
    gathers: IntProperty(name="Gathers", description="Elements that gathered from all others")
    rays: FloatProperty(name="Rays", description="Visibility rays traced")          # float: ray counts pass 2^31
    seconds: FloatProperty(name="Seconds", subtype="TIME_ABSOLUTE", unit="TIME_ABSOLUTE",
                           description="Wall time of the bake, export included")
    unshot: FloatProperty(name="Unshot", precision=6, description="Unshot energy / emitted energy")
    estimated_error: FloatProperty(name="Estimated Error", precision=6,
                                   description="Area-weighted mean of the estimated relative error")
    has_perror: BoolProperty(name="Has p-error", description="A reference exists, so the true error is known")
    perror: FloatProperty(name="p-error", precision=6,
                          description="Area-weighted mean relative error against the reference")
    stop_reason: StringProperty(name="Stop Reason", description="Why the bake stopped "
                                "(converged, max_steps, time_limit, cancelled)")
    progress: FloatProperty(name="Progress", min=0.0, max=1.0, subtype="FACTOR",
                            description="Progress of the running bake or reference")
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

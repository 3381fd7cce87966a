"""Settings and results stored on the scene: Scene.radiosity (bake settings and
view options) and Scene.radiosity_stats (the last or running bake's statistics).

Only settings and statistics live here; the solver's state stays in Python
(operators/live.py), as DESIGN.md section 6 asks.
"""
import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from ..operators.pipeline import BakeSettings
from ..solver.options import METHODS

_D = BakeSettings()

RECEIVERS = [("ALL", "All", "Every render-visible mesh receives light"),
             ("SELECTED", "Selected", "Only selected objects receive light; the rest still cast shadows")]

# Keys passed on to radiosity.bake (the view options below are not bake settings).
BAKE_KEYS = ("method", "shots_per_session", "gathers_per_session", "max_steps", "tolerance",
             "time_limit", "max_element_size", "attribute", "smooth", "to_new_meshes",
             "reference", "receivers", "two_sided", "single_user")


class RadiositySettings(bpy.types.PropertyGroup):
    method: EnumProperty(name="Method", default=_D.method,
                         items=[(m, m.capitalize(), "") for m in METHODS])
    shots_per_session: IntProperty(name="Shots per Session", default=_D.shots_per_session, min=1,
                                   soft_max=10000, description="S: shots before each round of gathers")
    gathers_per_session: IntProperty(name="Gathers per Session", default=_D.gathers_per_session,
                                     min=0, soft_max=10000,
                                     description="G: least-covered elements that gather per session")
    max_steps: IntProperty(name="Max Steps", default=_D.max_steps, min=0,
                           description="Stop after this many shots + gathers")
    tolerance: FloatProperty(name="Tolerance", default=_D.tolerance, min=0.0, max=1.0, precision=6,
                             description="Stop when unshot energy / emitted energy is below this")
    time_limit: FloatProperty(name="Time Limit", default=_D.time_limit, min=0.0, unit="TIME_ABSOLUTE",
                              description="Seconds of iteration, 0 = no limit")
    max_element_size: FloatProperty(name="Max Element Size", default=_D.max_element_size, min=0.0,
                                    unit="LENGTH", description="Longest element edge, 0 = faces as they are")
    attribute: StringProperty(name="Attribute", default=_D.attribute,
                              description="Colour attribute (corner, float) the bake writes")
    smooth: BoolProperty(name="Smooth", default=_D.smooth,
                         description="Area-weighted average at vertices (off: flat per element)")
    to_new_meshes: BoolProperty(name="Bake to New Meshes", default=_D.to_new_meshes,
                                description="Write element-level copies into the 'Radiosity Bake' collection")
    reference: BoolProperty(name="Reference", default=_D.reference,
                            description="Also compute the exact solution: true p-error while baking")
    receivers: EnumProperty(name="Receivers", default="ALL", items=RECEIVERS)
    two_sided: EnumProperty(
        name="Two-Sided", default="AUTO",
        items=[("AUTO", "Auto", "Open surfaces (with boundary edges) two-sided, closed meshes one-sided"),
               ("ALWAYS", "Always", "Every face receives on both sides"),
               ("NEVER", "Never", "Only the front side (emitters are always two-sided)")])
    single_user: BoolProperty(name="Single User", default=False,
                              description="Linked duplicates: give each written object its own mesh")

    # --- error views (views.py)
    view_channel: EnumProperty(name="Channel", default="ALL",
                               items=[("ALL", "Combined", "The channel with the largest |p| per element"),
                                      ("R", "Red", ""), ("G", "Green", ""), ("B", "Blue", "")])
    view_scale: FloatProperty(name="Full Scale", default=0.1, min=1e-6, max=100.0, soft_max=1.0,
                              precision=4, description="|p| shown at full intensity (0.1 = 10%)")
    view_log: BoolProperty(name="Logarithmic", default=True,
                           description="Intensity by decades of |p| below full scale (3 decades)")

    def operator_kwargs(self):
        return {k: getattr(self, k) for k in BAKE_KEYS}

    def bake_settings(self, **override) -> BakeSettings:
        """The pipeline's settings (fields it does not know yet, e.g. receivers, left out)."""
        kw = {**self.operator_kwargs(), **override}
        return BakeSettings(**{k: v for k, v in kw.items() if k in BakeSettings.__dataclass_fields__})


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

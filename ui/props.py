"""Bake settings stored on the scene (Scene.radiosity), shown by the panel."""
import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from ..operators.pipeline import BakeSettings
from ..solver.options import METHODS

_D = BakeSettings()


class RadiositySettings(bpy.types.PropertyGroup):
    method: EnumProperty(name="Method", default=_D.method,
                         items=[(m, m.capitalize(), "") for m in METHODS])
    shots_per_session: IntProperty(name="Shots per Session", default=_D.shots_per_session, min=1)
    gathers_per_session: IntProperty(name="Gathers per Session", default=_D.gathers_per_session, min=0)
    max_steps: IntProperty(name="Max Steps", default=_D.max_steps, min=0)
    tolerance: FloatProperty(name="Tolerance", default=_D.tolerance, min=0.0, precision=6)
    time_limit: FloatProperty(name="Time Limit", default=_D.time_limit, min=0.0)
    max_element_size: FloatProperty(name="Max Element Size", default=_D.max_element_size, min=0.0,
                                    unit="LENGTH")
    attribute: StringProperty(name="Attribute", default=_D.attribute)
    smooth: BoolProperty(name="Smooth", default=_D.smooth)
    to_new_meshes: BoolProperty(name="Bake to New Meshes", default=_D.to_new_meshes)
    reference: BoolProperty(name="Reference", default=_D.reference)

    def operator_kwargs(self):
        return {k: getattr(self, k) for k in self.__annotations__}


def register():
    bpy.utils.register_class(RadiositySettings)
    bpy.types.Scene.radiosity = bpy.props.PointerProperty(type=RadiositySettings)


def unregister():
    del bpy.types.Scene.radiosity
    bpy.utils.unregister_class(RadiositySettings)

"""Scene.radiosity_output: how the bake is shown and shipped
(operators/show/display.py, show/shipping.py). Display settings never change
the stored (linear) bake. Which objects a bake writes is a bake setting
(Scene.radiosity.subset, ui/props.py)."""
import bpy
from bpy.props import EnumProperty, FloatProperty, PointerProperty, StringProperty

from ..operators.show.display import GROUP, set_view, view_transforms
from ..operators.show.shipping import FORMATS, OUTPUTS, TONES


def _display_exposure(self, context):
    # live: dragging the slider re-exposes the hooked-up display at once
    set_view(context.scene, stops=self.display_exposure)


def _view_transform(self, context):
    if any(ng.name.startswith(GROUP + " (") for ng in bpy.data.node_groups):
        set_view(context.scene, view_transform=self.view_transform)


def _search_view_transforms(self, context, edit_text):
    """The view transforms of Blender's color configuration (display.view_transforms)."""
    text = edit_text.lower()
    return [v for v in view_transforms(context.scene) if text in v.lower()] or view_transforms(context.scene)


class RadiosityOutput(bpy.types.PropertyGroup):
    output: EnumProperty(name="Output", items=OUTPUTS, default="FULL",
                         description="Which result the display and the export-ready attribute use")
    display_exposure: FloatProperty(name="Display Exposure", default=0.0, soft_min=-10.0, soft_max=10.0,
                                    description="Stops (x 2^stops) for the render display only",
                                    update=_display_exposure)
    # a name, not an enum: the list is Blender's color configuration's (search lists it)
    view_transform: StringProperty(name="View Transform", default="Standard", update=_view_transform,
                                   search=_search_view_transforms,
                                   description="Set on the scene while the display is shown (restored by Clear "
                                               "Display); Standard: pixel = stored radiance")
    export_format: EnumProperty(name="Format", items=FORMATS, default="BYTE",
                                description="How the export-ready attribute stores its colors")
    export_exposure: FloatProperty(name="Exposure", default=0.0, soft_min=-10.0, soft_max=10.0,
                                   description="Stops applied before the tone curve")
    tone: EnumProperty(name="Tone Curve", items=TONES, default="NONE",
                       description="How values above 1 are brought into [0, 1] for export")


classes = (RadiosityOutput,)


def register():
    for c in classes:
        bpy.utils.register_class(c)
    bpy.types.Scene.radiosity_output = PointerProperty(type=RadiosityOutput)


def unregister():
    del bpy.types.Scene.radiosity_output
    for c in reversed(classes):
        bpy.utils.unregister_class(c)

"""Scene.radiosity_output: how the bake is shown, shipped and re-baked in parts
(operators/show/display.py, show/shipping.py, bake/subset.py). Display settings never
change the stored (linear) bake."""
import bpy
from bpy.props import EnumProperty, FloatProperty, PointerProperty

from ..operators.bake.subset import OTHERS, SUBSETS
from ..operators.show.display import GROUP, VIEW_TRANSFORMS, set_view
from ..operators.show.shipping import FORMATS, OUTPUTS, TONES


def _display_exposure(self, context):
    # live: dragging the slider re-exposes the hooked-up display at once
    set_view(context.scene, stops=self.display_exposure)


def _view_transform(self, context):
    if any(ng.name.startswith(GROUP + " (") for ng in bpy.data.node_groups):
        set_view(context.scene, view_transform=self.view_transform)


class RadiosityOutput(bpy.types.PropertyGroup):
    output: EnumProperty(name="Output", items=OUTPUTS, default="FULL",
                         description="Which result the display and the export-ready attribute use")
    display_exposure: FloatProperty(name="Display Exposure", default=0.0, soft_min=-10.0, soft_max=10.0,
                                    description="Stops (x 2^stops) for the render display only",
                                    update=_display_exposure)
    view_transform: EnumProperty(name="View Transform", default="Standard",
                                 items=[(v, v, "") for v in VIEW_TRANSFORMS], update=_view_transform,
                                 description="Set on the scene while the display is shown (restored by Clear "
                                             "Display); Standard: pixel = stored radiance")
    export_format: EnumProperty(name="Format", items=FORMATS, default="BYTE")
    export_exposure: FloatProperty(name="Exposure", default=0.0, soft_min=-10.0, soft_max=10.0,
                                   description="Stops applied before the tone curve")
    tone: EnumProperty(name="Tone Curve", items=TONES, default="NONE")
    subset: EnumProperty(name="Bake", items=SUBSETS, default="SELECTED")
    collection: PointerProperty(name="Collection", type=bpy.types.Collection)
    others: EnumProperty(name="Others", items=OTHERS, default="REFLECT")


classes = (RadiosityOutput,)


def register():
    for c in classes:
        bpy.utils.register_class(c)
    bpy.types.Scene.radiosity_output = PointerProperty(type=RadiosityOutput)


def unregister():
    del bpy.types.Scene.radiosity_output
    for c in reversed(classes):
        bpy.utils.unregister_class(c)

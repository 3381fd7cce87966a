"""Edit > Preferences > Add-ons > Interleaved Radiosity: ray threads and the memory
budget (read by the bake through operators/bake/preferences.py)."""
import bpy
from bpy.props import FloatProperty, IntProperty

from ..operators.bake.preferences import ADDON
from ..operators.bake.settings import BakeSettings

_D = BakeSettings()


class RadiosityPreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON

    threads: IntProperty(name="Ray Threads", default=0, min=0, soft_max=64,
                         description="Threads that trace visibility rays; 0 = Blender's render threads "
                                     "(Render Properties > Performance > Threads)")
    memory_budget_mb: FloatProperty(name="Memory Budget", default=_D.memory_budget_mb, min=64.0,
                                    soft_min=256.0, soft_max=65536.0, precision=0,
                                    description="Megabytes an exact solve or a reference may use; a bake that "
                                                "needs more is refused with what to change")

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        col = layout.column()
        row = col.row()
        row.prop(self, "threads")
        scene = getattr(context, "scene", None)
        if self.threads == 0 and scene is not None:
            col.label(text=f"Following the render threads: {scene.render.threads}", icon="INFO")
        col.prop(self, "memory_budget_mb", text="Memory Budget (MB)")


classes = (RadiosityPreferences,)


# Blender's own helper: registers in order, unregisters in reverse.
register, unregister = bpy.utils.register_classes_factory(classes)

"""Sidebar panel (3D View > Sidebar > Radiosity): settings and the Bake button."""
import bpy


class RADIOSITY_PT_bake(bpy.types.Panel):
    bl_label = "Radiosity"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Radiosity"

    def draw(self, context):
        s = context.scene.radiosity
        col = self.layout.column()
        col.prop(s, "method")
        if s.method == "interleaved":
            col.prop(s, "shots_per_session")
            col.prop(s, "gathers_per_session")
        col.prop(s, "max_element_size")
        col.prop(s, "tolerance")
        col.prop(s, "max_steps")
        col.prop(s, "time_limit")
        col.prop(s, "attribute")
        col.prop(s, "smooth")
        col.prop(s, "to_new_meshes")
        col.prop(s, "reference")
        op = col.operator("radiosity.bake", icon="LIGHT_SUN")
        for k, v in s.operator_kwargs().items():
            setattr(op, k, v)


def register():
    bpy.utils.register_class(RADIOSITY_PT_bake)


def unregister():
    bpy.utils.unregister_class(RADIOSITY_PT_bake)

"""Sidebar > Radiosity > See and Ship: show the bake (viewport, renders),
bake a subset, make it export-ready, and the per-object bake records."""
import bpy

from ..operators.bridge import records


class RADIOSITY_PT_output(bpy.types.Panel):
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Radiosity"
    bl_label = "See and Ship"
    bl_parent_id = "RADIOSITY_PT_bake"

    @classmethod
    def poll(cls, context):
        return getattr(context.scene, "radiosity_output", None) is not None

    def draw(self, context):
        o = context.scene.radiosity_output
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        layout.prop(o, "output")

        box = layout.box().column()
        box.label(text="See", icon="HIDE_OFF")
        box.prop(o, "display_exposure")
        box.prop(o, "view_transform")
        row = box.row(align=True)
        row.operator("radiosity.show_viewport", text="Viewport", icon="SHADING_SOLID")
        row.operator("radiosity.show_render", text="Renders", icon="SHADING_RENDERED")
        row.operator("radiosity.clear_display", text="", icon="X")

        box = layout.box().column()
        box.label(text="Bake What Changed", icon="RESTRICT_SELECT_OFF")
        box.prop(o, "subset")
        if o.subset == "COLLECTION":
            box.prop(o, "collection")
        if o.subset != "ALL":
            box.prop(o, "others")
        op = box.operator("radiosity.bake_subset", icon="LIGHT_SUN")
        op.subset, op.others = o.subset, o.others
        op.collection = o.collection.name if o.collection is not None else ""
        op.output = "LIGHT" if o.output == "LIGHT" else "FULL"

        box = layout.box().column()
        box.label(text="Ship", icon="EXPORT")
        box.prop(o, "export_format")
        box.prop(o, "export_exposure")
        box.prop(o, "tone")
        box.operator("radiosity.write_light", icon="LIGHT")
        op = box.operator("radiosity.export_ready", icon="EXPORT")
        op.output, op.format, op.exposure, op.tone = o.output, o.export_format, o.export_exposure, o.tone

        recs = records.records(context.scene)
        col = layout.box().column(align=True)
        col.label(text=f"Baked objects: {len(recs)}", icon="INFO")
        for name, rec in recs[:16]:
            col.label(text=f"{name}: {records.describe(rec)}")
        if len(recs) > 16:
            col.label(text=f"... and {len(recs) - 16} more")


classes = (RADIOSITY_PT_output,)


# Blender's own helper: registers in order, unregisters in reverse.
register, unregister = bpy.utils.register_classes_factory(classes)

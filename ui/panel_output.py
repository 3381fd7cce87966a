"""Radiosity > See and Ship (closed by default, in the Sidebar and in Properties >
Render): show the bake (viewport, renders), make it export-ready, and how many
objects carry a bake record. Which objects a bake writes is in the main panel
(Objects)."""
import bpy

from ..operators.bridge import records
from .panel import sub_panels

RECORDS_SHOWN = 3


def poll_output(context):
    return getattr(context.scene, "radiosity_output", None) is not None


def draw_output(layout, context):
    o = context.scene.radiosity_output
    layout.use_property_split = True
    layout.use_property_decorate = False
    layout.prop(o, "output")

    col = layout.column(heading="See")
    col.prop(o, "display_exposure")
    col.prop(o, "view_transform")
    row = layout.row(align=True)
    row.operator("radiosity.show_viewport", text="Viewport", icon="SHADING_SOLID")
    row.operator("radiosity.show_render", text="Renders", icon="SHADING_RENDERED")
    row.operator("radiosity.clear_display", text="", icon="X")

    layout.separator()
    col = layout.column(heading="Ship")
    col.prop(o, "export_format")
    col.prop(o, "export_exposure")
    col.prop(o, "tone")
    row = layout.row(align=True)
    row.operator("radiosity.write_light", text="Light Only", icon="LIGHT")
    op = row.operator("radiosity.export_ready", text="Export-Ready", icon="EXPORT")
    op.output, op.format, op.exposure, op.tone = o.output, o.export_format, o.export_exposure, o.tone

    recs = records.records(context.scene)
    col = layout.column(align=True)
    col.label(text=f"Baked objects: {len(recs)}", icon="INFO")
    for name, rec in recs[:RECORDS_SHOWN]:
        col.label(text=f"{name}: {records.describe(rec)}")
    if len(recs) > RECORDS_SHOWN:
        col.label(text=f"... and {len(recs) - RECORDS_SHOWN} more")


classes = tuple(sub_panels("output", "See and Ship", draw_output, poll=poll_output))
RADIOSITY_PT_output = classes[0]       # the Sidebar's


# Blender's own helper: registers in order, unregisters in reverse.
register, unregister = bpy.utils.register_classes_factory(classes)

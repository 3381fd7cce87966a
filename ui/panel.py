"""Sidebar panel (3D View > Sidebar > Radiosity): settings, Bake / Stop / Clear,
Compute Reference, live statistics, error views with their legend. Subset bakes,
shipping and the bake records are in the See and Ship sub-panel (panel_output.py)."""
import bpy

from ..operators.bake import state
from ..solver.transport import kernels
from ..operators.show.views import legend


class _Base:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Radiosity"


class RADIOSITY_PT_bake(_Base, bpy.types.Panel):
    bl_label = "Radiosity"

    def draw(self, context):
        s = context.scene.radiosity
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        running = context.scene.name in state.ACTIVE
        col = layout.column()
        col.enabled = not running
        col.prop(s, "method")
        if s.method in ("interleaved", "auto"):       # auto interleaves when the matrix does not fit
            col.prop(s, "shots_per_session", text="Shots / Session")
            col.prop(s, "gathers_per_session", text="Gathers / Session")
        col.prop(s, "max_element_size")
        col.prop(s, "adaptive_levels")
        sub = col.column()
        sub.enabled = s.adaptive_levels > 0     # shown greyed: the limits are there to find
        for k in ("adaptive_threshold", "min_element_size", "max_elements"):
            sub.prop(s, k)
        col.separator()
        col.prop(s, "tolerance")
        col.prop(s, "max_steps")
        col.prop(s, "time_limit")
        col.separator()
        col.prop(s, "attribute")
        col.prop(s, "smooth")
        col.prop(s, "to_new_meshes")
        col.prop(s, "receivers", expand=True)
        col.prop(s, "two_sided")
        col.prop(s, "single_user")
        col.prop(s, "reference")

        row = layout.row(align=True)
        row.scale_y = 1.4
        if running:
            row.operator("radiosity.stop", icon="CANCEL")
        else:
            op = row.operator("radiosity.bake", text="Bake", icon="LIGHT_SUN")
            for k, v in s.operator_kwargs().items():
                setattr(op, k, v)
        if not kernels.AVAILABLE:      # the bake still runs, on numpy: say so and why
            box = layout.box()
            box.label(text="Compiled kernels off: form factors about 2x slower", icon="ERROR")
            box.label(text=kernels.REASON[:80])
        row = layout.row(align=True)
        row.operator("radiosity.clear", icon="TRASH")
        row.operator("radiosity.reference", icon="CHECKMARK")


class RADIOSITY_PT_stats(_Base, bpy.types.Panel):
    bl_label = "Statistics"
    bl_parent_id = "RADIOSITY_PT_bake"

    @classmethod
    def poll(cls, context):
        return bool(context.scene.radiosity_stats.stop_reason) or context.scene.name in state.ACTIVE

    def draw(self, context):
        st = context.scene.radiosity_stats
        col = self.layout.column(align=True)
        if context.scene.name in state.ACTIVE:
            col.progress(factor=st.progress, text=f"Baking {100 * st.progress:.0f}%")   # Blender 4.0+
        else:
            col.label(text=f"Stopped: {st.stop_reason}")
        for text in (f"Elements {st.elements:,}   Triangles {st.triangles:,}",
                     f"Steps {st.steps:,}  ({st.shots:,} shots, {st.gathers:,} gathers)",
                     f"Rays {st.rays:,.0f}",
                     f"Seconds {st.seconds:.2f}",
                     f"Unshot {st.unshot:.3e}",
                     f"Estimated error {st.estimated_error:.3e}",
                     f"p-error (mean |p|) {st.perror:.3e}" if st.has_perror else "p-error: no reference"):
            col.label(text=text)


class RADIOSITY_PT_views(_Base, bpy.types.Panel):
    bl_label = "Error Views"
    bl_parent_id = "RADIOSITY_PT_bake"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        s = context.scene.radiosity
        st = context.scene.radiosity_stats
        layout = self.layout
        why = state.session_refusal(context.scene, "the views show the last bake of this session")
        if why:         # the buttons below are greyed out: say why here too
            layout.label(text=why, icon="INFO")
        col = layout.column(align=True)
        for view, text, icon in (("BAKE", "Bake", "SHADING_RENDERED"),
                                 ("PERROR", "p-error", "ERROR"),
                                 ("ESTIMATED", "Estimated Error", "QUESTION"),
                                 ("FFA", "Covered Form Factor", "LIGHT_AREA")):
            shown = st.view == ("" if view == "BAKE" else view)
            col.operator("radiosity.view", text=text, icon=icon, depress=shown).view = view
        col = layout.column()
        col.prop(s, "view_channel")
        col.prop(s, "view_scale")
        col.prop(s, "view_log")
        box = layout.box().column(align=True)
        for line in legend(s):
            box.label(text=line)
        layout.operator("radiosity.convergence", icon="GRAPH")


classes = (RADIOSITY_PT_bake, RADIOSITY_PT_stats, RADIOSITY_PT_views)


# Blender's own helper: registers in order, unregisters in reverse.
register, unregister = bpy.utils.register_classes_factory(classes)

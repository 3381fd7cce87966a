"""The Radiosity panels, laid out after Cycles' Bake panel, in two places:
3D View > Sidebar > Radiosity and Properties > Render > Radiosity Bake.

Both draw the same functions (each `draw_*` below takes a layout and the
context): Bake (Stop while it runs) and Clear on top, then the settings an
artist changes most (method, element size, attribute, which objects,
receivers); stopping, adaptive meshing and advanced settings in sub-panels
closed by default; then the statistics, the error views and See and Ship
(panel_output.py). `sub_panels()` makes a sub-panel for each place.
"""
import bpy

from ..operators.bake import state
from ..operators.show.views import legend
from ..solver.transport import kernels

BAKE_ICON = "RENDER_STILL"        # Cycles' Bake button


class _Sidebar:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Radiosity"


class _Render:
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "render"


def _split(layout):
    layout.use_property_split = True
    layout.use_property_decorate = False
    return layout


def _running(context):
    return context.scene.name in state.ACTIVE


# --------------------------------------------------------------------------- drawing

def draw_bake(layout, context):
    """Bake / Stop and Clear, then the main settings."""
    s = context.scene.radiosity
    _split(layout)
    row = layout.row(align=True)
    row.scale_y = 1.4
    if _running(context):
        row.operator("radiosity.stop", icon="CANCEL")
    else:
        row.operator("radiosity.bake", text="Bake", icon=BAKE_ICON)    # reads the scene's settings
    row.operator("radiosity.clear", text="", icon="TRASH")
    if not kernels.AVAILABLE:      # the bake still runs, on numpy: say so and why
        box = layout.box()
        box.label(text="Compiled kernels off: form factors about 2x slower", icon="ERROR")
        box.label(text=kernels.REASON[:80])
    col = layout.column()
    col.enabled = not _running(context)
    col.prop(s, "quality", expand=True)
    col.prop(s, "method")
    if s.method in ("interleaved", "auto"):       # auto interleaves when the matrix does not fit
        sub = col.column(align=True)
        sub.prop(s, "shots_per_session", text="Shots / Session")
        sub.prop(s, "gathers_per_session", text="Gathers / Session")
    col.prop(s, "max_element_size")
    col.prop(s, "coarse_divisions")
    col.prop(s, "attribute")
    col.separator()
    col.prop(s, "subset")
    if s.subset == "COLLECTION":
        col.prop(s, "collection")
    if s.subset != "ALL":
        col.prop(s, "others")
    col.prop(s, "receivers", expand=True)


def draw_stopping(layout, context):
    s = context.scene.radiosity
    col = _split(layout).column()
    col.enabled = not _running(context)
    col.prop(s, "tolerance")
    col.prop(s, "max_steps")
    col.prop(s, "time_limit")


def draw_adaptive(layout, context):
    s = context.scene.radiosity
    col = _split(layout).column()
    col.enabled = not _running(context)
    col.prop(s, "adaptive_levels", text="Levels")
    sub = col.column()
    sub.enabled = s.adaptive_levels > 0     # shown greyed: the limits are there to find
    sub.prop(s, "adaptive_threshold", text="Threshold")
    sub.prop(s, "min_element_size")
    sub.prop(s, "max_elements")


def draw_advanced(layout, context):
    s = context.scene.radiosity
    col = _split(layout).column()
    col.enabled = not _running(context)
    col.prop(s, "storage")
    col.prop(s, "two_sided")
    col.prop(s, "smooth")
    col.prop(s, "to_new_meshes")
    col.prop(s, "single_user")
    col.prop(s, "reference")


def poll_stats(context):
    return bool(context.scene.radiosity_stats.stop_reason) or _running(context)


def draw_stats(layout, context):
    st = context.scene.radiosity_stats
    col = layout.column(align=True)
    active = state.ACTIVE.get(context.scene.name)
    if active is not None:
        # a bake keeps st.progress current; the reference (reference.py) has its own
        factor = active.progress() if callable(getattr(active, "progress", None)) else st.progress
        label = getattr(active, "label", "Baking")
        col.progress(factor=factor, text=f"{label} {100 * factor:.0f}%")   # Blender 4.0+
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


def draw_views(layout, context):
    s = context.scene.radiosity
    st = context.scene.radiosity_stats
    _split(layout)
    why = state.session_refusal(context.scene, "the views show the last bake of this session")
    if why:         # the buttons below are greyed out: say why here too
        layout.label(text=why, icon="INFO")
    layout.operator("radiosity.reference", icon="CHECKMARK")
    col = layout.column(align=True)
    for view, text, icon in VIEWS:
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


VIEWS = (("BAKE", "Bake", "SHADING_RENDERED"),
         ("PERROR", "p-error", "ERROR"),
         ("ESTIMATED", "Estimated Error", "QUESTION"),
         ("FFA", "Covered Form Factor", "LIGHT_AREA"))


# --------------------------------------------------------------------------- the panels

class RADIOSITY_PT_bake(_Sidebar, bpy.types.Panel):
    bl_label = "Radiosity"

    def draw(self, context):
        draw_bake(self.layout, context)


class RADIOSITY_PT_render_bake(_Render, bpy.types.Panel):
    bl_label = "Radiosity Bake"
    bl_options = {"DEFAULT_CLOSED"}       # as Cycles' Bake panel

    def draw(self, context):
        draw_bake(self.layout, context)


PARENTS = {RADIOSITY_PT_bake: _Sidebar, RADIOSITY_PT_render_bake: _Render}


def sub_panels(name, label, draw, poll=None, closed=True):
    """One sub-panel per place (the Sidebar's RADIOSITY_PT_<name>, Properties'
    RADIOSITY_PT_render_<name>), each drawing `draw(layout, context)`."""
    out = []
    for parent, host in PARENTS.items():
        idname = parent.__name__.replace("bake", name)
        attrs = {"bl_idname": idname, "bl_label": label, "bl_parent_id": parent.__name__,
                 "bl_options": {"DEFAULT_CLOSED"} if closed else set(),
                 "draw": lambda self, context: draw(self.layout, context), "__doc__": f"Radiosity: {label}"}
        if poll is not None:
            attrs["poll"] = classmethod(lambda cls, context: poll(context))
        out.append(type(idname, (host, bpy.types.Panel), attrs))
    return out


classes = (RADIOSITY_PT_bake, RADIOSITY_PT_render_bake,
           *sub_panels("stopping", "Stopping", draw_stopping),
           *sub_panels("adaptive", "Adaptive Meshing", draw_adaptive),
           *sub_panels("advanced", "Advanced", draw_advanced),
           *sub_panels("stats", "Statistics", draw_stats, poll=poll_stats, closed=False),
           *sub_panels("views", "Error Views", draw_views))


# Blender's own helper: registers in order, unregisters in reverse.
register, unregister = bpy.utils.register_classes_factory(classes)

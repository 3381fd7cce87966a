"""Menu entries, so the bake and the views are found where artists look and by
F3 search (which lists operators that are in a menu): Object > Radiosity in the
3D View and Render > Radiosity in the top bar, the same submenu."""
import bpy

from .panel import BAKE_ICON, VIEWS


class RADIOSITY_MT_menu(bpy.types.Menu):
    """Bake radiosity, stop it, clear it, and show its views"""
    bl_idname = "RADIOSITY_MT_menu"
    bl_label = "Radiosity"

    def draw(self, context):
        layout = self.layout
        layout.operator_context = "INVOKE_DEFAULT"      # as the panel's buttons: the live bake
        layout.operator("radiosity.bake", text="Bake Radiosity", icon=BAKE_ICON)
        layout.operator("radiosity.stop", icon="CANCEL")
        layout.operator("radiosity.clear", icon="TRASH")
        layout.separator()
        layout.operator("radiosity.reference", icon="CHECKMARK")
        for view, text, icon in VIEWS:
            layout.operator("radiosity.view", text=f"View: {text}", icon=icon).view = view
        layout.operator("radiosity.convergence", icon="GRAPH")
        layout.separator()
        layout.operator("radiosity.show_viewport", icon="SHADING_SOLID")
        layout.operator("radiosity.show_render", icon="SHADING_RENDERED")
        layout.operator("radiosity.clear_display", icon="X")
        layout.operator("radiosity.write_light", icon="LIGHT")
        layout.operator("radiosity.export_ready", icon="EXPORT")


def draw_entry(self, context):
    self.layout.separator()
    self.layout.menu(RADIOSITY_MT_menu.bl_idname, icon=BAKE_ICON)


HOSTS = ("VIEW3D_MT_object", "TOPBAR_MT_render")
classes = (RADIOSITY_MT_menu,)


def register():
    for c in classes:
        bpy.utils.register_class(c)
    for host in HOSTS:
        menu = getattr(bpy.types, host, None)
        if menu is not None:
            menu.append(draw_entry)


def unregister():
    for host in HOSTS:
        menu = getattr(bpy.types, host, None)
        if menu is not None:
            menu.remove(draw_entry)
    for c in reversed(classes):
        bpy.utils.unregister_class(c)

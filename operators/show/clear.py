"""Clear: remove only what the add-on wrote.

Every attribute the add-on writes is listed on its mesh, and objects it made
are tagged (bridge/records.py), so a user's own colour attributes, even one
named like ours, that we never touched survive.
"""
from __future__ import annotations

import bpy

from ..bake import state
from ..bridge.export import BAKE_OUTPUT_COLLECTION
from ..bridge.records import GENERATED, WRITTEN, forget, written_names
from . import display


def clear_scene(scene):
    """Remove our attributes from the scene's meshes and our generated objects.

    Returns (attributes removed, objects removed)."""
    display.clear_display(scene)     # the render hookup shows our attributes: it goes with them
    forget(scene)                    # and the records of what was baked how
    n_attr = n_obj = 0
    for ob in list(scene.objects):
        if ob.get(GENERATED):
            mesh = ob.data
            bpy.data.objects.remove(ob)
            if mesh is not None and mesh.users == 0:
                bpy.data.meshes.remove(mesh)
            n_obj += 1
    coll = bpy.data.collections.get(BAKE_OUTPUT_COLLECTION)
    if coll is not None and not coll.objects and not coll.children:
        bpy.data.collections.remove(coll)
    seen = set()
    for ob in scene.objects:
        mesh = ob.data if ob.type == "MESH" else None
        if mesh is None or mesh.name in seen or WRITTEN not in mesh:
            continue
        seen.add(mesh.name)
        for name in written_names(mesh):
            attr = mesh.color_attributes.get(name)
            if attr is not None:
                mesh.color_attributes.remove(attr)
                n_attr += 1
        del mesh[WRITTEN]
        mesh.update()
    return n_attr, n_obj


class RADIOSITY_OT_clear(bpy.types.Operator):
    """Remove the color attributes and objects the radiosity bake and its views wrote"""
    bl_idname = "radiosity.clear"
    bl_label = "Clear Radiosity"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return state.allow(cls, state.running_refusal(context.scene))

    def execute(self, context):
        edit = state.edit_mode_objects(context.scene)
        if edit:
            self.report({"ERROR"}, "Leave Edit Mode first: " + ", ".join(edit))
            return {"CANCELLED"}
        n_attr, n_obj = clear_scene(context.scene)
        state.SESSIONS.pop(context.scene.name, None)
        st = getattr(context.scene, "radiosity_stats", None)
        if st is not None:
            st.stop_reason = ""
        self.report({"INFO"}, f"Radiosity: removed {n_attr} attribute(s), {n_obj} object(s)")
        return {"FINISHED"}


classes = (RADIOSITY_OT_clear,)


# Blender's own helper: registers in order, unregisters in reverse.
register, unregister = bpy.utils.register_classes_factory(classes)

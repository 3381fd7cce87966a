"""See the bake: one click in the viewport (Solid shading, colour attribute) and
one click in renders (a material hookup), both undone by Clear.

Render hookup, per material of the baked objects: a node group
``Radiosity Display`` feeding a new, tagged Material Output that is made the
active output. The user's nodes and links are not touched: their own output
just stops being the active one and becomes active again on Clear (the names
of the outputs that were active are kept in the material's custom property
``radiosity_display``). Inside the group (one per attribute and mode, shared):

    FULL:   Emission(colour = attr x 2^stops, strength 1)       -> B / pi as is
    LIGHT:  Emission(colour = attr x 2^stops x albedo)          -> light-only
            (the albedo is the material's Base Color: its link, or its value)

so with the "Standard" view transform and 0 stops a pixel is the stored
radiance. Exposure and view transform only change what is displayed (the
group's gain and the scene's view transform, restored on Clear); the stored
bake stays linear. Solid shading shows the attribute as stored (exposure and
view transform apply to Material Preview, Rendered and F12). Objects without
any material get a tagged display material in a new slot, removed on Clear.
"""
from __future__ import annotations

import ast
import json
import re

import bpy

from ..bridge.outputs import source_name
from .reporting import run_and_report

GROUP = "Radiosity Display"
NODE = "Radiosity Display"              # our nodes' name prefix in the user's trees
MAT_PROP = "radiosity_display"          # material: JSON list of previously active outputs
SLOT_PROP = "radiosity_display_slot"    # object: we added its only slot
SCENE_PROP = "radiosity_display_saved"  # scene: JSON of what the display changed


def view_transforms(scene):
    """The view transforms of the scene's display device, from Blender's own color
    configuration (whatever OCIO config it loaded: the bundled one or $OCIO).

    Blender's Python API gives a dynamic enum's items only for the data they
    belong to, and `Property.enum_items` is the static list (``['NONE']`` for the
    view transform), so the list is read from the one place bpy spells it out:
    the message of the TypeError an unknown name raises (nothing is changed).
    If that ever fails, the current view transform and Standard remain."""
    vs = scene.view_settings
    device = scene.display_settings.display_device
    try:
        vs.view_transform = "\x01 not a view transform"
    except AttributeError:         # a context that may not write data (drawing): the last list read
        return list(_VIEW_TRANSFORMS.get(device) or dict.fromkeys([vs.view_transform, "Standard"]))
    except TypeError as e:
        found = re.search(r"not found in (\(.*\))", str(e))
        try:
            names = ast.literal_eval(found.group(1)) if found else ()
        except (ValueError, SyntaxError):
            names = ()
        if isinstance(names, str):      # a tuple of one string reads as the string
            names = (names,)
        if names and all(isinstance(n, str) for n in names):
            _VIEW_TRANSFORMS[device] = list(names)
            return list(names)
    return list(dict.fromkeys([vs.view_transform, "Standard"]))


_VIEW_TRANSFORMS = {}      # display device -> its view transforms, as last read


def _meshes_with(scene, attribute):
    return [o for o in scene.objects if o.type == "MESH" and attribute in o.data.color_attributes]


def _saved(scene):
    try:
        return json.loads(scene.get(SCENE_PROP, "{}"))
    except (TypeError, ValueError):
        return {}


def _save_once(scene, key, value):
    d = _saved(scene)
    d.setdefault(key, value)
    scene[SCENE_PROP] = json.dumps(d)


# --------------------------------------------------------------------------- viewport

def show_viewport(context, attribute="Radiosity"):
    """Solid shading by colour attribute in every 3D view; `attribute` active on
    the baked meshes. Returns the object names shown."""
    scene = context.scene
    obs = _meshes_with(scene, attribute)
    if not obs:
        raise ValueError(f"no mesh carries {attribute!r}: bake first")
    for o in obs:
        ca = o.data.color_attributes
        ca.active_color = ca[attribute]
        o.data.update()
    _save_once(scene, "solid_color_type", scene.display.shading.color_type)
    scene.display.shading.color_type = "VERTEX"          # Workbench renders
    for screen in bpy.data.screens:
        for area in screen.areas:
            for space in area.spaces:
                if space.type == "VIEW_3D":
                    space.shading.color_type = "VERTEX"  # used whenever the view is in Solid
                    if space.shading.type == "WIREFRAME":
                        space.shading.type = "SOLID"
            area.tag_redraw()
    return [o.name for o in obs]


# --------------------------------------------------------------------------- render hookup

def group_name(attribute, mode):
    return f"{GROUP} ({attribute}, {'light only' if mode == 'LIGHT' else 'full'})"


def display_group(attribute, mode="FULL", stops=0.0):
    name = group_name(attribute, mode)
    ng = bpy.data.node_groups.get(name)
    if ng is None:
        ng = bpy.data.node_groups.new(name, "ShaderNodeTree")
        ng.interface.new_socket("Albedo", in_out="INPUT", socket_type="NodeSocketColor")
        ng.interface.new_socket("Shader", in_out="OUTPUT", socket_type="NodeSocketShader")
        n = ng.nodes
        gin, gout = n.new("NodeGroupInput"), n.new("NodeGroupOutput")
        attr = n.new("ShaderNodeVertexColor")
        attr.name = "Attribute"
        attr.layer_name = attribute
        gain = n.new("ShaderNodeValue")
        gain.name = "Exposure"
        scale = n.new("ShaderNodeVectorMath")
        scale.operation = "SCALE"
        ng.links.new(attr.outputs["Color"], scale.inputs[0])
        ng.links.new(gain.outputs[0], scale.inputs["Scale"])
        colour = scale.outputs["Vector"]
        if mode == "LIGHT":
            mul = n.new("ShaderNodeVectorMath")
            mul.operation = "MULTIPLY"
            ng.links.new(colour, mul.inputs[0])
            ng.links.new(gin.outputs["Albedo"], mul.inputs[1])
            colour = mul.outputs["Vector"]
        em = n.new("ShaderNodeEmission")
        em.inputs["Strength"].default_value = 1.0
        ng.links.new(colour, em.inputs["Color"])
        ng.links.new(em.outputs["Emission"], gout.inputs["Shader"])
    ng.nodes["Exposure"].outputs[0].default_value = 2.0 ** float(stops)
    return ng


def _albedo_input(nt):
    for node in nt.nodes:
        if node.type in ("BSDF_PRINCIPLED", "BSDF_DIFFUSE") and not node.name.startswith(NODE):
            return node.inputs["Base Color" if node.type == "BSDF_PRINCIPLED" else "Color"]
    return None


def hook_material(mat, group):
    """Add our group + active output to `mat` (again: replaced). Never edits the user's nodes."""
    if mat.node_tree is None:      # Blender < 5: materials without nodes
        mat.use_nodes = True
    unhook_material(mat)
    nt = mat.node_tree
    was_active = [n.name for n in nt.nodes if n.type == "OUTPUT_MATERIAL" and n.is_active_output]
    gnode = nt.nodes.new("ShaderNodeGroup")
    gnode.node_tree = group
    gnode.name = gnode.label = NODE
    albedo = _albedo_input(nt)
    if albedo is not None and albedo.is_linked:
        nt.links.new(albedo.links[0].from_socket, gnode.inputs["Albedo"])
    elif albedo is not None:
        gnode.inputs["Albedo"].default_value = albedo.default_value
    else:
        gnode.inputs["Albedo"].default_value = tuple(mat.diffuse_color)
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    out.name = out.label = NODE + " Output"
    out.target = "ALL"
    nt.links.new(gnode.outputs["Shader"], out.inputs["Surface"])
    out.location = (max((n.location.x for n in nt.nodes), default=0) + 300, 0)
    gnode.location = (out.location.x - 200, 0)
    for n in nt.nodes:
        if n.type == "OUTPUT_MATERIAL" and n != out:
            n.is_active_output = False
    out.is_active_output = True
    mat[MAT_PROP] = json.dumps(was_active)


def unhook_material(mat):
    """Remove our nodes; the outputs that were active are active again."""
    nt = mat.node_tree
    if nt is None or MAT_PROP not in mat:
        return False
    try:
        was_active = json.loads(mat[MAT_PROP])
    except (TypeError, ValueError):
        was_active = []
    for n in [n for n in nt.nodes if n.name.startswith(NODE)]:
        nt.nodes.remove(n)
    for name in was_active:
        n = nt.nodes.get(name)
        if n is not None and n.type == "OUTPUT_MATERIAL":
            n.is_active_output = True
    del mat[MAT_PROP]
    return True


def show_render(context, attribute="Radiosity", mode="FULL", stops=0.0, view_transform="Standard"):
    """Hook the display into the materials of the meshes carrying `attribute`
    (mode LIGHT: `<attribute> Light` times albedo). Returns materials hooked."""
    scene = context.scene
    src = source_name(attribute, mode)
    obs = _meshes_with(scene, src)
    if not obs:
        raise ValueError(f"no mesh carries {src!r}: bake first"
                         + (" (with the light-only output)" if mode == "LIGHT" else ""))
    group = display_group(src, mode, stops)
    mats = []
    for o in obs:
        if not o.material_slots:
            mat = bpy.data.materials.get(GROUP) or bpy.data.materials.new(GROUP)
            o.data.materials.append(mat)
            o[SLOT_PROP] = True
        for slot in o.material_slots:
            if slot.material is not None and slot.material not in mats and slot.material.library is None:
                mats.append(slot.material)
    for mat in mats:
        hook_material(mat, group)
    set_view(scene, stops, view_transform)
    return [m.name for m in mats]


def set_view(scene, stops=None, view_transform=None):
    """Display exposure (our groups' gain) and view transform; the bake is not touched."""
    if stops is not None:
        for ng in bpy.data.node_groups:
            if ng.name.startswith(GROUP + " (") and "Exposure" in ng.nodes:
                ng.nodes["Exposure"].outputs[0].default_value = 2.0 ** float(stops)
    if view_transform:
        _save_once(scene, "view_transform", scene.view_settings.view_transform)
        try:
            scene.view_settings.view_transform = view_transform
        except TypeError:      # not in this colour configuration
            pass


def clear_display(scene):
    """Undo show_render / show_viewport. Returns the number of materials restored."""
    n = sum(unhook_material(m) for m in bpy.data.materials if MAT_PROP in m)
    for o in scene.objects:
        if o.get(SLOT_PROP) and o.type == "MESH":
            mesh = o.data
            i = mesh.materials.find(GROUP)
            if i >= 0:
                mesh.materials.pop(index=i)
            del o[SLOT_PROP]
    mat = bpy.data.materials.get(GROUP)
    if mat is not None and mat.users == 0:
        bpy.data.materials.remove(mat)
    for ng in [g for g in bpy.data.node_groups if g.name.startswith(GROUP + " (")]:
        if ng.users == 0:
            bpy.data.node_groups.remove(ng)
    saved = _saved(scene)
    if "view_transform" in saved:
        try:
            scene.view_settings.view_transform = saved["view_transform"]
        except TypeError:
            pass
    if "solid_color_type" in saved:
        scene.display.shading.color_type = saved["solid_color_type"]
    if SCENE_PROP in scene:
        del scene[SCENE_PROP]
    return n


# --------------------------------------------------------------------------- operators

def _settings(context):
    out = getattr(context.scene, "radiosity_output", None)
    attribute = getattr(getattr(context.scene, "radiosity", None), "attribute", "Radiosity")
    if out is None:
        return attribute, "FULL", 0.0, "Standard"
    return attribute, out.output, out.display_exposure, out.view_transform


class RADIOSITY_OT_show_viewport(bpy.types.Operator):
    """Show the bake in Solid shading (the color attribute) in every 3D view"""
    bl_idname = "radiosity.show_viewport"
    bl_label = "Show in Viewport"

    def execute(self, context):
        attribute, mode, _, _ = _settings(context)
        return run_and_report(self, lambda: show_viewport(context, source_name(attribute, mode)),
                              lambda names: f"Radiosity: Solid shading shows the bake on {len(names)} object(s)")


class RADIOSITY_OT_show_render(bpy.types.Operator):
    """Show the bake in renders and Material Preview: a display node group in the baked objects' materials (removed by Clear Display)"""
    bl_idname = "radiosity.show_render"
    bl_label = "Show in Renders"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        attribute, mode, stops, vt = _settings(context)
        return run_and_report(self, lambda: show_render(context, attribute, mode, stops, vt),
                              lambda mats: f"Radiosity: display hooked into {len(mats)} material(s)")


class RADIOSITY_OT_clear_display(bpy.types.Operator):
    """Remove the display hookup from the materials, restore view transform and shading"""
    bl_idname = "radiosity.clear_display"
    bl_label = "Clear Display"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        n = clear_display(context.scene)
        self.report({"INFO"}, f"Radiosity: display removed from {n} material(s)")
        return {"FINISHED"}


classes = (RADIOSITY_OT_show_viewport, RADIOSITY_OT_show_render, RADIOSITY_OT_clear_display)


# Blender's own helper: registers in order, unregisters in reverse.
register, unregister = bpy.utils.register_classes_factory(classes)

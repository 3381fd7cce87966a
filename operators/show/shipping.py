"""Ship the bake: the two outputs and export-ready colours for real-time engines.

Outputs (linear radiance in Cycles' units, CORNER ``FLOAT_COLOR``):

* **Full** (the bake attribute, default ``Radiosity``): ``B / pi``, the outgoing
  radiance of the surface, emission included: what a Cycles COMBINED bake of
  the same scene gives. Show it as is (unlit / emission shader).
* **Light only** (``<attribute> Light``): ``H / pi``, with ``H`` the irradiance
  arriving at the element (direct light plus ``F B``), without the surface's own
  colour and emission. Since ``B = E + rho H``, ``albedo x (H / pi)`` is the
  reflected outgoing radiance: for engines that multiply vertex colours with
  albedo textures (add the emission yourself).

Export-ready (``<attribute> Export``), from either output ``x`` (linear):

    y = clamp(tone(x * 2**stops), 0, 1)        per channel
    tone: NONE      t(v) = v                   (clamp only)
          REINHARD  t(v) = v / (1 + v)
          FILMIC    t(v) = v (2.51 v + 0.03) / (v (2.43 v + 0.59) + 0.14)
                    (Narkowicz's ACES fit: toe and shoulder like a film curve)

  then stored as ``BYTE_COLOR`` (8 bit: Blender keeps byte colours
  sRGB-encoded, ``s = 1.055 y^(1/2.4) - 0.055`` above 0.0031308 else ``12.92 y``,
  rounded to 1/255) or ``FLOAT_COLOR`` (``y`` itself, already in [0, 1]). Either
  way the attribute's ``color`` reads linear ``y`` (what glTF's ``COLOR_0``
  holds: linear, normalised); engines that take sRGB vertex colours get the
  bytes. The export attribute is made active and the render colour, so glTF
  (``export_vertex_color='ACTIVE'``; or ``'NAME'`` with its name) and FBX pick it up. Every attribute written here is recorded for
  Clear (show/clear.py).
"""
from __future__ import annotations

import bpy
import numpy as np

from ..bake import state
from ..bridge.outputs import export_name, source_name, write_light_only
from ..bridge.records import record_written, written_names
from ..bridge.writeback import WritebackError
from .reporting import run_and_report

TONES = [("NONE", "None (Clamp)", "y = clamp(x): values above 1 clip"),
         ("REINHARD", "Reinhard", "y = x / (1 + x): never clips, compresses highlights"),
         ("FILMIC", "Filmic", "Narkowicz ACES fit: film-like toe and shoulder")]
FORMATS = [("BYTE", "8-bit sRGB", "BYTE_COLOR: sRGB-encoded bytes (smallest, what most engines read)"),
           ("FLOAT", "Float [0, 1]", "FLOAT_COLOR clamped to [0, 1] (no 8-bit banding)")]
OUTPUTS = [("FULL", "Full Result", "B / pi: outgoing radiance, emission included (Cycles' Combined bake)"),
           ("LIGHT", "Light Only", "H / pi: incident light without the surface's color and emission; "
                                   "multiply with albedo in the engine")]


# --------------------------------------------------------------------------- maths

def tone(x, curve="NONE"):
    x = np.maximum(np.asarray(x, np.float64), 0.0)
    if curve == "NONE":
        return x
    if curve == "REINHARD":
        return x / (1.0 + x)
    if curve == "FILMIC":
        return x * (2.51 * x + 0.03) / (x * (2.43 * x + 0.59) + 0.14)
    raise ValueError(f"tone curve must be one of {', '.join(t[0] for t in TONES)}, got {curve!r}")


def export_ready(linear, stops=0.0, curve="NONE"):
    """Linear radiance -> linear values in [0, 1] (before any 8-bit encoding)."""
    return np.clip(tone(np.asarray(linear, np.float64) * 2.0 ** float(stops), curve), 0.0, 1.0)


def srgb_encode(y):
    y = np.clip(np.asarray(y, np.float64), 0.0, 1.0)
    return np.where(y <= 0.0031308, 12.92 * y, 1.055 * np.power(y, 1.0 / 2.4) - 0.055)


def srgb_decode(s):
    s = np.asarray(s, np.float64)
    return np.where(s <= 0.04045, s / 12.92, np.power((s + 0.055) / 1.055, 2.4))


def quantised(y, fmt):
    """What reading the attribute back gives (linear): the oracle for export tests."""
    if fmt == "BYTE":
        return srgb_decode(np.round(srgb_encode(y) * 255.0) / 255.0)
    return np.asarray(y, np.float32).astype(np.float64)


# --------------------------------------------------------------------------- attributes

def _read(attr):
    buf = np.empty(len(attr.data) * 4, np.float32)
    attr.data.foreach_get("color", buf)
    return buf.reshape(-1, 4)


def baked_meshes(scene, name):
    """Meshes of the scene holding an attribute `name` that this add-on wrote."""
    out, seen = [], set()
    for ob in scene.objects:
        mesh = ob.data if ob.type == "MESH" else None
        if mesh is None or mesh.name in seen or mesh.library is not None:
            continue
        seen.add(mesh.name)
        attr = mesh.color_attributes.get(name)
        if attr is not None and attr.domain == "CORNER" and name in written_names(mesh):
            out.append(mesh)
    return out


def write_export_ready(scene, attribute="Radiosity", output="FULL", fmt="BYTE", stops=0.0,
                       curve="NONE", target=None, make_active=True):
    """Convert the linear output on every baked mesh into an export attribute.

    Reads the stored linear attribute (so it works on a reopened .blend, no
    bake in memory needed). Returns the names of the meshes written."""
    if fmt not in ("BYTE", "FLOAT"):
        raise ValueError(f"format must be BYTE or FLOAT, got {fmt!r}")
    tone(0.0, curve)                                        # validates the curve name
    src = source_name(attribute, output)
    target = target or export_name(attribute)
    if target == src:
        raise ValueError("the export attribute must differ from its source")
    meshes = baked_meshes(scene, src)
    if not meshes:
        hint = " (bake with output Light Only, or Write Light Only after a bake)" if output == "LIGHT" else ""
        raise ValueError(f"no baked attribute {src!r} in the scene{hint}")
    # compute everything before the first write
    values = []
    for mesh in meshes:
        rgba = _read(mesh.color_attributes[src])
        y = np.ones_like(rgba)
        y[:, :3] = export_ready(rgba[:, :3], stops, curve)
        values.append(y)
    for mesh, y in zip(meshes, values):
        data_type = "BYTE_COLOR" if fmt == "BYTE" else "FLOAT_COLOR"
        attr = mesh.color_attributes.get(target)
        if attr is not None and (attr.domain != "CORNER" or attr.data_type != data_type):
            mesh.color_attributes.remove(attr)
            attr = None
        if attr is None:
            attr = mesh.color_attributes.new(target, data_type, "CORNER")
        if fmt == "BYTE":
            # Our own sRGB encoding (documented above), set as bytes-to-be: Blender
            # rounds `color_srgb` to 1/255, so `color` reads back quantised(y).
            s = y.copy()
            s[:, :3] = srgb_encode(y[:, :3])
            attr.data.foreach_set("color_srgb", s.astype(np.float32).reshape(-1))
        else:
            attr.data.foreach_set("color", y.astype(np.float32).reshape(-1))
        record_written(mesh, target)
        if make_active:
            # glTF's 'ACTIVE' reads the *render* colour (the camera icon), the
            # viewport the active one: set both.
            mesh.color_attributes.active_color = attr
            mesh.color_attributes.render_color_index = mesh.color_attributes.find(target)
        mesh.update()
    return [m.name for m in meshes]


def write_light_from_session(scene):
    """Light-only output from the last bake kept in memory (bake/state.py)."""
    ses = state.SESSIONS.get(scene.name)
    if ses is None or ses.result is None or ses.export is None:
        raise ValueError("no bake in memory: bake first (the light-only output needs the solver's result)")
    if getattr(ses.settings, "to_new_meshes", False):
        raise ValueError("light only is written onto the baked meshes; bake without 'to new meshes'")
    return write_light_only(scene, ses.export, ses.result, ses.settings.attribute, ses.settings.smooth)


# --------------------------------------------------------------------------- operators

class RADIOSITY_OT_write_light(bpy.types.Operator):
    """Write the light-only output (incident light H / pi) of the last bake as '<attribute> Light'"""
    bl_idname = "radiosity.write_light"
    bl_label = "Write Light Only"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return state.allow(cls, state.session_refusal(
            context.scene, "light only is written from the last bake of this session"))

    def execute(self, context):
        return run_and_report(self, lambda: write_light_from_session(context.scene),
                              lambda names: f"Radiosity: light only written on {len(names)} object(s)",
                              (ValueError, WritebackError))


class RADIOSITY_OT_export_ready(bpy.types.Operator):
    """Exposure, tone curve and clamp of a bake output into '<attribute> Export' (8-bit sRGB or float in [0, 1])"""
    bl_idname = "radiosity.export_ready"
    bl_label = "Make Export-Ready"
    bl_options = {"REGISTER", "UNDO"}

    attribute: bpy.props.StringProperty(name="Attribute", default="",
                                        description="Bake attribute (empty: the scene's setting)")
    output: bpy.props.EnumProperty(name="Output", items=OUTPUTS, default="FULL",
                                   description="Which result the export-ready attribute is made from")
    format: bpy.props.EnumProperty(name="Format", items=FORMATS, default="BYTE",
                                   description="How the export-ready attribute stores its colors")
    exposure: bpy.props.FloatProperty(name="Exposure", default=0.0, soft_min=-10, soft_max=10,
                                      description="Stops: values are multiplied by 2^exposure")
    tone: bpy.props.EnumProperty(name="Tone Curve", items=TONES, default="NONE",
                                 description="How values above 1 are brought into [0, 1]")

    def execute(self, context):
        attribute = self.attribute or getattr(getattr(context.scene, "radiosity", None), "attribute", "Radiosity")
        return run_and_report(
            self, lambda: write_export_ready(context.scene, attribute, self.output, self.format,
                                             self.exposure, self.tone),
            lambda names: f"Radiosity: {export_name(attribute)!r} ({self.format}) on {len(names)} mesh(es)")


classes = (RADIOSITY_OT_write_light, RADIOSITY_OT_export_ready)


# Blender's own helper: registers in order, unregisters in reverse.
register, unregister = bpy.utils.register_classes_factory(classes)

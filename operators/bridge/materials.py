"""Blender material -> (diffuse reflectance, emitted radiance) of the radiosity model.

The radiosity model knows one thing about a surface: how much of the light
arriving it sends back diffusely, per colour channel. The rules (each fallback
warns, once per material):

* Principled BSDF: reflectance = Base Color x (1 - Metallic) x (1 - Transmission).
  That is the weight Cycles gives the Principled diffuse lobe: metal has no
  diffuse part, and light that is transmitted is not reflected diffusely. The
  specular, metallic and transmitted parts are not modelled: their energy is
  lost (the surface still blocks light, a glass pane casts a full shadow).
* Diffuse BSDF: Color.
* Emission = Emission Color x Emission Strength (Principled, or an Emission
  shader, which is a black emitter).
* A colour input fed by an Image Texture uses the image's average colour
  (linear; sRGB byte images are converted first; images above 1024 x 1024 are
  averaged from a 256 x 256 copy), with a note in the warnings because the
  pattern itself is lost. An RGB node gives its colour. Anything else (procedural
  textures, Mix nodes, ...) falls back to the socket's own unlinked value.
* Another surface shader, or no surface: the material's viewport display colour.
* No material: grey 0.8 (Blender's default surface).
"""
from __future__ import annotations

import bpy
import numpy as np

DEFAULT_REFLECTANCE = (0.8, 0.8, 0.8)
_MAX_PIXELS = 1024 * 1024           # larger images are averaged from a scaled copy
_SCALED = 256


def _socket(node, *names):
    for n in names:
        s = node.inputs.get(n)
        if s is not None:
            return s
    return None


def _from_node(socket):
    """The node feeding a linked socket, through reroutes."""
    node = socket.links[0].from_node
    while node.type == "REROUTE" and node.inputs[0].is_linked:
        node = node.inputs[0].links[0].from_node
    return node


def _srgb_to_linear(c):
    c = np.asarray(c, float)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def image_average(image):
    """Mean linear RGB of an image, or None when it has no pixels (missing file)."""
    try:
        w, h = image.size
    except (AttributeError, RuntimeError):
        return None
    if w * h == 0:
        return None
    img, tmp = image, None
    if w * h > _MAX_PIXELS:
        # Reading a huge image costs w*h*16 bytes; a scaled copy keeps the mean.
        tmp = img = image.copy()
        img.scale(_SCALED, _SCALED)
    try:
        ch = img.channels
        buf = np.empty(img.size[0] * img.size[1] * ch, np.float32)
        img.pixels.foreach_get(buf)
    finally:
        if tmp is not None:
            bpy.data.images.remove(tmp)
    px = buf.reshape(-1, ch)
    rgb = px[:, :3] if ch >= 3 else np.repeat(px[:, :1], 3, axis=1)
    mean = rgb.astype(np.float64).mean(axis=0)
    if not image.is_float and "srgb" in image.colorspace_settings.name.lower():
        # Byte buffers hold display-encoded values; Cycles decodes them per pixel.
        mean = _srgb_to_linear(rgb.astype(np.float64)).mean(axis=0)
    return tuple(float(v) for v in mean)


def _colour(socket, what, warn):
    """RGB of a colour socket; linked inputs as documented above."""
    if socket is None:
        return None
    if socket.is_linked:
        src = _from_node(socket)
        if src.type == "RGB":
            return tuple(src.outputs[0].default_value[:3])
        if src.type == "TEX_IMAGE" and src.image is not None:
            avg = image_average(src.image)
            if avg is not None:
                warn(f"{what} is an image texture ({src.image.name!r}): using its average color "
                     f"{tuple(round(v, 3) for v in avg)}")
                return avg
            warn(f"{what}: image {src.image.name!r} has no pixels (missing file?): using the "
                 f"socket's own value {tuple(round(v, 3) for v in socket.default_value[:3])}")
            return tuple(socket.default_value[:3])
        warn(f"{what} is linked to a {src.bl_idname} node: using the socket's own value "
             f"{tuple(round(v, 3) for v in socket.default_value[:3])}")
    return tuple(socket.default_value[:3])


def _value(socket, what, warn, default=0.0):
    if socket is None:
        return default
    if socket.is_linked:
        src = _from_node(socket)
        if src.type == "VALUE":
            return float(src.outputs[0].default_value)
        warn(f"{what} is linked to a {src.bl_idname} node: using the socket's own value "
             f"{socket.default_value:.3g}")
    return float(socket.default_value)


def surface_shader(tree):
    """The shader node feeding the material output Cycles uses, or None."""
    outs = [n for n in tree.nodes if n.type == "OUTPUT_MATERIAL"]
    if not outs:
        return None
    active = [n for n in outs if n.is_active_output] or outs
    for n in active + outs:
        if n.target in {"ALL", "CYCLES"}:
            out = n
            break
    else:
        out = active[0]
    surf = out.inputs.get("Surface")
    if surf is None or not surf.is_linked:
        return None
    return _from_node(surf)


def read_material(mat, warn):
    """(reflectance (3,), emission radiance (3,) = strength x colour) of a material."""
    if mat is None:
        return np.array(DEFAULT_REFLECTANCE), np.zeros(3)
    name = f"material {mat.name!r}"
    tree = mat.node_tree
    node = surface_shader(tree) if tree is not None else None
    if node is None:
        warn(f"{name} has no surface shader: using its viewport color")
        return np.array(mat.diffuse_color[:3], float), np.zeros(3)
    if node.type == "BSDF_PRINCIPLED":
        rho = np.array(_colour(_socket(node, "Base Color"), f"{name} Base Color", warn), float)
        ecol = _colour(_socket(node, "Emission Color", "Emission"), f"{name} Emission Color", warn)
        estr = _value(_socket(node, "Emission Strength"), f"{name} Emission Strength", warn, 1.0)
        metal = min(max(_value(_socket(node, "Metallic"), f"{name} Metallic", warn), 0.0), 1.0)
        trans = min(max(_value(_socket(node, "Transmission Weight", "Transmission"),
                               f"{name} Transmission", warn), 0.0), 1.0)
        if metal > 0:
            warn(f"{name} has Metallic {metal:.3g}: diffuse reflectance = Base Color x (1 - Metallic); "
                 "the metallic reflection is not modelled")
        if trans > 0:
            warn(f"{name} has Transmission {trans:.3g}: diffuse reflectance x (1 - Transmission); "
                 "transmitted light is not modelled (the surface blocks light)")
        return rho * (1.0 - metal) * (1.0 - trans), np.asarray(ecol, float) * estr
    if node.type == "BSDF_DIFFUSE":
        rho = _colour(_socket(node, "Color"), f"{name} Color", warn)
        return np.array(rho, float), np.zeros(3)
    if node.type == "EMISSION":
        ecol = _colour(_socket(node, "Color"), f"{name} Emission Color", warn)
        estr = _value(_socket(node, "Strength"), f"{name} Emission Strength", warn, 1.0)
        return np.zeros(3), np.asarray(ecol, float) * estr
    warn(f"{name}: cannot read a {node.bl_idname} surface; using its viewport color")
    return np.array(mat.diffuse_color[:3], float), np.zeros(3)

"""The bake's outputs on the user's meshes, and their attribute names.

* Full (the bake attribute, default ``Radiosity``): ``B / pi``, outgoing
  radiance with emission, what a Cycles COMBINED bake stores.
* Light only (``<attribute> Light``): ``H / pi``, the light arriving at the
  surface without its own colour and emission (``B = E + rho H``).
* Export-ready (``<attribute> Export``): made from either by show/shipping.py.
"""
from __future__ import annotations

import dataclasses

import bpy
import numpy as np

from .records import record_written
from .writeback import apply_corner_colours, plan_corner_colours


def light_name(attribute):
    return f"{attribute} Light"


def export_name(attribute):
    return f"{attribute} Export"


def source_name(attribute, output):
    return light_name(attribute) if output == "LIGHT" else attribute


def light_only_result(result):
    """The result with H (incident irradiance) in place of B, for the write-back
    (which stores value / pi at the corners)."""
    if getattr(result, "incident", None) is None:
        raise ValueError("this result carries no incident light (bake again)")
    return dataclasses.replace(result, radiosity=np.asarray(result.incident, float), ambient=None,
                               corners=result.corner_incident)


def write_light_only(scene, export, result, attribute="Radiosity", smooth=True):
    """Write H / pi as `<attribute> Light` on the objects the export can write.

    The active colour attribute stays what it was (the bake). Returns object names."""
    name = light_name(attribute)
    planned, _ = plan_corner_colours(export, light_only_result(result), smooth)
    active = {}
    for p in planned:
        mesh = bpy.data.meshes.get(p.mesh_name)
        if mesh is not None and mesh.color_attributes.active_color is not None:
            active[p.mesh_name] = mesh.color_attributes.active_color.name
    written = apply_corner_colours(planned, name)
    for p in planned:
        mesh = bpy.data.meshes.get(p.mesh_name)
        if mesh is None:
            continue
        record_written(mesh, name)
        keep = mesh.color_attributes.get(active.get(p.mesh_name, ""))
        if keep is not None:
            mesh.color_attributes.active_color = keep
    return written

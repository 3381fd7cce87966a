"""What the add-on wrote and how, kept in custom properties of the user's data.

* ``radiosity_written`` on a mesh: a JSON list of the colour attributes the
  add-on wrote there (ID properties round-trip strings safely). Clear removes
  exactly those, so a user's own attribute, even one named like ours, survives.
* ``radiosity_generated`` on an object: made by a bake to new meshes.
* ``radiosity_bake`` on an object: the record of its last bake (time, settings,
  subset, how the others took part, attributes written), listed in the panel.
  A saved .blend keeps all three.
"""
from __future__ import annotations

import json
import time
from dataclasses import asdict

import bpy

WRITTEN = "radiosity_written"      # mesh: JSON list of the attributes we wrote
GENERATED = "radiosity_generated"  # object: made by a bake to new meshes


def written_names(mesh):
    try:
        return list(json.loads(mesh.get(WRITTEN, "[]")))
    except (TypeError, ValueError):
        return []


def record_written(mesh, name):
    names = written_names(mesh)
    if name not in names:
        names.append(name)
        mesh[WRITTEN] = json.dumps(names)


BAKE = "radiosity_bake"                # object: JSON record of its last bake


def read_record(obj):
    try:
        rec = json.loads(obj.get(BAKE, ""))
    except (TypeError, ValueError):
        return None
    return rec if isinstance(rec, dict) else None


def records(scene):
    """[(object name, record)] of the scene's objects that carry a bake record."""
    return [(ob.name, r) for ob in scene.objects if (r := read_record(ob)) is not None]


def describe(rec):
    """One line for the panel: when, method, subset, outputs."""
    s = rec.get("settings", {})
    when = rec.get("time", "?").replace("T", " ")[:16]
    sub = rec.get("subset", "ALL")
    other = "" if sub == "ALL" else (" +refl" if rec.get("others") == "REFLECT" else " shadows")
    tol = s.get("tolerance")
    return (f"{when}  {s.get('method', '?')} tol {tol:g}  {sub}{other}" if isinstance(tol, (int, float))
            else f"{when}  {s.get('method', '?')}  {sub}{other}")


def forget(scene):
    """Drop the records (Clear removes the attributes they describe)."""
    for ob in scene.objects:
        if BAKE in ob:
            del ob[BAKE]


def record_bake(names, settings, result, subset="ALL", collection="", others="REFLECT", output="FULL",
                attributes=None):
    """Store the record on the objects `names`; the pipeline's finish calls it for
    every bake (blocking, live, subset, CLI). Returns the record."""
    rec = {
        "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "settings": asdict(settings),
        "subset": subset if subset != "COLLECTION" else f"COLLECTION:{collection}",
        "others": others,
        "output": output,
        "attributes": list(attributes or [settings.attribute]),
        "elements": int(result.elements.n),
        "stop_reason": result.stop_reason,
    }
    text = json.dumps(rec, sort_keys=True)
    for name in names:
        ob = bpy.data.objects.get(name)
        if ob is not None:
            ob[BAKE] = text
    return rec

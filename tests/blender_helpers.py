"""Helpers shared by the Blender-side tests (bpy wheel under pytest)."""
import os
import subprocess
import sys

from package_path import PACKAGE_DIR, REPO  # noqa: F401  (REPO: for the tests)

from interleaved_radiosity.operators.bridge.oracle import attribute_colours as attribute  # noqa: E402
from interleaved_radiosity.operators.bridge.oracle import corner_weights  # noqa: E402,F401


def area_mean(obj, name):
    w = corner_weights(obj.data)
    c = attribute(obj, name)[:, :3]
    return (c * w[:, None]).sum(0) / w.sum()


def run_cli(*args, timeout=300):
    """`python -m interleaved_radiosity ARGS` in a subprocess, from the repo root."""
    env = dict(os.environ)
    if PACKAGE_DIR:
        env["PYTHONPATH"] = PACKAGE_DIR + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run([sys.executable, "-m", "interleaved_radiosity", *map(str, args)],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout)


class FakeLayout:
    """Stand-in for a UI layout (the bpy wheel draws no UI, so this is how a
    panel's draw() runs at all): checks that every property and operator the
    panel names exists, and logs what it draws. Unknown layout calls fail.
    `details`, when given, also gets (kind, name, keywords) of every call."""

    def __init__(self, log, details=None):
        self.log = log
        self.details = details

    def __getattr__(self, name):
        import types

        import bpy
        if name.startswith("__"):
            raise AttributeError(name)
        details = self.details if self.details is not None else []
        if name in ("row", "column", "box", "split", "column_flow"):
            return lambda *a, **k: FakeLayout(self.log, self.details)
        if name == "prop":
            def prop(data, key, **k):
                assert key in data.bl_rna.properties, key
                self.log.append(("prop", key))
                details.append(("prop", key, k))
            return prop
        if name == "operator":
            def operator(idname, **k):
                mod, op = idname.split(".")
                assert getattr(getattr(bpy.ops, mod), op).get_rna_type() is not None, idname
                self.log.append(("operator", idname))
                details.append(("operator", idname, k))
                return types.SimpleNamespace()
            return operator
        if name == "menu":
            def menu(idname, **k):
                assert getattr(bpy.types, idname, None) is not None, idname
                self.log.append(("menu", idname))
                details.append(("menu", idname, k))
            return menu
        if name in ("label", "separator", "progress"):
            return lambda *a, **k: (self.log.append((name, k.get("text"))), details.append((name, k.get("text"), k)))
        return None


def scene_meshes():
    """The active scene's mesh objects."""
    import bpy
    return [o for o in bpy.context.scene.objects if o.type == "MESH"]


def saved_cornell(tmp_path_factory, cell, folder="scenes"):
    """The built-in Cornell box at `cell`, saved to a fresh .blend; its path."""
    import bpy

    from interleaved_radiosity.operators.bridge import build
    path = tmp_path_factory.mktemp(folder) / "cornell.blend"
    build.new_cornell_scene(cell)
    bpy.ops.wm.save_as_mainfile(filepath=str(path), check_existing=False)
    return path

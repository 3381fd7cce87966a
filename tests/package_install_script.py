"""Run in a fresh interpreter by test_blender_package.py: argv = ZIP USER_DIR.

Installs the built extension zip into a temporary Blender user folder, bakes a
small scene through the installed add-on with the *bundled* embreex (any other
embreex is blocked from importing), uninstalls, and prints 'OK'.
"""
import importlib.machinery
import os
import sys

ZIP, USER = sys.argv[1], os.path.realpath(sys.argv[2])
os.environ["BLENDER_USER_RESOURCES"] = USER     # read when bpy starts: set it first


class OnlyBundledEmbreex:
    """The venv has embreex too; a pass must prove the zip's own wheel works."""

    def find_spec(self, name, path=None, target=None):
        if name != "embreex" and not name.startswith("embreex."):
            return None
        paths = path if path is not None else [
            p for p in sys.path if os.path.realpath(p).startswith(USER)]
        spec = importlib.machinery.PathFinder.find_spec(name, paths)
        if spec is None:
            raise ModuleNotFoundError(f"{name} is not in the Blender user folder {USER}")
        return spec


sys.meta_path.insert(0, OnlyBundledEmbreex())

import bpy  # noqa: E402

PKG = "bl_ext.user_default.interleaved_radiosity"
assert bpy.ops.extensions.package_install_files(
    repo="user_default", filepath=ZIP, enable_on_install=True) == {"FINISHED"}
assert PKG in bpy.context.preferences.addons, list(bpy.context.preferences.addons.keys())
assert hasattr(bpy.types.Scene, "radiosity") and hasattr(bpy.ops.radiosity, "bake")

import embreex  # noqa: E402
assert os.path.realpath(embreex.__file__).startswith(USER), embreex.__file__
print("embreex from", embreex.__file__)

build = sys.modules[PKG + ".operators.build"] if PKG + ".operators.build" in sys.modules else \
    __import__(PKG + ".operators.build", fromlist=["build"])
bpy.ops.wm.read_homefile(use_empty=True)
build.new_cornell_scene(0.25)
assert bpy.ops.radiosity.bake(tolerance=1e-3) == {"FINISHED"}
meshes = [o for o in bpy.context.scene.objects if o.type == "MESH"]
assert meshes and all("Radiosity" in o.data.color_attributes for o in meshes)
print("baked", bpy.context.scene.radiosity_stats.elements, "elements")

repos = [r.module for r in bpy.context.preferences.extensions.repos]
assert bpy.ops.extensions.package_uninstall(
    repo_index=repos.index("user_default"), pkg_id="interleaved_radiosity") == {"FINISHED"}
assert PKG not in bpy.context.preferences.addons
assert not os.path.exists(os.path.join(USER, "extensions", "user_default", "interleaved_radiosity"))
assert not hasattr(bpy.types.Scene, "radiosity")
print("OK")

"""Run in a fresh interpreter by test_blender_package.py: argv = ZIP USER_DIR [NAME==VERSION ...].

Installs the built extension zip into a temporary Blender user folder, bakes a
small scene through the installed add-on with the *bundled* embreex, numba and
llvmlite (the venv's copies are blocked from importing, and matplotlib, which
Blender does not ship), presses the panel's other buttons (error views,
legend, Compute Reference, Convergence Plot), checks that the bake
ran the compiled kernels (the installed `solver.transport.kernels` is AVAILABLE, its kernels
have compiled signatures and their cache files sit in the installed
extension), uninstalls, and prints 'OK'. Each NAME==VERSION must be the
version imported (the pins bundled for this Python).
"""
import glob
import importlib
import importlib.machinery
import os
import sys
import time

ZIP, USER = sys.argv[1], os.path.realpath(sys.argv[2])
EXPECT = dict(a.split("==") for a in sys.argv[3:])
os.environ["BLENDER_USER_RESOURCES"] = USER     # read when bpy starts: set it first
os.environ.pop("RADIOSITY_NO_JIT", None)        # the point is the JIT path
os.environ.pop("NUMBA_DISABLE_JIT", None)
os.environ.pop("NUMBA_CACHE_DIR", None)         # the cache must land in the installed extension
BUNDLED = ("embreex", "numba", "llvmlite")


class OnlyBundled:
    """The venv has embreex, numba and llvmlite too; a pass must prove the zip's own wheels work."""

    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] == "matplotlib":      # Blender ships none: every button must work without
            raise ModuleNotFoundError(f"No module named {name!r} (a plain Blender has no matplotlib)")
        if name.partition(".")[0] not in BUNDLED:
            return None
        paths = path if path is not None else [
            p for p in sys.path if os.path.realpath(p).startswith(USER)]
        spec = importlib.machinery.PathFinder.find_spec(name, paths)
        if spec is None:
            raise ModuleNotFoundError(f"{name} is not in the Blender user folder {USER}")
        return spec


sys.meta_path.insert(0, OnlyBundled())

import bpy  # noqa: E402
import numpy as np  # noqa: E402

PKG = "bl_ext.user_default.interleaved_radiosity"
assert bpy.ops.extensions.package_install_files(
    repo="user_default", filepath=ZIP, enable_on_install=True) == {"FINISHED"}
assert PKG in bpy.context.preferences.addons, list(bpy.context.preferences.addons.keys())
# the add-on preferences live under the installed package's name (bl_idname = the top package)
_prefs = bpy.context.preferences.addons[PKG].preferences
assert _prefs is not None and _prefs.threads == 0 and _prefs.memory_budget_mb > 0, _prefs
assert hasattr(bpy.types.Scene, "radiosity") and hasattr(bpy.ops.radiosity, "bake")
EXT = os.path.join(USER, "extensions", "user_default", "interleaved_radiosity")

for name in BUNDLED:
    mod = importlib.import_module(name)
    assert os.path.realpath(mod.__file__).startswith(USER), mod.__file__
    if name in EXPECT:
        assert mod.__version__ == EXPECT[name], (name, mod.__version__, EXPECT[name])
    print(name, getattr(mod, "__version__", "?"), "from", mod.__file__)

jit = importlib.import_module(PKG + ".solver.transport.kernels")
assert jit.AVAILABLE, f"the installed extension's solver.transport.kernels fell back to numpy: {jit.WHY_NOT}"
print("solver.transport.kernels backend:", jit.backend())
import zipfile  # noqa: E402
assert not [n for n in zipfile.ZipFile(ZIP).namelist() if n.endswith((".nbi", ".nbc"))], \
    "the zip shipped a numba cache"
# Registration in background mode (this process) compiled the kernels once, so
# the first bake only loads them (issue 12).
assert glob.glob(os.path.join(EXT, "solver", "**", "*.nbi"), recursive=True), \
    "registration after installing compiled no kernel"

build = importlib.import_module(PKG + ".operators.bridge.build")
bpy.ops.wm.read_homefile(use_empty=True)
build.new_cornell_scene(0.25)
t0 = time.perf_counter()
assert bpy.ops.radiosity.bake(tolerance=1e-3) == {"FINISHED"}
seconds = time.perf_counter() - t0
meshes = [o for o in bpy.context.scene.objects if o.type == "MESH"]
assert meshes and all("Radiosity" in o.data.color_attributes for o in meshes)
print("baked", bpy.context.scene.radiosity_stats.elements, f"elements in {seconds:.1f} s (kernels compiled at install)")

# the panel's other buttons, with matplotlib blocked (OnlyBundled)
for view in ("ESTIMATED", "FFA", "BAKE"):
    assert bpy.ops.radiosity.view(view=view) == {"FINISHED"}, view
assert bpy.ops.radiosity.reference() == {"FINISHED"}
assert bpy.ops.radiosity.view(view="PERROR") == {"FINISHED"}
assert importlib.import_module(PKG + ".operators.show.views").legend(bpy.context.scene.radiosity)
assert bpy.ops.radiosity.convergence() == {"FINISHED"}
img = bpy.data.images["Radiosity Convergence"]
px = np.empty(img.size[0] * img.size[1] * 4, np.float32)
img.pixels.foreach_get(px)
dark = int((px.reshape(-1, 4)[:, :3].min(1) < 0.5).sum())
assert dark > 2000, dark
assert not any(m.partition(".")[0] == "matplotlib" for m in sys.modules)
print("panel buttons ran without matplotlib;", dark, "dark pixels in the convergence plot")

# The bake went through the compiled kernels: they have compiled signatures, and
# numba's cache (cache=True) was written next to the installed solver.
kernels = {n: v for n, v in vars(jit).items() if hasattr(v, "py_func") and hasattr(v, "signatures")}
ran = sorted(n for n, v in kernels.items() if v.signatures)
assert kernels and ran, f"no compiled kernel of solver.transport.kernels ran in the bake: {sorted(kernels)}"
print("kernels run:", ", ".join(ran))
cache = glob.glob(os.path.join(EXT, "solver", "**", "kernels.*.nbi"), recursive=True)
assert cache, "no numba cache in the installed extension's solver/transport/__pycache__"
print(len(cache), "numba cache index files in the installed extension")

repos = [r.module for r in bpy.context.preferences.extensions.repos]
assert bpy.ops.extensions.package_uninstall(
    repo_index=repos.index("user_default"), pkg_id="interleaved_radiosity") == {"FINISHED"}
assert PKG not in bpy.context.preferences.addons
assert not os.path.exists(EXT)
assert not hasattr(bpy.types.Scene, "radiosity")
print("OK")

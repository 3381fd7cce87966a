"""Interleaved Radiosity: bake diffuse global illumination into colour attributes.

This module only registers and unregisters. It imports nothing from Blender at
module level, so ``import interleaved_radiosity.solver`` works without ``bpy``.
"""

_cli_handle = None


def _modules():
    """Registration order: properties before the operators and panels that use them."""
    from .operators.bake import operator, reference
    from .operators.show import clear, convergence, display, shipping, views
    from .ui import menu, panel, panel_output, prefs, props, props_output
    return (prefs, props, props_output, operator, shipping, display, clear, reference, views,
            convergence, panel, panel_output, menu)


def register():
    global _cli_handle
    import bpy

    for m in _modules():
        m.register()
    if hasattr(bpy.utils, "register_cli_command") and _cli_handle is None:
        from .operators import cli

        _cli_handle = bpy.utils.register_cli_command("radiosity", cli.blender_command)
    if not bpy.app.background:
        _warm_up_kernels()
    elif _kernel_cache_cold():
        _compile_kernels_now()


def _kernel_cache_dir():
    """Where solver/transport/kernels.py keeps numba's cache (it sets the same path)."""
    import os

    here = os.path.dirname(os.path.abspath(__file__))
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(here, "solver", "transport", "__pycache__", "numba")
    return os.path.join(base, __name__ + ".solver.transport.kernels")


def _kernel_cache_cold() -> bool:
    """True on the first registration after an install (no cached kernel yet),
    found without importing numba (every later background start stays cheap)."""
    import glob
    import importlib.util
    import os

    if os.environ.get("RADIOSITY_NO_JIT") or os.environ.get("NUMBA_DISABLE_JIT"):
        return False
    try:
        if importlib.util.find_spec("numba") is None:
            return False
    except (ImportError, ValueError):
        return False
    return not glob.glob(os.path.join(_kernel_cache_dir(), "**", "*.nbi"), recursive=True)


def _compile_kernels_now():
    """Background mode (``blender -b``, ``--command extension install-file --enable``):
    no UI to stay responsive and the process may end right after registering, so
    a warm-up thread could be cut off before numba writes its cache. On the first
    registration after an install the kernels are compiled here, once (~8 s), and
    every later process, the first bake included, loads them (~0.2 s)."""
    import time

    t = time.perf_counter()
    try:
        from .solver.warm_up import warm_up
        warm_up()
    except Exception as exc:   # the bake compiles (or falls back) itself
        print(f"Interleaved Radiosity: kernel compilation skipped ({type(exc).__name__}: {exc})")
        return
    print(f"Interleaved Radiosity: compiled the form-factor kernels once after installing "
          f"({time.perf_counter() - t:.1f} s); later bakes load them")


def _warm_up_kernels():
    """Load (or, once per install, compile) the numba kernels off the UI thread.

    Otherwise the first bake of a session waits for them to load (or, the
    first time after installing, to compile; both timed in
    benchmarks/README.md). A failure only costs that wait.
    """
    import threading

    def run():
        try:
            from .solver.warm_up import warm_up
            warm_up()
        except Exception as exc:   # the bake reports real problems itself
            print(f"Interleaved Radiosity: kernel warm-up skipped ({type(exc).__name__}: {exc})")

    t = threading.Thread(target=run, name="radiosity-warm-up", daemon=True)
    t.start()
    return t


def unregister():
    global _cli_handle
    import bpy

    if _cli_handle is not None and hasattr(bpy.utils, "unregister_cli_command"):
        bpy.utils.unregister_cli_command(_cli_handle)
        _cli_handle = None

    for m in reversed(_modules()):
        m.unregister()

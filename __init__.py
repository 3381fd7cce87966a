"""Interleaved Radiosity: bake diffuse global illumination into colour attributes.

This module only registers and unregisters. It imports nothing from Blender at
module level, so ``import interleaved_radiosity.solver`` works without ``bpy``.
"""

_cli_handle = None


def _modules():
    """Registration order: properties before the operators and panels that use them."""
    from .operators.bake import operator, reference, subset
    from .operators.show import clear, convergence, display, shipping, views
    from .ui import panel, panel_output, props, props_output
    return (props, props_output, operator, subset, shipping, display, clear, reference, views,
            convergence, panel, panel_output)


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

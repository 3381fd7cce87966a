"""Interleaved Radiosity: bake diffuse global illumination into colour attributes.

This module only registers and unregisters. It imports nothing from Blender at
module level, so ``import interleaved_radiosity.solver`` works without ``bpy``.
"""

_cli_handle = None


def register():
    global _cli_handle
    import bpy

    from .operators import bake
    from .ui import panel, props

    bake.register()
    props.register()
    panel.register()
    if hasattr(bpy.utils, "register_cli_command") and _cli_handle is None:
        from .operators import cli

        _cli_handle = bpy.utils.register_cli_command("radiosity", cli.blender_command)


def unregister():
    global _cli_handle
    import bpy

    from .operators import bake
    from .ui import panel, props

    if _cli_handle is not None and hasattr(bpy.utils, "unregister_cli_command"):
        bpy.utils.unregister_cli_command(_cli_handle)
        _cli_handle = None
    panel.unregister()
    props.unregister()
    bake.unregister()

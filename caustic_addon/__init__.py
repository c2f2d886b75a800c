"""caustic_addon: image-space caustics and curvatures (Yu, Li and Yu) for Blender.

Importing this package needs only numpy: ``bpy`` is imported by ``register`` (through ``ui``), by
the Blender glue and by the command-line subcommands that need it. ``gpu`` is never imported at
register time.
"""

__version__ = "0.1.0"


def register():
    from . import ui

    ui.register()


def unregister():
    from . import ui

    ui.unregister()

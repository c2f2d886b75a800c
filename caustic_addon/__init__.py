"""caustic_addon: image-space caustics and curvatures (Yu, Li and Yu) for Blender.

Importing this package needs only numpy: ``bpy`` is imported by ``register`` (through ``ui``), by
the Blender glue and by the command-line subcommands that need it. ``gpu`` is never imported at
register time.
"""

import atexit

__version__ = "0.1.0"


def register():
    import bpy

    from . import ui

    ui.register()
    if bpy.app.binary_path == "":
        # bpy as a Python module (pipelines, tests): 4.2 LTS crashes (SIGSEGV) when the interpreter
        # exits with Python classes still registered, which turns a finished job's exit status
        # into 139. Unregister before Python finalises. Blender itself is not affected.
        atexit.unregister(_unregister_at_exit)
        atexit.register(_unregister_at_exit)


def unregister():
    from . import ui

    atexit.unregister(_unregister_at_exit)
    ui.unregister()


def _unregister_at_exit():
    try:
        unregister()
    except Exception:  # noqa: BLE001 - nothing may stop the interpreter's exit
        pass

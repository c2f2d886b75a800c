"""Install and remove the viewport hooks of the overlay and the live preview, the same way.

Each of them has a draw handler on the 3D viewport, a function appended to the Overlays popover
and a few ``bpy.app.handlers``. Removal matches functions by name as well as identity: a reloaded
module (Blender's "Reload Scripts", an extension update) leaves functions that are equal in all but
identity, and those must go too, so that registering twice leaves one of everything.
"""

import bpy


def same_function(a, b) -> bool:
    return a is b or (
        getattr(a, "__qualname__", None) == b.__qualname__ and getattr(a, "__module__", None) == b.__module__
    )


def add(draw_callback, draw_type, popover, app_handlers):
    """Install the hooks; returns the draw handle. ``app_handlers``: (list name, function) pairs."""
    handle = bpy.types.SpaceView3D.draw_handler_add(draw_callback, (), "WINDOW", draw_type)
    for list_name, fn in app_handlers:
        getattr(bpy.app.handlers, list_name).append(fn)
    panel = getattr(bpy.types, "VIEW3D_PT_overlay", None)
    if panel is not None:
        panel.append(popover)
    return handle


def remove(draw_handle, popover, app_handlers):
    """Remove what :func:`add` installed (and stale copies of it); always returns None."""
    panel = getattr(bpy.types, "VIEW3D_PT_overlay", None)
    if panel is not None:
        funcs = getattr(panel.draw, "_draw_funcs", None)
        for f in list(funcs or [popover]):
            if same_function(f, popover):
                panel.remove(f)
    if draw_handle is not None:
        try:
            bpy.types.SpaceView3D.draw_handler_remove(draw_handle, "WINDOW")
        except ValueError:  # already gone
            pass
    for list_name, fn in app_handlers:
        handlers = getattr(bpy.app.handlers, list_name)
        for h in list(handlers):
            if same_function(h, fn):
                handlers.remove(h)
    return None

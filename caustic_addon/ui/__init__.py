"""Blender user interface: scene properties, operators and the 3D Viewport sidebar panel."""

import bpy

from . import caustic_operators, caustic_panels, operators, overlay, panels, preferences, preview, properties

_classes = (
    preferences.CausticPreferences,
    properties.CausticSettings,
    operators.CAUSTIC_OT_bake_curvature_attributes,
    operators.CAUSTIC_OT_bake_curvature,
    *caustic_operators.CLASSES,
    *caustic_panels.CLASSES,  # the Caustics panel (and its sub-panels) first in the tab
    panels.CAUSTIC_PT_curvature,
)


def register():
    for cls in _classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.caustic = bpy.props.PointerProperty(type=properties.CausticSettings)
    overlay.register()  # after the panels: its sub-panel sits in CAUSTIC_PT_curvature
    preview.register()  # its sub-panel sits in CAUSTIC_PT_caustics


def unregister():
    preview.unregister()
    overlay.unregister()
    if hasattr(bpy.types.Scene, "caustic"):
        del bpy.types.Scene.caustic
    for cls in reversed(_classes):
        if getattr(cls, "is_registered", False):
            bpy.utils.unregister_class(cls)

"""Add-on preferences: the caustic backend and the defaults a new scene's settings start from.

As an extension the add-on is the package ``bl_ext.<repo>.caustic_addon`` (the repository root)
with this code in its ``caustic_addon`` sub-package; ``bl_idname`` must be the root's name, which
is ``__package__`` without the last two parts (``caustic_addon.ui``). Run from a checkout
(``import caustic_addon``) the root is ``caustic_addon`` itself.
"""

import bpy


def addon_package() -> str:
    """The package Blender knows the add-on by (the key of ``preferences.addons``)."""
    parts = __package__.split(".")  # [..., 'caustic_addon', 'ui']
    inner = parts[:-1]
    return ".".join(inner[:-1]) if len(inner) > 1 else inner[0]


class CausticPreferences(bpy.types.AddonPreferences):
    bl_idname = addon_package()

    backend: bpy.props.EnumProperty(
        name="Caustic Backend",
        description="Where caustic bakes run when a scene's Backend is 'Preferences'",
        items=(
            ("auto", "Automatic", "Blender's GPU module when it can draw, else moderngl, else numpy"),
            ("blender", "Blender GPU", "Blender's gpu module"),
            ("moderngl", "moderngl", "A headless OpenGL context (EGL)"),
            ("numpy", "NumPy", "The reference on the CPU (slow, exact)"),
        ),
        default="auto",
    )
    default_rays: bpy.props.IntProperty(name="Ray Grid", default=512, min=2, soft_max=2048)
    default_size: bpy.props.IntProperty(name="Texture Size", default=256, min=1, soft_max=4096)
    default_margin: bpy.props.IntProperty(name="Margin", default=2, min=0, soft_max=64)
    default_output: bpy.props.EnumProperty(
        name="Output",
        items=(
            ("PACK", "Packed", "Pack the image into the .blend"),
            ("EXR", "EXR File", "Write an EXR file"),
        ),
        default="PACK",
    )
    default_exr_path: bpy.props.StringProperty(name="EXR Folder", default="//caustics/", subtype="DIR_PATH")

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "backend")
        box = layout.box()
        box.label(text="Defaults (Caustics panel > Settings > Load Preference Defaults)")
        col = box.column()
        for name in ("default_rays", "default_size", "default_margin", "default_output", "default_exr_path"):
            col.prop(self, name)


def get(context=None):
    """The add-on's preferences, or None when it runs without being enabled (tests, scripts)."""
    context = context or bpy.context
    addon = context.preferences.addons.get(addon_package())
    return addon.preferences if addon is not None else None


def apply_defaults(settings, prefs) -> None:
    settings.caustic_rays = prefs.default_rays
    settings.caustic_size = prefs.default_size
    settings.caustic_margin = prefs.default_margin
    settings.caustic_output = prefs.default_output
    settings.caustic_exr_path = prefs.default_exr_path

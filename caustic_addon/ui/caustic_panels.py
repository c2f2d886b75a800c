"""The Caustics panel of the 3D Viewport sidebar's 'Caustics' tab (roles, settings, results).

The three-click workflow: select the glass, the light and (active) the receiver; *Use Selection*;
*Bake Caustics*. The role fields can also be picked by hand. What is wrong with the roles is shown
as one sentence at the top (the same sentence a bake would report).
"""

import bpy

from ..blender import caustic_bake


def _settings(context):
    return getattr(context.scene, "caustic", None)


def _roles_problem(context, settings):
    """The sentence a bake would fail with, from the cheap checks (None when the roles look fine)."""
    from ..core.scene import SceneError

    try:
        caustic_bake.resolve_roles(context, settings)
    except SceneError as exc:
        return str(exc)
    return None


class CAUSTIC_PT_caustics(bpy.types.Panel):
    bl_idname = "CAUSTIC_PT_caustics"
    bl_label = "Caustics"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Caustics"

    def draw(self, context):
        layout = self.layout
        settings = _settings(context)
        if settings is None:
            layout.label(text="Caustic add-on settings are missing", icon="ERROR")
            return
        col = layout.column(align=True)
        if settings.glass is None and settings.glass_collection is None and settings.receiver is None:
            hint = "Select the glass and the light, then the mesh the caustic falls on last."
            _wrapped(col, hint, icon="INFO")
        col.operator("caustic.roles_from_selection", icon="RESTRICT_SELECT_OFF")
        col = layout.column()
        col.use_property_split = True
        col.use_property_decorate = False
        if settings.glass_collection is None:
            col.prop(settings, "glass")
        col.prop(settings, "glass_collection")
        if settings.light_collection is None:
            col.prop(settings, "light")
        col.prop(settings, "light_collection")
        if settings.receiver_collection is None:
            col.prop(settings, "receiver")
        col.prop(settings, "receiver_collection")
        problem = _roles_problem(context, settings)
        if problem:
            box = layout.box()
            _wrapped(box, problem, icon="ERROR")
        row = layout.row(align=True)
        row.scale_y = 1.4
        row.operator("caustic.bake_caustics", icon="LIGHT_SUN")
        row = layout.row(align=True)
        row.operator("caustic.bake_caustics_frames", icon="RENDER_ANIMATION")
        row.operator("caustic.remove_bake", icon="X")
        glass = caustic_bake.glass_objects(settings)
        casts = all(g.visible_shadow for g in glass) if glass else True
        layout.operator(
            "caustic.glass_shadow_toggle",
            text="Glass Casts Shadow" if casts else "Glass Casts No Shadow",
            icon="LIGHT" if casts else "GHOST_ENABLED",
            depress=not casts,
        )
        state = caustic_bake.status(context.scene)
        if state is not None and state[0] == "ERROR" and state[1] != problem:
            _wrapped(layout.box(), state[1], icon="ERROR")
        if settings.caustic_last_result:
            box = layout.box()
            for part in settings.caustic_last_result.split("\n"):
                box.label(text=part)


def _wrapped(layout, text, icon="NONE", width=38):
    """A long sentence as several labels (the sidebar does not wrap)."""
    words, line, lines = text.split(), "", []
    for w in words:
        if line and len(line) + 1 + len(w) > width:
            lines.append(line)
            line = w
        else:
            line = f"{line} {w}" if line else w
    lines.append(line)
    for i, part in enumerate(lines):
        layout.label(text=part, icon=icon if i == 0 else "BLANK1")


class CAUSTIC_PT_caustics_settings(bpy.types.Panel):
    bl_idname = "CAUSTIC_PT_caustics_settings"
    bl_label = "Settings"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Caustics"
    bl_parent_id = "CAUSTIC_PT_caustics"

    def draw(self, context):
        settings = _settings(context)
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        col = layout.column()
        col.prop(settings, "caustic_rays")
        col.prop(settings, "caustic_size")
        col.prop(settings, "light_samples")
        col.prop(settings, "caustic_margin")
        col.prop(settings, "energy_scale")
        col.separator()
        row = col.row(heading="IOR")
        row.prop(settings, "use_ior_override", text="")
        sub = row.row()
        sub.active = settings.use_ior_override
        sub.prop(settings, "ior", text="")
        col.prop(settings, "use_absorption_override")
        sub = col.column()
        sub.active = settings.use_absorption_override
        sub.prop(settings, "absorption")
        col.prop(settings, "dispersion")
        sub = col.column()
        sub.active = settings.dispersion
        sub.prop(settings, "abbe_number")
        col.prop(settings, "epsilon")
        col.separator()
        col.prop(settings, "caustic_backend")
        col.operator("caustic.settings_from_preferences", icon="PREFERENCES")


class CAUSTIC_PT_caustics_output(bpy.types.Panel):
    bl_idname = "CAUSTIC_PT_caustics_output"
    bl_label = "Output"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Caustics"
    bl_parent_id = "CAUSTIC_PT_caustics"

    def draw(self, context):
        settings = _settings(context)
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        col = layout.column()
        col.prop(settings, "caustic_output")
        col.prop(settings, "caustic_exr_path")
        col.prop(settings, "add_to_material")
        receivers = caustic_bake.receiver_objects(settings) or (
            [settings.receiver] if settings.receiver is not None else []
        )
        for receiver in receivers:
            col.label(text=f"Image: {caustic_bake.image_name(receiver.name)}", icon="IMAGE_DATA")
            if settings.add_to_material:
                _wrapped(
                    layout,
                    f"The bake adds the image to the material of '{receiver.name}' as light on top "
                    "of its surface (an Emission added to it); nothing else there changes. Remove "
                    "Bake takes it out.",
                    icon="MATERIAL",
                )


CLASSES = (CAUSTIC_PT_caustics, CAUSTIC_PT_caustics_settings, CAUSTIC_PT_caustics_output)

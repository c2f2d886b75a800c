"""The 'Caustics' tab in the 3D Viewport sidebar."""

import bpy


class CAUSTIC_PT_curvature(bpy.types.Panel):
    bl_idname = "CAUSTIC_PT_curvature"
    bl_label = "Curvature"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Caustics"

    def draw(self, context):
        layout = self.layout
        settings = getattr(context.scene, "caustic", None)
        if settings is None:
            layout.label(text="Caustic add-on settings are missing", icon="ERROR")
            return
        obj = context.active_object
        col = layout.column()
        col.prop(settings, "curvature_space")
        col.prop(settings, "use_modifiers")
        if obj is None or obj.type != "MESH":
            col.label(text="Select a mesh object", icon="INFO")
        else:
            col.label(text=obj.name, icon="MESH_DATA")
        if settings.curvature_space == "UV":
            col.prop(settings, "curvature_size")
            col.prop(settings, "curvature_margin")
            col.prop(settings, "curvature_backend")
            col.prop(settings, "curvature_generate_uv")
            col.prop(settings, "curvature_exr_path")
            col.operator("caustic.bake_curvature", icon="UV")
        else:
            col.operator("caustic.bake_curvature_attributes", icon="MOD_SMOOTH")
        if settings.last_result:
            box = layout.box()
            for part in settings.last_result.split("\n"):
                box.label(text=part)


# The Caustics panel itself is in caustic_panels.py.

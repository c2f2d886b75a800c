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
        col.prop(settings, "curvature_radius")
        if settings.curvature_space == "UV":
            col.prop(settings, "curvature_size")
            col.prop(settings, "curvature_margin")
            col.prop(settings, "curvature_backend")
            col.prop(settings, "curvature_generate_uv")
            box = col.box()
            box.label(text="Selected to Active", icon="PIVOT_ACTIVE")
            box.prop(settings, "curvature_source")
            if settings.curvature_source is not None:
                box.prop(settings, "curvature_cage")
                sub = box.column()
                sub.active = settings.curvature_cage is None
                sub.prop(settings, "curvature_extrusion")
                box.prop(settings, "curvature_max_ray_distance")
            col.prop(settings, "curvature_exr_path")
            col.prop(settings, "curvature_principal")
            col.prop(settings, "curvature_png")
            if settings.curvature_png:
                row = col.row(align=True)
                row.prop(settings, "curvature_png_radius")
                row.prop(settings, "curvature_png_bits", text="")
                r = settings.curvature_png_radius
                col.label(text=f"0.5 flat; 0 / 1 at H = -/+{1.0 / r:.4g} /m", icon="INFO")
            col.operator("caustic.bake_curvature", icon="UV")
        else:
            col.operator("caustic.bake_curvature_attributes", icon="MOD_SMOOTH")
        if settings.last_result:
            box = layout.box()
            for part in settings.last_result.split("\n"):
                box.label(text=part)


# The Caustics panel itself is in caustic_panels.py.

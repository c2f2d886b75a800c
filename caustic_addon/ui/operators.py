"""Operators: thin wrappers that check the selection, call the glue and report."""

import bpy

from ..blender import mesh_curvature


class CAUSTIC_OT_bake_curvature_attributes(bpy.types.Operator):
    """Estimate mean and Gaussian curvature of the active mesh and store them as point attributes
    'mean_curvature' and 'gaussian_curvature' (readable by a shader's Attribute node)"""

    bl_idname = "caustic.bake_curvature_attributes"
    bl_label = "Bake Curvature Attributes"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        # The selection is checked in execute() so that a wrong selection gets a report that says
        # what to do, rather than a greyed-out button.
        if context.scene is None:
            return False
        if context.mode not in {"OBJECT", "EDIT_MESH"}:
            cls.poll_message_set("Curvature can be baked in Object or Edit Mode only")
            return False
        return True

    def execute(self, context):
        obj = context.active_object
        settings = getattr(context.scene, "caustic", None)
        use_modifiers = settings.use_modifiers if settings is not None else True
        try:
            mesh_curvature.check_mesh_object(obj)
        except mesh_curvature.BakeError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        was_edit = obj.mode == "EDIT"
        if was_edit:
            # Attributes written while in Edit Mode would be overwritten when leaving it.
            bpy.ops.object.mode_set(mode="OBJECT")
        try:
            result = mesh_curvature.bake_curvature(obj, context.evaluated_depsgraph_get(), use_modifiers)
        except mesh_curvature.BakeError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        finally:
            if was_edit:
                bpy.ops.object.mode_set(mode="EDIT")
        if settings is not None:
            settings.last_result = "\n".join(result.summary_lines())
        if result.invalid_vertices:
            self.report(
                {"WARNING"},
                f"{result.summary()}; {result.invalid_vertices} vertices had no usable faces and got 0.",
            )
        else:
            self.report({"INFO"}, result.summary())
        return {"FINISHED"}


class CAUSTIC_OT_bake_curvature(bpy.types.Operator):
    """Bake mean and Gaussian curvature of the active mesh into its active UV map on the GPU, as float
    images '<object>_mean_curvature' and '<object>_gaussian_curvature' (coverage in alpha), and
    optionally an EXR file with channels H, K and A"""

    bl_idname = "caustic.bake_curvature"
    bl_label = "Bake Curvature Images"
    bl_options = {"REGISTER", "UNDO"}

    size: bpy.props.IntProperty(
        name="Size", description="Images are Size x Size texels (0: the scene setting)", min=0, max=16384
    )
    margin: bpy.props.IntProperty(
        name="Margin",
        description="Bake margin in pixels (-1: the scene setting)",
        min=-1,
        max=1024,
        default=-1,
    )

    @classmethod
    def poll(cls, context):
        if context.scene is None:
            return False
        if context.mode not in {"OBJECT", "EDIT_MESH"}:
            cls.poll_message_set("Curvature can be baked in Object or Edit Mode only")
            return False
        return True

    def execute(self, context):
        from ..blender import uv_curvature

        obj = context.active_object
        props = getattr(context.scene, "caustic", None)
        size = self.size or (props.curvature_size if props else 1024)
        margin = self.margin if self.margin >= 0 else (props.curvature_margin if props else 16)
        try:
            mesh_curvature.check_mesh_object(obj)
            exr = None
            if props is not None and props.curvature_exr_path:
                exr = uv_curvature.resolve_output_path(props.curvature_exr_path, obj.name)
            info, _result = uv_curvature.bake_uv_curvature(
                obj,
                size=size,
                margin=margin,
                backend=props.curvature_backend if props else "auto",
                use_modifiers=props.use_modifiers if props else True,
                generate_uv=props.curvature_generate_uv if props else False,
                exr_path=exr,
            )
        except mesh_curvature.BakeError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        if props is not None:
            props.last_result = "\n".join(info.summary_lines())
        warnings = info.warnings()
        if warnings:
            self.report({"WARNING"}, f"{info.summary()}; " + "; ".join(warnings) + ".")
        else:
            self.report({"INFO"}, info.summary())
        return {"FINISHED"}


# The caustic operators are in caustic_operators.py (kept importable from here).
from .caustic_operators import CAUSTIC_OT_bake_caustics  # noqa: E402, F401

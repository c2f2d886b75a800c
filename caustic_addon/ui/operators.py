"""Operators: thin wrappers that check the selection, call the glue and report."""

import bpy

from .. import blender_io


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
            blender_io.check_mesh_object(obj)
        except blender_io.BakeError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        was_edit = obj.mode == "EDIT"
        if was_edit:
            # Attributes written while in Edit Mode would be overwritten when leaving it.
            bpy.ops.object.mode_set(mode="OBJECT")
        try:
            result = blender_io.bake_curvature(obj, context.evaluated_depsgraph_get(), use_modifiers)
        except blender_io.BakeError as exc:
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

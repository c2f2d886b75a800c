"""Settings stored on the scene (``scene.caustic``)."""

import bpy


class CausticSettings(bpy.types.PropertyGroup):
    curvature_space: bpy.props.EnumProperty(
        name="Space",
        description="Where curvature is estimated",
        items=(
            ("MESH", "Mesh", "Per vertex from each triangle's three normal rays, stored as point attributes"),
        ),
        default="MESH",
    )
    use_modifiers: bpy.props.BoolProperty(
        name="Use Modifiers",
        description=(
            "Measure the mesh with its modifiers applied (they must keep the vertex count, "
            "since the result is stored per vertex of the original mesh)"
        ),
        default=True,
    )
    last_result: bpy.props.StringProperty(
        name="Last Result",
        description="Summary of the last curvature bake in this scene",
        default="",
        options={"SKIP_SAVE"},
    )

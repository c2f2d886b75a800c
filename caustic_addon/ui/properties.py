"""Settings stored on the scene (``scene.caustic``)."""

import bpy


class CausticSettings(bpy.types.PropertyGroup):
    curvature_space: bpy.props.EnumProperty(
        name="Space",
        description="Where curvature is estimated",
        items=(
            ("MESH", "Mesh", "Per vertex from each triangle's three normal rays, stored as point attributes"),
            (
                "UV",
                "UV Map",
                "Per texel of the active UV map on the GPU, stored in float images "
                "<object>_mean_curvature and <object>_gaussian_curvature (coverage in alpha)",
            ),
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

    # --- curvature in UV space (caustic.bake_curvature) ---
    curvature_size: bpy.props.IntProperty(
        name="Texture Size",
        description="The curvature images are Size x Size texels in the active UV map",
        default=1024,
        min=2,
        max=16384,
        soft_max=4096,
    )
    curvature_margin: bpy.props.IntProperty(
        name="Margin",
        description="Bake margin: pixels the values are extended by beyond the UV islands",
        default=16,
        min=0,
        max=1024,
        soft_max=64,
    )
    curvature_backend: bpy.props.EnumProperty(
        name="Backend",
        description="GPU host of the UV bake",
        items=(
            ("auto", "Automatic", "Blender's GPU module when it can draw, else moderngl"),
            ("blender", "Blender GPU", "Blender's gpu module"),
            ("moderngl", "moderngl", "A headless OpenGL context (EGL)"),
        ),
        default="auto",
    )
    curvature_generate_uv: bpy.props.BoolProperty(
        name="Generate UV Map",
        description=(
            "A mesh without a UV map gets one, 'CausticUV', made with Smart UV Project "
            "(a mesh with a UV map keeps it)"
        ),
        default=False,
    )
    curvature_exr_path: bpy.props.StringProperty(
        name="EXR",
        description=(
            "Also write H, K and coverage (channels H, K, A) as an OpenEXR file; a folder gets "
            "<object>_curvature.exr (empty: only the Blender images)"
        ),
        default="",
        subtype="FILE_PATH",
        options={"PATH_SUPPORTS_BLEND_RELATIVE"},
    )

    # --- caustics (a simple version; the full role UI is the next issue) ---
    caustic_rays: bpy.props.IntProperty(
        name="Rays",
        description="The light's ray grid is Rays x Rays (the paper's resolution of the caustic map)",
        default=512,
        min=2,
        soft_max=2048,
    )
    caustic_size: bpy.props.IntProperty(
        name="Texture Size",
        description="The baked caustic image is Size x Size texels in the receiver's UV space",
        default=256,
        min=1,
        soft_max=4096,
    )
    caustic_backend: bpy.props.EnumProperty(
        name="Backend",
        description="Where the caustic bake runs",
        items=(
            ("auto", "Automatic", "Blender's GPU module when it can draw, else moderngl, else numpy"),
            ("blender", "Blender GPU", "Blender's gpu module"),
            ("moderngl", "moderngl", "A headless OpenGL context (EGL)"),
            ("numpy", "NumPy", "The reference on the CPU"),
        ),
        default="auto",
    )
    caustic_exr_path: bpy.props.StringProperty(
        name="EXR",
        description="Also write the irradiance [W/m^2] as an OpenEXR file (empty: only the Blender image)",
        default="",
        subtype="FILE_PATH",
    )
    caustic_last_result: bpy.props.StringProperty(
        name="Last Caustic Bake",
        description="Summary of the last caustic bake in this scene",
        default="",
        options={"SKIP_SAVE"},
    )

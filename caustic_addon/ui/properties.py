"""Settings stored on the scene (``scene.caustic``)."""

import bpy

#: String options of a path relative to the .blend ('//'): the option exists from Blender 4.5 on;
#: 4.2 LTS refuses to register a property that names it (and then the whole settings group).
PATH_OPTIONS = {"PATH_SUPPORTS_BLEND_RELATIVE"} if bpy.app.version >= (4, 5, 0) else set()


def ui_callback(fn):
    """``fn`` as a property's ``update``/``poll`` callback where Blender has a UI, else None.

    Such callbacks only serve the interface (object pickers, viewport redraws); in background mode
    (``blender -b`` and the bpy module) there is none. bpy 4.2 as a module also crashes (SIGSEGV)
    at interpreter exit once any property with a Python callback was registered, even after
    unregistering it, so a pipeline's exit status would be lost.
    """
    return None if bpy.app.background else fn


def _poll_mesh(self, obj):
    return obj.type == "MESH"


def _poll_light(self, obj):
    return obj.type == "LIGHT"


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
        options=PATH_OPTIONS,
    )

    curvature_radius: bpy.props.FloatProperty(
        name="Radius",
        description=(
            "Curvature at this scale: normals are averaged over about this radius along the surface "
            "first, so scan noise and bumps narrower than it go while wider shapes and edges stay "
            "(0: the mesh as it is)"
        ),
        default=0.0,
        min=0.0,
        soft_max=0.1,
        subtype="DISTANCE",
        unit="LENGTH",
    )
    curvature_source: bpy.props.PointerProperty(
        name="Source",
        type=bpy.types.Object,
        poll=ui_callback(_poll_mesh),
        description=(
            "Selected to Active: bake this (high-poly) mesh's curvature into the active object's UV "
            "map, by rays from the active object's surface (empty: the active object's own)"
        ),
    )
    curvature_cage: bpy.props.PointerProperty(
        name="Cage",
        type=bpy.types.Object,
        poll=ui_callback(_poll_mesh),
        description=(
            "Rays start on this copy of the active object (same vertices, moved) instead of at the extrusion"
        ),
    )
    curvature_extrusion: bpy.props.FloatProperty(
        name="Extrusion",
        description="Rays start this far out along the active object's normals and run inward",
        default=0.0,
        min=0.0,
        soft_max=1.0,
        subtype="DISTANCE",
        unit="LENGTH",
    )
    curvature_max_ray_distance: bpy.props.FloatProperty(
        name="Max Ray Distance",
        description="The longest ray from the start point to the source (0: no limit)",
        default=0.0,
        min=0.0,
        soft_max=1.0,
        subtype="DISTANCE",
        unit="LENGTH",
    )
    curvature_principal: bpy.props.BoolProperty(
        name="Principal Curvatures",
        description="Also write k1, k2 (k1 >= k2) and their world-space directions d1, d2 into the EXR",
        default=False,
    )
    curvature_png: bpy.props.BoolProperty(
        name="0-1 Maps",
        description=(
            "Also write 16-bit PNG maps next to the EXR: <name>_curvature.png (0.5 flat, 1 convex, "
            "0 concave), <name>_convexity.png and <name>_concavity.png, the range in their metadata"
        ),
        default=False,
    )
    curvature_png_radius: bpy.props.FloatProperty(
        name="Map Range",
        description=(
            "The maps saturate at the mean curvature of a sphere of this radius (H = 1/radius): an "
            "edge rounded this tightly is white in the convexity map"
        ),
        default=0.01,
        min=1e-6,
        soft_max=1.0,
        subtype="DISTANCE",
        unit="LENGTH",
    )
    curvature_png_bits: bpy.props.EnumProperty(
        name="Depth",
        description="Bits per pixel of the PNG maps",
        items=(("16", "16 bit", "65536 levels"), ("8", "8 bit", "256 levels")),
        default="16",
    )

    # --- caustics: roles (object fields filled from the selection, editable by hand) ---
    glass: bpy.props.PointerProperty(
        name="Glass",
        type=bpy.types.Object,
        poll=ui_callback(_poll_mesh),
        description="The refracting or reflecting mesh (Glass BSDF, transmissive or metallic Principled)",
    )
    glass_collection: bpy.props.PointerProperty(
        name="Glass Collection",
        type=bpy.types.Collection,
        description="Several glass objects: every mesh in this collection (used instead of Glass when set)",
    )
    light: bpy.props.PointerProperty(
        name="Light",
        type=bpy.types.Object,
        poll=ui_callback(_poll_light),
        description="The light whose rays the glass bends (point, spot, sun or area, with its size)",
    )
    light_collection: bpy.props.PointerProperty(
        name="Light Collection",
        type=bpy.types.Collection,
        description="Several lights: every light in this collection, baked and summed (instead of Light)",
    )
    receiver: bpy.props.PointerProperty(
        name="Receiver",
        type=bpy.types.Object,
        poll=ui_callback(_poll_mesh),
        description="The mesh the caustic falls on; it is baked into its active UV map",
    )
    receiver_collection: bpy.props.PointerProperty(
        name="Receiver Collection",
        type=bpy.types.Collection,
        description="Several receivers (floor, wall, table top): every mesh in this collection, baked "
        "at once with one pass of rays, each into its own image <receiver>_caustics (instead of Receiver)",
    )

    # --- caustics: the paper's settings ---
    caustic_rays: bpy.props.IntProperty(
        name="Ray Grid",
        description=(
            "The light's ray grid is N x N rays over the glass (the paper's caustic-map resolution); "
            "neighbouring rays form the triplets whose A, B, C give the flux density (eq. 5-10)"
        ),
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
    light_samples: bpy.props.IntProperty(
        name="Light Samples",
        description=(
            "Samples per axis over a light with size (radius, area, a sun's angle), each baked and "
            "summed; 0: as many as the blur needs at the texel size"
        ),
        default=0,
        min=0,
        soft_max=16,
    )
    caustic_margin: bpy.props.IntProperty(
        name="Margin",
        description="Bake margin: texels the caustic is extended by beyond the receiver's UV islands",
        default=2,
        min=0,
        soft_max=64,
    )
    use_ior_override: bpy.props.BoolProperty(
        name="Override IOR",
        description="Use one IOR for all glass instead of the one its material gives",
        default=False,
    )
    ior: bpy.props.FloatProperty(
        name="IOR",
        description="Index of refraction of the glass (Snell's law at both interfaces)",
        default=1.5,
        min=0.01,
        soft_min=1.0,
        soft_max=3.0,
        precision=3,
    )
    use_absorption_override: bpy.props.BoolProperty(
        name="Absorption",
        description="Beer-Lambert absorption inside the glass, E = E0 exp(-Ka d) (the material's otherwise)",
        default=False,
    )
    absorption: bpy.props.FloatVectorProperty(
        name="Ka",
        description="Absorption coefficient Ka [1/m] for red, green and blue",
        size=3,
        default=(0.0, 0.0, 0.0),
        min=0.0,
        soft_max=10.0,
    )
    dispersion: bpy.props.BoolProperty(
        name="Dispersion",
        description=(
            "Trace red, green and blue with their own IOR (three passes): from the Abbe number, "
            "or from a three-valued caustic_ior custom property on the glass"
        ),
        default=False,
    )
    abbe_number: bpy.props.FloatProperty(
        name="Abbe Number",
        description=(
            "V = (n_d - 1) / (n_F - n_C): crown glass ~ 60, flint ~ 30, water ~ 56; lower spreads more"
        ),
        default=40.0,
        min=1.0,
        soft_max=100.0,
    )
    epsilon: bpy.props.FloatProperty(
        name="Epsilon (eq. 10)",
        description=(
            "Regulariser of eq. 10's E / (area + eps), relative to a ray cell's area on the light "
            "grid; it only bounds the per-ray density at a cusp (the texture is the exact flux per "
            "texel, which eps does not touch)"
        ),
        default=1e-6,
        min=0.0,
        soft_max=1e-2,
        precision=8,
    )
    energy_scale: bpy.props.FloatProperty(
        name="Energy Scale",
        description="Multiplies the baked irradiance (1 = physical: the light's power as Blender renders it)",
        default=1.0,
        min=0.0,
        soft_max=100.0,
    )
    caustic_backend: bpy.props.EnumProperty(
        name="Backend",
        description="Where the caustic bake runs",
        items=(
            ("PREFERENCES", "Preferences", "The backend chosen in the add-on preferences"),
            ("auto", "Automatic", "Blender's GPU module when it can draw, else moderngl, else numpy"),
            ("blender", "Blender GPU", "Blender's gpu module"),
            ("moderngl", "moderngl", "A headless OpenGL context (EGL)"),
            ("numpy", "NumPy", "The reference on the CPU"),
        ),
        default="PREFERENCES",
    )

    # --- caustics: results ---
    caustic_output: bpy.props.EnumProperty(
        name="Output",
        description="Where the baked float image goes",
        items=(
            ("PACK", "Packed", "A float image <receiver>_caustics packed into the .blend"),
            ("EXR", "EXR File", "An OpenEXR file at the EXR path (frame ranges always write files)"),
        ),
        default="PACK",
    )
    caustic_exr_path: bpy.props.StringProperty(
        name="EXR",
        description=(
            "OpenEXR file or folder for the irradiance [W/m^2] ('//' = next to the .blend); a folder "
            "gets <receiver>_caustics.exr, a frame range <receiver>_caustics.####.exr"
        ),
        default="//caustics/",
        subtype="FILE_PATH",
        options=PATH_OPTIONS,
    )
    add_to_material: bpy.props.BoolProperty(
        name="Add to Material",
        description=(
            "Extend the receiver's material: an Image Texture of the caustic added as light "
            "(Emission + Add Shader) in a frame 'Caustic Bake'; Remove Bake takes it out again"
        ),
        default=True,
    )
    caustic_last_result: bpy.props.StringProperty(
        name="Last Caustic Bake",
        description="Summary of the last caustic bake in this scene",
        default="",
    )

"""The viewport overlay of mean curvature (paper section 6.1): settings, draw handler, panels.

When ``scene.caustic_overlay.show`` is on, a ``POST_PIXEL`` draw handler of the 3D viewport
renders the visible mesh objects (evaluated: modifiers applied, world matrix, Blender's vertex
normals) through the region's view and window matrices at the region's size with
:class:`caustic_addon.gpu.passes.overlay.MeanCurvatureOverlay` on Blender's gpu host, and blends
the RGBA result over the view (straight alpha). It draws after Blender's own drawing, so it works
in every shading mode; it does not know the depth of what Blender drew, so a non-mesh object in
front of a mesh is covered by the overlay.

Uploaded meshes are cached per object (``session_uid``) until a depsgraph update says the object's
geometry or transform changed (or its world matrix or vertex count differs). The programs, targets,
cached meshes and the host are freed on unregister and when a file is loaded (``load_pre``); the
handlers are added at most once however often :func:`register` runs. ``gpu`` (and the add-on's
GPU package) is imported only when the overlay first draws.
"""

from __future__ import annotations

import sys

import bpy
import numpy as np
from bpy.app.handlers import persistent

from . import hooks
from .properties import ui_callback


def _toggled(self, context):
    if not self.show:
        _state.free()  # the targets of a 1080p view are ~100 MB of GPU memory
    _redraw_views()


def _redraw_views(self=None, context=None):
    wm = getattr(bpy.context, "window_manager", None)
    for window in getattr(wm, "windows", ()):
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


class CausticOverlaySettings(bpy.types.PropertyGroup):
    show: bpy.props.BoolProperty(
        name="Mean Curvature",
        description=(
            "Overlay the mean curvature of the visible meshes, estimated per pixel from normal-ray "
            "triplets (image space); silhouettes and occlusion edges are left out"
        ),
        default=False,
        update=ui_callback(_toggled),
        options=set(),
    )
    range_mode: bpy.props.EnumProperty(
        name="Range",
        description="What |H| the ends of the colour map stand for",
        items=(
            ("AUTO", "Automatic", "The 95th percentile of |H| over the valid pixels of each frame"),
            ("FIXED", "Fixed", "A fixed |H| (1/m), the same in every frame"),
        ),
        default="AUTO",
        update=ui_callback(_redraw_views),
    )
    range: bpy.props.FloatProperty(
        name="|H| Range",
        description="Mean curvature (1/m, signed by the normals) at the red (+) and blue (-) ends",
        default=1.0,
        min=1e-9,
        soft_min=1e-3,
        soft_max=1e3,
        precision=4,
        update=ui_callback(_redraw_views),
    )
    opacity: bpy.props.FloatProperty(
        name="Opacity",
        description="How much the overlay covers the view",
        default=0.85,
        min=0.0,
        max=1.0,
        subtype="FACTOR",
        update=ui_callback(_redraw_views),
    )


def draw_settings(layout, settings, header: bool = True):
    """The overlay's settings in ``layout`` (sidebar sub-panel and overlay popover)."""
    if header:
        layout.prop(settings, "show")
    col = layout.column()
    col.active = settings.show
    col.prop(settings, "range_mode")
    if settings.range_mode == "FIXED":
        col.prop(settings, "range")
    elif _state.last_range:
        col.label(text=f"Last frame: |H| range {_state.last_range:.4g} /m")
    col.prop(settings, "opacity")


class CAUSTIC_PT_curvature_overlay(bpy.types.Panel):
    bl_idname = "CAUSTIC_PT_curvature_overlay"
    bl_label = "Mean Curvature Overlay"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Caustics"
    bl_parent_id = "CAUSTIC_PT_curvature"

    def draw_header(self, context):
        settings = getattr(context.scene, "caustic_overlay", None)
        if settings is not None:
            self.layout.prop(settings, "show", text="")

    def draw(self, context):
        settings = getattr(context.scene, "caustic_overlay", None)
        if settings is None:
            self.layout.label(text="Overlay settings are missing", icon="ERROR")
            return
        draw_settings(self.layout, settings, header=False)


def draw_popover(self, context):
    """Appended to the viewport's Overlays popover (``VIEW3D_PT_overlay``)."""
    settings = getattr(context.scene, "caustic_overlay", None)
    if settings is None:
        return
    layout = self.layout
    layout.separator()
    layout.label(text="Caustics")
    draw_settings(layout, settings)


# --------------------------------------------------------------------------------------------
# drawing
# --------------------------------------------------------------------------------------------
class _State:
    """What the handler keeps between frames (GPU objects live here, nowhere else)."""

    def __init__(self):
        self.draw_handle = None
        self.host = None
        self.overlay = None
        self.cache = {}  # session_uid -> (OverlayMesh, signature)
        self.dirty = set()
        self.composite = None  # (shader, batch)
        self.error = None
        self.last_range = None

    def free(self):
        if self.overlay is not None:
            try:
                self.overlay.close()
            except Exception:  # a lost GPU context must not stop unregister or a file load
                pass
        self.overlay = None
        self.cache.clear()
        self.dirty.clear()
        self.composite = None
        self.host = None
        self.error = None
        self.last_range = None


_state = _State()


def _mesh_arrays(obj_eval):
    """World vertices (float64), unit vertex normals and triangles of an evaluated mesh object."""
    me = obj_eval.to_mesh()
    try:
        me.calc_loop_triangles()
        n, t = len(me.vertices), len(me.loop_triangles)
        co = np.empty(n * 3, np.float32)
        nr = np.empty(n * 3, np.float32)
        tri = np.empty(t * 3, np.int32)
        me.vertices.foreach_get("co", co)
        me.vertex_normals.foreach_get("vector", nr)
        me.loop_triangles.foreach_get("vertices", tri)
    finally:
        obj_eval.to_mesh_clear()
    m = np.array(obj_eval.matrix_world, dtype=np.float64)
    lin = m[:3, :3]
    v = co.reshape(-1, 3).astype(np.float64) @ lin.T + m[:3, 3]
    # normals go with the inverse transpose (the cofactor matrix keeps them outward under mirrors)
    cof = np.linalg.det(lin) * np.linalg.inv(lin).T if abs(np.linalg.det(lin)) > 0 else lin
    nrm = nr.reshape(-1, 3).astype(np.float64) @ cof.T
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
    return v, nrm, tri.reshape(-1, 3)


def _signature(obj_eval):
    return tuple(round(x, 12) for row in obj_eval.matrix_world for x in row)


def _overlay_meshes(overlay, objects, depsgraph):
    """Uploaded meshes of ``objects`` (from the cache where still valid); prunes the cache."""
    keep, out = set(), []
    for obj in objects:
        key = obj.original.session_uid
        obj_eval = obj.evaluated_get(depsgraph)
        sig = _signature(obj_eval)
        entry = _state.cache.get(key)
        if entry is not None and (key in _state.dirty or entry[1] != sig):
            overlay.free(entry[0])
            entry = None
        if entry is None:
            v, n, f = _mesh_arrays(obj_eval)
            if len(f) == 0:
                continue
            entry = (overlay.upload(v, n, f), sig)
            _state.cache[key] = entry
        _state.dirty.discard(key)
        keep.add(key)
        out.append(entry[0])
    for key in list(_state.cache):
        if key not in keep:
            overlay.free(_state.cache.pop(key)[0])
    return out


def _composite(texture):
    """Blend ``texture`` (straight alpha) over the whole currently bound framebuffer."""
    import gpu
    from gpu_extras.batch import batch_for_shader

    if _state.composite is None:
        shader = gpu.shader.from_builtin("IMAGE")
        quad = ((-1, -1), (1, -1), (1, 1), (-1, 1))
        uv = ((0, 0), (1, 0), (1, 1), (0, 1))
        batch = batch_for_shader(
            shader, "TRIS", {"pos": quad, "texCoord": uv}, indices=((0, 1, 2), (2, 3, 0))
        )
        _state.composite = (shader, batch)
    shader, batch = _state.composite
    from mathutils import Matrix

    with gpu.matrix.push_pop(), gpu.matrix.push_pop_projection():
        gpu.matrix.load_identity()
        gpu.matrix.load_projection_matrix(Matrix.Identity(4))
        gpu.state.blend_set("ALPHA")
        gpu.state.depth_test_set("NONE")
        try:
            shader.uniform_sampler("image", texture.native)
            batch.draw(shader)
        finally:
            gpu.state.blend_set("NONE")


def draw_overlay(depsgraph, objects, view_matrix, projection_matrix, width, height, settings=None):
    """Render the overlay of ``objects`` (mesh objects) and blend it over the bound framebuffer.

    The draw handler calls this with the region's matrices and size; tests call it inside an
    offscreen buffer's ``bind()``. ``settings``: a :class:`CausticOverlaySettings` (or anything
    with ``range_mode``, ``range``, ``opacity``). Returns the |H| range used.
    """
    import gpu

    from ..gpu.host import get_host
    from ..gpu.passes.overlay import MeanCurvatureOverlay

    viewport = gpu.state.viewport_get()  # the passes bind their own framebuffers and viewports
    if _state.host is None:
        _state.host = get_host("blender", warm_up=False)
    if _state.overlay is None:
        _state.overlay = MeanCurvatureOverlay(_state.host, keep_h=False)
    ov = _state.overlay
    mode = getattr(settings, "range_mode", "AUTO")
    ov.opacity = float(getattr(settings, "opacity", 0.85))
    meshes = _overlay_meshes(ov, [o for o in objects if o.type == "MESH"], depsgraph)
    try:
        tex = ov.render(
            meshes,
            np.array(view_matrix, dtype=np.float64),
            np.array(projection_matrix, dtype=np.float64),
            int(width),
            int(height),
            h_range=None if mode == "AUTO" else float(settings.range),
        )
    finally:
        gpu.state.viewport_set(*viewport)
    _composite(tex)
    return ov.last_range


def _draw_callback():
    context = bpy.context
    scene = context.scene
    settings = getattr(scene, "caustic_overlay", None) if scene is not None else None
    if settings is None or not settings.show:
        return
    region, rv3d, space = context.region, context.region_data, context.space_data
    if region is None or rv3d is None or space is None:
        return
    if not getattr(space.overlay, "show_overlays", True):
        return
    candidates = getattr(context, "visible_objects", None)
    if candidates is None:
        candidates = context.view_layer.objects
    objects = [o for o in candidates if o.type == "MESH" and o.visible_get(viewport=space)]
    try:
        rng = draw_overlay(
            context.evaluated_depsgraph_get(),
            objects,
            rv3d.view_matrix,
            rv3d.window_matrix,
            region.width,
            region.height,
            settings,
        )
    except Exception as exc:  # report once, not at every redraw
        msg = f"{type(exc).__name__}: {exc}"
        if msg != _state.error:
            _state.error = msg
            print(f"caustic_addon: curvature overlay failed: {msg}", file=sys.stderr)
        return
    _state.error = None
    _state.last_range = rng  # shown in the panels (no ID writes while drawing)


@persistent
def _on_depsgraph_update(scene, depsgraph):
    if not _state.cache:
        return
    for update in depsgraph.updates:
        idb = update.id
        if isinstance(idb, bpy.types.Object) and (update.is_updated_geometry or update.is_updated_transform):
            _state.dirty.add(idb.original.session_uid)


@persistent
def _on_load_pre(*_args):
    _state.free()


# --------------------------------------------------------------------------------------------
# register
# --------------------------------------------------------------------------------------------
_classes = (CausticOverlaySettings, CAUSTIC_PT_curvature_overlay)


def _app_handlers():
    return (("load_pre", _on_load_pre), ("depsgraph_update_post", _on_depsgraph_update))


def register():
    unregister()  # registering twice leaves one of everything
    for cls in _classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.caustic_overlay = bpy.props.PointerProperty(type=CausticOverlaySettings)
    _state.draw_handle = hooks.add(_draw_callback, "POST_PIXEL", draw_popover, _app_handlers())


def unregister():
    _state.draw_handle = hooks.remove(_state.draw_handle, draw_popover, _app_handlers())
    _state.free()
    if hasattr(bpy.types.Scene, "caustic_overlay"):
        del bpy.types.Scene.caustic_overlay
    for cls in reversed(_classes):
        if getattr(cls, "is_registered", False):
            bpy.utils.unregister_class(cls)

"""Live caustic preview in the 3D viewport (issue 7): its settings, panel, popover, operator and handlers.

The engine (roles, change tracking, incremental extraction, the passes, the receiver's drawing) is
:mod:`caustic_addon.blender.live_preview`; this module registers what Blender calls: the
``POST_VIEW`` draw handler of the 3D viewport (Solid and Material Preview shading), the
``depsgraph_update_post`` and ``frame_change_post`` handlers that mark roles dirty, and ``load_pre``,
which frees the GPU resources (as do toggle-off and unregister).
"""

from __future__ import annotations

import sys

import bpy
from bpy.app.handlers import persistent

from ..blender import live_preview
from . import hooks
from .properties import ui_callback


def _toggled(self, context):
    if not self.show:
        live_preview.state.free()
    else:
        live_preview.state.dirty = True
    _redraw_views()


def _changed(self, context):
    live_preview.state.dirty = True
    _redraw_views()


def _redraw_views(self=None, context=None):
    wm = getattr(bpy.context, "window_manager", None)
    for window in getattr(wm, "windows", ()):
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


class CausticPreviewSettings(bpy.types.PropertyGroup):
    show: bpy.props.BoolProperty(
        name="Live Caustics",
        description=(
            "Show the caustic on the receiver in the viewport, re-run on the GPU whenever the glass, "
            "the light or the receiver changes (Solid and Material Preview shading)"
        ),
        default=False,
        update=ui_callback(_toggled),
        options=set(),
    )
    rays: bpy.props.IntProperty(
        name="Preview Ray Grid",
        description="Rays per side of the preview's ray grid (the bake's is usually larger)",
        default=128,
        min=8,
        max=2048,
        soft_max=512,
        update=ui_callback(_changed),
    )
    size: bpy.props.IntProperty(
        name="Preview Texture",
        description="Texels per side of the preview's caustic texture",
        default=128,
        min=8,
        max=4096,
        soft_max=1024,
        update=ui_callback(_changed),
    )
    exposure: bpy.props.FloatProperty(
        name="Exposure",
        description="Brightness of the preview in stops (the caustic is shown as rho E / pi x 2^exposure)",
        default=0.0,
        soft_min=-10.0,
        soft_max=10.0,
        update=ui_callback(_redraw_views),
    )


def draw_settings(layout, settings, header: bool = True):
    """The preview's settings in ``layout`` (sidebar sub-panel and overlay popover)."""
    if header:
        layout.prop(settings, "show")
    col = layout.column()
    col.active = settings.show
    col.prop(settings, "rays")
    col.prop(settings, "size")
    col.prop(settings, "exposure")
    if settings.show and live_preview.state.message:
        col.label(text=live_preview.state.message, icon="ERROR")
    elif settings.show and live_preview.state.last_ms is not None:
        col.label(text=f"Last update: {live_preview.state.last_ms:.1f} ms (CPU side)")
    if settings.show and live_preview.state.note and not live_preview.state.message:
        col.label(text=live_preview.state.note, icon="INFO")
    col.operator("caustic.bake_from_preview", icon="LIGHT_SUN")


class CAUSTIC_PT_caustics_preview(bpy.types.Panel):
    bl_idname = "CAUSTIC_PT_caustics_preview"
    bl_label = "Live Preview"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Caustics"
    bl_parent_id = "CAUSTIC_PT_caustics"

    def draw_header(self, context):
        settings = getattr(context.scene, "caustic_preview", None)
        if settings is not None:
            self.layout.prop(settings, "show", text="")

    def draw(self, context):
        settings = getattr(context.scene, "caustic_preview", None)
        if settings is None:
            self.layout.label(text="Preview settings are missing", icon="ERROR")
            return
        draw_settings(self.layout, settings, header=False)


def draw_popover(self, context):
    """Appended to the viewport's Overlays popover (``VIEW3D_PT_overlay``)."""
    settings = getattr(context.scene, "caustic_preview", None)
    if settings is None:
        return
    layout = self.layout
    layout.separator()
    layout.label(text="Caustic Preview")
    layout.prop(settings, "show")
    row = layout.row()
    row.active = settings.show
    row.prop(settings, "exposure")


class CAUSTIC_OT_bake_from_preview(bpy.types.Operator):
    """Bake the caustic the preview shows: its roles, the scene's caustic settings and the preview's
    ray grid and texture size (or the bake's own, with Bake Resolution)"""

    bl_idname = "caustic.bake_from_preview"
    bl_label = "Bake Preview"
    bl_options = {"REGISTER", "UNDO"}

    use_bake_resolution: bpy.props.BoolProperty(
        name="Bake Resolution",
        description="Use the bake's ray grid and texture size instead of the preview's",
        default=False,
    )

    @classmethod
    def poll(cls, context):
        scene = context.scene
        if scene is None or getattr(scene, "caustic_preview", None) is None:
            return False
        if context.mode != "OBJECT":
            cls.poll_message_set("Caustics can be baked in Object Mode only")
            return False
        return True

    def execute(self, context):
        from ..blender import caustic_bake, imageio
        from ..core.scene import SceneError
        from . import preferences

        scene = context.scene
        settings, pv = scene.caustic, scene.caustic_preview
        try:
            roles = live_preview.preview_roles(context, settings)
            pinned = (settings.glass, settings.glass_collection, settings.light, settings.receiver)
            # the artist bake resolves the fields (and the selection): give it the preview's roles
            if settings.glass_collection is None:
                settings.glass = roles.glass[0]
            settings.light, settings.receiver = roles.light, roles.receiver
            rays, size = (0, 0) if self.use_bake_resolution else (pv.rays, pv.size)
            try:
                info = caustic_bake.bake(context, settings, preferences.get(context), rays=rays, size=size)
            except BaseException:
                settings.glass, settings.glass_collection, settings.light, settings.receiver = pinned
                raise
        except (SceneError, imageio.ImageIOError) as exc:
            caustic_bake.set_status(scene, "ERROR", str(exc))
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        caustic_bake.set_status(scene, "INFO", info.summary())
        self.report({"INFO"}, info.summary())
        return {"FINISHED"}


@persistent
def _preview_depsgraph_update(scene, depsgraph):
    live_preview.mark_updates(depsgraph.updates)


@persistent
def _preview_frame_change(scene, depsgraph=None):
    live_preview.frame_changed()


@persistent
def _preview_load_pre(*_args):
    live_preview.state.free()


def _draw_callback():
    context = bpy.context
    scene = context.scene
    settings = getattr(scene, "caustic_preview", None) if scene is not None else None
    if settings is None or not settings.show:
        if (
            live_preview.state.holds_gpu()
        ):  # toggled off where no update callback ran (and on any scene switch)
            live_preview.state.free()
        return
    region, rv3d, space = context.region, context.region_data, context.space_data
    if region is None or rv3d is None or space is None:
        return
    if space.shading.type not in ("SOLID", "MATERIAL"):
        return
    if not getattr(space.overlay, "show_overlays", True):
        return
    from ..core.scene import SceneError

    try:
        inputs = live_preview.preview_inputs(context, scene)
        live_preview.draw_preview(
            context.evaluated_depsgraph_get(), inputs, rv3d.view_matrix, rv3d.window_matrix
        )
    except SceneError as exc:
        live_preview.state.message = str(exc)
        live_preview.state.ready = False
        return
    except Exception as exc:  # report once, not at every redraw
        msg = f"{type(exc).__name__}: {exc}"
        if msg != live_preview.state.error:
            live_preview.state.error = msg
            print(f"caustic_addon: caustic preview failed: {msg}", file=sys.stderr)
        live_preview.state.message = msg
        return
    live_preview.state.error = None


# --------------------------------------------------------------------------------------------
# register
# --------------------------------------------------------------------------------------------
_classes = (CausticPreviewSettings, CAUSTIC_PT_caustics_preview, CAUSTIC_OT_bake_from_preview)
_APP_HANDLERS = (
    ("load_pre", "_preview_load_pre"),
    ("depsgraph_update_post", "_preview_depsgraph_update"),
    ("frame_change_post", "_preview_frame_change"),
)


def _app_handlers():
    return tuple((list_name, globals()[fn_name]) for list_name, fn_name in _APP_HANDLERS)


def register():
    unregister()  # registering twice leaves one of everything
    for cls in _classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.caustic_preview = bpy.props.PointerProperty(type=CausticPreviewSettings)
    live_preview.state.draw_handle = hooks.add(_draw_callback, "POST_VIEW", draw_popover, _app_handlers())


def unregister():
    live_preview.state.draw_handle = hooks.remove(
        live_preview.state.draw_handle, draw_popover, _app_handlers()
    )
    live_preview.state.free()
    if hasattr(bpy.types.Scene, "caustic_preview"):
        del bpy.types.Scene.caustic_preview
    for cls in reversed(_classes):
        if getattr(cls, "is_registered", False):
            bpy.utils.unregister_class(cls)

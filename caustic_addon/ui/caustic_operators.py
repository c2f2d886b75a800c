"""Caustic operators: roles from the selection, bake (one frame or a range), remove, glass shadow.

Each is a thin wrapper around ``caustic_bake``; every failure is one sentence in the report and in
the panel (kept in memory, not in the file), and leaves the .blend as it was.
"""

import bpy

from ..blender import caustic_bake
from . import preferences


def _settings(context):
    return getattr(context.scene, "caustic", None)


def _object_mode(cls, context):
    if context.scene is None or _settings(context) is None:
        return False
    if context.mode != "OBJECT":
        cls.poll_message_set("Caustics can be baked in Object Mode only")
        return False
    return True


def _fail(op, context, exc):
    text = str(exc)
    caustic_bake.set_status(context.scene, "ERROR", text)
    op.report({"ERROR"}, text)
    return {"CANCELLED"}


def _errors():
    from ..blender import imageio
    from ..core.scene import SceneError

    return (SceneError, imageio.ImageIOError)


class CAUSTIC_OT_roles_from_selection(bpy.types.Operator):
    """Fill Glass, Light and Receiver from the selection: selected glass meshes, the selected light,
    the active (or other selected) mesh as receiver"""

    bl_idname = "caustic.roles_from_selection"
    bl_label = "Use Selection"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _object_mode(cls, context)

    def execute(self, context):
        from ..blender import extract

        settings = _settings(context)
        try:
            roles = extract.roles_from_selection(context)
            caustic_bake.check_roles(roles, context.scene)
            if len(roles.glass) > 1 and settings.glass_collection is None:
                caustic_bake.store_roles(settings, roles)  # raises with the advice
            if settings.glass_collection is not None and len(roles.glass) == 1:
                settings.glass_collection = None  # the selection names one glass: use it
            caustic_bake.store_roles(settings, roles)
        except _errors() as exc:
            return _fail(self, context, exc)
        names = roles.names()
        text = f"Glass {', '.join(names['glass'])}, light {names['light']}, receiver {names['receiver']}"
        caustic_bake.set_status(context.scene, "INFO", text)
        self.report({"INFO"}, text)
        return {"FINISHED"}


class CAUSTIC_OT_bake_caustics(bpy.types.Operator):
    """Bake the caustic that the light casts through the glass onto the receiver, into a float image
    named after it (irradiance in W/m^2 in its UV space), and add it to the receiver's material"""

    bl_idname = "caustic.bake_caustics"
    bl_label = "Bake Caustics"
    bl_options = {"REGISTER", "UNDO"}

    rays: bpy.props.IntProperty(
        name="Rays", description="Ray grid is Rays x Rays (0: the scene setting)", min=0
    )
    size: bpy.props.IntProperty(name="Size", description="Image is Size x Size (0: the scene setting)", min=0)

    @classmethod
    def poll(cls, context):
        return _object_mode(cls, context)

    def execute(self, context):
        settings = _settings(context)
        try:
            info = caustic_bake.bake(
                context, settings, preferences.get(context), rays=self.rays, size=self.size
            )
        except _errors() as exc:
            return _fail(self, context, exc)
        settings.caustic_last_result = "\n".join(info.lines())
        summary = info.summary()
        # a GPU bake that says its image may be wrong (extra['warning']) is reported as a warning
        level = "WARNING" if info.warning() else "INFO"
        caustic_bake.set_status(context.scene, level, summary)
        self.report({level}, summary)
        return {"FINISHED"}


class CAUSTIC_OT_bake_caustics_frames(bpy.types.Operator):
    """Bake every frame of the scene's frame range into an EXR sequence <receiver>_caustics.####.exr
    (animated glass, lights or water); Esc stops after the current frame and keeps what is done"""

    bl_idname = "caustic.bake_caustics_frames"
    bl_label = "Bake Frame Range"
    bl_options = {"REGISTER", "UNDO"}

    frame_start: bpy.props.IntProperty(name="Start", description="First frame (-1: the scene's)", default=-1)
    frame_end: bpy.props.IntProperty(name="End", description="Last frame (-1: the scene's)", default=-1)

    _job = None
    _timer = None

    @classmethod
    def poll(cls, context):
        return _object_mode(cls, context)

    def _make_job(self, context):
        return caustic_bake.FrameBake(
            context,
            _settings(context),
            preferences.get(context),
            None if self.frame_start < 0 else self.frame_start,
            None if self.frame_end < 0 else self.frame_end,
        )

    def _done(self, context, job):
        summary = job.summary()
        _settings(context).caustic_last_result = summary
        caustic_bake.set_status(context.scene, "INFO", summary)
        self.report({"INFO"}, summary)
        return {"FINISHED"} if job.done else {"CANCELLED"}

    def execute(self, context):
        """Without a window (scripts, --background): all frames in one go."""
        try:
            job = self._make_job(context)
            while job.step():
                pass
        except _errors() as exc:
            return _fail(self, context, exc)
        return self._done(context, job)

    def invoke(self, context, event):
        if context.window is None:
            return self.execute(context)
        try:
            self._job = self._make_job(context)
        except _errors() as exc:
            return _fail(self, context, exc)
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.05, window=context.window)
        wm.progress_begin(0, len(self._job.frames))
        wm.modal_handler_add(self)
        self._status(context)
        return {"RUNNING_MODAL"}

    def _status(self, context):
        job = self._job
        text = (
            f"Baking caustics: frame {len(job.done) + 1} of {len(job.frames)} "
            f"({job.frames[min(len(job.done), len(job.frames) - 1)]}), Esc to stop"
        )
        if context.workspace is not None:
            context.workspace.status_text_set(text)

    def _end(self, context):
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)

    def modal(self, context, event):
        job = self._job
        if event.type == "ESC":
            job.cancel()
            self._end(context)
            return self._done(context, job)
        if event.type != "TIMER" or event.time_since_last is None:
            return {"PASS_THROUGH"}
        try:
            more = job.step()
        except _errors() as exc:
            job.cancel()
            self._end(context)
            return _fail(self, context, exc)
        context.window_manager.progress_update(len(job.done))
        if not more:
            self._end(context)
            return self._done(context, job)
        self._status(context)
        return {"RUNNING_MODAL"}

    def cancel(self, context):
        if self._job is not None:
            self._job.cancel()
        self._end(context)


class CAUSTIC_OT_remove_bake(bpy.types.Operator):
    """Take the caustic out of the receiver's material (restoring it as it was) and delete its image"""

    bl_idname = "caustic.remove_bake"
    bl_label = "Remove Bake"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _object_mode(cls, context)

    def execute(self, context):
        settings = _settings(context)
        receivers = caustic_bake.receiver_objects(settings)
        receiver = settings.receiver or context.active_object
        if not receivers:
            if receiver is None or receiver.type != "MESH":
                return _fail(
                    self, context, ValueError("No receiver set: pick the mesh whose bake to remove.")
                )
            receivers = [receiver]
        removed = [r for r in receivers if caustic_bake.remove_bake(r)]
        names = ", ".join(f"'{r.name}'" for r in (removed or receivers))
        if not removed:
            self.report(
                {"INFO"}, f"{names} {'has' if len(receivers) == 1 else 'have'} no caustic bake to remove."
            )
            return {"CANCELLED"}
        settings.caustic_last_result = ""
        text = f"Removed the caustic bake of {names}"
        caustic_bake.set_status(context.scene, "INFO", text)
        self.report({"INFO"}, text)
        return {"FINISHED"}


class CAUSTIC_OT_glass_shadow_toggle(bpy.types.Operator):
    """Make the glass cast no shadow (Object > Visibility > Ray Visibility > Shadow off), or cast one
    again. With the shadow the render is physical: the bake adds back the light the glass bent"""

    bl_idname = "caustic.glass_shadow_toggle"
    bl_label = "Toggle Glass Shadow"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _object_mode(cls, context)

    def execute(self, context):
        glass = caustic_bake.glass_objects(_settings(context))
        if not glass:
            glass = [o for o in context.selected_objects if o.type == "MESH"]
        if not glass:
            return _fail(self, context, ValueError("No glass set: pick the glass whose shadow to toggle."))
        cast = not all(g.visible_shadow for g in glass)
        caustic_bake.set_glass_shadow(glass, cast)
        self.report(
            {"INFO"}, f"Glass {'casts' if cast else 'casts no'} shadow: {', '.join(g.name for g in glass)}"
        )
        return {"FINISHED"}


class CAUSTIC_OT_settings_from_preferences(bpy.types.Operator):
    """Set this scene's ray grid, texture size, margin and output to the add-on preferences' defaults"""

    bl_idname = "caustic.settings_from_preferences"
    bl_label = "Load Preference Defaults"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _settings(context) is not None

    def execute(self, context):
        prefs = preferences.get(context)
        if prefs is None:
            self.report({"ERROR"}, "The add-on is not enabled in the Preferences, so it has no defaults.")
            return {"CANCELLED"}
        preferences.apply_defaults(_settings(context), prefs)
        return {"FINISHED"}


CLASSES = (
    CAUSTIC_OT_roles_from_selection,
    CAUSTIC_OT_bake_caustics,
    CAUSTIC_OT_bake_caustics_frames,
    CAUSTIC_OT_remove_bake,
    CAUSTIC_OT_glass_shadow_toggle,
    CAUSTIC_OT_settings_from_preferences,
)

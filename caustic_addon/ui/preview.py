"""Live caustic preview in the 3D viewport (issue 7): the bake's GPU passes, re-run on change.

When ``scene.caustic_preview.show`` is on, a ``POST_VIEW`` draw handler of the 3D viewport

1. re-runs :class:`~caustic_addon.gpu.passes.caustics.CausticPasses` on Blender's gpu host (the
   current GL context) when something relevant changed, at the preview's own ray grid and texture
   size: the same shaders and units as a bake (W/m^2 per texel of the receiver's active UV map),
   and the passes read nothing back to the CPU (``set_scene``, run only when a role changed,
   reads back the glass's depth complexity from the light: a small max-reduced image);
2. draws the receiver (evaluated mesh, world matrix) with that texture sampled by its UVs, depth
   tested against what the viewport drew (a tiny depth bias so it wins against the receiver itself),
   added to the framebuffer (``ADDITIVE_PREMULT``, alpha 0: the view's alpha is left as it was).
   It draws in Solid and Material Preview shading (not Wireframe, not Rendered).

**Units on screen.** A diffuse receiver of albedo rho under irradiance E has radiance rho E / pi
(what Cycles and EEVEE render, and the Emission strength a bake adds to the material,
``blender_bake.emission_strength``); the preview adds ``E * rho / pi * energy_scale * 2**exposure``
(linear, scene-referred) to the viewport's colour: rho is the receiver's first material's Principled
Base Color (mean), or 0.8.

**Work only on change.** A ``depsgraph_update_post`` handler marks a role dirty when an update names
the glass, the light or the receiver object, its data (mesh, light) or one of its materials;
``frame_change_post`` does so when a role's world matrix or light data changed with the frame, or
when the role is animated in a way a matrix does not show (animation data on the data or the
materials, modifiers, shape keys). A changed role, preview setting or bake setting (IOR, absorption,
dispersion, epsilon) is noticed at the next draw from a cheap signature; only dirty roles are read
from Blender again (the others are cached), then the passes re-run. Otherwise a draw only draws.

**Roles** are the Caustics panel's fields; empty fields are taken from the selection when the
preview first resolves them and then kept (pinned), so selecting the light to drag it does not
change what is previewed. The GPU resources (passes, receiver batch, shader) are kept between
updates (the passes are remade only when the ray grid, texture size or supersampling change) and
freed on toggle-off, unregister and file load (``load_pre``). ``gpu`` is imported only when drawing.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import bpy
import numpy as np
from bpy.app.handlers import persistent

from . import hooks
from .properties import ui_callback

#: Depth bias (NDC z, times w) that lets the caustic win the depth test against the receiver itself.
DEPTH_BIAS = 4e-6


def _toggled(self, context):
    if not self.show:
        _state.free()
    else:
        _state.dirty = True
    _redraw_views()


def _changed(self, context):
    _state.dirty = True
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
    supersample: bpy.props.IntProperty(
        name="Supersampling",
        description="Coverage samples per texel side where the passes deposit (the bake uses 4)",
        default=4,
        min=1,
        max=8,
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
    col.prop(settings, "supersample")
    col.prop(settings, "exposure")
    if settings.show and _state.message:
        col.label(text=_state.message, icon="ERROR")
    elif settings.show and _state.last_ms is not None:
        col.label(text=f"Last update: {_state.last_ms:.1f} ms (CPU side)")
    if settings.show and _state.note and not _state.message:
        col.label(text=_state.note, icon="INFO")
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
        from .. import blender_bake, imageio
        from ..core.scene import SceneError
        from . import preferences

        scene = context.scene
        settings, pv = scene.caustic, scene.caustic_preview
        try:
            roles = preview_roles(context, settings)
            pinned = (settings.glass, settings.glass_collection, settings.light, settings.receiver)
            # the artist bake resolves the fields (and the selection): give it the preview's roles
            if settings.glass_collection is None:
                settings.glass = roles.glass[0]
            settings.light, settings.receiver = roles.light, roles.receiver
            rays, size = (0, 0) if self.use_bake_resolution else (pv.rays, pv.size)
            try:
                info = blender_bake.bake(context, settings, preferences.get(context), rays=rays, size=size)
            except BaseException:
                settings.glass, settings.glass_collection, settings.light, settings.receiver = pinned
                raise
        except (SceneError, imageio.ImageIOError) as exc:
            blender_bake.set_status(scene, "ERROR", str(exc))
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        blender_bake.set_status(scene, "INFO", info.summary())
        self.report({"INFO"}, info.summary())
        return {"FINISHED"}


# --------------------------------------------------------------------------------------------
# state and change tracking
# --------------------------------------------------------------------------------------------
ROLES = ("glass", "light", "receiver")


class _State:
    """What the handlers keep between frames (GPU objects live here, nowhere else)."""

    def __init__(self):
        self.draw_handle = None
        self.host = None
        self.passes = None
        self.passes_key = None
        self.shader = None
        self.batch = None  # receiver (GPUBatch), drawn with the caustic texture
        self.albedo = 0.8
        self.pinned = None  # Roles kept from the selection
        self.roles = None  # the roles the passes last ran with
        self.ids = {}  # as_pointer() of role objects, their data and materials -> role
        self.cache = {}  # role -> extracted Glass list / Light / Receiver
        self.dirty = True
        self.dirty_roles = set(ROLES)
        self.signature = None  # (roles, settings) the passes last ran with
        self.frame_sig = None
        self.ready = False  # the passes hold a caustic for the current signature
        self.message = None  # why nothing is shown (one sentence), for the panel
        self.note = None  # what the panel should know about what is shown
        self.error = None
        self.last_ms = None
        self.updates = 0  # how many times the passes ran (tests, bench)
        self.timings = {}

    def free(self):
        if self.passes is not None:
            try:
                self.passes.release()
            except Exception:  # a lost GPU context must not stop unregister or a file load
                pass
        self.passes = None
        self.passes_key = None
        self.shader = None
        self.batch = None
        self.host = None
        self.pinned = None
        self.roles = None
        self.ids = {}
        self.cache = {}
        self.dirty = True
        self.dirty_roles = set(ROLES)
        self.signature = None
        self.frame_sig = None
        self.ready = False
        self.message = None
        self.note = None
        self.error = None
        self.last_ms = None

    def holds_gpu(self) -> bool:
        return self.passes is not None or self.batch is not None or self.shader is not None


_state = _State()


def _alive(obj) -> bool:
    try:
        obj.name  # noqa: B018 (a removed ID raises ReferenceError)
    except (ReferenceError, AttributeError):
        return False
    return True


def preview_roles(context, settings):
    """The preview's roles: the panel's fields, empty ones from the pinned roles, else resolved from
    the selection (then pinned). Raises SceneError with one sentence."""
    from .. import blender_bake

    pinned = _state.pinned
    if pinned is not None and not all(_alive(o) for o in [*pinned.glass, pinned.light, pinned.receiver]):
        pinned = _state.pinned = None
    glass = blender_bake.glass_objects(settings) or (pinned.glass if pinned else [])
    light = settings.light or (pinned.light if pinned else None)
    receiver = settings.receiver or (pinned.receiver if pinned else None)
    if not glass or light is None or receiver is None:
        roles = blender_bake.resolve_roles(context, settings)
        _state.pinned = roles
        return roles
    roles = blender_bake.Roles(list(glass), light, receiver)
    blender_bake.check_roles(roles, context.scene)
    return roles


def _role_ids(roles) -> dict:
    ids = {}
    for role, objs in (("glass", roles.glass), ("light", [roles.light]), ("receiver", [roles.receiver])):
        for obj in objs:
            ids[obj.as_pointer()] = role
            if obj.data is not None:
                ids[obj.data.as_pointer()] = role
            for slot in getattr(obj, "material_slots", ()):
                if slot.material is not None:
                    ids[slot.material.as_pointer()] = role
    return ids


def _settings_signature(roles, eff, pv) -> tuple:
    return (
        tuple(o.as_pointer() for o in roles.glass),
        roles.light.as_pointer(),
        roles.receiver.as_pointer(),
        eff.ior,
        eff.absorption,
        eff.dispersion,
        eff.abbe,
        eff.epsilon,
        int(pv.rays),
        int(pv.size),
        int(pv.supersample),
    )


def mark_updates(updates) -> set:
    """Mark the roles that ``updates`` (depsgraph updates) name dirty; returns them."""
    hit = set()
    if not _state.ids:
        return hit
    for update in updates:
        idb = update.id
        key = getattr(idb, "original", idb)
        try:
            role = _state.ids.get(key.as_pointer())
        except ReferenceError:
            continue
        if role is not None:
            hit.add(role)
    if hit:
        _state.dirty_roles |= hit
        _state.dirty = True
    return hit


def _frame_signature(roles) -> tuple:
    """World matrices and light data of the roles, and whether any is animated beyond them."""
    sig = []
    for obj in [*roles.glass, roles.light, roles.receiver]:
        sig.append(tuple(round(x, 9) for row in obj.matrix_world for x in row))
        data = obj.data
        if obj.type == "LIGHT":
            sig.append((data.type, data.energy, tuple(data.color), getattr(data, "spot_size", 0.0)))
            continue
        mats = [s.material for s in obj.material_slots if s.material is not None]
        keys = getattr(data, "shape_keys", None)
        animated = (
            len(obj.modifiers) > 0
            or getattr(data, "animation_data", None) is not None
            or (keys is not None and keys.animation_data is not None)
            or any(m.animation_data is not None or (m.node_tree and m.node_tree.animation_data) for m in mats)
        )
        sig.append(animated)
    return tuple(sig)


@persistent
def _preview_depsgraph_update(scene, depsgraph):
    mark_updates(depsgraph.updates)


@persistent
def _preview_frame_change(scene, depsgraph=None):
    roles = _state.roles
    if roles is None or _state.signature is None:
        return
    try:
        sig = _frame_signature(roles)
    except ReferenceError:
        _state.dirty = True
        return
    if sig != _state.frame_sig or any(x is True for x in sig):
        _state.frame_sig = sig
        _state.dirty = True
        _state.dirty_roles |= set(ROLES)


@persistent
def _preview_load_pre(*_args):
    _state.free()


# --------------------------------------------------------------------------------------------
# the passes (no read-back) and the drawing
# --------------------------------------------------------------------------------------------
def _plan(eff, glasses):
    dispersive = eff.dispersion and any(g.dispersive for g in glasses)
    if dispersive:
        return [(0, (1.0, 0, 0)), (1, (0, 1.0, 0)), (2, (0, 0, 1.0))]
    return [(1, (1.0, 1.0, 1.0))]


def _extract(roles, eff, depsgraph):
    """The CausticScene of ``roles``, re-reading only the dirty roles from Blender."""
    from .. import blender_bake, blender_scene
    from ..core.scene import CausticScene

    c, dirty = _state.cache, _state.dirty_roles
    if "glass" in dirty or "glass" not in c:
        glasses = [blender_scene.read_glass(g, depsgraph) for g in roles.glass]
        blender_bake.apply_overrides(CausticScene(glasses=glasses, light=None, receiver=None), eff)
        c["glass"] = glasses
    if "light" in dirty or "light" not in c:
        c["light"] = blender_scene.read_light(roles.light, depsgraph)
    if "receiver" in dirty or "receiver" not in c:
        c["receiver"] = blender_scene.read_receiver(roles.receiver, depsgraph)
        c.pop("receiver_draw", None)
    return CausticScene(glasses=c["glass"], light=c["light"], receiver=c["receiver"])


def _albedo(receiver_obj) -> float:
    from .. import blender_bake

    for slot in receiver_obj.material_slots:
        if slot.material is not None:
            if slot.material.node_tree is None:
                return float(np.mean(slot.material.diffuse_color[:3]))
            return blender_bake._albedo(slot.material)
    return 0.8


def update_preview(depsgraph, roles, eff, pv, force: bool = False) -> bool:
    """Re-run the passes if anything relevant changed (or ``force``); True when they ran.

    Draws into the passes' own framebuffers on Blender's gpu host; reads nothing back.
    """
    from ..core.scene import SceneError
    from ..gpu.host import get_host
    from ..gpu.passes.caustics import CausticPasses, supported

    sig = _settings_signature(roles, eff, pv)
    if sig != _state.signature:
        _state.dirty, _state.dirty_roles = True, set(ROLES)
        _state.cache = {}
    if not (_state.dirty or force):
        return False
    t0 = time.perf_counter()
    if _state.host is None:
        _state.host = get_host("blender", warm_up=False)
    key = (int(pv.rays), int(pv.size), int(pv.supersample))
    if _state.passes is None or _state.passes_key != key:
        if _state.passes is not None:
            _state.passes.release()
        _state.passes = None
        _state.passes = CausticPasses(_state.host, *key)
        _state.passes_key = key
    _state.roles = roles
    _state.ids = _role_ids(roles)
    _state.signature = sig
    _state.ready = False
    try:
        # the light's ray-grid fluxes depend on the light and the glass only (not on the receiver)
        keep_emitted = _state.dirty_roles == {"receiver"} and _state.passes.geometry is not None
        cs = _extract(roles, eff, depsgraph)
        _state.dirty_roles = set()
        _state.dirty = False
        sc = cs.localized()
        why = supported(sc)
        if why is not None:
            raise SceneError(f"The live preview needs a flat receiver with an affine UV map ({why}).")
        t1 = time.perf_counter()
        p = _state.passes
        p.set_scene(sc, emitted=p.emitted if keep_emitted else None)
        t2 = time.perf_counter()
        p.run(passes=_plan(eff, sc.glasses))  # the bake's passes, in its order (no read-back)
        depth = int(getattr(p, "depth_complexity", 0) or 0)
        _state.note = (
            f"Rays cross up to {depth} glass surfaces here: the bake may use numpy and differ a little."
            if depth > 2
            else None
        )
        t3 = time.perf_counter()
    except SceneError as exc:
        _state.message = str(exc)
        raise
    _state.albedo = _albedo(roles.receiver)
    _state.frame_sig = _frame_signature(roles)
    _state.ready = True
    _state.message = None
    _state.updates += 1
    _state.timings = {"extract": t1 - t0, "upload": t2 - t1, "passes": t3 - t2}
    return True


_VERT = """
void main()
{
  v_uv = uv;
  gl_Position = mvp * vec4(pos, 1.0);
  gl_Position.z -= params.y * gl_Position.w;
}
"""
# bilinear by hand (float32 textures need not be filterable; the sampler state is not ours to set)
_FRAG = """
void main()
{
  if (any(lessThan(v_uv, vec2(0.0))) || any(greaterThan(v_uv, vec2(1.0)))) {
    discard; /* the bake deposits into the unit UV square only */
  }
  ivec2 n = textureSize(caustic, 0);
  vec2 q = v_uv * vec2(n) - 0.5;
  vec2 f = fract(q);
  ivec2 a = ivec2(floor(q));
  ivec2 lo = clamp(a, ivec2(0), n - 1), hi = clamp(a + 1, ivec2(0), n - 1);
  vec3 c00 = texelFetch(caustic, lo, 0).rgb, c10 = texelFetch(caustic, ivec2(hi.x, lo.y), 0).rgb;
  vec3 c01 = texelFetch(caustic, ivec2(lo.x, hi.y), 0).rgb, c11 = texelFetch(caustic, hi, 0).rgb;
  vec3 e = mix(mix(c00, c10, f.x), mix(c01, c11, f.x), f.y);
  frag = vec4(e * params.x, 0.0);
}
"""


def _shader():
    import gpu

    if _state.shader is None:
        info = gpu.types.GPUShaderCreateInfo()
        info.vertex_in(0, "VEC3", "pos")
        info.vertex_in(1, "VEC2", "uv")
        iface = gpu.types.GPUStageInterfaceInfo("caustic_preview_iface")
        iface.smooth("VEC2", "v_uv")
        info.vertex_out(iface)
        info.push_constant("MAT4", "mvp")
        info.push_constant("VEC4", "params")  # display scale, depth bias
        info.sampler(0, "FLOAT_2D", "caustic")
        info.fragment_out(0, "VEC4", "frag")
        info.vertex_source(_VERT)
        info.fragment_source(_FRAG)
        _state.shader = gpu.shader.create_from_info(info)
    return _state.shader


def _receiver_batch():
    """The receiver's triangles (world, float32) with their corner UVs, made once per extraction."""
    import gpu

    rec = _state.cache.get("receiver")
    if rec is None:
        return None
    if _state.cache.get("receiver_draw") is not _state.batch or _state.batch is None:
        pos = np.ascontiguousarray(rec.vertices[rec.faces].reshape(-1, 3), dtype=np.float32)
        uv = np.ascontiguousarray(np.asarray(rec.uv).reshape(-1, 2), dtype=np.float32)
        fmt = gpu.types.GPUVertFormat()
        fmt.attr_add(id="pos", comp_type="F32", len=3, fetch_mode="FLOAT")
        fmt.attr_add(id="uv", comp_type="F32", len=2, fetch_mode="FLOAT")
        vbo = gpu.types.GPUVertBuf(fmt, pos.shape[0])
        vbo.attr_fill("pos", pos)
        vbo.attr_fill("uv", uv)
        _state.batch = gpu.types.GPUBatch(type="TRIS", buf=vbo)
        _state.cache["receiver_draw"] = _state.batch
    return _state.batch


def display_scale(eff, pv, albedo: float | None = None) -> float:
    """Irradiance (W/m^2) to the colour the preview adds: rho / pi x energy scale x 2^exposure."""
    rho = _state.albedo if albedo is None else albedo
    return float(rho / np.pi * eff.energy_scale * 2.0 ** float(pv.exposure))


def draw_receiver(view_matrix, projection_matrix, scale: float, depth_bias: float = DEPTH_BIAS):
    """Add the caustic on the receiver to the bound framebuffer (depth tested, additive)."""
    import gpu
    from mathutils import Matrix

    if not _state.ready:
        return False
    batch = _receiver_batch()
    if batch is None:
        return False
    shader = _shader()
    mvp = Matrix(np.asarray(projection_matrix, dtype=np.float64) @ np.asarray(view_matrix, dtype=np.float64))
    gpu.state.blend_set("ADDITIVE_PREMULT")
    gpu.state.depth_test_set("LESS_EQUAL")
    gpu.state.depth_mask_set(False)
    gpu.state.face_culling_set("NONE")
    try:
        shader.bind()
        shader.uniform_float("mvp", mvp)
        shader.uniform_float("params", (float(scale), float(depth_bias), 0.0, 0.0))
        shader.uniform_sampler("caustic", _state.passes.image_texture.native)
        batch.draw(shader)
    finally:
        gpu.state.blend_set("NONE")
        gpu.state.depth_test_set("NONE")
    return True


@dataclass
class PreviewInputs:
    roles: object
    eff: object
    pv: object


def preview_inputs(context, scene=None) -> PreviewInputs:
    """Roles and effective settings of the preview (raises SceneError with one sentence)."""
    from .. import blender_bake

    scene = scene or context.scene
    roles = preview_roles(context, scene.caustic)
    eff = blender_bake.effective_settings(scene.caustic)
    return PreviewInputs(roles, eff, scene.caustic_preview)


def draw_preview(depsgraph, inputs: PreviewInputs, view_matrix, projection_matrix) -> bool:
    """Update the passes if needed, then draw the preview into the bound framebuffer with the given
    view and projection matrices (the draw handler passes the region's; tests an offscreen's)."""
    import gpu

    viewport = gpu.state.viewport_get()  # the passes bind their own framebuffers and viewports
    try:
        ran = update_preview(depsgraph, inputs.roles, inputs.eff, inputs.pv)
    finally:
        gpu.state.viewport_set(*viewport)
    t0 = time.perf_counter()
    drawn = draw_receiver(view_matrix, projection_matrix, display_scale(inputs.eff, inputs.pv))
    if ran:
        _state.timings["draw"] = time.perf_counter() - t0
        _state.last_ms = 1e3 * sum(_state.timings.values())
    return drawn


def _draw_callback():
    context = bpy.context
    scene = context.scene
    settings = getattr(scene, "caustic_preview", None) if scene is not None else None
    if settings is None or not settings.show:
        if _state.holds_gpu():  # toggled off where no update callback ran (and on any scene switch)
            _state.free()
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
        inputs = preview_inputs(context, scene)
        draw_preview(context.evaluated_depsgraph_get(), inputs, rv3d.view_matrix, rv3d.window_matrix)
    except SceneError as exc:
        _state.message = str(exc)
        _state.ready = False
        return
    except Exception as exc:  # report once, not at every redraw
        msg = f"{type(exc).__name__}: {exc}"
        if msg != _state.error:
            _state.error = msg
            print(f"caustic_addon: caustic preview failed: {msg}", file=sys.stderr)
        _state.message = msg
        return
    _state.error = None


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
    _state.draw_handle = hooks.add(_draw_callback, "POST_VIEW", draw_popover, _app_handlers())


def unregister():
    _state.draw_handle = hooks.remove(_state.draw_handle, draw_popover, _app_handlers())
    _state.free()
    if hasattr(bpy.types.Scene, "caustic_preview"):
        del bpy.types.Scene.caustic_preview
    for cls in reversed(_classes):
        if getattr(cls, "is_registered", False):
            bpy.utils.unregister_class(cls)

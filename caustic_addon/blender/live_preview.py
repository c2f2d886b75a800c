"""The live caustic preview's engine: roles, change tracking, incremental extraction, the passes,
and the receivers drawn with their caustic textures (``ui/preview.py`` holds its settings, panel,
operator and handlers; ``bench/preview.py`` times it).

When ``scene.caustic_preview.show`` is on, a ``POST_VIEW`` draw handler of the 3D viewport

1. re-runs :class:`~caustic_addon.gpu.passes.caustics.CausticPasses` on Blender's gpu host (the
   current GL context) when something relevant changed, at the preview's own ray grid and texture
   size: the bake's passes, shaders and units (every surface a ray meets, W/m^2 per texel of the
   receiver's active UV map). The passes read the path search's record back once per update (the
   refinement splits, on the CPU, the ray triangles whose corners took different paths), and
   upload only what changed: a light drag uploads the frame and the ray grid's fluxes, never the
   glass (its BVH) or the receiver;
2. draws each receiver (evaluated mesh, world matrix; every mesh of a Receiver Collection) with
   its own caustic texture sampled by its UVs, depth tested against what the viewport drew (a tiny
   depth bias so it wins against the receiver itself),
   added to the framebuffer (``ADDITIVE_PREMULT``, alpha 0: the view's alpha is left as it was).
   It draws in Solid and Material Preview shading (not Wireframe, not Rendered).

**Units on screen.** A diffuse receiver of albedo rho under irradiance E has radiance rho E / pi
(what Cycles and EEVEE render, and the Emission strength a bake adds to the material,
``caustic_bake.emission_strength``); the preview adds ``E * rho / pi * energy_scale * 2**exposure``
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
updates (the passes are remade only when the ray grid or the texture size change) and
freed on toggle-off, unregister and file load (``load_pre``). ``gpu`` is imported only when drawing.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

#: Depth bias (NDC z, times w) that lets the caustic win the depth test against the receiver itself.
DEPTH_BIAS = 4e-6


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
        self.batches = []  # one GPUBatch per receiver, drawn with its caustic texture
        self.albedos = [0.8]  # every receiver's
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
        self.batches = []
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
        return self.passes is not None or bool(self.batches) or self.shader is not None


state = _State()


def _alive(obj) -> bool:
    try:
        obj.name  # noqa: B018 (a removed ID raises ReferenceError)
    except (ReferenceError, AttributeError):
        return False
    return True


def preview_roles(context, settings):
    """The preview's roles: the panel's fields, empty ones from the pinned roles, else resolved from
    the selection (then pinned). Raises SceneError with one sentence."""
    from . import caustic_bake

    pinned = state.pinned
    if pinned is not None and not all(
        _alive(o) for o in [*pinned.glass, pinned.light, *pinned.all_receivers]
    ):
        pinned = state.pinned = None
    glass = caustic_bake.glass_objects(settings) or (pinned.glass if pinned else [])
    light = settings.light or (pinned.light if pinned else None)
    receivers = caustic_bake.receiver_objects(settings)  # a Receiver Collection: every one of them
    receiver = (receivers[0] if receivers else settings.receiver) or (pinned.receiver if pinned else None)
    if not glass or light is None or receiver is None:
        roles = caustic_bake.resolve_roles(context, settings)
        state.pinned = roles
        return roles
    roles = caustic_bake.Roles(list(glass), light, receiver, [], receivers if len(receivers) > 1 else [])
    caustic_bake.check_roles(roles, context.scene)
    return roles


def _role_ids(roles) -> dict:
    ids = {}
    for role, objs in (("glass", roles.glass), ("light", [roles.light]), ("receiver", roles.all_receivers)):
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
        tuple(r.as_pointer() for r in roles.all_receivers),
        eff.ior,
        eff.absorption,
        eff.dispersion,
        eff.abbe,
        eff.epsilon,
        int(pv.rays),
        int(pv.size),
    )


def mark_updates(updates) -> set:
    """Mark the roles that ``updates`` (depsgraph updates) name dirty; returns them."""
    hit = set()
    if not state.ids:
        return hit
    for update in updates:
        idb = update.id
        key = getattr(idb, "original", idb)
        try:
            role = state.ids.get(key.as_pointer())
        except ReferenceError:
            continue
        if role is not None:
            hit.add(role)
    if hit:
        state.dirty_roles |= hit
        state.dirty = True
    return hit


def _frame_signature(roles) -> tuple:
    """World matrices and light data of the roles, and whether any is animated beyond them."""
    sig = []
    for obj in [*roles.glass, roles.light, *roles.all_receivers]:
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


def frame_changed() -> None:
    """After a frame change: mark every role dirty when a role moved or is animated beyond its matrix."""
    roles = state.roles
    if roles is None or state.signature is None:
        return
    try:
        sig = _frame_signature(roles)
    except ReferenceError:
        state.dirty = True
        return
    if sig != state.frame_sig or any(x is True for x in sig):
        state.frame_sig = sig
        state.dirty = True
        state.dirty_roles |= set(ROLES)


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
    from ..core.lights import ideal_light
    from ..core.scene import CausticScene
    from . import caustic_bake, extract

    c, dirty = state.cache, state.dirty_roles
    if "glass" in dirty or "glass" not in c:
        glasses = [extract.read_glass(g, depsgraph) for g in roles.glass]
        caustic_bake.apply_overrides(CausticScene(glasses=glasses, light=None, receiver=None), eff)
        c["glass"] = glasses
    if "light" in dirty or "light" not in c:
        # the preview shows the light as an ideal one (its extent is the bake's: light samples)
        c["light"] = ideal_light(extract.read_light(roles.light, depsgraph))
    if "receiver" in dirty or "receiver" not in c:
        c["receiver"] = [extract.read_receiver(r, depsgraph) for r in roles.all_receivers]
        c.pop("receiver_draw", None)
    recs = c["receiver"]
    return CausticScene(
        glasses=c["glass"], light=c["light"], receiver=recs[0], receivers=recs if len(recs) > 1 else []
    )


def _albedo(receiver_obj) -> float:
    from . import caustic_bake

    for slot in receiver_obj.material_slots:
        if slot.material is not None:
            if slot.material.node_tree is None:
                return float(np.mean(slot.material.diffuse_color[:3]))
            return caustic_bake._albedo(slot.material)
    return 0.8


def update_preview(depsgraph, roles, eff, pv, force: bool = False) -> bool:
    """Re-run the passes if anything relevant changed (or ``force``); True when they ran.

    Draws into the passes' own framebuffers on Blender's gpu host; reads back the path search's
    record (for the refinement) and nothing else.
    """
    from ..core.scene import SceneError
    from ..gpu.host import get_host
    from ..gpu.passes.caustics import CausticPasses, supported

    sig = _settings_signature(roles, eff, pv)
    if sig != state.signature:
        state.dirty, state.dirty_roles = True, set(ROLES)
        state.cache = {}
    if not (state.dirty or force):
        return False
    t0 = time.perf_counter()
    if state.host is None:
        state.host = get_host("blender", warm_up=False)
    key = (int(pv.rays), int(pv.size))
    if state.passes is None or state.passes_key != key:
        if state.passes is not None:
            state.passes.release()
        state.passes = None
        state.passes = CausticPasses(state.host, *key)
        state.passes_key = key
    state.roles = roles
    state.ids = _role_ids(roles)
    state.signature = sig
    state.ready = False
    try:
        # the light's ray-grid fluxes depend on the light and the glass only (not on the receiver)
        keep_emitted = state.dirty_roles == {"receiver"} and state.passes.geometry is not None
        cs = _extract(roles, eff, depsgraph)
        state.dirty_roles = set()
        state.dirty = False
        sc = cs.localized()
        why = supported(sc)
        if why is not None:
            raise SceneError(f"The live preview cannot show this scene on the GPU ({why}).")
        t1 = time.perf_counter()
        p = state.passes
        p.set_scene(sc, emitted=p.emitted if keep_emitted else None)
        t2 = time.perf_counter()
        p.run(passes=_plan(eff, sc.glasses))  # the bake's passes, in its order
        state.note = None
        t3 = time.perf_counter()
    except SceneError as exc:
        state.message = str(exc)
        raise
    state.albedos = [_albedo(r) for r in roles.all_receivers]
    if len(roles.all_lights) > 1:
        n = len(roles.all_lights)
        state.note = f"The preview shows the first light ('{roles.light.name}'); a bake sums all {n}."
    state.frame_sig = _frame_signature(roles)
    state.ready = True
    state.message = None
    state.updates += 1
    state.timings = {"extract": t1 - t0, "upload": t2 - t1, "passes": t3 - t2}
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

    if state.shader is None:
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
        state.shader = gpu.shader.create_from_info(info)
    return state.shader


def _receiver_batches() -> list:
    """Each receiver's triangles (world, float32) with their corner UVs, made once per extraction."""
    import gpu

    recs = state.cache.get("receiver")
    if not recs:
        return []
    if state.cache.get("receiver_draw") is not state.batches or not state.batches:
        state.batches = []
        fmt = gpu.types.GPUVertFormat()
        fmt.attr_add(id="pos", comp_type="F32", len=3, fetch_mode="FLOAT")
        fmt.attr_add(id="uv", comp_type="F32", len=2, fetch_mode="FLOAT")
        for rec in recs:
            pos = np.ascontiguousarray(rec.vertices[rec.faces].reshape(-1, 3), dtype=np.float32)
            uv = np.ascontiguousarray(np.asarray(rec.uv).reshape(-1, 2), dtype=np.float32)
            vbo = gpu.types.GPUVertBuf(fmt, pos.shape[0])
            vbo.attr_fill("pos", pos)
            vbo.attr_fill("uv", uv)
            state.batches.append(gpu.types.GPUBatch(type="TRIS", buf=vbo))
        state.cache["receiver_draw"] = state.batches
    return state.batches


def display_scale(eff, pv, albedo: float | None = None) -> float:
    """Irradiance (W/m^2) to the colour the preview adds: rho / pi x energy scale x 2^exposure."""
    rho = state.albedos[0] if albedo is None else albedo
    return float(rho / np.pi * eff.energy_scale * 2.0 ** float(pv.exposure))


def draw_receiver(view_matrix, projection_matrix, scales, depth_bias: float = DEPTH_BIAS):
    """Add the caustic on the receivers to the bound framebuffer (depth tested, additive);
    ``scales``: each receiver's display scale (:func:`display_scale`)."""
    import gpu
    from mathutils import Matrix

    from ..gpu.hosts.blender_host import unbind_shader

    if not state.ready:
        return False
    batches = _receiver_batches()
    if not batches:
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
        for batch, tex, sc in zip(batches, state.passes.image_textures, scales, strict=True):
            shader.uniform_float("params", (float(sc), float(depth_bias), 0.0, 0.0))
            shader.uniform_sampler("caustic", tex.native)
            batch.draw(shader)
    finally:
        # left bound, the shader freed later (toggle off, unregister) would leave Blender's
        # bound-shader pointer dangling: the next shader allocated there would never be bound
        # (see BlenderHost.draw)
        unbind_shader(gpu)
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
    from . import caustic_bake

    scene = scene or context.scene
    roles = preview_roles(context, scene.caustic)
    eff = caustic_bake.effective_settings(scene.caustic)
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
    scales = [display_scale(inputs.eff, inputs.pv, albedo=a) for a in state.albedos]
    drawn = draw_receiver(view_matrix, projection_matrix, scales)
    if ran:
        state.timings["draw"] = time.perf_counter() - t0
        state.last_ms = 1e3 * sum(state.timings.values())
    return drawn

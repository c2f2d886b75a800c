"""The artist's caustic bake, Blender side: roles on the scene, settings, results in the material.

``extract`` reads objects into a :class:`~caustic_addon.core.scene.CausticScene`; this module
is what the panel and its operators do around that:

- **Roles** live on ``scene.caustic`` as object fields (``glass`` or ``glass_collection``,
  ``light`` or ``light_collection``, ``receiver`` or ``receiver_collection``: several receivers
  baked at once, each into its own image and material). :func:`resolve_roles` takes them from there,
  or from the selection when a field is empty, and :func:`check_roles` says in one sentence what
  is wrong. Nothing is written to the file until a bake has succeeded: a failing bake leaves the
  .blend as it was.
- **Settings** (:func:`effective_settings`): the paper's knobs (ray grid, texture size, IOR, Ka,
  dispersion, eq. 10's epsilon, energy scale, margin) from the scene, the backend from the add-on
  preferences unless the scene names one.
- **Results** (:func:`bake`): a float image ``<receiver>_caustics`` packed in the .blend or
  written as EXR (through a temporary name, then renamed, so no half-written file is ever seen),
  and the receiver's material *extended*: an Image Texture and an Emission added to what was
  there with an Add Shader, inside one node frame (:func:`extend_material`);
  :func:`remove_bake` takes exactly those nodes out again and relinks what was there.
- **Frame ranges** (:class:`FrameBake`): one EXR per frame, ``<receiver>_caustics.####.exr``,
  stepped by the modal operator (or in a loop headless); cancelling keeps the finished frames.

Emission strength: Blender renders a diffuse surface of albedo rho under irradiance E [W/m^2]
with radiance rho E / pi (Cycles and EEVEE, every light type; checked against a Cycles render of a
plane under a point and a sun light). An Emission of strength S shows as radiance S, so the baked
irradiance is added with strength rho / pi (rho = the mean of the Principled Base Color, or 0.8),
times the energy scale.
"""

from __future__ import annotations

import os
import socket
import time
from dataclasses import dataclass, field

import numpy as np

from ..core import optics
from ..core.scene import BakeSettings, SceneError
from . import extract

__all__ = [
    "SceneError",
    "Roles",
    "glass_objects",
    "resolve_roles",
    "check_roles",
    "effective_settings",
    "output_path",
    "bake",
    "extend_material",
    "remove_bake",
    "set_glass_shadow",
    "FrameBake",
    "status",
    "set_status",
]

Roles = extract.Roles

#: Names of the nodes this add-on puts into a receiver's material (all inside FRAME).
FRAME = "Caustic Bake"
NODE_UV = "Caustic UV"
NODE_IMAGE = "Caustic Image"
NODE_EMISSION = "Caustic Emission"
NODE_ADD = "Caustic Add"
NODE_NAMES = (FRAME, NODE_UV, NODE_IMAGE, NODE_EMISSION, NODE_ADD)
#: Custom property set on every node the add-on adds (what remove_bake removes).
TAG = "caustic_bake"
#: Custom property on a receiver whose material the add-on created (remove_bake deletes it).
CREATED = "caustic_created_material"

# --- status for the panel (runtime only: never saved, so a failing bake changes nothing) ----------

_STATUS: dict[str, tuple[str, str]] = {}


def set_status(scene, level: str, text: str) -> None:
    """Remember the last message of ``scene`` for the panel ('ERROR', 'INFO'); not saved in the file."""
    _STATUS[scene.name_full if hasattr(scene, "name_full") else scene.name] = (level, text)


def status(scene) -> tuple[str, str] | None:
    return _STATUS.get(scene.name_full if hasattr(scene, "name_full") else scene.name)


# --- roles ---------------------------------------------------------------------------------------------


def glass_objects(settings) -> list:
    """The glass of the scene settings: the meshes of ``glass_collection`` if set, else ``glass``."""
    if settings.glass_collection is not None:
        return [o for o in settings.glass_collection.all_objects if o.type == "MESH"]
    return [settings.glass] if settings.glass is not None else []


def light_objects(settings) -> list:
    """The lights of ``light_collection`` (every light object in it), or [] when none is set."""
    coll = getattr(settings, "light_collection", None)
    if coll is None:
        return []
    return [o for o in coll.all_objects if o.type == "LIGHT"]


def receiver_objects(settings) -> list:
    """The meshes of ``receiver_collection`` (every mesh in it but glass), or [] when none is set."""
    coll = getattr(settings, "receiver_collection", None)
    if coll is None:
        return []
    glass = set(glass_objects(settings))
    return [o for o in coll.all_objects if o.type == "MESH" and o not in glass]


def resolve_roles(context, settings) -> Roles:
    """Roles from the settings' fields; empty fields are filled from the selection (not written).

    With every field empty the selection decides alone (``extract.roles_from_selection``:
    the selected light, the selected glass meshes, the active mesh as receiver). Raises
    :class:`SceneError` with one sentence.
    """
    glass = glass_objects(settings)
    lights = light_objects(settings)
    if getattr(settings, "light_collection", None) is not None and not lights:
        raise SceneError(f"The light collection '{settings.light_collection.name}' has no lights.")
    light = lights[0] if lights else settings.light
    receivers = receiver_objects(settings)
    if getattr(settings, "receiver_collection", None) is not None and not receivers:
        raise SceneError(f"The receiver collection '{settings.receiver_collection.name}' has no meshes.")
    receiver = receivers[0] if receivers else settings.receiver
    if not glass or light is None or receiver is None:
        try:
            picked = extract.roles_from_selection(context)
        except SceneError:
            if not glass:
                raise  # the selection's own sentence says what to select
            picked = None
        if picked is not None:
            glass = glass or picked.glass
            light = light or picked.light
            receiver = receiver or picked.receiver
        if light is None:
            lights = [o for o in context.scene.objects if o.type == "LIGHT"]
            if len(lights) == 1:
                light = lights[0]
        if receiver is None:
            raise SceneError("No receiver set: pick the mesh the caustic falls on (it needs a UV map).")
        if light is None:
            raise SceneError("No light set: pick a light.")
    roles = Roles(
        list(glass),
        light,
        receiver,
        lights if len(lights) > 1 else [],
        receivers if len(receivers) > 1 else [],
    )
    check_roles(roles, context.scene)
    if settings.glass_collection is None and len(roles.glass) > 1:
        raise SceneError(
            f"{len(roles.glass)} glass objects are selected: put them in one collection "
            "and pick it as Glass Collection."
        )
    return roles


def _lower_first(text: str) -> str:
    return text[:1].lower() + text[1:] if text else text


def _mesh_problem(obj, what: str) -> str | None:
    if obj.type != "MESH":
        return f"The {what} '{obj.name}' is a {obj.type.lower()} object, not a mesh."
    # a lathe line with Screw (and Solidify) has its faces from the modifiers only: the bake reads
    # the evaluated mesh and says so there if it comes out empty
    if len(obj.data.polygons) == 0 and not any(m.show_render for m in obj.modifiers):
        return f"The {what} '{obj.name}' has no faces."
    return None


def check_roles(roles: Roles, scene=None) -> None:
    """Cheap checks of the roles (the panel runs them on every redraw); raises SceneError.

    NaN coordinates and an evaluated mesh that comes out empty are found when the bake reads the
    meshes (``extract``), with the same kind of sentence.
    """
    if not roles.glass:
        raise SceneError("No glass set: pick a mesh with a glass, transmissive or mirror material.")
    if roles.light is None:
        raise SceneError("No light set: pick a light.")
    if roles.receiver is None:
        raise SceneError("No receiver set: pick the mesh the caustic falls on (it needs a UV map).")
    in_scene = set(scene.objects) if scene is not None else None
    for obj, what in (
        [(g, "glass") for g in roles.glass]
        + [(L, "light") for L in roles.all_lights]
        + [(r, "receiver") for r in roles.all_receivers]
    ):
        if in_scene is not None and obj not in in_scene:
            raise SceneError(f"The {what} '{obj.name}' is not in the scene '{scene.name}'.")
    for r in roles.all_receivers:
        if r in roles.glass:
            raise SceneError(f"'{r.name}' cannot be both the glass and the receiver.")
    for L in roles.all_lights:
        problem = extract.light_problem(L, roles.glass)
        if problem:
            raise SceneError(problem)
    for g in roles.glass:
        problem = _mesh_problem(g, "glass")
        if problem:
            raise SceneError(problem)
        if not extract.is_glass_object(g):
            raise SceneError(
                f"The glass '{g.name}' has no transmissive or mirror material "
                "(use a Glass BSDF, a Principled BSDF with Transmission, or a metallic one)."
            )
    for r in roles.all_receivers:
        problem = _mesh_problem(r, "receiver")
        if problem:
            raise SceneError(problem)
        if not r.data.uv_layers:
            what = "The mesh" if roles.receivers else "The receiver"
            where = " in the Receiver Collection" if roles.receivers else ""
            raise SceneError(f"{what} '{r.name}'{where} has no UV map: add one (UV > Unwrap) to bake into.")


def named_roles(context, settings, glass_names=None, light_name=None, receiver_name=None, where="the scene"):
    """The roles of a bake named on the command line: a name given wins, else the scene's field,
    else (no name given at all) what the panel would use (fields, then the selection), else a guess
    where it is unambiguous (``extract.roles_from_names``). Raises SceneError with one sentence."""
    objects = list(context.scene.objects)
    if not (glass_names or light_name or receiver_name):
        try:
            return resolve_roles(context, settings)
        except SceneError:
            pass
    glass_names = glass_names or [g.name for g in glass_objects(settings)] or None
    light_name = light_name or (settings.light.name if settings.light is not None else None)
    receiver_name = (
        receiver_name
        or [r.name for r in receiver_objects(settings)]
        or (settings.receiver.name if settings.receiver is not None else None)
    )
    roles = extract.roles_from_names(glass_names, light_name, receiver_name, objects, where)
    check_roles(roles, context.scene)
    return roles


def store_roles(settings, roles: Roles) -> None:
    """Write the roles into the settings' fields (after a successful bake or on 'Use Selection')."""
    if settings.glass_collection is None:
        if len(roles.glass) > 1:
            raise SceneError(
                f"{len(roles.glass)} glass objects are selected: put them in one collection "
                "and pick it as Glass Collection."
            )
        if settings.glass != roles.glass[0]:
            settings.glass = roles.glass[0]
    if getattr(settings, "light_collection", None) is None and settings.light != roles.light:
        settings.light = roles.light
    if getattr(settings, "receiver_collection", None) is None and settings.receiver != roles.receiver:
        settings.receiver = roles.receiver


# --- settings ------------------------------------------------------------------------------------------


@dataclass
class Effective:
    """What a bake runs with, the scene's settings resolved against the add-on preferences."""

    rays: int = 512
    size: int = 256
    backend: str = "auto"
    ior: float | None = None  #: overrides every (non-mirror) glass's IOR
    absorption: tuple | None = None  #: Ka [1/m] per channel, overriding the material's
    dispersion: bool = False
    abbe: float = 40.0
    epsilon: float = 1e-6
    energy_scale: float = 1.0
    margin: int = 2
    light_samples: int = 0  #: per axis over a light with size; 0: from the blur
    output: str = "PACK"  #: PACK (image in the .blend) or EXR (file at exr_path)
    exr_path: str = "//caustics/"
    add_to_material: bool = True
    extra: dict = field(default_factory=dict)

    def bake_settings(self) -> BakeSettings:
        return BakeSettings(
            rays=self.rays,
            size=self.size,
            epsilon=self.epsilon,
            dispersion=self.dispersion,
            margin=self.margin,
            light_samples=self.light_samples,
        )

    def override(self, **values) -> Effective:
        """Replace settings (the command line's flags); None leaves a setting as the scene has it."""
        for key, value in values.items():
            if key not in OVERRIDABLE:
                raise ValueError(f"unknown caustic setting {key!r}")
            if value is not None:
                setattr(self, key, tuple(value) if key == "absorption" else value)
        return self

    def as_dict(self) -> dict:
        """The settings a bake ran with (``--json``'s ``settings``)."""
        out = {k: getattr(self, k) for k in OVERRIDABLE}
        out["absorption"] = list(self.absorption) if self.absorption is not None else None
        out["output"] = self.output
        out["add_to_material"] = self.add_to_material
        return out


#: The settings a caller (the command line) may replace; the rest say where results go.
OVERRIDABLE = (
    "rays",
    "size",
    "backend",
    "ior",
    "absorption",
    "dispersion",
    "abbe",
    "epsilon",
    "energy_scale",
    "margin",
    "light_samples",
)


def effective_settings(settings, prefs=None) -> Effective:
    backend = settings.caustic_backend
    if backend == "PREFERENCES":
        backend = prefs.backend if prefs is not None else "auto"
    return Effective(
        rays=int(settings.caustic_rays),
        size=int(settings.caustic_size),
        backend=backend,
        ior=float(settings.ior) if settings.use_ior_override else None,
        absorption=tuple(float(x) for x in settings.absorption) if settings.use_absorption_override else None,
        dispersion=bool(settings.dispersion),
        abbe=float(settings.abbe_number),
        epsilon=float(settings.epsilon),
        energy_scale=float(settings.energy_scale),
        margin=int(settings.caustic_margin),
        light_samples=int(getattr(settings, "light_samples", 0)),
        output=settings.caustic_output,
        exr_path=settings.caustic_exr_path,
        add_to_material=bool(settings.add_to_material),
    )


def apply_overrides(cs, eff: Effective) -> None:
    """Scene-wide IOR, absorption and dispersion onto the extracted glass (in place)."""
    for g in cs.glasses:
        if g.model == "MIRROR":
            continue
        if eff.ior is not None:
            if eff.ior <= 0:
                raise SceneError("The IOR override must be positive.")
            g.ior = np.full(3, eff.ior)
        if eff.absorption is not None:
            g.absorption = np.asarray(eff.absorption, dtype=np.float64)
        if eff.dispersion and not g.dispersive:
            if not eff.abbe > 0:
                raise SceneError("The Abbe number must be positive (crown glass ~ 60, flint ~ 30).")
            g.ior = optics.ior_from_abbe(float(g.ior[1]), eff.abbe)


# --- outputs ---------------------------------------------------------------------------------------------


def image_name(receiver_name: str) -> str:
    return extract.caustic_image_name(receiver_name)


def output_path(path: str, receiver_name: str, frame: int | None = None) -> str:
    """The EXR file of a bake: ``path`` as typed (``//`` = the .blend's folder), a folder getting
    ``<receiver>_caustics.exr``; with ``frame`` see :func:`frame_path` (``<name>.####.exr``)."""
    import bpy

    if not path:
        raise SceneError("Give an EXR path (a folder or a file name) to write the caustic to.")
    if path.startswith("//") and not bpy.data.filepath:
        raise SceneError(f"Save the .blend first: the EXR path '{path}' is relative to its folder.")
    full = bpy.path.abspath(path)
    if path.endswith(("/", "\\")) or os.path.isdir(full) or not os.path.splitext(full)[1]:
        full = os.path.join(full, image_name(receiver_name) + ".exr")
    if frame is not None:
        full = frame_path(full, frame)
    return os.path.normpath(full)


def frame_path(pattern: str, frame: int) -> str:
    """The file of ``frame`` as Blender names frames: the last run of ``#`` in the file name becomes
    the frame number padded to its length (``NAME.####.exr`` -> ``NAME.0007.exr``); a name without
    ``#`` gets ``.####`` before its extension."""
    folder, name = os.path.split(pattern)
    stem, ext = os.path.splitext(name)
    ext = ext or ".exr"
    end = stem.rfind("#")
    if end < 0:
        return os.path.join(folder, f"{stem}.{frame:04d}{ext}")
    start = end
    while start > 0 and stem[start - 1] == "#":
        start -= 1
    width = end - start + 1
    number = f"-{abs(frame):0{width}d}" if frame < 0 else f"{frame:0{width}d}"
    return os.path.join(folder, stem[:start] + number + stem[end + 1 :] + ext)


def _partial_name(path: str) -> str:
    """``.<name>.partial-<host>-<pid>`` next to ``path``: processes writing at once never share one."""
    folder, name = os.path.split(path)
    return os.path.join(folder, f".{name}.partial-{socket.gethostname()}-{os.getpid()}")


def remove_stale_partials(path: str) -> list[str]:
    """Remove the temporary files of ``path`` left by killed processes of this host; returns them.

    A temporary file of a process that still runs (or of another host) is left alone.
    """
    folder, name = os.path.split(path)
    prefix = f".{name}.partial-{socket.gethostname()}-"
    removed = []
    try:
        entries = os.listdir(folder or ".")
    except OSError:
        return removed
    for entry in entries:
        if not entry.startswith(prefix):
            continue
        try:
            pid = int(entry[len(prefix) :])
            os.kill(pid, 0)
            continue  # that process is alive
        except ProcessLookupError:
            pass
        except (ValueError, PermissionError):
            continue
        try:
            os.remove(os.path.join(folder, entry))
            removed.append(entry)
        except OSError:
            pass
    return removed


def write_exr_atomic(path: str, image: np.ndarray, attributes: dict | None = None) -> str:
    """Write through a temporary file in the same folder and rename it: the file is either absent
    or complete, whatever happens to the process (a process killed mid-write leaves a hidden
    ``.<name>.partial-*`` behind at worst, which :func:`remove_stale_partials` takes away)."""
    from . import imageio

    imageio._check_writable(path)
    tmp = _partial_name(path)
    try:
        attrs = {"units": "W/m^2", **(attributes or {})}
        imageio.write_exr(tmp, image, ("R", "G", "B"), attributes=attrs)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


def dilate(image: np.ndarray, covered: np.ndarray, margin: int) -> np.ndarray:
    """Extend the values of covered texels by ``margin`` texels into uncovered ones (bake margin)."""
    if margin <= 0 or covered.all() or not covered.any():
        return image
    img = image.copy()
    cov = covered.copy()
    for _ in range(int(margin)):
        acc = np.zeros_like(img)
        cnt = np.zeros(cov.shape)
        for dy, dx in ((0, 1), (0, -1), (1, 0), (-1, 0)):
            src = np.roll(cov, (dy, dx), axis=(0, 1))
            val = np.roll(img, (dy, dx), axis=(0, 1))
            # np.roll wraps around: drop what came across the border.
            if dy == 1:
                src[0] = False
            if dy == -1:
                src[-1] = False
            if dx == 1:
                src[:, 0] = False
            if dx == -1:
                src[:, -1] = False
            acc += val * src[..., None]
            cnt += src
        grow = (~cov) & (cnt > 0)
        if not grow.any():
            break
        img[grow] = acc[grow] / cnt[grow][:, None]
        cov = cov | grow
    return img


def _load_file_image(name: str, path: str, sequence: bool = False):
    """The image ``name`` showing the file ``path`` (reused, or a fresh one remapped onto the old)."""
    import bpy

    old = bpy.data.images.get(name)
    if old is not None and old.source in {"FILE", "SEQUENCE"} and not old.packed_file:
        if bpy.path.abspath(old.filepath) != path:
            old.filepath = path
        old.source = "SEQUENCE" if sequence else "FILE"
        old.reload()
        img = old
    else:
        img = bpy.data.images.load(path)
        if old is not None:
            old.user_remap(img)
            bpy.data.images.remove(old)
        img.name = name
        img.source = "SEQUENCE" if sequence else "FILE"
    if img.colorspace_settings.name != "Non-Color":
        img.colorspace_settings.name = "Non-Color"
    if img.alpha_mode != "NONE":
        img.alpha_mode = "NONE"
    return img


# --- the material -------------------------------------------------------------------------------------------


def _albedo(mat) -> float:
    for node in extract._output_surface_nodes(mat.node_tree):
        if node.type == "BSDF_PRINCIPLED":
            sock = node.inputs.get("Base Color")
            if sock is not None and not sock.is_linked:
                return float(np.mean(sock.default_value[:3]))
    return 0.8


def emission_strength(mat, energy_scale: float = 1.0) -> float:
    """Strength that makes 1 W/m^2 of baked irradiance look as Blender's own light would: rho / pi."""
    return float(energy_scale) * _albedo(mat) / np.pi


def _output(tree):
    outs = [n for n in tree.nodes if n.type == "OUTPUT_MATERIAL"]
    if not outs:
        return None
    return next((n for n in outs if getattr(n, "is_active_output", False)), outs[0])


def _ours(tree, name):
    node = tree.nodes.get(name)
    return node if node is not None and node.get(TAG) else None


def _receiver_materials(receiver, create: bool):
    import bpy

    mats = []
    for slot in receiver.material_slots:
        if slot.material is not None and slot.material not in mats:
            mats.append(slot.material)
    if not mats and create:
        mat = bpy.data.materials.new(f"{receiver.name} Caustics")
        if mat.node_tree is None:
            mat.use_nodes = True
        receiver.data.materials.append(mat)
        receiver[CREATED] = mat.name
        mats.append(mat)
    return mats


def extend_material(mat, image, uv_map: str, strength: float, frames: tuple[int, int] | None = None) -> None:
    """Add the caustic to ``mat``: Image Texture -> Emission, added to the old surface (Add Shader).

    The nodes sit in one frame labelled 'Caustic Bake'; a second call updates them (image, UV map,
    strength) instead of adding more. ``frames`` (start, count) makes the texture play an image
    sequence.
    """
    tree = mat.node_tree
    out = _output(tree)
    if out is None:
        out = tree.nodes.new("ShaderNodeOutputMaterial")
        out[TAG] = True
    nodes = {name: _ours(tree, name) for name in NODE_NAMES}
    if nodes[NODE_ADD] is None:
        surface = out.inputs["Surface"]
        previous = surface.links[0].from_socket if surface.is_linked else None
        frame = tree.nodes.new("NodeFrame")
        frame.name = FRAME
        frame.label = "Caustic Bake (caustic_addon)"
        uv = tree.nodes.new("ShaderNodeUVMap")
        uv.name = NODE_UV
        tex = tree.nodes.new("ShaderNodeTexImage")
        tex.name = NODE_IMAGE
        tex.interpolation = "Linear"
        # clamp at the UV square's border: REPEAT (the default) blends the opposite edge's light in
        # (measured 2.5% on a corner texel under a point light; tests/test_cycles_emission.py)
        tex.extension = "EXTEND"
        emit = tree.nodes.new("ShaderNodeEmission")
        emit.name = NODE_EMISSION
        add = tree.nodes.new("ShaderNodeAddShader")
        add.name = NODE_ADD
        x, y = out.location
        for node, dx, dy in ((uv, -900, -350), (tex, -700, -350), (emit, -400, -350), (add, -200, -150)):
            node[TAG] = True
            node.location = (x + dx, y + dy)
        frame[TAG] = True
        for node in (uv, tex, emit, add):
            node.parent = frame
        tree.links.new(uv.outputs["UV"], tex.inputs["Vector"])
        tree.links.new(tex.outputs["Color"], emit.inputs["Color"])
        if previous is not None:
            tree.links.new(previous, add.inputs[0])
        tree.links.new(emit.outputs["Emission"], add.inputs[1])
        tree.links.new(add.outputs["Shader"], surface)
        nodes = {name: _ours(tree, name) for name in NODE_NAMES}
    tex = nodes[NODE_IMAGE]
    if tex.image != image:
        tex.image = image
    if frames is not None:
        tex.image_user.frame_start = frames[0]
        tex.image_user.frame_duration = frames[1]
        tex.image_user.frame_offset = frames[0] - 1
        tex.image_user.use_auto_refresh = True
    if nodes[NODE_UV].uv_map != uv_map:
        nodes[NODE_UV].uv_map = uv_map
    strength_socket = nodes[NODE_EMISSION].inputs["Strength"]
    if abs(strength_socket.default_value - strength) > 1e-12 * max(1.0, abs(strength)):
        strength_socket.default_value = strength


def remove_from_material(mat) -> bool:
    """Take the add-on's nodes out of ``mat`` and relink what fed the Add Shader; True if any were there."""
    tree = mat.node_tree
    if tree is None:
        return False
    ours = [n for n in tree.nodes if n.get(TAG)]
    if not ours:
        return False
    add = _ours(tree, NODE_ADD)
    previous, targets = None, []
    if add is not None:
        if add.inputs[0].is_linked:
            previous = add.inputs[0].links[0].from_socket
        targets = [link.to_socket for link in add.outputs[0].links if not link.to_node.get(TAG)]
    for node in ours:
        if node.type != "FRAME":
            tree.nodes.remove(node)
    for node in [n for n in tree.nodes if n.get(TAG)]:
        tree.nodes.remove(node)
    if previous is not None:
        for sock in targets:
            tree.links.new(previous, sock)
    return True


def remove_bake(receiver, remove_image: bool = True) -> bool:
    """Undo what the bake did to ``receiver``'s materials (and drop its image if nothing else uses it)."""
    import bpy

    changed = False
    created = receiver.get(CREATED)
    for mat in _receiver_materials(receiver, create=False):
        if created and mat.name == created:
            continue
        changed |= remove_from_material(mat)
    if created:
        idx = next(
            (i for i, s in enumerate(receiver.material_slots) if s.material and s.material.name == created),
            None,
        )
        mat = bpy.data.materials.get(created)
        if idx is not None:
            receiver.data.materials.pop(index=idx)
        if mat is not None and mat.users == 0:
            bpy.data.materials.remove(mat)
        del receiver[CREATED]
        changed = True
    img = bpy.data.images.get(image_name(receiver.name))
    if remove_image and img is not None:
        bpy.data.images.remove(img)
        changed = True
    return changed


def set_glass_shadow(glass_objects, cast: bool) -> int:
    """Let the glass cast a shadow (Blender's default) or not (Object > Visibility > Shadow)."""
    n = 0
    for g in glass_objects:
        if g.visible_shadow != cast:
            g.visible_shadow = cast
            n += 1
    return n


# --- the bake --------------------------------------------------------------------------------------------


@dataclass
class BakeInfo:
    result: object
    image: object
    path: str | None
    receiver: str
    seconds: float
    warnings: list = field(default_factory=list)
    eff: Effective | None = None
    roles: Roles | None = None
    png: str | None = None
    images: list = field(default_factory=list)  #: every receiver's image (a bake into several)
    paths: list = field(default_factory=list)  #: every receiver's EXR (None: packed)
    pngs: list = field(default_factory=list)

    def summary(self) -> str:
        text = extract.result_summary(self.result, self.receiver)
        text += f"; total {self.seconds:.2f} s"
        written = [p for p in (self.paths or [self.path]) if p]
        if written:
            text += f"; wrote {', '.join(written)}"
        return text

    def warning(self) -> str | None:
        """The bake's own warning (``extra['warning']``: e.g. a GPU image that may be wrong)."""
        extra = getattr(self.result, "extra", None)
        return extra.get("warning") if isinstance(extra, dict) else None

    def lines(self) -> list[str]:
        """The panel's result box, in an artist's words: the image, what it took, where the light
        went (W: the light's power that reached the glass, landed on the receiver, went elsewhere
        or was reflected away and absorbed), and what happened to the material."""
        r = self.result
        where = self.receiver or "the receiver"
        share = r.flux_received / r.flux_emitted if r.flux_emitted > 0 else 0.0
        out = [
            f"Image {', '.join(i.name for i in (self.images or [self.image]))}: {r.size}x{r.size} "
            f"texels, {r.rays}x{r.rays} rays",
            f"Took {self.seconds:.2f} s ({_backend_words(r.backend)})",
            f"Light into the glass: {r.flux_emitted:.4g} W",
            f"On '{where}': received {r.flux_received:.4g} W ({100 * share:.0f}%)",
        ]
        if r.flux_dropped > 0.005 * r.flux_emitted:
            out.append(f"Passed '{where}' by: {r.flux_dropped:.4g} W")
        if r.flux_lost > 0.005 * r.flux_emitted:
            out.append(f"Reflected off or absorbed in the glass: {r.flux_lost:.4g} W")
        out.append(extract.light_sample_text(r))
        if self.eff is not None and self.eff.add_to_material and self.roles is not None:
            out.append("Material: the image glows on top of its surface")
            out.append("(Remove Bake takes it out again)")
        if self.warning():
            out.append(f"WARNING: {self.warning()}")
        return out

    def as_dict(self, **extra) -> dict:
        """The ``--json`` object: the result's books, the roles, the settings used, the files."""
        out = extract.result_dict(self.result, **(self.roles.names() if self.roles else {}))
        out["image"] = self.image.name if self.image is not None else None
        out["exr"] = self.path
        out["png"] = self.png
        if len(self.images) > 1:
            per = self.result.extra.get("receivers", []) if isinstance(self.result.extra, dict) else []
            out["images"] = [i.name for i in self.images]
            out["exrs"] = list(self.paths)
            out["pngs"] = list(self.pngs)
            out["received_per_receiver"] = {p["name"]: float(np.mean(p["received"])) for p in per}
        out["settings"] = self.eff.as_dict() if self.eff else None
        out.update(extra)
        return out


def compute(context, roles: Roles, eff: Effective):
    """Extract, override, bake; returns (result, image arrays (size, size, 3), one per receiver)."""
    cs = extract.scene_from_objects(
        roles.glass,
        roles.lights or roles.light,
        roles.receivers or roles.receiver,
        context.evaluated_depsgraph_get(),
    )
    apply_overrides(cs, eff)
    result = extract.run_bake(cs, eff.bake_settings(), eff.backend)
    extra = result.extra if isinstance(result.extra, dict) else {}
    raw = result.images if roles.receivers else [result.image]
    n = len(roles.all_receivers)
    if len(raw) != n:
        raise SceneError(f"The caustic bake returned {len(raw)} images for {n} receivers.")
    areas = extra.get("texel_areas") if roles.receivers else [extra.get("texel_area")]
    imgs = []
    for im, area in zip(raw, areas or [None] * n, strict=True):
        img = np.asarray(im, dtype=np.float32)[:, :, :3] * np.float32(eff.energy_scale)
        if area is not None and eff.margin > 0:
            img = dilate(img, np.asarray(area) > 0, eff.margin)
        if not np.isfinite(img).all():
            raise SceneError("The caustic bake produced NaN or infinite texels; nothing was stored.")
        imgs.append(img)
    return result, imgs


def _backend_words(backend: str) -> str:
    """Which computation baked: the GPU through Blender or moderngl, or the CPU."""
    words = {"blender": "GPU, Blender", "moderngl": "GPU, moderngl", "numpy": "CPU"}
    return words.get(str(backend), str(backend))


def check_outputs(*paths) -> None:
    """Fail before any work when an output cannot be written (one sentence, as SceneError)."""
    from . import imageio

    for path in paths:
        if path:
            try:
                imageio._check_writable(path)
            except imageio.ImageIOError as exc:
                raise SceneError(str(exc)) from exc


def bake_frame(context, roles: Roles, eff: Effective, exr_path=None, png_path=None):
    """The caustic of the current frame: extract, override, compute, then the EXR (written
    atomically, with the settings in its header) and the PNG preview. Touches no Blender data.

    Every caustic bake of a Blender scene comes through here: :func:`bake` (the operator, Bake
    Preview, the command line, the demo) and the frame ranges (:class:`FrameBake`, the command
    line's ``--frames``). ``exr_path``, ``png_path``: one file, or one per receiver. Returns
    ``(result, images)`` (one per receiver); raises SceneError with one sentence.
    """
    from . import imageio

    result, imgs = compute(context, roles, eff)
    exrs, pngs = _per_receiver(exr_path, imgs), _per_receiver(png_path, imgs)
    try:
        for img, exr, png in zip(imgs, exrs, pngs, strict=True):
            if exr:
                write_exr_atomic(exr, img, _exr_attributes(eff, result))
            if png:
                imageio.write_png(png, img)
    except imageio.ImageIOError as exc:
        raise SceneError(str(exc)) from exc
    return result, imgs


def _per_receiver(paths, items) -> list:
    if isinstance(paths, (list, tuple)):
        return list(paths)
    return [paths] + [None] * (len(items) - 1)


def receiver_patterns(pattern: str, receivers) -> list:
    """A frame range's file pattern per receiver: itself for one; for several the receiver's name
    after the file name's first part (``DIR/NAME.####.exr`` -> ``DIR/NAME_Table.####.exr``)."""
    if len(receivers) == 1:
        return [pattern]
    folder, name = os.path.split(pattern)
    base, dot, rest = name.partition(".")
    return [os.path.join(folder, f"{base}_{r.name}{dot}{rest}") for r in receivers]


def receiver_paths(path: str | None, receivers) -> list:
    """One file per receiver from the file a single bake would write: itself for one receiver;
    for several ``<stem>_<receiver><ext>`` next to it (``out.exr`` -> ``out_Table.exr``, ...)."""
    if path is None:
        return [None] * len(receivers)
    if len(receivers) == 1:
        return [path]
    stem, ext = os.path.splitext(path)
    return [f"{stem}_{r.name}{ext}" for r in receivers]


def _exr_attributes(eff: Effective, result) -> dict:
    """What the EXR's header says about its bake (so a file tells how it was made)."""
    out = {"caustic_rays": int(eff.rays), "caustic_backend": str(result.backend)}
    out["caustic_settings"] = repr(sorted((k, v) for k, v in eff.as_dict().items() if k != "backend"))
    return out


def store_result(roles: Roles, eff: Effective, img, path, frames=None):
    """Put the baked pixels into each receiver's image (packed, or the EXR just written) and its
    material. ``img``, ``path``: one, or a list with one per receiver. Returns the first image
    (:func:`store_results` returns them all)."""
    return store_results(roles, eff, img, path, frames)[0]


def store_results(roles: Roles, eff: Effective, imgs, paths, frames=None) -> list:
    from . import imageio

    recs = roles.all_receivers
    imgs = list(imgs) if isinstance(imgs, (list, tuple)) else [imgs] * len(recs)
    paths = _per_receiver(paths, recs)
    out = []
    for rec, img, path in zip(recs, imgs, paths, strict=True):
        name = image_name(rec.name)
        if path is None:
            image = imageio.to_blender_image(name, img)
        else:
            image = _load_file_image(name, path, sequence=frames is not None)
        if eff.add_to_material:
            uv = rec.data.uv_layers.active.name
            for mat in _receiver_materials(rec, create=True):
                extend_material(mat, image, uv, emission_strength(mat, 1.0), frames=frames)
        out.append(image)
    return out


def bake(
    context,
    settings,
    prefs=None,
    rays: int = 0,
    size: int = 0,
    *,
    roles: Roles | None = None,
    overrides: dict | None = None,
    exr_path: str | None = None,
    png_path: str | None = None,
) -> BakeInfo:
    """One bake of the current frame, as the 'Bake Caustics' button does it. Raises SceneError.

    The roles are the scene's (fields, then the selection; written back after a successful bake)
    unless ``roles`` is given; the settings are the scene's (``effective_settings``), with
    ``rays``/``size`` (Bake Preview) and ``overrides`` (the command line's flags) replacing theirs.
    ``exr_path`` sends the image to that EXR file (instead of the scene's Output setting);
    ``png_path`` adds a tone-mapped preview. Every check and the computation come before any
    change to the file: on an error the .blend is left as it was (no image, no node, no role).
    """
    t0 = time.perf_counter()
    resolved = roles is None
    if resolved:
        roles = resolve_roles(context, settings)
    else:
        check_roles(roles, context.scene)
    eff = effective_settings(settings, prefs)
    eff.rays = int(rays) or eff.rays
    eff.size = int(size) or eff.size
    eff.override(**(overrides or {}))
    recs = roles.all_receivers
    paths = [None] * len(recs)
    if exr_path:
        eff.output, eff.exr_path = "EXR", exr_path
        paths = receiver_paths(os.path.abspath(exr_path), recs)
    elif eff.output == "EXR":
        paths = [output_path(eff.exr_path, r.name) for r in recs]
    pngs = receiver_paths(png_path, recs)
    check_outputs(*paths, *pngs)
    result, imgs = bake_frame(context, roles, eff, paths, pngs)
    images = store_results(roles, eff, imgs, paths)
    if resolved:
        store_roles(settings, roles)
    seconds = time.perf_counter() - t0
    names = ", ".join(r.name for r in recs)
    return BakeInfo(
        result,
        images[0],
        paths[0],
        names,
        seconds,
        eff=eff,
        roles=roles,
        png=pngs[0],
        images=images,
        paths=paths,
        pngs=pngs,
    )


def parse_frames(text: str) -> list[int]:
    """``"1-48"``, ``"7"`` or ``"1-3,10,20-22"`` -> the frame numbers, in order, each once."""
    frames: list[int] = []
    for part in str(text).replace(" ", "").split(","):
        if not part:
            continue
        try:
            if "-" in part[1:]:
                k = part.index("-", 1)
                a, b = int(part[:k]), int(part[k + 1 :])
            else:
                a = b = int(part)
        except ValueError:
            raise SceneError(f"'{text}' is not a frame range (write it as 1-48, or 1-3,10).") from None
        if b < a:
            raise SceneError(f"The frame range {a}-{b} is empty.")
        frames += [f for f in range(a, b + 1) if f not in frames]
    if not frames:
        raise SceneError(f"'{text}' names no frames.")
    return frames


class FrameBake:
    """A frame-range bake, one :meth:`step` per frame (the modal operator calls it on a timer; the
    command line's ``--frames`` loops over it).

    Each frame sets the scene's frame (so animated glass, lights and water move), bakes with
    :func:`bake_frame`, and writes its EXR atomically (``<receiver>_caustics.####.exr``, or the
    ``pattern`` given, ``#`` runs replaced by the frame number). With ``resume`` a frame whose file
    exists is skipped (a rerun completes a set; files are complete or absent, never partial), so
    separate processes can bake disjoint chunks of one sequence. :meth:`cancel` stops after the
    frame in hand: the finished frames stay on disk and the scene's frame is restored.
    """

    def __init__(
        self,
        context,
        settings,
        prefs=None,
        frame_start=None,
        frame_end=None,
        *,
        frames=None,
        roles: Roles | None = None,
        overrides: dict | None = None,
        pattern: str | None = None,
        resume: bool = False,
        store: bool = True,
    ):
        self.context = context
        self.scene = context.scene
        self.settings = settings
        self.resolved = roles is None
        if self.resolved:
            roles = resolve_roles(context, settings)
        else:
            check_roles(roles, context.scene)
        self.roles = roles
        self.eff = effective_settings(settings, prefs).override(**(overrides or {}))
        if frames is None:
            start = self.scene.frame_start if frame_start is None else int(frame_start)
            end = self.scene.frame_end if frame_end is None else int(frame_end)
            if end < start:
                raise SceneError(f"The frame range {start}-{end} is empty.")
            frames = range(start, end + 1)
        self.frames = [int(f) for f in frames]
        recs = roles.all_receivers
        if pattern:
            self.eff.output, self.eff.exr_path = "EXR", pattern
            pats = receiver_patterns(os.path.abspath(pattern), recs)
            #: per frame, one file per receiver
            self.receiver_paths = [[os.path.normpath(frame_path(p, f)) for p in pats] for f in self.frames]
        else:
            self.receiver_paths = [
                [output_path(self.eff.exr_path or "//caustics/", r.name, f) for r in recs]
                for f in self.frames
            ]
        self.paths = [ps[0] for ps in self.receiver_paths]  #: per frame, the first receiver's file
        check_outputs(*self.receiver_paths[0])
        self.resume = resume
        self.store = store
        self.done: list[str] = []  #: files of the frames finished (baked or found complete)
        self.baked: list[int] = []  #: frames baked by this job
        self.skipped: list[int] = []  #: frames whose file was there already (resume)
        self.results: list = []
        self.original_frame = self.scene.frame_current
        self.t0 = time.perf_counter()
        self.rays = 0
        self.finished = False

    @property
    def progress(self) -> float:
        return len(self.done) / len(self.frames)

    def step(self) -> bool:
        """Bake the next frame; returns True while frames remain."""
        if self.finished:
            return False
        i = len(self.done)
        frame, path, paths = self.frames[i], self.paths[i], self.receiver_paths[i]
        if self.resume:
            for p in paths:
                remove_stale_partials(p)
        if self.resume and all(os.path.isfile(p) for p in paths):
            self.skipped.append(frame)
        else:
            self.scene.frame_set(frame)
            result, _img = bake_frame(self.context, self.roles, self.eff, paths)
            self.rays += int(result.rays) ** 2
            self.baked.append(frame)
            self.results.append(result)
        self.done.append(path)
        if len(self.done) == len(self.frames):
            self.finish()
            return False
        return True

    def finish(self) -> None:
        """Restore the frame and point the material at the frames written so far."""
        if self.finished:
            return
        self.finished = True
        self.scene.frame_set(self.original_frame)
        if self.done and self.store:
            first = self.receiver_paths[0]
            store_results(
                self.roles, self.eff, [None] * len(first), first, frames=(self.frames[0], len(self.done))
            )
            if self.resolved:
                store_roles(self.settings, self.roles)

    def cancel(self) -> None:
        self.finish()

    def summary(self) -> str:
        seconds = time.perf_counter() - self.t0
        state = "" if len(self.done) == len(self.frames) else " (cancelled)"
        first = os.path.basename(self.done[0]) if self.done else "nothing"
        kept = f", {len(self.skipped)} already there" if self.skipped else ""
        return (
            f"Baked {len(self.done) - len(self.skipped)} of {len(self.frames)} frames{state}{kept} "
            f"of {', '.join(repr(r.name) for r in self.roles.all_receivers)} in {seconds:.1f} s, "
            f"{self.rays} rays in all; first file {first}"
        )

    def as_dict(self, **extra) -> dict:
        """The ``--json`` object of a frame range: frames baked and skipped, files, settings."""
        out = {
            "frames": self.frames,
            "baked": self.baked,
            "skipped": self.skipped,
            "files": self.done,
            **(
                {"receiver_files": self.receiver_paths[: len(self.done)]}
                if len(self.roles.all_receivers) > 1
                else {}
            ),
            "seconds": time.perf_counter() - self.t0,
            "backend": sorted({str(r.backend) for r in self.results}),
            **self.roles.names(),
            "settings": self.eff.as_dict(),
        }
        out.update(extra)
        return out

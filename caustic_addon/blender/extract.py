"""Blender objects to a :class:`~caustic_addon.core.scene.CausticScene` (and the roles of a selection).

The caustic counterpart of ``mesh_curvature`` (which reads meshes for curvature): everything that reads
``bpy`` data for a caustic bake sits here, so the operator and the command line build the same
scene. Meshes are the evaluated ones (modifiers applied), in world space, in float64; the core then
moves them to a local origin before anything reaches float32.

What is read, in Blender's terms:

- **Glass**: loop triangles of the evaluated mesh, the full world matrix applied in float64, and
  the corner normals (smooth where the mesh is smooth, split where it is flat-shaded or has sharp
  edges, exactly as Cycles shades it), transformed by the inverse transpose. The material decides
  the optics: a Glass (or Refraction) BSDF gives its IOR; a Principled BSDF with Transmission
  Weight > 0 gives its IOR; a Principled BSDF with Metallic = 1 is a mirror. An open mesh (it has
  boundary edges) refracts once (``SHEET``, a water surface). Custom properties on the object or
  its material override: ``caustic_ior`` (one value or three), ``caustic_absorption`` (Ka in 1/m,
  one or three) and ``caustic_model`` (``SOLID``, ``SHEET`` or ``MIRROR``).
- **Light**: point and spot ``energy`` is the power P [W] (intensity P / 4 pi), a sun's
  ``energy`` is its strength [W/m^2]; the light travels along the object's -Z axis; spot size and
  blend as Blender stores them; the light's colour.
- **Receiver**: loop triangles with the active UV map read per face corner, so seams keep their
  two UVs: ``uv[f, k]`` is the UV of corner ``k`` of loop triangle ``f``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core.scene import CausticScene, Glass, Light, Receiver, SceneError

#: The add-on package (``caustic_addon``, or ``bl_ext.<repo>.caustic_addon.caustic_addon`` installed).
_PARENT = __package__.rpartition(".")[0]

__all__ = [
    "SceneError",
    "GlassMaterial",
    "glass_material",
    "is_glass_object",
    "read_glass",
    "read_light",
    "read_receiver",
    "scene_from_objects",
    "Roles",
    "roles_from_selection",
    "roles_from_names",
]

LIGHT_TYPES = ("POINT", "SPOT", "SUN", "AREA")


# --- materials ---------------------------------------------------------------------------------------


@dataclass
class GlassMaterial:
    """What a material says about the optics of the glass."""

    model: str  #: SOLID (refracts), MIRROR (reflects)
    ior: float | tuple = 1.5
    color: tuple = (1.0, 1.0, 1.0)
    absorption: float | tuple = 0.0
    source: str = ""  #: where it came from, for reports ("Glass BSDF in 'Glass'")


def _output_surface_nodes(tree):
    """Shader nodes feeding the active material output's Surface, nearest first (through mixes)."""
    outputs = [n for n in tree.nodes if n.type == "OUTPUT_MATERIAL"]
    if not outputs:
        return []
    active = [n for n in outputs if getattr(n, "is_active_output", False)] or outputs
    start = active[0].inputs.get("Surface")
    found, seen, queue = [], set(), [start] if start is not None else []
    while queue:
        sock = queue.pop(0)
        for link in sock.links:
            node = link.from_node
            if node.name in seen or getattr(link, "is_muted", False):
                continue
            seen.add(node.name)
            found.append(node)
            if node.type in {"MIX_SHADER", "ADD_SHADER", "GROUP", "REROUTE"}:
                queue.extend(s for s in node.inputs if s.is_linked)
    return found


def _value(node, name, default=0.0):
    sock = node.inputs.get(name)
    if sock is None:
        return default
    v = sock.default_value
    try:
        return tuple(float(x) for x in v)
    except TypeError:
        return float(v)


def glass_material(material) -> GlassMaterial | None:
    """The optics a material describes, or None when it neither transmits nor mirrors."""
    if material is None:
        return None
    tree = getattr(material, "node_tree", None)
    if tree is None:
        return None
    for node in _output_surface_nodes(tree):
        if node.type in {"BSDF_GLASS", "BSDF_REFRACTION"}:
            color = _value(node, "Color", (1.0, 1.0, 1.0, 1.0))[:3]
            label = "Glass BSDF" if node.type == "BSDF_GLASS" else "Refraction BSDF"
            return GlassMaterial(
                "SOLID", _value(node, "IOR", 1.5), color, source=f"{label} of '{material.name}'"
            )
        if node.type == "BSDF_PRINCIPLED":
            color = _value(node, "Base Color", (1.0, 1.0, 1.0, 1.0))[:3]
            if _value(node, "Metallic") >= 0.999:
                return GlassMaterial(
                    "MIRROR", 1.0, color, source=f"metallic Principled BSDF of '{material.name}'"
                )
            if _value(node, "Transmission Weight") > 0.0:
                return GlassMaterial(
                    "SOLID",
                    _value(node, "IOR", 1.5),
                    color,
                    source=f"transmissive Principled BSDF of '{material.name}'",
                )
    return None


def _materials(obj):
    return [slot.material for slot in obj.material_slots if slot.material is not None]


def is_glass_object(obj) -> bool:
    """A mesh with a transmissive or mirror material (or a ``caustic_model`` property)."""
    if obj is None or obj.type != "MESH":
        return False
    if "caustic_model" in obj.keys():
        return True
    return any(glass_material(m) is not None for m in _materials(obj))


def _prop(obj, material, key):
    for holder in (obj, material):
        if holder is not None and key in holder.keys():
            v = holder[key]
            try:
                return tuple(float(x) for x in v)
            except TypeError:
                return v if isinstance(v, str) else float(v)
    return None


# --- meshes --------------------------------------------------------------------------------------------


def _depsgraph(depsgraph):
    """The given depsgraph, else the context's (evaluating it also brings matrix_world up to date)."""
    if depsgraph is not None:
        return depsgraph
    import bpy

    return bpy.context.evaluated_depsgraph_get()


def _world_matrix(obj, depsgraph=None) -> np.ndarray:
    obj = obj.evaluated_get(depsgraph) if depsgraph is not None else obj
    return np.array(obj.matrix_world, dtype=np.float64)


@dataclass
class _Tris:
    vertices: np.ndarray  # (n, 3) world, float64
    faces: np.ndarray  # (m, 3)
    loops: np.ndarray  # (m, 3) loop index of each corner
    open_edges: int
    mesh_name: str
    corner_normals: np.ndarray | None = field(default=None)  # (m, 3, 3) world, unit
    uv: np.ndarray | None = field(default=None)  # (m, 3, 2) active UV map per corner


def _read_tris(obj, depsgraph, what: str, normals: bool = False, uv: bool = False) -> _Tris:
    """Evaluated triangles of ``obj`` in world space, checked for emptiness and NaN."""
    if obj is None:
        raise SceneError(f"No {what} object given.")
    if obj.type != "MESH":
        raise SceneError(f"The {what} '{obj.name}' is a {obj.type.lower()} object, not a mesh.")
    depsgraph = _depsgraph(depsgraph)
    obj_eval = obj.evaluated_get(depsgraph)
    mesh = obj_eval.to_mesh()
    try:
        n = len(mesh.vertices)
        mesh.calc_loop_triangles()
        m = len(mesh.loop_triangles)
        if n == 0 or m == 0:
            raise SceneError(f"The {what} '{obj.name}' has no faces.")
        co = np.empty(n * 3, dtype=np.float32)
        mesh.vertices.foreach_get("co", co)
        co = co.reshape(n, 3).astype(np.float64)
        if not np.isfinite(co).all():
            raise SceneError(f"The {what} '{obj.name}' has NaN or infinite vertex coordinates.")
        tri = np.empty(m * 3, dtype=np.int32)
        mesh.loop_triangles.foreach_get("vertices", tri)
        loops = np.empty(m * 3, dtype=np.int32)
        mesh.loop_triangles.foreach_get("loops", loops)
        edge_index = np.empty(len(mesh.loops), dtype=np.int32)
        mesh.loops.foreach_get("edge_index", edge_index)
        uses = np.bincount(edge_index, minlength=len(mesh.edges)) if edge_index.size else np.zeros(0)
        open_edges = int((uses == 1).sum())
        cn = None
        if normals:
            nl = len(mesh.loops)
            cn = np.empty(nl * 3, dtype=np.float32)
            mesh.corner_normals.foreach_get("vector", cn)
            cn = cn.reshape(nl, 3).astype(np.float64)
        loop_uv = None
        if uv:
            layer = mesh.uv_layers.active
            if layer is None:
                raise SceneError(
                    f"The {what} '{obj.name}' has no UV map: add one (UV > Unwrap) to bake into."
                )
            loop_uv = np.empty(len(mesh.loops) * 2, dtype=np.float32)
            layer.uv.foreach_get("vector", loop_uv)
            loop_uv = loop_uv.reshape(-1, 2).astype(np.float64)
            if not np.isfinite(loop_uv).all():
                raise SceneError(f"The {what} '{obj.name}' has NaN or infinite UVs.")
        mesh_name = mesh.name
    finally:
        obj_eval.to_mesh_clear()
    M = _world_matrix(obj, depsgraph)
    L = M[:3, :3]
    if not np.isfinite(M).all():
        raise SceneError(f"The {what} '{obj.name}' has a NaN or infinite transform.")
    if abs(np.linalg.det(L)) < 1e-300:
        raise SceneError(f"The {what} '{obj.name}' is scaled to zero along an axis.")
    vertices = co @ L.T + M[:3, 3]
    faces = tri.reshape(m, 3).astype(np.int64)
    loops = loops.reshape(m, 3).astype(np.int64)
    corner = None
    if cn is not None:
        nw = cn @ np.linalg.inv(L)  # inverse transpose: (L^-T n) as a row vector is n L^-1
        length = np.linalg.norm(nw, axis=1, keepdims=True)
        nw = np.divide(nw, length, out=np.zeros_like(nw), where=length > 0)
        corner = nw[loops]
    corner_uv = loop_uv[loops] if loop_uv is not None else None
    if np.linalg.det(L) < 0.0:
        # A mirroring transform turns the winding inside out; reversing it keeps normals outward.
        faces = faces[:, ::-1].copy()
        loops = loops[:, ::-1].copy()
        if corner is not None:
            corner = corner[:, ::-1].copy()
        if corner_uv is not None:
            corner_uv = corner_uv[:, ::-1].copy()
    return _Tris(vertices, faces, loops, open_edges, mesh_name, corner, corner_uv)


def _split_by_normal(vertices, faces, corner_normals, tol=1e-5):
    """One vertex per (position, corner normal): smooth meshes stay as they are.

    Where a mesh is flat-shaded or has sharp edges, a vertex has several corner normals; each gets
    its own copy of the vertex so that per-vertex normals reproduce Blender's shading.
    """
    vid = faces.ravel()
    cn = corner_normals.reshape(-1, 3)
    q = np.round(cn / tol).astype(np.int64)
    key = np.column_stack([vid, q])
    uniq, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    if uniq.shape[0] == vertices.shape[0] and np.array_equal(uniq[:, 0], np.arange(vertices.shape[0])):
        # Every vertex has one normal (or is unused): keep the mesh's own vertex order.
        normals = np.zeros_like(vertices)
        normals[vid] = cn
        return vertices, faces, normals
    new_vertices = vertices[uniq[:, 0]]
    new_normals = cn[first]
    return new_vertices, inverse.reshape(faces.shape).astype(np.int64), new_normals


def read_glass(obj, depsgraph=None) -> Glass:
    """A glass object as a :class:`Glass` (world space, float64, split where shading is flat)."""
    t = _read_tris(obj, depsgraph, "glass", normals=True)
    mats = _materials(obj)
    gm = next((g for g in (glass_material(m) for m in mats) if g is not None), None)
    material = next((m for m in mats if glass_material(m) is not None), mats[0] if mats else None)
    model_prop = _prop(obj, material, "caustic_model")
    if gm is None and model_prop is None:
        raise SceneError(
            f"The glass '{obj.name}' has no transmissive or mirror material "
            "(use a Glass BSDF, a Principled BSDF with Transmission, or a metallic one)."
        )
    if gm is None:
        gm = GlassMaterial("SOLID", 1.5, source=f"custom property of '{obj.name}'")
    model = gm.model
    if model == "SOLID" and t.open_edges:
        model = "SHEET"  # an open surface (a water sheet) has one interface
    if model_prop is not None:
        model = str(model_prop).upper()
        if model not in ("SOLID", "SHEET", "MIRROR"):
            raise SceneError(
                f"The glass '{obj.name}' has caustic_model '{model_prop}'; use SOLID, SHEET or MIRROR."
            )
    ior = _prop(obj, material, "caustic_ior")
    ior = gm.ior if ior is None else ior
    absorption = _prop(obj, material, "caustic_absorption")
    absorption = gm.absorption if absorption is None else absorption
    if np.any(np.asarray(absorption, dtype=np.float64) < 0):
        raise SceneError(f"The glass '{obj.name}' has a negative absorption.")
    if model != "MIRROR" and np.any(np.asarray(ior, dtype=np.float64) <= 0):
        raise SceneError(f"The glass '{obj.name}' has a non-positive IOR.")
    vertices, faces, normals = _split_by_normal(t.vertices, t.faces, t.corner_normals)
    return Glass(
        vertices=vertices,
        faces=faces,
        normals=normals,
        ior=ior,
        absorption=absorption,
        color=np.asarray(gm.color, dtype=np.float64),
        model=model,
        name=obj.name,
    )


def read_receiver(obj, depsgraph=None) -> Receiver:
    """The receiver with its active UV map per loop-triangle corner."""
    if obj is not None and obj.type == "MESH" and obj.data.polygons and not obj.data.uv_layers:
        raise SceneError(f"The receiver '{obj.name}' has no UV map: add one (UV > Unwrap) to bake into.")
    t = _read_tris(obj, depsgraph, "receiver", uv=True)
    return Receiver(vertices=t.vertices, faces=t.faces, uv=t.uv, name=obj.name)


def _light_area(data) -> float:
    """Cycles' ``Light::area`` (scene/light.cpp): what an unnormalised light's power is times."""
    if data.type in ("POINT", "SPOT"):
        r = float(data.shadow_soft_size)
        return 4.0 * np.pi * r * r if r > 0 else 4.0
    if data.type == "SUN":
        h = 0.5 * float(data.angle)
        return np.pi * np.sin(h) ** 2 if h > 0 else 1.0
    return 1.0  # area lights: their world area, applied by the caller


def _is_portal(data) -> bool:
    """Cycles' portal flag, read without creating the light's Cycles settings (reading
    ``data.cycles`` the first time would add them to the file)."""
    if hasattr(data, "bl_system_properties_get"):  # Blender 5.0: add-on settings are system properties
        system = data.bl_system_properties_get()
        stored = system.get("cycles") if system is not None else None
    else:
        stored = data.get("cycles")
    return bool(stored.get("is_portal", False)) if stored is not None else False


def light_problem(obj, glass_objects=()) -> str | None:
    """The sentence that says why ``obj`` cannot light the glass, or None (cheap: the panel runs it).

    Not a light; an area light that is a portal or has no size; an area or spot light whose
    lit side or cone misses every glass object's bounding box.
    """
    if obj.type != "LIGHT":
        return f"The light '{obj.name}' is a {obj.type.lower()} object, not a light."
    data = obj.data
    if data.type not in LIGHT_TYPES:
        kind = data.type.lower()
        return f"The light '{obj.name}' is a {kind} light; caustics need a point, spot, sun or area light."
    if data.type == "AREA" and _is_portal(data):
        return f"The area light '{obj.name}' is a portal, which emits nothing; pick a light."
    if data.type == "AREA" and not (data.size > 0 and (data.shape in ("SQUARE", "DISK") or data.size_y > 0)):
        return f"The area light '{obj.name}' has no size; give it a size above zero."
    if data.type in ("AREA", "SPOT") and glass_objects:
        M = np.array(obj.matrix_world, dtype=np.float64)
        p = M[:3, 3]
        d = M[:3, :3] @ np.array([0.0, 0.0, -1.0])
        nd = np.linalg.norm(d)
        if nd == 0:
            return f"The light '{obj.name}' is scaled to zero, so it has no direction."
        d /= nd
        corners = []
        for g in glass_objects:
            if g.type == "MESH":
                G = np.array(g.matrix_world, dtype=np.float64)
                bb = np.array([list(c) for c in g.bound_box], dtype=np.float64)
                corners.append(bb @ G[:3, :3].T + G[:3, 3])
        if corners:
            v = np.concatenate(corners) - p
            if data.type == "AREA" and (v @ d <= 0).all():
                return (
                    f"The area light '{obj.name}' faces away from the glass; turn it so that its arrow "
                    "points at the glass."
                )
            if data.type == "SPOT":
                c = 0.5 * (v.min(axis=0) + v.max(axis=0))
                r = float(np.linalg.norm(v - c, axis=1).max()) + float(data.shadow_soft_size)
                dist = float(np.linalg.norm(c))
                if dist > r:
                    off = np.arccos(np.clip((c / dist) @ d, -1.0, 1.0))
                    if off - np.arcsin(r / dist) > 0.5 * float(data.spot_size):
                        return (
                            f"The spot light '{obj.name}' points away from the glass (its cone misses it); "
                            "aim it at the glass or widen its spot size."
                        )
    return None


def read_light(obj, depsgraph=None) -> Light:
    """A point, spot, sun or area light object as a :class:`Light`, with its size, as Cycles reads it.

    Blender's ``energy`` times ``2 ** exposure`` (Blender 4.3+) is the power P (point, spot, area)
    or the strength S (sun); the colour is ``color`` times the temperature colour where
    ``use_temperature`` is on; a light with Normalize off (Blender 4.3+) is as bright as a
    normalised one of P times Cycles' light area. Point and spot: ``shadow_soft_size`` is the
    radius, ``use_soft_falloff`` the model (a disk facing the lit point, or a sphere). Sun:
    ``angle``. Area: shape, ``size`` / ``size_y`` times the object's scale along its local X / Y,
    ``spread``.
    """
    if obj is None:
        raise SceneError("No light given: select a point, spot, sun or area light.")
    problem = light_problem(obj)
    if problem:
        raise SceneError(problem)
    data = obj.data
    M = _world_matrix(obj, _depsgraph(depsgraph))
    if not np.isfinite(M).all():
        raise SceneError(f"The light '{obj.name}' has a NaN or infinite transform.")
    direction = M[:3, :3] @ np.array([0.0, 0.0, -1.0])
    if np.linalg.norm(direction) == 0:
        raise SceneError(f"The light '{obj.name}' is scaled to zero, so it has no direction.")
    energy = float(data.energy) * 2.0 ** float(getattr(data, "exposure", 0.0))
    if not np.isfinite(energy) or energy < 0:
        raise SceneError(f"The light '{obj.name}' has a negative or invalid power.")
    color = np.array(data.color, dtype=np.float64)
    if getattr(data, "use_temperature", False):
        color = color * np.array(data.temperature_color, dtype=np.float64)
    normalize = bool(getattr(data, "normalize", True))
    kw = {}
    if data.type == "AREA":
        su = float(data.size) * float(np.linalg.norm(M[:3, 0]))
        sv = float(data.size_y if data.shape in ("RECTANGLE", "ELLIPSE") else data.size)
        sv *= float(np.linalg.norm(M[:3, 1]))
        if not (su > 0 and sv > 0):
            raise SceneError(f"The area light '{obj.name}' has no size; give it a size above zero.")
        area = su * sv * (np.pi / 4 if data.shape in ("DISK", "ELLIPSE") else 1.0)
        kw.update(
            shape=data.shape,
            size=su,
            size_y=sv,
            spread=float(data.spread),
            axis_u=M[:3, 0].copy(),
            power=energy * (1.0 if normalize else area),
        )
    elif data.type == "SUN":
        kw.update(
            strength=energy * (1.0 if normalize else _light_area(data)), power=0.0, angle=float(data.angle)
        )
    else:
        kw.update(
            power=energy * (1.0 if normalize else _light_area(data)),
            radius=float(data.shadow_soft_size),
            soft_falloff=bool(getattr(data, "use_soft_falloff", True)),
        )
    if data.type == "SPOT":
        kw["spot_size"] = float(data.spot_size)
        kw["spot_blend"] = float(data.spot_blend)
    return Light(
        kind=data.type,
        position=M[:3, 3].copy(),
        direction=direction,
        color=color,
        name=obj.name,
        **kw,
    )


def scene_from_objects(glass_objects, light_object, receiver_object, depsgraph=None) -> CausticScene:
    """Read the three roles into a :class:`CausticScene`; raises :class:`SceneError` (one sentence).

    ``light_object`` is one light object or a list of them (each baked, the images summed);
    ``receiver_object`` one mesh or a list (a bake into several at once, each its own image)."""
    glass_objects = list(glass_objects or [])
    if not glass_objects:
        raise SceneError(
            "No glass object given: select a mesh with a glass, transmissive or mirror material."
        )
    if receiver_object is not None and any(g == receiver_object for g in glass_objects):
        raise SceneError(f"'{receiver_object.name}' cannot be both the glass and the receiver.")
    depsgraph = _depsgraph(depsgraph)
    several = isinstance(light_object, (list, tuple))
    if several and not light_object:
        raise SceneError("No light given: the light collection has no lights.")
    lights = [read_light(o, depsgraph) for o in (light_object if several else [light_object])]
    glasses = [read_glass(g, depsgraph) for g in glass_objects]
    rec_objs = list(receiver_object) if isinstance(receiver_object, (list, tuple)) else [receiver_object]
    if not rec_objs:
        raise SceneError("No receiver given: the receiver collection has no meshes.")
    for r in rec_objs:
        if any(g == r for g in glass_objects):
            raise SceneError(f"'{r.name}' cannot be both the glass and a receiver.")
    receivers = [read_receiver(o, depsgraph) for o in rec_objs]
    return CausticScene(
        glasses=glasses,
        light=lights[0],
        receiver=receivers[0],
        lights=lights if len(lights) > 1 else [],
        receivers=receivers if len(receivers) > 1 else [],
    )


# --- roles ---------------------------------------------------------------------------------------------


@dataclass
class Roles:
    glass: list
    light: object
    receiver: object
    #: every light of a bake with several (a Light Collection); empty: just ``light``, its first
    lights: list = field(default_factory=list)
    #: every receiver of a bake into several (a Receiver Collection); empty: just ``receiver``, its first
    receivers: list = field(default_factory=list)

    @property
    def all_lights(self) -> list:
        return list(self.lights) if self.lights else ([self.light] if self.light is not None else [])

    @property
    def all_receivers(self) -> list:
        return (
            list(self.receivers) if self.receivers else ([self.receiver] if self.receiver is not None else [])
        )

    def names(self) -> dict:
        out = {
            "glass": [g.name for g in self.glass],
            "light": self.light.name if self.light else None,
            "receiver": self.receiver.name if self.receiver else None,
        }
        if self.lights:
            out["lights"] = [o.name for o in self.lights]
        if self.receivers:
            out["receivers"] = [o.name for o in self.receivers]
        return out


def _pick_light(lights, where):
    usable = [o for o in lights if o.data.type in LIGHT_TYPES]
    if len(usable) == 1:
        return usable[0]
    if not usable:
        if lights:
            return lights[0]  # read_light() says why it cannot be used
        raise SceneError(f"{where} has no light.")
    names = ", ".join(sorted(o.name for o in usable))
    raise SceneError(f"{where} has several lights ({names}): pick one, or put them in a Light Collection.")


def roles_from_selection(context) -> Roles:
    """The simple rule of this version: the selected light, selected glass meshes, the active mesh.

    Glass = selected meshes with a transmissive or mirror material; receiver = the active mesh if it
    is not glass, else the one selected non-glass mesh; light = the selected light (or the scene's
    only point/spot/sun light when none is selected).
    """
    selected = list(context.selected_objects)
    active = context.active_object
    glass = [o for o in selected if is_glass_object(o)]
    if not glass:
        raise SceneError("Select the glass: a mesh with a glass, transmissive or mirror material.")
    others = [o for o in selected if o.type == "MESH" and o not in glass]
    if active is not None and active.type == "MESH" and active not in glass:
        receiver = active
    elif len(others) == 1:
        receiver = others[0]
    elif not others:
        raise SceneError("Select the receiver too: a mesh with a UV map, made active.")
    else:
        raise SceneError("Several meshes could be the receiver: make the receiver the active object.")
    lights = [o for o in selected if o.type == "LIGHT"]
    if not lights:
        lights = [o for o in context.scene.objects if o.type == "LIGHT"]
        light = _pick_light(lights, "The scene")
    else:
        light = _pick_light(lights, "The selection")
    return Roles(glass, light, receiver)


def roles_from_names(glass_names, light_name, receiver_name, objects, where="the scene") -> Roles:
    """Roles from object names (the command line); missing names are guessed when unambiguous."""
    by_name = {o.name: o for o in objects}

    def get(name, role):
        obj = by_name.get(name)
        if obj is None:
            kind = "LIGHT" if role == "light" else "MESH"
            options = sorted(o.name for o in objects if o.type == kind)
            hint = f" ({', '.join(options[:10])})" if options else ""
            raise SceneError(f"No object named '{name}' in {where} for the {role}{hint}.")
        return obj

    if glass_names:
        glass = [get(n, "glass") for n in glass_names]
        for g in glass:
            if g.type != "MESH":
                raise SceneError(f"The glass '{g.name}' is a {g.type.lower()} object, not a mesh.")
    else:
        glass = [o for o in objects if is_glass_object(o)]
        if not glass:
            raise SceneError(f"{where[0].upper() + where[1:]} has no glass object: name one with --glass.")
    if light_name:
        light = get(light_name, "light")
    else:
        light = _pick_light([o for o in objects if o.type == "LIGHT"], where[0].upper() + where[1:])
    if isinstance(receiver_name, (list, tuple)) and len(receiver_name) > 1:
        receivers = [get(n, "receiver") for n in receiver_name]
        return Roles(glass, light, receivers[0], receivers=receivers)
    if isinstance(receiver_name, (list, tuple)):
        receiver_name = receiver_name[0] if receiver_name else None
    if receiver_name:
        receiver = get(receiver_name, "receiver")
    else:
        rest = [o for o in objects if o.type == "MESH" and o not in glass and o.data.uv_layers]
        rest = [o for o in rest if not is_glass_object(o)]  # glass is no receiver to guess
        if not rest:
            odd = [g.name for g in glass if not is_glass_object(g)]
            why = f" ('{odd[0]}' is named as glass, though its material is not glass)" if odd else ""
            msg = f"No mesh with a UV map is left to be the receiver{why}: name one with --receiver."
            raise SceneError(msg)
        if len(rest) > 1:
            names = ", ".join(sorted(o.name for o in rest)[:10])
            msg = f"Name the receiver with --receiver: {len(rest)} meshes with UVs could be it ({names})."
            raise SceneError(msg)
        receiver = rest[0]
    return Roles(glass, light, receiver)


# --- the bake, Blender side ---------------------------------------------------------------------------


def caustic_image_name(receiver_name: str) -> str:
    """The Blender image a receiver's caustic goes into (reused on every re-bake)."""
    return f"{receiver_name}_caustics"


def result_dict(result, **extra) -> dict:
    """The ``--json`` object of a caustic bake (flux in W, time in s)."""
    out = {
        "seconds": float(result.seconds),
        "rays": int(result.rays),
        "size": int(result.size),
        "backend": str(result.backend),
        "flux_emitted": float(result.flux_emitted),
        "flux_received": float(result.flux_received),
        "flux_dropped": float(result.flux_dropped),
    }
    out.update(extra)
    return out


def light_sample_text(result) -> str:
    """How many light samples a bake used, for the report and the panel: '1 light sample', '25
    light samples (up to 5 per axis over 'Lamp', 103x103 rays each)', or per light for several."""
    extra = getattr(result, "extra", None)
    books = extra.get("lights") if isinstance(extra, dict) else None
    if not books:
        return "1 light sample"
    total = sum(int(b["samples"]) for b in books)
    noun = "light sample" if total == 1 else "light samples"
    if len(books) == 1:
        b = books[0]
        if b["samples"] == 1:
            return f"1 {noun}"
        k, n = b["samples_per_axis"], b["rays_per_sample"]
        return f"{total} {noun} (up to {k} per axis over '{b['name']}', {n}x{n} rays each)"
    parts = ", ".join(f"'{b['name']}' {b['samples']}" for b in books)
    return f"{len(books)} lights, {total} {noun} ({parts})"


def result_summary(result, receiver_name: str) -> str:
    """One line for a report: where, how many rays and texels, how long, and the flux books
    (and the bake's ``extra['warning']``, where it has one)."""
    text = (
        f"Baked caustics on '{receiver_name}': {result.rays}x{result.rays} rays into "
        f"{result.size}x{result.size} texels in {result.seconds:.2f} s ({result.backend}); "
        f"of {result.flux_emitted:.4g} W of light into the glass, {result.flux_received:.4g} W received, "
        f"{result.flux_dropped:.4g} W passed the receiver by; {light_sample_text(result)}"
    )
    extra = getattr(result, "extra", None)
    warning = extra.get("warning") if isinstance(extra, dict) else None
    if warning:
        text += f". WARNING: {warning}"
    return text


def bake_available() -> bool:
    """Whether the computation (``caustic_addon.bake``) can be imported here."""
    try:
        from ..bake import bake_caustics  # noqa: F401
    except ModuleNotFoundError as exc:
        if exc.name != f"{_PARENT}.bake":
            raise
        return False
    return True


def run_bake(scene, settings, backend: str = "auto"):
    """Call the computation (``caustic_addon.bake.bake_caustics``) and check what it hands back."""
    import time

    try:
        from ..bake import bake_caustics
    except ModuleNotFoundError as exc:
        if exc.name != f"{_PARENT}.bake":
            raise
        msg = "The caustic bake (caustic_addon.bake) is not part of this installation yet."
        raise SceneError(msg) from exc

    from ..gpu.host import GPUUnavailable

    t0 = time.perf_counter()
    try:
        result = bake_caustics(scene, settings, backend=backend)
    except NotImplementedError as exc:
        text = str(exc).strip() or f"The {backend} backend cannot bake caustics yet."
        raise SceneError(text[0].upper() + text[1:].rstrip(".") + ".") from exc
    except GPUUnavailable as exc:
        # No GL context for the asked backend: the user can pick another, so say it as a bad input.
        raise SceneError(
            str(exc).strip().splitlines()[0] if str(exc).strip() else "No GPU backend can draw here."
        ) from exc
    if not result.seconds:
        result.seconds = time.perf_counter() - t0
    image = np.asarray(result.image)
    if image.ndim != 3 or image.shape[2] < 3 or image.shape[0] != image.shape[1]:
        raise SceneError(f"The caustic bake returned an image of shape {image.shape}, not (size, size, 3).")
    result.rays = result.rays or settings.rays
    result.size = result.size or image.shape[0]
    return result

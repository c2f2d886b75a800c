"""Blender glue for the UV-space curvature bake: mesh + active UV map in, float images (and EXR) out.

The bake itself is :func:`caustic_addon.gpu.passes.uv_curvature.bake_uv_curvature` (numpy in,
numpy out, on either GPU host); this module reads what it needs from a Blender object and writes
the result back, so that the operator ``caustic.bake_curvature`` and ``python -m caustic_addon
curvature --space uv`` do exactly the same thing.

What is read (:func:`read_uv_mesh`):

* loop triangles of the evaluated mesh (modifiers applied unless asked otherwise), world-space
  positions in float64 *with* the translation (the pass works about a local origin, so an object
  10 km from the world origin keeps its precision);
* the active UV map per face corner (loop triangle -> loop -> UV layer data), so seams, where a
  vertex has several UVs, stay exact;
* smooth vertex normals with Max's weights (:func:`caustic_addon.core.curvature.vertex_normals`),
  computed on the world-space positions, with vertices at the same position welded for the normals
  only (so that meshes split along their UV seams, as OBJ/FBX imports often are, get the same
  normal on both sides of a seam). Blender's own split/custom normals and sharp edges are ignored
  on purpose: curvature is that of the smooth surface the triangles approximate.

No UV map: :class:`BakeError` with one sentence, or, when the caller asks (``generate_uv``), a UV
map named ``CausticUV`` is added to the object's mesh data with Blender's Smart UV Project and
made active, so the baked images line up with a UV map the object really has (a map made on a
throw-away copy would be useless for texturing). It is undoable with the operator and saved with
the file like any UV map.

What is written (:func:`store_images`): two float, non-colour images ``<object>_mean_curvature``
and ``<object>_gaussian_curvature`` with the value in R, G and B and the coverage mask in A (1
where the texel has its own estimate, 0 in the dilated margin and outside the islands); they are
reused (resized if needed) on every re-bake, and packed so they survive saving. On request an EXR
file with channels ``H``, ``K``, ``A`` whose first scanline is the top of the image (v = 1), via
:func:`caustic_addon.blender.imageio.write_exr`.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import numpy as np

from .mesh_curvature import BakeError, check_mesh_object

MEAN_IMAGE_SUFFIX = "_mean_curvature"
GAUSSIAN_IMAGE_SUFFIX = "_gaussian_curvature"
GENERATED_UV_MAP = "CausticUV"


def _max_id_name_bytes() -> int:
    """How long an ID name may be: 255 bytes from Blender 4.3 on, 63 before (4.2 LTS)."""
    import bpy

    return 255 if bpy.app.version >= (4, 3, 0) else 63


MAX_SIZE = 16384
BACKENDS = ("auto", "blender", "moderngl")


@dataclass
class UVMeshArrays:
    """A triangulated mesh with per-corner UVs, in world space (translation included)."""

    vertices: np.ndarray  # (n, 3) float64
    normals: np.ndarray  # (n, 3) float64, unit (Max weights)
    faces: np.ndarray  # (m, 3) int64
    uv: np.ndarray  # (m, 3, 2) float64, active UV map per corner
    uv_map: str
    outside: float  # fraction of corners whose UV lies outside [0, 1]^2


@dataclass
class UVCurvatureBake:
    """What a UV bake did, for reports, the panel and ``--json``."""

    object_name: str
    size: int
    margin: int
    backend: str
    uv_map: str
    generated_uv: bool
    seconds: float
    coverage: float  # fraction of texels with their own estimate
    H_min: float
    H_max: float
    K_min: float
    K_max: float
    images: list = field(default_factory=list)
    exr: str | None = None
    outside: float = 0.0

    def as_dict(self) -> dict:
        return {
            "object": self.object_name,
            "space": "uv",
            "seconds": self.seconds,
            "size": self.size,
            "margin": self.margin,
            "backend": self.backend,
            "uv_map": self.uv_map,
            "generated_uv": self.generated_uv,
            "coverage": self.coverage,
            "H_min": self.H_min,
            "H_max": self.H_max,
            "K_min": self.K_min,
            "K_max": self.K_max,
            "images": list(self.images),
            "exr": self.exr,
        }

    def summary_lines(self) -> list[str]:
        lines = [
            f"{self.object_name}: {self.size}x{self.size} on '{self.uv_map}'"
            + (" (generated)" if self.generated_uv else ""),
            f"coverage {100 * self.coverage:.1f}%",
            f"H: {self.H_min:.4g} to {self.H_max:.4g}",
            f"K: {self.K_min:.4g} to {self.K_max:.4g}",
            f"{self.seconds * 1000:.0f} ms ({self.backend})",
        ]
        if self.exr:
            lines.append(os.path.basename(self.exr))
        return lines

    def summary(self) -> str:
        text = (
            f"Baked UV curvature of '{self.object_name}' at {self.size}x{self.size} ({self.backend}): "
            f"coverage {100 * self.coverage:.1f}%, H in [{self.H_min:.4g}, {self.H_max:.4g}], "
            f"K in [{self.K_min:.4g}, {self.K_max:.4g}] in {self.seconds * 1000:.0f} ms"
        )
        if self.exr:
            text += f", written to {self.exr}"
        return text

    def warnings(self) -> list[str]:
        out = []
        if self.outside > 0:
            out.append(
                f"{100 * self.outside:.1f}% of the UV corners of '{self.uv_map}' lie outside the 0-1 square "
                "and are not baked"
            )
        return out


# --- names and paths ---------------------------------------------------------------------------------


def _truncate_utf8(text: str, limit: int) -> str:
    data = text.encode("utf-8")
    if len(data) <= limit:
        return text
    return data[:limit].decode("utf-8", errors="ignore")


def image_names(object_name: str) -> tuple[str, str]:
    """Names of the mean and Gaussian images of an object, short enough that Blender keeps them
    as given (a name Blender truncated would not be found again on re-bake, leaking an image)."""
    room = _max_id_name_bytes() - len(GAUSSIAN_IMAGE_SUFFIX.encode())
    base = _truncate_utf8(object_name, room)
    return base + MEAN_IMAGE_SUFFIX, base + GAUSSIAN_IMAGE_SUFFIX


def resolve_output_path(path: str, object_name: str) -> str:
    """An EXR path from a user's setting, resolved as Blender resolves paths.

    ``//`` is relative to the saved .blend file (an unsaved file is an error, since its folder is
    unknown); a folder (an existing one, or a path ending in a separator) gets
    ``<object>_curvature.exr``; a name without an extension gets ``.exr``.
    """
    import bpy

    if path.startswith("//") and not bpy.data.filepath:
        raise BakeError(
            f"The output path '{path}' is relative to the .blend file, which is not saved yet: "
            "save it first or give an absolute path."
        )
    full = bpy.path.abspath(path)
    if full.endswith(("/", "\\")) or os.path.isdir(full):
        full = os.path.join(full, bpy.path.clean_name(object_name) + "_curvature.exr")
    elif not os.path.splitext(full)[1]:
        full += ".exr"
    return os.path.normpath(full)


# --- reading -------------------------------------------------------------------------------------------


def _smooth_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Max-weighted unit vertex normals, welded by position, with a fallback where they cancel."""
    from ..core.curvature import MeshError, prepare_mesh, vertex_normals

    welded, inverse = np.unique(vertices, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    try:
        v, f, _origin, _dropped = prepare_mesh(welded, inverse[faces])
    except MeshError as exc:
        raise BakeError(str(exc)) from exc
    if f.shape[0] == 0:
        raise BakeError("The mesh has no faces with area.")
    nrm, valid = vertex_normals(v, f, "max")
    if not valid.all():
        # The two sides of a sheet cancel: area weights may not, else any normal beats a NaN.
        area, avalid = vertex_normals(v, f, "area")
        nrm[~valid] = np.where(avalid[~valid, None], area[~valid], (0.0, 0.0, 1.0))
    return nrm[inverse]


def read_uv_mesh(obj, depsgraph=None) -> UVMeshArrays:
    """Triangles, world positions (float64), Max vertex normals and the active UV map per corner.

    ``depsgraph`` given: the evaluated mesh (modifiers applied), else the mesh data as it is.
    Raises BakeError (one sentence) for a mesh with no faces, no UV map, NaN coordinates or UVs.
    """
    check_mesh_object(obj)
    if obj.mode == "EDIT":
        obj.update_from_editmode()
    obj_eval = obj.evaluated_get(depsgraph) if depsgraph is not None else obj
    mesh = obj_eval.to_mesh()
    try:
        n = len(mesh.vertices)
        mesh.calc_loop_triangles()
        m = len(mesh.loop_triangles)
        if n == 0 or m == 0:
            raise BakeError(f"'{obj.name}' has no faces, so it has no curvature to bake.")
        layer = mesh.uv_layers.active
        if layer is None:
            raise BakeError(
                f"'{obj.name}' has no UV map to bake into: add one (UV > Unwrap) or turn on "
                "'Generate UV Map' (--generate-uv on the command line)."
            )
        uv_map = layer.name
        co = np.empty(n * 3, dtype=np.float32)
        mesh.vertices.foreach_get("co", co)
        tri = np.empty(m * 3, dtype=np.int32)
        mesh.loop_triangles.foreach_get("vertices", tri)
        loops = np.empty(m * 3, dtype=np.int32)
        mesh.loop_triangles.foreach_get("loops", loops)
        loop_uv = np.empty(len(mesh.loops) * 2, dtype=np.float32)
        layer.uv.foreach_get("vector", loop_uv)
    finally:
        obj_eval.to_mesh_clear()
    co = co.reshape(n, 3).astype(np.float64)
    if not np.isfinite(co).all():
        raise BakeError(f"'{obj.name}' has NaN or infinite vertex coordinates.")
    loop_uv = loop_uv.reshape(-1, 2).astype(np.float64)
    M = np.array(obj.matrix_world, dtype=np.float64)
    L = M[:3, :3]
    if not np.isfinite(M).all() or abs(np.linalg.det(L)) < 1e-300:
        raise BakeError(f"'{obj.name}' has a degenerate or non-finite transform.")
    vertices = co @ L.T + M[:3, 3]
    faces = tri.reshape(m, 3).astype(np.int64)
    corner_uv = loop_uv[loops.reshape(m, 3)]
    if not np.isfinite(corner_uv).all():
        raise BakeError(f"The UV map '{uv_map}' of '{obj.name}' has NaN or infinite coordinates.")
    if np.linalg.det(L) < 0.0:
        # A mirroring transform turns the winding inside out; reverse it so normals point outward.
        faces = faces[:, ::-1].copy()
        corner_uv = corner_uv[:, ::-1].copy()
    normals = _smooth_normals(vertices, faces)
    flat = corner_uv.reshape(-1, 2)
    outside = float(np.mean(((flat < 0.0) | (flat > 1.0)).any(axis=1)))
    return UVMeshArrays(vertices, normals, faces, corner_uv, uv_map, outside)


def generate_uv_map(obj, island_margin: float = 0.02) -> str:
    """Add a UV map ``CausticUV`` to ``obj``'s mesh with Smart UV Project and make it active.

    Only for a mesh with no UV map at all (a mesh that has one keeps it: we never overwrite a
    user's UVs). The object must be in the current view layer (Edit Mode is needed for the
    unwrap); the active object, selection and mode are restored afterwards. Returns the map's name.
    """
    import bpy

    check_mesh_object(obj)
    me = obj.data
    if me.uv_layers.active is not None:
        return me.uv_layers.active.name
    view_layer = bpy.context.view_layer
    if view_layer.objects.get(obj.name) is None:
        raise BakeError(
            f"'{obj.name}' is not in the current view layer, so no UV map can be generated for it."
        )
    if len(me.polygons) == 0:
        raise BakeError(f"'{obj.name}' has no faces, so it has no curvature to bake.")
    prev_active = view_layer.objects.active
    prev_selected = [o for o in view_layer.objects if o.select_get()]
    was_edit = obj.mode == "EDIT"
    layer = me.uv_layers.new(name=GENERATED_UV_MAP)
    if layer is None:
        raise BakeError(f"The mesh of '{obj.name}' cannot take another UV map.")
    me.uv_layers.active = layer
    name = layer.name
    try:
        override = dict(
            active_object=obj,
            object=obj,
            edit_object=obj,
            selected_objects=[obj],
            selected_editable_objects=[obj],
        )
        view_layer.objects.active = obj
        with bpy.context.temp_override(**override):
            if not was_edit:
                bpy.ops.object.mode_set(mode="EDIT")
            # Smart UV Project unwraps the selected faces: select all, restore nothing (the
            # selection in Edit Mode is not something a bake should care to keep).
            bpy.ops.mesh.select_all(action="SELECT")
            bpy.ops.uv.smart_project(island_margin=island_margin, scale_to_bounds=False)
            if not was_edit:
                bpy.ops.object.mode_set(mode="OBJECT")
    except RuntimeError as exc:
        layer = me.uv_layers.get(name)
        if layer is not None and not was_edit:
            me.uv_layers.remove(layer)
        raise BakeError(f"Could not generate a UV map for '{obj.name}': {str(exc).strip()}") from exc
    finally:
        view_layer.objects.active = prev_active
        for o in view_layer.objects:
            o.select_set(o in prev_selected)
    return name


# --- writing -------------------------------------------------------------------------------------------


def _plane(value: np.ndarray, coverage: np.ndarray) -> np.ndarray:
    return np.stack([value, value, value, coverage], axis=-1)


def store_images(object_name: str, result) -> list[str]:
    """Write ``result`` (a UVCurvature) into the object's two float non-colour images (reused)."""
    from .imageio import to_blender_image

    names = image_names(object_name)
    H = np.where(result.filled, result.H, 0.0)
    K = np.where(result.filled, result.K, 0.0)
    out = []
    for name, value in zip(names, (H, K), strict=True):
        img = to_blender_image(name, _plane(value, result.coverage))
        out.append(img.name)
    return out


def write_curvature_exr(path: str, result) -> str:
    """EXR with channels H, K, A (coverage); the file's first scanline is v = 1 (write_exr flips)."""
    from .imageio import ImageIOError, write_exr

    H = np.where(result.filled, result.H, 0.0)
    K = np.where(result.filled, result.K, 0.0)
    try:
        return write_exr(
            path,
            {"H": H, "K": K, "A": result.coverage},
            attributes={"caustic_content": "curvature H [1/m], K [1/m^2], A coverage"},
        )
    except ImageIOError as exc:
        raise BakeError(str(exc)) from exc


# --- the bake --------------------------------------------------------------------------------------------


def check_settings(size: int, margin: int, backend: str) -> None:
    if not isinstance(size, (int, np.integer)) or not 2 <= size <= MAX_SIZE:
        raise BakeError(f"The bake size must be a whole number from 2 to {MAX_SIZE}, got {size}.")
    if not isinstance(margin, (int, np.integer)) or not 0 <= margin <= 1024:
        raise BakeError(f"The bake margin must be a whole number of pixels from 0 to 1024, got {margin}.")
    if backend not in BACKENDS:
        raise BakeError(f"Unknown GPU backend '{backend}': use one of {', '.join(BACKENDS)}.")


def bake_uv_curvature(
    obj,
    *,
    size: int = 1024,
    margin: int = 16,
    backend: str = "auto",
    use_modifiers: bool = True,
    generate_uv: bool = False,
    exr_path: str | None = None,
    images: bool = True,
):
    """Bake H, K and coverage of ``obj`` into its active UV map; returns (UVCurvatureBake, UVCurvature).

    ``exr_path`` is a file-system path (resolve Blender paths with :func:`resolve_output_path`
    first). Nothing is written (no image, no file, no UV map) when the inputs are bad; the images
    are written only after the GPU pass succeeded, so a failed bake leaves the previous ones.
    Raises BakeError with one sentence.
    """
    import bpy

    from ..gpu.host import GPUUnavailable, get_host
    from ..gpu.passes.uv_curvature import bake_uv_curvature as gpu_bake

    check_mesh_object(obj)
    check_settings(size, margin, backend)
    t0 = time.perf_counter()
    generated = False
    if generate_uv and obj.data.uv_layers.active is None:
        generate_uv_map(obj)
        generated = True
    # Evaluating also brings matrix_world of freshly made or moved objects up to date.
    depsgraph = bpy.context.evaluated_depsgraph_get()
    depsgraph = depsgraph if use_modifiers else None
    arrays = read_uv_mesh(obj, depsgraph)
    try:
        host = get_host(backend)
    except GPUUnavailable as exc:
        raise BakeError(str(exc)) from exc
    try:
        host_name = host.name
        result = gpu_bake(host, arrays.vertices, arrays.normals, arrays.uv, arrays.faces, size, margin)
    except (RuntimeError, ValueError) as exc:
        raise BakeError(f"The UV bake of '{obj.name}' failed on the {backend} GPU backend: {exc}") from exc
    finally:
        host.close()
    covered = result.coverage > 0
    if not covered.any():
        raise BakeError(
            f"The UV map '{arrays.uv_map}' of '{obj.name}' covers no texel of the 0-1 square "
            "(UVs outside it, e.g. UDIM tiles, are not baked)."
        )
    if exr_path:
        exr_path = write_curvature_exr(os.path.abspath(exr_path), result)
    names = store_images(obj.name, result) if images else []
    seconds = time.perf_counter() - t0

    def _range(x):
        x = x[covered & np.isfinite(x)]
        return (float(x.min()), float(x.max())) if x.size else (0.0, 0.0)

    h_lo, h_hi = _range(result.H)
    k_lo, k_hi = _range(result.K)
    info = UVCurvatureBake(
        object_name=obj.name,
        size=int(size),
        margin=int(margin),
        backend=host_name,
        uv_map=arrays.uv_map,
        generated_uv=generated,
        seconds=seconds,
        coverage=float(covered.mean()),
        H_min=h_lo,
        H_max=h_hi,
        K_min=k_lo,
        K_max=k_hi,
        images=names,
        exr=exr_path or None,
        outside=arrays.outside,
    )
    return info, result

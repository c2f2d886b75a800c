"""Glue between Blender data and the bpy-free core: read a mesh into numpy, write attributes back.

Everything that touches ``bpy`` for curvature lives here, so the operator and the command line
call the same functions. ``bpy`` is imported by the caller's process already; this module only
uses the objects it is handed.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

MEAN_ATTRIBUTE = "mean_curvature"
GAUSSIAN_ATTRIBUTE = "gaussian_curvature"


class BakeError(ValueError):
    """A bake could not run; the message is one sentence a user can act on."""


@dataclass
class MeshArrays:
    """A triangulated mesh in world orientation and scale (translation left out)."""

    vertices: np.ndarray  # (n, 3) float64
    faces: np.ndarray  # (m, 3) int64, loop triangles
    original_vertex_count: int


@dataclass
class CurvatureBake:
    """What a curvature bake did, for reports, the panel and ``--json``."""

    object_name: str
    vertices: int
    faces: int
    seconds: float
    H_min: float
    H_max: float
    K_min: float
    K_max: float
    invalid_vertices: int

    def as_dict(self) -> dict:
        return {
            "object": self.object_name,
            "seconds": self.seconds,
            "vertices": self.vertices,
            "faces": self.faces,
            "H_min": self.H_min,
            "H_max": self.H_max,
            "K_min": self.K_min,
            "K_max": self.K_max,
            "invalid_vertices": self.invalid_vertices,
        }

    def summary_lines(self) -> list[str]:
        return [
            f"{self.object_name}: {self.vertices} vertices, {self.faces} triangles",
            f"H: {self.H_min:.4g} to {self.H_max:.4g}",
            f"K: {self.K_min:.4g} to {self.K_max:.4g}",
            f"{self.seconds * 1000:.1f} ms",
        ]

    def summary(self) -> str:
        return (
            f"Baked curvature of '{self.object_name}': {self.vertices} vertices, {self.faces} triangles, "
            f"H in [{self.H_min:.4g}, {self.H_max:.4g}], K in [{self.K_min:.4g}, {self.K_max:.4g}] "
            f"in {self.seconds * 1000:.1f} ms"
        )


def check_mesh_object(obj) -> None:
    """Raise BakeError unless ``obj`` is a mesh object whose data can take attributes."""
    if obj is None:
        raise BakeError("No active object: select a mesh object first.")
    if obj.type != "MESH":
        raise BakeError(f"'{obj.name}' is a {obj.type.lower()} object, not a mesh: select a mesh object.")
    if obj.data.library is not None or getattr(obj.data, "override_library", None) is not None:
        raise BakeError(f"The mesh of '{obj.name}' is linked from a library and cannot take attributes.")


def linear_world_matrix(obj) -> np.ndarray:
    """The 3x3 linear part of ``obj.matrix_world`` in float64.

    Curvature does not depend on translation, so leaving it out keeps full precision for objects
    placed kilometres from the origin (float32 positions there have centimetre steps).
    """
    m = np.array(obj.matrix_world, dtype=np.float64)
    return m[:3, :3].copy()


def _mesh_to_arrays(mesh, linear: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = len(mesh.vertices)
    co = np.empty(n * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    vertices = co.reshape(n, 3).astype(np.float64) @ linear.T
    mesh.calc_loop_triangles()
    m = len(mesh.loop_triangles)
    tri = np.empty(m * 3, dtype=np.int32)
    mesh.loop_triangles.foreach_get("vertices", tri)
    faces = tri.reshape(m, 3).astype(np.int64)
    if np.linalg.det(linear) < 0.0:
        # A mirroring transform turns the winding inside out; keep normals pointing outward.
        faces = faces[:, ::-1].copy()
    return vertices, faces


def read_mesh(obj, depsgraph=None) -> MeshArrays:
    """Triangulate ``obj`` (modifiers applied when ``depsgraph`` is given) in world orientation.

    Vertex order is the evaluated mesh's; when it matches the original vertex count the arrays can be
    written back as point attributes.
    """
    check_mesh_object(obj)
    linear = linear_world_matrix(obj)
    original_count = len(obj.data.vertices)
    if depsgraph is None:
        vertices, faces = _mesh_to_arrays(obj.data, linear)
        return MeshArrays(vertices, faces, original_count)
    obj_eval = obj.evaluated_get(depsgraph)
    mesh = obj_eval.to_mesh()
    try:
        vertices, faces = _mesh_to_arrays(mesh, linear)
    finally:
        obj_eval.to_mesh_clear()
    return MeshArrays(vertices, faces, original_count)


def write_point_attribute(mesh, name: str, values: np.ndarray) -> None:
    """Write a float POINT attribute, replacing any attribute of that name (never adding a copy)."""
    values = np.ascontiguousarray(values, dtype=np.float32).ravel()
    if values.shape[0] != len(mesh.vertices):
        raise BakeError(
            f"Attribute '{name}' needs one value per vertex ({len(mesh.vertices)}), got {values.shape[0]}."
        )
    attr = mesh.attributes.get(name)
    if attr is not None and (attr.domain != "POINT" or attr.data_type != "FLOAT"):
        mesh.attributes.remove(attr)
        attr = None
    if attr is None:
        attr = mesh.attributes.new(name, "FLOAT", "POINT")
    attr.data.foreach_set("value", values)
    mesh.update()


def bake_curvature(obj, depsgraph=None, use_modifiers: bool = True) -> CurvatureBake:
    """Compute per-vertex H and K of ``obj`` and store them as point attributes on its mesh data.

    With ``use_modifiers`` the evaluated mesh is measured; its vertex count must match the original
    mesh, because point attributes live on the original data. Raises BakeError with one sentence.
    """
    from ..core.curvature import MeshError, vertex_curvature

    check_mesh_object(obj)
    t0 = time.perf_counter()
    arrays = read_mesh(obj, depsgraph if use_modifiers else None)
    n = arrays.vertices.shape[0]
    if n != arrays.original_vertex_count:
        raise BakeError(
            f"The modifiers of '{obj.name}' change its vertex count ({arrays.original_vertex_count} to {n}); "
            "point attributes need the same count, so apply the modifiers or turn off 'Use Modifiers'."
        )
    if n == 0 or arrays.faces.shape[0] == 0:
        raise BakeError(f"'{obj.name}' has no faces, so it has no curvature to bake.")
    try:
        res = vertex_curvature(arrays.vertices, arrays.faces)
    except MeshError as exc:
        raise BakeError(f"'{obj.name}': {exc}") from exc
    H = np.asarray(res.H, dtype=np.float64)
    K = np.asarray(res.K, dtype=np.float64)
    valid = np.asarray(res.valid, dtype=bool)
    mesh = obj.data
    write_point_attribute(mesh, MEAN_ATTRIBUTE, H)
    write_point_attribute(mesh, GAUSSIAN_ATTRIBUTE, K)
    seconds = time.perf_counter() - t0

    def _range(x):
        x = x[valid & np.isfinite(x)]
        return (float(x.min()), float(x.max())) if x.size else (0.0, 0.0)

    h_lo, h_hi = _range(H)
    k_lo, k_hi = _range(K)
    return CurvatureBake(
        object_name=obj.name,
        vertices=n,
        faces=int(arrays.faces.shape[0]),
        seconds=seconds,
        H_min=h_lo,
        H_max=h_hi,
        K_min=k_lo,
        K_max=k_hi,
        invalid_vertices=int((~valid).sum()),
    )


def read_point_attribute(mesh, name: str) -> np.ndarray | None:
    """Read a float POINT attribute back as float64 (None when absent)."""
    attr = mesh.attributes.get(name)
    if attr is None:
        return None
    out = np.empty(len(mesh.vertices), dtype=np.float32)
    attr.data.foreach_get("value", out)
    return out.astype(np.float64)

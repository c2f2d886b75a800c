"""Bundled sample scenes, built from parametric surfaces whose curvature is known in closed form.

The grids and their analytic H and K are plain numpy (no bpy) so tests and plots can use them; the
``build_*`` functions turn them into Blender objects. ``sample_blends/make_samples.py`` saves the
same scenes as .blend files, and the command line builds them in memory when those files are not
there (as in an installed extension).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

DINI_OBJECT = "Dini"
TORUS_OBJECT = "Torus"
SAMPLE_FILE = "curvature_dini.blend"

CAUSTICS_FILE = "caustics_sphere.blend"
CAUSTICS_GLASS = "GlassSphere"
CAUSTICS_LIGHT = "Light"
CAUSTICS_RECEIVER = "Floor"


@dataclass
class ParametricMesh:
    """A triangulated parametric grid with its analytic curvature per vertex."""

    name: str
    vertices: np.ndarray  # (n, 3) float64
    quads: np.ndarray  # (m, 4) int64, counter-clockwise seen from the side the normal points to
    H: np.ndarray  # analytic mean curvature per vertex (positive for a sphere, outward normals)
    K: np.ndarray  # analytic Gaussian curvature per vertex

    @property
    def triangles(self) -> np.ndarray:
        q = self.quads
        return np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])


def _grid_quads(nu: int, nv: int, wrap_u: bool, wrap_v: bool) -> np.ndarray:
    """Quads of a (nu x nv) vertex grid indexed i*nv + j; wrapping closes a direction."""
    iu = np.arange(nu if wrap_u else nu - 1)
    jv = np.arange(nv if wrap_v else nv - 1)
    i, j = np.meshgrid(iu, jv, indexing="ij")
    i1 = (i + 1) % nu
    j1 = (j + 1) % nv
    q = np.stack([i * nv + j, i1 * nv + j, i1 * nv + j1, i * nv + j1], axis=-1)
    return q.reshape(-1, 4).astype(np.int64)


def _curvature_from_forms(ru, rv, ruu, ruv, rvv):
    """H and K from the first and second fundamental forms, normal n = ru x rv / |ru x rv|.

    The sign of H follows the design's convention (H > 0 on a sphere whose normal points out): with
    that normal, L = ruu . n < 0 on a sphere, hence the minus sign.
    """
    n = np.cross(ru, rv)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    E = np.einsum("...i,...i", ru, ru)
    F = np.einsum("...i,...i", ru, rv)
    G = np.einsum("...i,...i", rv, rv)
    L = np.einsum("...i,...i", ruu, n)
    M = np.einsum("...i,...i", ruv, n)
    N = np.einsum("...i,...i", rvv, n)
    det = E * G - F * F
    K = (L * N - M * M) / det
    H = -(E * N - 2.0 * F * M + G * L) / (2.0 * det)
    return H, K


def dini_surface(nu: int = 64, nv: int = 32, a: float = 1.0, b: float = 0.2) -> ParametricMesh:
    """Dini's surface of the paper's eq. 14: u in [0, 4 pi], v in [0.2, 1.5], a = 1, b = 0.2.

    Its Gaussian curvature is the constant -1 / (a^2 + b^2); H varies fast towards the rim.
    ``nu`` x ``nv`` counts vertices; the grid is open (the 0.2 u term keeps the turns apart).
    """
    u, v = np.meshgrid(np.linspace(0.0, 4.0 * np.pi, nu), np.linspace(0.2, 1.5, nv), indexing="ij")
    su, cu, sv, cv = np.sin(u), np.cos(u), np.sin(v), np.cos(v)
    pos = np.stack([a * cu * sv, a * su * sv, a * (cv + np.log(np.tan(v / 2.0))) + b * u], axis=-1)
    zero = np.zeros_like(u)
    ru = np.stack([-a * su * sv, a * cu * sv, np.full_like(u, b)], axis=-1)
    rv = np.stack([a * cu * cv, a * su * cv, a * cv * cv / sv], axis=-1)
    ruu = np.stack([-a * cu * sv, -a * su * sv, zero], axis=-1)
    ruv = np.stack([-a * su * cv, a * cu * cv, zero], axis=-1)
    rvv = np.stack([-a * cu * sv, -a * su * sv, -a * cv * (1.0 + 1.0 / (sv * sv))], axis=-1)
    H, K = _curvature_from_forms(ru, rv, ruu, ruv, rvv)
    return ParametricMesh(
        DINI_OBJECT, pos.reshape(-1, 3), _grid_quads(nu, nv, False, False), H.ravel(), K.ravel()
    )


def torus(nu: int = 48, nv: int = 24, R: float = 1.0, r: float = 0.4) -> ParametricMesh:
    """A torus around z: K = cos(phi) / (r (R + r cos(phi))) changes sign between outer and inner side."""
    u, v = np.meshgrid(
        np.linspace(0.0, 2.0 * np.pi, nu, endpoint=False),
        np.linspace(0.0, 2.0 * np.pi, nv, endpoint=False),
        indexing="ij",
    )
    rho = R + r * np.cos(v)
    pos = np.stack([rho * np.cos(u), rho * np.sin(u), r * np.sin(v)], axis=-1)
    K = np.cos(v) / (r * rho)
    H = (R + 2.0 * r * np.cos(v)) / (2.0 * r * rho)
    # Vertex (i, j) = (u, v); ru x rv points outward, so the quads wind (u, v) counter-clockwise.
    quads = _grid_quads(nu, nv, True, True)
    return ParametricMesh(TORUS_OBJECT, pos.reshape(-1, 3), quads, H.ravel(), K.ravel())


# --- Blender side ---------------------------------------------------------------------------------


def mesh_from_arrays(name: str, vertices: np.ndarray, polygons: np.ndarray):
    """A new bpy mesh with equal-sized polygons, filled through foreach_set (fast, no Python loops)."""
    import bpy

    vertices = np.asarray(vertices, dtype=np.float32).reshape(-1, 3)
    polygons = np.asarray(polygons, dtype=np.int32)
    npoly, corners = polygons.shape
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(vertices.shape[0])
    mesh.vertices.foreach_set("co", vertices.ravel())
    mesh.loops.add(npoly * corners)
    mesh.loops.foreach_set("vertex_index", polygons.ravel())
    mesh.polygons.add(npoly)
    mesh.polygons.foreach_set("loop_start", np.arange(0, npoly * corners, corners, dtype=np.int32))
    mesh.update(calc_edges=True)
    mesh.validate()
    mesh.shade_smooth()
    return mesh


def curvature_material(attribute: str = "mean_curvature", lo: float = -1.5, hi: float = 1.5):
    """A material that shows a float point attribute through an Attribute node and a colour ramp."""
    import bpy

    name = f"Curvature ({attribute})"
    mat = bpy.data.materials.get(name)
    if mat is not None:
        return mat
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:  # Blender 4.x; from 5.0 every material has nodes
        mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    bsdf = next(n for n in nodes if n.type == "BSDF_PRINCIPLED")
    attr = nodes.new("ShaderNodeAttribute")
    attr.attribute_type = "GEOMETRY"
    attr.attribute_name = attribute
    attr.location = (-700, 300)
    remap = nodes.new("ShaderNodeMapRange")
    remap.inputs["From Min"].default_value = lo
    remap.inputs["From Max"].default_value = hi
    remap.location = (-500, 300)
    ramp = nodes.new("ShaderNodeValToRGB")
    ramp.location = (-300, 300)
    ramp.color_ramp.elements[0].color = (0.05, 0.15, 0.8, 1.0)
    ramp.color_ramp.elements[1].color = (0.85, 0.1, 0.05, 1.0)
    mid = ramp.color_ramp.elements.new(0.5)
    mid.color = (0.9, 0.9, 0.9, 1.0)
    links.new(attr.outputs["Fac"], remap.inputs["Value"])
    links.new(remap.outputs["Result"], ramp.inputs["Fac"])
    links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])
    return mat


def add_parametric_object(scene, pm: ParametricMesh, location=(0.0, 0.0, 0.0)):
    import bpy

    mesh = mesh_from_arrays(pm.name, pm.vertices, pm.quads)
    mesh.materials.append(curvature_material())
    obj = bpy.data.objects.new(pm.name, mesh)
    obj.location = location
    scene.collection.objects.link(obj)
    return obj


def build_curvature_scene(scene=None):
    """Fill ``scene`` (default: the current one) with the Dini surface and a torus; Dini is active."""
    import bpy

    scene = scene or bpy.context.scene
    torus_obj = add_parametric_object(scene, torus(), location=(3.5, 0.0, 0.0))
    dini_obj = add_parametric_object(scene, dini_surface())
    cam_data = bpy.data.cameras.new("Camera")
    cam = bpy.data.objects.new("Camera", cam_data)
    cam.location = (9.0, -9.0, 6.0)
    cam.rotation_euler = (np.radians(65.0), 0.0, np.radians(45.0))
    scene.collection.objects.link(cam)
    scene.camera = cam
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.rotation_euler = (np.radians(40.0), 0.0, np.radians(30.0))
    scene.collection.objects.link(sun)
    view_layer = bpy.context.view_layer
    for o in view_layer.objects:
        o.select_set(False)
    dini_obj.select_set(True)
    view_layer.objects.active = dini_obj
    return {DINI_OBJECT: dini_obj, TORUS_OBJECT: torus_obj}


def repo_sample_file(filename: str) -> str | None:
    """The repository's sample_blends/<filename> when running from a checkout, else None."""
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # caustic_addon/
    path = os.path.join(os.path.dirname(here), "sample_blends", filename)
    return path if os.path.isfile(path) else None


def repo_sample_path() -> str | None:
    """The repository's sample_blends/curvature_dini.blend when running from a checkout, else None."""
    return repo_sample_file(SAMPLE_FILE)


# --- caustics sample --------------------------------------------------------------------------------

#: The ``make demo`` caustics scene: a ball lens of radius 0.5 m and IOR 1.5 whose centre is 1 m
#: above a 3 m floor, under a 1000 W point light 3.5 m above the ball, a little off axis (so the
#: caustic sits off the floor's centre and a flipped axis would show). The paraxial focus (thick
#: ball, focal length 1.5 R = 0.75 m from the centre, light 3.5 m away) lies about 0.95 m below the
#: centre, close to the floor: the bake shows a focal spot of ~1000 W/m^2 (256^2 texels of 1.2 cm)
#: inside the ball's shadow, with the aberrated rays spread in a halo around it.
CAUSTICS_SPHERE = {
    "radius": 0.5,
    "center": (0.0, 0.0, 1.0),
    "segments": 96,
    "rings": 48,
    "ior": 1.5,
    "light": (0.35, -0.35, 4.5),
    "power": 1000.0,
    "floor_size": 3.0,
}


def glass_material(name: str = "Glass", ior: float = 1.5):
    """A material whose surface is a Glass BSDF (the add-on reads its IOR)."""
    import bpy

    mat = bpy.data.materials.get(name)
    if mat is not None:
        return mat
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:
        mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    for node in [n for n in nodes if n.type != "OUTPUT_MATERIAL"]:
        nodes.remove(node)
    out = next(n for n in nodes if n.type == "OUTPUT_MATERIAL")
    glass = nodes.new("ShaderNodeBsdfGlass")
    glass.inputs["IOR"].default_value = ior
    glass.inputs["Roughness"].default_value = 0.0
    glass.location = (-250, 300)
    links.new(glass.outputs["BSDF"], out.inputs["Surface"])
    return mat


def floor_material(name: str = "Floor"):
    import bpy

    mat = bpy.data.materials.get(name)
    if mat is None:
        mat = bpy.data.materials.new(name)
        if mat.node_tree is None:
            mat.use_nodes = True
        bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
        bsdf.inputs["Base Color"].default_value = (0.8, 0.8, 0.8, 1.0)
        bsdf.inputs["Roughness"].default_value = 0.9
    return mat


def build_caustics_scene(scene=None, params: dict | None = None):
    """Fill ``scene`` with the glass sphere, the floor (with UVs) and the point light.

    Leaves the floor active, the sphere and the light selected: the roles the bake operator reads.
    Returns ``{"glass": obj, "light": obj, "receiver": obj}``.
    """
    import bpy

    scene = scene or bpy.context.scene
    p = dict(CAUSTICS_SPHERE, **(params or {}))
    view_layer = bpy.context.view_layer

    # Sphere through bmesh (no operator context needed), smooth shaded.
    import bmesh

    me = bpy.data.meshes.new(CAUSTICS_GLASS)
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=p["segments"], v_segments=p["rings"], radius=p["radius"])
    bm.to_mesh(me)
    bm.free()
    me.shade_smooth()
    me.materials.append(glass_material(ior=p["ior"]))
    glass = bpy.data.objects.new(CAUSTICS_GLASS, me)
    glass.location = p["center"]
    scene.collection.objects.link(glass)

    half = 0.5 * p["floor_size"]
    fme = bpy.data.meshes.new(CAUSTICS_RECEIVER)
    fme.from_pydata(
        [(-half, -half, 0.0), (half, -half, 0.0), (half, half, 0.0), (-half, half, 0.0)], [], [(0, 1, 2, 3)]
    )
    uv = fme.uv_layers.new(name="UVMap")
    uv.uv.foreach_set("vector", np.array([0, 0, 1, 0, 1, 1, 0, 1], dtype=np.float32))
    fme.materials.append(floor_material())
    floor = bpy.data.objects.new(CAUSTICS_RECEIVER, fme)
    scene.collection.objects.link(floor)

    ldata = bpy.data.lights.new(CAUSTICS_LIGHT, "POINT")
    ldata.energy = p["power"]
    ldata.shadow_soft_size = 0.0
    light = bpy.data.objects.new(CAUSTICS_LIGHT, ldata)
    light.location = p["light"]
    scene.collection.objects.link(light)

    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    cam.location = (3.2, -3.2, 2.6)
    cam.rotation_euler = (np.radians(62.0), 0.0, np.radians(45.0))
    scene.collection.objects.link(cam)
    scene.camera = cam

    for o in view_layer.objects:
        o.select_set(False)
    for o in (glass, light, floor):
        o.select_set(True)
    view_layer.objects.active = floor
    return {"glass": glass, "light": light, "receiver": floor}


def truth_for(object_name: str) -> ParametricMesh | None:
    """The analytic surface a bundled sample object was built from (same default resolution)."""
    return {DINI_OBJECT: dini_surface, TORUS_OBJECT: torus}.get(object_name, lambda: None)()

"""The benchmark report's caustic scenes, as plain arrays (no bpy), and mesh growth helpers.

The scenes (issues 6, 11), each a glass over a floor whose UV square is the comparison texture:

* ``sphere-point``: a glass UV sphere (radius 0.5 m, 96 x 48, IOR 1.5) 1 m above the floor, a
  1000 W point light 4 m above the floor: the ball focuses the light onto the floor itself.
* ``sphere-sun30``: the same sphere under a sun of 1 W/m^2 at 30 degrees from vertical; the floor
  is centred under the caustic.
* ``bunny``: the Stanford bunny of the paper's Figure 1 (69,451 triangles, Stanford 3D Scanning
  Repository, via alecjacobson/common-3d-test-models), turned z-up, scaled to a 1 m tall glass
  at 0.25 m above the floor, smooth area-weighted vertex normals, under the point light.
* ``wineglass``: a 20 cm goblet as artists model it (a lathe line solidified by 2 mm: hollow
  foot and stem, 33k triangles, IOR 1.5) 1 mm above a 50 cm floor, a 100 W point light up to one
  side (``core.caustic_scenes.wine_glass_scene``): four surfaces and more, TIR in the stem.
* ``water-glass``: a straight glass (2.5 mm wall) with water (IOR 1.33) overlapping its wall,
  two objects (``core.caustic_scenes.water_glass_scene``).

``EXTRA_SCENES`` (``bench caustics --scenes``): two glass balls stacked under the point light,
and a water-like ball (IOR 1.33) under the 30 degree sun.

``subdivide`` (midpoint, 4 triangles per triangle, vertices shared along edges) grows the bunny
for the triangle-count growth curve.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..core import caustic_scenes as cs
from ..core.scene import CausticScene, Glass, Light

__all__ = ["SCENES", "make_scene", "bunny_mesh", "vertex_normals", "subdivide", "rotate_glass", "models_dir"]

SCENES = ("sphere-point", "sphere-sun30", "bunny", "wineglass", "water-glass")
#: more scenes for ``bench caustics`` (not in the report's default set)
EXTRA_SCENES = ("balls-stacked", "water-ball-sun")
BUNNY_CREDIT = (
    "Stanford bunny: Stanford 3D Scanning Repository (Turk and Levoy), file from "
    "alecjacobson/common-3d-test-models, data/stanford-bunny.obj"
)


def models_dir() -> Path:
    if os.environ.get("CAUSTIC_MODELS"):
        return Path(os.environ["CAUSTIC_MODELS"])
    return Path(__file__).resolve().parents[2].parent / "shared" / "models"


def vertex_normals(V, F):
    """Area-weighted smooth vertex normals (unreferenced vertices get +z)."""
    p = V[F]
    fn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    n = np.zeros_like(V)
    for k in range(3):
        np.add.at(n, F[:, k], fn)
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    return np.where(ln > 0, n / np.where(ln > 0, ln, 1), [0.0, 0.0, 1.0])


def bunny_mesh(height=1.0, base=0.25):
    """The bunny z-up, ``height`` m tall, its lowest point ``base`` m above z = 0, centred on x, y.

    Returns (vertices, faces, normals) with only referenced vertices.
    """
    from .models import load_mesh

    path = models_dir() / "stanford-bunny.obj"
    V, F = load_mesh(path)
    used = np.unique(F)
    remap = np.full(len(V), -1)
    remap[used] = np.arange(used.size)
    V, F = V[used], remap[F]
    V = np.stack([V[:, 0], -V[:, 2], V[:, 1]], axis=1)  # y-up -> z-up (a rotation: winding kept)
    lo, hi = V.min(axis=0), V.max(axis=0)
    s = height / (hi[2] - lo[2])
    c = 0.5 * (lo + hi)
    V = (V - [c[0], c[1], lo[2]]) * s + [0.0, 0.0, base]
    return V, F, vertex_normals(V, F)


def make_scene(name: str, ior: float = 1.5) -> CausticScene:
    if name == "sphere-point":
        return cs.sphere_scene("POINT", radius=0.5, height=1.0, light_height=4.0, ior=ior, power=1000.0)
    if name == "sphere-sun30":
        th = np.radians(30.0)
        v, f, n = cs.uv_sphere(0.5, 96, 48, center=(0.0, 0.0, 1.0))
        light = Light("SUN", direction=(0.0, np.sin(th), -np.cos(th)), strength=1.0)
        rec = cs.plane_receiver(center=(0.0, np.tan(th), 0.0), half=(1.0, 1.0))
        return CausticScene([Glass(v, f, n, ior=ior)], light, rec)
    if name == "bunny":
        v, f, n = bunny_mesh()
        light = Light("POINT", position=(0.0, 0.0, 4.0), direction=(0, 0, -1.0), power=1000.0)
        return CausticScene([Glass(v, f, n, ior=ior)], light, cs.plane_receiver(half=(1.0, 1.0)))
    if name == "wineglass":
        return cs.wine_glass_scene(segments=128, ior=ior)
    if name == "water-glass":
        return cs.water_glass_scene()
    if name == "balls-stacked":
        va, fa, na = cs.uv_sphere(0.3, 96, 48, center=(0, 0, 1.9))
        vb, fb, nb = cs.uv_sphere(0.3, 96, 48, center=(0, 0, 1.2))
        light = Light("POINT", position=(0.0, 0.0, 4.0), power=1000.0)
        glass = [Glass(va, fa, na, ior=ior, name="upper"), Glass(vb, fb, nb, ior=ior, name="lower")]
        return CausticScene(glass, light, cs.plane_receiver(half=(1.0, 1.0)))
    if name == "water-ball-sun":
        th = np.radians(30.0)
        v, f, n = cs.uv_sphere(0.5, 96, 48, center=(0.0, 0.0, 1.0))
        light = Light("SUN", direction=(0.0, np.sin(th), -np.cos(th)), strength=1.0)
        rec = cs.plane_receiver(center=(0.0, np.tan(th), 0.0), half=(1.0, 1.0))
        return CausticScene([Glass(v, f, n, ior=1.33)], light, rec)
    raise ValueError(f"unknown scene {name!r} (known: {', '.join(SCENES + EXTRA_SCENES)})")


def rotate_glass(scene: CausticScene, angle: float) -> CausticScene:
    """The scene with its glass turned by ``angle`` rad about the vertical axis through its centre."""
    from dataclasses import replace

    c, s = np.cos(angle), np.sin(angle)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    out = []
    for g in scene.glasses:
        ctr = 0.5 * (g.vertices.min(axis=0) + g.vertices.max(axis=0))
        ctr[2] = 0.0
        out.append(replace(g, vertices=(g.vertices - ctr) @ R.T + ctr, normals=g.normals @ R.T))
    return CausticScene(out, scene.light, scene.receiver)


def subdivide(V, F):
    """Midpoint subdivision: each triangle into four, edge midpoints shared between neighbours."""
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    e.sort(axis=1)
    uniq, inv = np.unique(e, axis=0, return_inverse=True)
    inv = inv.reshape(3, -1).T + len(V)  # (m, 3): midpoint of edges 01, 12, 20
    V2 = np.concatenate([V, 0.5 * (V[uniq[:, 0]] + V[uniq[:, 1]])])
    a, b, c = F[:, 0], F[:, 1], F[:, 2]
    ab, bc, ca = inv[:, 0], inv[:, 1], inv[:, 2]
    F2 = np.concatenate([np.stack(t, axis=1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))])
    return V2, F2


def glass_with_faces(target: int):
    """The bunny glass decimated (by face subsampling, an open mesh) or subdivided to ~``target`` faces.

    Below the bunny's 69k faces, whole vertex-welded patches are not needed: the bake's cost depends
    on the face count and the ray grid, so the mesh is a subdivided icosahedron-like sphere there.
    """
    V, F, _ = bunny_mesh()
    if target < len(F):
        # a UV sphere with about ``target`` faces: 2 * seg * (rings - 1) with seg = 2 rings
        rings = max(4, int(round(np.sqrt(target / 4.0))))
        v, f, n = cs.uv_sphere(0.5, 2 * rings, rings, center=(0.0, 0.0, 0.75))
        return v, f, n, "UV sphere"
    while len(F) * 4 <= target * 1.5:
        V, F = subdivide(V, F)
    return V, F, vertex_normals(V, F), "bunny"

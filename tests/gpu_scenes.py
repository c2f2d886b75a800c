"""Hard glass for the GPU path-search tests, as plain arrays (each exercises one part of docs/TRANSPORT.md).

* ``stacked``: two balls, one above the other, under a point light (light through both).
* ``shell``: a hollow glass sphere (outer and inner surface, inner one inward-facing): four surfaces.
* ``tir_slab``: a slab tilted 50 degrees under a sun: light entering its top face meets the bottom
  face beyond the critical angle and is guided along it by TIR.
* ``water_glass``: a glass tumbler (a thick-walled cylinder, IOR 1.5) holding water (IOR 1.33)
  whose outer surface is pushed 1 mm into the glass wall, as Cycles tutorials advise.
* ``mirror_dome``: a tilted mirror plane beside a ball (a mirror and glass in one path).
* ``pool``: an open water surface (SHEET, IOR 1.33, absorbing) over the floor: its medium reaches
  the receiver.
* ``colour_disp``: a coloured, absorbing, dispersive ball (IOR R, G, B 1.50, 1.52, 1.54).
"""

from __future__ import annotations

import numpy as np

from caustic_addon.core import caustic_scenes as cs
from caustic_addon.core.scene import CausticScene, Glass, Light


def stacked():
    sc = cs.sphere_scene("POINT", radius=0.3, height=0.4, segments=48, rings=24)
    v, f, n = cs.uv_sphere(0.3, 48, 24, center=(0, 0, 1.05))
    sc.glasses.append(Glass(v, f, n, ior=1.5, name="Upper"))
    return sc


def shell(r_out=0.5, r_in=0.4, ior=1.5):
    v, f, n = cs.uv_sphere(r_out, 64, 32, center=(0, 0, 1.0))
    vi, fi, ni = cs.uv_sphere(r_in, 64, 32, center=(0, 0, 1.0))
    verts = np.concatenate([v, vi])
    faces = np.concatenate([f, fi[:, ::-1] + len(v)])  # inner surface faces inward
    normals = np.concatenate([n, -ni])
    light = Light("POINT", position=(0, 0, 4.0), power=1000.0)
    return CausticScene([Glass(verts, faces, normals, ior=ior)], light, cs.plane_receiver(half=(1.0, 1.0)))


def tir_slab():
    sc = cs.slab_scene(thickness=0.1, width=0.6, height=0.8, tilt=np.radians(50), kind="SUN")
    return sc


def _cylinder(r, z0, z1, seg=64, caps=True, inward=False):
    ang = np.linspace(0, 2 * np.pi, seg, endpoint=False)
    ring = np.stack([r * np.cos(ang), r * np.sin(ang)], 1)
    bot = np.concatenate([ring, np.full((seg, 1), z0)], 1)
    top = np.concatenate([ring, np.full((seg, 1), z1)], 1)
    v = np.concatenate([bot, top, [[0, 0, z0], [0, 0, z1]]])
    f = []
    for i in range(seg):
        j = (i + 1) % seg
        f += [(i, j, seg + j), (i, seg + j, seg + i)]
        if caps:
            f += [(2 * seg, j, i), (2 * seg + 1, seg + i, seg + j)]
    f = np.array(f)
    if inward:
        f = f[:, ::-1]
    return v, f


def water_glass():
    """A tumbler: outer wall r 0.3 (z 0.2 .. 1.0), inner wall r 0.26 (z 0.26 .. 1.0), open top
    rim; water r 0.261 (1 mm into the wall) from z 0.259 to 0.8."""
    vo, fo = _cylinder(0.3, 0.2, 1.0, caps=False)
    # outer wall + bottom cap, inner wall + inner bottom (inward), a rim ring joining them at the top
    seg = 64
    vi, fi = _cylinder(0.26, 0.26, 1.0, caps=False, inward=True)
    v = np.concatenate([vo, vi])
    f = [fo, fi + len(vo)]
    ob, ib = 2 * seg, len(vo) + 2 * seg  # centre vertices of the bottoms
    caps = []
    for i in range(seg):
        j = (i + 1) % seg
        caps.append((ob, j, i))  # outer bottom, facing down
        caps.append((ib, len(vo) + i, len(vo) + j))  # inner bottom, facing up (into the cavity)
        caps.append((seg + i, seg + j, len(vo) + seg + j))  # rim, facing up
        caps.append((seg + i, len(vo) + seg + j, len(vo) + seg + i))
    f = np.concatenate(f + [np.array(caps)])
    glass = Glass(v, f, None, ior=1.5, name="Tumbler")
    vw, fw = _cylinder(0.261, 0.259, 0.8, caps=True)
    water = Glass(vw, fw, None, ior=1.33, absorption=(0.3, 0.1, 0.05), name="Water")
    light = Light("POINT", position=(0.4, 0.3, 4.0), power=1000.0)
    return CausticScene([glass, water], light, cs.plane_receiver(half=(1.0, 1.0)))


def mirror_dome():
    sc = cs.sphere_scene("POINT", radius=0.3, height=0.6, segments=48, rings=24)
    m = cs.plane_receiver(center=(0.55, 0, 0.6), half=(0.3, 0.3), z_axis=(-1, 0, 0.6))
    sc.glasses.append(Glass(m.vertices, m.faces, None, model="MIRROR", color=(0.9, 0.9, 0.8), name="Mirror"))
    sc.light = Light("POINT", position=(-0.5, 0, 4.0), power=1000.0)
    return sc


def pool():
    n = 24
    x = np.linspace(-0.6, 0.6, n + 1)
    X, Y = np.meshgrid(x, x)
    Z = 0.5 + 0.03 * np.sin(6 * X) * np.cos(5 * Y)
    v = np.stack([X.reshape(-1), Y.reshape(-1), Z.reshape(-1)], 1)
    f = []
    for j in range(n):
        for i in range(n):
            a = j * (n + 1) + i
            f += [(a, a + 1, a + n + 2), (a, a + n + 2, a + n + 1)]
    water = Glass(v, np.array(f), None, ior=1.33, absorption=(0.4, 0.1, 0.05), model="SHEET", name="Pool")
    light = Light("SUN", direction=(0.2, 0.1, -1.0), strength=1.0)
    return CausticScene([water], light, cs.plane_receiver(half=(1.0, 1.0)))


def colour_disp():
    sc = cs.sphere_scene("POINT", segments=48, rings=24)
    g = sc.glasses[0]
    sc.glasses = [
        Glass(
            g.vertices,
            g.faces,
            g.normals,
            ior=(1.50, 1.52, 1.54),
            absorption=(0.2, 0.5, 0.9),
            color=(0.9, 0.8, 0.7),
        )
    ]
    return sc


SCENES = {
    "stacked": stacked,
    "shell": shell,
    "tir_slab": tir_slab,
    "water_glass": water_glass,
    "mirror_dome": mirror_dome,
    "pool": pool,
    "colour_disp": colour_disp,
    "bumpy": cs.bumpy_sphere_scene,
}

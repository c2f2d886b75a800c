"""The pool sample (``caustics_water.blend``) is a sunlit pool an artist recognises (issue 15).

Its ripples are at the scale of real water (wavelengths of a few cm to a few dm, amplitudes of
millimetres), the floor lies 1-2 m down, the Geometry Nodes modifier moves the surface as
``sample_scenes.water_height`` says at the scene's time (so a frame range bakes moving water), and
the bake shows the bright network of lines of a pool floor: bright lines round darker cells.
Measured on a 0.7 m window at 192^2 rays: the pool's brightest 1% of texels are at 7.7x the mean
and its median texel at 0.53x; the former sample (three long swells of 0.6-0.9 m over a floor 1 m
down: a faint, smooth pattern) gave 2.4x and 0.84x, and fails both checks.
"""

import os

import numpy as np
import pytest

from caustic_addon.bake import bake_caustics
from caustic_addon.blender import sample_scenes as ss
from caustic_addon.core import caustic_scenes as cs
from caustic_addon.core.scene import BakeSettings, CausticScene, Glass, Light
from caustic_addon.core.tracing import vertex_normals

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
WATER = os.path.join(ROOT, "sample_blends", "caustics_water.blend")


def test_ripples_are_at_the_scale_of_real_water():
    k = np.array([np.hypot(kx, ky) for _a, kx, ky, _p in ss.WATER_WAVES])
    a = np.array([w[0] for w in ss.WATER_WAVES])
    wavelength = 2 * np.pi / k
    assert len(k) >= 6 and wavelength.min() > 0.03 and wavelength.max() < 0.5
    assert a.max() < 0.005  # millimetres
    # the surface's RMS curvature puts the lenses' focus (4/curvature in water) near the floor
    rms = np.sqrt(0.5 * np.sum(a**2 * k**4))
    assert 1.0 < 4.0 / rms < 2.0


def _pool_arrays(t=0.0, n=96, size=1.0, depth=1.5):
    x = np.linspace(-0.5 * size, 0.5 * size, n + 1)
    X, Y = np.meshgrid(x, x)
    v = np.column_stack([X.ravel(), Y.ravel(), ss.water_height(X, Y, t, depth).ravel()])
    i = np.arange(n)
    q = (i[None, :] + (n + 1) * i[:, None]).ravel()
    f = np.concatenate([np.column_stack([q, q + 1, q + n + 2]), np.column_stack([q, q + n + 2, q + n + 1])])
    g = Glass(v, f, vertex_normals(v, f), ior=1.33, model="SHEET", name="Water")
    sun = Light("SUN", direction=(0.0, 0.0, -1.0), strength=4.0)
    return CausticScene([g], sun, cs.plane_receiver(half=(0.35, 0.35)))


def test_the_pool_floor_shows_a_network_of_bright_lines():
    r = bake_caustics(_pool_arrays(), BakeSettings(rays=192, size=96))
    img = np.asarray(r.image)[..., 1]
    mean = img.mean()
    assert abs(mean / 4.0 - 0.98) < 0.03  # the sun's 4 W/m^2 less ~2% Fresnel, no more, no less
    assert np.percentile(img, 99) > 4 * mean  # bright lines
    assert np.percentile(img, 50) < 0.8 * mean  # darker cells between them


def test_the_modifier_moves_the_water_as_water_height_says():
    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.open_mainfile(filepath=WATER)
    scene = bpy.context.scene
    water = scene.objects["Water"]
    floor = scene.objects["PoolFloor"]
    fps = scene.render.fps / scene.render.fps_base
    seen = []
    for frame in (1, 24):
        scene.frame_set(frame)
        ev = water.evaluated_get(bpy.context.evaluated_depsgraph_get())
        me = ev.to_mesh()
        co = np.empty(3 * len(me.vertices))
        me.vertices.foreach_get("co", co)
        ev.to_mesh_clear()
        co = co.reshape(-1, 3)
        want = ss.water_height(co[:, 0], co[:, 1], frame / fps, depth=1.5)
        assert np.abs(co[:, 2] - want).max() < 1e-5, frame
        seen.append(co[:, 2])
    assert np.abs(seen[0] - seen[1]).max() > 1e-3  # it moved
    depth = float(np.mean(seen[0])) - max(v.co.z for v in floor.data.vertices)
    assert 1.0 <= depth <= 2.0

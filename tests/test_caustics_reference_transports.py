"""The bake against the independent photon trace for the transports beside the plain glass ball.

A metal ring (MIRROR, the sample's band: the cardioid), an open wavy water sheet (SHEET, a
swell under a tilted sun, with absorption), a spot light over a coloured, absorbing
ball (Cycles' cone and blend; colour and Beer-Lambert per channel) and a dispersive ball (one
IOR per channel, each its own paths). Same protocol as test_caustics_reference.py: 256^2 rays,
32^2 texels, the reference's noise measured from two independent halves and required under a
third of the 1% target, every channel compared, and the landed flux per channel within 1%.
"""

import numpy as np
from caustic_reference import Reference, rel_l1

from caustic_addon.bake import bake_caustics
from caustic_addon.core import caustic_scenes as cs
from caustic_addon.core.scene import BakeSettings, CausticScene, Glass, Light
from caustic_addon.core.tracing import vertex_normals

RAYS, SIZE = 256, 32
TARGET = 0.01


def compare_rgb(scene, photons, dispersion=False, rays=RAYS, size=SIZE):
    ref = Reference(scene, size)
    pair, noise = ref.pair(photons, seed=1, channels=(0, 1, 2))
    r = bake_caustics(scene, BakeSettings(rays=rays, size=size, dispersion=dispersion))
    errs = [rel_l1(r.image[..., c], pair.images[0, ..., c]) for c in range(3)]
    print(
        f"L1 R {errs[0]:.4f} G {errs[1]:.4f} B {errs[2]:.4f}; "
        f"noise {noise[0]:.4f} {noise[1]:.4f} {noise[2]:.4f}"
    )
    return r, errs, noise, pair.books


def check(r, errs, noise, books):
    for c in range(3):
        assert noise[c] < TARGET / 3, (c, noise[c])
        assert errs[c] < TARGET, (c, errs[c], noise[c])
        got = r.extra["flux_rgb"]["received"][c]
        assert abs(got / books[c]["received"] - 1) < TARGET, (c, got, books[c]["received"])


def ring_scene(radius=0.5, height=0.12, segments=128):
    """samples.build_ring_scene as arrays: an open band with radial normals, polished metal."""
    t = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ring = np.column_stack([radius * np.cos(t), radius * np.sin(t)])
    v = np.concatenate(
        [
            np.column_stack([ring, np.full(segments, 0.002)]),
            np.column_stack([ring, np.full(segments, height)]),
        ]
    )
    j = np.arange(segments)
    q = np.column_stack([j, (j + 1) % segments, (j + 1) % segments + segments, j + segments])
    f = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
    n = np.concatenate([np.column_stack([ring / radius, np.zeros(segments)])] * 2)
    g = Glass(v, f, n, color=(0.95, 0.8, 0.5), model="MIRROR", name="Ring")
    light = Light("POINT", position=(-4.0, 0, 0.9), power=20000.0)
    return CausticScene([g], light, cs.plane_receiver(half=(0.8, 0.8)))


def water_scene(n=96, size=2.0, depth=1.0):
    """A long swell (three waves of 0.6-0.9 m, the water sample's before it became the rippled
    pool) as arrays: IOR 1.33, the sun rotated (8, 4, 0) deg, Ka 0.3/m so the path down to the
    pool floor absorbs."""
    x = np.linspace(-0.5 * size, 0.5 * size, n + 1)
    X, Y = np.meshgrid(x, x)
    waves = ((0.02, 6.0, 3.0, 0.0), (0.015, -4.0, 7.0, 1.3), (0.01, 9.0, -5.0, 0.4))
    Z = sum(a * np.sin(kx * X + ky * Y + p) for a, kx, ky, p in waves)
    v = np.column_stack([X.ravel(), Y.ravel(), depth + Z.ravel()])
    i = np.arange(n)
    a = (i[None, :] + (n + 1) * i[:, None]).ravel()
    f = np.concatenate([np.column_stack([a, a + 1, a + n + 2]), np.column_stack([a, a + n + 2, a + n + 1])])
    g = Glass(v, f, vertex_normals(v, f), ior=1.33, absorption=0.3, model="SHEET", name="Water")
    rx, ry = np.radians(8), np.radians(4)  # Blender's XYZ Euler: R = Rz Ry Rx
    Rx = np.array([[1, 0, 0], [0, np.cos(rx), -np.sin(rx)], [0, np.sin(rx), np.cos(rx)]])
    Ry = np.array([[np.cos(ry), 0, np.sin(ry)], [0, 1, 0], [-np.sin(ry), 0, np.cos(ry)]])
    sun = Light("SUN", direction=Ry @ Rx @ np.array([0, 0, -1.0]), strength=4.0)
    return CausticScene([g], sun, cs.plane_receiver(half=(0.5 * size, 0.5 * size)))


def ball(**glass):
    v, f, n = cs.uv_sphere(0.5, 96, 48, center=(0, 0, 1.0))
    return Glass(v, f, n, **glass)


def test_mirror_ring_cardioid():
    r, errs, noise, books = compare_rgb(ring_scene(), photons=2048)
    check(r, errs, noise, books)


def test_open_water_sheet_with_absorption_under_a_tilted_sun():
    r, errs, noise, books = compare_rgb(water_scene(), photons=1448)
    check(r, errs, noise, books)
    assert books[1]["absorbed"] > 0.1 * books[1]["received"]  # the absorption is really there


def test_spot_light_over_a_coloured_absorbing_ball():
    # the spot's cone (12 deg, blend 0.4) is narrower than the ball seen from the light, so its
    # edge and smoothstep ramp shape the caustic; colour and Ka differ per channel
    light = Light(
        "SPOT",
        position=(0.3, 0, 4.0),
        direction=(-0.05, 0, -1),
        power=1000.0,
        spot_size=np.radians(12),
        spot_blend=0.4,
    )
    glass = ball(ior=1.5, absorption=(0.2, 0.8, 2.0), color=(0.9, 0.7, 0.8))
    sc = CausticScene([glass], light, cs.plane_receiver(half=(1.0, 1.0)))
    r, errs, noise, books = compare_rgb(sc, photons=1024)
    check(r, errs, noise, books)
    rec = [books[c]["received"] for c in range(3)]
    assert rec[0] > rec[1] > rec[2]  # colour and Ka take more of the blue


def test_dispersive_ball_one_ior_per_channel():
    sc = CausticScene(
        [ball(ior=(1.60, 1.62, 1.65))], Light("POINT", position=(0, 0, 4.0)), cs.plane_receiver()
    )
    r, errs, noise, books = compare_rgb(sc, photons=768, dispersion=True)
    check(r, errs, noise, books)
    # the channels focus apart: red and blue images differ by far more than the bake's error
    assert rel_l1(r.image[..., 0], r.image[..., 2]) > 10 * TARGET

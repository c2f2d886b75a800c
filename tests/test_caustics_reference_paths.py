"""The bake against the independent photon trace on paths through many surfaces (issue 11).

Two balls stacked under the light (four surfaces, two objects), a hollow glass shell (four
surfaces, one object), a slab that guides light by total internal reflection to its far end
(onto a wall), and a glass of water (the water's outer surface pushed into the glass's wall:
glass -> water refraction, the glass's inner wall passed straight). Same protocol as
test_caustics_reference.py: 256^2 rays, 32^2 texels, the reference's noise from two
independent halves required under a third of the 1% target, the landed flux within 1%.
"""

import numpy as np
from test_caustics_reference import TARGET, compare

from caustic_addon.core import caustic_scenes as cs
from caustic_addon.core.scene import CausticScene, Glass, Light


def check(r, err, noise, books, target=TARGET):
    print(f"L1 {err:.4f}, reference noise {noise:.4f}")
    assert noise < target / 3, noise
    assert err < target, (err, noise)
    assert abs(r.flux_received / books["received"] - 1) < TARGET
    assert abs(r.extra["imbalance"]).max() < 1e-9


def test_two_balls_stacked_under_a_point_light():
    va, fa, na = cs.uv_sphere(0.3, 96, 48, center=(0, 0, 1.9))
    vb, fb, nb = cs.uv_sphere(0.3, 96, 48, center=(0, 0, 1.2))
    sc = CausticScene(
        [Glass(va, fa, na, name="upper"), Glass(vb, fb, nb, name="lower")],
        Light("POINT", position=(0, 0, 4.0), power=1000.0),
        cs.plane_receiver(half=(1.0, 1.0)),
    )
    r, err, noise, books = compare(sc, size=32, photons=1024)
    check(r, err, noise, books)


def test_hollow_shell_four_surfaces():
    vo, fo, no = cs.uv_sphere(0.5, 96, 48, center=(0, 0, 1.0))
    vi, fi, ni = cs.uv_sphere(0.4, 96, 48, center=(0, 0, 1.0))
    g = Glass(
        np.concatenate([vo, vi]), np.concatenate([fo, fi[:, ::-1] + len(vo)]), np.concatenate([no, -ni])
    )
    sc = CausticScene([g], Light("POINT", position=(0.2, 0, 4.0), power=1000.0), cs.plane_receiver())
    r, err, noise, books = compare(sc, size=32, photons=1448)
    check(r, err, noise, books)


def test_slab_guides_light_by_tir_to_its_far_end():
    # a 1.6 m x 0.3 m x 0.08 m slab; a sun 50 degrees from the slab's axis enters its end face
    # (and its top), TIR at the top and bottom carries the end-face light to the far end, onto a
    # wall beyond it
    v, f, n = cs.box([-0.8, -0.15, 0.96], [0.8, 0.15, 1.04])
    a = np.radians(40)
    sun = Light("SUN", direction=(np.cos(a), 0, -np.sin(a)), strength=1.0)
    wall = cs.plane_receiver(center=(1.2, 0, 1.0), half=(0.6, 0.6), z_axis=(-1.0, 0, 0))
    sc = CausticScene([Glass(v, f, n, ior=1.5)], sun, wall)
    r, err, noise, books = compare(sc, size=32, photons=1448)
    check(r, err, noise, books)


def test_a_glass_of_water():
    sc = cs.water_glass_scene()
    r, err, noise, books = compare(sc, size=32, photons=1448)
    check(r, err, noise, books)

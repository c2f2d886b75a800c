"""The reference's lights with extent (Cycles' definitions) against closed forms.

Every scene has IOR-1 glass, so the caustic is the light's own unoccluded irradiance on the floor
wherever the floor sees the whole light through the glass: a sphere light of uniform radiance
gives exactly the ideal point light's I cos / d^2; a sun of angle a gives S cos(tilt); an area
light gives the Lambertian polygon's irradiance (L / 2) sum_i theta_i (n . g_i), L = P / (pi A).
Books: a spread keeps an area light's flux at P; Soft Falloff scales a radius light's intensity
toward the glass by (rho / r)^2; several lights add.

Bounds: image means over a region at 5x the pair's noise (see test_reference_physics).
"""

import numpy as np
import pytest
from caustic_reference import Reference
from test_reference_physics import check_uniform

from caustic_addon.core import caustic_scenes as cs
from caustic_addon.core.scene import CausticScene, Glass, Light


def ior_one_box(half=1.2, z0=0.6, z1=1.2):
    v, f, n = cs.box([-half, -half, z0], [half, half, z1])
    return Glass(v, f, n, ior=1.0)


def polygon_irradiance(P, verts, L):
    """Irradiance at points P (k, 3) on an upward floor from a Lambertian polygon (radiance L)."""
    E = np.zeros(P.shape[0])
    nv = len(verts)
    for i in range(nv):
        a = verts[i] - P
        b = verts[(i + 1) % nv] - P
        a = a / np.linalg.norm(a, axis=1, keepdims=True)
        b = b / np.linalg.norm(b, axis=1, keepdims=True)
        theta = np.arccos(np.clip(np.sum(a * b, axis=1), -1, 1))
        g = np.cross(a, b)
        g = g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-300)
        E += theta * g[:, 2]
    return np.abs(E) * L / 2


def texel_points(size, half, k=4):
    """k x k sample points per texel of the floor plane_receiver(half) at z = 0: (size, size, k*k, 3)."""
    t = 2 * half / size
    c = -half + (np.arange(size) + 0.5) * t
    s = ((np.arange(k) + 0.5) / k - 0.5) * t
    X = c[None, :, None, None] + s[None, None, None, :]  # col, sub-x
    Y = c[:, None, None, None] + s[None, None, :, None]  # row, sub-y
    X, Y = np.broadcast_arrays(X, Y)
    return np.stack([X, Y, np.zeros_like(X)], -1).reshape(size, size, k * k, 3)


def test_a_sphere_light_gives_the_point_lights_irradiance():
    # uniform radiance over a sphere of radius r: E = pi L (r / d)^2 cos = I cos / d^2 exactly
    lp, P, size, half = np.array([0.1, -0.05, 3.0]), 1000.0, 8, 0.6
    light = Light("POINT", position=lp, power=P, radius=0.3, soft_falloff=False)
    sc = CausticScene([ior_one_box(half=0.6, z0=0.8)], light, cs.plane_receiver(half=(half, half)))
    ref = Reference(sc, size)
    pair, _ = ref.pair(1024, channels=(1,))
    q = texel_points(size, half, k=8) - lp
    E = (P / (4 * np.pi) * -q[..., 2] / np.linalg.norm(q, axis=-1) ** 3).mean(axis=2)
    # every floor point sees the whole sphere through the box (rays from the light's 0.4 m reach
    # cross the box's top at |x| <= 0.6 |x_floor| + 0.16 <= 0.52): every texel compares
    assert ref.light_domain()["rho"] == 0.3
    check_uniform_ratio(pair, E, "sphere light")


def check_uniform_ratio(pair, want, what, ch=1, max_sigma=0.02):
    """check_uniform on the ratio image / want (a non-uniform closed form)."""
    halves = tuple(h.copy() for h in pair.extra["halves"])
    for h in halves:
        h[0, ..., ch] /= want
    ratio = type(pair)(pair.images, pair.books, pair.photons, extra={"halves": halves})
    check_uniform(ratio, np.ones(want.shape, bool), 1.0, ch, what, max_sigma)


def test_soft_falloff_radius_scales_the_intensity_toward_the_glass():
    lp, r = np.array([0.0, 0.0, 3.0]), 0.3
    out = {}
    for soft in (False, True):
        light = Light("POINT", position=lp, power=1000.0, radius=r, soft_falloff=soft)
        ref = Reference(CausticScene([ior_one_box()], light, cs.plane_receiver()), 8)
        out[soft] = ref, ref.run(64, channels=(1,)).books[1]["emitted"]
    dom = out[True][0].light_domain()
    d = np.linalg.norm(out[True][0].c - (lp - out[True][0].origin))
    rho2 = dom["rho"] ** 2
    assert rho2 * (1 + rho2 / d**2) == pytest.approx(r * r, rel=1e-12)
    # Cycles' disk facing the lit point: I / (d^2 + r^2) on its axis against the sphere's I / d^2
    assert out[True][1] / out[False][1] == pytest.approx(rho2 / r**2, rel=1e-12)
    x = r**2 / d**2  # rho^2 / r^2 = 1 - x + 2 x^2 - ...
    assert rho2 / r**2 == pytest.approx(1 - x + 2 * x * x, abs=5 * x**3)


@pytest.mark.parametrize("tilt_deg", [0.0, 15.0])
def test_a_sun_of_angle_a_gives_s_cos_tilt(tilt_deg):
    tilt = np.radians(tilt_deg)
    light = Light("SUN", direction=(0, np.sin(tilt), -np.cos(tilt)), strength=2.0, angle=np.radians(4.0))
    # every ray to the floor (|x|, |y| <= 0.4, up to 17 deg off vertical) crosses the box's top
    sc = CausticScene([ior_one_box(half=0.8, z0=1.0)], light, cs.plane_receiver(half=(0.4, 0.4)))
    ref = Reference(sc, 8)
    pair, _ = ref.pair(1024, channels=(1,))
    # the cone's irradiance: integral of (omega . n) over the cone = (w . n) pi sin^2(a/2)
    check_uniform(pair, np.ones((8, 8), bool), 2.0 * np.cos(tilt), 1, f"sun 4 deg, tilt {tilt_deg}")


@pytest.mark.parametrize("shape", ["RECTANGLE", "DISK", "ELLIPSE"])
def test_an_area_light_gives_the_lambertian_polygons_irradiance(shape):
    lp, P, size, half = np.array([0.1, 0.05, 2.5]), 500.0, 8, 0.5
    sx, sy = (0.8, 0.4) if shape != "DISK" else (0.6, 0.6)
    ang = np.radians(30)
    u = np.array([np.cos(ang), np.sin(ang), 0.0])
    light = Light(
        "AREA", position=lp, direction=(0, 0, -1), power=P, shape=shape, size=sx, size_y=sy, axis_u=u
    )
    # rays from the light (reach 0.45 m) to the floor cross the box's top at |x| <= 0.78
    sc = CausticScene([ior_one_box(half=0.8, z0=1.0)], light, cs.plane_receiver(half=(half, half)))
    ref = Reference(sc, size)
    pair, _ = ref.pair(1024, channels=(1,))
    v = np.cross([0, 0, 1.0], u)  # Blender's local Y: cross(-direction, axis_u)
    if shape == "RECTANGLE":
        corners = [lp + a * sx / 2 * u + b * sy / 2 * v for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        area = sx * sy
    else:  # a 512-gon: its area is the ellipse's to 2.5e-5
        t = np.linspace(0, 2 * np.pi, 512, endpoint=False)
        corners = [lp + np.cos(a) * sx / 2 * u + np.sin(a) * sy / 2 * v for a in t]
        area = np.pi * sx * sy / 4 * (np.sin(2 * np.pi / 512) * 512 / (2 * np.pi))
    Lr = P / (np.pi * area)
    pts = texel_points(size, half, k=4)
    E = polygon_irradiance(pts.reshape(-1, 3), corners, Lr).reshape(size, size, -1).mean(axis=2)
    # the photons fill the light's hemisphere (the glass's cone holds it), so ~4% per texel: the
    # mean over the 64 texels is held to 5 sigma / 8 = 2.5%, each texel to 5 sigma
    check_uniform_ratio(pair, E, f"area {shape}", max_sigma=0.05)
    assert abs(pair.balance(1)) < 1e-10


@pytest.mark.parametrize("spread_deg", [180.0, 60.0, 5.0])
def test_an_area_lights_spread_keeps_its_flux(spread_deg):
    # glass wide enough to catch every direction the light emits into: the flux emitted is P
    light = Light(
        "AREA",
        position=(0, 0, 1.5),
        direction=(0, 0, -1),
        power=300.0,
        size=0.5,
        spread=np.radians(spread_deg),
    )
    v, f, n = cs.box([-50, -50, -1.0], [50, 50, 1.0])
    sc = CausticScene([Glass(v, f, n, ior=1.0)], light, cs.plane_receiver(center=(0, 0, -2.0)))
    ref = Reference(sc, 8)
    r = ref.run(512, channels=(1,))
    dom = ref.light_domain()
    if spread_deg < 180:
        assert dom["cos_max"] == pytest.approx(np.cos(np.radians(spread_deg) / 2))
    else:
        assert dom["cos_max"] == 0.0
    # stratified quadrature of cos x the soft-box factor over 2.6e5 cells: 2e-3 holds it
    assert r.books[1]["emitted"] == pytest.approx(300.0, rel=2e-3)


def test_an_area_light_is_one_sided():
    # facing up, away from glass below it: the photons toward the glass carry nothing
    light = Light("AREA", position=(0, 0, 3.0), direction=(0, 0, 1), power=300.0, size=0.5)
    sc = CausticScene([ior_one_box(half=0.5, z0=0.8)], light, cs.plane_receiver())
    ref = Reference(sc, 8)
    assert ref.light_domain()["axis"] @ [0, 0, -1.0] > 0.99  # it samples the cone toward the glass
    r = ref.run(128, channels=(1,))
    assert r.books[1]["emitted"] == 0 and r.images.max() == 0


def test_several_lights_add():
    a = Light("POINT", position=(0.3, 0, 3.0), power=700.0, name="a")
    b = Light(
        "SPOT", position=(-0.4, 0.2, 2.5), direction=(0.1, 0, -1), power=400.0, name="b", color=(1, 0.5, 0.2)
    )
    g = cs.sphere_scene("POINT", segments=32, rings=16).glasses
    rec = cs.plane_receiver()
    both = Reference(CausticScene(g, a, rec, lights=[a, b]), 16).run(128)
    one = [Reference(CausticScene(g, x, rec), 16).run(128) for x in (a, b)]
    # each light's photons are its own stratified set (fresh jitter): books and flux add up to
    # the photons' quadrature error, 1e-3 here
    for c in range(3):
        em = [o.books[c]["emitted"] for o in one]
        assert both.books[c]["emitted"] == pytest.approx(sum(em), rel=1e-3)
        assert [p[c]["emitted"] for p in both.extra["books_per_light"]] == pytest.approx(em, rel=1e-3)
        got = both.books[c]["received"]
        assert got == pytest.approx(sum(o.books[c]["received"] for o in one), rel=3e-3)
    assert both.books[2]["emitted"] < both.books[0]["emitted"]  # b's colour

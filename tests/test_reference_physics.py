"""The independent photon reference (tests/caustic_reference.py) against closed forms.

Each test builds a scene whose answer is known without the reference: IOR-1 glass (the
unoccluded irradiance, texel by texel, from the solid angle of each texel), flat slabs, a flat
water sheet and a flat mirror (T(theta), Snell's lateral shift, Beer-Lambert and the colour per
channel, exactly), a spot light (Cycles' cone and blend), a hollow sphere shell and two stacked
balls (four surfaces: the paraxial focus from ray-transfer matrices), a rod that guides light by
total internal reflection, and water in a glass block (the medium stack: 1 -> 1.5 -> 1.33 -> 1.5
-> 1). Single rays are checked to rounding (``trace_rays``); images at the photons' own noise,
measured from two independent halves (``pair``); books balance to rounding in every scene.

Bounds: ray-level results are exact up to Embree's float32 barycentrics (relative 1e-6 of the
scene, so 1e-5 leaves a 10x margin); image-level means over a region hold to 3x the pair's
measured noise of that region (a 3-sigma-like bound on an unbiased estimate).
"""

import numpy as np
import pytest
from caustic_reference import (
    BOOKS,
    CAP,
    LANDED,
    MISSED_GLASS,
    Reference,
    cycles_spot_attenuation,
    texel_world_area,
)

from caustic_addon.core import caustic_scenes as cs
from caustic_addon.core.scene import CausticScene, Glass, Light, Receiver

# Embree hits in float32: each hit point is off by ~1e-7 of the scene's size (origin, direction
# and barycentrics rounded), so path lengths by ~3e-7 m here; Beer-Lambert turns that into ~3e-7
# of the weight at Ka ~ 1/m (observed: 2e-8 .. 3.3e-7). 2e-6 is 6x the worst observed.
WEIGHT_RTOL = 2e-6

# --------------------------------------------------------------------------------------------
# closed forms written for these tests


def fresnel_T(cos_i, n1, n2):
    """Unpolarised dielectric transmittance from n1 into n2 at incidence cosine cos_i."""
    sin_t = n1 / n2 * np.sqrt(1 - cos_i**2)
    if sin_t >= 1:
        return 0.0
    cos_t = np.sqrt(1 - sin_t**2)
    rs = ((n1 * cos_i - n2 * cos_t) / (n1 * cos_i + n2 * cos_t)) ** 2
    rp = ((n1 * cos_t - n2 * cos_i) / (n1 * cos_t + n2 * cos_i)) ** 2
    return 1 - 0.5 * (rs + rp)


def test_fresnel_closed_form_itself():
    assert fresnel_T(1.0, 1.0, 1.5) == pytest.approx(1 - 0.04, abs=1e-12)
    b = np.arctan(1.5)  # Brewster: rp = 0, so R = rs / 2
    ci, ct = np.cos(b), np.cos(np.pi / 2 - b)
    rs = ((ci - 1.5 * ct) / (ci + 1.5 * ct)) ** 2
    assert fresnel_T(ci, 1.0, 1.5) == pytest.approx(1 - rs / 2, abs=1e-12)


def solid_angle_tri(a, b, c):
    """Van Oosterom-Strackee: solid angle of triangle (a, b, c) seen from the origin."""
    la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
    num = np.abs(np.sum(a * np.cross(b, c), axis=-1))
    den = la * lb * lc + np.sum(a * b, -1) * lc + np.sum(a * c, -1) * lb + np.sum(b * c, -1) * la
    return 2 * np.arctan2(num, den)


def texel_corners(rec_center, half, size):
    """World positions of the texel corners of a plane receiver at z = rec_center[2]."""
    g = np.linspace(-1, 1, size + 1)
    X, Y = np.meshgrid(rec_center[0] + half * g, rec_center[1] + half * g)  # [row=v, col=u]
    return X, Y


def ray_hits_box(o, d, lo, hi):
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - o) / d
        t2 = (hi - o) / d
    tmin = np.nanmax(np.minimum(t1, t2), axis=-1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=-1)
    return tmax > np.maximum(tmin, 0)


def region_mean_and_noise(ref, m, mask, ch=1, seed=1):
    """The mean of two independent halves and its noise over ``mask`` (L1(a - b) / 2 / L1)."""
    pair, _ = ref.pair(m, seed=seed, channels=(ch,))
    a, b = (h[0, ..., ch] for h in pair.extra["halves"])
    mean = 0.5 * (a + b)
    region_noise = np.abs(a - b)[mask].sum() / 2 / np.abs(mean[mask]).sum()
    return mean, region_noise, pair


def check_uniform(pair, mask, want, ch, what, max_sigma=0.02):
    """The image of ``pair`` (two halves) equals ``want`` on ``mask`` at its own noise.

    sigma = |a - b| / 2 estimates each texel's error of the mean; its RMS over the mask is the
    per-texel noise. Every texel must be within 5 sigma (for 10^3 Gaussian texels the largest is
    ~3.3 sigma; 5 sigma fails with probability < 1e-3 per test), the region's mean within
    5 sigma / sqrt(texels), and the noise itself under ``max_sigma`` (2%) so the check has teeth.
    """
    a, b = (h[0, ..., ch][mask] for h in pair.extra["halves"])
    mean = 0.5 * (a + b)
    sigma = np.sqrt(np.mean(((a - b) / 2) ** 2)) / want
    err = np.abs(mean / want - 1)
    print(f"{what}: max texel error {err.max():.2e}, mean {mean.mean() / want - 1:+.2e}, noise {sigma:.2e}")
    assert sigma < max_sigma
    assert err.max() < 5 * sigma
    assert abs(mean.mean() / want - 1) < 5 * sigma / np.sqrt(mask.sum())


def flipped_box(lo, hi):
    v, f, n = cs.box(lo, hi)
    return v, f[:, ::-1].copy(), -n


def inverted_sphere(radius, segments, rings, center):
    v, f, n = cs.uv_sphere(radius, segments, rings, center=center)
    return v, f[:, ::-1].copy(), -n


# --------------------------------------------------------------------------------------------
# light model


def test_cycles_spot_attenuation_is_the_smoothstep_in_the_cosine():
    size, blend = np.radians(60), 0.3
    ch = np.cos(size / 2)
    band = (1 - ch) * blend  # the ramp spans the outer `blend` share of 1 - cos
    assert cycles_spot_attenuation(ch - 1e-9, size, blend) == 0
    assert cycles_spot_attenuation(ch + band, size, blend) == pytest.approx(1.0)
    assert cycles_spot_attenuation(ch + 0.5 * band, size, blend) == pytest.approx(0.5)
    assert cycles_spot_attenuation(ch + 0.25 * band, size, blend) == pytest.approx(0.15625)  # 3x^2-2x^3
    assert cycles_spot_attenuation(1.0, size, 0.0) == 1 and cycles_spot_attenuation(ch - 1e-9, size, 0.0) == 0


def test_spot_emits_its_closed_form_flux_into_its_cone():
    # a large glass the whole cone falls on: the photons sample the spot's own cone, whose flux is
    # I 2 pi (1 - c0) (1 - blend / 2) (the smoothstep averages 1/2 over its ramp)
    v, f, n = cs.box([-3, -3, 0.2], [3, 3, 0.4])
    size, blend, P = np.radians(50), 0.4, 800.0
    light = Light("SPOT", position=(0, 0, 2), direction=(0, 0, -1), power=P, spot_size=size, spot_blend=blend)
    sc = CausticScene([Glass(v, f, n, ior=1.0)], light, cs.plane_receiver(half=(3.0, 3.0)))
    ref = Reference(sc, 16)
    r = ref.run(256, channels=(1,))
    c0 = np.cos(size / 2)
    want = P / (4 * np.pi) * 2 * np.pi * (1 - c0) * (1 - blend / 2)
    assert ref.light_domain()["cos_max"] == pytest.approx(c0)
    # stratified quadrature of a C1 function over 65k cells: 1e-4 is ~10x the observed error
    assert r.books[1]["emitted"] == pytest.approx(want, rel=1e-4)
    assert abs(r.balance(1)) < 1e-10


# --------------------------------------------------------------------------------------------
# IOR 1: the unoccluded irradiance


@pytest.mark.parametrize("kind", ["POINT", "SPOT"])
def test_ior_one_glass_gives_the_unoccluded_irradiance_texel_by_texel(kind):
    lo, hi = np.array([-0.35, -0.3, 0.8]), np.array([0.3, 0.35, 1.2])
    v, f, n = cs.box(lo, hi)
    lp = np.array([0.1, -0.15, 3.0])
    P = 1000.0
    size, half = 32, 1.0
    if kind == "SPOT":
        light = Light(
            "SPOT", position=lp, direction=(0, 0, -1), power=P, spot_size=np.radians(40), spot_blend=0.5
        )
    else:
        light = Light("POINT", position=lp, power=P)
    sc = CausticScene([Glass(v, f, n, ior=1.0)], light, cs.plane_receiver(half=(half, half)))
    ref = Reference(sc, size)
    # expected: the flux through each texel over its area, texel by texel
    g = np.linspace(-half, half, size + 1)
    X, Y = np.meshgrid(g, g)
    C = np.stack([X, Y, np.zeros_like(X)], -1) - lp
    a, b, c, d = C[:-1, :-1], C[:-1, 1:], C[1:, 1:], C[1:, :-1]
    if kind == "POINT":
        omega = solid_angle_tri(a, b, c) + solid_angle_tri(a, c, d)
        want = P / (4 * np.pi) * omega / (2 * half / size) ** 2
    else:  # 16 x 16 midpoint quadrature of I att cos / r^2 over each texel
        k = 16
        s = (np.arange(k) + 0.5) / k
        acc = np.zeros((size, size))
        for du in s:
            for dv in s:
                q = a + du * (b - a) + dv * (d - a)
                r = np.linalg.norm(q, axis=-1)
                cos_axis = -q[..., 2] / r
                acc += (
                    P
                    / (4 * np.pi)
                    * cycles_spot_attenuation(cos_axis, light.spot_size, 0.5)
                    * cos_axis
                    / r**2
                )
        want = acc / k**2
    # texels wholly in the box's shadow (convex: all four corners' rays pass through the box)
    dirs = C / np.linalg.norm(C, axis=-1, keepdims=True)
    inside = ray_hits_box(lp, dirs, lo, hi)
    full = inside[:-1, :-1] & inside[:-1, 1:] & inside[1:, 1:] & inside[1:, :-1]
    assert full.sum() > 100
    m = 512
    mean, noise, pair = region_mean_and_noise(ref, m, full)
    err = np.abs(mean - want)[full].sum() / want[full].sum()
    print(f"{kind}: L1 {err:.2e} on {full.sum()} texels, noise {noise:.2e}")
    assert err < 3 * noise + (2e-4 if kind == "SPOT" else 0), (err, noise)  # SPOT: quadrature error
    b_ = pair.books[1]
    assert b_["fresnel"] == 0 and b_["absorbed"] == 0 and b_["cap"] == 0
    for seed in (1, 2):
        assert abs(ref.run(128, seed=seed, channels=(1,)).balance(1)) < 1e-10


def test_point_light_emits_I_times_the_cone():
    sc = cs.sphere_scene("POINT", segments=32, rings=16)
    ref = Reference(sc, 16)
    r = ref.run(64, channels=(0, 1, 2))
    dom = ref.light_domain()
    for ch in (0, 1, 2):
        assert r.books[ch]["emitted"] == pytest.approx(1000 / (4 * np.pi) * dom["omega"], rel=1e-12)
    # the cone is tangent to the glass's bounding sphere (radius 0.5 x 1.001 at 3 m)
    assert dom["cos_max"] == pytest.approx(np.sqrt(1 - (0.5 * 1.001 / 3) ** 2), rel=1e-6)


# --------------------------------------------------------------------------------------------
# flat slabs, a water sheet, a mirror: exact per ray, uniform per image


def slab_case(ior=1.5, ka=(0.5, 1.0, 2.0), color=(1.0, 0.8, 0.5), tilt=0.35):
    h = 0.1
    v, f, n = cs.box([-0.3, -0.3, 1.0 - h / 2], [0.3, 0.3, 1.0 + h / 2])
    g = Glass(v, f, n, ior=ior, absorption=ka, color=color)
    light = Light("SUN", direction=(0, np.sin(tilt), -np.cos(tilt)), strength=2.0)
    return CausticScene([g], light, cs.plane_receiver(half=(1.0, 1.0))), h, tilt


def slab_expected(n, ka, col, h, tilt, S=2.0):
    ci = np.cos(tilt)
    st = np.sin(tilt) / n
    ct = np.sqrt(1 - st**2)
    T = fresnel_T(ci, 1.0, n)
    T2 = fresnel_T(ct, n, 1.0)
    E = S * ci * T * T2 * col * np.exp(-ka * h / ct)
    shift_in = h * st / ct  # lateral run inside
    return E, T, T2, shift_in


@pytest.mark.parametrize("dispersive", [False, True])
def test_slab_rays_follow_snell_and_fresnel_exactly(dispersive):
    ior = (1.50, 1.52, 1.56) if dispersive else 1.5
    sc, h, tilt = slab_case(ior=ior)
    ref = Reference(sc, 32)
    d = np.array([0.0, np.sin(tilt), -np.cos(tilt)])
    x0 = np.array([[0.05, -0.1, 1.05], [-0.1, 0.0, 1.05], [0.12, 0.1, 1.05]])
    o = x0 - 2 * d
    for ch in (0, 1, 2):
        n = np.broadcast_to(ior, 3)[ch]
        tr = ref.trace_rays(o, np.broadcast_to(d, o.shape), channel=ch)
        E, T, T2, shift = slab_expected(n, np.array([0.5, 1.0, 2.0])[ch], [1, 0.8, 0.5][ch], h, tilt)
        assert (tr["fate"] == LANDED).all() and (tr["events"] == 2).all()
        w = (
            T
            * T2
            * [1, 0.8, 0.5][ch]
            * np.exp(-[0.5, 1.0, 2.0][ch] * h / np.sqrt(1 - (np.sin(tilt) / n) ** 2))
        )
        np.testing.assert_allclose(tr["weight"], w, rtol=WEIGHT_RTOL)
        # landing: `shift` sideways inside the slab, then along d again for the 0.95 m down
        land_y = x0[:, 1] + shift + 0.95 * np.tan(tilt)
        np.testing.assert_allclose(tr["uv"][:, 1], (land_y + 1) / 2, atol=1e-5)
        np.testing.assert_allclose(tr["uv"][:, 0], (x0[:, 0] + 1) / 2, atol=1e-5)
        np.testing.assert_allclose(tr["last_d"], np.broadcast_to(d, o.shape), atol=1e-6)
        # the books at the single events: fresnel = 1 - T at entry, then of what is left at exit
        b = tr["books"]
        wa = [1, 0.8, 0.5][ch] * T * np.exp(-[0.5, 1.0, 2.0][ch] * h / np.sqrt(1 - (np.sin(tilt) / n) ** 2))
        assert b["fresnel"] == pytest.approx(3 * ((1 - T) + wa * (1 - T2)), rel=WEIGHT_RTOL)


def test_slab_image_is_uniform_T_squared_with_colour_and_absorption():
    sc, h, tilt = slab_case(ior=(1.50, 1.52, 1.56))
    size = 32
    ref = Reference(sc, size)
    # texel centres whose preimage on the top face lies 2 texels inside its edges
    c = (np.arange(size) + 0.5) / size * 2 - 1
    U, V = np.meshgrid(c, c)
    pair, noise = ref.pair(384, channels=(0, 1, 2))
    for ch, n in enumerate((1.50, 1.52, 1.56)):
        E, T, T2, shift = slab_expected(n, [0.5, 1.0, 2.0][ch], [1, 0.8, 0.5][ch], h, tilt)
        y_top = V - (shift + 0.95 * np.tan(tilt))
        inner = (np.abs(U) < 0.3 - 2 * 2 / size) & (np.abs(y_top) < 0.3 - 2 * 2 / size)
        # every photon into such a texel has the same weight: only the count varies
        check_uniform(pair, inner, E, ch, f"slab channel {ch}")
        assert abs(pair.balance(ch)) < 1e-10


def test_water_sheet_refracts_once_and_absorbs_to_the_pool_floor():
    # an open flat sheet (normal up), IOR 1.33, Ka 0.4/m, 0.5 m above the floor; sun at 30 deg
    ka, depth, tilt, n = 0.4, 0.5, np.radians(30), 1.33
    sheet = cs.plane_receiver(center=(0, 0, depth), half=(1.3, 1.3))  # covers the floor's preimage
    g = Glass(sheet.vertices, sheet.faces, np.tile([0, 0, 1.0], (4, 1)), ior=n, absorption=ka, model="SHEET")
    light = Light("SUN", direction=(0, np.sin(tilt), -np.cos(tilt)), strength=1.0)
    sc = CausticScene([g], light, cs.plane_receiver(half=(1.0, 1.0)))
    ref = Reference(sc, 16)
    ct = np.sqrt(1 - (np.sin(tilt) / n) ** 2)
    want = np.cos(tilt) * fresnel_T(np.cos(tilt), 1.0, n) * np.exp(-ka * depth / ct)
    r, _ = ref.pair(512, channels=(1,))
    check_uniform(r, np.ones((16, 16), bool), want, 1, "sheet")
    b = r.books[1]
    assert b["absorbed"] > 0 and b["fresnel"] > 0 and abs(r.balance(1)) < 1e-10


def test_flat_mirror_sends_the_sun_down_with_its_colour():
    # a 0.6 m square mirror at 45 deg: a sun travelling along -x goes straight down onto the floor
    q = np.array([[-0.3, -0.3], [0.3, -0.3], [0.3, 0.3], [-0.3, 0.3]])
    c45 = np.sqrt(0.5)
    v = np.stack([q[:, 0] * c45, q[:, 1], 1.0 + q[:, 0] * c45], 1)  # the plane x = z - 1
    nrm = np.array([c45, 0, -c45])
    f = np.array([[0, 1, 2], [0, 2, 3]])
    if np.cross(v[1] - v[0], v[2] - v[0]) @ nrm < 0:
        f = f[:, ::-1].copy()
    col = np.array([0.9, 0.7, 0.5])
    g = Glass(v, f, np.tile(nrm, (4, 1)), color=col, model="MIRROR")
    sc = CausticScene(
        [g], Light("SUN", direction=(-1, 0, 0), strength=3.0), cs.plane_receiver(half=(1.0, 1.0))
    )
    size = 20
    ref = Reference(sc, size)
    r, _ = ref.pair(512)
    c = (np.arange(size) + 0.5) / size * 2 - 1
    U, V = np.meshgrid(c, c)
    inner = (np.abs(U) < 0.3 * c45 - 0.1) & (np.abs(V) < 0.3 - 0.1)
    for ch in range(3):
        img = r.images[0, ..., ch]
        check_uniform(r, inner, 3.0 * col[ch], ch, f"mirror channel {ch}")
        assert img[(np.abs(U) > 0.3) | (np.abs(V) > 0.4)].max() == 0
        assert abs(r.balance(ch)) < 1e-10
    # mirror loss = (1 - colour) of what hit it: everything that landed had colour applied
    for ch in range(3):
        b = r.books[ch]
        assert b["absorbed"] == pytest.approx(
            (1 - col[ch]) / col[ch] * (b["received"] + b["off_image"] + b["missed_receiver"]), rel=1e-9
        )


# --------------------------------------------------------------------------------------------
# several surfaces: the paraxial focus from ray-transfer matrices


def paraxial_focus(surfaces, n_after):
    """Surfaces top to bottom as (z, radius of curvature (signed, centre below = +R), n after).

    Light travels down (-z). Returns the z where a ray parallel to the axis at small height
    crosses it. Matrices act on (height, n * slope)."""
    y, nu = 1e-6, 0.0
    z_prev, n_prev = surfaces[0][0], 1.0
    for z, R, n2 in surfaces:
        y = y + (z_prev - z) * nu / n_prev  # transfer
        nu = nu - (n2 - n_prev) / R * y  # refraction, power (n2 - n1) / R
        z_prev, n_prev = z, n2
    return z_prev - y / (nu / n_prev) * -1 if nu != 0 else None


def axis_crossings(ref, heights, z0, channel=1):
    o = np.stack([heights, np.zeros_like(heights), np.full_like(heights, z0)], 1)
    d = np.tile([0, 0, -1.0], (heights.size, 1))
    tr = ref.trace_rays(o, d, channel=channel)
    p, dd = tr["last_p"], tr["last_d"]
    t = -p[:, 0] / dd[:, 0]
    return p[:, 2] + t * dd[:, 2], tr


def focus_at_zero_height(ref, scale, z0):
    hs = scale * np.array([0.02, 0.03, 0.04, 0.05])
    z, tr = axis_crossings(ref, hs, z0)
    # spherical aberration: z(h) = z0 + a h^2 + b h^4
    A = np.stack([np.ones_like(hs), hs**2, hs**4], 1)
    coef = np.linalg.lstsq(A, z, rcond=None)[0]
    return coef[0], tr


def test_hollow_sphere_shell_focuses_where_the_thick_lens_formula_says():
    # four surfaces: outer (R 0.5) in, inner (R 0.4) out into the air inside, inner in, outer out
    R, r, n, zc = 0.5, 0.4, 1.5, 1.0
    vo, fo, no = cs.uv_sphere(R, 256, 128, center=(0, 0, zc))
    vi, fi, ni = inverted_sphere(r, 256, 128, center=(0, 0, zc))
    v = np.concatenate([vo, vi])
    f = np.concatenate([fo, fi + vo.shape[0]])
    nn = np.concatenate([no, ni])
    sc = CausticScene(
        [Glass(v, f, nn, ior=n)], Light("SUN", direction=(0, 0, -1)), cs.plane_receiver(half=(2, 2))
    )
    ref = Reference(sc, 8)
    surfaces = [(zc + R, R, n), (zc + r, r, 1.0), (zc - r, -r, n), (zc - R, -R, 1.0)]
    want = paraxial_focus(surfaces, 1.0)
    got, tr = focus_at_zero_height(ref, R, zc + 2)
    print(f"shell: focus z {got:.5f}, thick-lens {want:.5f}")
    assert (tr["events"] == 4).all()
    # the mesh's normals (256 segments) deviate by 1 - cos(pi / 256) = 7.5e-5 from the sphere's
    assert abs(got - want) < 2e-3 * abs(want - (zc - R))
    # four normal-incidence Fresnel transmissions
    T0 = 1 - ((n - 1) / (n + 1)) ** 2
    assert tr["weight"][0] == pytest.approx(T0**4, rel=2e-4)


def test_two_stacked_balls_of_different_glass_focus_through_both():
    R, z1, z2, n1, n2 = 0.3, 1.6, 0.9, 1.5, 1.7
    v1, f1, no1 = cs.uv_sphere(R, 256, 128, center=(0, 0, z1))
    v2, f2, no2 = cs.uv_sphere(R, 256, 128, center=(0, 0, z2))
    glasses = [Glass(v1, f1, no1, ior=n1, name="top"), Glass(v2, f2, no2, ior=n2, name="bottom")]
    sc = CausticScene(glasses, Light("SUN", direction=(0, 0, -1)), cs.plane_receiver(half=(2, 2)))
    ref = Reference(sc, 8)
    surfaces = [(z1 + R, R, n1), (z1 - R, -R, 1.0), (z2 + R, R, n2), (z2 - R, -R, 1.0)]
    want = paraxial_focus(surfaces, 1.0)
    got, tr = focus_at_zero_height(ref, R * 0.3, z1 + 1)
    print(f"stacked: focus z {got:.5f}, matrices {want:.5f}")
    assert (tr["events"] == 4).all()
    assert abs(got - want) < 2e-3 * abs(want - (z2 - R))
    T = [1 - ((a - 1) / (a + 1)) ** 2 for a in (n1, n2)]
    assert tr["weight"][0] == pytest.approx(T[0] ** 2 * T[1] ** 2, rel=2e-4)


# --------------------------------------------------------------------------------------------
# total internal reflection followed: a light guide


def rod_scene(cap=16):
    v, f, n = cs.box([0.0, -0.02, 0.98], [1.0, 0.02, 1.02])
    light = Light("POINT", position=(-0.1, 0, 1.0), power=100.0)
    wall = cs.plane_receiver(center=(1.2, 0, 1.0), half=(0.6, 0.6), z_axis=(-1, 0, 0))
    return CausticScene([Glass(v, f, n, ior=1.5)], light, wall)


def test_a_rod_guides_all_the_light_it_takes_in_to_its_far_end():
    sc = rod_scene()
    ref = Reference(sc, 16)
    # what enters the end face at x = 0, with Fresnel in and (by reciprocity, the same) out
    k = 400
    s = (np.arange(k) + 0.5) / k * 0.04 - 0.02
    Y, Z = np.meshgrid(s, s)
    r2 = 0.1**2 + Y**2 + Z**2
    cos_i = 0.1 / np.sqrt(r2)
    T = np.vectorize(fresnel_T)(cos_i, 1.0, 1.5)
    want = (100 / (4 * np.pi) * cos_i / r2 * T**2).sum() * (0.04 / k) ** 2
    r = ref.run(1024, channels=(1,))
    b = r.books[1]
    got = b["received"] + b["off_image"]
    print(f"rod: landed {got:.6f} W, closed form {want:.6f} W; books {b}")
    assert got == pytest.approx(want, rel=2e-3)
    assert b["cap"] == 0 and b["missed_receiver"] < 1e-3 * got
    assert abs(r.balance(1)) < 1e-10
    # and the paths really bounce: rays into the end face's corners take several TIR events
    o = np.array([[-0.1, 0, 1.0]] * 3)
    d = np.array([[0.1, 0.019, 0.0], [0.1, 0.013, 0.017], [0.1, 0.0, -0.019]])
    tr = ref.trace_rays(o, d)
    assert (tr["fate"] == LANDED).all() and (tr["events"] >= 5).all(), tr["events"]


def test_the_cap_ends_paths_and_books_them():
    sc = rod_scene()
    ref = Reference(sc, 16, cap=4)
    r = ref.run(256, channels=(1,))
    b = r.books[1]
    assert b["cap"] > 0.2 * (b["received"] + b["cap"])
    assert abs(r.balance(1)) < 1e-10
    tr = ref.trace_rays([[-0.1, 0, 1.0]], [[0.1, 0.019, 0.0]])
    assert tr["fate"][0] == CAP


# --------------------------------------------------------------------------------------------
# water touching glass: the medium stack


def water_block_scene(tilt=0.0, ka_g=0.3, ka_w=0.8):
    """A glass block with a closed chamber; water fills it, its surface pushed 2 mm into the glass
    all round (as an artist models water in a glass)."""
    vo, fo, no = cs.box([-0.4, -0.4, 0.5], [0.4, 0.4, 1.1])
    vi, fi, ni = flipped_box([-0.3, -0.3, 0.6], [0.3, 0.3, 1.0])  # the chamber's walls
    v = np.concatenate([vo, vi])
    f = np.concatenate([fo, fi + vo.shape[0]])
    glass = Glass(v, f, np.concatenate([no, ni]), ior=1.5, absorption=ka_g, name="glass")
    vw, fw, nw = cs.box([-0.302, -0.302, 0.598], [0.302, 0.302, 1.002])
    water = Glass(vw, fw, nw, ior=1.33, absorption=ka_w, name="water")
    light = Light("SUN", direction=(0, np.sin(tilt), -np.cos(tilt)), strength=1.0)
    return CausticScene([glass, water], light, cs.plane_receiver(half=(1.0, 1.0)))


def test_water_in_glass_refracts_by_the_ratio_of_the_two_iors():
    tilt = np.radians(25)
    sc = water_block_scene(tilt)
    ref = Reference(sc, 16)
    d = np.array([0.0, np.sin(tilt), -np.cos(tilt)])
    x0 = np.array([[0.0, -0.1, 1.1], [0.1, -0.05, 1.1]])
    tr = ref.trace_rays(x0 - d, np.tile(d, (2, 1)))
    # surfaces (z, n after): block top 1.1 -> glass; water top 1.002 -> water (1.5 -> 1.33);
    # chamber top 1.0 passes straight (leaving glass, still in water); chamber floor 0.6 -> glass
    # (1.33 -> 1.5); water floor 0.598 passes straight; block floor 0.5 -> air
    layers = [(1.1, 1.002, 1.5, 0.3), (1.002, 0.6, 1.33, 0.8), (0.6, 0.5, 1.5, 0.3)]
    s = np.sin(tilt)
    shift, absorb = 0.0, 0.0
    for top, bot, n, ka in layers:
        ct = np.sqrt(1 - (s / n) ** 2)
        shift += (top - bot) * (s / n) / ct
        absorb += ka * (top - bot) / ct
    shift += 0.5 * np.tan(tilt)
    T = 1.0
    seq = [(1.0, 1.5), (1.5, 1.33), (1.33, 1.5), (1.5, 1.0)]
    for n1, n2 in seq:
        T *= fresnel_T(np.sqrt(1 - (s / n1) ** 2), n1, n2)
    assert (tr["fate"] == LANDED).all()
    assert (tr["events"] == 6).all()  # two straight passes are events too
    np.testing.assert_allclose(tr["weight"], T * np.exp(-absorb), rtol=WEIGHT_RTOL)
    np.testing.assert_allclose(tr["uv"][:, 1], (x0[:, 1] + shift + 1) / 2, atol=1e-5)
    np.testing.assert_allclose(tr["last_d"], np.tile(d, (2, 1)), atol=1e-6)


def test_water_in_glass_image_at_normal_incidence():
    sc = water_block_scene(0.0)
    size = 40
    ref = Reference(sc, size)
    r, _ = ref.pair(512, channels=(1,))
    c = (np.arange(size) + 0.5) / size * 2 - 1
    U, V = np.meshgrid(c, c)
    chamber = (np.abs(U) < 0.25) & (np.abs(V) < 0.25)
    wall = (np.abs(U) > 0.36) & (np.abs(U) < 0.39) & (np.abs(V) < 0.25)  # texels in x 0.35..0.40
    T = 1.0
    for n1, n2 in [(1.0, 1.5), (1.5, 1.33), (1.33, 1.5), (1.5, 1.0)]:
        T *= 1 - ((n1 - n2) / (n1 + n2)) ** 2
    # inside glass from 1.1 to the water's top 1.002 and from the chamber floor 0.6 to 0.5, in
    # water from 1.002 to 0.6 (the water is the top of the stack in the 2 mm overlap above)
    want_chamber = T * np.exp(-0.3 * (0.098 + 0.1) - 0.8 * 0.402)
    Tg = (1 - 0.04) ** 2
    want_wall = Tg * np.exp(-0.3 * 0.6)
    check_uniform(r, chamber, want_chamber, 1, "water chamber")
    check_uniform(r, wall, want_wall, 1, "glass wall")
    assert abs(r.balance(1)) < 1e-10


# --------------------------------------------------------------------------------------------
# the receiver's texel areas


def test_texel_world_area_exact_on_a_curved_receiver():
    # a half cylinder (radius 1, 2 m long) of 24 facets, unrolled with u ~ (angle)^2 so that the
    # facets' world / uv densities differ
    k, size = 24, 37
    th = np.linspace(0, np.pi, k + 1)
    ucut = 0.05 + 0.9 * (np.arange(k + 1) / k) ** 2
    verts, faces, uv = [], [], []
    for i in range(k + 1):
        for y in (0.0, 2.0):
            verts.append([np.cos(th[i]), y, np.sin(th[i])])
    for i in range(k):
        a, b, c, d = 2 * i, 2 * i + 1, 2 * i + 3, 2 * i + 2
        for tri in ((a, b, c), (a, c, d)):
            faces.append(tri)
            uv.append([[ucut[t // 2], 0.1 + 0.8 * (t % 2)] for t in tri])
    rec = Receiver(np.array(verts), np.array(faces), np.array(uv))
    area = texel_world_area(rec.vertices, rec.faces, rec.uv, size)
    chord = 2 * np.sin(np.pi / k / 2)
    assert area.sum() == pytest.approx(k * chord * 2.0, rel=1e-12)
    # texel (row 18, col 33) lies wholly in the last facet: its density times the texel's uv area
    assert ucut[k - 1] < 33 / size and 34 / size < ucut[k]
    dens = chord * 2.0 / ((ucut[k] - ucut[k - 1]) * 0.8)
    assert area[18, 33] == pytest.approx(dens / size**2, rel=1e-9)
    # and a texel across a facet edge holds the two densities' shares
    e = ucut[12]
    col = int(e * size)
    d1 = chord * 2.0 / ((ucut[12] - ucut[11]) * 0.8)
    d2 = chord * 2.0 / ((ucut[13] - ucut[12]) * 0.8)
    assert ucut[11] < col / size and (col + 1) / size < ucut[13]
    want = (d1 * (e - col / size) + d2 * ((col + 1) / size - e)) / size
    assert area[18, col] == pytest.approx(want, rel=1e-9)


def test_books_names():
    assert BOOKS[0] == "emitted"
    assert set(BOOKS) >= {"received", "missed_glass", "missed_receiver", "cap", "fresnel", "absorbed"}
    assert MISSED_GLASS != LANDED

"""The CPU caustic bake against closed forms: IOR = 1, slabs, stretched UVs, scale, errors.

The sphere against the photon-trace reference is in test_caustics_reference.py.
"""

import numpy as np
import pytest

from caustic_addon.bake import bake_caustics
from caustic_addon.core import caustic_scenes as cs
from caustic_addon.core import caustics
from caustic_addon.core.raster import splat_exact, splat_supersampled
from caustic_addon.core.scene import BakeSettings, CausticScene, Glass, Light, Receiver, SceneError


def rel_l1(a, b):
    return float(np.abs(np.asarray(a, float) - b).sum() / np.abs(b).sum())


def point_light_texel_average(intensity, height, half, size, light_xy=(0.0, 0.0)):
    """Exact texel average of I h / r^3 over a square receiver [-half, half]^2 at distance h:
    the integral is I times the solid angle of each texel's rectangle, atan(xy / (h r))."""
    e = np.linspace(-half, half, size + 1)
    x = e - light_xy[0]
    y = e - light_xy[1]
    X, Y = np.meshgrid(x, y)  # [row = y, col = x]
    om = np.arctan(X * Y / (height * np.sqrt(X * X + Y * Y + height * height)))
    cell = om[1:, 1:] - om[1:, :-1] - om[:-1, 1:] + om[:-1, :-1]
    area = (2 * half / size) ** 2
    return intensity * cell / area


# books: paths11 makes these count. Today core/caustics.py closes its books (dropped += what the
# others leave), so books_balance is 0 whatever the bake does and the tests asserting it test
# nothing (issue 10); the image x texel area = flux_received check below is that same sum.
def books_balance(r):
    return abs(r.flux_received + r.flux_dropped + r.flux_lost - r.flux_emitted) / r.flux_emitted


# ---------------------------------------------------------------------------------------------
# the rasteriser


def test_exact_coverage_of_known_triangles_and_winding():
    # the triangle (0,0) (2,0) (0,2) over a 2x2 grid: texel (0,0) full, (0,1) and (1,0) half
    p = np.array([[[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]]])
    img = splat_exact(p, np.array([2.0]), 2, 2)  # weight 2 over area 2: density 1
    assert np.allclose(img, [[1.0, 0.5], [0.5, 0.0]], atol=1e-14)
    img_cw = splat_exact(p[:, ::-1], np.array([2.0]), 2, 2)
    assert np.allclose(img, img_cw, atol=1e-14)  # a flipped triangle deposits the same


def _poly_area(p):
    p = np.asarray(p)
    if len(p) < 3:
        return 0.0
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _clip_box(poly, col, row):
    """Sutherland-Hodgman clip of a polygon to the texel [col, col+1] x [row, row+1]."""
    out = [np.asarray(q, float) for q in poly]
    for axis, bound, keep_below in ((0, col, False), (0, col + 1, True), (1, row, False), (1, row + 1, True)):
        inp, out = out, []
        for k in range(len(inp)):
            a, b = inp[k], inp[(k + 1) % len(inp)]
            ia = a[axis] <= bound if keep_below else a[axis] >= bound
            ib = b[axis] <= bound if keep_below else b[axis] >= bound
            if ia:
                out.append(a)
            if ia != ib:
                t = (bound - a[axis]) / (b[axis] - a[axis])
                out.append(a + t * (b - a))
        if not out:
            return []
    return out


def test_exact_coverage_conserves_and_matches_fine_sampling():
    rng = np.random.default_rng(3)
    big = np.clip(rng.uniform(2, 14, size=(200, 1, 2)) + rng.normal(scale=1.5, size=(200, 3, 2)), 0.1, 15.9)
    tiny = rng.uniform(3, 4, size=(50, 1, 2)) + rng.normal(scale=1e-3, size=(50, 3, 2))
    p = np.concatenate([big, tiny])
    w = rng.uniform(0.5, 1.0, size=(p.shape[0], 2))
    img = splat_exact(p, w, 16, 16)
    assert np.allclose(img.sum(axis=(0, 1)), w.sum(axis=0), rtol=1e-12)  # tiny ones too
    assert img.min() > -1e-12
    # an independent exact answer: clip each triangle against each texel (Sutherland-Hodgman)
    exact_big = splat_exact(big[:40], w[:40], 16, 16)
    brute = np.zeros((16, 16, 2))
    for tri, wt in zip(big[:40], w[:40], strict=True):
        area = abs(_poly_area(tri))
        lo, hi = np.floor(tri.min(axis=0)).astype(int), np.floor(tri.max(axis=0)).astype(int)
        for row in range(max(lo[1], 0), min(hi[1], 15) + 1):
            for col in range(max(lo[0], 0), min(hi[0], 15) + 1):
                brute[row, col] += wt * abs(_poly_area(_clip_box(tri, col, row))) / area
    assert np.abs(exact_big - brute).max() < 1e-12
    # GPU-style sampling loses triangles that cover no sample; exact coverage does not
    lost = 1 - splat_supersampled(tiny, w[200:], 16, 16, samples=4).sum() / w[200:].sum()
    assert lost > 0.5
    # weight outside the grid is lost, inside kept: a triangle half off the left edge
    half_off = np.array([[[-1.0, 0.0], [1.0, 0.0], [1.0, 2.0]]])
    assert np.isclose(splat_exact(half_off, np.array([2.0]), 4, 4).sum(), 1.5)


# ---------------------------------------------------------------------------------------------
# IOR = 1 reproduces the unoccluded light


def test_ior_one_point_light_is_the_direct_irradiance():
    # the ball's light cone covers the whole receiver, so every texel sees light through it
    sc = cs.sphere_scene("POINT", radius=0.5, height=3.0, light_height=4.0, ior=1.0, segments=48, rings=24)
    size = 64
    r = bake_caustics(sc, BakeSettings(rays=128, size=size))
    truth = point_light_texel_average(sc.light.intensity, 4.0, 1.0, size)
    err = rel_l1(r.image[..., 1], truth)
    assert err < 0.01, err
    assert err < 1e-3  # measured 1.6e-4 at 128^2 rays: a looser bound would hide a regression
    assert np.array_equal(r.image[..., 0], r.image[..., 2])
    assert r.flux_lost < 1e-9 * r.flux_emitted  # no Fresnel loss at IOR 1
    assert books_balance(r) < 1e-9  # books: paths11 makes these count
    # emitted toward the glass = I x the solid angle of the ball's cone, up to tessellation
    omega = 2 * np.pi * (1 - np.sqrt(1 - (0.5 / 1.0) ** 2))
    assert abs(r.flux_emitted / (sc.light.intensity * omega) - 1) < 0.01


def test_ior_one_tilted_sun_is_s_cos_theta():
    tilt = np.radians(20)
    v, f, n = cs.uv_sphere(2.5, 48, 24, center=(0, 0, 3.0))
    light = Light("SUN", direction=(0, np.sin(tilt), -np.cos(tilt)), strength=3.0)
    sc = CausticScene([Glass(v, f, n, ior=1.0)], light, cs.plane_receiver(half=(1.0, 1.0)))
    r = bake_caustics(sc, BakeSettings(rays=96, size=32))
    truth = 3.0 * np.cos(tilt)
    assert np.abs(r.image[..., 1] / truth - 1).max() < 1e-6
    assert books_balance(r) < 1e-9  # books: paths11 makes these count


def test_eq8_per_ray_irradiance_matches_the_direct_light_at_ior_one():
    sc = cs.sphere_scene("POINT", radius=0.5, height=3.0, light_height=4.0, ior=1.0, segments=48, rings=24)
    e8, fr, origin = caustics.per_ray_irradiance(sc, 64)
    # the receiver hit of each grid ray, from the frame (straight rays at IOR 1)
    g = np.linspace(-1, 1, 64)
    s, t = np.meshgrid(g, g)
    o, d = fr.rays(s.reshape(-1), t.reshape(-1))
    o = o + origin
    lam = -o[:, 2] / d[:, 2]
    p = o + lam[:, None] * d
    inside = (np.abs(p[:, 0]) < 1) & (np.abs(p[:, 1]) < 1) & (e8.reshape(-1) > 0)
    truth = sc.light.intensity * 4.0 / np.linalg.norm(p - sc.light.position, axis=1) ** 3
    rel = np.abs(e8.reshape(-1)[inside] / truth[inside] - 1)
    assert inside.sum() > 500 and rel.max() < 0.02 and np.median(rel) < 5e-3


# ---------------------------------------------------------------------------------------------
# slabs


def _fresnel_t(cos_i, n1, n2):
    ci = cos_i
    st = n1 / n2 * np.sqrt(1 - ci * ci)
    ct = np.sqrt(1 - st * st)
    rs = ((n1 * ci - n2 * ct) / (n1 * ci + n2 * ct)) ** 2
    rp = ((n2 * ci - n1 * ct) / (n2 * ci + n1 * ct)) ** 2
    return 1 - 0.5 * (rs + rp)


def test_flat_slab_transmits_uniformly_with_fresnel_and_absorption():
    n, ka, thick = 1.5, 2.0, 0.2
    sc = cs.slab_scene(thickness=thick, width=1.2, ior=n)
    sc.glasses[0].absorption[:] = ka
    size = 64
    r = bake_caustics(sc, BakeSettings(rays=128, size=size))
    img = r.image[..., 1]
    c = (np.arange(size) + 0.5) / size * 2 - 1
    X, Y = np.meshgrid(c, c)
    inner = (np.abs(X) < 0.55) & (np.abs(Y) < 0.55)
    truth = _fresnel_t(1.0, 1.0, n) ** 2 * np.exp(-ka * thick)
    assert np.abs(img[inner] / truth - 1).max() < 1e-9
    # outside the slab's footprint no glass light lands
    assert img[(np.abs(X) > 0.62) | (np.abs(Y) > 0.62)].max() < 1e-12 * truth  # rounding only
    assert books_balance(r) < 1e-9  # books: paths11 makes these count


def test_tilted_slab_shifts_the_light_by_the_analytic_offset():
    n, thick, tilt = 1.5, 0.3, np.radians(40)
    width = 0.8
    v, f, nrm = cs.box([-3, -width / 2, -thick / 2], [3, width / 2, thick / 2])
    c, s = np.cos(tilt), np.sin(tilt)
    R = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    sc = CausticScene(
        [Glass(v @ R.T + [0, 0, 1.0], f, nrm @ R.T, ior=n)],
        Light("SUN", direction=(0, 0, -1.0), strength=1.0),
        cs.plane_receiver(half=(1.0, 1.0)),
    )
    size = 256
    r = bake_caustics(sc, BakeSettings(rays=256, size=size))
    prof = r.image[..., 1].mean(axis=1)  # along y (rows), averaged over x
    # vertical rays refract at the tilted top face and leave the bottom face vertical again,
    # displaced sideways by thick sin(theta - theta_t) / cos(theta_t) (toward +y for this tilt).
    # The band's +y end is the ray through the top face's +y edge, moved by that shift (the
    # -y end is the bottom face's edge, which does not move).
    theta_t = np.arcsin(np.sin(tilt) / n)
    shift = thick * np.sin(tilt - theta_t) / np.cos(theta_t)
    top_edge_y = (R @ [0, width / 2, thick / 2])[1]
    edge = top_edge_y + shift
    truth = _fresnel_t(np.cos(tilt), 1.0, n) ** 2
    y = (np.arange(size) + 0.5) / size * 2 - 1
    lit = prof > 0.5 * truth
    measured_edge = y[lit].max() + 1 / size  # right side of the last lit texel
    assert abs(measured_edge - edge) < 2.0 / size
    # inside the band, away from its ends, the light is uniform S T(theta)^2
    band = (y > edge - 0.25) & (y < edge - 0.05)
    assert np.abs(prof[band] / truth - 1).max() < 1e-6
    assert shift > 10 * (2.0 / size)  # the test can see the shift


# ---------------------------------------------------------------------------------------------
# receivers: stretched UVs, no UVs


def test_stretched_receiver_uvs_keep_a_uniform_light_uniform():
    # a 2 m x 1 m receiver whose UVs are sheared and scaled anisotropically (an affine chart):
    # the bake divides by each texel's world area, so a uniform light stays uniform everywhere
    rec = cs.plane_receiver(half=(1.0, 0.5), nx=3, ny=2)
    uv = rec.uv.copy()
    uv = np.stack([0.2 + 0.7 * uv[..., 0] + 0.1 * uv[..., 1], 0.05 + 0.3 * uv[..., 0] + 0.6 * uv[..., 1]], -1)
    rec = Receiver(rec.vertices, rec.faces, uv)
    v, f, nrm = cs.box([-1.5, -1.5, -0.1], [1.5, 1.5, 0.1])
    sc = CausticScene([Glass(v + [0, 0, 1], f, nrm, ior=1.0)], Light("SUN", strength=2.0), rec)
    r = bake_caustics(sc, BakeSettings(rays=64, size=32))
    img = r.image[..., 1]
    area = r.extra["texel_area"]
    full = area > (1 - 1e-9) * area.max()
    assert full.sum() > 100 and (area > 0).sum() > full.sum()  # also partly covered texels
    # uniform S in every fully covered texel; partly covered ones hold the light that fell
    # inside the receiver's UV outline plus what the plane extends beyond it (documented)
    assert np.abs(img[full] / 2.0 - 1).max() < 1e-9
    assert abs(r.flux_received / (2.0 * 2.0) - 1) < 0.02


def test_non_affine_receiver_uvs_converge_to_uniform():
    # UVs warped per vertex (u = x^1.7): the chart is piecewise affine, the receiver hit is an
    # exact mesh hit and landing triangles are straight in UV space; texels next to a face edge
    # see the kink at a triangle's scale, so the error falls as the rays grow
    rec = cs.plane_receiver(half=(1.0, 0.5), nx=4, ny=4)
    uv = rec.uv.copy()
    uv[..., 0] = uv[..., 0] ** 1.7
    rec = Receiver(rec.vertices, rec.faces, uv)
    v, f, nrm = cs.box([-1.5, -1.5, -0.1], [1.5, 1.5, 0.1])
    sc = CausticScene([Glass(v + [0, 0, 1], f, nrm, ior=1.0)], Light("SUN", strength=2.0), rec)
    errs = []
    for n in (128, 256):
        r = bake_caustics(sc, BakeSettings(rays=n, size=32))
        img, area = r.image[..., 1], r.extra["texel_area"]
        full = area > 0.999 * np.median(area[area > 0])
        inner = np.zeros_like(full)
        inner[2:-2, 2:-2] = (
            full[2:-2, 2:-2] & full[:-4, 2:-2] & full[4:, 2:-2] & full[2:-2, :-4] & full[2:-2, 4:]
        )
        errs.append(np.abs(img[inner] / 2.0 - 1).mean())
    assert errs[1] < 0.6 * errs[0] and errs[1] < 0.01, errs


def test_receiver_without_uvs_is_a_clear_error():
    rec = cs.plane_receiver()
    rec = Receiver(rec.vertices, rec.faces, np.zeros_like(rec.uv))
    sc = cs.sphere_scene()
    sc = CausticScene(sc.glasses, sc.light, rec)
    with pytest.raises(SceneError, match="UV"):
        bake_caustics(sc, BakeSettings(rays=8, size=8))


def test_light_inside_the_glass_or_its_bounding_sphere_is_a_clear_error():
    sc = cs.sphere_scene()
    inside = CausticScene(sc.glasses, Light("POINT", position=(0, 0, 1.1), name="Lamp"), sc.receiver)
    with pytest.raises(SceneError, match="Lamp' is inside the glass"):
        bake_caustics(inside, BakeSettings(rays=8, size=8))
    # a box's bounding sphere reaches past its faces: near a corner but outside the box
    v, f, nrm = cs.box([-0.5, -0.5, 0.5], [0.5, 0.5, 1.5])
    box = CausticScene([Glass(v, f, nrm)], Light("POINT", position=(0, 0, 1.6), name="Lamp"), sc.receiver)
    with pytest.raises(SceneError, match="bounding sphere"):
        bake_caustics(box, BakeSettings(rays=8, size=8))


# ---------------------------------------------------------------------------------------------
# invariance: far from the origin, tiny and huge scales


@pytest.mark.parametrize("kind", ["POINT", "SUN"])
def test_far_from_origin_and_scaled_scenes_give_the_same_image(kind):
    st = BakeSettings(rays=96, size=32)
    base = bake_caustics(cs.sphere_scene(kind, segments=32, rings=16), st).image[..., 1].astype(float)
    far = cs.sphere_scene(kind, segments=32, rings=16, offset=(1e4, -1e4, 1e4))
    got = bake_caustics(far, st).image[..., 1]
    assert rel_l1(got, base) < 1e-5, rel_l1(got, base)
    for scale in (1e-3, 1e3):
        sc = cs.sphere_scene(kind, segments=32, rings=16, scale=scale)
        got = bake_caustics(sc, st).image[..., 1].astype(float)
        # same power: irradiance goes as 1/scale^2 for a point light, unchanged for a sun
        k = scale**2 if kind == "POINT" else 1.0
        assert rel_l1(got * k, base) < 1e-5, (scale, rel_l1(got * k, base))


# ---------------------------------------------------------------------------------------------
# flux books, dispersion, spot, backends


# The ray setting is a budget of rays traced, the silhouette's clip included (the uniform grid
# this replaced traced ~4.6k rays at "32^2", 36 bisections per silhouette edge): from 64^2 up
# the books' shares are within the bounds below; at a 32^2 budget Fresnel at the silhouette is
# still coarse (received 0.74 of what reached the glass), so the balance alone is checked there.
@pytest.mark.parametrize("rays", [32, 64, 128])
def test_flux_books_balance_at_every_resolution(rays):
    sc = cs.sphere_scene("POINT", segments=48, rings=24)
    r = bake_caustics(sc, BakeSettings(rays=rays, size=32))
    assert books_balance(r) < 1e-9
    assert abs(r.extra["imbalance"]).max() < 1e-12  # the full books, missed glass and direct too
    assert r.extra["rays_traced"] <= rays * rays
    if rays == 32:
        return
    assert r.flux_received > 0.75 * r.flux_emitted
    # the image holds exactly the received flux: irradiance x texel world area
    # books: paths11 makes these count (flux_received is summed from the image today)
    got = (r.image[..., 1].astype(float) * r.extra["texel_area"]).sum()
    assert abs(got / r.flux_received - 1) < 1e-6
    omega = 2 * np.pi * (1 - np.sqrt(1 - (0.5 / 3.0) ** 2))
    assert abs(r.flux_emitted / (sc.light.intensity * omega) - 1) < 0.01


def test_dispersion_bakes_one_ior_per_channel():
    sc = cs.sphere_scene("POINT", segments=48, rings=24)
    sc.glasses[0].ior[:] = [1.49, 1.50, 1.52]
    st = BakeSettings(rays=64, size=32, dispersion=True)
    r = bake_caustics(sc, st)
    for ch in range(3):
        one = cs.sphere_scene("POINT", segments=48, rings=24, ior=float(sc.glasses[0].ior[ch]))
        ref = bake_caustics(one, BakeSettings(rays=64, size=32)).image[..., ch]
        assert rel_l1(r.image[..., ch], ref) < 1e-6
    assert rel_l1(r.image[..., 0], r.image[..., 2]) > 0.02  # the channels differ
    off = bake_caustics(sc, BakeSettings(rays=64, size=32, dispersion=False))
    assert np.array_equal(off.image[..., 0], off.image[..., 2])


def test_spot_light_limits_the_flux_to_its_cone():
    sc = cs.sphere_scene("SPOT", segments=48, rings=24)
    full = bake_caustics(cs.sphere_scene("POINT", segments=48, rings=24), BakeSettings(rays=96, size=32))
    sc.light.spot_size = np.radians(8.0)  # narrower than the ball (9.6 degrees half angle)
    sc.light.spot_blend = 0.0
    r = bake_caustics(sc, BakeSettings(rays=96, size=32))
    cone = 2 * np.pi * (1 - np.cos(np.radians(4.0)))
    assert abs(r.flux_emitted / (sc.light.intensity * cone) - 1) < 0.03
    assert r.flux_emitted < 0.5 * full.flux_emitted


def test_backends():
    sc = cs.sphere_scene(segments=16, rings=8)
    st = BakeSettings(rays=16, size=8)
    assert bake_caustics(sc, st, backend="numpy").backend == "numpy"
    from caustic_addon.gpu.host import GPUUnavailable

    for b in ("moderngl", "blender"):
        try:
            assert bake_caustics(sc, st, backend=b).backend == b  # the GPU passes
        except GPUUnavailable:
            pass
    with pytest.raises(ValueError):
        bake_caustics(sc, st, backend="cuda")


def test_light_frame_encloses_the_glass():
    sc = cs.sphere_scene(segments=32, rings=16)
    fr = caustics.fit_light_frame(sc.light, sc.glasses)
    # every vertex projects inside the frustum's square, and the bounding sphere touches it
    rel = sc.glasses[0].vertices - fr.origin
    z = rel @ fr.w
    assert (z > 0).all()
    assert (np.abs(rel @ fr.x / z) <= fr.half).all() and (np.abs(rel @ fr.y / z) <= fr.half).all()
    c, rad = caustics.glass_bounds(sc.glasses)
    assert np.isclose(fr.half, rad / np.sqrt(np.sum((c - fr.origin) ** 2) - rad**2), rtol=1e-6)


# ---------------------------------------------------------------------------------------------
# books that count: a broken Fresnel transmission shows


def test_a_broken_fresnel_transmission_breaks_the_books(broken_fresnel):
    sc = cs.sphere_scene("POINT", segments=48, rings=24)
    r = bake_caustics(sc, BakeSettings(rays=64, size=32))
    # received falls to ~0.09 of what it was, and nothing books the difference
    assert books_balance(r) > 0.5
    assert abs(r.extra["imbalance"][1]) > 0.3


def test_water_touching_glass_transmits_the_product_of_its_interfaces():
    # a glass slab with a water slab overlapping its lower half (the water's top inside the
    # glass, as an artist models water in a glass): straight down, four interfaces, of which
    # the glass's inner wall inside the water is passed straight (both sides water)
    v, f, n = cs.box([-1.2, -1.2, 1.0], [1.2, 1.2, 1.4])
    w_v, w_f, w_n = cs.box([-1.1, -1.1, 0.6], [1.1, 1.1, 1.2])
    sc = CausticScene(
        [Glass(v, f, n, ior=1.5, name="glass"), Glass(w_v, w_f, w_n, ior=1.33, name="water")],
        Light("SUN", direction=(0, 0, -1.0), strength=2.0),
        cs.plane_receiver(half=(1.0, 1.0)),
    )
    r = bake_caustics(sc, BakeSettings(rays=64, size=16))
    truth = 2.0 * _fresnel_t(1.0, 1.0, 1.5) * _fresnel_t(1.0, 1.5, 1.33) * _fresnel_t(1.0, 1.33, 1.0)
    assert np.abs(r.image[..., 1] / truth - 1).max() < 1e-9
    assert abs(r.extra["imbalance"]).max() < 1e-12


# ---------------------------------------------------------------------------------------------
# glass as artists model it


def _closed_outward(g):
    f = g.faces
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    p = g.vertices[f]
    volume = np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6
    return bool((counts == 2).all()), volume


def test_wine_glass_is_a_closed_thin_shell_and_light_crosses_four_surfaces_and_more():
    from caustic_addon.core import transport as tp

    g = cs.wine_glass()
    closed, volume = _closed_outward(g)
    assert closed and volume > 0
    # a 2 mm shell: its glass volume is far below the volume it encloses (bowl, stem, foot)
    assert volume < 0.15 * np.pi * 0.045**2 * 0.2
    sc = cs.wine_glass_scene()
    G = tp.prepare_glass(sc.glasses)
    R = tp.prepare_receivers([sc.receiver])
    fr = caustics.fit_light_frame(sc.light, sc.glasses)
    s, t = np.meshgrid(np.linspace(-1, 1, 64), np.linspace(-1, 1, 64))
    rec = tp.trace(G, R, *fr.rays(s.ravel(), t.ravel()), 1)
    landed = rec.fate == tp.LANDED
    # through the near and the far wall (measured 43% of what lands; the rest comes in over the
    # rim and leaves through one wall, or through the stem and foot)
    assert (rec.n_events[landed] >= 4).mean() > 0.3
    assert (rec.events % 8 == tp.TIR).any()  # and light guided by TIR
    r = bake_caustics(sc, BakeSettings(rays=96, size=32))
    assert abs(r.extra["imbalance"]).max() < 1e-12 and r.flux_received > 0


def test_glass_of_water_overlaps_the_glass_wall():
    sc = cs.water_glass_scene()
    glass, water = sc.glasses
    assert np.allclose(glass.ior, 1.5) and np.allclose(water.ior, 1.33)
    r_glass_inner = 0.035 - 0.0025
    r_water = np.sqrt((water.vertices[:, :2] ** 2).sum(axis=1)).max()
    assert r_glass_inner < r_water < 0.035  # the water's outer surface lies inside the wall


def test_auto_bakes_tir_mirrors_and_concave_glass_on_the_gpu_as_numpy_does():
    """The GPU path search follows the CPU bake's transport (TIR, mirrors, every surface): 'auto'
    bakes a prism that guides light by TIR, a mirror beside a ball and the wine glass on the GPU, with no
    note, and the image is the numpy bake's (same refinement and deposit, float32 paths)."""
    from caustic_addon.gpu.host import GPUUnavailable, get_host

    try:
        get_host("moderngl")
    except GPUUnavailable:
        pytest.skip("no GPU host here: 'auto' bakes with numpy anyway")
    from gpu_scenes import SCENES

    v, f, n = cs.prism(length=1.2, side=0.5, center=(0, 0, 0.8))
    prism = CausticScene(
        [Glass(v, f, n, ior=1.5)], Light("SUN", direction=(0, 0.5, -1.0)), cs.plane_receiver(half=(2.0, 2.0))
    )
    st = BakeSettings(rays=32, size=16)
    for sc in (prism, SCENES["mirror_dome"](), cs.wine_glass_scene()):
        r = bake_caustics(sc, st, backend="auto")
        assert r.backend != "numpy" and "note" not in r.extra
        ref = bake_caustics(sc, st, backend="numpy")
        g, want = r.image[..., 1].astype(float), ref.image[..., 1].astype(float)
        assert want.sum() > 0 and np.abs(g - want).sum() <= 0.01 * want.sum()

"""Lights with extent in the bake (caustic_addon.core.lights): samples that emit as Cycles does.

The samples' direct light on a floor is checked against the closed forms of
caustic_addon.bench.light_units (written on their own and measured against Cycles in
test_light_units.py); the bake of a radius-0 light is today's bake, bitwise.
"""

from dataclasses import replace

import numpy as np
import pytest

from caustic_addon.bake import bake_caustics
from caustic_addon.bench import light_units as lu
from caustic_addon.core import caustic_scenes as cs
from caustic_addon.core import caustics
from caustic_addon.core.lights import light_samples, plan_light
from caustic_addon.core.scene import BakeSettings, CausticScene, Glass, Light, SceneError, spread_profile


def _ball(light, rec_half=1.0):
    v, f, n = cs.uv_sphere(0.5, 32, 16, center=(0.0, 0.0, 1.0))
    return CausticScene([Glass(v, f, n, ior=1.5)], light, cs.plane_receiver(half=(rec_half, rec_half)))


def _samples_irradiance(samples, pts, normal):
    """Direct irradiance of ideal sample lights at pts (no occluders)."""
    e = np.zeros(pts.shape[0])
    for s in samples:
        if s.kind == "SUN":
            e += s.strength * np.clip(-s.direction @ normal, 0, None)
            continue
        v = pts - s.position
        d2 = (v * v).sum(axis=1)
        om = v / np.sqrt(d2)[:, None]
        e += s.intensity * s.spot_factor(om) * np.clip(-(om @ normal), 0, None) / d2
    return e


FAR_CASES = {
    # lights whose samples are many spacings away from the floor: the sum of ideal samples must
    # give the light's own irradiance (the closed form Cycles matches) to a fraction of a per cent
    "point sphere": Light("POINT", position=(0.2, 0.1, 2.0), power=100.0, radius=0.2, soft_falloff=False),
    "point soft": Light("POINT", position=(0.2, 0.1, 2.0), power=100.0, radius=0.2, soft_falloff=True),
    "spot": Light(
        "SPOT",
        position=(0.0, 0.0, 2.0),
        direction=(0.1, 0.0, -1.0),
        power=100.0,
        radius=0.15,
        soft_falloff=False,
        spot_size=np.radians(60),
        spot_blend=0.5,
    ),
    "sun": Light("SUN", direction=(0.0, 0.3, -1.0), strength=2.0, angle=np.radians(8)),
    "area rectangle": Light(
        "AREA",
        position=(0.0, 0.0, 2.0),
        direction=(0.2, 0.0, -1.0),
        power=100.0,
        shape="RECTANGLE",
        size=0.6,
        size_y=0.3,
    ),
    "area disk spread": Light(
        "AREA",
        position=(0.0, 0.0, 2.0),
        power=100.0,
        shape="DISK",
        size=0.5,
        spread=np.radians(100),
    ),
    "area ellipse": Light(
        "AREA",
        position=(0.1, 0.0, 2.0),
        power=100.0,
        shape="ELLIPSE",
        size=0.6,
        size_y=0.2,
        axis_u=(1, 1, 0),
    ),
}


@pytest.mark.parametrize("name", list(FAR_CASES))
def test_light_samples_emit_as_cycles(name):
    light = FAR_CASES[name]
    # the glass says where the samples face (a point light's disk faces it) and at what distance
    # its flux is matched to the model's: here on the floor itself
    v, f, _ = cs.uv_sphere(0.3, 16, 8, center=(0.0, 0.0, 0.0))
    samples = light_samples(light, 8, [Glass(v, f)])
    assert len(samples) > 30
    assert all(not s.has_extent for s in samples)
    # point and spot samples lie on the disk facing the glass: exact along the glass's axis, their
    # emission directions narrower by cos(beta) at beta off it (a spot's blend sees that where its
    # ramp is as narrow as the light: 1.7 % at beta = 16 deg for a 4-deg light on a 6-deg ramp);
    # check them inside the cone of a glass (beta < 9 deg)
    pts, w = lu.floor_points(1.0 if light.kind in ("SUN", "AREA") else 0.3, 8, k=2)
    pts = pts.reshape(-1, 3)
    truth = lu.closed_form(light, pts, np.array([0.0, 0.0, 1.0]))
    got = _samples_irradiance(samples, pts, np.array([0.0, 0.0, 1.0]))
    ok = truth > 0.2 * truth.max()  # away from a spot's edge, where the samples' blend differs most
    rel = np.abs(got[ok] / truth[ok] - 1)
    assert rel.max() < 0.006, (name, rel.max())
    assert abs(got.sum() / truth.sum() - 1) < 0.003, (name, got.sum() / truth.sum())


def test_area_patch_flux_is_its_power():
    """An area patch emits its power: 4 cos(theta) times the spread profile integrates to 4 pi."""
    for spread in (np.pi, np.radians(120), np.radians(40), np.radians(5)):
        t = np.linspace(0, np.pi / 2, 200001)
        prof = 4 * spread_profile(np.cos(t), spread)
        y = prof * np.sin(t)
        integral = float(((y[1:] + y[:-1]) * np.diff(t)).sum() / 2) * 2 * np.pi
        assert abs(integral / (4 * np.pi) - 1) < 1e-3, (spread, integral)
    p = Light("POINT", power=3.0, area_patch=True, spread=np.pi)
    up = np.array([[0.0, 0.0, 1.0]])
    assert p.spot_factor(up)[0] == 0.0  # one-sided: nothing behind the emitter
    assert p.spot_factor(-up)[0] == pytest.approx(4.0)


def test_area_light_samples_split_the_power():
    light = FAR_CASES["area rectangle"]
    v, f, _ = cs.uv_sphere(0.3, 16, 8, center=(0.0, 0.0, 0.8))
    s = light_samples(light, 6, [Glass(v, f)])
    assert sum(x.power for x in s) == pytest.approx(light.power)
    assert len(s) == 6 * 3  # 0.6 x 0.3 m: per axis in proportion to its sides
    # every patch lies on the light's rectangle
    rel = np.array([x.position - light.position for x in s])
    assert np.abs(rel @ light.direction).max() < 1e-12
    assert np.abs(rel @ light.axis_u).max() <= 0.3 and np.abs(rel @ light.axis_v).max() <= 0.15


def test_radius_zero_light_is_todays_bake_bitwise():
    sc = _ball(Light("POINT", position=(0.1, 0.0, 4.0), power=1000.0))
    st = BakeSettings(rays=48, size=32)
    a = caustics.bake_caustics(sc, st)
    b = bake_caustics(sc, st)
    assert b.extra["light_samples"] == 1
    assert np.array_equal(a.image, b.image)
    assert a.flux_received == b.flux_received


def test_samples_from_the_blur_at_the_texel_size():
    sc = _ball(Light("POINT", position=(0.0, 0.0, 4.0), power=1000.0, radius=0.1))
    # blur ~ 0.2 m / 3 m x 1 m = 0.067 m; texel 2 m / size: one sample per texel of blur, each
    # spread over footprint^2 shifts at most half a texel apart; at 128^2 texels (4.3 texels of
    # blur) 6 x 6 samples would trace more than the budget at MIN_RAYS each: 4 x 4, 3 x 3 shifts;
    # at 256^2 (8.5 texels) 4 x 4 samples' shifts, at most MAX_FOOTPRINT per axis, cannot reach
    # half a texel: 6 x 6, 3 x 3 shifts
    for size, k, m in ((16, 1, 1), (64, 4, 2), (128, 4, 3), (256, 6, 3)):
        p = plan_light(sc.light, sc.glasses, sc.receiver, BakeSettings(rays=512, size=size))
        assert (p.per_axis, p.footprint) == (k, m), (size, p.per_axis, p.footprint, p.blur, p.texel)
        assert p.count == (1 if k == 1 else k * k)
        assert p.blur / p.texel / (k * m) <= 0.5 or k == 1
    from caustic_addon.core.lights import MIN_RAYS, RAY_FACTOR

    p = plan_light(sc.light, sc.glasses, sc.receiver, BakeSettings(rays=2048, size=256))
    # the samples together trace RAY_FACTOR times the ideal light's budget ...
    assert p.rays == int(np.ceil(2048 * np.sqrt(RAY_FACTOR / 100)))
    assert p.count * p.rays**2 == pytest.approx(RAY_FACTOR * 2048**2, rel=0.02)
    p = plan_light(sc.light, sc.glasses, sc.receiver, BakeSettings(rays=256, size=256))
    assert p.rays == MIN_RAYS  # ... each keeping MIN_RAYS^2 rays at least ...
    p = plan_light(sc.light, sc.glasses, sc.receiver, BakeSettings(rays=48, size=256))
    assert p.rays == 48  # ... or the whole budget, where that is less
    p = plan_light(sc.light, sc.glasses, sc.receiver, BakeSettings(rays=512, size=256, light_samples=2))
    assert p.count == 4


def test_soft_light_bake_keeps_the_flux_and_blurs():
    ideal = _ball(Light("POINT", position=(0.0, 0.0, 4.0), power=1000.0))
    soft = replace(ideal, light=replace(ideal.light, radius=0.15, soft_falloff=False))
    st = BakeSettings(rays=96, size=64)
    # the ideal light at 256^2 rays: its flux into the glass is within 0.03% of a 512^2 bake,
    # where at 96^2 the numpy bake's silhouette is 0.26% off (the soft light's 16 samples at 48^2
    # each land within 0.03%)
    a = bake_caustics(ideal, replace(st, rays=256))
    b = bake_caustics(soft, st)
    assert b.extra["light_samples"] > 1
    # the same flux into the glass (a sphere light sends I / d^2 like the point) ...
    assert b.flux_emitted == pytest.approx(a.flux_emitted, rel=2e-3)
    # ... books that balance, and a softer, lower peak
    assert b.flux_received + b.flux_dropped + b.flux_lost == pytest.approx(b.flux_emitted, rel=1e-9)
    assert b.image.max() < 0.7 * a.image.max()


def test_a_light_that_cannot_reach_the_glass_is_one_sentence():
    away = Light("AREA", position=(0.0, 0.0, 4.0), direction=(0, 0, 1.0), power=100.0, size=0.5)
    with pytest.raises(SceneError, match=r"^The area light 'Light' faces away from the glass; [^.]*\.$"):
        bake_caustics(_ball(away), BakeSettings(rays=16, size=8))
    spot = Light("SPOT", position=(0.0, 0.0, 4.0), direction=(1.0, 0, 0.0), spot_size=np.radians(30))
    with pytest.raises(SceneError, match=r"^The spot light 'Light' points away from the glass"):
        bake_caustics(_ball(spot), BakeSettings(rays=16, size=8))


def test_an_area_light_samples_books_balance():
    """Each patch of an area light emits with its cosine and spread: the books' emitted flux (from
    the light model) must carry that profile, as the ray triangles' flux does, or the received
    flux exceeds the emitted (it did: 0.54 W received of 0.22 W 'emitted' on the studio sample)."""
    L = Light(
        "AREA", position=(0.2, 0.1, 2.0), direction=(-0.1, 0.0, -1.0), power=300.0, size=0.4, spread=1.2
    )
    sc = _ball(L)
    st = BakeSettings(rays=48, size=32)
    for s in light_samples(L, 2, sc.glasses):
        r = caustics.bake_caustics(CausticScene(sc.glasses, s, sc.receiver), st)
        assert s.area_patch and 0 < r.flux_received <= r.flux_emitted
        # measured 6.6e-4: a ray triangle's flux takes the profile's mean over its corners, the
        # emitted flux its integral (48^2 rays); without the profile it was -1.4
        assert np.abs(r.extra["imbalance"]).max() < 2e-3


def test_several_lights_are_baked_and_summed_with_books_per_light():
    a = Light("POINT", position=(0.3, 0.0, 4.0), power=600.0, name="Key")
    b = Light(
        "AREA", position=(-0.5, 0.2, 3.5), direction=(0.1, 0.0, -1.0), power=300.0, size=0.2, name="Fill"
    )
    st = BakeSettings(rays=48, size=32)
    one = [bake_caustics(_ball(L), st) for L in (a, b)]
    sc = _ball(a)
    both = bake_caustics(CausticScene(sc.glasses, a, sc.receiver, lights=[a, b]), st)
    assert np.allclose(both.image, one[0].image + one[1].image, rtol=1e-6, atol=1e-6)
    books = both.extra["lights"]
    assert [x["name"] for x in books] == ["Key", "Fill"]
    assert books[0]["samples"] == 1 and books[1]["samples"] == one[1].extra["light_samples"] > 1
    for x, r in zip(books, one, strict=True):
        assert x["emitted"] == pytest.approx(r.flux_emitted) and x["received"] == pytest.approx(
            r.flux_received
        )
    assert both.flux_received == pytest.approx(one[0].flux_received + one[1].flux_received)
    assert both.extra["light_samples"] == 1 + books[1]["samples"]
    with pytest.raises(SceneError, match="first of"):
        CausticScene(sc.glasses, b, sc.receiver, lights=[a, b])


def test_several_receivers_keep_scene_receiver():
    sc = _ball(Light("POINT", position=(0.0, 0.0, 4.0)))
    wall = cs.plane_receiver(center=(0.0, 1.0, 1.0), half=(1.0, 1.0))
    two = CausticScene(sc.glasses, sc.light, sc.receiver, receivers=[sc.receiver, wall])
    assert two.all_receivers == [sc.receiver, wall] and sc.all_receivers == [sc.receiver]
    loc = two.localized()
    assert len(loc.receivers) == 2 and loc.receiver is loc.receivers[0]
    assert np.allclose(loc.receivers[1].vertices + loc.origin, wall.vertices)
    with pytest.raises(SceneError, match="first of CausticScene.receivers"):
        CausticScene(sc.glasses, sc.light, wall, receivers=[sc.receiver, wall])
    # baked (tests/test_receivers.py): one image per receiver
    assert len(bake_caustics(two, BakeSettings(rays=8, size=4)).images) == 2


def test_an_area_light_on_the_gpu_host_matches_numpy():
    """Each light sample goes through the GPU passes as an ideal light (the patch's cosine and spread
    profile reach them through the per-triangle emitted flux)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from gpu_hosts import host_or_skip

    host_or_skip("moderngl")
    light = Light(
        "AREA",
        position=(0.2, 0.0, 4.0),
        power=500.0,
        shape="RECTANGLE",
        size=0.4,
        size_y=0.2,
        spread=np.radians(120),
    )
    sc = _ball(light)
    st = BakeSettings(rays=48, size=32)
    a = bake_caustics(sc, st, backend="numpy")
    b = bake_caustics(sc, st, backend="moderngl")
    assert b.backend == "moderngl" and b.extra["light_samples"] == a.extra["light_samples"] > 1
    assert np.abs(a.image - b.image).sum() / a.image.sum() < 0.015  # the sphere tests' bound
    assert b.flux_received == pytest.approx(a.flux_received, rel=0.01)


def test_a_light_with_extent_inside_the_glass_is_one_sentence_naming_it():
    inside = Light("POINT", position=(0.0, 0.0, 1.0), power=100.0, radius=0.05, name="Bulb")
    with pytest.raises(
        SceneError, match=r"^Light 'Bulb' is inside the glass 'Glass'; move it outside the glass\.$"
    ):
        bake_caustics(_ball(inside), BakeSettings(rays=16, size=64))


def test_a_light_inside_one_of_two_glass_objects_names_that_one():
    inside = Light("POINT", position=(0.0, 0.0, 1.0), power=100.0, name="Bulb")
    sc = _ball(inside)
    v, f, n = cs.uv_sphere(0.3, 16, 8, center=(0.9, 0.0, 1.0))
    sc.glasses.append(Glass(v, f, n, ior=1.5, name="Beside"))
    with pytest.raises(
        SceneError, match=r"^Light 'Bulb' is inside the glass 'Glass'; move it outside the glass\.$"
    ):
        bake_caustics(sc, BakeSettings(rays=16, size=64))


def test_a_large_light_reaching_into_the_glass_sphere_is_one_sentence():
    big = Light("AREA", position=(0.0, 0.0, 1.7), power=100.0, size=0.8, name="Softbox")
    with pytest.raises(SceneError, match=r"^Light 'Softbox' reaches into the bounding sphere of the glass"):
        bake_caustics(_ball(big), BakeSettings(rays=16, size=64))


def test_a_samples_footprint_shifts_its_caustic_on_the_floor():
    """A light sample's footprint deposits its caustic at each shift (world metres across the
    light's direction, mapped onto the receiver's UV) with its share of the flux."""
    from caustic_addon.core.transport import _affine_chart

    sc = _ball(Light("POINT", position=(0.0, 0.0, 4.0), power=1000.0))
    # ray triangles under BIG_TEXELS (deposited once, unshifted, over that size) on a side
    size = 16
    st = BakeSettings(rays=256, size=size)
    A = _affine_chart(sc.receiver)[2][:3] * size  # texels per metre
    du = np.linalg.lstsq(A.T, np.array([1.0, 0.0]), rcond=None)[0]  # 1 texel along u, in the floor
    du -= du[2] * np.array([0.0, 0.0, 1.0])

    def cols(img):  # the flux per texel column (along u), and per row
        g = img[..., 1].astype(np.float64)
        return g.sum(axis=0), g.sum(axis=1)

    plain = caustics.bake_caustics(sc, st)
    moved = caustics.bake_caustics(replace(sc, light=replace(sc.light, footprint=[du, du])), st)
    spread = caustics.bake_caustics(replace(sc, light=replace(sc.light, footprint=[du, -du])), st)
    (pc, pr), (mc, mr), (sc_, _) = cols(plain.image), cols(moved.image), cols(spread.image)
    tot = pc.sum()
    # one texel along u (what leaves the texture's last column is off the texture), not along v
    assert np.abs(mc[1:] - pc[:-1]).sum() < 0.01 * tot
    assert np.abs(mr - pr).sum() < 0.01 * tot
    # half a copy one texel each way: the columns spread, their centroid kept
    assert np.abs(sc_[1:-1] - 0.5 * (pc[:-2] + pc[2:])).sum() < 0.01 * tot
    assert spread.image.max() < 0.7 * plain.image.max()
    for r in (moved, spread):
        assert r.flux_received + r.flux_dropped + r.flux_lost == pytest.approx(r.flux_emitted, rel=1e-9)
        assert r.flux_emitted == plain.flux_emitted


def test_footprints_make_the_finer_stratification():
    """k x k samples with m x m footprints stand for the (k m) x (k m) samples: each sample is the
    mean of the finer points in its stratum, its footprint their offsets times the shift."""
    v, f, _ = cs.uv_sphere(0.3, 16, 8, center=(0.0, 0.0, 0.0))
    glass = [Glass(v, f)]
    for name in ("point sphere", "area rectangle", "area ellipse", "sun"):
        light = FAR_CASES[name]
        fine = light_samples(light, 8, glass)
        coarse = light_samples(light, 4, glass, m=2, shift=-0.5)
        assert len(coarse) == len(fine) // 4 and all(s.footprint.shape == (4, 3) for s in coarse)
        # the same power (a point light's: matched to the model's flux at the glass for the
        # positions traced, the strata's means here, the finer points there: 3e-4 apart)
        tol = 1e-12 if name != "point sphere" else 1e-3
        assert sum(s.power if s.kind != "SUN" else s.strength for s in coarse) == pytest.approx(
            sum(s.power if s.kind != "SUN" else s.strength for s in fine), rel=tol
        )
        if light.kind == "SUN":
            got = np.concatenate([s.direction + s.footprint / -0.5 for s in coarse])
            want = np.array([s.direction for s in fine])
            tol = 1e-4  # the offsets across the mean direction, to first order in the cone's angle
        else:
            got = np.concatenate([s.position + s.footprint / -0.5 for s in coarse])
            want = np.array([s.position for s in fine])
            tol = 1e-12
            if light.kind == "AREA":  # the footprint is across the direction to the glass
                w = -light.position / np.linalg.norm(light.position)
                got, want = got - np.outer(got @ w, w), want - np.outer(want @ w, w)
        d = np.linalg.norm(got[:, None] - want[None], axis=2).min(axis=1)
        assert d.max() < tol, (name, d.max())


def test_the_plan_spreads_each_sample_over_its_stratum_on_a_plane():
    area = Light("AREA", position=(0.0, 0.0, 4.0), power=1000.0, shape="DISK", size=0.3)
    sc = _ball(area)
    # blur 0.3 m / 3 m x 1 m = 0.1 m: 3.2 texels at 64^2, 4 x 4 samples 0.8 texel apart, each
    # spread over 2 x 2 shifts (0.4 texel apart)
    p = plan_light(area, sc.glasses, sc.receiver, BakeSettings(rays=512, size=64))
    assert (p.per_axis, p.footprint) == (4, 2)
    assert all(s.footprint.shape == (4, 3) for s in p.samples)
    # the shifts are the image of the stratum: about blur / 4 across
    ext = np.ptp(np.concatenate([s.footprint for s in p.samples]), axis=0)
    assert ext[:2] == pytest.approx([0.1 / 8, 0.1 / 8], rel=0.35) and abs(ext[2]) < 1e-12
    # a curved receiver: no shifts (the bake maps them onto a plane's UV only)
    bent = cs.plane_receiver(nx=8, ny=8)
    bent = replace(bent, vertices=bent.vertices + np.outer(0.2 * bent.vertices[:, 0] ** 2, [0, 0, 1.0]))
    q = plan_light(area, sc.glasses, bent, BakeSettings(size=64))
    assert q.per_axis > 1 and q.footprint == 1 and all(s.footprint is None for s in q.samples)
    # a sub-texel blur: one sample, no footprint
    p = plan_light(area, sc.glasses, sc.receiver, BakeSettings(rays=512, size=16))
    assert p.count == 1 or p.footprint == 1


def test_a_footprint_at_the_textures_edge_keeps_the_books():
    """The shifts move flux between the texture and off it, nothing else (books of the same rays)."""
    area = Light("AREA", position=(0.05, 0.0, 4.0), power=1000.0, shape="DISK", size=0.3)
    sc = _ball(area, rec_half=0.06)  # the focus (0.1 m across) crosses the texture's edge
    st = BakeSettings(rays=64, size=8, light_samples=2)
    p = plan_light(area, sc.glasses, sc.receiver, st)
    from caustic_addon.core.lights import MAX_FOOTPRINT

    assert p.footprint == MAX_FOOTPRINT  # 0.1 m blur / 2 samples, 0.015 m texels: capped
    for s in p.samples:
        a = caustics.bake_caustics(CausticScene(sc.glasses, s, sc.receiver), st)
        b = caustics.bake_caustics(CausticScene(sc.glasses, replace(s, footprint=None), sc.receiver), st)
        off_a, off_b = a.extra["books"]["off_texture"][1], b.extra["books"]["off_texture"][1]
        assert abs(off_a - off_b) > 1e-3 * a.flux_emitted  # the shifts move flux off the texture ...
        # ... and into it, the same flux in all
        assert a.flux_received + off_a == pytest.approx(b.flux_received + off_b, rel=1e-12)
        assert (a.flux_emitted, a.flux_lost) == (b.flux_emitted, b.flux_lost)
        assert a.flux_dropped - off_a == pytest.approx(b.flux_dropped - off_b, rel=1e-12)


def test_samples_baked_together_are_the_samples_baked_one_by_one(monkeypatch):
    """One light's samples run side by side with their traces batched (numpy): each sample's
    image is the one it gets alone (bitwise), in fewer trace calls; an error in one is raised."""
    from caustic_addon.bake import _bake_one
    from caustic_addon.core import transport as tp
    from caustic_addon.core.lights import bake_lights

    calls = [0]
    trace = tp.trace

    def counted(*a, **k):
        calls[0] += 1
        return trace(*a, **k)

    monkeypatch.setattr(tp, "trace", counted)
    sc = _ball(Light("POINT", position=(0.0, 0.0, 4.0), power=1000.0, radius=0.1))
    st = BakeSettings(rays=256, size=64, light_samples=4)

    def one(s, t):
        return _bake_one(s, t, "numpy")

    a = bake_lights(sc, st, one, together=False)
    alone, calls[0] = calls[0], 0
    b = bake_lights(sc, st, one, together=True)
    assert b.extra["light_samples"] == 16
    assert np.array_equal(a.image, b.image)
    assert (a.flux_received, a.flux_dropped, a.flux_lost) == (b.flux_received, b.flux_dropped, b.flux_lost)
    assert calls[0] < alone / 4, (calls[0], alone)
    # a job that fails fails the whole, the others finishing (no worker left waiting)
    bad = CausticScene([], sc.light, sc.receiver)
    jobs = [lambda: caustics.bake_caustics(sc, st), lambda: caustics.bake_caustics(bad, st)] * 2
    with pytest.raises(SceneError, match="No glass"):
        caustics.bake_together(jobs, 4)
    # memory bounds how many run at once
    assert caustics.together_workers(36, 64, 1, 64) == 36
    assert caustics.together_workers(36, 4096, 1, 135) == 1


def test_an_area_patchs_flux_into_the_frame_in_closed_form_is_the_quadratures():
    """A plain-cosine area patch's flux into the light frame (Lambert's formula over the frame's
    spherical quadrilateral) against the 1024^2-cell quadrature; a spread's profile is
    integrated as before."""
    glass = [Glass(*cs.uv_sphere(0.5, 32, 16, center=(0.0, 0.0, 1.0)))]
    for pos, d in (
        ((0.1, 0, 4.0), (0, 0.1, -1.0)),
        ((2.0, 0, 2.0), (-1, 0, -0.3)),
        ((0, 0, 1.8), (0, 0.5, -1.0)),
    ):
        light = Light("AREA", position=pos, direction=d, power=1000.0, shape="DISK", size=0.3)
        for s in light_samples(light, 2, glass):
            frame = caustics.fit_light_frame(s, glass)
            assert caustics._projected_solid_angle(frame, s.direction) is not None
            exact = caustics.emitted_flux(frame, s)
            assert exact == pytest.approx(caustics._integrated_flux(frame, s, 1024), rel=1e-7)
            narrow = replace(s, spread=np.radians(90))
            assert caustics.emitted_flux(frame, narrow) == pytest.approx(
                caustics._integrated_flux(frame, narrow, 1024), rel=1e-12
            )
            # (a narrower spread sends more along the normal: the same flux over a smaller cone)
            assert (caustics.emitted_flux(frame, narrow) > exact).all()
    # a window reaching behind the patch: None, and the quadrature (max(0, cos)) instead
    s = light_samples(
        Light("AREA", position=(0, 0, 2.0), direction=(1.0, 0, -0.2), power=1.0, size=0.1), 1, glass
    )[0]
    frame = caustics.fit_light_frame(s, glass)
    assert caustics._projected_solid_angle(frame, s.direction) is None
    assert caustics.emitted_flux(frame, s) == pytest.approx(
        caustics._integrated_flux(frame, s, 1024), rel=1e-12
    )

"""Several receivers in one bake (issue 13): each its own image, one pass of rays, the nearest
receiver wins (TRANSPORT.md), flux books per receiver and in total.

(a) Two floors side by side, their seam through the ball's caustic, against the one floor they
make together: the flux per texel (image x texel area, summed over the two) is the one floor's,
and so are the books. (b) The studio's table and backdrop at once against the independent photon
trace with the same two receivers: each image within 1% L1, and the table no longer holds the
light the backdrop, lying on it, intercepts first.
"""

import numpy as np
import pytest
from caustic_reference import Reference, rel_l1
from test_caustics_reference import TARGET

from caustic_addon.bake import bake_caustics
from caustic_addon.core import caustic_scenes as cs
from caustic_addon.core.scene import BakeSettings, CausticScene, Light, Receiver, SceneError


def _strip(x0, x1, name):
    """The part x0 <= x <= x1 of the unit floor [-1, 1]^2, with the floor's own UV map."""
    v = np.array([[x0, -1, 0], [x1, -1, 0], [x1, 1, 0], [x0, 1, 0]], float)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    return Receiver(v, f, (np.stack([(v[:, 0] + 1) / 2, (v[:, 1] + 1) / 2], 1))[f], name=name)


def _texel_flux(r):
    areas = r.extra["texel_areas"] if r.images else [r.extra["texel_area"]]
    imgs = r.images or [r.image]
    return sum(im.astype(np.float64) * a[..., None] for im, a in zip(imgs, areas, strict=True))


def _halves(light=None):
    sc = cs.sphere_scene(segments=48, rings=24)
    light = light or sc.light
    a, b = _strip(-1.0, 0.1, "A"), _strip(0.1, 1.0, "B")
    return CausticScene(sc.glasses, light, sc.receiver), CausticScene(sc.glasses, light, a, receivers=[a, b])


def test_two_floors_side_by_side_bake_as_the_floor_they_make():
    one_sc, two_sc = _halves()
    st = BakeSettings(rays=256, size=64)
    one, two = bake_caustics(one_sc, st), bake_caustics(two_sc, st)
    assert len(two.images) == 2 and one.images == []
    assert two.image is two.images[0]
    err = rel_l1(_texel_flux(two), _texel_flux(one))
    print(
        f"seam through the caustic: L1 {err:.5f}, received {two.flux_received / one.flux_received - 1:+.2e}"
    )
    assert err < 0.003
    assert two.flux_received == pytest.approx(one.flux_received, rel=1e-3)
    per = two.extra["receivers"]
    assert [p["name"] for p in per] == ["A", "B"]
    # the books per receiver add up to the total, which balances
    assert np.allclose(sum(p["received"] for p in per), two.extra["books"]["received"], rtol=1e-12)
    assert np.allclose(sum(p["off_outline"] for p in per), two.extra["books"]["off_outline"], rtol=1e-12)
    assert abs(two.extra["imbalance"]).max() < 1e-9
    # both halves got light, each only where it lies (A: x < 0.1, i.e. u < 0.55)
    a, b = (im[..., 1] for im in two.images)
    col = (np.arange(64) + 0.5) / 64
    assert a[:, col > 0.56].max() == 0 and b[:, col < 0.54].max() == 0
    assert a.sum() > 0 and b.sum() > 0
    # the seam's texel column holds each half's irradiance over its own part of the texel
    e = (0.55 * 64) % 1
    assert two.extra["texel_areas"][0][32, 35] == pytest.approx(e * (2 / 64) ** 2, rel=1e-9)


@pytest.mark.parametrize("b_first", [False, True])
def test_a_strips_free_edge_through_the_caustic_keeps_its_outline_texels(b_first):
    """Strip B's far edge (x = 0.3) cuts the ball's caustic inside the texture: a ray triangle
    straddling it lands past the outline on the extended plane, which must be B's (the nearest
    receiver), whichever receiver comes first (it was A's when first: -0.2% of the flux, 0.27% L1)."""
    sc = cs.sphere_scene(segments=48, rings=24)
    u, a, b = _strip(-1.0, 0.3, "U"), _strip(-1.0, 0.0, "A"), _strip(0.0, 0.3, "B")
    recs = [b, a] if b_first else [a, b]
    st = BakeSettings(rays=256, size=64)
    one = bake_caustics(CausticScene(sc.glasses, sc.light, u), st)
    two = bake_caustics(CausticScene(sc.glasses, sc.light, recs[0], receivers=recs), st)
    err = rel_l1(_texel_flux(two), _texel_flux(one))
    print(f"free edge, {'B' if b_first else 'A'} first: L1 {err:.5f}")
    assert err < 0.002  # measured 0.07%
    assert two.flux_received == pytest.approx(one.flux_received, rel=2e-4)  # measured 5e-5


def test_several_receivers_with_light_samples_keep_each_receivers_image():
    light = Light("POINT", position=(0.0, 0.0, 4.0), power=1000.0, radius=0.1)
    one_sc, two_sc = _halves(light)
    st = BakeSettings(rays=64, size=16, light_samples=2)
    one, two = bake_caustics(one_sc, st), bake_caustics(two_sc, st)
    assert two.extra["light_samples"] == one.extra["light_samples"] == 4
    assert len(two.images) == 2
    assert two.flux_received == pytest.approx(one.flux_received, rel=0.02)
    per = two.extra["receivers"]
    assert np.allclose(sum(p["received"] for p in per)[1], two.flux_received, rtol=1e-9)
    assert rel_l1(_texel_flux(two), _texel_flux(one)) < 0.05


def test_studio_table_and_backdrop_at_once_match_the_photon_trace():
    sc = cs.studio_scene()
    size = 32
    r = bake_caustics(sc, BakeSettings(rays=256, size=size))
    ref = Reference(sc, size)
    pair, noise = ref.pair(1024, seed=1, channels=(1,))
    assert noise[1] < TARGET / 3, noise
    for k, name in enumerate(["Table", "Backdrop"]):
        err = rel_l1(r.images[k][..., 1], pair.images[k, ..., 1])
        print(f"{name}: L1 {err:.4f} (reference noise {noise[1]:.4f})")
        assert err < TARGET, (name, err)
        got = r.extra["receivers"][k]["received"][1]
        assert got == pytest.approx(float((pair.images[k, ..., 1] * ref.texel_area[k]).sum()), rel=TARGET)
    assert r.flux_received == pytest.approx(pair.books[1]["received"], rel=TARGET)
    # the backdrop lies 1 mm over the table from y = 0.05 back (v >= 0.53125: texel rows 17 up):
    # light the backdrop takes first is not on the table (past row 17, which light slanting under
    # the backdrop's front edge reaches, in the photon trace too); baked alone, the table has it
    alone = bake_caustics(CausticScene(sc.glasses, sc.light, sc.receiver), BakeSettings(rays=128, size=size))
    tab, tab_alone = r.images[0][..., 1], alone.image[..., 1]
    assert tab_alone[17:].sum() > 0.2 * tab_alone.sum()  # measured 29%
    assert tab[17].sum() < 0.2 * tab_alone[17].sum()  # measured 8%
    assert tab[18:].max() == 0 and pair.images[0, 18:, :, 1].max() == 0


def test_a_receiver_without_uvs_among_several_is_one_sentence():
    one_sc, two_sc = _halves()
    bad = Receiver(two_sc.receivers[1].vertices, two_sc.receivers[1].faces, np.zeros((2, 3, 2)), name="Wall")
    sc = CausticScene(one_sc.glasses, one_sc.light, two_sc.receiver, receivers=[two_sc.receiver, bad])
    with pytest.raises(SceneError, match=r"^Receiver 'Wall' has no UV layout [^.]*\.$"):
        bake_caustics(sc, BakeSettings(rays=8, size=4))

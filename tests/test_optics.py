"""core.optics against closed forms: Snell's invariants, Fresnel energy, Brewster, critical angle."""

import numpy as np
import pytest

from caustic_addon.core import optics

rng = np.random.default_rng(11)


def random_unit(n):
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def incoming(n_rays):
    """Unit normals and unit directions on the normal's far side (d . n < 0)."""
    n = random_unit(n_rays)
    d = random_unit(n_rays)
    d = np.where((np.sum(d * n, axis=1) > 0)[:, None], -d, d)
    return d, n


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("eta", [1 / 1.5, 1.5, 1.0, 1 / 1.33, 2.4])
def test_snell_invariants(dtype, eta):
    d, n = incoming(4000)
    d, n = d.astype(dtype), n.astype(dtype)
    t, tir = optics.refract(d, n, eta)
    assert t.dtype == dtype and np.isfinite(t).all()
    tol = 2e-6 if dtype == np.float32 else 1e-12
    assert np.abs(np.linalg.norm(t, axis=1) - 1).max() < tol
    ok = ~tir
    sin_i = np.linalg.norm(np.cross(d, n), axis=1)
    sin_t = np.linalg.norm(np.cross(t, n), axis=1)
    # Snell: n1 sin_i = n2 sin_t, i.e. sin_t = eta sin_i
    assert np.abs(sin_t[ok] - eta * sin_i[ok]).max() < 10 * tol
    # coplanar: t lies in the plane of d and n
    assert np.abs(np.sum(t[ok] * np.cross(d[ok], n[ok]), axis=1)).max() < 10 * tol
    # transmitted: goes on through the surface (t . n < 0)
    assert (np.sum(t[ok] * n[ok], axis=1) < tol).all()
    # TIR exactly where eta sin_i > 1; there the mirror direction comes back
    expect_tir = eta * sin_i > 1
    near = np.abs(eta * sin_i - 1) < 1e-4
    assert (tir[~near] == expect_tir[~near]).all()
    if tir.any():
        r = optics.reflect(d[tir], n[tir])
        assert np.abs(t[tir] - r).max() < 10 * tol
    if eta == 1.0:
        assert np.abs(t - d).max() < 10 * tol


def test_refract_flips_a_normal_given_on_the_far_side():
    d, n = incoming(100)
    t1, tir1 = optics.refract(d, n, 1 / 1.5)
    t2, tir2 = optics.refract(d, -n, 1 / 1.5)
    assert np.abs(t1 - t2).max() < 1e-14 and (tir1 == tir2).all()


def test_critical_angle_marks_tir_without_nan():
    eta = 1.5  # glass to air
    tc = optics.critical_angle(eta)
    assert np.isclose(np.sin(tc), 1 / 1.5, rtol=1e-14)
    n = np.array([0.0, 0.0, 1.0])
    for angle, want in ((tc - 1e-6, False), (tc + 1e-6, True), (np.pi / 2, True)):
        d = np.array([np.sin(angle), 0.0, -np.cos(angle)])
        t, tir = optics.refract(d, n, eta)
        assert bool(tir) is want and np.isfinite(t).all()
        r, tt, tir_f = optics.fresnel_dielectric(d, n, eta)
        assert bool(tir_f) is want
        if want:
            assert r == 1.0 and tt == 0.0
    # just below the critical angle the refracted ray grazes the surface
    d = np.array([np.sin(tc - 1e-9), 0.0, -np.cos(tc - 1e-9)])
    t, _ = optics.refract(d, n, eta)
    assert abs(t[2]) < 1e-3
    assert optics.critical_angle(1 / 1.5) == np.pi / 2


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_fresnel_energy_and_closed_forms(dtype):
    cos_i = np.linspace(0, 1, 1001).astype(dtype)
    for eta in (1 / 1.5, 1.5, 1 / 1.33):
        r, t, tir = optics.fresnel_cos(cos_i, eta)
        assert r.dtype == dtype and np.isfinite(r).all()
        assert np.abs(r + t - 1).max() == 0
        assert (r >= 0).all() and (r <= 1).all()
        # normal incidence: ((n1 - n2) / (n1 + n2))^2
        assert np.isclose(r[-1], ((eta - 1) / (eta + 1)) ** 2, rtol=1e-5 if dtype == np.float32 else 1e-13)
        # grazing incidence reflects everything
        assert np.isclose(r[0], 1.0)
    # an independent closed form: Rs = sin^2(i - t) / sin^2(i + t), Rp = tan^2(i - t) / tan^2(i + t)
    i = np.linspace(0.01, 1.5, 300)
    n1, n2 = 1.0, 1.5
    tt = np.arcsin(n1 / n2 * np.sin(i))
    rs = np.sin(i - tt) ** 2 / np.sin(i + tt) ** 2
    rp = np.tan(i - tt) ** 2 / np.tan(i + tt) ** 2
    r, _, _ = optics.fresnel_cos(np.cos(i), n1 / n2)
    assert np.abs(r - 0.5 * (rs + rp)).max() < 1e-13


def test_brewster_angle_has_no_p_reflection():
    for eta in (1 / 1.5, 1.5, 1 / 2.4):
        tb = optics.brewster_angle(eta)
        assert np.isclose(np.tan(tb), 1 / eta)
        # at Brewster only s is reflected: R = Rs / 2, with Rs = sin^2(i - t)/sin^2(i + t)
        tt = np.arcsin(eta * np.sin(tb))
        rs = np.sin(tb - tt) ** 2 / np.sin(tb + tt) ** 2
        r, _, _ = optics.fresnel_cos(np.cos(tb), eta)
        assert np.isclose(r, 0.5 * rs, rtol=1e-12)
        # and i + t = 90 degrees
        assert np.isclose(tb + tt, np.pi / 2)


def test_beer_lambert():
    assert optics.beer_lambert(0.0, 5.0) == 1.0
    assert np.isclose(optics.beer_lambert(2.0, 0.5), np.exp(-1.0))
    a = optics.beer_lambert(np.array([1.0, 2.0, 3.0], np.float32), np.float32(0.1))
    assert a.dtype == np.float32
    # two segments multiply
    assert np.isclose(
        optics.beer_lambert(3.0, 0.2) * optics.beer_lambert(3.0, 0.3), optics.beer_lambert(3.0, 0.5)
    )


def _sellmeier(lam_nm, b, c):
    l2 = (np.asarray(lam_nm, float) / 1000.0) ** 2
    return np.sqrt(1 + sum(bi * l2 / (l2 - ci) for bi, ci in zip(b, c, strict=True)))


#: Schott's catalogue: Sellmeier B1..B3, C1..C3 [um^2], and the n_d, V_d the catalogue quotes
CATALOGUE = {
    "N-BK7": (
        (1.03961212, 0.231792344, 1.01046945),
        (0.00600069867, 0.0200179144, 103.560653),
        1.5168,
        64.17,
    ),
    "N-SF11": ((1.73759695, 0.313747346, 1.89878101), (0.013188707, 0.0623068142, 155.23629), 1.78472, 25.68),
}


@pytest.mark.parametrize(
    "glass, tol, spread_tol",
    # bounds: 2.5x and 1.9x the measured worst channel (7.6e-5 at 465 nm, 1.07e-3 at 465 nm), and
    # ~2x the measured error of the R-B spread (0.9%, 2.9%): a wrong Abbe line, sign or
    # wavelength moves these by 10x more
    [("N-BK7", 2e-4, 0.02), ("N-SF11", 2e-3, 0.06)],
)
def test_abbe_to_ior_against_the_glass_catalogue(glass, tol, spread_tol):
    b, c, n_d, v_d = CATALOGUE[glass]
    # the catalogue's own n_d and V_d from its Sellmeier formula (checks the constants)
    assert _sellmeier(optics.LAMBDA_D, b, c) == pytest.approx(n_d, abs=2e-6)
    v = (_sellmeier(optics.LAMBDA_D, b, c) - 1) / (
        _sellmeier(optics.LAMBDA_F, b, c) - _sellmeier(optics.LAMBDA_C, b, c)
    )
    assert v == pytest.approx(v_d, abs=0.01)
    want = _sellmeier(optics.RGB_WAVELENGTHS, b, c)
    got = optics.ior_from_abbe(n_d, v_d)
    assert np.abs(got - want).max() < tol, got - want
    assert abs((got[2] - got[0]) / (want[2] - want[0]) - 1) < spread_tol


def test_channel_wavelengths_are_the_srgb_primaries_dominant_wavelengths():
    # README: "three passes at 610/550/465 nm"
    assert optics.RGB_WAVELENGTHS == (610.0, 550.0, 465.0)


def test_abbe_cauchy_fit():
    n_d, v = 1.5168, 64.17  # N-BK7
    a, b = optics.cauchy_from_abbe(n_d, v)
    n = lambda lam: a + b / lam**2  # noqa: E731
    assert np.isclose(n(optics.LAMBDA_D), n_d, rtol=1e-14)
    assert np.isclose((n(optics.LAMBDA_D) - 1) / (n(optics.LAMBDA_F) - n(optics.LAMBDA_C)), v, rtol=1e-12)
    rgb = optics.ior_from_abbe(n_d, v)
    assert rgb.shape == (3,) and rgb[0] < rgb[1] < rgb[2]  # normal dispersion: blue bends most
    # BK7 catalogue values (Schott): n(656.3) = 1.51432, n(486.1) = 1.52238; Cauchy is within 5e-4
    assert abs(optics.ior_from_abbe(n_d, v, [656.27])[0] - 1.51432) < 5e-4
    assert abs(optics.ior_from_abbe(n_d, v, [486.13])[0] - 1.52238) < 5e-4
    assert np.allclose(optics.ior_from_abbe(1.45, np.inf), 1.45)
    with pytest.raises(ValueError):
        optics.cauchy_from_abbe(1.5, 0.0)


def test_index_matched_interface_transmits_everything_even_at_grazing():
    cos_i = np.array([1.0, 0.5, 1e-4, 1e-9, 1e-15, 0.0])
    r, t, tir = optics.fresnel_cos(cos_i, 1.0)
    assert (r[:-1] == 0).all() and not tir[:-1].any()
    d = np.stack([np.sqrt(1 - cos_i**2), np.zeros(6), -cos_i], 1)
    tt, tir2 = optics.refract(d, np.array([0.0, 0.0, 1.0]), 1.0)
    assert np.abs(tt - d).max() < 1e-15 and not tir2[:-1].any()

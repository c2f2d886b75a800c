"""Geometric optics of a dielectric interface, vectorised numpy (float32 stays float32).

Conventions: ``d`` is the travel direction of the incoming ray (unit), ``n`` the unit surface
normal on the side the ray comes from (``d . n <= 0``); ``eta = n1 / n2`` is the ratio of the
index the ray leaves to the index it enters. Nothing here returns NaN: total internal reflection
(TIR) is a boolean mask, and the direction returned there is the mirror reflection (where a
two-interface model drops the ray, it reads the mask).

* :func:`reflect`: d - 2 (d . n) n.
* :func:`refract`: Snell's law in vector form, t = eta d + (eta cos_i - cos_t) n with
  cos_t = sqrt(1 - eta^2 (1 - cos_i^2)); TIR where the radicand is negative.
* :func:`fresnel_dielectric`: unpolarised reflectance R = (Rs + Rp) / 2 and T = 1 - R
  (R = 1 under TIR). The ratio of the transmitted to incident *radiant flux* is exactly T (the
  beam's cross-section change and the n^2 radiance factor cancel in the flux), so a bake that
  carries flux multiplies by T.
* :func:`beer_lambert`: exp(-Ka d).
* :func:`cauchy_from_abbe` / :func:`ior_from_abbe`: a two-term Cauchy fit n(lambda) = A + B /
  lambda^2 through n_d at 587.56 nm with the Abbe number V_d = (n_d - 1) / (n_F - n_C)
  (F 486.13 nm, C 656.27 nm), evaluated at the colour channels' wavelengths (610, 550, 465 nm).
  The one Abbe -> IOR of the add-on (a dispersive bake's three IORs come from here); it is within
  7.6e-5 of Schott's Sellmeier values for N-BK7 and 1.07e-3 for N-SF11 at those wavelengths
  (a two-term Cauchy fit bends too little in the blue of a dense flint).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "LAMBDA_D",
    "LAMBDA_F",
    "LAMBDA_C",
    "RGB_WAVELENGTHS",
    "reflect",
    "refract",
    "fresnel_dielectric",
    "fresnel_cos",
    "beer_lambert",
    "critical_angle",
    "brewster_angle",
    "cauchy_from_abbe",
    "ior_from_abbe",
]

LAMBDA_D = 587.56  #: nm, helium d line (n_d)
LAMBDA_F = 486.13  #: nm, hydrogen F line
LAMBDA_C = 656.27  #: nm, hydrogen C line
#: nm, R, G, B channels: the dominant wavelengths of the sRGB primaries (about 611, 549, 464 nm)
RGB_WAVELENGTHS = (610.0, 550.0, 465.0)


def _float(x) -> np.ndarray:
    a = np.asarray(x)
    return a if a.dtype == np.float32 else a.astype(np.float64, copy=False)


def _dot(a, b):
    """Dot product over the last axis of length 3 (``np.sum(a * b, axis=-1)``'s numbers: the
    products added in order, without the (..., 3) temporary)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def reflect(d, n) -> np.ndarray:
    """Mirror direction of ``d`` about the normal ``n`` (either orientation), shape (..., 3)."""
    d, n = _float(d), _float(n)
    return d - 2 * _dot(d, n)[..., None] * n


def refract(d, n, eta):
    """Refracted direction and TIR mask: ``(t, tir)``.

    ``d`` (..., 3) unit incoming direction, ``n`` (..., 3) unit normal facing the incoming ray
    (``d . n <= 0``; a normal on the wrong side is flipped, so the call is symmetric), ``eta`` =
    n1 / n2 (scalar or (...)). ``t`` is unit length; where ``tir`` is True it holds the reflection.
    """
    d, n = _float(d), _float(n)
    dt = np.result_type(d, n)
    eta = np.asarray(eta, dtype=dt)
    cos_i = -_dot(d, n)
    n = np.where((cos_i < 0)[..., None], -n, n)
    cos_i = np.abs(cos_i)
    # 1 - eta^2 sin^2_i written so that eta = 1 gives cos_i^2 exactly (no cancellation at grazing)
    k = (1 - eta * eta) + eta * eta * (cos_i * cos_i)
    tir = k < 0
    cos_t = np.sqrt(np.maximum(k, 0))
    t = eta[..., None] * d + (eta * cos_i - cos_t)[..., None] * n
    r = d + 2 * cos_i[..., None] * n
    out = np.where(tir[..., None], r, t)
    # unit length up to rounding; renormalise so float32 chains do not drift
    out = out / np.linalg.norm(out, axis=-1, keepdims=True)
    return out.astype(dt, copy=False), tir


def fresnel_cos(cos_i, eta):
    """Unpolarised Fresnel reflectance and transmittance from |cos| of the incidence angle.

    Returns ``(R, T, tir)`` with R + T = 1 exactly in the arithmetic used (T = 1 - R).
    """
    cos_i = np.abs(_float(cos_i))
    eta = np.asarray(eta, dtype=cos_i.dtype)
    cos_i = np.minimum(cos_i, 1)
    cos2_t = (1 - eta * eta) + eta * eta * (cos_i * cos_i)  # 1 - sin^2_t without cancellation
    tir = cos2_t <= 0
    cos_t = np.sqrt(np.maximum(cos2_t, 0))
    # n1 cos_i vs n2 cos_t with n1/n2 = eta:   rs = (eta cos_i - cos_t) / (eta cos_i + cos_t)
    with np.errstate(divide="ignore", invalid="ignore"):
        den_s = eta * cos_i + cos_t
        den_p = eta * cos_t + cos_i
        rs = np.where(den_s > 0, (eta * cos_i - cos_t) / np.where(den_s > 0, den_s, 1), 1)
        rp = np.where(den_p > 0, (eta * cos_t - cos_i) / np.where(den_p > 0, den_p, 1), 1)
    r = 0.5 * (rs * rs + rp * rp)
    r = np.where(tir, 1, np.minimum(r, 1)).astype(cos_i.dtype, copy=False)
    return r, (1 - r).astype(cos_i.dtype, copy=False), tir


def fresnel_dielectric(d, n, eta):
    """``(R, T, tir)`` for direction ``d`` hitting a surface of normal ``n`` with eta = n1/n2."""
    d, n = _float(d), _float(n)
    return fresnel_cos(_dot(d, n), eta)


def beer_lambert(ka, distance):
    """Fraction exp(-Ka d) of flux left after ``distance`` [m] in a medium of Ka [1/m]."""
    ka, distance = _float(ka), _float(distance)
    return np.exp(-ka * distance)


def critical_angle(eta) -> np.ndarray:
    """Incidence angle [rad] beyond which TIR happens (eta = n1/n2 > 1); pi/2 where eta <= 1."""
    eta = _float(eta)
    return np.where(eta > 1, np.arcsin(np.minimum(1 / np.maximum(eta, 1), 1)), np.pi / 2)


def brewster_angle(eta) -> np.ndarray:
    """Incidence angle [rad] where Rp = 0: tan(theta_B) = n2 / n1 = 1 / eta."""
    return np.arctan(1 / _float(eta))


def cauchy_from_abbe(n_d: float, abbe: float):
    """Cauchy coefficients ``(A, B)`` (B in nm^2) with n(587.56) = n_d and Abbe number V_d.

    ``abbe`` = inf (or None) means no dispersion (B = 0).
    """
    if abbe is None or not np.isfinite(abbe):
        return float(n_d), 0.0
    if abbe <= 0:
        raise ValueError(f"Abbe number must be positive, got {abbe}")
    b = (n_d - 1.0) / (abbe * (1.0 / LAMBDA_F**2 - 1.0 / LAMBDA_C**2))
    return float(n_d - b / LAMBDA_D**2), float(b)


def ior_from_abbe(n_d: float, abbe: float, wavelengths=RGB_WAVELENGTHS) -> np.ndarray:
    """Index of refraction at ``wavelengths`` [nm] (default R, G, B) from n_d and V_d."""
    a, b = cauchy_from_abbe(n_d, abbe)
    lam = np.asarray(wavelengths, dtype=np.float64)
    return a + b / (lam * lam)

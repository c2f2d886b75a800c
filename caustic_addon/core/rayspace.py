"""Ray space of the paper: two-plane frames, ray coordinates, the ray characteristic equation.

Everything here is plain numpy, vectorised over leading axes, and keeps the floating type of its
input (float32 in gives float32 out, as the GLSL library computes; anything else becomes float64).

Notation follows Yu, Li, Yu, *Image-space Caustics and Curvatures*:

* a 2PP frame is an orthonormal basis whose z axis is the reference direction; the uv plane is
  z = 0 through the frame's origin, the st plane z = 1;
* a ray is [sigma, tau, u, v]: it crosses z = 0 at (u, v) and its direction is (sigma, tau, 1);
* three neighbouring rays give A*lambda**2 + B*lambda + C = 0 (eq. 5-7): the (doubled, signed)
  area of the triangle that the three rays cut from the plane z = lambda;
* for normal rays K = A / C and 2H = B / C (eq. 13); the principal curvatures are -1 / lambda_i.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

__all__ = [
    "RootKind",
    "as_float",
    "frame_from_direction",
    "to_frame",
    "ray_coordinates",
    "triplet_coefficients",
    "triplet_coefficients_from_rays",
    "area_at_depth",
    "stable_roots",
    "curvature_from_coefficients",
    "principal_curvatures",
    "default_tolerance",
]


class RootKind(IntEnum):
    """What the characteristic equation of one triplet looks like."""

    TWO_ROOTS = 0  #: Delta > 0: two distinct caustic depths (a general two-slit bundle).
    DOUBLE_ROOT = 1  #: Delta = 0 within rounding: one depth twice (umbilic for normal rays).
    PARABOLIC = 2  #: A = 0: the equation is linear, one finite depth (K = 0 for normal rays).
    FLAT = 3  #: A = B = 0: no finite depth (a plane for normal rays, parallel rays otherwise).
    COMPLEX = 4  #: Delta < 0 beyond rounding: no real caustic (twisted rays; never normal rays).
    DEGENERATE = 5  #: C = 0: the three rays do not span a triangle on the uv plane.


def as_float(x) -> np.ndarray:
    """``x`` as a float array: float32 stays float32, everything else becomes float64."""
    a = np.asarray(x)
    if a.dtype == np.float32:
        return a
    return a.astype(np.float64, copy=False)


def default_tolerance(dtype) -> float:
    """Relative tolerance used to name the degenerate cases for a floating type.

    64 ulps: the coefficients are differences of products of differences of ray coordinates
    that carry a few ulps each, so tens of ulps are ordinary rounding, not geometry.
    """
    return float(np.finfo(dtype).eps) * 64.0


def _common_dtype(*arrays) -> np.dtype:
    return np.result_type(*[np.float32 if a.dtype == np.float32 else np.float64 for a in arrays])


def frame_from_direction(d) -> np.ndarray:
    """Orthonormal frames whose third row is the unit direction ``d`` (shape (..., 3)).

    Returns rotation matrices R of shape (..., 3, 3) with rows (x, y, z): ``R @ p`` takes a world
    vector into the frame. The x axis is built branch-free and continuously (Duff et al. 2017,
    "Building an orthonormal basis, revisited"), so neighbouring rays get neighbouring frames.
    A zero direction gives the frame of +z.
    """
    d = as_float(d)
    n = np.linalg.norm(d, axis=-1, keepdims=True)
    z = np.where(n > 0, d / np.where(n > 0, n, 1), np.array([0, 0, 1], dtype=d.dtype))
    zx, zy, zz = z[..., 0], z[..., 1], z[..., 2]
    sign = np.where(zz >= 0, 1.0, -1.0).astype(d.dtype)
    a = -1.0 / (sign + zz)
    b = zx * zy * a
    x = np.stack([1.0 + sign * zx * zx * a, sign * b, -sign * zx], axis=-1).astype(d.dtype)
    y = np.stack([b, sign + zy * zy * a, -zy], axis=-1).astype(d.dtype)
    return np.stack([x, y, z], axis=-2)


def to_frame(frame, origin, p) -> np.ndarray:
    """World points ``p`` (..., 3) in the frame (..., 3, 3) placed at ``origin`` (..., 3)."""
    return np.einsum("...ij,...j->...i", frame, as_float(p) - as_float(origin))


def ray_coordinates(frame, origin, ray_origin, ray_direction) -> np.ndarray:
    """Ray coordinates [sigma, tau, u, v] of rays in a 2PP frame.

    ``frame`` (..., 3, 3) and ``origin`` (..., 3) define the frame; ``ray_origin`` and
    ``ray_direction`` (..., 3) are world space (the direction need not be unit length). The ray is
    moved along itself onto the uv plane z = 0 and its direction scaled to z = 1. A ray parallel
    to the uv plane has no coordinates: its entries are inf/nan, the caller masks it (a ray that
    is perpendicular to its own reference direction is not a neighbour of it).
    """
    p = to_frame(frame, origin, ray_origin)
    q = np.einsum("...ij,...j->...i", frame, as_float(ray_direction))
    with np.errstate(divide="ignore", invalid="ignore"):
        sigma = q[..., 0] / q[..., 2]
        tau = q[..., 1] / q[..., 2]
    u = p[..., 0] - p[..., 2] * sigma
    v = p[..., 1] - p[..., 2] * tau
    return np.stack([sigma, tau, u, v], axis=-1)


def triplet_coefficients(r0, r1, r2):
    """A, B, C of eq. 7 for ray triplets given as [sigma, tau, u, v] (each (..., 4)).

    The x and y differentials are r1 - r0 and r2 - r0, so the result is the doubled signed area of
    the triangle (r0, r1, r2) cut from the plane z = lambda, expanded in lambda. Swapping r1 and r2
    flips the sign of all three coefficients; ratios (K, H, roots) do not change.
    """
    r0, r1, r2 = as_float(r0), as_float(r1), as_float(r2)
    dx = r1 - r0
    dy = r2 - r0
    sx, tx, ux, vx = (dx[..., i] for i in range(4))
    sy, ty, uy, vy = (dy[..., i] for i in range(4))
    a = sx * ty - sy * tx
    b = sx * vy - sy * vx - tx * uy + ty * ux
    c = ux * vy - uy * vx
    return a, b, c


def triplet_coefficients_from_rays(origins, directions, frame=None, frame_origin=None):
    """A, B, C for triplets of world-space rays.

    ``origins`` and ``directions`` have shape (..., 3, 3): three rays, xyz each. Without a frame
    the 2PP frame is perpendicular to the normalised sum of the three directions and its origin is
    the centroid of the three origins, so the uv plane passes through the triplet (for normal rays:
    the tangent plane of the triangle). Returns ``(A, B, C)``.
    """
    o = as_float(origins)
    d = as_float(directions)
    if frame is None:
        dn = d / np.linalg.norm(d, axis=-1, keepdims=True).clip(np.finfo(d.dtype).tiny)
        frame = frame_from_direction(dn.sum(axis=-2))
    if frame_origin is None:
        frame_origin = o.mean(axis=-2)
    f = frame[..., None, :, :]
    fo = as_float(frame_origin)[..., None, :]
    rc = ray_coordinates(f, fo, o, d)
    return triplet_coefficients(rc[..., 0, :], rc[..., 1, :], rc[..., 2, :])


def area_at_depth(a, b, c, lam):
    """Doubled signed area A*lam**2 + B*lam + C of the triplet's triangle on the plane z = lam."""
    return (as_float(a) * lam + as_float(b)) * lam + as_float(c)


def _kinds(a, b, c, delta, tol):
    """Name each triplet's case. The tests are made scale free with the uv triangle's size.

    With L = sqrt(|C|), alpha = |A| and beta = |B| / L are the dimensionless coefficients
    (K*L**2 and 2H*L for normal rays). The triplet is FLAT when both curvature sheets lie beyond
    L / tol (beta <= tol, alpha <= tol**2), PARABOLIC when only one does (alpha <= tol * beta),
    a DOUBLE_ROOT when |Delta| is rounding of B**2 and 4AC, COMPLEX when Delta is negative beyond
    that, DEGENERATE when C is zero or a coefficient is not finite.
    """
    absc = np.abs(c)
    finite = np.isfinite(a) & np.isfinite(b) & np.isfinite(c)
    degenerate = ~(absc > 0) | ~finite
    length = np.sqrt(np.where(degenerate, 1, absc))
    alpha = np.abs(a)
    beta = np.abs(b) / length
    flat = (beta <= tol) & (alpha <= tol * tol)
    parabolic = ~flat & (alpha <= tol * beta)
    double = ~flat & ~parabolic & (np.abs(delta) <= tol * (b * b + np.abs(4 * a * c)))
    complex_ = ~flat & ~parabolic & ~double & (delta < 0)
    kind = np.full(np.shape(delta), RootKind.TWO_ROOTS, dtype=np.int8)
    kind[double] = RootKind.DOUBLE_ROOT
    kind[complex_] = RootKind.COMPLEX
    kind[parabolic] = RootKind.PARABOLIC
    kind[flat] = RootKind.FLAT
    kind[degenerate] = RootKind.DEGENERATE
    return kind


def stable_roots(a, b, c, tol=None):
    """Depths of the two caustic surfaces, computed without cancellation.

    q = -(B + sign(B) sqrt(Delta)) / 2, lambda1 = q / A, lambda2 = C / q, with Delta = B**2 - 4AC.
    Returns ``(lam1, lam2, kind)`` with ``lam1 <= lam2`` where both are finite and ``kind`` a
    :class:`RootKind` code per triplet:

    * DOUBLE_ROOT: |Delta| within rounding of zero (the umbilic case); Delta is taken as 0.
    * PARABOLIC: A = 0; lam1 = -C / B and lam2 = +inf (the second sheet is at infinity).
    * FLAT: A = B = 0; both roots are +inf.
    * COMPLEX: Delta < 0 beyond rounding; both entries hold the real part -B / (2A).
    * DEGENERATE: C = 0 or not finite; both roots are nan.
    """
    a, b, c = as_float(a), as_float(b), as_float(c)
    dt = _common_dtype(a, b, c)
    a, b, c = (np.asarray(x, dtype=dt) for x in np.broadcast_arrays(a, b, c))
    tol = default_tolerance(dt) if tol is None else tol
    delta = b * b - 4 * a * c
    kind = _kinds(a, b, c, delta, tol)
    delta = np.where(kind == RootKind.DOUBLE_ROOT, 0, delta).astype(dt)
    sgn = np.where(b >= 0, 1, -1).astype(dt)
    q = -0.5 * (b + sgn * np.sqrt(np.maximum(delta, 0)))
    inf = np.array(np.inf, dtype=dt)
    with np.errstate(divide="ignore", invalid="ignore"):
        l1 = q / a
        l2 = c / q
        lin = -c / b
        re = -b / (2 * a)
    lo = np.minimum(l1, l2)
    hi = np.maximum(l1, l2)
    lo = np.where(kind == RootKind.PARABOLIC, lin, lo)
    hi = np.where(kind == RootKind.PARABOLIC, inf, hi)
    lo = np.where(kind == RootKind.FLAT, inf, lo)
    hi = np.where(kind == RootKind.FLAT, inf, hi)
    lo = np.where(kind == RootKind.COMPLEX, re, lo)
    hi = np.where(kind == RootKind.COMPLEX, re, hi)
    nan = np.array(np.nan, dtype=dt)
    lo = np.where(kind == RootKind.DEGENERATE, nan, lo)
    hi = np.where(kind == RootKind.DEGENERATE, nan, hi)
    return lo.astype(dt), hi.astype(dt), kind


def curvature_from_coefficients(a, b, c):
    """Mean and Gaussian curvature of normal-ray triplets, eq. 13, with no roots.

    H = B / (2C), K = A / C. Returns ``(H, K, valid)``; where C is zero or not finite the triplet
    spans no triangle, H = K = 0 there and ``valid`` is False. A plane gives A = B = 0 and so
    H = K = 0 exactly.
    """
    a, b, c = as_float(a), as_float(b), as_float(c)
    dt = _common_dtype(a, b, c)
    valid = np.isfinite(a) & np.isfinite(b) & np.isfinite(c) & (c != 0)
    cs = np.where(valid, c, 1).astype(dt)
    h = np.where(valid, b / (2 * cs), 0).astype(dt)
    k = np.where(valid, a / cs, 0).astype(dt)
    return h, k, valid


def principal_curvatures(a, b, c, tol=None):
    """Principal curvatures k1 <= k2 of normal-ray triplets from the stable roots (eq. 11).

    k_i = -1 / lambda_i, written without the roots' infinities: with q as in :func:`stable_roots`,
    -1/lambda1 = -A/q and -1/lambda2 = -q/C. A parabolic point gives (0, 2H) or (2H, 0), a plane
    (0, 0), an umbilic (H, H). Complex pairs (not a surface's normal rays) give (H, H).
    Returns ``(k1, k2, kind)``; degenerate triplets give 0 with kind DEGENERATE.
    """
    a, b, c = as_float(a), as_float(b), as_float(c)
    dt = _common_dtype(a, b, c)
    a, b, c = (np.asarray(x, dtype=dt) for x in np.broadcast_arrays(a, b, c))
    tol = default_tolerance(dt) if tol is None else tol
    delta = b * b - 4 * a * c
    kind = _kinds(a, b, c, delta, tol)
    delta = np.where(kind == RootKind.DOUBLE_ROOT, 0, delta)
    sgn = np.where(b >= 0, 1, -1).astype(dt)
    q = -0.5 * (b + sgn * np.sqrt(np.maximum(delta, 0)))
    ok = kind != RootKind.DEGENERATE
    cs = np.where(ok, c, 1)
    qs = np.where(q != 0, q, 1)
    k_a = np.where(q != 0, -a / qs, 0)  # -1 / lambda1
    k_b = np.where(ok, -q / cs, 0)  # -1 / lambda2
    k_a = np.where(kind == RootKind.PARABOLIC, 0, k_a)
    h = np.where(ok, b / (2 * cs), 0)
    flat = kind == RootKind.FLAT
    k_a = np.where(flat, 0, k_a)
    k_b = np.where(flat, 0, k_b)
    cplx = kind == RootKind.COMPLEX
    k_a = np.where(cplx, h, k_a)
    k_b = np.where(cplx, h, k_b)
    k_a = np.where(ok, k_a, 0)
    k_b = np.where(ok, k_b, 0)
    return np.minimum(k_a, k_b).astype(dt), np.maximum(k_a, k_b).astype(dt), kind

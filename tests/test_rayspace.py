"""The ray-space core against closed forms and independent computations."""

import numpy as np
import pytest

from caustic_addon.core import rayspace as rs
from caustic_addon.core.rayspace import RootKind

rng = np.random.default_rng(7)


def random_unit(n):
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def test_frames_are_right_handed_orthonormal_with_z_along_direction():
    d = np.vstack([random_unit(500), [[0, 0, 1], [0, 0, -1], [0, 1e-9, -1], [1, 0, 0]]])
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    f = rs.frame_from_direction(d)
    eye = np.einsum("nij,nkj->nik", f, f)
    assert np.abs(eye - np.eye(3)).max() < 1e-14
    assert np.allclose(np.linalg.det(f), 1.0, atol=1e-14)
    assert np.abs(f[:, 2] - d).max() < 1e-15
    f32 = rs.frame_from_direction(d.astype(np.float32))
    assert f32.dtype == np.float32
    assert np.abs(f32 - f).max() < 1e-6


def test_ray_coordinates_of_a_known_ray():
    frame = np.eye(3)
    rc = rs.ray_coordinates(frame, np.zeros(3), np.array([1.0, 2.0, 5.0]), np.array([0.2, 0.4, 2.0]))
    # direction scaled to z = 1 is (0.1, 0.2, 1); moved back 5 along it to z = 0: (0.5, 1.0).
    assert np.allclose(rc, [0.1, 0.2, 0.5, 1.0], atol=1e-15)
    # In a frame at another origin and rotation, the same ray crosses the rotated plane.
    f = rs.frame_from_direction(np.array([0.0, 0.0, -1.0]))
    rc2 = rs.ray_coordinates(f, np.array([0.0, 0.0, 3.0]), np.array([1.0, 2.0, 5.0]), np.array([0, 0, -1.0]))
    p = f @ (np.array([1.0, 2.0, 5.0]) - [0, 0, 3.0])
    assert np.allclose(rc2, [0, 0, p[0], p[1]], atol=1e-15)


def _area_by_intersection(o, d, lam):
    """Doubled signed area of the triangle the three rays cut from z = lam (frame = world)."""
    t = (lam - o[..., 2]) / d[..., 2]
    p = o + t[..., None] * d
    e1 = p[..., 1, :2] - p[..., 0, :2]
    e2 = p[..., 2, :2] - p[..., 0, :2]
    return e1[..., 0] * e2[..., 1] - e1[..., 1] * e2[..., 0]


def test_coefficients_are_the_area_polynomial_of_the_triplet():
    o = rng.normal(size=(200, 3, 3))
    d = rng.normal(size=(200, 3, 3)) * 0.3 + [0, 0, 1]
    rc = rs.ray_coordinates(np.eye(3), np.zeros(3), o, d)
    a, b, c = rs.triplet_coefficients(rc[:, 0], rc[:, 1], rc[:, 2])
    for lam in (-2.0, 0.0, 0.7, 3.0):
        ref = _area_by_intersection(o, d, lam)
        assert np.allclose(rs.area_at_depth(a, b, c, lam), ref, rtol=1e-10, atol=1e-10)
    # swapping two rays flips all signs
    a2, b2, c2 = rs.triplet_coefficients(rc[:, 0], rc[:, 2], rc[:, 1])
    assert np.allclose(a2, -a) and np.allclose(b2, -b) and np.allclose(c2, -c)


def test_two_slit_bundle_has_its_slits_as_roots():
    """Rays through a slit along x at z = z1 and a slit along y at z = z2 (Fig. 4b)."""
    z1, z2 = -1.5, 4.0
    xs = rng.uniform(-1, 1, size=(300, 3))
    ys = rng.uniform(-1, 1, size=(300, 3))
    p1 = np.stack([xs, np.zeros_like(xs), np.full_like(xs, z1)], -1)
    p2 = np.stack([np.zeros_like(ys), ys, np.full_like(ys, z2)], -1)
    frame = np.broadcast_to(np.eye(3), (300, 3, 3))
    a, b, c = rs.triplet_coefficients_from_rays(p1, p2 - p1, frame=frame, frame_origin=np.zeros((300, 3)))
    lo, hi, kind = rs.stable_roots(a, b, c)
    ok = kind == RootKind.TWO_ROOTS
    assert ok.mean() > 0.99
    assert np.allclose(lo[ok], z1, rtol=1e-9) and np.allclose(hi[ok], z2, rtol=1e-9)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_stable_roots_do_not_cancel(dtype):
    r1, r2 = -1.0 / 3.0, -3.0e5 if dtype == np.float32 else -3.0e11
    a, b, c = dtype(1.0), dtype(-(r1 + r2)), dtype(r1 * r2)
    r1, r2 = np.roots([float(a), float(b), float(c)])[::-1]  # truth of the rounded coefficients
    lo, hi, kind = rs.stable_roots(np.array([a]), np.array([b]), np.array([c]))
    assert lo.dtype == dtype
    eps = np.finfo(dtype).eps
    assert kind[0] == RootKind.TWO_ROOTS
    assert abs(lo[0] - r2) <= 4 * eps * abs(r2)
    assert abs(hi[0] - r1) <= 4 * eps * abs(r1)
    # the textbook formula loses the small root completely here
    naive = (-b + np.sqrt(b * b - 4 * a * c)) / (2 * a)
    assert abs(naive - r1) > 1000 * eps


def test_named_degenerate_cases():
    a = np.array([0.0, 0.0, 1.0, 1.0, 1.0, 2.0, 1.0])
    b = np.array([0.0, 2.0, 2.0, 0.0, 3.0, 1.0, 1.0])
    c = np.array([1.0, 4.0, 1.0 + 2e-16, 1.0, 2.0, 0.0, np.nan])
    lo, hi, kind = rs.stable_roots(a, b, c)
    assert list(kind) == [
        RootKind.FLAT,
        RootKind.PARABOLIC,
        RootKind.DOUBLE_ROOT,  # Delta = -8e-16: rounding at an umbilic, not a complex pair
        RootKind.COMPLEX,
        RootKind.TWO_ROOTS,
        RootKind.DEGENERATE,
        RootKind.DEGENERATE,
    ]
    assert np.isinf(lo[0]) and np.isinf(hi[0])
    assert lo[1] == -2.0 and np.isinf(hi[1])
    assert np.allclose([lo[2], hi[2]], -1.0)
    assert lo[3] == hi[3] == 0.0  # real part of the complex pair
    assert np.allclose([lo[4], hi[4]], [-2.0, -1.0])
    assert np.isnan(lo[5:]).all()


def test_kinds_do_not_depend_on_units():
    # the same triplet measured in metres and in millimetres: B scales by s, C by s**2
    a, b, c = np.array([1e-3, 0.0, 0.25]), np.array([0.1, 1e-15, 1.0]), np.array([1.0, 1.0, 1.0])
    k1 = rs.stable_roots(a, b, c)[2]
    for s in (1e-3, 1e3):
        k2 = rs.stable_roots(a, b * s, c * s * s)[2]
        assert list(k1) == list(k2)


def _normal_rays(points, normals):
    o = np.asarray(points, float)
    n = np.asarray(normals, float)
    return rs.triplet_coefficients_from_rays(o, n)


def test_sphere_normal_rays_give_umbilic_with_exact_curvature():
    R = 2.5
    th = rng.uniform(0.2, 2.9, size=(100, 1))
    ph = rng.uniform(0, 2 * np.pi, size=(100, 1))
    dth = np.array([[0.0, 0.01, 0.0]])
    dph = np.array([[0.0, 0.0, 0.01]])
    t, p = th + dth, ph + dph
    n = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t) + 0 * p], -1)
    a, b, c = _normal_rays(R * n, n)
    # All normal rays meet at the centre, so the centre is a double root whatever the frame:
    lo, hi, kind = rs.stable_roots(a, b, c)
    assert set(kind) <= {RootKind.DOUBLE_ROOT}
    h, k, valid = rs.curvature_from_coefficients(a, b, c)
    # the uv plane passes through the chord's centroid, slightly inside the sphere: depth to the
    # centre is R - sagitta, so compare with the curvature of that depth
    depth = -lo
    assert valid.all()
    assert np.allclose(h, 1 / depth, rtol=1e-9) and np.allclose(k, 1 / depth**2, rtol=1e-9)
    assert np.allclose(depth, R, rtol=1e-4)
    k1, k2, kind2 = rs.principal_curvatures(a, b, c)
    assert np.allclose(k1, 1 / depth, rtol=1e-7) and np.allclose(k2, 1 / depth, rtol=1e-7)


def test_plane_is_exactly_flat_and_cylinder_is_parabolic():
    pts = rng.normal(size=(50, 3, 3)) * [1, 1, 0]
    n = np.broadcast_to([0.0, 0.0, 1.0], pts.shape)
    a, b, c = _normal_rays(pts, n)
    h, k, valid = rs.curvature_from_coefficients(a, b, c)
    assert valid.all() and (h == 0).all() and (k == 0).all()
    k1, k2, kind = rs.principal_curvatures(a, b, c)
    assert (k1 == 0).all() and (k2 == 0).all() and (kind == RootKind.FLAT).all()
    # cylinder of radius R around the y axis
    R = 0.8
    t = rng.uniform(-0.3, 0.3, size=(50, 3))
    y = rng.uniform(-0.3, 0.3, size=(50, 3))
    n = np.stack([np.sin(t), np.zeros_like(t), np.cos(t)], -1)
    pts = R * n + np.stack([0 * t, y, 0 * t], -1)
    a, b, c = _normal_rays(pts, n)
    h, k, _ = rs.curvature_from_coefficients(a, b, c)
    assert np.abs(k).max() < 1e-12
    k1, k2, kind = rs.principal_curvatures(a, b, c)
    assert (kind == RootKind.PARABOLIC).all()
    assert (k1 == 0).all() and np.allclose(k2, 2 * h)
    assert np.allclose(k2, 1 / R, rtol=0.05)


def test_saddle_has_opposite_principal_curvatures():
    # z = (x^2 - y^2) / (2R): principal curvatures -1/R, +1/R at the origin (normal +z)
    R = 1.7
    xy = rng.uniform(-1e-3, 1e-3, size=(40, 3, 2))
    x, y = xy[..., 0], xy[..., 1]
    pts = np.stack([x, y, (x * x - y * y) / (2 * R)], -1)
    n = np.stack([-x / R, y / R, np.ones_like(x)], -1)
    a, b, c = _normal_rays(pts, n / np.linalg.norm(n, axis=-1, keepdims=True))
    k1, k2, kind = rs.principal_curvatures(a, b, c)
    assert (kind == RootKind.TWO_ROOTS).all()
    # the surface bends away from +z along x (z grows): with H > 0 meaning bending away from the
    # normal (a sphere with outward normals), that direction has curvature -1/R
    assert np.allclose(k1, -1 / R, rtol=1e-4) and np.allclose(k2, 1 / R, rtol=1e-4)
    h, k, _ = rs.curvature_from_coefficients(a, b, c)
    assert np.allclose(k, -1 / R**2, rtol=1e-4)
    assert np.abs(h).max() < 1e-6


def test_dtype_and_shape_are_kept():
    a = rng.normal(size=(4, 5)).astype(np.float32)
    b = rng.normal(size=(4, 5)).astype(np.float32)
    c = rng.normal(size=(4, 5)).astype(np.float32)
    for out in (rs.stable_roots(a, b, c)[:2], rs.curvature_from_coefficients(a, b, c)[:2]):
        for x in out:
            assert x.dtype == np.float32 and x.shape == (4, 5)
    lo64, hi64, k64 = rs.stable_roots(a.astype(float), b.astype(float), c.astype(float))
    lo32, hi32, k32 = rs.stable_roots(a, b, c)
    same = (k64 == k32) & (k64 == RootKind.TWO_ROOTS)
    assert same.mean() > 0.5
    assert np.allclose(lo32[same], lo64[same], rtol=1e-4)

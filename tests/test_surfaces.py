"""Analytic truth of the parametric test meshes (caustic_addon.core.surfaces)."""

import numpy as np
import pytest

from caustic_addon.core import surfaces as S

CLOSED = [
    lambda: S.sphere(24, 12, R=1.7),
    lambda: S.icosphere(2, R=0.6),
    lambda: S.torus(32, 16, R=1.0, r=0.3),
    lambda: S.ellipsoid(32, 16, 1.0, 0.7, 0.4),
]
ALL = CLOSED + [
    lambda: S.plane(8, 6),
    lambda: S.cylinder(24, 5),
    lambda: S.catenoid(24, 8),
    lambda: S.saddle(10, 12),
    lambda: S.monkey_saddle(9, 9),
    lambda: S.dini(32, 32),
]


def _face_normals(m):
    V, F = m.vertices, m.faces
    return np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])


@pytest.mark.parametrize("build", ALL)
def test_mesh_shapes_and_consistency(build):
    m = build()
    n = len(m.vertices)
    assert m.vertices.shape == (n, 3) and m.normals.shape == (n, 3) and m.uv.shape == (n, 2)
    assert m.H.shape == m.K.shape == m.boundary.shape == (n,)
    assert m.faces.dtype.kind == "i" and m.faces.min() >= 0 and m.faces.max() < n
    assert np.all(np.isfinite(m.H)) and np.all(np.isfinite(m.K)) and np.all(np.isfinite(m.vertices))
    assert np.allclose(np.linalg.norm(m.normals, axis=1), 1.0, atol=1e-12)
    assert m.uv.min() >= 0.0 and m.uv.max() <= 1.0
    # every vertex is used, no face is degenerate
    assert np.array_equal(np.unique(m.faces), np.arange(n))
    assert np.all(np.linalg.norm(_face_normals(m), axis=1) > 0)
    # the winding of every face agrees with the analytic normals of its corners
    fn = _face_normals(m)
    for k in range(3):
        assert np.all(np.einsum("ij,ij->i", fn, m.normals[m.faces[:, k]]) > 0)
    # boundary mask equals the topological one (edges used once)
    assert np.array_equal(m.boundary, S.topological_boundary(m.faces, n))


@pytest.mark.parametrize("build", CLOSED)
def test_closed_meshes_are_closed_and_outward(build):
    m = build()
    assert not m.boundary.any()
    assert S.signed_volume(m.vertices, m.faces) > 0
    # Euler characteristic: genus 0 for spheres, 1 for the torus
    V, F = len(m.vertices), len(m.faces)
    E = 3 * F // 2
    assert V - E + F == (0 if m.name == "torus" else 2)


def test_sphere_values_and_poles():
    R = 2.5
    m = S.sphere(16, 8, R)
    assert np.allclose(m.H, 1 / R, rtol=0, atol=1e-13)
    assert np.allclose(m.K, 1 / R**2, rtol=0, atol=1e-13)
    assert np.allclose(m.normals, m.vertices / R, atol=1e-13)
    assert np.allclose(np.linalg.norm(m.vertices, axis=1), R)
    # single-vertex poles with a fan of nu triangles each
    top = np.flatnonzero(np.isclose(m.vertices[:, 2], R))
    bottom = np.flatnonzero(np.isclose(m.vertices[:, 2], -R))
    assert len(top) == len(bottom) == 1
    assert np.sum(m.faces == top[0]) == 16 and np.sum(m.faces == bottom[0]) == 16
    assert len(m.vertices) == 16 * 7 + 2


def test_icosphere():
    m = S.icosphere(3, R=0.5)
    assert len(m.faces) == 20 * 4**3 and len(m.vertices) == 10 * 4**3 + 2
    assert np.allclose(np.linalg.norm(m.vertices, axis=1), 0.5)
    assert np.allclose(m.H, 2.0) and np.allclose(m.K, 4.0)


def test_plane_exactly_zero():
    m = S.plane(7, 5, size=3.0)
    assert np.all(m.H == 0) and np.all(m.K == 0)
    assert np.allclose(m.normals, [0, 0, 1])
    assert m.boundary.sum() == 2 * (7 + 5)


def test_cylinder_K_zero_H_half_inverse_radius():
    m = S.cylinder(20, 4, R=0.8, height=3.0)
    assert np.all(np.abs(m.K) < 1e-15)
    assert np.allclose(m.H, 1 / (2 * 0.8), atol=1e-14)
    assert m.boundary.sum() == 2 * 20  # two rims, seam welded
    radial = m.vertices * [1, 1, 0] / 0.8
    assert np.allclose(m.normals, radial, atol=1e-14)


def test_catenoid_minimal():
    c = 0.7
    m = S.catenoid(24, 10, c=c, half_height=1.0)
    assert np.max(np.abs(m.H)) < 1e-13
    z = m.vertices[:, 2]
    assert np.allclose(m.K, -1 / (c**2 * np.cosh(z / c) ** 4), rtol=1e-12)
    assert np.all(m.K < 0)


def test_torus_K_changes_sign_closed_form():
    R, r = 1.0, 0.35
    m = S.torus(40, 24, R, r)
    rho = np.hypot(m.vertices[:, 0], m.vertices[:, 1])
    cosv = (rho - R) / r
    assert np.allclose(m.K, cosv / (r * (R + r * cosv)), atol=1e-12)
    assert np.allclose(m.H, (R + 2 * r * cosv) / (2 * r * (R + r * cosv)), atol=1e-12)
    assert m.K.max() > 0.5 and m.K.min() < -0.5
    assert np.all(m.K[rho > R + 1e-9] > 0) and np.all(m.K[rho < R - 1e-9] < 0)


def test_ellipsoid_closed_form_K_and_H():
    a, b, c = 1.2, 0.8, 0.5
    m = S.ellipsoid(30, 14, a, b, c)
    x, y, z = m.vertices.T
    q = x**2 / a**4 + y**2 / b**4 + z**2 / c**4
    assert np.allclose(m.K, 1 / (a * b * c) ** 2 / q**2, rtol=1e-12)
    # mean curvature of an ellipsoid (outward normal, positive)
    Ht = (x**2 + y**2 + z**2 - a**2 - b**2 - c**2) / (2 * (a * b * c) ** 2 * q**1.5)
    assert np.allclose(m.H, -Ht, rtol=1e-12)
    # pole truth from the graph charts: principal curvatures c/a^2 and c/b^2
    pole = np.argmax(z)
    assert np.isclose(m.H[pole], 0.5 * (c / a**2 + c / b**2), rtol=1e-14)
    assert np.isclose(m.K[pole], c**2 / (a * b) ** 2, rtol=1e-14)


def test_saddle_origin():
    m = S.saddle(10, 10, c=0.5, size=2.0)
    o = np.argmin(np.linalg.norm(m.vertices, axis=1))
    assert np.allclose(m.vertices[o], 0)
    assert abs(m.H[o]) < 1e-15 and np.isclose(m.K[o], -4.0)
    assert np.all(m.K < 0)


def test_dini_constant_K_and_finite_difference_forms():
    a, b = 1.0, 0.2
    m = S.dini(32, 32, a, b)
    assert len(m.faces) == 2 * 32 * 32
    # pseudospherical: K = -1 / (a^2 + b^2) everywhere
    assert np.allclose(m.K, -1 / (a * a + b * b), rtol=1e-12)
    assert m.boundary.sum() == 4 * 32

    # independent check: fundamental forms from central finite differences of X
    def X(u, v):
        return np.stack(
            [
                a * np.cos(u) * np.sin(v),
                a * np.sin(u) * np.sin(v),
                a * (np.cos(v) + np.log(np.tan(v / 2))) + b * u,
            ],
            -1,
        )

    rng = np.random.default_rng(1)
    u = rng.uniform(0.1, 4 * np.pi - 0.1, 50)
    v = rng.uniform(0.25, 1.45, 50)
    h = 1e-4
    Xu = (X(u + h, v) - X(u - h, v)) / (2 * h)
    Xv = (X(u, v + h) - X(u, v - h)) / (2 * h)
    Xuu = (X(u + h, v) - 2 * X(u, v) + X(u - h, v)) / h**2
    Xvv = (X(u, v + h) - 2 * X(u, v) + X(u, v - h)) / h**2
    Xuv = (X(u + h, v + h) - X(u + h, v - h) - X(u - h, v + h) + X(u - h, v - h)) / (4 * h * h)
    n_fd, H_fd, K_fd = S.curvature_from_derivatives(Xu, Xv, Xuu, Xuv, Xvv)

    def X_jet(uu, vv):
        return (
            a * S.cos(uu) * S.sin(vv),
            a * S.sin(uu) * S.sin(vv),
            a * (S.cos(vv) + S.log(S.tan(vv / 2))) + b * uu,
        )

    P, n, H, K = S.differential_geometry(X_jet, u, v)
    assert np.allclose(P, X(u, v), atol=1e-14)
    assert np.allclose(n, n_fd, atol=1e-6)
    assert np.allclose(H, H_fd, atol=1e-5 * np.abs(H).max())
    assert np.allclose(K, K_fd, atol=1e-5)
    # the mesh vertices carry the same truth as a direct evaluation at their parameters
    uu = m.uv[:, 0] * 4 * np.pi
    vv = 0.2 + 1.3 * m.uv[:, 1]
    _, n2, H2, _ = S.differential_geometry(X_jet, uu, vv)
    assert np.allclose(m.H, H2) and np.allclose(m.normals, n2)


def test_jet_derivatives_exact():
    # f(u, v) = exp(u) * sin(u v) / (1 + v^2): compare against hand derivatives at a point
    u0, v0 = 0.3, -0.7
    f = S.exp(S.Jet(u0, 1.0)) * S.sin(S.Jet(u0, 1.0) * S.Jet(v0, 0.0, 1.0)) / (1 + S.Jet(v0, 0.0, 1.0) ** 2)
    e, s, c, d = np.exp(u0), np.sin(u0 * v0), np.cos(u0 * v0), 1 + v0**2
    assert np.isclose(f.f, e * s / d, rtol=1e-15)
    assert np.isclose(f.gu, e * (s + v0 * c) / d, rtol=1e-14)
    # d2/du2 of e^u sin(uv) = e^u (sin + 2 v cos - v^2 sin)
    assert np.isclose(f.huu, e * (s + 2 * v0 * c - v0**2 * s) / d, rtol=1e-14)


def test_bad_grid_rejected():
    with pytest.raises(ValueError):
        S.torus(2, 8)
    with pytest.raises(ValueError):
        S.plane(0, 4)

"""Classical curvature baselines: cotangent Laplacian and angle defect (Meyer et al. 2003)."""

import numpy as np
import pytest

from caustic_addon.core import baselines as B
from caustic_addon.core import surfaces as S


def test_mixed_area_sums_to_surface_area():
    for m in (S.sphere(32, 16), S.torus(40, 20), S.dini(20, 20), S.saddle(7, 9)):
        V, F = m.vertices, m.faces
        total = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1).sum()
        A = B.mixed_voronoi_area(V, F)
        assert np.all(A > 0)
        assert np.isclose(A.sum(), total, rtol=1e-12)


def test_obtuse_triangle_area_split():
    V = np.array([[0, 0, 0], [4, 0, 0], [2, 0.5, 0]], float)  # obtuse at vertex 2
    A = B.mixed_voronoi_area(V, [[0, 1, 2]])
    assert np.allclose(A, [0.25, 0.25, 0.5])  # area 1: A/4, A/4, A/2


@pytest.mark.parametrize("R", [0.5, 3.0])
def test_fine_sphere(R):
    m = S.icosphere(5, R)
    H = B.cotan_mean_curvature(m.vertices, m.faces)
    K = B.angle_defect_gaussian_curvature(m.vertices, m.faces)
    assert np.median(np.abs(H * R - 1)) < 2e-3
    assert np.max(np.abs(H * R - 1)) < 1e-2
    assert np.median(np.abs(K * R * R - 1)) < 5e-3
    assert np.all(H > 0)
    m = S.sphere(128, 64, R)
    H = B.cotan_mean_curvature(m.vertices, m.faces, m.normals)
    K = B.angle_defect_gaussian_curvature(m.vertices, m.faces)
    assert np.median(np.abs(H * R - 1)) < 1e-3
    assert np.median(np.abs(K * R * R - 1)) < 2e-3


def test_sign_follows_normals():
    m = S.sphere(32, 16)
    H = B.cotan_mean_curvature(m.vertices, m.faces, m.normals)
    H_in = B.cotan_mean_curvature(m.vertices, m.faces, -m.normals)
    assert np.all(H > 0) and np.array_equal(H_in, -H)
    # flipping the winding flips the area-weighted normals, hence H
    H_flip = B.cotan_mean_curvature(m.vertices, m.faces[:, ::-1])
    assert np.allclose(H_flip, -B.cotan_mean_curvature(m.vertices, m.faces))


def test_plane_exactly_zero():
    m = S.plane(9, 9)
    rng = np.random.default_rng(3)
    V = m.vertices.copy()
    V[:, :2] += rng.uniform(-0.02, 0.02, (len(V), 2))  # irregular, still planar
    H = B.cotan_mean_curvature(V, m.faces)
    K = B.angle_defect_gaussian_curvature(V, m.faces)
    interior = ~m.boundary
    assert np.all(np.isfinite(H)) and np.all(np.isfinite(K))
    assert np.max(np.abs(H[interior])) < 1e-12
    assert np.max(np.abs(K[interior])) < 1e-10
    # on the rim the one-sided Laplacian lies in the plane: |.| is biased, its normal part is 0
    assert np.max(np.abs(H[m.boundary])) > 1
    Hp = B.cotan_mean_curvature(V, m.faces, project=True)
    assert np.max(np.abs(Hp)) < 1e-12


def test_cylinder_and_torus_converge():
    errs = []
    for n in (32, 64, 128):
        m = S.torus(2 * n, n)
        H = B.cotan_mean_curvature(m.vertices, m.faces, m.normals)
        K = B.angle_defect_gaussian_curvature(m.vertices, m.faces)
        errs.append((np.median(np.abs(H - m.H)), np.median(np.abs(K - m.K))))
    errs = np.array(errs)
    assert np.all(errs[1:] < errs[:-1] / 3)  # about second order on the regular torus grid
    m = S.cylinder(64, 16)
    K = B.angle_defect_gaussian_curvature(m.vertices, m.faces)
    assert np.max(np.abs(K[~m.boundary])) < 1e-9


@pytest.mark.parametrize(
    "build, chi",
    [
        (lambda: S.icosphere(3), 2),
        (lambda: S.sphere(24, 12), 2),
        (lambda: S.ellipsoid(40, 20), 2),
        (lambda: S.torus(30, 15), 0),
    ],
)
def test_gauss_bonnet(build, chi):
    m = build()
    K = B.angle_defect_gaussian_curvature(m.vertices, m.faces)
    A = B.mixed_voronoi_area(m.vertices, m.faces)
    assert np.isclose((K * A).sum(), 2 * np.pi * chi, rtol=0, atol=1e-9)


def test_boundary_masks_agree():
    for m in (S.dini(16, 16), S.plane(5, 7), S.cylinder(12, 3), S.catenoid(12, 4), S.torus(12, 6)):
        n = len(m.vertices)
        assert np.array_equal(B.boundary_vertex_mask(m.faces, n), m.boundary)
        assert np.array_equal(B.boundary_vertex_mask(m.faces, n, exact=True), m.boundary)


def test_boundary_vertices_use_pi():
    # a flat open disk: interior and rim defects are both zero with the pi convention
    m = S.plane(6, 6)
    K = B.angle_defect_gaussian_curvature(m.vertices, m.faces)
    corners = m.boundary & (np.abs(m.vertices[:, 0]) == 1) & (np.abs(m.vertices[:, 1]) == 1)
    assert np.allclose(K[m.boundary & ~corners], 0, atol=1e-10)
    assert np.all(np.abs(K[corners]) > 1)  # a square's corner is a real (boundary) defect


def test_degenerate_and_unreferenced():
    m = S.icosphere(2)
    V = np.concatenate([m.vertices, [[5.0, 5.0, 5.0]]])  # unreferenced vertex
    F = np.concatenate([m.faces, [[0, 0, 1]], [[1, 1, 1]]])  # degenerate faces
    H = B.cotan_mean_curvature(V, F)
    K = B.angle_defect_gaussian_curvature(V, F)
    A = B.mixed_voronoi_area(V, F)
    assert np.all(np.isfinite(H)) and np.all(np.isfinite(K))
    assert H[-1] == 0 and K[-1] == 0 and A[-1] == 0
    ref_H = B.cotan_mean_curvature(m.vertices, m.faces)
    assert np.allclose(H[:-1], ref_H)


def test_nan_and_bad_shapes_rejected():
    m = S.icosphere(1)
    V = m.vertices.copy()
    V[3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        B.cotan_mean_curvature(V, m.faces)
    with pytest.raises(ValueError):
        B.angle_defect_gaussian_curvature(m.vertices, m.faces[:, :2])
    with pytest.raises(ValueError):
        B.mixed_voronoi_area(m.vertices, m.faces + len(m.vertices))


def test_empty_mesh():
    H = B.cotan_mean_curvature(np.zeros((4, 3)), np.zeros((0, 3), int))
    assert H.shape == (4,) and np.all(H == 0)

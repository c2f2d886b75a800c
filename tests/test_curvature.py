"""Mesh-space curvature from normal-ray triplets against the analytic truth of parametric surfaces.

The truth comes from the fundamental forms in ``caustic_addon.core.surfaces``, never from the mesh.
Errors are measured on interior vertices; border rings are tested on their own.
"""

import numpy as np
import pytest

from caustic_addon.core import rayspace as rs
from caustic_addon.core import surfaces as sf
from caustic_addon.core.curvature import (
    MeshError,
    face_coefficients,
    prepare_mesh,
    vertex_curvature,
    vertex_normals,
)


def border_rings(mesh, depth=3):
    """Ring index of each vertex counted from the border (0 = on it), ``depth`` for the rest."""
    f = mesh.faces
    ring = np.full(len(mesh.vertices), depth)
    ring[mesh.boundary] = 0
    for k in range(1, depth):
        near = ring[f].min(axis=1) == k - 1
        for c in range(3):
            idx = f[near, c]
            ring[idx[ring[idx] > k]] = k
    return ring


def errors(mesh, res, scale_h=None, scale_k=None):
    """Median and 95th percentile of |error| away from the border rings, relative to max |truth|.

    The border and the first ring inside it are tested on their own (one-sided, first order).
    """
    inner = (border_rings(mesh) >= 2) & res.valid
    sh = scale_h or np.abs(mesh.H).max()
    sk = scale_k or np.abs(mesh.K).max() or 1.0
    eh = np.abs(res.H - mesh.H)[inner] / sh
    ek = np.abs(res.K - mesh.K)[inner] / sk
    return np.median(eh), np.percentile(eh, 95), np.median(ek), np.percentile(ek, 95)


def test_frame_free_coefficients_equal_the_explicit_2pp_frame():
    m = sf.torus(24, 12)
    v, f, _, _ = prepare_mesh(m.vertices, m.faces)
    n, _ = vertex_normals(v, f)
    a, b, c, _ = face_coefficients(v[f], n[f], on_surface=False)
    A, B, C = rs.triplet_coefficients_from_rays(v[f], n[f])
    scale = np.abs(C).max()
    assert np.abs(a - A).max() <= 1e-12 * np.abs(A).max()
    assert np.abs(b - B).max() <= 1e-12 * np.abs(B).max()
    assert np.abs(c - C).max() <= 1e-12 * scale


# 95th-percentile bounds at 64: about 3x the measured error of the default (Max's) weights
# (measured default / area / angle, H then K): sphere 1.95e-7 3.9e-7 / 2.5e-3 7.8e-3 / 1.9e-3
# 3.8e-3; icosphere 6.0e-7 1.2e-6 / 2.9e-2 5.7e-2 / 1.3e-2 2.6e-2; torus 1.14e-3 1.39e-3 (all
# weightings alike); ellipsoid 2.9e-3 3.1e-3; cylinder H 9.0e-8; catenoid K 5.9e-4; saddle
# 1.6e-3 1.4e-3 (area weights are better on a regular grid). Where 3x was looser than the bound
# already here, the old bound stays.
@pytest.mark.parametrize(
    "make, tol_h, tol_k",
    [
        (lambda n: sf.sphere(2 * n, n, R=1.3), 6e-7, 1.2e-6),
        (lambda n: sf.icosphere(4, R=0.7), 2e-6, 4e-6),
        (lambda n: sf.torus(2 * n, n), 2e-3, 2e-3),
        (lambda n: sf.ellipsoid(2 * n, n), 5e-3, 5e-3),
        (lambda n: sf.cylinder(2 * n, n), 3e-7, None),
        (lambda n: sf.catenoid(2 * n, n), None, 1.8e-3),
        (lambda n: sf.saddle(n, n), 5e-3, 4e-3),
    ],
    ids=["sphere", "icosphere", "torus", "ellipsoid", "cylinder", "catenoid", "saddle"],
)
def test_closed_forms_at_64(make, tol_h, tol_k):
    mesh = make(64)
    res = vertex_curvature(mesh.vertices, mesh.faces)
    assert res.H.dtype == np.float64 and np.isfinite(res.H).all() and np.isfinite(res.K).all()
    assert res.valid[~mesh.boundary].all()
    med_h, p95_h, med_k, p95_k = errors(mesh, res, scale_h=np.abs(mesh.H).max() or 1.0)
    if tol_h is not None:
        assert p95_h < tol_h, (med_h, p95_h)
    if tol_k is not None:
        assert p95_k < tol_k, (med_k, p95_k)


def test_cylinder_has_zero_gauss_and_catenoid_zero_mean_curvature():
    cyl = sf.cylinder(64, 16, R=0.5)
    res = vertex_curvature(cyl.vertices, cyl.faces)
    inner = ~cyl.boundary
    assert np.abs(res.K[inner]).max() < 1e-10  # every normal triplet is exactly parabolic
    assert np.allclose(res.H[inner], 1.0, rtol=2e-3)
    cat = sf.catenoid(96, 48)
    res = vertex_curvature(cat.vertices, cat.faces)
    inner = ~cat.boundary
    assert np.abs(res.H[inner]).max() < 5e-3 * np.abs(cat.K).max() ** 0.5
    assert (res.K[inner] < 0).all()


def test_torus_gauss_curvature_changes_sign_where_the_truth_does():
    t = sf.torus(96, 48, R=1.0, r=0.4)
    res = vertex_curvature(t.vertices, t.faces)
    clear = np.abs(t.K) > 0.05 * np.abs(t.K).max()
    assert (np.sign(res.K[clear]) == np.sign(t.K[clear])).all()
    assert (t.K > 0).any() and (t.K < 0).any()


def test_plane_is_exactly_zero():
    p = sf.plane(16, 16)
    # a tilted, shifted plane too: rotation and translation must not create curvature
    rot = rs.frame_from_direction(np.array([0.3, -0.5, 0.8]))
    for verts in (p.vertices, p.vertices @ rot.T + [4.0, -2.0, 7.0]):
        res = vertex_curvature(verts, p.faces)
        assert np.isfinite(res.H).all()
        assert np.abs(res.H).max() < 1e-12 and np.abs(res.K).max() < 1e-12
    res = vertex_curvature(p.vertices, p.faces)
    assert (res.H == 0).all() and (res.K == 0).all()  # axis-aligned: exactly, not nearly


@pytest.mark.parametrize(
    "make", [lambda n: sf.torus(2 * n, n), lambda n: sf.dini(n, n)], ids=["torus", "dini"]
)
def test_error_shrinks_with_refinement(make):
    # second order on general surfaces: measured 1.97, 2.04 (torus) and 1.83, 1.98 (Dini)
    errs = []
    for n in (16, 32, 64):
        mesh = make(n)
        res = vertex_curvature(mesh.vertices, mesh.faces)
        errs.append(errors(mesh, res)[0])  # median H error
    order = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert (order > 1.7).all(), (errs, order)


def test_second_order_bias_removed_on_the_saddle_grid():
    """The one-ring mean of the faces' H lies off the vertex's H by half the faces' second moment
    times the Hessian of H; removing that (the default) brings the saddle grid within 2x of the
    cotangent Laplacian. Measured at 128^2 (median H error, rings >= 2): plain mean 1.77e-4,
    default 1.02e-4, cotan 5.28e-5 (1.93x)."""
    from caustic_addon.core.baselines import cotan_mean_curvature

    m = sf.saddle(128, 128)
    plain = vertex_curvature(m.vertices, m.faces, second_order=False)
    res = vertex_curvature(m.vertices, m.faces)
    inner = border_rings(m) >= 2
    scale = np.abs(m.H).max()
    cot = np.median(np.abs(cotan_mean_curvature(m.vertices, m.faces) - m.H)[inner]) / scale
    assert errors(m, res)[0] < 2.0 * cot
    assert errors(m, res)[0] < 0.6 * errors(m, plain)[0]
    assert (res.K == plain.K).all()  # K keeps the plain mean
    ring = border_rings(m, depth=5)
    assert (res.H[ring < 4] == plain.H[ring < 4]).all()  # no one-sided neighbour values enter
    s = sf.sphere(64, 32)  # a constant H has no bias to remove: the change is 0.2% of the error
    a = vertex_curvature(s.vertices, s.faces, second_order=False)
    b = vertex_curvature(s.vertices, s.faces)
    assert np.abs(a.H - b.H).max() < 0.01 * np.abs(a.H - 1.0).max()


def test_second_order_step_barely_amplifies_vertex_noise():
    """The bias is measured on the smoothed field N(M): white vertex noise of 0.1% of an edge
    makes the default's H error 3% larger than the plain mean's (measured 1.028-1.030 over
    three seeds; with the step N(M) - M it was 1.25)."""
    m = sf.torus(128, 64)
    h = np.median(np.linalg.norm(m.vertices[m.faces[:, 0]] - m.vertices[m.faces[:, 1]], axis=1))
    v = m.vertices + 1e-3 * h * np.random.default_rng(0).normal(size=m.vertices.shape)
    plain = vertex_curvature(v, m.faces, second_order=False)
    res = vertex_curvature(v, m.faces)
    assert np.median(np.abs(res.H - m.H)) < 1.06 * np.median(np.abs(plain.H - m.H))


def test_sphere_error_falls_at_fourth_order():
    # README: "the error falls at 4th order (16x8: 5e-4 ... 256x128: 8e-9)"; measured median H
    # errors 5.26e-4, 3.14e-5, 1.94e-6, 1.21e-7, 7.56e-9 (orders 4.06, 4.02, 4.00, 4.00); area and
    # angle weights fall at 2nd order (1.8 .. 2.0)
    errs = []
    for n in (8, 16, 32, 64, 128):
        mesh = sf.sphere(2 * n, n)
        res = vertex_curvature(mesh.vertices, mesh.faces)
        errs.append(errors(mesh, res)[0])
    order = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert (order > 3.8).all(), (errs, order)
    assert 4e-4 < errs[0] < 6e-4 and 6e-9 < errs[-1] < 1e-8  # the README's two figures


def test_needle_fans_at_uv_sphere_poles():
    """Area-weighted normals fail in the poles' needle fans; the default (Max) weights do not."""
    s = sf.sphere(64, 32, R=1.0)
    pole = np.argsort(np.abs(s.vertices[:, 2]))[-2:]
    area = vertex_curvature(s.vertices, s.faces, weighting="area")
    default = vertex_curvature(s.vertices, s.faces)
    assert np.abs(area.H[pole] - 1).max() > 0.05  # the known failure is there to be fixed
    assert np.abs(default.H[pole] - 1).max() < 1e-4
    assert np.abs(default.K[pole] - 1).max() < 1e-4


def test_border_rings_are_not_biased_by_one_sided_normals():
    """Open spherical cap: the first rings at the border are as good as the inside."""
    s = sf.sphere(96, 48, R=1.0)
    keep = np.flatnonzero(s.vertices[:, 2] > 0.3)
    remap = -np.ones(len(s.vertices), int)
    remap[keep] = np.arange(len(keep))
    f = remap[s.faces]
    f = f[(f >= 0).all(axis=1)]
    v = s.vertices[keep]
    res = vertex_curvature(v, f)
    plain = vertex_curvature(v, f, boundary="plain")
    assert res.boundary.sum() > 50
    err = np.abs(res.H - 1)
    assert np.abs(plain.H - 1)[res.boundary].max() > 0.1  # the one-sided fans really are bad
    assert np.median(err[res.boundary]) < 1e-3
    # first ring inside the border
    ring = np.zeros(len(v), bool)
    ring[f[res.boundary[f].any(axis=1)].ravel()] = True
    ring &= ~res.boundary
    assert np.median(err[ring]) < 1e-4


def test_open_border_rings_converge_where_one_sided_normals_stall():
    """Saddle patch: H varies, so one-sided normals at the border bias the first ring (25%)."""
    errs = {}
    for n in (64, 128):
        m = sf.saddle(n, n)
        ring = border_rings(m)
        scale = np.abs(m.H).max()
        for mode in ("interior", "plain"):
            r = vertex_curvature(m.vertices, m.faces, boundary=mode)
            e = np.abs(r.H - m.H) / scale
            errs[mode, n] = [np.median(e[ring == k]) for k in (0, 1)]
    assert errs["plain", 64][1] > 0.2 and errs["plain", 128][1] > 0.2  # stalls
    assert errs["interior", 64][1] < 0.02 and errs["interior", 64][0] < 0.05
    for k in (0, 1):  # first order: halves with the grid step
        assert errs["interior", 128][k] < 0.6 * errs["interior", 64][k]


def test_flipped_normals_flip_h_and_keep_k():
    t = sf.torus(48, 24)
    res = vertex_curvature(t.vertices, t.faces)
    flipped = vertex_curvature(t.vertices, t.faces[:, ::-1])
    assert np.allclose(flipped.H, -res.H, atol=1e-12)
    assert np.allclose(flipped.K, res.K, atol=1e-12)
    given = vertex_curvature(t.vertices, t.faces, normals=-t.normals)
    analytic = vertex_curvature(t.vertices, t.faces, normals=t.normals)
    assert np.allclose(given.H, -analytic.H, atol=1e-12)
    assert np.allclose(given.K, analytic.K, atol=1e-12)


def test_given_normals_are_used():
    s = sf.sphere(64, 32, R=2.0)
    res = vertex_curvature(s.vertices, s.faces, normals=3.0 * s.normals)  # length is irrelevant
    assert np.abs(res.H - 0.5).max() < 1e-4


def test_far_from_origin_in_float32_gives_the_same_result():
    """10 km away in float32: the same (rounded) geometry as at the origin, not float32 noise."""
    s = sf.sphere(64, 32, R=1.0)
    offset = np.array([1.0e4, -2.5e3, 7.0e3])
    far32 = (s.vertices + offset).astype(np.float32)
    same_geometry = far32.astype(np.float64) - offset  # exact in float64
    far = vertex_curvature(far32, s.faces)
    near = vertex_curvature(same_geometry, s.faces)
    assert np.abs(far.H - near.H).max() < 1e-9 * np.abs(near.H).max()
    assert np.abs(far.K - near.K).max() < 1e-9 * np.abs(near.K).max()
    # and the result is usable (float32 rounding at 10 km is ~1 mm on a 1 m sphere)
    assert np.median(np.abs(far.H - 1)) < 0.05
    # a naive float32 evaluation would not even be finite-sane; we never do that
    assert far.valid.all()


@pytest.mark.parametrize("scale", [1e-3, 1e3])
def test_curvature_scales_inversely(scale):
    t = sf.torus(48, 24)
    res = vertex_curvature(t.vertices, t.faces)
    sc = vertex_curvature(t.vertices * scale, t.faces)
    assert np.allclose(sc.H, res.H / scale, rtol=1e-9, atol=1e-12 / scale)
    assert np.allclose(sc.K, res.K / scale**2, rtol=1e-9, atol=1e-12 / scale**2)


def test_degenerate_and_needle_triangles_are_skipped():
    s = sf.sphere(32, 16)
    n = len(s.vertices)
    extra_v = np.vstack([s.vertices, s.vertices[0] + [0, 0, 1e-3]])
    bad = np.array([[0, 0, 1], [0, 1, 2 if False else 1], [3, 4, 3]])  # repeated indices
    collinear = np.array([[0, n, 0]])  # two distinct points, one repeated -> zero area
    res = vertex_curvature(extra_v, np.vstack([s.faces, bad, collinear]))
    ref = vertex_curvature(s.vertices, s.faces)
    assert res.dropped_faces == 4
    assert np.allclose(res.H[:n], ref.H) and np.allclose(res.K[:n], ref.K)
    assert not res.valid[n] and res.H[n] == 0  # the extra vertex is used by no kept face
    # needle triangles: a fan of slivers still gives finite, sane values
    cap = sf.sphere(400, 8, R=1.0)
    res = vertex_curvature(cap.vertices, cap.faces)
    assert np.isfinite(res.H).all() and np.abs(res.H[res.valid] - 1).max() < 0.05


def test_unreferenced_vertices_duplicates_and_cancelling_normals():
    t = sf.torus(32, 16)
    n = len(t.vertices)
    v = np.vstack([t.vertices, [[5.0, 5.0, 5.0], [6.0, 6.0, 6.0]]])  # two unused vertices
    doubled = np.vstack([t.faces, t.faces[:, ::-1]])  # double-sided copy of every face
    res = vertex_curvature(v, doubled)
    ref = vertex_curvature(t.vertices, t.faces)
    assert np.isfinite(res.H).all() and np.isfinite(res.K).all()
    assert not res.valid[n:].any() and (res.H[n:] == 0).all()
    assert res.dropped_faces == len(t.faces)
    assert np.allclose(res.H[:n], ref.H) and np.allclose(res.K[:n], ref.K)
    # normals that cancel to zero: a vertex given a zero normal is masked, its neighbours finite
    normals = t.normals.copy()
    normals[5] = 0.0
    res = vertex_curvature(t.vertices, t.faces, normals=normals)
    assert not res.valid[5] and np.isfinite(res.H).all()
    # a sheet folded back onto itself: opposite faces sharing vertices cancel the normal
    sheet_v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0]])
    sheet_f = np.array([[0, 1, 2], [2, 1, 3], [0, 2, 1 + 0], [1, 2, 3]])
    res = vertex_curvature(sheet_v, sheet_f[[0, 1, 3]])
    assert np.isfinite(res.H).all()


def test_bad_input_raises_a_clear_error():
    s = sf.sphere(8, 4)
    v = s.vertices.copy()
    v[3, 1] = np.nan
    with pytest.raises(MeshError, match="NaN"):
        vertex_curvature(v, s.faces)
    with pytest.raises(MeshError, match="no vertices"):
        vertex_curvature(np.zeros((0, 3)), np.zeros((0, 3), int))
    with pytest.raises(MeshError, match="no faces"):
        vertex_curvature(s.vertices, np.zeros((0, 3), int))
    with pytest.raises(MeshError, match="outside"):
        vertex_curvature(s.vertices, np.array([[0, 1, 10_000]]))
    assert issubclass(MeshError, ValueError)


def test_dini_coarse_mesh_of_the_paper():
    d = sf.dini(32, 32)
    res = vertex_curvature(d.vertices, d.faces)
    inner = ~d.boundary
    k_true = -1 / (1 + 0.2**2)
    assert np.abs(d.K - k_true).max() < 1e-9  # the truth is pseudospherical
    rel = np.abs(res.K[inner] - k_true) / abs(k_true)
    assert np.median(rel) < 0.05


# --- the fast per-vertex path, principal directions and scale (issue 16) ---------------------


def test_fast_face_kernel_equals_the_reference_coefficients():
    """The unnormalised, shared-cross-product form used per vertex is the same algebra."""
    from caustic_addon.core.curvature import face_curvature

    rng = np.random.default_rng(3)
    for m in (sf.torus(24, 12), sf.dini(16, 16)):
        v = m.vertices + 1e-3 * rng.normal(size=m.vertices.shape)  # no symmetry to lean on
        n, _ = vertex_normals(v, m.faces)
        a, b, c, _ = face_coefficients(v[m.faces], n[m.faces])
        h, k, valid, _ = face_curvature(v, m.faces, n)
        assert valid.all()
        assert np.abs(h - 0.5 * b / c).max() <= 1e-11 * np.abs(h).max()
        assert np.abs(k - a / c).max() <= 1e-11 * np.abs(k).max()


def test_principal_curvatures_and_directions_on_a_torus():
    from caustic_addon.core.curvature import principal_curvatures, principal_directions

    t = sf.torus(96, 48, R=1.0, r=0.4)
    res = vertex_curvature(t.vertices, t.faces)
    k1, k2 = principal_curvatures(res.H, res.K)
    assert (k1 >= k2).all()
    # around the tube the curvature is 1/r everywhere, the largest; the other follows cos v
    assert np.median(np.abs(k1 - 2.5)) < 2e-3
    d1, d2 = principal_directions(t.vertices, t.faces, res)
    phi = np.arctan2(t.vertices[:, 1], t.vertices[:, 0])
    along_ring = np.stack([-np.sin(phi), np.cos(phi), 0 * phi], axis=1)
    assert np.percentile(np.abs(np.einsum("ij,ij->i", d1, along_ring)), 95) < 5e-3
    assert np.percentile(np.abs(np.einsum("ij,ij->i", d2, along_ring)), 5) > 0.9999
    # unit, tangent, and d2 = n x d1
    assert np.allclose(np.linalg.norm(d1, axis=1), 1.0)
    assert np.abs(np.einsum("ij,ij->i", d1, res.normals)).max() < 1e-12
    assert np.allclose(d2, np.cross(res.normals, d1))


def test_principal_curvatures_of_an_umbilic_are_equal():
    from caustic_addon.core.curvature import principal_curvatures

    k1, k2 = principal_curvatures(np.array([1.0, 0.5]), np.array([1.0 + 1e-15, -0.75]))
    assert k1[0] == k2[0] == 1.0  # H^2 - K slightly negative by rounding: no NaN
    assert np.allclose([k1[1], k2[1]], [1.5, -0.5])


def _noisy(mesh, amplitude, seed=0):
    rng = np.random.default_rng(seed)
    return mesh.vertices + mesh.normals * rng.normal(0.0, amplitude, (len(mesh.vertices), 1))


def test_radius_removes_noise_and_keeps_the_shape():
    s = sf.sphere(128, 64, R=1.0)
    edge = 2 * np.pi / 128
    noisy = _noisy(s, 0.1 * edge)
    raw = vertex_curvature(noisy, s.faces)
    scaled = vertex_curvature(noisy, s.faces, radius=8 * edge)
    err_raw = np.median(np.abs(raw.H - 1.0))
    err_scaled = np.median(np.abs(scaled.H - 1.0))
    assert err_raw > 0.3  # the noise really dominates at radius 0
    assert err_scaled < 0.05 * err_raw, (err_raw, err_scaled)
    assert np.median(np.abs(scaled.K - 1.0)) < 0.1
    # on the clean sphere a radius changes little (averaged normals stay radial) but at the
    # poles' needle fans, where the Laplacian is poor (3.6% on the first ring, 10% at the pole)
    clean = vertex_curvature(s.vertices, s.faces, radius=8 * edge)
    away = np.abs(s.vertices[:, 2]) < 0.95
    assert np.median(np.abs(clean.H - 1.0)) < 1e-3
    assert np.abs(clean.H[away] - 1.0).max() < 3e-3
    assert clean.radius == 8 * edge


def test_radius_zero_is_todays_estimate_and_bad_radii_are_refused():
    t = sf.torus(32, 16)
    a = vertex_curvature(t.vertices, t.faces)
    b = vertex_curvature(t.vertices, t.faces, radius=0.0)
    assert (a.H == b.H).all() and (a.K == b.K).all()
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="radius"):
            vertex_curvature(t.vertices, t.faces, radius=bad)


def test_smoothing_follows_the_surface_not_euclidean_balls():
    """Two sheets 1/100 apart with opposite normals (a thin wing): averaging over the surface
    keeps each side's normal; a Euclidean ball of the same radius would cancel them."""
    from caustic_addon.core.curvature import smooth_normals

    p = sf.plane(24, 24, size=1.0)
    n = len(p.vertices)
    top = p.vertices + [0, 0, 0.005]
    bottom = p.vertices - [0, 0, 0.005]
    v = np.vstack([top, bottom])
    f = np.vstack([p.faces, p.faces[:, ::-1] + n])
    nrm, valid = smooth_normals(v, f, radius=0.2)
    assert valid.all()
    assert np.allclose(nrm[:n], [0, 0, 1], atol=1e-9)
    assert np.allclose(nrm[n:], [0, 0, -1], atol=1e-9)

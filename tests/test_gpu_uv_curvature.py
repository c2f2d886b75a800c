"""UV-space curvature bake on both hosts against the analytic truth of parametric meshes."""

from __future__ import annotations

import numpy as np
import pytest
from gpu_hosts import HOST_NAMES, host_or_skip, make_host

from caustic_addon.core import surfaces as S
from caustic_addon.gpu.passes.uv_curvature import bake_uv_curvature


@pytest.fixture(scope="module", params=HOST_NAMES)
def host(request):
    return host_or_skip(request.param)


def corner_uv(m):
    """Per-corner UVs of a welded periodic mesh: seam corners get 1 instead of 0."""
    cuv = m.uv[m.faces].copy()
    for a in (0, 1):
        span = cuv[..., a].max(1) - cuv[..., a].min(1)
        fix = (span > 0.5)[:, None] & (cuv[..., a] < 0.5)
        cuv[..., a][fix] += 1.0
    return cuv


def texel_params(n):
    return (np.arange(n) + 0.5) / n


def test_plane_is_exactly_zero(host):
    m = S.plane(8, 8)
    r = bake_uv_curvature(host, m.vertices + [1e4, -2e4, 5e3], m.normals, m.uv, m.faces, size=64, margin=4)
    assert r.coverage.mean() > 0.99
    assert np.all(r.H == 0) and np.all(r.K == 0)


def _torus_truth(n, R=1.0, r=0.4):
    v = texel_params(n) * 2 * np.pi
    H = (R + 2 * r * np.cos(v)) / (2 * r * (R + r * np.cos(v)))
    K = np.cos(v) / (r * (R + r * np.cos(v)))
    return np.broadcast_to(H[:, None], (n, n)), np.broadcast_to(K[:, None], (n, n))


def test_torus_inside_and_at_seams(host):
    # One texel per mesh edge or so. Inside one flat triangle the interpolated normals give a
    # first-order estimate (error ~ edge * |grad K|, 0.2 in K for a 64x32 torus at 512^2);
    # triplets that straddle neighbouring triangles average that away.
    n = 256
    m = S.torus(128, 64)
    r = bake_uv_curvature(host, m.vertices, m.normals, corner_uv(m), m.faces, size=n, margin=0)
    Ht, Kt = _torus_truth(n)
    assert r.coverage.all()  # a closed torus covers its whole UV square
    seam = np.zeros((n, n), bool)
    seam[:2] = seam[-2:] = True
    seam[:, :2] = seam[:, -2:] = True
    eh, ek = np.abs(r.H - Ht), np.abs(r.K - Kt)
    # measured on llvmpipe: inside H 0.0014 / 0.0020, K 0.0021 / 0.0037 (median / p95);
    # seams H 0.0018 / 0.0075, K 0.0036 / 0.038 (one-sided triplets); |K| reaches 4.2
    for mask, h_med, h95, k_med, k95 in (
        (~seam, 0.003, 0.004, 0.004, 0.006),
        (seam, 0.004, 0.012, 0.008, 0.06),
    ):
        assert np.median(eh[mask]) < h_med and np.percentile(eh[mask], 95) < h95
        assert np.median(ek[mask]) < k_med and np.percentile(ek[mask], 95) < k95
    # texels on the seam use one-sided triplets: fewer than four
    assert r.triplets[~seam].min() == 4 and r.triplets[seam].min() >= 1


def test_sphere_away_from_poles(host):
    n = 256
    m = S.sphere(64, 32)
    r = bake_uv_curvature(host, m.vertices, m.normals, corner_uv(m), m.faces, size=n, margin=0)
    rows = (texel_params(n) > 0.1) & (texel_params(n) < 0.9)
    cov = r.coverage[rows] > 0
    assert cov.all()
    h, k = r.H[rows][cov], r.K[rows][cov]
    assert abs(np.median(h) - 1) < 3e-3 and np.percentile(np.abs(h - 1), 95) < 5e-3
    assert abs(np.median(k) - 1) < 6e-3 and np.percentile(np.abs(k - 1), 95) < 1e-2


def test_mirrored_and_stretched_uvs(host):
    """The result follows the surface, not the UV layout: mirrored and squashed UVs agree."""
    m = S.cylinder(64, 8, R=1.0, height=2.0)
    cuv = corner_uv(m)
    base = bake_uv_curvature(host, m.vertices, m.normals, cuv, m.faces, size=128, margin=0)
    mirrored = cuv.copy()
    mirrored[..., 0] = 1 - mirrored[..., 0]
    squashed = cuv.copy()
    squashed[..., 1] *= 0.5
    a = bake_uv_curvature(host, m.vertices, m.normals, mirrored, m.faces, size=128, margin=0)
    b = bake_uv_curvature(host, m.vertices, m.normals, squashed, m.faces, size=128, margin=0)
    inside = base.triplets == 4
    for r in (base, a, b):
        cov = r.triplets == 4
        assert abs(np.median(r.H[cov]) - 0.5) < 1e-3
        assert np.percentile(np.abs(r.K[cov]), 95) < 1e-3
    assert np.allclose(a.H[:, ::-1][inside], base.H[inside], atol=2e-4)
    assert b.coverage[64:].sum() == 0  # squashed into v < 0.5


def test_islands_touching_in_uv_do_not_mix(host):
    """Two planes 1 m apart whose UV islands share an edge: no triplet straddles them."""
    m = S.plane(4, 4)
    v2 = m.vertices + [0, 0, 1.0]
    uv1 = m.uv * [0.5, 1.0]
    uv2 = m.uv * [0.5, 1.0] + [0.5, 0.0]
    verts = np.concatenate([m.vertices, v2])
    normals = np.concatenate([m.normals, m.normals])
    faces = np.concatenate([m.faces, m.faces + len(m.vertices)])
    r = bake_uv_curvature(host, verts, normals, np.concatenate([uv1, uv2]), faces, size=64, margin=0)
    assert r.coverage.mean() > 0.99
    assert np.all(r.H == 0) and np.all(r.K == 0)
    # without the continuity test the triplets at the shared edge would see a 1 m step
    assert r.triplets[:, 31:33].max() < 4


def test_margin_dilates_without_touching_coverage(host):
    m = S.cylinder(32, 4)
    cuv = corner_uv(m) * 0.5 + 0.25  # island in the middle, empty border
    r0 = bake_uv_curvature(host, m.vertices, m.normals, cuv, m.faces, size=64, margin=0)
    r = bake_uv_curvature(host, m.vertices, m.normals, cuv, m.faces, size=64, margin=5)
    assert np.array_equal(r.coverage, r0.coverage)
    own = r0.coverage > 0
    assert np.array_equal(r.H[own], r0.H[own])
    ring = r.filled & ~own
    assert ring.any() and not r.filled[0].any()  # 5 px margin does not reach the border
    # the margin repeats the island's border values (means of neighbours), nothing new
    assert r.H[ring].min() >= r0.H[own].min() and r.H[ring].max() <= r0.H[own].max()
    assert np.abs(r.H[ring] - 0.5).max() < 0.01


def test_bad_input():
    h = host_or_skip("moderngl")
    m = S.plane(2, 2)
    with pytest.raises(ValueError, match="no faces"):
        bake_uv_curvature(h, m.vertices, m.normals, m.uv, np.zeros((0, 3), int), size=8)
    with pytest.raises(ValueError, match="UVs of shape"):
        bake_uv_curvature(h, m.vertices, m.normals, m.uv[:3], m.faces, size=8)
    bad = m.vertices.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        bake_uv_curvature(h, bad, m.normals, m.uv, m.faces, size=8)


def test_hosts_agree_on_bake():
    hs = [make_host(n) for n in HOST_NAMES]
    if any(isinstance(h, str) for h in hs):
        pytest.skip("needs both hosts")
    m = S.torus(48, 24)
    a, b = (
        bake_uv_curvature(h, m.vertices, m.normals, corner_uv(m), m.faces, size=128, margin=4) for h in hs
    )
    assert np.array_equal(a.coverage, b.coverage)
    assert np.array_equal(a.triplets, b.triplets)
    eps = np.finfo(np.float32).eps
    for x, y in ((a.H, b.H), (a.K, b.K)):
        same = x == y
        assert same.mean() > 0.99
        assert np.all(np.abs(x - y) <= 8 * eps * np.maximum(np.abs(x), np.abs(y)))

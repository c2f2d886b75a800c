"""UV-space curvature bakes on both hosts against the analytic truth of parametric meshes.

The per-texel triplet estimate (``method="texel"``) is tested as before; the default bake
interpolates the per-vertex curvature, the selected-to-active bake casts rays against a BVH in
the shader, and both share the jump-flood margin.
"""

from __future__ import annotations

import numpy as np
import pytest
from gpu_hosts import HOST_NAMES, host_or_skip, make_host

from caustic_addon.core import surfaces as S
from caustic_addon.gpu.passes import uv_curvature as U
from caustic_addon.gpu.passes.uv_curvature import bake_selected_to_active, bake_uv_curvature

TEXEL = {"method": "texel"}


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
    r = bake_uv_curvature(host, m.vertices, m.normals, corner_uv(m), m.faces, size=n, margin=0, **TEXEL)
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
    r = bake_uv_curvature(host, m.vertices, m.normals, corner_uv(m), m.faces, size=n, margin=0, **TEXEL)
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
    base = bake_uv_curvature(host, m.vertices, m.normals, cuv, m.faces, size=128, margin=0, **TEXEL)
    mirrored = cuv.copy()
    mirrored[..., 0] = 1 - mirrored[..., 0]
    squashed = cuv.copy()
    squashed[..., 1] *= 0.5
    a = bake_uv_curvature(host, m.vertices, m.normals, mirrored, m.faces, size=128, margin=0, **TEXEL)
    b = bake_uv_curvature(host, m.vertices, m.normals, squashed, m.faces, size=128, margin=0, **TEXEL)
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
    r = bake_uv_curvature(host, verts, normals, np.concatenate([uv1, uv2]), faces, size=64, margin=0, **TEXEL)
    assert r.coverage.mean() > 0.99
    assert np.all(r.H == 0) and np.all(r.K == 0)
    # without the continuity test the triplets at the shared edge would see a 1 m step
    assert r.triplets[:, 31:33].max() < 4


def test_margin_dilates_without_touching_coverage(host):
    m = S.cylinder(32, 4)
    cuv = corner_uv(m) * 0.5 + 0.25  # island in the middle, empty border
    r0 = bake_uv_curvature(host, m.vertices, m.normals, cuv, m.faces, size=64, margin=0, **TEXEL)
    r = bake_uv_curvature(host, m.vertices, m.normals, cuv, m.faces, size=64, margin=5, **TEXEL)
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
        bake_uv_curvature(h, m.vertices, m.normals, corner_uv(m), m.faces, size=128, margin=4, **TEXEL)
        for h in hs
    )
    assert np.array_equal(a.coverage, b.coverage)
    assert np.array_equal(a.triplets, b.triplets)
    eps = np.finfo(np.float32).eps
    for x, y in ((a.H, b.H), (a.K, b.K)):
        same = x == y
        assert same.mean() > 0.99
        assert np.all(np.abs(x - y) <= 8 * eps * np.maximum(np.abs(x), np.abs(y)))


# --- interpolated per-vertex curvature (the default), jump-flood margin, selected to active ---


def _torus_errors(host, quads, n, method):
    m = S.torus(2 * quads, quads)
    r = bake_uv_curvature(host, m.vertices, m.normals, corner_uv(m), m.faces, size=n, margin=0, method=method)
    Ht, Kt = _torus_truth(n)
    cov = r.coverage > 0
    assert cov.all()
    eh = np.abs(r.H - Ht)[cov] / np.abs(Ht).max()
    ek = np.abs(r.K - Kt)[cov] / np.abs(Kt).max()
    return np.median(eh), np.median(ek)


def test_vertex_bake_is_second_order_inside_triangles(host):
    """One mesh, finer textures: the texel triplets converge to each triangle's own (first-order)
    value, the interpolated vertex curvature stays at the interpolant's error.
    Measured on llvmpipe (torus 128x64): texel H 8.5e-4 at 256^2, 3.7e-3 at 1024^2; vertex H
    5.0e-4 at both; K 5.1e-4 -> 7.1e-3 against 6.5e-4 -> 6.8e-4."""
    v256, v1024 = _torus_errors(host, 64, 256, "vertex"), _torus_errors(host, 64, 1024, "vertex")
    t1024 = _torus_errors(host, 64, 1024, "texel")
    assert v1024[0] < 6e-4 and v1024[1] < 8e-4
    assert v1024[0] < 1.05 * v256[0] and v1024[1] < 1.1 * v256[1]
    assert t1024[0] > 3 * v1024[0] and t1024[1] > 5 * v1024[1]
    # and with the mesh: order 2 (texel size tied to the edge length)
    coarse = _torus_errors(host, 32, 128, "vertex")
    order = np.log2(np.array(coarse) / np.array(v256))
    assert (order > 1.8).all(), order


def test_vertex_bake_plane_is_exactly_zero_and_seams_are_seamless(host):
    p = S.plane(8, 8)
    r = bake_uv_curvature(host, p.vertices + [1e4, -2e4, 5e3], p.normals, p.uv, p.faces, size=64, margin=4)
    assert np.all(r.H == 0) and np.all(r.K == 0) and np.all(r.k1 == 0)
    # sphere with a seam: the welded vertices give both sides of the seam the same value
    s = S.sphere(64, 32)
    r = bake_uv_curvature(host, s.vertices, s.normals, corner_uv(s), s.faces, size=256, margin=0)
    assert np.abs(r.H[r.coverage > 0] - 1).max() < 1e-4
    assert np.abs(r.K[r.coverage > 0] - 1).max() < 2e-4


def test_vertex_bake_principal_curvatures_and_directions(host):
    t = S.torus(96, 48)
    r = bake_uv_curvature(
        host,
        t.vertices,
        t.normals,
        corner_uv(t),
        t.faces,
        size=128,
        margin=0,
        outputs=("k1", "k2", "d1", "d2"),
    )
    cov = r.coverage > 0
    assert np.median(np.abs(r.k1[cov] - 2.5)) < 3e-3  # 1/r around the tube
    assert np.allclose(r.k1 + r.k2, 2 * r.H, atol=1e-5)
    # d1 runs around the tube (along v, the texture's rows): no component along the ring
    u = (np.arange(128) + 0.5) / 128 * 2 * np.pi
    ring = np.stack([-np.sin(u), np.cos(u), 0 * u], axis=-1)[None, :, :]
    along = np.abs(np.einsum("ijk,ijk->ij", r.d1, np.broadcast_to(ring, r.d1.shape)))
    assert np.percentile(along[cov], 95) < 2e-2
    assert np.percentile(np.abs(np.linalg.norm(r.d2[cov], axis=-1) - 1), 50) < 1e-3


def test_vertex_bake_radius_flattens_noise(host):
    """A scanned-like sphere (noise of 5% of an edge along the normals): at radius 0 the map is
    noise, at a radius of a few edges it is the sphere again."""
    s = S.sphere(128, 64)
    rng = np.random.default_rng(1)
    noisy = s.vertices + s.normals * rng.normal(0, 0.005, (len(s.vertices), 1))
    nrm = _mesh_normals(noisy, s.faces)  # what Blender's glue hands over: the mesh's own normals
    raw, scaled = (
        bake_uv_curvature(host, noisy, nrm, corner_uv(s), s.faces, size=128, margin=0, radius=r)
        for r in (0, 0.3)
    )
    cov = raw.coverage > 0
    e_raw, e_scaled = (np.median(np.abs(r.H[cov] - 1)) for r in (raw, scaled))
    assert e_raw > 0.3 and e_scaled < 0.1 * e_raw, (e_raw, e_scaled)


def _mesh_normals(v, f):
    from caustic_addon.core.curvature import vertex_normals

    return vertex_normals(v, f)[0]


def test_jump_flood_margin_copies_the_nearest_texel(host):
    """Random values on scattered texels: every texel within the margin gets the value of a
    covered texel at the least distance (brute force), every texel beyond it stays empty."""
    n, margin = 48, 6
    rng = np.random.default_rng(5)
    img = np.zeros((n, n, 4), np.float32)
    seeds = rng.random((n, n)) < 0.01
    seeds[20:24, 10:30] = True  # and a block
    img[seeds, 0] = rng.random(seeds.sum())
    img[seeds, 3] = 1.0
    g = U._Gpu(host)
    try:
        src = g.texture(n, n, img)
        out = host.read_texture(U._margin(g, [src], n, n, margin)[0])
    finally:
        g.release()
    ys, xs = np.nonzero(seeds)
    yy, xx = np.mgrid[0:n, 0:n]
    d2 = (yy[..., None] - ys) ** 2 + (xx[..., None] - xs) ** 2  # (n, n, seeds)
    best = d2.min(-1)
    near = best <= margin**2
    assert np.array_equal(out[..., 3] > 0, near)
    assert np.array_equal(out[..., 3] == 1.0, seeds)
    vals = img[ys, xs, 0]
    ok = np.zeros((n, n), bool)
    for i in range(len(ys)):
        ok |= (d2[..., i] == best) & (out[..., 0] == vals[i])
    assert ok[near].all()  # a nearest seed's value, exactly (ties: any of them)
    assert U.jfa_steps(16) == [16, 8, 4, 2, 1, 1] and U.jfa_steps(0) == []


def test_gpu_ray_cast_equals_brute_force(host):
    from caustic_addon.core import bvh

    m = S.torus(48, 24)
    rng = np.random.default_rng(0)
    o = rng.uniform(-1.6, 1.6, (3000, 3))
    d = rng.normal(size=(3000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    hit, val = U.gpu_ray_cast(host, m.vertices, m.faces, m.vertices, o, d, 1.5)
    face, t, _u, _v = bvh.brute_force_ray_cast(m.vertices, m.faces, o, d, 1.5)
    assert 0.1 < hit.mean() < 0.5
    assert np.array_equal(hit, face >= 0)
    point = o + d * t[:, None]  # the values are the positions: their mix is the hit point
    assert np.abs(val[hit] - point[hit]).max() < 1e-5
    # and the numpy traversal the shader follows agrees with brute force too
    tree = bvh.build_bvh(m.vertices, m.faces)
    ref = bvh.ray_cast(tree, m.vertices, m.faces, o[:200], d[:200], 1.5)
    assert np.array_equal(ref[0], face[:200])


def _torus_s2a(host, **kw):
    low, high = S.torus(24, 12), S.torus(256, 128)
    return bake_selected_to_active(
        host, low.vertices, low.normals, corner_uv(low), low.faces, high.vertices, high.faces, **kw
    )


def test_selected_to_active_bakes_the_high_poly_curvature(host):
    """A 24x12 torus takes the curvature of a 256x128 one: near the high-poly's own accuracy,
    far better than the low-poly's own bake."""
    n = 128
    r = _torus_s2a(host, size=n, margin=2, extrusion=0.05)
    low = S.torus(24, 12)
    own = bake_uv_curvature(host, low.vertices, low.normals, corner_uv(low), low.faces, size=n, margin=0)
    Ht, Kt = _torus_truth(n)
    assert r.stats["hit_fraction"] > 0.999
    cov = (r.coverage > 0) & (own.coverage > 0)
    assert cov.mean() > 0.99
    e_s2a = np.median(np.abs(r.H - Ht)[cov]) / np.abs(Ht).max()
    e_own = np.median(np.abs(own.H - Ht)[cov]) / np.abs(Ht).max()
    # the low-poly's texel and the high-poly's hit differ in v by the projection along the
    # low-poly normal: a few thousandths of the tube
    assert e_s2a < 1e-2 and e_s2a < 0.2 * e_own, (e_s2a, e_own)


def test_selected_to_active_extrusion_ray_distance_and_cage(host):
    """Blender's rules: rays start at the target pushed out by the extrusion and run inward at
    most the max ray distance; a cage replaces the extrusion."""
    src = S.sphere(64, 32, R=1.0)
    tgt = S.sphere(16, 8, R=0.9)  # inside the source: an inward ray from it misses nearby
    args = (tgt.vertices, tgt.normals, corner_uv(tgt), tgt.faces, src.vertices, src.faces)
    kw = dict(size=64, margin=0)
    miss = bake_selected_to_active(host, *args, max_ray_distance=0.5, **kw)
    assert miss.covered.mean() > 0.8 and miss.coverage.sum() == 0
    hit = bake_selected_to_active(host, *args, extrusion=0.2, max_ray_distance=0.5, **kw)
    assert hit.stats["hit_fraction"] > 0.999
    assert np.abs(hit.H[hit.coverage > 0] - 1).max() < 1e-3
    short = bake_selected_to_active(host, *args, extrusion=0.2, max_ray_distance=0.05, **kw)
    assert short.coverage.sum() == 0  # the source is 0.1 to 0.2 away from the pushed-out start
    cage = tgt.vertices * 1.3
    caged = bake_selected_to_active(host, *args, cage_vertices=cage, max_ray_distance=0.4, **kw)
    assert caged.stats["hit_fraction"] > 0.999
    with pytest.raises(ValueError, match="cage"):
        bake_selected_to_active(host, *args, cage_vertices=cage[:5], **kw)
    with pytest.raises(ValueError, match="positive"):
        bake_selected_to_active(host, *args, extrusion=-1.0, **kw)


def test_selected_to_active_margin_and_directions(host):
    r = _torus_s2a(host, size=64, margin=3, extrusion=0.05, outputs=("H", "K", "d1", "d2"))
    assert r.d1 is not None and r.d2.shape == (64, 64, 3)
    hit = r.coverage > 0
    assert np.percentile(np.abs(np.linalg.norm(r.d1[hit], axis=-1) - 1), 50) < 1e-3


def test_hosts_agree_on_the_new_bakes():
    hs = [make_host(n) for n in HOST_NAMES]
    if any(isinstance(h, str) for h in hs):
        pytest.skip("needs both hosts")
    m = S.torus(48, 24)
    a, b = (
        bake_uv_curvature(h, m.vertices, m.normals, corner_uv(m), m.faces, size=128, margin=4) for h in hs
    )
    assert np.array_equal(a.filled, b.filled) and np.array_equal(a.coverage, b.coverage)
    assert np.abs(a.H - b.H).max() <= 1e-5 * np.abs(a.H).max()
    c, d = (_torus_s2a(h, size=64, margin=2, extrusion=0.05) for h in hs)
    assert np.array_equal(c.coverage, d.coverage)
    assert np.abs(c.H - d.H).max() <= 1e-5 * np.abs(c.H).max()


@pytest.mark.parametrize("directions", [False, True])
@pytest.mark.parametrize("case", ["box", "torus"])
def test_banded_margin_equals_the_full_screen_margin(host, monkeypatch, case, directions):
    """Flooding only the tiles near the UV islands' border edges gives every texel the
    full-screen jump flood gives it: box-projected charts (many islands, overlaps) and a torus's
    parameter UVs (seams, the UV square's edges); without directions the values are carried
    along the flood, with them (eight targets) looked up through the seeds."""
    from caustic_addon.bench.gpu_uv import box_projection_uv

    monkeypatch.setattr(U, "BAND_TILE", 8)
    monkeypatch.setattr(U, "BAND_MAX_FRACTION", 1.0)
    monkeypatch.setattr(U, "BAND_MIN_TEXELS_PER_FACE", 0)
    if case == "box":
        m = S.sphere(24, 12)
        cuv = box_projection_uv(m.vertices, m.faces)
    else:
        m = S.torus(24, 12)
        cuv = corner_uv(m) * 0.6 + 0.2
    n, margin = 160, 6
    active = U.margin_band(cuv, m.faces, n, n, margin)
    assert 0.05 < active.mean() < 0.9  # the band is a part of the texture, not all of it
    outputs = ("H", "K", "k1", "k2") + (("d1", "d2") if directions else ())
    kw = {"size": n, "margin": margin, "outputs": outputs}
    full = bake_uv_curvature(host, m.vertices, m.normals, cuv, m.faces, band=False, **kw)
    band = bake_uv_curvature(host, m.vertices, m.normals, cuv, m.faces, band=True, **kw)
    assert (full.filled & (full.coverage == 0)).any()  # there is a margin to compare
    for name in ("H", "K", "k1", "k2", "coverage", "filled") + outputs[4:]:
        assert np.array_equal(getattr(band, name), getattr(full, name)), name


def test_margin_band_border_edges():
    """Edges shared by two faces on opposite sides in UV are inner; an outline, a UV seam
    (same edge, other UVs) and a fold (both faces on one side) are borders."""
    p = S.plane(16, 16)
    uv = p.uv * 0.5 + 0.25  # island [0.25, 0.75]^2 of a 128^2 texture, tiles of 8
    active = U.margin_band(uv[p.faces], p.faces, 128, 128, 2, tile=8, max_fraction=1.0)
    assert active[0].sum() == 0 and active[8, 8] == 0  # far outside, deep inside
    assert active[4, 8] and active[8, 4] and active[11, 8]  # the outline at 32 and 96 texels
    # a fold: flip the right half's v about the middle column of vertices so both halves of the
    # shared column's edges lie on one side
    folded = uv.copy()
    right = p.uv[:, 0] > 0.5 + 1e-9
    folded[right, 0] = 0.5 - (folded[right, 0] - 0.5)
    act2 = U.margin_band(folded[p.faces], p.faces, 128, 128, 2, tile=8, max_fraction=1.0)
    assert act2[8, 8] and not active[8, 8]  # the fold's column (u = 0.5, 64 texels) is a border

"""Every function of glsl/rayspace.glsl against caustic_addon.core.rayspace, on both hosts.

Shared test vectors (random triplets, near-umbilic, umbilic, parabolic, flat, saddle, twisted
(complex) and degenerate normal-ray and general triplets, special coefficients) go in as float32;
each GLSL function runs in a fragment shader writing float32 targets; the result is compared
with numpy float64 run on the *same float32 inputs* (the truth for those inputs) and with numpy
float32.

Tolerances. A float32 result cannot be closer to the truth than the rounding of its own
computation, which is large exactly where the value cancels (A, B, C are differences of products
of differences). So every check is a per-element forward error bound

    |gpu - f64| <= k * eps32 * S,

where S is the first-order error scale of the formula (the same expression with every
difference replaced by a sum of magnitudes, propagated through divisions and square roots;
`_scale_*` below) and k counts roundings: k = 4 for H and K (one division of exact inputs; GLSL
allows 2.5 ulp for a division), 8 for the other short formulas (coefficients, roots: a compiler
may also fuse a*b+c, rounding once less or differently than numpy), 16 for frames and ray
coordinates (three-term dot products after a normalisation by sqrt), 32 for the whole
triplet_coefficients_from_rays chain. On llvmpipe the worst observed error is 1.3 eps*S and most
results are bitwise equal to numpy float32 (run with -s to see the figures); the margin is for
GPUs with faster division. numpy float32 must meet the same bound (so the bound is what float32
arithmetic does, not a licence for the GPU), and the bound must
be tight: its median relative size is asserted small. Root cases (RootKind) must be equal
wherever the float64 decision is not within 1e-3 (relative) of a threshold (at most 3 vectors
are that close). moderngl and Blender's gpu run the same programs: over 99% of the outputs must
be bitwise equal and the rest within 4 ulps of the larger magnitude.
"""

from __future__ import annotations

import numpy as np
import pytest
from gpu_hosts import HOST_NAMES, host_or_skip, make_host

from caustic_addon.core import rayspace as rs
from caustic_addon.gpu.kernel import map_spec, map_texels

EPS = float(np.finfo(np.float32).eps)
TOL32 = rs.default_tolerance(np.float32)


@pytest.fixture(scope="module", params=HOST_NAMES)
def host(request):
    return host_or_skip(request.param)


# --------------------------------------------------------------------------------------------
# shared test vectors (float64, deterministic)
# --------------------------------------------------------------------------------------------


def _rotations(rng, n):
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def _height_triplets(rng, n, k1, k2, twist=0.0):
    """Normal rays of z = (k1 x^2 + k2 y^2) / 2 at (0,0), (h,0), (0,h), placed at random.

    ``twist`` adds a rotational direction field (not normal rays): a complex bundle."""
    h = 10 ** rng.uniform(-2.5, -1, size=n)
    xy = np.zeros((n, 3, 2))
    xy[:, 1, 0] = h
    xy[:, 2, 1] = h
    xy += rng.uniform(-1, 1, size=(n, 1, 2)) * h[:, None, None] * 0.3
    x, y = xy[..., 0], xy[..., 1]
    k1 = np.broadcast_to(k1, (n,))[:, None]
    k2 = np.broadcast_to(k2, (n,))[:, None]
    twist = np.broadcast_to(twist, (n,))[:, None]
    o = np.stack([x, y, (k1 * x * x + k2 * y * y) / 2], -1)
    d = np.stack([-k1 * x - twist * y, -k2 * y + twist * x, np.ones_like(x)], -1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    R = _rotations(rng, n)
    t = rng.uniform(-3, 3, size=(n, 1, 3))
    return np.einsum("nij,nkj->nki", R, o) + t, np.einsum("nij,nkj->nki", R, d)


def _triplet_cases():
    rng = np.random.default_rng(7)
    n = 48
    kk = 10 ** rng.uniform(-1, 1, size=n) * rng.choice([-1, 1], size=n)
    cases = {
        "umbilic": _height_triplets(rng, n, kk, kk),
        "near_umbilic": _height_triplets(rng, n, kk, kk * (1 + 1e-7)),
        "general": _height_triplets(rng, n, kk, kk * rng.uniform(0.2, 0.8, n)),
        "saddle": _height_triplets(rng, n, kk, -kk * rng.uniform(0.2, 5, n)),
        "parabolic": _height_triplets(rng, n, kk, 0.0),
        "flat": _height_triplets(rng, n, 0.0, 0.0),
        "complex": _height_triplets(rng, n, kk, kk, twist=np.abs(kk) * 3),
    }
    o = rng.uniform(-2, 2, size=(n, 3, 3))
    d = rng.normal(size=(n, 3, 3)) * 0.3 + np.array([0.2, -0.1, 1.0])
    cases["random"] = (o, d)
    od, dd = _height_triplets(rng, 8, kk[:8], kk[:8] * 0.5)
    od[:, 1:] = od[:, :1]  # three identical rays: C = 0 exactly
    dd[:, 1:] = dd[:, :1]
    cases["degenerate"] = (od, dd)
    return cases


CASES = _triplet_cases()
ORIGINS = np.concatenate([c[0] for c in CASES.values()]).astype(np.float32)
DIRECTIONS = np.concatenate([c[1] for c in CASES.values()]).astype(np.float32)
CASE_OF = np.concatenate([[k] * len(c[0]) for k, c in CASES.items()])


def _directions():
    rng = np.random.default_rng(3)
    d = rng.normal(size=(300, 3)) * 10 ** rng.uniform(-3, 3, size=(300, 1))
    special = [
        [1, 0, 0],
        [-1, 0, 0],
        [0, 1, 0],
        [0, -1, 0],
        [0, 0, 1],
        [0, 0, -1],
        [0, 0, 0],
        [1e-4, 2e-4, -1],
        [1e-4, -2e-4, 1],
        [0.3, 0.4, -1e-7],
        [0.3, 0.4, 1e-7],
        [0.3, 0.4, 0.0],
        [0.3, 0.4, -0.0],
    ]
    return np.concatenate([d, special]).astype(np.float32)


DIRS = _directions()


def _coefficients():
    a, b, c = rs.triplet_coefficients_from_rays(ORIGINS, DIRECTIONS)
    geo = np.stack([a, b, c], -1).astype(np.float32)
    rng = np.random.default_rng(11)
    rnd = rng.normal(size=(200, 3)) * 10 ** rng.uniform(-4, 4, size=(200, 3))
    special = [
        [0, 0, 1],  # flat
        [0, 0, -3],
        [0, 1, 1],  # parabolic
        [0, -2, 0.5],
        [1, 2, 1],  # exact double root
        [4, -4, 1],
        [1, 2, 1 + 1e-7],  # double within rounding
        [1, 1, 1],  # complex
        [1, 3, 1],  # two roots
        [1, 0, -1],
        [-1, 0, -1],
        [1, 2, 0],  # degenerate
        [0, 0, 0],
        [np.nan, 1, 1],
        [1, np.inf, 1],
        [1, 1, -np.inf],
        [1e-30, 1e-20, 1e-10],
        [1e20, 1e10, 1.0],
    ]
    return np.concatenate([geo, rnd, special]).astype(np.float32)


ABC = _coefficients()

# --------------------------------------------------------------------------------------------
# error scales (float64, first order) and the comparison
# --------------------------------------------------------------------------------------------


def _check(name, gpu, np32, f64, scale, k, tight=1e-3):
    gpu, np32, f64 = (np.asarray(x, np.float64) for x in (gpu, np32, f64))
    scale = np.broadcast_to(np.asarray(scale, np.float64), f64.shape)
    bound = k * EPS * scale
    fin = np.isfinite(f64)
    # non-finite truth: GPU must produce the same inf / nan
    assert np.array_equal(np.isnan(gpu[~fin]), np.isnan(f64[~fin])), f"{name}: nan pattern differs"
    assert np.array_equal(gpu[~fin & ~np.isnan(f64)], f64[~fin & ~np.isnan(f64)]), f"{name}: inf differs"
    with np.errstate(invalid="ignore"):
        err_g = np.abs(gpu - f64)[fin]
        err_n = np.abs(np32 - f64)[fin]
    b = bound[fin]
    bad_n = ~(err_n <= b)  # nan counts as bad
    assert not bad_n.any(), f"{name}: numpy float32 itself exceeds the bound ({bad_n.sum()}); bound too tight"
    bad = ~(err_g <= b)
    if bad.any():
        i = np.flatnonzero(bad)[:5]
        pytest.fail(
            f"{name}: {bad.sum()} of {b.size} GPU values beyond {k} eps * scale: err {err_g[i]} bound {b[i]}"
        )
    big = np.abs(f64[fin]) > 1e-300
    rel = b / np.where(big, np.abs(f64[fin]), 1.0)
    if big.any():
        assert np.median(rel[big]) < tight, f"{name}: bound is loose (median relative {np.median(rel[big])})"
    worst = float(np.max(err_g / np.maximum(b, np.finfo(np.float64).tiny) * k, initial=0))
    worst_np = float(np.max(err_n / np.maximum(b, np.finfo(np.float64).tiny) * k, initial=0))
    same = np.mean((gpu == np32) | (np.isnan(gpu) & np.isnan(np32)))
    print(
        f"{name}: worst error {worst:.2f} eps*S (numpy32 {worst_np:.2f}), bitwise equal to numpy32 {same:.3f}"
    )
    return worst


def _scale_triplet(r0, r1, r2, e0=None, e1=None, e2=None):
    """Error scale of A, B, C from ray coordinates with absolute error scales e (default |r|)."""
    r0, r1, r2 = (np.asarray(x, np.float64) for x in (r0, r1, r2))
    e0 = np.abs(r0) if e0 is None else e0
    e1 = np.abs(r1) if e1 is None else e1
    e2 = np.abs(r2) if e2 is None else e2
    dx, dy = np.abs(r1 - r0), np.abs(r2 - r0)
    ex, ey = e1 + e0, e2 + e0  # absolute error scales of the differences

    def prod(i, j):  # |dx_i dy_j| with first-order error of both factors
        return dx[..., i] * dy[..., j] + ex[..., i] * dy[..., j] + dx[..., i] * ey[..., j]

    def prod2(i, j):  # dy_i dx_j
        return dy[..., i] * dx[..., j] + ey[..., i] * dx[..., j] + dy[..., i] * ex[..., j]

    sa = prod(0, 1) + prod2(0, 1)
    sb = prod(0, 3) + prod2(0, 3) + prod2(2, 1) + prod(2, 1)
    sc = prod(2, 3) + prod2(2, 3)
    return np.stack([sa, sb, sc], -1)


def _scale_raycoords(F, o, ro, rd, e_origin=None):
    """Error scale of [sigma, tau, u, v]; also returns it for use in a chain."""
    F, o, ro, rd = (np.asarray(x, np.float64) for x in (F, o, ro, rd))
    w = ro - o
    ew = np.abs(ro) + np.abs(o) + (0 if e_origin is None else e_origin)
    aF = np.abs(F)
    p = np.einsum("...ij,...j->...i", F, w)
    q = np.einsum("...ij,...j->...i", F, rd)
    ep = np.einsum("...ij,...j->...i", aF, np.abs(w) + ew)
    eq = np.einsum("...ij,...j->...i", aF, np.abs(rd))
    with np.errstate(divide="ignore", invalid="ignore"):
        sig = q[..., :2] / q[..., 2:3]
        es = (eq[..., :2] + np.abs(sig) * eq[..., 2:3]) / np.abs(q[..., 2:3]) + np.abs(sig)
    eu = ep[..., :2] + np.abs(p[..., 2:3]) * es + ep[..., 2:3] * np.abs(sig) + np.abs(p[..., 2:3] * sig)
    return np.concatenate([es, eu], -1)


def _scale_roots(a, b, c):
    a, b, c = (np.asarray(x, np.float64) for x in (a, b, c))
    with np.errstate(all="ignore"):
        delta = b * b - 4 * a * c
        ed = b * b + 4 * np.abs(a * c)
        sd = np.sqrt(np.maximum(delta, 0))
        es = np.where(sd > 0, ed / np.where(sd > 0, 2 * sd, 1), np.sqrt(ed)) + sd
        eq = np.abs(b) + es
        q = np.abs(b) + sd
        return eq, q


# --------------------------------------------------------------------------------------------
# the GPU side: one program per function, cached per host
# --------------------------------------------------------------------------------------------

BODIES = {
    "frame": (
        2,
        4,
        "vec3 fx, fy, fz; rs_frame_from_direction(in0.xyz, fx, fy, fz);"
        " out0.xyz = fx; out1.xyz = fy; out2.xyz = fz;"
        " out3.xyz = rs_frame_matrix(in0.xyz) * in1.xyz;",
    ),
    "to_frame": (5, 1, "out0.xyz = rs_to_frame(in0.xyz, in1.xyz, in2.xyz, in3.xyz, in4.xyz);"),
    "ray_coordinates": (
        6,
        1,
        "out0 = rs_ray_coordinates(in0.xyz, in1.xyz, in2.xyz, in3.xyz, in4.xyz, in5.xyz);",
    ),
    "triplet": (3, 1, "out0.xyz = rs_triplet_coefficients(in0, in1, in2);"),
    "from_rays": (
        6,
        1,
        "out0.xyz = rs_triplet_coefficients_from_rays(in0.xyz, in1.xyz, in2.xyz, in3.xyz, in4.xyz, in5.xyz);",
    ),
    "area": (2, 1, "out0.x = rs_area_at_depth(in0.xyz, in1.x);"),
    "roots": (
        1,
        1,
        "int k; out0.xy = rs_stable_roots(in0.xyz, rs_default_tolerance(), k); out0.z = float(k);",
    ),
    "curvature": (1, 1, "out0.xyz = rs_curvature_from_coefficients(in0.xyz);"),
    "principal": (
        1,
        1,
        "int k; out0.xy = rs_principal_curvatures(in0.xyz, rs_default_tolerance(), k); out0.z = float(k);",
    ),
}
_results: dict = {}


def run(host, fname, *inputs):
    key = (host.name, fname)
    if key not in _results:
        n_in, n_out, body = BODIES[fname]
        assert len(inputs) == n_in
        _results[key] = map_texels(host, map_spec(f"test_{fname}", body, n_in, n_out), inputs)
    return _results[key]


def _frames_inputs():
    rng = np.random.default_rng(5)
    d = rng.normal(size=(300, 3))
    F = rs.frame_from_direction(d.astype(np.float32))
    o = rng.uniform(-5, 5, size=(300, 3)).astype(np.float32)
    ro = (o + rng.uniform(-1, 1, size=(300, 3))).astype(np.float32)
    rd = (F[:, 2] + rng.uniform(-0.5, 0.5, size=(300, 3))).astype(np.float32)  # |q_z| bounded away from 0
    return F, o, ro, rd


FRAMES = _frames_inputs()


# --------------------------------------------------------------------------------------------
# tests
# --------------------------------------------------------------------------------------------


def test_frame_from_direction(host):
    p = np.random.default_rng(1).normal(size=DIRS.shape).astype(np.float32)
    fx, fy, fz, rp = run(host, "frame", DIRS, p)
    R32 = rs.frame_from_direction(DIRS)
    R64 = rs.frame_from_direction(DIRS.astype(np.float64))
    for i, g in enumerate((fx, fy, fz)):
        _check(f"frame row {i}", g[:, :3], R32[:, i], R64[:, i], 1.0, 16)
    ref = np.einsum("nij,nj->ni", R64, p.astype(np.float64))
    ref32 = np.einsum("nij,nj->ni", R32, p)
    _check("frame matrix", rp[:, :3], ref32, ref, np.linalg.norm(p, axis=1, keepdims=True), 16)
    # orthonormal and right-handed on the GPU too
    G = np.stack([fx[:, :3], fy[:, :3], fz[:, :3]], 1).astype(np.float64)
    assert np.abs(G @ G.transpose(0, 2, 1) - np.eye(3)).max() < 16 * EPS
    assert np.abs(np.linalg.det(G) - 1).max() < 16 * EPS
    # the zero direction gives the +z frame, as in numpy
    zero = np.flatnonzero(~DIRS.any(axis=1))[0]
    assert np.array_equal(G[zero], np.eye(3))


def test_to_frame_and_ray_coordinates(host):
    F, o, ro, rd = FRAMES
    (pt,) = run(host, "to_frame", F[:, 0], F[:, 1], F[:, 2], o, ro)
    F64, o64, ro64, rd64 = (x.astype(np.float64) for x in FRAMES)
    s = np.einsum("nij,nj->ni", np.abs(F64), 2 * np.abs(ro64 - o64) + np.abs(ro64) + np.abs(o64))
    _check("to_frame", pt[:, :3], rs.to_frame(F, o, ro), rs.to_frame(F64, o64, ro64), s, 16)
    (rc,) = run(host, "ray_coordinates", F[:, 0], F[:, 1], F[:, 2], o, ro, rd)
    ref = rs.ray_coordinates(F64, o64, ro64, rd64)
    _check("ray_coordinates", rc, rs.ray_coordinates(F, o, ro, rd), ref, _scale_raycoords(F, o, ro, rd), 16)


def _rays_as_coords():
    """Ray coordinates of the shared triplets in their numpy float32 frames (inputs of eq. 7)."""
    o, d = ORIGINS, DIRECTIONS
    dn = d / np.linalg.norm(d, axis=-1, keepdims=True)
    F = rs.frame_from_direction(dn.sum(axis=-2))
    rc = rs.ray_coordinates(F[:, None], o.mean(axis=-2)[:, None], o, d)
    return rc[:, 0], rc[:, 1], rc[:, 2]


def test_triplet_coefficients(host):
    r0, r1, r2 = _rays_as_coords()
    assert r0.dtype == np.float32
    (g,) = run(host, "triplet", r0, r1, r2)
    n32 = np.stack(rs.triplet_coefficients(r0, r1, r2), -1)
    f64 = np.stack(rs.triplet_coefficients(*(r.astype(np.float64) for r in (r0, r1, r2))), -1)
    _check("triplet_coefficients", g[:, :3], n32, f64, _scale_triplet(r0, r1, r2), 8)


def test_triplet_coefficients_from_rays(host):
    o, d = ORIGINS, DIRECTIONS
    (g,) = run(host, "from_rays", o[:, 0], o[:, 1], o[:, 2], d[:, 0], d[:, 1], d[:, 2])
    n32 = np.stack(rs.triplet_coefficients_from_rays(o, d), -1)
    o64, d64 = o.astype(np.float64), d.astype(np.float64)
    f64 = np.stack(rs.triplet_coefficients_from_rays(o64, d64), -1)
    # error chain: frame and centroid (relative eps), ray coordinates, then eq. 7
    dn = d64 / np.linalg.norm(d64, axis=-1, keepdims=True)
    F = rs.frame_from_direction(dn.sum(axis=-2))
    c = o64.mean(axis=-2)
    ec = np.abs(o64).mean(axis=-2)
    e = _scale_raycoords(F[:, None], c[:, None], o64, d64, e_origin=ec[:, None])
    rc = rs.ray_coordinates(F[:, None], c[:, None], o64, d64)
    s = _scale_triplet(rc[:, 0], rc[:, 1], rc[:, 2], e[:, 0], e[:, 1], e[:, 2])
    worst = {}
    for case in CASES:
        m = CASE_OF == case
        if case == "degenerate":
            assert np.array_equal(g[m, :3], np.zeros((m.sum(), 3))), "identical rays must give A = B = C = 0"
            continue
        worst[case] = _check(f"from_rays[{case}]", g[m, :3], n32[m], f64[m], s[m], 32, tight=0.05)
    # plane: A = B = 0 exactly (all normals equal), as numpy
    flat = CASE_OF == "flat"
    assert np.abs(g[flat, :2]).max() <= 32 * EPS * s[flat, :2].max()


def _ambiguous(abc):
    """Triplets whose float64 case decision sits within 1e-3 (relative) of a threshold."""
    a, b, c = (abc[:, i].astype(np.float64) for i in range(3))
    with np.errstate(all="ignore"):
        absc = np.abs(c)
        beta = np.abs(b) / np.sqrt(absc)
        alpha = np.abs(a)
        delta = b * b - 4 * a * c
        r = 1e-3

        def near(x, t):
            return (np.abs(x - t) <= r * np.abs(t)) & (t > 0)

        amb = near(beta, TOL32) | near(alpha, TOL32 * TOL32) | near(alpha, TOL32 * beta)
        amb |= near(np.abs(delta), TOL32 * (b * b + np.abs(4 * a * c)))
    return amb & (absc > 0)


def test_stable_roots(host):
    (g,) = run(host, "roots", ABC)
    l1, l2, k32 = rs.stable_roots(ABC[:, 0], ABC[:, 1], ABC[:, 2])
    a, b, c = (ABC[:, i].astype(np.float64) for i in range(3))
    m1, m2, k64 = rs.stable_roots(a, b, c, tol=TOL32)  # float64 truth, float32's case thresholds
    kind = g[:, 2].astype(int)
    amb = _ambiguous(ABC)
    assert amb.sum() <= 3, f"test vectors too close to thresholds: {ABC[amb]}"
    assert np.array_equal(kind[~amb], k32[~amb]), "RootKind differs from numpy float32"
    assert np.array_equal(k32[~amb], k64[~amb])
    for code in rs.RootKind:
        assert (kind == code).sum() >= 3, f"test vectors lack {code.name}"
    ok = ~amb
    eq, q = _scale_roots(a, b, c)
    with np.errstate(all="ignore"):
        s = np.maximum(eq / np.abs(a) + np.abs(m1), np.abs(m2) * (1 + eq / q)) + np.abs(m1) + np.abs(m2)
    s = np.where(kind == rs.RootKind.DOUBLE_ROOT, np.abs(m1) * 2, s)
    s = np.where(np.isin(kind, (rs.RootKind.PARABOLIC, rs.RootKind.COMPLEX)), np.abs(m1), s)
    s = np.where(np.isfinite(s), s, 0)
    _check("stable_roots lam1", g[ok, 0], l1[ok], m1[ok], s[ok], 8, tight=0.01)
    _check("stable_roots lam2", g[ok, 1], l2[ok], m2[ok], s[ok], 8, tight=0.01)


def test_curvature_from_coefficients(host):
    (g,) = run(host, "curvature", ABC)
    h32, k32, v32 = rs.curvature_from_coefficients(ABC[:, 0], ABC[:, 1], ABC[:, 2])
    h64, k64, v64 = rs.curvature_from_coefficients(*(ABC[:, i].astype(np.float64) for i in range(3)))
    assert np.array_equal(g[:, 2] == 1, v32)
    assert np.array_equal(v32, v64)
    # one division of exact float32 inputs (2c is exact): GLSL allows 2.5 ulp for a division
    _check("H", g[:, 0], h32, h64, np.abs(h64), 4)
    _check("K", g[:, 1], k32, k64, np.abs(k64), 4)
    plane = (ABC[:, 0] == 0) & (ABC[:, 1] == 0) & (ABC[:, 2] != 0)
    assert plane.any() and np.all(g[plane, :2] == 0), "a plane must give H = K = 0 exactly"


def test_principal_curvatures(host):
    (g,) = run(host, "principal", ABC)
    c1, c2, k32 = rs.principal_curvatures(ABC[:, 0], ABC[:, 1], ABC[:, 2])
    a, b, c = (ABC[:, i].astype(np.float64) for i in range(3))
    p1, p2, k64 = rs.principal_curvatures(a, b, c, tol=TOL32)
    amb = _ambiguous(ABC)
    kind = g[:, 2].astype(int)
    assert np.array_equal(kind[~amb], k32[~amb])
    eq, q = _scale_roots(a, b, c)
    with np.errstate(all="ignore"):
        s = np.abs(a) * eq / (q * q) + eq / np.abs(c) + np.abs(p1) + np.abs(p2)
    s = np.where(kind == rs.RootKind.COMPLEX, np.abs(p1), s)
    s = np.where(np.isfinite(s), s, 0)
    ok = ~amb
    _check("k1", g[ok, 0], c1[ok], p1[ok], s[ok], 8, tight=0.01)
    _check("k2", g[ok, 1], c2[ok], p2[ok], s[ok], 8, tight=0.01)


def test_area_at_depth(host):
    lam = np.random.default_rng(2).normal(size=len(ABC)).astype(np.float32) * 3
    fin = np.isfinite(ABC).all(axis=1) & (np.abs(ABC) < 1e8).all(axis=1)
    abc = ABC[fin]
    lam = lam[fin]
    (g,) = run(host, "area", abc, lam[:, None])
    r32 = rs.area_at_depth(abc[:, 0], abc[:, 1], abc[:, 2], lam)
    a, b, c = (abc[:, i].astype(np.float64) for i in range(3))
    L = lam.astype(np.float64)
    r64 = rs.area_at_depth(a, b, c, L)
    s = np.abs(a) * L * L + np.abs(b * L) + np.abs(c)
    _check("area_at_depth", g[:, 0], r32, r64, s, 8, tight=1.0)


def test_hosts_agree():
    """moderngl and Blender's gpu on the same programs and inputs: within float32 rounding."""
    hs = [make_host(n) for n in HOST_NAMES]
    missing = [f"{n}: {h}" for n, h in zip(HOST_NAMES, hs, strict=True) if isinstance(h, str)]
    if missing:
        pytest.skip("needs both hosts; " + "; ".join(missing))
    o, d = ORIGINS, DIRECTIONS
    ins = {
        "from_rays": (o[:, 0], o[:, 1], o[:, 2], d[:, 0], d[:, 1], d[:, 2]),
        "roots": (ABC,),
        "curvature": (ABC,),
        "principal": (ABC,),
    }
    n_equal = n_total = 0
    for fname, args in ins.items():
        (ga,) = run(hs[0], fname, *args)
        (gb,) = run(hs[1], fname, *args)
        same = (ga == gb) | (np.isnan(ga) & np.isnan(gb))
        n_equal += same.sum()
        n_total += same.size
        with np.errstate(invalid="ignore"):
            diff = np.abs(ga.astype(np.float64) - gb)[~same]
        scale = np.maximum(np.abs(ga), np.abs(gb)).astype(np.float64)[~same]
        assert np.all(diff <= 4 * EPS * scale), f"{fname}: hosts differ beyond 4 ulps"
    assert n_equal / n_total > 0.99, f"only {n_equal}/{n_total} bitwise equal"

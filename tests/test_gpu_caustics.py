"""GPU caustic passes (caustic_addon.gpu.passes.caustics) against the numpy bake and analytic truth.

Figures quoted were measured on Mesa llvmpipe (moderngl and Blender 5.0's gpu module alike).
"""

from __future__ import annotations

import numpy as np
import pytest
from gpu_hosts import HOST_NAMES, host_or_skip
from test_caustics import point_light_texel_average, rel_l1

from caustic_addon.bake import bake_caustics
from caustic_addon.core import caustic_scenes as cs
from caustic_addon.core import caustics as cc
from caustic_addon.core import optics
from caustic_addon.core.scene import BakeSettings
from caustic_addon.gpu.host import ShaderSpec
from caustic_addon.gpu.passes.caustics import BOOKS, CausticPasses, bake_caustics_gpu


@pytest.fixture(scope="module", params=HOST_NAMES)
def host(request):
    return host_or_skip(request.param)


@pytest.fixture(scope="module")
def mgl():
    return host_or_skip("moderngl")


_NUMPY = {}

#: |emitted - every other book| / emitted of the GPU bake, whose books count (none closes the
#: others): measured 1.5e-3 at the default 4x4 coverage samples on the ball (the deposit's
#: sampled coverage does not conserve a triangle's flux exactly: 2.7e-4 at 8x8), 8e-4 on the
#: bumpy sphere's layers; 3x the worst. A Fresnel transmittance off by 0.7 shows as ~0.4.
GPU_BALANCE = 5e-3


def gpu_balance(r):
    b = r.extra["books"]
    return float(np.max(np.abs(b["emitted"] - sum(b[k] for k in BOOKS[1:])) / b["emitted"]))


def numpy_bake(kind, rays, size):
    key = (kind, rays, size)
    if key not in _NUMPY:
        _NUMPY[key] = cc.bake_caustics(cs.sphere_scene(kind), BakeSettings(rays=rays, size=size))
    return _NUMPY[key]


OPTICS = ShaderSpec(
    name="caustic_test_optics",
    vertex_source="void main() { gl_Position = vec4(pos, 0.0, 1.0); }\n",
    fragment_source="""
void main()
{
  ivec2 c = ivec2(gl_FragCoord.xy);
  vec4 a = texelFetch(tex_in, c, 0);
  vec3 d = normalize(vec3(a.x, a.y, -1.0));
  vec3 n = vec3(0.0, 0.0, 1.0);
  bool tir;
  vec3 t = op_refract(d, n, a.z, tir);
  out_t = vec4(t, tir ? 1.0 : 0.0);
  out_f = vec4(op_fresnel_dielectric(d, n, a.z), op_reflect(d, n).xy);
}
""",
    vertex_in=(("vec2", "pos"),),
    fragment_out=("out_t", "out_f"),
    samplers=("tex_in",),
    libraries=("optics",),
)


def test_optics_glsl_matches_numpy(host):
    rng = np.random.default_rng(3)
    w = 32
    a = np.zeros((w, w, 4), np.float32)
    a[..., :2] = rng.uniform(-3, 3, (w, w, 2))
    a[..., 2] = rng.uniform(0.5, 2.0, (w, w))  # eta: TIR for eta > 1 at steep angles
    tin = host.texture(w, w, a)
    to, tf = host.texture(w, w), host.texture(w, w)
    fb = host.framebuffer([to, tf])
    prog = host.program(OPTICS)
    quad = host.fullscreen_mesh(prog)
    host.draw(fb, prog, quad, textures={"tex_in": tin})
    t_gpu, f_gpu = host.read(fb, 0), host.read(fb, 1)
    host.release(quad, prog, fb, tf, to, tin)
    d = np.stack([a[..., 0], a[..., 1], -np.ones((w, w), np.float32)], -1).astype(np.float64)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    n = np.broadcast_to([0.0, 0.0, 1.0], d.shape)
    t, tir = optics.refract(d, n, a[..., 2].astype(np.float64))
    r, tt, _ = optics.fresnel_dielectric(d, n, a[..., 2].astype(np.float64))
    assert 0.1 < tir.mean() < 0.9
    assert np.array_equal(t_gpu[..., 3] > 0.5, tir)
    assert np.abs(t_gpu[..., :3] - t).max() < 1e-5
    assert np.abs(f_gpu[..., 0] - r).max() < 1e-5 and np.abs(f_gpu[..., 1] - tt).max() < 1e-5
    assert np.abs(f_gpu[..., 2:4] - optics.reflect(d, n)[..., :2]).max() < 1e-5


# measured GPU at 128^2 rays (64^2 texels, 4x4 samples) vs the numpy bake at 512^2 rays (its
# own error there about 0.1%): point 1.43%, sun 1.43% (the sun's disk edge and the point
# light's focus are where the sampled coverage differs from the exact one; the per-ray paths
# agree to float32, see below). The numpy bake is adaptive since the "any glass" issue: at
# 128^2 rays it is a different approximation (1.1% / 0.7% from its 768^2 bake), so the GPU is
# compared with a converged one.
@pytest.mark.parametrize("kind,bound", [("POINT", 0.015), ("SUN", 0.015)])
def test_gpu_matches_numpy_on_the_sphere(host, kind, bound):
    ref = numpy_bake(kind, 512, 64)
    r = bake_caustics_gpu(cs.sphere_scene(kind), BakeSettings(rays=128, size=64), host)
    assert r.backend == host.name
    err = rel_l1(r.image[..., 1], ref.image[..., 1])
    assert err < bound, err
    # books: same flux toward the glass (silhouette triangles share-counted, not clipped),
    # received within 0.5%, and the GPU's own books balance
    assert abs(r.flux_emitted / ref.flux_emitted - 1) < 2e-3
    assert abs(r.flux_received / ref.flux_received - 1) < 5e-3
    assert gpu_balance(r) < GPU_BALANCE


def test_second_interface_search_is_exact_to_float32(mgl):
    """The depth-map march + exact face hit + mesh walk against embree's exact second hit."""
    for kind in ("POINT", "SUN"):
        sc = cs.sphere_scene(kind).localized()
        n = 64
        p = CausticPasses(mgl, n, 32, 1)
        p.set_scene(sc)
        p.run()
        gpu = p.per_ray()
        p.release()
        gl = cc._prepare_glass(sc.glasses)
        rc = cc._prepare_receiver(sc.receiver)
        fr = cc.fit_light_frame(sc.light, sc.glasses, gl.tracer)
        s, t = cc._grid(fr, n)
        _, _, cpu = cc._Tracer(fr, gl, rc, 1)(s, t)
        assert np.array_equal(cpu["status"], gpu["status"])
        ok = cpu["status"] == cc.OK
        e = np.linalg.norm(cpu["S"][ok] - gpu["S"][ok], axis=1)
        # measured (sphere radius 0.5 m): p99 1e-6 m, max 1.7e-6 (point); the sun's rays near
        # the axis that leave through the bottom pole vertex: 8 of 3096 off by up to 3.3e-4 m.
        # The classic Davis-Wyman iteration errs by 1.6e-3 m median (test below).
        assert np.percentile(e, 99) < 2e-6, np.percentile(e, 99)
        assert (e > 1e-5).sum() <= 10 and e.max() < 1e-3, ((e > 1e-5).sum(), e.max())
        assert np.median(np.linalg.norm(cpu["D"][ok] - gpu["D"][ok], axis=1)) < 1e-6


def test_classic_davis_wyman_search_is_measurably_worse(mgl):
    sc = cs.sphere_scene("SUN")
    ref = numpy_bake("SUN", 128, 64)
    good = bake_caustics_gpu(sc, BakeSettings(rays=128, size=64), mgl)
    classic = bake_caustics_gpu(sc, BakeSettings(rays=128, size=64), mgl, search="classic")
    e_good = rel_l1(good.image[..., 1], ref.image[..., 1])
    e_classic = rel_l1(classic.image[..., 1], ref.image[..., 1])
    assert e_classic > 3 * e_good, (e_classic, e_good)


def test_ior_one_is_the_direct_irradiance(host):
    sc = cs.sphere_scene("POINT", radius=0.5, height=3.0, light_height=4.0, ior=1.0, segments=48, rings=24)
    size = 64
    r = bake_caustics_gpu(sc, BakeSettings(rays=128, size=size), host)
    truth = point_light_texel_average(sc.light.intensity, 4.0, 1.0, size)
    err = rel_l1(r.image[..., 1], truth)
    assert err < 0.01, err
    assert r.flux_lost < 1e-6 * r.flux_emitted
    assert gpu_balance(r) < GPU_BALANCE


def test_deterministic(mgl):
    sc = cs.sphere_scene("POINT")
    a = bake_caustics_gpu(sc, BakeSettings(rays=96, size=48), mgl)
    b = bake_caustics_gpu(sc, BakeSettings(rays=96, size=48), mgl)
    assert np.array_equal(a.image, b.image)


def test_hosts_agree():
    m = host_or_skip("moderngl")
    b = host_or_skip("blender")
    sc = cs.sphere_scene("POINT")
    st = BakeSettings(rays=96, size=48)
    a = bake_caustics_gpu(sc, st, m).image
    c = bake_caustics_gpu(sc, st, b).image
    assert np.abs(a - c).max() <= 1e-5 * np.abs(a).max()


def test_backend_dispatch(mgl):
    sc = cs.sphere_scene(segments=16, rings=8)
    st = BakeSettings(rays=16, size=8)
    assert bake_caustics(sc, st, backend="moderngl").backend == "moderngl"
    assert bake_caustics(sc, st, backend="auto").backend in ("moderngl", "blender")


def test_curved_receiver_falls_back_to_numpy(mgl):
    sc = cs.sphere_scene(segments=16, rings=8)
    rec2 = cs.plane_receiver(half=(1.0, 1.0), nx=4, ny=4)
    v = rec2.vertices.copy()
    v[:, 2] = 0.1 * v[:, 0] ** 2
    sc.receiver = type(rec2)(v, rec2.faces, rec2.uv)
    r = bake_caustics_gpu(sc, BakeSettings(rays=16, size=8), mgl)
    assert r.backend == "numpy" and "affine" in r.extra["note"]


def test_depth_complexity_from_the_light(mgl):
    """The glass drawn from the light with +1 per fragment, max over 256^2 pixels: 2 for the
    convex sphere, 6 (measured) for the bumpy (concave) sphere, whose refracted rays can leave
    through a layer the single back map does not hold."""
    for sc, want in (
        (cs.sphere_scene("POINT"), 2),
        (cs.sphere_scene("SUN"), 2),
        (cs.bumpy_sphere_scene(), 6),
    ):
        p = CausticPasses(mgl, 64, 16, 1)
        try:
            p.set_scene(sc.localized())
            assert p.depth_complexity == want, (p.depth_complexity, want)
        finally:
            p.release()


def test_concave_glass_auto_uses_numpy_explicit_gpu_warns(mgl):
    from caustic_addon.blender.extract import result_summary

    sc = cs.bumpy_sphere_scene()
    st = BakeSettings(rays=32, size=16)
    auto = bake_caustics(sc, st, backend="auto")
    assert auto.backend == "numpy" and "concave" in auto.extra["note"]
    assert auto.extra["depth_complexity"] == 6
    ref = cc.bake_caustics(sc, st)
    assert np.array_equal(auto.image, ref.image)
    gpu = bake_caustics(sc, st, backend="moderngl")
    assert gpu.backend == "moderngl"
    assert "WARNING" in gpu.extra["note"] and "concave" in gpu.extra["warning"]
    assert "WARNING" in result_summary(gpu, "Floor")
    # the convex sphere: no warning, the GPU passes under 'auto'
    sph = bake_caustics(cs.sphere_scene(segments=16, rings=8), st, backend="auto")
    assert sph.backend in ("moderngl", "blender") and "warning" not in sph.extra
    assert "WARNING" not in result_summary(sph, "Floor")


def test_peeled_layers_hold_every_crossing(mgl):
    """Depth peeling from the light: at 256^2 rays the layers sit on the depth-complexity pass's
    own pixels, so each pixel has as many non-empty layers as fragments were counted there, and
    the layers' depths from the light increase strictly."""
    sc = cs.bumpy_sphere_scene().localized()
    p = CausticPasses(mgl, 256, 16, 1)
    try:
        p.set_scene(sc)
        p.run_light_maps()
        layers = p.layers()
        count = mgl.read(p.fb_count)[..., 0]
        fr = p.geometry.frame
    finally:
        p.release()
    assert p.n_layers == min(p.depth_complexity + 2, 8) and p.depth_complexity > 2
    filled = (layers[..., 3] > 0).sum(axis=0)
    assert np.array_equal(filled, np.minimum(count, p.n_layers).astype(int))
    assert (count > 2).sum() > 50  # the concave part is there
    depth = np.linalg.norm(layers[..., :3] - fr.origin, axis=-1)
    both = (layers[1:, ..., 3] > 0) & (layers[:-1, ..., 3] > 0)
    assert (np.diff(depth, axis=0)[both] > 0).all()


@pytest.mark.parametrize("kind", ["POINT", "SUN"])
def test_layered_search_is_exact_on_concave_glass(mgl, kind):
    """The march through the peeled layers (parity bracket, exact nearest leaving hit among the
    layers' faces, mesh walk) against embree's exact second hit on the bumpy sphere. Measured at
    128^2 rays: status identical to embree for every ray (the single back map: 16 (point) / 4
    (sun) rays TIR where embree has them leave); S p99 1.8e-6 m (point) / 8.8e-7 m (sun), 2 rays
    of the point light off by more than 1e-4 m (both searches)."""
    sc = cs.bumpy_sphere_scene(kind).localized()
    n = 128
    p = CausticPasses(mgl, n, 32, 1)
    try:
        p.set_scene(sc)
        assert p.search_for("auto") == "layers"
        p.run()
        gpu = p.per_ray()
    finally:
        p.release()
    gl = cc._prepare_glass(sc.glasses)
    rc = cc._prepare_receiver(sc.receiver)
    fr = cc.fit_light_frame(sc.light, sc.glasses, gl.tracer)
    s, t = cc._grid(fr, n)
    _, _, cpu = cc._Tracer(fr, gl, rc, 1)(s, t)
    assert np.array_equal(cpu["status"], gpu["status"])
    ok = cpu["status"] == cc.OK
    e = np.linalg.norm(cpu["S"][ok] - gpu["S"][ok], axis=1)
    assert np.percentile(e, 99) < 2e-6, np.percentile(e, 99)
    assert (e > 1e-4).sum() <= 2, (e > 1e-4).sum()


def test_concave_glass_on_an_explicit_gpu_backend_uses_the_layers(mgl):
    sc = cs.bumpy_sphere_scene()
    r = bake_caustics(sc, BakeSettings(rays=32, size=16), backend="moderngl")
    assert r.extra["layers"] == min(r.extra["depth_complexity"] + 2, 8)
    assert r.extra["search"] == "layers" and "warning" in r.extra
    assert gpu_balance(r) < GPU_BALANCE


# ---------------------------------------------------------------------------------------------
# the books count: emitted from the light model, each loss where it happens


def test_gpu_emitted_is_the_light_model_flux_into_the_frustum(mgl):
    for kind in ("POINT", "SUN"):
        r = bake_caustics_gpu(cs.sphere_scene(kind), BakeSettings(rays=64, size=32), mgl)
        fr = r.extra["light_frame"]
        if kind == "SUN":
            want = 1.0 * (2 * fr.half) ** 2  # S x the window
        else:  # I x the solid angle of the grid's square pyramid, by summing its two halves' triangles
            c = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float) * fr.half
            v = [np.array([x, y, 1.0]) for x, y in c]
            om = 0.0
            for a, b_, c_ in ((v[0], v[1], v[2]), (v[0], v[2], v[3])):
                num = abs(a @ np.cross(b_, c_))
                la, lb, lc = (np.linalg.norm(x) for x in (a, b_, c_))
                om += 2 * np.arctan2(num, la * lb * lc + (a @ b_) * lc + (a @ c_) * lb + (b_ @ c_) * la)
            want = 1000.0 / (4 * np.pi) * om
        assert r.extra["books"]["emitted"][1] == pytest.approx(want, rel=1e-9)
        assert gpu_balance(r) < GPU_BALANCE


@pytest.fixture
def broken_fresnel(monkeypatch):
    """The shared GLSL library with a Fresnel transmittance 0.3 x what it should be (the
    reflectance unchanged): energy is no longer conserved at an interface."""
    from caustic_addon.gpu import host as host_module

    real = host_module.glsl_library

    def patched(name):
        src = real(name)
        if name == "optics":
            assert "return vec2(r, 1.0 - r);" in src
            src = src.replace("return vec2(r, 1.0 - r);", "return vec2(r, 0.3 * (1.0 - r));")
        return src

    monkeypatch.setattr(host_module, "glsl_library", patched)


def test_gpu_books_catch_a_broken_fresnel_transmittance(mgl, broken_fresnel):
    sc = cs.sphere_scene("POINT")
    r = bake_caustics_gpu(sc, BakeSettings(rays=96, size=48), mgl)
    ref = numpy_bake("POINT", 128, 64)
    assert r.flux_received < 0.2 * ref.flux_received  # the patch took effect (0.3^2 = 0.09)
    assert gpu_balance(r) > 100 * GPU_BALANCE, gpu_balance(r)


def test_gpu_books_catch_a_missing_absorption(mgl, monkeypatch):
    from caustic_addon.gpu import host as host_module

    real = host_module.glsl_library
    monkeypatch.setattr(
        host_module, "glsl_library", lambda n: real(n).replace("return exp(-ka * dist);", "return vec3(1.0);")
    )
    r = bake_caustics_gpu(cs.sphere_scene("POINT", absorption=1.0), BakeSettings(rays=96, size=48), mgl)
    assert gpu_balance(r) > 50 * GPU_BALANCE, gpu_balance(r)

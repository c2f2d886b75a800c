"""GPU caustic passes (caustic_addon.gpu.passes.caustics) against the numpy bake and analytic truth.

Figures quoted were measured on Mesa llvmpipe (moderngl and Blender 5.0's gpu module alike).
"""

from __future__ import annotations

import numpy as np
import pytest
from gpu_hosts import HOST_NAMES, host_or_skip
from gpu_scenes import SCENES
from test_caustics import books_balance, point_light_texel_average, rel_l1

from caustic_addon.bake import bake_caustics
from caustic_addon.core import caustic_scenes as cs
from caustic_addon.core import caustics as cc
from caustic_addon.core import optics
from caustic_addon.core import transport as tp
from caustic_addon.core.raster import splat_exact
from caustic_addon.core.scene import BakeSettings, CausticScene, SceneError
from caustic_addon.gpu.host import ShaderSpec
from caustic_addon.gpu.passes.caustics import (
    BOOKS,
    OFF_GLASS,
    CausticPasses,
    _tri_flux,
    bake_caustics_gpu,
    supported,
)
from caustic_addon.gpu.passes.refine import BUDGET, DEPTH, refine
from caustic_addon.gpu.passes.resolve import texel_scale


@pytest.fixture(scope="module", params=HOST_NAMES)
def host(request):
    return host_or_skip(request.param)


@pytest.fixture(scope="module")
def mgl():
    return host_or_skip("moderngl")


_NUMPY = {}

#: |emitted - every other book| / emitted of the GPU bake, whose books count (none closes the
#: others: each ray's Fresnel and absorption books are computed where they happen, apart from
#: the weight it keeps): measured below 1e-6 (the deposit's coverage is exact, the flux target
#: float32); it was 1.5e-3 with the sampled coverage of the old passes. A Fresnel transmittance
#: off by 0.7 shows as ~0.4.
GPU_BALANCE = 1e-4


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


# measured GPU vs numpy relative L1 at 128^2 rays, 64^2 texels (llvmpipe, both hosts): point
# 0.016%, sun 0.001%: the same exact deposit, the same silhouette (the GPU subdivides where the
# numpy bake bisects), float32 paths
@pytest.mark.parametrize("kind", ["POINT", "SUN"])
def test_gpu_matches_numpy_on_the_sphere(host, kind):
    ref = numpy_bake(kind, 128, 64)
    r = bake_caustics_gpu(cs.sphere_scene(kind), BakeSettings(rays=128, size=64), host)
    assert r.backend == host.name
    err = rel_l1(r.image[..., 1], ref.image[..., 1])
    assert err < 1e-3, err
    assert abs(r.flux_emitted / ref.flux_emitted - 1) < 1e-3
    # the GPU follows the TIR paths at the silhouette the numpy bake drops: +0.02% received
    assert abs(r.flux_received / ref.flux_received - 1) < 5e-4
    assert books_balance(r) < 1e-6  # the flux target is float32
    assert gpu_balance(r) < GPU_BALANCE


def test_exit_rays_match_the_numpy_bake_on_convex_glass(mgl):
    """On a ball every landing path is in, through, out: the GPU's exit direction and landing UV
    against the numpy bake's own trace (float64). Measured at 64^2: D median 3e-8, p99 3e-6; UV
    p99 4e-5 (rays near the silhouette amplify float32 rounding)."""
    for kind in ("POINT", "SUN"):
        sc = cs.sphere_scene(kind).localized()
        n = 64
        gl = cc._prepare_glass(sc.glasses)
        rc = cc._prepare_receiver(sc.receiver)
        fr = cc.fit_light_frame(sc.light, sc.glasses, gl.tracer)
        s, t = cc._grid(fr, n)
        p = CausticPasses(mgl, n, 32)
        try:
            p.set_scene(sc)
            o, d = fr.rays(s, t)
            gpu = p.paths.trace_rays(o, d, exit_rays=True)
        finally:
            p.release()
        _, _, cpu = cc._Tracer(fr, gl, rc, 1)(s, t)
        ok = (cpu["status"] == cc.OK) & (gpu["fate"] == tp.LANDED)
        assert ok.sum() > 0.98 * (cpu["status"] == cc.OK).sum()
        assert (gpu["n_events"][ok] == 2).all()
        e = np.linalg.norm(cpu["D"][ok] - gpu["exit_d"][ok], axis=1)
        assert np.median(e) < 1e-6 and np.percentile(e, 99) < 3e-5, np.percentile(e, [50, 99])
        u = np.abs(cpu["uv"][ok] - gpu["uv"][ok]).max(axis=1)
        assert np.percentile(u, 99) < 2e-4, np.percentile(u, 99)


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
    for sc in (cs.sphere_scene("POINT"), SCENES["shell"]()):
        st = BakeSettings(rays=96, size=48)
        a = bake_caustics_gpu(sc, st, m).image
        c = bake_caustics_gpu(sc, st, b).image
        assert np.abs(a - c).max() <= 1e-5 * np.abs(a).max()


def test_backend_dispatch(mgl):
    sc = cs.sphere_scene(segments=16, rings=8)
    st = BakeSettings(rays=16, size=8)
    assert bake_caustics(sc, st, backend="moderngl").backend == "moderngl"
    assert bake_caustics(sc, st, backend="auto").backend in ("moderngl", "blender")


def _bowl(n=24, depth=0.3):
    """A bowl (z = depth r^2 over [-1, 1]^2) with a planar-projection UV map: a curved receiver."""
    rec = cs.plane_receiver(half=(1.0, 1.0), nx=n, ny=n)
    v = rec.vertices.copy()
    v[:, 2] = depth * (v[:, 0] ** 2 + v[:, 1] ** 2)
    return type(rec)(v, rec.faces, rec.uv, name="Bowl")


@pytest.mark.parametrize("which", ["bowl", "cyclorama", "table+backdrop", "two strips"])
def test_curved_and_several_receivers_bake_on_the_gpu_as_numpy(host, which):
    """Issue 13: the GPU path search hits any receiver mesh exactly (its own BVH, the UV at the
    hit), several at once; the image equals the numpy bake's within 1% L1 (measured ~0.04%)."""
    studio = cs.studio_scene()
    if which == "bowl":
        ball = cs.sphere_scene(segments=32, rings=16)
        sc = CausticScene(ball.glasses, ball.light, _bowl())
    elif which == "cyclorama":
        sc = CausticScene(studio.glasses, studio.light, studio.receivers[1])
    elif which == "two strips":  # coplanar affine receivers, the seam and B's free edge in the caustic
        from test_receivers import _strip

        ball = cs.sphere_scene(segments=32, rings=16)
        a, b = _strip(-1.0, 0.0, "A"), _strip(0.0, 0.3, "B")
        sc = CausticScene(ball.glasses, ball.light, a, receivers=[a, b])
    else:
        sc = studio
    assert supported(sc) is None
    st = BakeSettings(rays=64, size=32)
    a = cc.bake_caustics(sc, st)
    b = bake_caustics(sc, st, backend=host.name)
    assert b.backend == host.name and "note" not in b.extra
    for x, y in zip(a.images or [a.image], b.images or [b.image], strict=True):
        assert x.sum() > 0
        err = rel_l1(y[..., 1], x[..., 1])
        print(f"{which} on {host.name}: L1 {err:.5f}")
        assert err < 0.01
    assert b.flux_received == pytest.approx(a.flux_received, rel=1e-3)


def test_what_the_gpu_passes_do_not_take_is_baked_with_numpy_and_says_so(mgl):
    """The choice is made once, in caustic_addon.bake: affine receivers on two planes (the GPU path
    search extends one plane past its outline) go to numpy with a note; the all-GPU deposit
    (GridPasses) still takes one flat receiver with an affine UV map."""
    sc = cs.sphere_scene(segments=16, rings=8)
    wall = cs.plane_receiver(center=(0.0, 1.0, 1.0), half=(1.0, 1.0), z_axis=(0.0, -1.0, 0.0))
    two = CausticScene(sc.glasses, sc.light, sc.receiver, receivers=[sc.receiver, wall])
    r = bake_caustics(two, BakeSettings(rays=16, size=8), backend="moderngl")
    assert r.backend == "numpy" and "more than one plane" in r.extra["note"]
    assert len(r.images) == 2
    with pytest.raises(SceneError, match="affine"):
        bake_caustics_gpu(
            CausticScene(sc.glasses, sc.light, _bowl(4)), BakeSettings(rays=16, size=8), mgl, "passes"
        )


# ---------------------------------------------------------------------------------------------
# any glass: the CPU bake's refinement and deposit on GPU records


def _wine():
    return cs.wine_glass_scene()


# measured on llvmpipe at 128^2 rays, 64^2 texels: ball 5e-6 (point) / 3e-6 (sun), stacked balls
# 6e-6, shell 4e-6, water in the tumbler 0.11%, wine glass 0.11% (float32 paths part from float64
# ones in the few chaotic bands the bake gives a third per corner)
@pytest.mark.parametrize(
    "name,bound",
    [
        ("POINT", 1e-4),
        ("SUN", 1e-4),
        ("stacked", 1e-4),
        ("shell", 1e-4),
        ("water_glass", 5e-3),
        ("wine", 5e-3),
    ],
)
def test_gpu_records_in_the_cpu_bake_equal_the_numpy_bake(host, name, bound):
    sc = {
        "POINT": lambda: cs.sphere_scene("POINT"),
        "SUN": lambda: cs.sphere_scene("SUN"),
        "wine": _wine,
    }.get(name, SCENES.get(name))()
    st = BakeSettings(rays=128, size=64)
    ref = cc.bake_caustics(sc, st)
    r = bake_caustics_gpu(sc, st, host, driver="core")
    assert r.backend == host.name and r.extra["driver"] == "core"
    assert rel_l1(r.image[..., 1], ref.image[..., 1]) < bound
    assert abs(r.flux_received / ref.flux_received - 1) < bound
    assert books_balance(r) < 1e-6


# ---------------------------------------------------------------------------------------------
# the passes' own refinement (the live preview's) against the same refinement on the numpy transport


def cpu_twin(scene, rays, size):
    """The GPU bake's algorithm with the CPU tracer (caustic_addon.core.transport.trace) and
    numpy's exact deposit (splat_exact): what the GPU bake must equal."""
    sc = scene.localized()
    fr = cc.fit_light_frame(sc.light, sc.glasses)
    rc = cc._prepare_receiver(sc.receiver)
    G, R = tp.prepare_glass(sc.glasses), tp.prepare_receivers([sc.receiver])

    def trace(s, t):
        o, d = fr.rays(s, t)
        r = tp.trace(G, R, o, d)
        return {
            "key": r.key().view(np.int64),
            "fate": r.fate.astype(np.int64),
            "uv": r.uv,
            "weight": r.weight,
        }

    s, t = cc._grid(fr, rays)
    rec = trace(s, t)
    tris = cc._grid_triangles(rays)
    k = rec["key"][tris]
    same = (k[:, 0] == k[:, 1]) & (k[:, 1] == k[:, 2])
    ref = refine(trace, s, t, rec, tris, OFF_GLASS, DEPTH, int(BUDGET * rays * rays))
    r = ref.record
    o, d = fr.rays(ref.s, ref.t)
    o0, d0 = fr.rays(s, t)
    uv, flux = [], []
    grid = tris[same & (rec["fate"][tris] == tp.LANDED).all(axis=1)]
    uv.append(rec["uv"][grid])
    flux.append(_tri_flux(fr, sc.light, o0, d0, grid)[:, None] * rec["weight"][grid].mean(axis=1))
    wt = ref.whole[(r["fate"][ref.whole] == tp.LANDED).all(axis=1)]
    uv.append(r["uv"][wt])
    flux.append(_tri_flux(fr, sc.light, o, d, wt)[:, None] * r["weight"][wt].mean(axis=1))
    c = ref.mixed.reshape(-1)
    ok = r["fate"][c] == tp.LANDED
    uv.append(np.repeat(r["uv"][c[ok]][:, None], 3, axis=1))
    flux.append(np.repeat(_tri_flux(fr, sc.light, o, d, ref.mixed) / 3, 3)[ok][:, None] * r["weight"][c[ok]])
    img = splat_exact(np.concatenate(uv) * size, np.concatenate(flux), size, size)
    scale, _ = texel_scale(sc.receiver, rc.affine, size)
    return img * scale[..., None]


# measured on llvmpipe at 64^2 rays, 32^2 texels, GPU against the numpy twin: see the table in
# the parametrisation. The bumpy sphere is 3.6%: 68% of its landed flux comes from triangles the
# refinement's ray budget leaves mixed (splats, one sample per corner), where its chaotic TIR
# paths part between float32 and float64 (test_gpu_paths.py), so it differs like two photon maps
@pytest.mark.parametrize(
    "name,bound", [("stacked", 0.002), ("shell", 0.002), ("water_glass", 0.005), ("bumpy", 0.05)]
)
def test_gpu_bake_equals_its_numpy_twin_on_any_glass(mgl, name, bound):
    sc = SCENES[name]()
    twin = cpu_twin(sc, 64, 32)
    r = bake_caustics_gpu(sc, BakeSettings(rays=64, size=32), mgl, driver="passes")
    err = rel_l1(r.image[..., 1], twin[..., 1])
    assert err < bound, err
    assert books_balance(r) < 1e-6  # the flux target is float32


def test_concave_glass_is_baked_on_the_gpu_under_auto(mgl):
    sc = cs.bumpy_sphere_scene()
    r = bake_caustics(sc, BakeSettings(rays=32, size=16), backend="auto")
    assert r.backend in ("moderngl", "blender") and "note" not in r.extra and "warning" not in r.extra
    assert r.extra["max_events"] > 2


def test_a_light_drag_uploads_neither_glass_nor_receiver(mgl):
    """What the live preview relies on: set_scene again with only the light moved uploads no BVH
    and no receiver mask, and the result follows the light (the same as a fresh bake)."""
    from dataclasses import replace

    sc = cs.sphere_scene("POINT", segments=48, rings=24)
    p = CausticPasses(mgl, 48, 32)
    try:
        p.set_scene(sc.localized())
        p.run()
        first = p.image()
        up = dict(p.paths.uploads)
        moved = replace(sc, light=replace(sc.light, position=sc.light.position + [0.3, 0.0, 0.0]))
        p.set_scene(moved.localized())
        p.run()
        again = p.image()
        assert p.paths.uploads == up == {"glass": 1, "receiver": 1}
    finally:
        p.release()
    fresh = bake_caustics_gpu(moved, BakeSettings(rays=48, size=32), mgl).image
    assert rel_l1(again[..., 1], first[..., 1]) > 0.05  # it moved
    assert np.abs(again - fresh).max() <= 1e-5 * np.abs(fresh).max()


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

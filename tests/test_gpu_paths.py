"""The GPU path search (glsl/bvh.glsl, glsl/transport.glsl) and the exact deposit
(glsl/coverage.glsl) against numpy and Embree, on both hosts: the GPU record against the CPU
tracer's (caustic_addon.core.transport.trace, float64 on Embree) ray by ray.

Figures quoted were measured on Mesa llvmpipe (moderngl and Blender 5.0's gpu module).
"""

from __future__ import annotations

import numpy as np
import pytest
from gpu_hosts import HOST_NAMES, host_or_skip
from gpu_scenes import SCENES

from caustic_addon.core import caustic_scenes as cs
from caustic_addon.core import caustics as cc
from caustic_addon.core import transport as tp
from caustic_addon.core.raster import splat_exact
from caustic_addon.core.tracing import MeshTracer
from caustic_addon.gpu.bvh import build_bvh, pack_glass
from caustic_addon.gpu.kernel import map_spec, map_texels
from caustic_addon.gpu.passes.deposit import Deposit
from caustic_addon.gpu.passes.paths import PathSearch, merged_glass, to_path_record


@pytest.fixture(scope="module", params=HOST_NAMES)
def host(request):
    return host_or_skip(request.param)


# ---------------------------------------------------------------------------------------------
# the BVH


def _leaves(b):
    out = []
    for c in range(2):
        leaf = b.child_count[:, c] > 0
        out += list(zip(b.child_ref[leaf, c], b.child_count[leaf, c], strict=True))
    return out


@pytest.mark.parametrize("m", [1, 3, 4, 5, 1000])
def test_bvh_holds_every_face_once_inside_its_boxes(m):
    rng = np.random.default_rng(m)
    v = rng.normal(size=(3 * m, 3))
    f = np.arange(3 * m).reshape(m, 3)
    b = build_bvh(v, f)
    assert sorted(b.order) == list(range(m))
    cover = np.zeros(m, int)
    lo = v[f[b.order]].min(axis=1)
    hi = v[f[b.order]].max(axis=1)
    for node in range(b.n_nodes):
        for c in range(2):
            ref, cnt = b.child_ref[node, c], b.child_count[node, c]
            if cnt > 0:
                cover[ref : ref + cnt] += 1
                assert (lo[ref : ref + cnt] >= b.child_lo[node, c] - 1e-12).all()
                assert (hi[ref : ref + cnt] <= b.child_hi[node, c] + 1e-12).all()
            elif ref >= 0:
                # an inner child's box holds its own children's boxes
                assert (b.child_lo[ref] >= b.child_lo[node, c] - 1e-12).all()
                assert (b.child_hi[ref] <= b.child_hi[node, c] + 1e-12).all()
    assert (cover == 1).all()


BVH_TEST = """
  int visits = 0;
  float t;
  int f;
  vec3 b;
  bool hit = bvh_closest(in0.xyz, in1.xyz, in1.w, 1e30, int(in0.w), t, f, b, visits);
  out0 = vec4(hit ? t : -1.0, float(f), b.y, b.z);
"""


def test_bvh_closest_hit_matches_embree(host):
    """Rays from outside toward the bumpy (concave) sphere, and rays from its surface inward
    (the refracted rays of a bake, excluding the face they start on): the same face as Embree's
    float64-refined hit for all but edge ties, t to float32."""
    sc = cs.bumpy_sphere_scene().localized()
    v, f, n, gof, patch = merged_glass(sc.glasses)
    gt = pack_glass(v, f, n, gof, patch)
    tr = MeshTracer(v, f, n)
    rng = np.random.default_rng(5)
    m = 8192
    o = rng.normal(size=(m, 3))
    o = 1.5 * o / np.linalg.norm(o, axis=1, keepdims=True)
    d = rng.uniform(-0.3, 0.3, (m, 3)) - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    first = tr.intersect(o, d)
    hit = first["hit"]
    # from the surface, inward (half of them): refracted-like
    o2 = first["p"][hit]
    d2 = -first["ng"][hit] + rng.normal(size=(hit.sum(), 3)) * 0.4
    d2 /= np.linalg.norm(d2, axis=1, keepdims=True)
    inv = np.empty_like(gt.order)
    inv[gt.order] = np.arange(gt.order.size)
    oo = np.concatenate([o, o2])
    dd = np.concatenate([d, d2])
    ex = np.concatenate([np.full(m, -1), inv[first["prim"][hit]]])
    tmin = np.concatenate([np.zeros(m), np.full(hit.sum(), 2e-6)])
    spec = map_spec(
        "bvh_test",
        BVH_TEST,
        2,
        1,
        libraries=("bvh",),
        samplers=("tex_faces", "tex_nodes"),
        defines=gt.defines(),
    )
    (out,) = map_texels(
        host, spec, [np.c_[oo, ex], np.c_[dd, tmin]], textures={"tex_faces": gt.faces, "tex_nodes": gt.nodes}
    )
    ref = tr.intersect(oo, dd, offset=1e-7, exclude=np.where(ex >= 0, gt.order[np.maximum(ex, 0)], -1))
    g_hit = out[:, 0] > 0
    assert (g_hit == ref["hit"]).mean() > 0.999
    both = g_hit & ref["hit"]
    face = gt.order[out[both, 1].astype(int)]
    assert (face == ref["prim"][both]).mean() > 0.999
    dt = np.abs(out[both, 0] - ref["t"][both])
    assert np.percentile(dt, 99) < 1e-6 and np.median(dt) < 1e-7, np.percentile(dt, [50, 99])


# ---------------------------------------------------------------------------------------------
# the path search


def _setup(host, name):
    sc = (
        SCENES[name]().localized()
        if name in SCENES
        else cs.sphere_scene(name, segments=48, rings=24).localized()
    )
    ps = PathSearch(host)
    ps.set_glass(sc.glasses)
    c, r = cc.glass_bounds(sc.glasses)
    fr = cc.fit_light_frame(sc.light, sc.glasses)
    ps.set_frame(fr, r)
    rc = cc._prepare_receiver(sc.receiver)
    ps.set_receiver(sc.receiver, rc.plane, rc.affine)
    return sc, ps, fr


def cpu_trace(sc, o, d, channel=1):
    return tp.trace(tp.prepare_glass(sc.glasses), tp.prepare_receivers([sc.receiver]), o, d, channel)


# (scene, path signatures equal at least, landed rays compared at least). Measured on llvmpipe
# at 64^2 rays (both hosts alike), against core.transport.trace: 100% equal signatures but on
# the tumbler (99.98%: rays trapped for up to 14 events in its wall) and the bumpy sphere (98.4%:
# TIR in its bumps for up to 16 events, where float32 and float64 paths part). Landing UVs compared on rays
# of at most 4 events (beyond, chaotic paths amplify float32 rounding without bound): worst
# median 1.2e-6, p90 1.8e-5, p99 8.5e-4 (bumpy), the weights' p99 6.3e-5.
PATH_CASES = [
    ("POINT", 0.999, 2500),
    ("SUN", 0.999, 2500),
    ("stacked", 0.999, 600),
    ("shell", 0.999, 2500),
    ("tir_slab", 0.999, 1000),
    ("water_glass", 0.997, 800),
    ("mirror_dome", 0.998, 900),
    ("pool", 0.999, 1500),
    ("colour_disp", 0.999, 2500),
    ("bumpy", 0.975, 1000),
]


@pytest.mark.parametrize("name,agree,landed", PATH_CASES)
def test_path_search_matches_the_numpy_transport(host, name, agree, landed):
    """Grid rays through each hard scene: the GPU record against the CPU tracer's: the same path
    signature (fate, surfaces, patches, event kinds, receiver) for nearly every ray, and where it
    is the same and landed, the landing UV, weight and books to float32."""
    sc, ps, fr = _setup(host, name)
    try:
        n = 64
        s, t = cc._grid(fr, n)
        channels = (0, 1, 2) if name == "colour_disp" else (1,)
        for ch in channels:
            g = to_path_record(ps.trace_st(s, t, ch), ps)
            o, d = fr.rays(s, t)
            c = cpu_trace(sc, o, d, channel=ch)
            # the record holds 12 event codes (fewer than 512 patches): compare paths up to there
            short = (c.n_events <= 12) & (g.n_events <= 12)
            same = (g.key() == c.key()) & short
            assert same.sum() >= agree * short.sum(), (name, same.sum() / short.sum())
            assert (g.fate == c.fate).mean() >= agree
            assert (g.fate[same] == c.fate[same]).all()
            exact = same & (c.n_events <= 6)  # the record holds 6 (or 12) event codes exactly
            assert (g.events[exact] == c.events[exact]).all()
            ok = same & (c.fate == tp.LANDED) & (c.n_events <= 4)
            assert ok.sum() >= landed, ok.sum()
            e = np.abs(g.uv[ok] - c.uv[ok]).max(axis=1)
            q = np.percentile(e, [50, 90, 99])
            assert q[0] < 3e-6 and q[1] < 5e-5 and q[2] < 2e-3, q
            assert np.percentile(np.abs(g.weight[ok] - c.weight[ok]).max(axis=1), 99) < 2e-4
            assert np.percentile(np.abs(g.books[ok] - c.books[ok]).max(axis=(1, 2)), 99) < 2e-4
            # the books of every ray: weight + books = 1 (what the bake's books rest on)
            assert np.abs(g.weight + g.books.sum(axis=1) - 1).max() < 1e-5
    finally:
        ps.release()


def test_path_search_follows_many_surfaces(host):
    """The scenes do what they are for: four surfaces through the shell, TIR in the slab, both
    balls, the mirror, water and glass in one path."""
    for name, want in (("shell", 4), ("stacked", 4), ("water_glass", 6)):
        sc, ps, fr = _setup(host, name)
        try:
            s, t = cc._grid(fr, 48)
            g = ps.trace_st(s, t)
        finally:
            ps.release()
        assert (g["n_events"][g["fate"] == tp.LANDED] >= want).sum() > 20, name


# ---------------------------------------------------------------------------------------------
# the deposit


def test_exact_coverage_deposit_matches_splat_exact(host):
    """Random triangles of every size (inside one texel, across many, off the grid, slivers):
    the GPU's per-texel clip = splat_exact to float32 (measured 2e-6 relative L1)."""
    rng = np.random.default_rng(0)
    size, m = 64, 3000
    c = rng.uniform(-0.1, 1.1, (m, 1, 2))
    p = c + rng.normal(size=(m, 3, 2)) * 10 ** rng.uniform(-3.5, -0.5, (m, 1, 1))
    p[:40, 2] = p[:40, 0] + 1e-9 * (p[:40, 1] - p[:40, 0])  # degenerate
    w = rng.uniform(0.1, 1, (m, 3))
    ref = splat_exact(p * size, w, size, size)
    dep = Deposit(host, size)
    try:
        dep.clear()
        dep.triangles(p, w)
        img = dep.read()
    finally:
        dep.release()
    assert np.abs(img - ref).sum() / np.abs(ref).sum() < 2e-5
    assert abs(img.sum() / ref.sum() - 1) < 1e-5

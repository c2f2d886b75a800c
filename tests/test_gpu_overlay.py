"""The image-space mean-curvature overlay (paper section 6.1) on both hosts, and its Blender side.

Every render is 128 x 128 (or smaller) with explicit camera matrices. Truth:

* the pass against numpy: the same four triplets per pixel, formed from the read-back position and
  normal targets and evaluated in float64 by ``core.rayspace``, give the same mask and the same H
  to float32 rounding;
* the estimator against the analytic surfaces (sphere, saddle, torus, plane) of
  ``core.surfaces``, with the tolerances stated at each test.
"""

from __future__ import annotations

import numpy as np
import pytest
from gpu_hosts import HOST_NAMES, host_or_skip, make_host

from caustic_addon.core import rayspace as rs
from caustic_addon.core import surfaces as S
from caustic_addon.gpu.passes.overlay import (
    MeanCurvatureOverlay,
    diverging_colormap,
    hidden_side,
    render_mean_curvature,
)

SIZE = 128


@pytest.fixture(scope="module", params=HOST_NAMES)
def host(request):
    return host_or_skip(request.param)


def look_at(eye, target, up=(0.0, 0.0, 1.0)):
    """World-to-eye matrix of a camera at ``eye`` looking at ``target`` (GL: the eye looks down -z)."""
    eye, target, up = (np.asarray(x, dtype=np.float64) for x in (eye, target, up))
    f = target - eye
    f /= np.linalg.norm(f)
    s = np.cross(f, up)
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def perspective(fovy_deg=40.0, aspect=1.0, near=0.1, far=100.0):
    t = 1.0 / np.tan(np.radians(fovy_deg) / 2)
    m = np.zeros((4, 4))
    m[0, 0], m[1, 1] = t / aspect, t
    m[2, 2], m[2, 3], m[3, 2] = (far + near) / (near - far), 2 * far * near / (near - far), -1.0
    return m


P = perspective()


def reference(r, max_step=2.0, min_cos=0.5, min_triplets=4):
    """The pass's curvature step in float64 numpy on the read-back targets: (H, valid, triplets)."""
    p = r.local.astype(np.float64)
    n = r.normal.astype(np.float64)
    f = r.footprint.astype(np.float64)
    mid = r.mesh
    h, w = mid.shape

    def neighbour(a, dx, dy, fill):  # out[y, x] = a[y + dy, x + dx]
        out = np.full_like(a, fill)
        out[max(0, -dy) : h - max(0, dy), max(0, -dx) : w - max(0, dx)] = a[
            max(0, dy) : h - max(0, -dy), max(0, dx) : w - max(0, -dx)
        ]
        return out

    nb = []
    for dx, dy in ((1, 0), (0, 1), (-1, 0), (0, -1)):
        q, m, ff = neighbour(p, dx, dy, 0.0), neighbour(n, dx, dy, 0.0), neighbour(f, dx, dy, 0.0)
        same = (neighbour(mid, dx, dy, -2) == mid) & (mid >= 0)
        reach = max_step * np.maximum(f, ff)
        ok = same & (np.sum((q - p) ** 2, -1) <= reach**2) & (np.sum(m * n, -1) >= min_cos)
        nb.append((q, m, ok))
    total, count = np.zeros((h, w)), np.zeros((h, w))
    for i in range(4):
        j = (i + 1) % 4
        ok = nb[i][2] & nb[j][2]
        a, b, c = rs.triplet_coefficients_from_rays(
            np.stack([p, nb[i][0], nb[j][0]], -2)[ok], np.stack([n, nb[i][1], nb[j][1]], -2)[ok]
        )
        H, _, valid = rs.curvature_from_coefficients(a, b, c)
        total[ok] += np.where(valid, H, 0.0)
        count[ok] += valid
    valid = count >= min_triplets
    return np.where(valid, total / np.maximum(count, 1), 0.0), valid, count


def rim(r):
    """Covered pixels with a 4-neighbour showing something else (background or another mesh)."""
    m = r.mesh
    pad = np.pad(m, 1, constant_values=-1)
    diff = np.zeros(m.shape, bool)
    for dy, dx in ((0, 1), (2, 1), (1, 0), (1, 2)):
        diff |= pad[dy : dy + m.shape[0], dx : dx + m.shape[1]] != m
    return (m >= 0) & diff


FAR = np.array([1.0e3, -2.0e3, 5.0e2])  # far from the world origin: the local origins must work


def sphere_scene(R=0.5, centre=FAR):
    m = S.sphere(64, 32, R=R)
    view = look_at(centre + np.array([0.2, -1.0, 0.4]) * 3.5 * R, centre)
    return m, (m.vertices + centre, m.normals, m.faces), view


def check_sphere(r, sel, R):
    """H of a 64 x 32 UV sphere of radius R on the pixels ``sel``, against its geometric bounds.

    The normal rays of a UV sphere with radial vertex normals, interpolated over flat faces, all
    pass through the centre, so a triplet measures 1/d, d the distance from the centre to the
    triplet's frame origin (the centroid of its three points): never more than R (H R >= 1, with
    1e-5 for float32), and less by at most the depth of the flat faces below the sphere
    (1 - cos 0.07 = 2.4e-3 R for the largest face of 64 x 32, its circumradius 0.07 R) plus the
    sagitta of the chord the triplet spans (its points are within 2 footprints f: 2 f^2 / R).
    Measured: H R from 1.0007 to 1.0052 (grazing pixels, f = 0.1 R), median 1.0016.
    """
    h = r.H[sel] * R
    f = r.footprint[sel] / R
    assert h.min() >= 1 - 1e-5
    assert np.all(h <= 1 / (1 - 2.5e-3 - 2 * f * f))
    assert np.median(h) <= 1 + 3e-3


def test_sphere_is_one_colour_at_inverse_radius(host):
    R = 0.5
    m, mesh, view = sphere_scene(R)
    r = render_mean_curvature(host, [mesh], view, P, SIZE, SIZE)
    v = r.valid
    assert 4000 < v.sum() < (r.mesh >= 0).sum()
    check_sphere(r, v, R)
    # one colour: the automatic range is the 95th percentile of |H|, so all valid pixels sit at
    # the red end; within 1/255 of each other on every channel (one 8-bit display step)
    rgb = r.rgba[v][:, :3]
    assert np.all(rgb.max(0) - rgb.min(0) <= 1 / 255)
    assert np.allclose(rgb.mean(0), diverging_colormap(1.0), atol=1 / 255)
    assert np.all(r.rgba[v][:, 3] == np.float32(0.85))
    assert np.all(r.position[v] != 0) and np.abs(np.linalg.norm(r.position[v] - FAR, axis=1) - R).max() < 3e-3


def test_pass_equals_numpy_triplets(host):
    """Same mask and triplet counts as float64 numpy on the same targets; H within 1e-5 relative.

    Measured 1.1e-6 (9 ulps of 1): a triplet's A, B, C are products of ray-coordinate
    differences of about one pixel footprint, 1/40 of the coordinates here, so float32 rounding
    of the GLSL grows by about that factor over one ulp; 1e-5 leaves a factor 10.
    """
    _, mesh, view = sphere_scene()
    sad = S.saddle(48, 48)
    for meshes, v in (
        ([mesh], view),
        ([(sad.vertices, sad.normals, sad.faces)], look_at([0.4, -2.5, 3], [0, 0, 0])),
    ):
        r = render_mean_curvature(host, meshes, v, P, SIZE, SIZE)
        H, valid, count = reference(r)
        assert np.array_equal(valid, r.valid)
        assert np.array_equal(count.astype(np.int8), r.triplets)
        scale = np.abs(r.H[r.valid]).max()
        assert np.abs(H - r.H)[r.valid].max() <= 1e-5 * scale


def test_silhouettes_and_background_are_masked(host):
    _, mesh, view = sphere_scene()
    r = render_mean_curvature(host, [mesh], view, P, SIZE, SIZE)
    edge = rim(r)
    assert edge.sum() > 100  # the test can fail: there is a rim
    assert not r.valid[edge].any()
    bg = r.mesh < 0
    assert bg.sum() > 1000 and not r.valid[bg].any() and not r.rgba[bg].any() and np.all(r.H[bg] == 0)
    assert not r.rgba[edge].any()
    # the mask is the discontinuity test: with one-sided triplets allowed the rim gets values
    one = render_mean_curvature(host, [mesh], view, P, SIZE, SIZE, min_triplets=1)
    assert one.valid[edge].mean() > 0.95
    assert np.array_equal(one.mesh, r.mesh)


def test_occlusion_edges_are_masked(host):
    """A small sphere in front of a big one, and a torus hiding part of itself: no triplet straddles
    the depth jump, so every valid pixel keeps its own surface's curvature."""
    big, small = S.sphere(64, 32, R=1.0), S.sphere(64, 32, R=0.3)
    cb, cs = np.array([0.0, 0.0, 0.0]), np.array([0.25, -1.6, 0.2])
    view = look_at([0.5, -4.5, 1.0], [0, 0, 0])
    meshes = [(big.vertices + cb, big.normals, big.faces), (small.vertices + cs, small.normals, small.faces)]
    r = render_mean_curvature(host, meshes, view, P, SIZE, SIZE)
    for i, R in enumerate((1.0, 0.3)):
        sel = r.valid & (r.mesh == i)
        assert sel.sum() > 300
        check_sphere(r, sel, R)
    # the big sphere's pixels next to the small one are masked, on both sides of the edge
    boundary = rim(r) & (r.mesh == 0)
    touching = boundary & (np.pad(r.mesh, 1, constant_values=-1)[1:-1, 2:] == 1)
    assert touching.any() and not r.valid[boundary].any()

    # a torus seen from low down: the near tube hides part of the far one (same mesh, so only the
    # distance and normal tests separate them)
    tor = S.torus(96, 48, 1.0, 0.4)
    mesh = [(tor.vertices, tor.normals, tor.faces)]
    view = look_at([0, -3.2, 0.9], [0, 0, 0])

    def errors(**kw):
        r = render_mean_curvature(host, mesh, view, P, SIZE, SIZE, **kw)
        cv = np.clip((np.hypot(r.position[..., 0], r.position[..., 1]) - 1.0) / 0.4, -1, 1)
        Ht = (1.0 + 2 * 0.4 * cv) / (2 * 0.4 * (1.0 + 0.4 * cv))  # 0.42 .. 2.14
        return r, np.abs(r.H - Ht)[r.valid], r.footprint[r.valid]

    r, err, foot = errors()
    # flat 96 x 48 faces, interpolated normals: measured median 4.1e-3, p99 0.026; max 0.31 at
    # grazing pixels whose step on the surface (0.12 .. 0.46) is as wide as the tube (r = 0.4);
    # 0.061 where the footprint is under 0.1
    assert np.median(err) < 6e-3 and np.percentile(err, 99) < 0.04
    assert err[foot < 0.1].max() < 0.08 and err.max() < 0.4
    assert (~r.valid & (r.mesh == 0) & ~rim(r)).sum() > 20  # the self-occlusion edge, masked
    # without the distance and normal tests, triplets straddle the edge (measured: 142 pixels
    # off by more than 0.5, up to 4.1)
    _, loose, _ = errors(max_step=1e9, min_cos=-2.0)
    assert (loose > 0.5).sum() > 50


def test_saddle_changes_sign(host):
    m = S.saddle(64, 64)  # z = (x^2 - y^2) / 2, normals up: H = (x^2 - y^2) / (2 W^3) (core convention)
    mesh = (m.vertices, m.normals, m.faces)
    for eye in ([0.3, -0.2, 4.0], [0.3, -0.2, -4.0]):  # from above and from below: H follows the normals
        r = render_mean_curvature(host, [mesh], look_at(eye, [0, 0, 0], up=(0, 1, 0)), P, SIZE, SIZE)
        x, y = r.position[..., 0], r.position[..., 1]
        Ht = (x * x - y * y) / (2 * (1 + x * x + y * y) ** 1.5)
        v = r.valid
        assert (v & (r.H > 0.05)).sum() > 1000 and (v & (r.H < -0.05)).sum() > 1000
        strong = v & (np.abs(Ht) > 0.02)
        assert np.all(np.sign(r.H[strong]) == np.sign(Ht[strong]))
        # |H| <= 0.18 here; flat 64 x 64 faces: measured median error 4e-4, max 2.6e-3
        err = np.abs(r.H - Ht)[v]
        assert np.median(err) < 1e-3 and err.max() < 6e-3
        # red where H > 0, blue where H < 0
        pos, neg = v & (r.H > 0.05), v & (r.H < -0.05)
        assert np.all(r.rgba[pos][:, 0] > r.rgba[pos][:, 2]) and np.all(r.rgba[neg][:, 2] > r.rgba[neg][:, 0])


def test_plane_is_exactly_zero(host):
    m = S.plane(8, 8)
    c = FAR
    view = look_at(c + [1.0, -3.0, 2.0], c)
    r = render_mean_curvature(host, [(m.vertices + c, m.normals, m.faces)], view, P, SIZE, SIZE, h_range=1.0)
    assert r.valid.sum() > 3000
    assert np.all(r.H == 0)
    assert np.allclose(r.rgba[r.valid], [*diverging_colormap(0.0), 0.85], atol=1e-6)


def test_colour_map_and_ranges(host):
    _, mesh, view = sphere_scene(R=0.5)
    fixed = render_mean_curvature(host, [mesh], view, P, SIZE, SIZE, h_range=8.0)  # H ~ 2 -> t ~ 0.25
    v = fixed.valid
    assert fixed.range == 8.0 and not fixed.auto_range
    assert np.abs(fixed.rgba[v][:, :3] - diverging_colormap(fixed.H[v] / 8.0)).max() < 1e-5
    assert np.allclose(
        diverging_colormap(np.array([-2.0, -1, 0, 1, 2])),
        [[0x21 / 255, 0x66 / 255, 0xAC / 255]] * 2
        + [[0xF7 / 255] * 3]
        + [[0xB2 / 255, 0x18 / 255, 0x2B / 255]] * 2,
    )
    # automatic: the sphere's screen rectangle is smaller than 128 x 128, so every pixel of it is
    # sampled and the range is numpy's percentile of exactly these values
    auto = render_mean_curvature(host, [mesh], view, P, SIZE, SIZE)
    assert auto.auto_range
    assert auto.range == pytest.approx(float(np.percentile(np.abs(auto.H[auto.valid]), 95)), rel=1e-12)
    # a coarse sample (8 x 8 over the rectangle) still lands inside the spread of |H|
    coarse = render_mean_curvature(host, [mesh], view, P, SIZE, SIZE, sample=8)
    hv = np.abs(auto.H[auto.valid])
    assert hv.min() <= coarse.range <= hv.max()
    with pytest.raises(ValueError, match="positive"):
        render_mean_curvature(host, [mesh], view, P, 8, 8, h_range=0.0)


def test_viewport_path_matches_and_culling_changes_nothing(host):
    """The viewport's path (RGBA only, clears limited to the meshes' rectangle, two frames of
    different views into the same targets) gives the full path's overlay; culling the hidden side
    of a closed mesh gives the same image as drawing both sides."""
    tor = S.torus(64, 32, 1.0, 0.4)
    assert hidden_side(tor.vertices, tor.faces) == "back"
    assert hidden_side(tor.vertices, tor.faces[:, ::-1]) == "front"
    assert hidden_side(tor.vertices, tor.faces[:-1]) is None  # a hole
    sad = S.saddle(8, 8)
    assert hidden_side(sad.vertices, sad.faces) is None
    views = [look_at([0.2, -3.0, 1.5], [0, 0, 0]), look_at([2.0, 2.0, 2.0], [0.5, 0, 0])]
    P2 = perspective(fovy_deg=60.0)
    full = MeanCurvatureOverlay(host)
    both = MeanCurvatureOverlay(host, cull=False)
    vp = MeanCurvatureOverlay(host, keep_h=False)
    try:
        meshes = [o.upload(tor.vertices, tor.normals, tor.faces) for o in (full, both, vp)]
        assert meshes[0].hidden_side == "back" and meshes[1].hidden_side is None
        for view in views:
            full.render([meshes[0]], view, P2, SIZE, SIZE)
            a = full.read()
            both.render([meshes[1]], view, P2, SIZE, SIZE)
            b = both.read()
            assert full._cull_mode(meshes[0], P2 @ view, False) == "back"
            assert np.array_equal(a.rgba, b.rgba) and np.array_equal(a.H, b.H)
            vp.render([meshes[2]], view, P2, SIZE, SIZE)
            assert np.array_equal(host.read_texture(vp.t_rgba), a.rgba)
        assert vp.last_rect != (0, 0, SIZE, SIZE)  # the rectangle path was the one taken
        with pytest.raises(RuntimeError, match="keep_h"):
            vp.read()
        # a camera inside the torus' bounding box: the near plane clips it, both sides are drawn
        inside = look_at([0.0, 0.0, 0.1], [1.0, 0.0, 0.0])
        assert full._cull_mode(meshes[0], P2 @ inside, False) == "none"
        # nothing in view: a transparent overlay, no error
        away = look_at([0.0, -3.0, 0.0], [0.0, -6.0, 0.0])
        vp.render([meshes[2]], away, P2, SIZE, SIZE)
        assert not host.read_texture(vp.t_rgba).any()
    finally:
        for o in (full, both, vp):
            o.close()


def test_bad_input():
    h = host_or_skip("moderngl")
    m = S.plane(2, 2)
    view = look_at([0, 0, 3], [0, 0, 0], up=(0, 1, 0))
    with pytest.raises(ValueError, match="no faces"):
        render_mean_curvature(h, [(m.vertices, m.normals, np.zeros((0, 3), int))], view, P, 8, 8)
    with pytest.raises(ValueError, match="normals for"):
        render_mean_curvature(h, [(m.vertices, m.normals[:2], m.faces)], view, P, 8, 8)
    bad = m.vertices.copy()
    bad[0, 0] = np.inf
    with pytest.raises(ValueError, match="non-finite"):
        render_mean_curvature(h, [(bad, m.normals, m.faces)], view, P, 8, 8)
    with pytest.raises(ValueError, match="4x4"):
        render_mean_curvature(h, [(m.vertices, m.normals, m.faces)], view[:3], P, 8, 8)
    # no meshes: nothing valid, nothing drawn
    r = render_mean_curvature(h, [], view, P, 8, 8)
    assert not r.valid.any() and not r.rgba.any()


def test_hosts_agree():
    hs = [make_host(n) for n in HOST_NAMES]
    if any(isinstance(h, str) for h in hs):
        pytest.skip("needs both hosts")
    big, small = S.sphere(48, 24, R=1.0), S.torus(48, 24, 0.3, 0.1)
    meshes = [
        (big.vertices, big.normals, big.faces),
        (small.vertices + [0.2, -1.5, 0.2], small.normals, small.faces),
    ]
    view = look_at([0.5, -4.5, 1.0], [0, 0, 0])
    a, b = (render_mean_curvature(h, meshes, view, P, SIZE, SIZE) for h in hs)
    assert np.array_equal(a.valid, b.valid) and np.array_equal(a.mesh, b.mesh)
    assert np.array_equal(a.triplets, b.triplets)
    eps = np.finfo(np.float32).eps
    same = a.H == b.H
    assert same.mean() > 0.99
    assert np.all(np.abs(a.H - b.H) <= 8 * eps * np.maximum(np.abs(a.H), np.abs(b.H)))
    assert np.abs(a.rgba - b.rgba).max() <= 1e-6 and a.range == pytest.approx(b.range, rel=8 * eps)


# --------------------------------------------------------------------------------------------
# the Blender side
# --------------------------------------------------------------------------------------------
@pytest.fixture
def blender_overlay():
    bpy = pytest.importorskip("bpy")
    import caustic_addon
    from caustic_addon.ui import overlay

    caustic_addon.register()
    try:
        yield bpy, overlay
    finally:
        caustic_addon.unregister()


def _ours(handlers, fn):
    return [h for h in handlers if getattr(h, "__qualname__", None) == fn.__qualname__]


def test_register_twice_unregister_leaves_no_handler():
    bpy = pytest.importorskip("bpy")
    import caustic_addon
    from caustic_addon.ui import overlay

    added, removed = [], []
    space = bpy.types.SpaceView3D
    real_add, real_remove = space.draw_handler_add, space.draw_handler_remove

    def add(*a):
        h = real_add(*a)
        if a[0] is overlay._draw_callback:  # the overlay's (the caustic preview adds its own)
            added.append(h)
        return h

    def remove(h, region):
        real_remove(h, region)
        if h in added:
            removed.append(h)

    space.draw_handler_add, space.draw_handler_remove = add, remove
    try:
        for _ in range(2):
            caustic_addon.register()
            overlay.register()  # a second register of the module alone, too
            assert len(_ours(bpy.app.handlers.load_pre, overlay._on_load_pre)) == 1
            assert len(_ours(bpy.app.handlers.depsgraph_update_post, overlay._on_depsgraph_update)) == 1
            assert hasattr(bpy.types.Scene, "caustic_overlay")
            funcs = bpy.types.VIEW3D_PT_overlay.draw._draw_funcs  # Blender's own, ours, the preview's
            assert [f for f in funcs if f is overlay.draw_popover] == [overlay.draw_popover]
            caustic_addon.unregister()
            assert not _ours(bpy.app.handlers.load_pre, overlay._on_load_pre)
            assert not _ours(bpy.app.handlers.depsgraph_update_post, overlay._on_depsgraph_update)
            assert not hasattr(bpy.types.Scene, "caustic_overlay")
            assert overlay.draw_popover not in bpy.types.VIEW3D_PT_overlay.draw._draw_funcs
    finally:
        space.draw_handler_add, space.draw_handler_remove = real_add, real_remove
    assert len(added) == 4 and len(removed) == 4  # every handler added was removed
    for h in added:  # and Blender agrees: none is left to remove
        with pytest.raises(ValueError):
            real_remove(h, "WINDOW")


def _sphere_object(bpy, name="overlay_sphere", R=0.5, location=(0.0, 0.0, 0.0)):
    m = S.sphere(48, 24, R=R)
    me = bpy.data.meshes.new(name)
    me.from_pydata(m.vertices.tolist(), [], m.faces.tolist())
    me.shade_smooth()
    obj = bpy.data.objects.new(name, me)
    obj.location = location
    bpy.context.scene.collection.objects.link(obj)
    return obj


def test_draw_overlay_into_an_offscreen_buffer(blender_overlay):
    """The draw handler's function blends the overlay over whatever the framebuffer holds: red over
    the sphere (H = 1/R > 0), the grey background untouched; cached until the object changes."""
    bpy, overlay = blender_overlay
    host_or_skip("blender")
    import gpu

    obj = _sphere_object(bpy, location=(2.0, 1.0, 0.5))
    try:
        dg = bpy.context.evaluated_depsgraph_get()
        view = look_at(np.array([2.0, 1.0, 0.5]) + [0.0, -1.8, 0.3], [2.0, 1.0, 0.5])
        settings = bpy.context.scene.caustic_overlay
        settings.range_mode, settings.range, settings.opacity = "FIXED", 2.0, 1.0
        off = gpu.types.GPUOffScreen(64, 64, format="RGBA32F")
        try:
            with off.bind():
                fb = gpu.state.active_framebuffer_get()
                fb.clear(color=(0.5, 0.5, 0.5, 1.0))
                rng = overlay.draw_overlay(dg, [obj], view, P, 64, 64, settings)
                assert tuple(gpu.state.viewport_get()) == (0, 0, 64, 64)  # restored
                buf = fb.read_color(0, 0, 64, 64, 4, 0, "FLOAT")
            buf.dimensions = 64 * 64 * 4
            img = np.array(buf, dtype=np.float32).reshape(64, 64, 4)
        finally:
            off.free()
        assert rng == 2.0
        red = np.all(np.abs(img[..., :3] - diverging_colormap(1.0)) < 2e-3, axis=-1)
        grey = np.all(img[..., :3] == np.float32(0.5), axis=-1)
        assert red.sum() > 400 and grey.sum() > 1000 and (red | grey).mean() > 0.95
        assert img[32, 32, 0] > img[32, 32, 2]  # the centre of the view is on the sphere
        # cached: a second frame reuses the upload, a move re-uploads
        (key,) = overlay._state.cache
        first = overlay._state.cache[key][0]
        overlay.draw_overlay(dg, [obj], view, P, 64, 64, settings)
        assert overlay._state.cache[key][0] is first
        obj.location.x += 0.1
        dg = bpy.context.evaluated_depsgraph_get()
        dg.update()
        overlay.draw_overlay(dg, [obj], view, P, 64, 64, settings)
        moved = overlay._state.cache[key][0]
        assert moved is not first
        # an edit of the geometry alone (same matrix): the depsgraph handler marks it dirty
        obj.data.vertices[0].co.z += 0.01
        obj.data.update()
        bpy.context.view_layer.update()
        assert key in overlay._state.dirty
        overlay.draw_overlay(bpy.context.evaluated_depsgraph_get(), [obj], view, P, 64, 64, settings)
        assert overlay._state.cache[key][0] is not moved and key not in overlay._state.dirty
        # an object that is no longer drawn leaves the cache
        overlay.draw_overlay(bpy.context.evaluated_depsgraph_get(), [], view, P, 64, 64, settings)
        assert not overlay._state.cache
        overlay.draw_overlay(bpy.context.evaluated_depsgraph_get(), [obj], view, P, 64, 64, settings)
        # loading a file frees the GPU state, and the handlers stay for the next file
        assert overlay._state.overlay is not None and overlay._state.cache
        name = obj.name
        bpy.ops.wm.read_homefile(use_empty=True)
        obj = bpy.data.objects.get(name)  # None: the old file's objects are gone
        assert overlay._state.overlay is None and not overlay._state.cache and overlay._state.host is None
        assert _ours(bpy.app.handlers.load_pre, overlay._on_load_pre)
        assert _ours(bpy.app.handlers.depsgraph_update_post, overlay._on_depsgraph_update)
    finally:
        if obj is not None:
            bpy.data.objects.remove(obj)


def test_benchmark_rows():
    """``bench curvature --gpu``'s overlay rows: one per host and mesh, finite times, sphere error
    columns from the analytic truth."""
    host_or_skip("moderngl")
    from caustic_addon.bench.curvature import Case
    from caustic_addon.bench.gpu_overlay import overlay_rows

    m = S.sphere(32, 16)
    cases = [
        Case("sphere 32x32", m.vertices, m.faces, truth=m),
        Case("lump", m.vertices * [1, 1, 0.5], m.faces),
    ]
    notes = []
    rows = overlay_rows(cases, repeat=1, notes=notes, quick=True, host_names=("moderngl",))
    assert [r.mesh for r in rows] == ["sphere 32x32", "lump"]
    assert all(np.isfinite(r.ms) and r.ms > 0 and r.method == "ovl270p mgl" for r in rows)
    # the flat faces of 32 x 16 lie up to 1 - cos(0.139) = 9.6e-3 R inside the sphere (check_sphere)
    assert rows[0].H is not None and rows[0].H[0] < 1e-2 and rows[1].H is None
    assert rows[0].invalid > 0 and "cull back" in rows[0].note
    assert any("overlay rows" in n for n in notes)

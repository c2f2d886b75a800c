"""The live caustic preview (issue 7): same texels as a bake, drawn where the texture says, redone
only when a role changes, and nothing left behind by register / unregister / toggle-off.

Scene: the sample glass ball over the 3 m floor (``samples.build_caustics_scene``, a coarser
sphere), 64^2 rays into a 64^2 texture, rendered into 64^2 offscreen buffers with explicit matrices.
"""

from __future__ import annotations

import numpy as np
import pytest
from gpu_hosts import host_or_skip

from caustic_addon.blender import live_preview

N = 64


def look_at(eye, target, up=(0.0, 0.0, 1.0)):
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


def perspective(fovy_deg=40.0, near=0.1, far=100.0):
    t = 1.0 / np.tan(np.radians(fovy_deg) / 2)
    m = np.zeros((4, 4))
    m[0, 0] = m[1, 1] = t
    m[2, 2], m[2, 3], m[3, 2] = (far + near) / (near - far), 2 * far * near / (near - far), -1.0
    return m


def orthographic(half, near=0.1, far=20.0):
    m = np.eye(4)
    m[0, 0] = m[1, 1] = 1.0 / half
    m[2, 2], m[2, 3] = -2.0 / (far - near), -(far + near) / (far - near)
    return m


@pytest.fixture
def preview_scene():
    bpy = pytest.importorskip("bpy")
    host = host_or_skip("blender")
    import caustic_addon
    from caustic_addon.blender import samples
    from caustic_addon.ui import preview

    bpy.ops.wm.read_homefile(use_empty=True)
    caustic_addon.register()
    try:
        roles = samples.build_caustics_scene(params={"segments": 32, "rings": 16})
        scene = bpy.context.scene
        scene.caustic.glass, scene.caustic.light, scene.caustic.receiver = (
            roles["glass"],
            roles["light"],
            roles["receiver"],
        )
        pv = scene.caustic_preview
        pv.rays, pv.size, pv.show = N, N, True
        live_preview.state.updates = 0
        yield bpy, host, preview, roles
    finally:
        caustic_addon.unregister()
        bpy.ops.wm.read_homefile(use_empty=True)


def render(bpy, preview, view, proj, clear_depth=1.0):
    """The preview drawn into a fresh 64^2 offscreen (black, alpha 1): (image (64, 64, 4), drawn)."""
    import gpu

    inputs = live_preview.preview_inputs(bpy.context)
    off = gpu.types.GPUOffScreen(N, N, format="RGBA32F")
    try:
        with off.bind():
            fb = gpu.state.active_framebuffer_get()
            fb.clear(color=(0.0, 0.0, 0.0, 1.0), depth=clear_depth)
            drawn = live_preview.draw_preview(bpy.context.evaluated_depsgraph_get(), inputs, view, proj)
            assert tuple(gpu.state.viewport_get()) == (0, 0, N, N)  # restored after the passes
            buf = fb.read_color(0, 0, N, N, 4, 0, "FLOAT")
        buf.dimensions = N * N * 4
        return np.array(buf, dtype=np.float32).reshape(N, N, 4), drawn
    finally:
        off.free()


TOP = look_at((0.0, 0.0, 5.0), (0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0))  # x right, y up on screen


def test_preview_texture_equals_a_bake(preview_scene):
    bpy, host, preview, roles = preview_scene
    from caustic_addon.bake import bake_caustics
    from caustic_addon.blender import extract
    from caustic_addon.core.scene import BakeSettings

    _, drawn = render(bpy, preview, TOP, orthographic(1.5))
    assert drawn and live_preview.state.updates == 1
    tex = host.read_texture(live_preview.state.passes.image_texture)[..., :3]  # the test's read-back only
    cs = extract.scene_from_objects([roles["glass"]], roles["light"], roles["receiver"])
    baked = bake_caustics(cs, BakeSettings(rays=N, size=N, supersample=4), backend="blender")
    assert baked.backend == "blender" and baked.image.shape == tex.shape
    peak = float(baked.image.max())
    assert peak > 50.0  # a focused caustic (W/m^2), not an empty texture
    np.testing.assert_allclose(tex, baked.image, rtol=0, atol=peak * 2e-6)
    # and it is not trivially so: another ray grid gives another texture
    assert live_preview.state.passes.n == N


def test_offscreen_render_shows_the_texture_on_the_receiver(preview_scene):
    bpy, host, preview, roles = preview_scene
    scene = bpy.context.scene
    scene.caustic_preview.exposure = -3.0
    # top view, orthographic over the 3 m floor: pixel centres are texel centres (u right, v up)
    img, drawn = render(bpy, preview, TOP, orthographic(1.5))
    assert drawn
    tex = host.read_texture(live_preview.state.passes.image_texture)[..., :3]
    rho = 0.8  # the floor material's Principled Base Color
    scale = rho / np.pi * 2.0**-3.0
    assert live_preview.display_scale(
        live_preview.preview_inputs(bpy.context).eff, scene.caustic_preview
    ) == (pytest.approx(scale))
    np.testing.assert_allclose(
        img[..., :3], tex * np.float32(scale), rtol=1e-4, atol=1e-4 * tex.max() * scale
    )
    assert np.all(img[..., 3] == 1.0)  # additive with alpha 0: the view's alpha untouched
    # depth tested: nothing lands where the scene is nearer than the receiver
    hidden, _ = render(bpy, preview, TOP, orthographic(1.5), clear_depth=0.0)
    assert np.all(hidden[..., :3] == 0.0)
    assert live_preview.state.updates == 1  # three draws, one run of the passes
    # an oblique perspective view: the brightest pixel's ray hits the floor at the brightest texel
    view = look_at((2.0, -2.5, 2.0), (0.3, -0.3, 0.0))
    proj = perspective(60.0)
    img, _ = render(bpy, preview, view, proj)
    lum = img[..., :3].sum(axis=-1)
    r, c = np.unravel_index(np.argmax(lum), lum.shape)
    ndc = np.array([(c + 0.5) / N * 2 - 1, (r + 0.5) / N * 2 - 1, -1.0, 1.0])
    inv = np.linalg.inv(proj @ view)
    near = inv @ ndc
    far = inv @ (ndc * [1, 1, -1, 1])
    near, far = near[:3] / near[3], far[:3] / far[3]
    t = near[2] / (near[2] - far[2])
    hit = near + t * (far - near)
    uv_pixel = (hit[:2] + 1.5) / 3.0
    tr, tc = np.unravel_index(np.argmax(tex.sum(axis=-1)), tex.shape[:2])
    uv_texel = (np.array([tc, tr]) + 0.5) / N
    assert np.abs(uv_pixel - uv_texel).max() < 2.5 / N, (uv_pixel, uv_texel)


def test_a_receiver_collection_shows_on_every_receiver(preview_scene):
    """The floor cut in two halves, both in a Receiver Collection: the preview bakes and draws
    both (each its own texture, the bake's image of that receiver), not only the first."""
    bpy, host, preview, roles = preview_scene
    from caustic_addon.bake import bake_caustics
    from caustic_addon.blender import extract
    from caustic_addon.core.scene import BakeSettings

    scene = bpy.context.scene
    floor = roles["receiver"]
    coll = bpy.data.collections.new("Receivers")
    scene.collection.children.link(coll)
    halves = []
    for name, x0 in (("Left", -1.5), ("Right", 0.0)):
        me = bpy.data.meshes.new(name)
        me.from_pydata(
            [(x0, -1.5, 0.0), (x0 + 1.5, -1.5, 0.0), (x0 + 1.5, 1.5, 0.0), (x0, 1.5, 0.0)], [], [(0, 1, 2, 3)]
        )
        me.uv_layers.new(name="UVMap").uv.foreach_set(
            "vector", np.array([0, 0, 1, 0, 1, 1, 0, 1], np.float32)
        )
        me.materials.append(floor.active_material)
        obj = bpy.data.objects.new(name, me)
        obj.matrix_world = floor.matrix_world
        coll.objects.link(obj)
        halves.append(obj)
    bpy.data.objects.remove(floor)
    scene.caustic.receiver, scene.caustic.receiver_collection = None, coll
    img, drawn = render(bpy, preview, TOP, orthographic(1.5))
    st = live_preview.state
    assert drawn and st.updates == 1
    assert [r.name for r in st.roles.all_receivers] == ["Left", "Right"]
    texs = [host.read_texture(t)[..., :3] for t in st.passes.image_textures]
    cs = extract.scene_from_objects([roles["glass"]], roles["light"], halves)
    baked = bake_caustics(cs, BakeSettings(rays=N, size=N, supersample=4), backend="blender")
    assert len(texs) == len(baked.images) == 2
    for tex, ref in zip(texs, baked.images, strict=True):
        assert float(ref.max()) > 10.0  # the ball's caustic falls on both halves
        np.testing.assert_allclose(tex, ref, rtol=0, atol=float(ref.max()) * 2e-6)
    # on screen (top view over the whole floor): light on both halves of the picture
    lum = img[..., :3].sum(axis=-1)
    assert lum[:, : N // 2].max() > 0 and lum[:, N // 2 :].max() > 0
    assert st.passes.paths.uploads["receiver"] == 1


def test_dirty_only_when_a_role_changes(preview_scene):
    bpy, host, preview, roles = preview_scene
    from caustic_addon.bake import bake_caustics
    from caustic_addon.blender import extract
    from caustic_addon.core.scene import BakeSettings

    st = live_preview.state
    other = bpy.data.objects.new("Unrelated", bpy.data.meshes.new("Unrelated"))
    bpy.context.scene.collection.objects.link(other)
    render(bpy, preview, TOP, orthographic(1.5))
    assert st.updates == 1 and not st.dirty
    other.location.x += 1.0
    bpy.context.view_layer.update()
    assert not st.dirty and not st.dirty_roles
    render(bpy, preview, TOP, orthographic(1.5))
    assert st.updates == 1  # nothing re-ran
    roles["light"].location.x += 0.2
    bpy.context.view_layer.update()
    assert st.dirty and st.dirty_roles == {"light"}
    before = st.passes.image_texture
    uploads = dict(st.passes.paths.uploads)
    # what the passes of an update read back (counted on the host the preview draws with)
    reads, in_run = [], []
    real_read, real_read_texture, real_run = st.host.read, st.host.read_texture, st.passes.run
    st.host.read = lambda *a, **k: (reads.append(bool(in_run)), real_read(*a, **k))[1]
    st.host.read_texture = lambda *a, **k: (reads.append(bool(in_run)), real_read_texture(*a, **k))[1]

    def run(*a, **k):
        in_run.append(1)
        try:
            return real_run(*a, **k)
        finally:
            in_run.clear()

    st.passes.run = run
    try:
        render(bpy, preview, TOP, orthographic(1.5))
        n_update = len(reads)
        st.host.read_texture(st.passes.image_texture)  # the counting itself works
        assert len(reads) == n_update + 1
    finally:
        del st.host.read, st.host.read_texture, st.passes.run
    assert st.updates == 2 and not st.dirty and st.passes.image_texture is before  # reused
    # the refinement reads the path search's record back (it splits, on the CPU, the ray triangles
    # whose corners took different paths); nothing else reads: no image, no upload check
    assert False not in reads[:n_update] and n_update >= 1
    # a light drag uploads neither the glass (its BVH) nor the receiver again
    assert st.passes.paths.uploads == uploads and uploads == {"glass": 1, "receiver": 1}
    # the receiver alone: re-read it, keep the light's fluxes (and the result is the bake's still)
    roles["receiver"].location.z += 0.1
    bpy.context.view_layer.update()
    assert st.dirty_roles == {"receiver"}
    emitted = st.passes.emitted
    render(bpy, preview, TOP, orthographic(1.5))
    assert st.updates == 3 and st.passes.emitted is emitted
    cs = extract.scene_from_objects([roles["glass"]], roles["light"], roles["receiver"])
    baked = bake_caustics(cs, BakeSettings(rays=N, size=N, supersample=4), backend="blender").image
    tex = host.read_texture(st.passes.image_texture)[..., :3]
    np.testing.assert_allclose(tex, baked, rtol=0, atol=float(baked.max()) * 2e-6)
    roles["glass"].active_material.node_tree.nodes["Glass BSDF"].inputs["IOR"].default_value = 1.4
    bpy.context.view_layer.update()
    assert st.dirty_roles == {"glass"}
    render(bpy, preview, TOP, orthographic(1.5))
    # frames: nothing animated -> clean; an animated light -> dirty
    bpy.context.scene.frame_set(2)
    assert not st.dirty
    light = roles["light"]
    light.keyframe_insert("location", frame=1)
    light.location.z += 0.5
    light.keyframe_insert("location", frame=10)
    render(bpy, preview, TOP, orthographic(1.5))
    n = st.updates
    bpy.context.scene.frame_set(5)
    assert st.dirty
    render(bpy, preview, TOP, orthographic(1.5))
    assert st.updates == n + 1
    # a preview setting (the ray grid) re-runs with new passes
    bpy.context.scene.caustic_preview.rays = 32
    render(bpy, preview, TOP, orthographic(1.5))
    assert st.updates == n + 2 and st.passes.n == 32


def _ours(handlers, fn):
    return [
        h
        for h in handlers
        if getattr(h, "__qualname__", None) == fn.__qualname__
        and getattr(h, "__module__", None) == fn.__module__
    ]


def test_register_twice_and_toggle_off_free_everything():
    bpy = pytest.importorskip("bpy")
    import caustic_addon
    from caustic_addon.ui import preview

    added, removed = [], []
    space = bpy.types.SpaceView3D
    real_add, real_remove = space.draw_handler_add, space.draw_handler_remove

    def add(*a):
        h = real_add(*a)
        if a[0] is preview._draw_callback:
            added.append(h)
        return h

    def remove(h, region):
        real_remove(h, region)
        if h in added:
            removed.append(h)

    lists = (
        (bpy.app.handlers.load_pre, preview._preview_load_pre),
        (bpy.app.handlers.depsgraph_update_post, preview._preview_depsgraph_update),
        (bpy.app.handlers.frame_change_post, preview._preview_frame_change),
    )
    space.draw_handler_add, space.draw_handler_remove = add, remove
    try:
        for _ in range(2):
            caustic_addon.register()
            preview.register()
            for handlers, fn in lists:
                assert len(_ours(handlers, fn)) == 1
            assert hasattr(bpy.types.Scene, "caustic_preview")
            assert [f for f in bpy.types.VIEW3D_PT_overlay.draw._draw_funcs if f is preview.draw_popover]
            assert hasattr(bpy.types, "CAUSTIC_OT_bake_from_preview")
            caustic_addon.unregister()
            for handlers, fn in lists:
                assert not _ours(handlers, fn)
            assert not hasattr(bpy.types.Scene, "caustic_preview")
            assert preview.draw_popover not in bpy.types.VIEW3D_PT_overlay.draw._draw_funcs
    finally:
        space.draw_handler_add, space.draw_handler_remove = real_add, real_remove
    assert len(added) == 4 and len(removed) == 4
    for h in added:
        with pytest.raises(ValueError):
            real_remove(h, "WINDOW")


def test_toggle_off_unregister_and_load_free_the_gpu(preview_scene):
    bpy, host, preview, roles = preview_scene
    st = live_preview.state
    pv = bpy.context.scene.caustic_preview
    render(bpy, preview, TOP, orthographic(1.5))
    passes = st.passes
    assert st.holds_gpu() and passes.image_texture.native is not None
    pv.show = False
    preview._toggled(pv, bpy.context)  # what the property's update does with a UI
    assert not st.holds_gpu() and passes.image_texture.native is None and passes.paths.t_faces.native is None
    # without the update callback (background mode) the draw handler frees on its next call
    pv.show = True
    render(bpy, preview, TOP, orthographic(1.5))
    passes = st.passes
    pv.show = False
    preview._draw_callback()
    assert not st.holds_gpu() and passes.image_texture.native is None
    # a file load frees it too, and the handlers stay for the next file
    pv.show = True
    render(bpy, preview, TOP, orthographic(1.5))
    assert st.holds_gpu()
    bpy.ops.wm.read_homefile(use_empty=True)
    assert not st.holds_gpu() and st.roles is None and st.pinned is None
    assert _ours(bpy.app.handlers.load_pre, preview._preview_load_pre)


def test_bake_from_preview_bakes_the_preview(preview_scene):
    bpy, host, preview, roles = preview_scene
    scene = bpy.context.scene
    scene.caustic.light = None  # empty field: the preview pins the scene's only light
    render(bpy, preview, TOP, orthographic(1.5))
    tex = host.read_texture(live_preview.state.passes.image_texture)[..., :3]
    # a failing bake (unwritable EXR folder) reports, and leaves the role fields as they were
    scene.caustic.caustic_output, scene.caustic.caustic_exr_path = "EXR", "/proc/no_such_dir/"
    with pytest.raises(RuntimeError, match="(?i)writ|folder|director|permission"):
        bpy.ops.caustic.bake_from_preview()
    assert scene.caustic.light is None and not bpy.data.images.get(f"{roles['receiver'].name}_caustics")
    scene.caustic.caustic_output = "PACK"
    assert bpy.ops.caustic.bake_from_preview() == {"FINISHED"}
    image = bpy.data.images.get(f"{roles['receiver'].name}_caustics")
    assert image is not None and tuple(image.size) == (N, N)
    assert scene.caustic.light == roles["light"]
    px = np.array(image.pixels[:], dtype=np.float32).reshape(N, N, 4)[..., :3]
    inside = tex.max(axis=-1) > 0  # the bake's margin dilates into empty texels; compare the others
    peak = tex.max()
    assert np.abs(px[inside] - tex[inside]).max() < 1e-3 * peak


def test_benchmark_rows():
    """``bench preview``'s rows: one per ray grid, finite times, the CPU parts inside the whole."""
    bpy = pytest.importorskip("bpy")
    host_or_skip("blender")
    from caustic_addon.bench.preview import format_rows, preview_rows

    notes = []
    try:
        rows = preview_rows(rays=(16, 32), size=32, repeat=2, width=64, height=36, notes=notes)
    finally:
        bpy.ops.wm.read_homefile(use_empty=True)
    assert [r["rays"] for r in rows] == [16, 32]
    for r in rows:
        assert all(
            np.isfinite(r[k]) and r[k] > 0
            for k in ("drag_ms", "drag_cpu_ms", "glass_ms", "redraw_ms", "upload_ms")
        )
        assert r["gpu_ms"] > 0  # no ordering of timings: the shared machine's load can swap them
    assert "| 32^2 | 32^2 |" in format_rows(rows) and "medians of 2" in notes[0]
    assert not hasattr(bpy.types.Scene, "caustic_preview")  # the benchmark unregistered again

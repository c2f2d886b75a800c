"""The add-on as an artist uses it (issue 5): roles on the scene, settings, results in the material,
removal, the glass's shadow, frame ranges, preferences.

Through ``bpy`` in-process. Most tests run against a stand-in for ``caustic_addon.bake`` that
returns a known image (row r = r), so they test the plumbing fast; one test runs the real numpy
bake of a small grid.
"""

import filecmp
import os
import sys
import types

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import caustic_addon  # noqa: E402
from caustic_addon.blender import caustic_bake, imageio, samples  # noqa: E402
from caustic_addon.core.scene import BakeResult, SceneError  # noqa: E402
from caustic_addon.ui import caustic_operators, preferences  # noqa: E402


class _FakeBake:
    def __init__(self):
        self.calls = []

    def __call__(self, scene, settings, backend="auto"):
        self.calls.append((scene, settings, backend))
        n = settings.size
        img = np.repeat(np.arange(n, dtype=np.float32)[:, None, None], n, axis=1).repeat(3, axis=2)
        return BakeResult(img, 10.0, 9.0, 1.0, seconds=0.01, rays=settings.rays, size=n, backend="fake")


@pytest.fixture
def fake_bake(monkeypatch):
    fake = _FakeBake()
    module = types.ModuleType("caustic_addon.bake")
    module.bake_caustics = fake
    monkeypatch.setitem(sys.modules, "caustic_addon.bake", module)
    return fake


@pytest.fixture
def scene():
    """The glass-on-floor sample built in memory, the add-on registered, the roles selected."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    caustic_addon.register()
    objs = samples.build_caustics_scene(bpy.context.scene)
    yield objs
    caustic_addon.unregister()


class _Op:
    """Stands in for an operator instance (records reports) to call execute() directly."""

    def __init__(self, **props):
        self.reports = []
        self.__dict__.update(props)

    def report(self, kind, message):
        self.reports.append((set(kind), message))


def _tree_state(mat):
    """Nodes (name, type, location, parent, input values) and links of a material, comparable."""
    tree = mat.node_tree
    nodes = []
    for n in sorted(tree.nodes, key=lambda n: n.name):
        values = []
        for sock in n.inputs:
            v = getattr(sock, "default_value", None)
            try:
                v = tuple(round(float(x), 7) for x in v)
            except TypeError:
                v = round(float(v), 7) if isinstance(v, (int, float)) else str(v)
            values.append((sock.identifier, v))
        nodes.append((n.name, n.bl_idname, tuple(round(c, 3) for c in n.location), str(n.parent), values))
    links = sorted(
        (lk.from_node.name, lk.from_socket.identifier, lk.to_node.name, lk.to_socket.identifier)
        for lk in tree.links
    )
    return nodes, links


def _summary():
    """What a .blend holds that a bake could change, for Blender versions whose saves differ anyway."""
    out = []
    for coll in ("objects", "meshes", "materials", "images", "lights", "collections", "scenes"):
        out.append((coll, sorted(i.name for i in getattr(bpy.data, coll))))
    for mat in bpy.data.materials:
        if mat.node_tree is not None:
            out.append((mat.name, _tree_state(mat)))
    for obj in bpy.data.objects:
        out.append((obj.name, sorted(obj.keys()), obj.visible_shadow, [s.name for s in obj.material_slots]))
        if obj.type == "MESH":
            out.append((obj.name, len(obj.data.vertices), [uv.name for uv in obj.data.uv_layers]))
    s = bpy.context.scene.caustic
    out.append(tuple(str(getattr(s, k)) for k in s.bl_rna.properties.keys() if k != "rna_type"))
    return out


def _prepare_for_saving():
    """Reading a setting the first time creates its storage in the scene (Blender does that; the
    panel's first redraw too): read them all before the first save, as the panel would have."""
    settings = bpy.context.scene.caustic
    for key in settings.bl_rna.properties.keys():
        getattr(settings, key)


def _save_copy(tmp_path, name):
    """Save a copy of the open file. Call it from the same place for each copy: Blender 5.0 writes
    the same bytes for the same data except for one runtime pointer of the colour-management
    settings, which holds a C stack address (4 bytes that move with the caller's stack depth)."""
    path = str(tmp_path / f"{name}.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path, copy=True, compress=False)
    return path


def _bake_op(rays=8, size=4):
    return _Op(rays=rays, size=size)


# --- roles ------------------------------------------------------------------------------------------


def test_use_selection_fills_the_role_fields_and_they_poll_by_type(scene):
    s = bpy.context.scene.caustic
    assert s.glass is None and s.light is None and s.receiver is None
    assert bpy.ops.caustic.roles_from_selection() == {"FINISHED"}
    assert (s.glass, s.light, s.receiver) == (scene["glass"], scene["light"], scene["receiver"])
    # The fields accept only meshes / lights (Blender refuses the rest through the poll function).
    props = s.bl_rna.properties
    assert props["glass"].fixed_type.identifier == "Object"
    from caustic_addon.ui.properties import _poll_light, _poll_mesh

    assert _poll_mesh(s, scene["glass"]) and not _poll_mesh(s, scene["light"])
    assert _poll_light(s, scene["light"]) and not _poll_light(s, scene["receiver"])


def test_fields_edited_by_hand_win_over_the_selection(scene, fake_bake):
    other = bpy.data.objects.new("Wall", scene["receiver"].data.copy())
    bpy.context.scene.collection.objects.link(other)
    s = bpy.context.scene.caustic
    s.receiver = other  # picked by hand; the selection still has Floor active
    assert caustic_operators.CAUSTIC_OT_bake_caustics.execute(_bake_op(), bpy.context) == {"FINISHED"}
    assert fake_bake.calls[-1][0].receiver.name == "Wall" and "Wall_caustics" in bpy.data.images


def _select(*objs, active=None):
    for o in bpy.context.view_layer.objects:
        o.select_set(o in objs)
    bpy.context.view_layer.objects.active = active


def _break(case, objs):
    """Turn the sample into one of the failing cases; returns the sentence the bake must give."""
    glass, light, floor = objs["glass"], objs["light"], objs["receiver"]
    if case == "no glass":
        _select(light, floor, active=floor)
        return "Select the glass: a mesh with a glass, transmissive or mirror material."
    if case == "no receiver":
        _select(glass, light, active=glass)
        return "Select the receiver too: a mesh with a UV map, made active."
    if case == "ambiguous receiver":
        wall = bpy.data.objects.new("Wall", floor.data.copy())
        bpy.context.scene.collection.objects.link(wall)
        _select(glass, light, floor, wall, active=glass)
        return "Several meshes could be the receiver: make the receiver the active object."
    if case == "two lights":
        sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
        bpy.context.scene.collection.objects.link(sun)
        _select(glass, light, sun, floor, active=floor)
        return "The selection has several lights (Light, Sun): pick one, or put them in a Light Collection."
    if case == "area light facing away":
        light.data.type = "AREA"
        light.rotation_euler = (np.pi, 0.0, 0.0)  # its arrow points up, away from the glass below
        bpy.context.view_layer.update()
        return (
            "The area light 'Light' faces away from the glass; turn it so that its arrow points at the glass."
        )
    if case == "no uv":
        floor.data.uv_layers.remove(floor.data.uv_layers[0])
        return "The receiver 'Floor' has no UV map: add one (UV > Unwrap) to bake into."
    if case == "empty glass":
        glass.data.clear_geometry()
        return "The glass 'GlassSphere' has no faces."
    if case == "nan":
        glass.data.vertices[0].co = (float("nan"), 0.0, 0.0)
        return "The glass 'GlassSphere' has NaN or infinite vertex coordinates."
    if case == "two glass":
        g2 = bpy.data.objects.new("Glass2", glass.data)
        bpy.context.scene.collection.objects.link(g2)
        _select(glass, g2, light, floor, active=floor)
        return "2 glass objects are selected: put them in one collection and pick it as Glass Collection."
    raise AssertionError(case)


CASES = [
    "no glass",
    "no receiver",
    "ambiguous receiver",
    "two lights",
    "area light facing away",
    "no uv",
    "empty glass",
    "nan",
    "two glass",
]


@pytest.mark.parametrize("case", CASES)
def test_each_error_is_one_sentence_in_report_and_panel_and_the_file_is_unchanged(
    scene, fake_bake, tmp_path, case
):
    expected = _break(case, scene)
    _prepare_for_saving()
    summary = _summary()
    copies = []
    for step in ("before", "before again", "bake", "after"):
        if step == "bake":
            op = _bake_op()
            assert caustic_operators.CAUSTIC_OT_bake_caustics.execute(op, bpy.context) == {"CANCELLED"}
        else:
            copies.append(_save_copy(tmp_path, step.replace(" ", "_")))
    assert op.reports == [({"ERROR"}, expected)]
    assert caustic_bake.status(bpy.context.scene) == ("ERROR", expected)
    assert not fake_bake.calls and "Floor_caustics" not in bpy.data.images
    assert _summary() == summary, "a failing bake changed the .blend"
    before, again, after = (np.fromfile(c, np.uint8) for c in copies[:3])
    if bpy.app.version >= (5, 0, 0):
        # Blender 5.0 writes the same bytes for the same data: byte-identical, or the test fails
        assert np.array_equal(before, again), "two saves of the same data differ on Blender 5.0"
        assert filecmp.cmp(copies[0], copies[2], shallow=False), "a failing bake changed the .blend"
    else:
        # Blender 4.2 writes memory addresses into the file: two saves of the same data differ in
        # pointer values (measured: the window manager's notifier queue and timers, the camera's
        # ID-properties pointer, the IDProperty blocks' addresses; which of them differ changes
        # from run to run with the allocator). The failed bake's file must hold the same blocks and
        # differ only where data was written at another address: every differing pointer either
        # moved with the block it points into, or points at runtime memory that neither file holds.
        from blend_diff import unexplained_differences

        assert before.size == after.size, "a failing bake changed the .blend's length"
        for other in (copies[1], copies[2]):
            changed = unexplained_differences(copies[0], other)
            assert all(k[3] == "runtime pointer" for k in changed), f"{other} differs: {changed}"
    if case not in ("nan",):  # the panel's cheap checks see all but NaN (found when the mesh is read)
        from caustic_addon.ui.caustic_panels import _roles_problem

        assert _roles_problem(bpy.context, bpy.context.scene.caustic) == expected


def test_several_lights_through_a_collection(scene, fake_bake):
    light = scene["light"]
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    coll = bpy.data.collections.new("Lamps")
    bpy.context.scene.collection.children.link(coll)
    coll.objects.link(light)
    coll.objects.link(sun)
    s = bpy.context.scene.caustic
    s.light_collection = coll
    assert caustic_operators.CAUSTIC_OT_bake_caustics.execute(_bake_op(), bpy.context) == {"FINISHED"}
    cs = fake_bake.calls[-1][0]
    assert sorted(L.name for L in cs.all_lights) == ["Light", "Sun"]
    assert cs.light is cs.all_lights[0]
    # a light in the collection that cannot light the glass is one sentence, naming it
    spot = bpy.data.objects.new("Spot", bpy.data.lights.new("Spot", "SPOT"))
    spot.location = (0.0, 0.0, 4.0)
    spot.rotation_euler = (np.pi, 0.0, 0.0)  # pointing up
    coll.objects.link(spot)
    bpy.context.view_layer.update()
    op = _bake_op()
    assert caustic_operators.CAUSTIC_OT_bake_caustics.execute(op, bpy.context) == {"CANCELLED"}
    assert op.reports[0][1].startswith("The spot light 'Spot' points away from the glass")
    coll.objects.unlink(spot)
    coll.objects.unlink(light)
    coll.objects.unlink(sun)
    op = _bake_op()
    assert caustic_operators.CAUSTIC_OT_bake_caustics.execute(op, bpy.context) == {"CANCELLED"}
    assert op.reports == [({"ERROR"}, "The light collection 'Lamps' has no lights.")]


def test_several_glass_through_a_collection(scene, fake_bake):
    glass = scene["glass"]
    g2 = bpy.data.objects.new("Glass2", glass.data)
    g2.location = (1.0, 0.0, 1.0)
    coll = bpy.data.collections.new("Lenses")
    bpy.context.scene.collection.children.link(coll)
    coll.objects.link(glass)
    coll.objects.link(g2)
    s = bpy.context.scene.caustic
    s.glass_collection = coll
    assert caustic_operators.CAUSTIC_OT_bake_caustics.execute(_bake_op(), bpy.context) == {"FINISHED"}
    assert sorted(g.name for g in fake_bake.calls[-1][0].glasses) == ["Glass2", "GlassSphere"]


# --- settings -----------------------------------------------------------------------------------------


def test_settings_reach_the_bake(scene, fake_bake):
    s = bpy.context.scene.caustic
    s.caustic_rays, s.caustic_size, s.epsilon = 40, 8, 1e-4
    s.use_ior_override, s.ior = True, 1.33
    s.use_absorption_override, s.absorption = True, (0.5, 0.25, 0.0)
    s.caustic_backend = "numpy"
    assert caustic_operators.CAUSTIC_OT_bake_caustics.execute(_bake_op(0, 0), bpy.context) == {"FINISHED"}
    cs, settings, backend = fake_bake.calls[-1]
    assert (settings.rays, settings.size, backend) == (40, 8, "numpy")
    assert settings.epsilon == pytest.approx(1e-4)
    np.testing.assert_allclose(cs.glasses[0].ior, 1.33)
    np.testing.assert_allclose(cs.glasses[0].absorption, (0.5, 0.25, 0.0))
    s.dispersion, s.use_ior_override = True, False
    assert caustic_operators.CAUSTIC_OT_bake_caustics.execute(_bake_op(0, 0), bpy.context) == {"FINISHED"}
    cs, settings, _ = fake_bake.calls[-1]
    r, g, b = cs.glasses[0].ior
    assert settings.dispersion and r < g < b and g == pytest.approx(1.5, abs=5e-3)


def test_energy_scale_multiplies_and_margin_dilates(scene, fake_bake):
    img = np.zeros((6, 6, 3), np.float32)
    covered = np.zeros((6, 6), bool)
    covered[2:4, 2:4] = True
    img[covered] = 5.0
    out = caustic_bake.dilate(img, covered, 1)
    assert out[1, 2, 0] == 5.0 and out[0, 0, 0] == 0.0 and out[2, 2, 0] == 5.0
    s = bpy.context.scene.caustic
    s.energy_scale = 2.0
    assert caustic_operators.CAUSTIC_OT_bake_caustics.execute(_bake_op(8, 4), bpy.context) == {"FINISHED"}
    px = imageio.blender_image_pixels(bpy.data.images["Floor_caustics"])
    np.testing.assert_array_equal(px[:, 0, 0], 2.0 * np.arange(4))


def test_dispersion_override_takes_the_one_abbe_to_ior():
    from caustic_addon.core import caustic_scenes as cs
    from caustic_addon.core import optics

    sc = cs.sphere_scene("POINT", segments=8, rings=4, ior=1.5168)
    caustic_bake.apply_overrides(sc, caustic_bake.Effective(dispersion=True, abbe=64.17))  # N-BK7
    np.testing.assert_array_equal(sc.glasses[0].ior, optics.ior_from_abbe(1.5168, 64.17))
    r, g, b = sc.glasses[0].ior
    assert r < g < b
    with pytest.raises(SceneError, match="Abbe"):
        caustic_bake.apply_overrides(
            cs.sphere_scene("POINT", segments=8, rings=4), caustic_bake.Effective(dispersion=True, abbe=0.0)
        )


def test_preferences_id_is_the_package_root_and_supplies_the_backend(scene, fake_bake):
    assert preferences.CausticPreferences.bl_idname == "caustic_addon"
    assert preferences.addon_package() == "caustic_addon"

    class Prefs:
        backend = "numpy"

    s = bpy.context.scene.caustic
    assert s.caustic_backend == "PREFERENCES"
    assert caustic_bake.effective_settings(s, Prefs()).backend == "numpy"
    assert caustic_bake.effective_settings(s, None).backend == "auto"


# --- results ------------------------------------------------------------------------------------------


def test_material_is_extended_in_one_frame_and_removal_restores_it(scene, fake_bake):
    mat = bpy.data.materials["Floor"]
    before = _tree_state(mat)
    n_images = len(bpy.data.images)
    assert caustic_operators.CAUSTIC_OT_bake_caustics.execute(_bake_op(), bpy.context) == {"FINISHED"}
    tree = mat.node_tree
    frame = tree.nodes["Caustic Bake"]
    assert frame.type == "FRAME" and "Caustic" in frame.label
    ours = [n for n in tree.nodes if n.get(caustic_bake.TAG)]
    assert {n.name for n in ours} == set(caustic_bake.NODE_NAMES)
    assert all(n.parent == frame for n in ours if n != frame)
    tex, emit, add = tree.nodes["Caustic Image"], tree.nodes["Caustic Emission"], tree.nodes["Caustic Add"]
    assert tex.image == bpy.data.images["Floor_caustics"]
    assert tree.nodes["Caustic UV"].uv_map == "UVMap"
    out = next(n for n in tree.nodes if n.type == "OUTPUT_MATERIAL")
    assert out.inputs["Surface"].links[0].from_node == add
    assert add.inputs[0].links[0].from_node.type == "BSDF_PRINCIPLED"  # what was there, kept
    assert add.inputs[1].links[0].from_node == emit and emit.inputs["Color"].links[0].from_node == tex
    assert emit.inputs["Strength"].default_value == pytest.approx(0.8 / np.pi)
    # Re-baking reuses the image and the nodes.
    state = (len(tree.nodes), len(tree.links), len(bpy.data.images))
    for _ in range(2):
        assert caustic_operators.CAUSTIC_OT_bake_caustics.execute(_bake_op(), bpy.context) == {"FINISHED"}
    assert (len(tree.nodes), len(tree.links), len(bpy.data.images)) == state
    assert bpy.ops.caustic.remove_bake() == {"FINISHED"}
    assert _tree_state(mat) == before
    assert "Floor_caustics" not in bpy.data.images and len(bpy.data.images) == n_images


def test_receiver_without_material_gets_one_and_removal_takes_it_away(scene, fake_bake):
    floor = scene["receiver"]
    floor.data.materials.clear()
    assert caustic_operators.CAUSTIC_OT_bake_caustics.execute(_bake_op(), bpy.context) == {"FINISHED"}
    assert floor.active_material.name == "Floor Caustics"
    assert bpy.ops.caustic.remove_bake() == {"FINISHED"}
    assert len(floor.data.materials) == 0 and "Floor Caustics" not in bpy.data.materials


def test_unlinked_surface_and_the_option_off(scene, fake_bake):
    mat = bpy.data.materials["Floor"]
    tree = mat.node_tree
    out = next(n for n in tree.nodes if n.type == "OUTPUT_MATERIAL")
    tree.links.remove(out.inputs["Surface"].links[0])
    before = _tree_state(mat)
    assert caustic_operators.CAUSTIC_OT_bake_caustics.execute(_bake_op(), bpy.context) == {"FINISHED"}
    assert not tree.nodes["Caustic Add"].inputs[0].is_linked
    assert caustic_bake.remove_bake(scene["receiver"])
    assert _tree_state(mat) == before
    bpy.context.scene.caustic.add_to_material = False
    assert caustic_operators.CAUSTIC_OT_bake_caustics.execute(_bake_op(), bpy.context) == {"FINISHED"}
    assert _tree_state(mat) == before and "Floor_caustics" in bpy.data.images


def test_exr_next_to_the_blend_with_a_relative_path(scene, fake_bake, tmp_path):
    s = bpy.context.scene.caustic
    s.caustic_output = "EXR"
    assert s.caustic_exr_path == "//caustics/"
    op = _bake_op()
    assert caustic_operators.CAUSTIC_OT_bake_caustics.execute(op, bpy.context) == {"CANCELLED"}
    assert op.reports[0][1] == "Save the .blend first: the EXR path '//caustics/' is relative to its folder."
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "shot.blend"))
    op = _bake_op()
    assert caustic_operators.CAUSTIC_OT_bake_caustics.execute(op, bpy.context) == {"FINISHED"}
    path = tmp_path / "caustics" / "Floor_caustics.exr"
    assert path.is_file() and str(path) in op.reports[0][1]
    back = imageio.read_exr(path)
    np.testing.assert_array_equal(back["R"][:, 0], np.arange(4))  # row 0 = v = 0 after read-back
    img = bpy.data.images["Floor_caustics"]
    assert (
        img.source == "FILE"
        and not img.packed_file
        and os.path.samefile(bpy.path.abspath(img.filepath), path)
    )
    assert [f for f in os.listdir(path.parent) if f.endswith(".partial")] == []
    # Switching back to packed reuses the image name, the material keeps pointing at it.
    s.caustic_output = "PACK"
    assert caustic_operators.CAUSTIC_OT_bake_caustics.execute(_bake_op(), bpy.context) == {"FINISHED"}
    img = bpy.data.images["Floor_caustics"]
    assert img.packed_file and bpy.data.materials["Floor"].node_tree.nodes["Caustic Image"].image == img


def test_single_bake_reports_time_and_rays(scene, fake_bake):
    op = _bake_op(rays=16, size=4)
    assert caustic_operators.CAUSTIC_OT_bake_caustics.execute(op, bpy.context) == {"FINISHED"}
    ((kind, msg),) = op.reports
    assert kind == {"INFO"} and "16x16 rays" in msg and " s (fake)" in msg and "total" in msg


def test_glass_shadow_toggle(scene):
    glass = scene["glass"]
    assert glass.visible_shadow
    bpy.context.scene.caustic.glass = glass
    assert bpy.ops.caustic.glass_shadow_toggle() == {"FINISHED"}
    assert not glass.visible_shadow
    assert bpy.ops.caustic.glass_shadow_toggle() == {"FINISHED"}
    assert glass.visible_shadow


# --- frame ranges ----------------------------------------------------------------------------------------


def _animate_light(light):
    light.location = (0.0, 0.0, 4.0)
    light.keyframe_insert("location", frame=1)
    light.location = (1.0, 0.0, 4.0)
    light.keyframe_insert("location", frame=3)


def test_frame_range_writes_a_sequence_moving_with_the_animation(scene, fake_bake, tmp_path):
    _animate_light(scene["light"])
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "anim.blend"))
    bpy.context.scene.frame_set(2)
    assert bpy.ops.caustic.bake_caustics_frames(frame_start=1, frame_end=3) == {"FINISHED"}
    files = sorted(os.listdir(tmp_path / "caustics"))
    assert files == [f"Floor_caustics.{f:04d}.exr" for f in (1, 2, 3)]
    xs = [call[0].light.position[0] for call in fake_bake.calls]
    assert xs == pytest.approx([0.0, 0.5, 1.0])
    assert bpy.context.scene.frame_current == 2  # restored
    img = bpy.data.images["Floor_caustics"]
    tex = bpy.data.materials["Floor"].node_tree.nodes["Caustic Image"]
    assert img.source == "SEQUENCE" and tex.image == img and tex.image_user.frame_duration == 3


def test_cancelled_frame_range_keeps_finished_frames_and_no_partial_file(
    scene, fake_bake, tmp_path, monkeypatch
):
    """The modal operator's step (Esc calls cancel()): headless there is no window for the modal loop
    and its timer, so the per-frame step it calls is driven here directly."""
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "anim.blend"))
    job = caustic_bake.FrameBake(bpy.context, bpy.context.scene.caustic, None, 1, 4)
    assert job.step() and job.step()
    assert job.progress == 0.5
    # The third frame fails half-way through writing: neither it nor its temporary file stays.
    real = imageio.write_exr

    def half_write(path, *a, **kw):
        with open(path, "wb") as f:
            f.write(b"half")
        raise imageio.ImageIOError(f"Cannot write '{path}': disk full.")

    monkeypatch.setattr(imageio, "write_exr", half_write)
    with pytest.raises(SceneError, match="disk full"):
        job.step()
    monkeypatch.setattr(imageio, "write_exr", real)
    job.cancel()
    files = sorted(os.listdir(tmp_path / "caustics"))
    assert files == ["Floor_caustics.0001.exr", "Floor_caustics.0002.exr"]
    assert "2 of 4 frames (cancelled)" in job.summary()
    tex = bpy.data.materials["Floor"].node_tree.nodes["Caustic Image"]
    assert tex.image_user.frame_duration == 2
    assert not job.step()  # a cancelled job does nothing more


def test_modal_operator_without_a_window_runs_every_frame(scene, fake_bake, tmp_path):
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "anim.blend"))
    op_cls = caustic_operators.CAUSTIC_OT_bake_caustics_frames
    assert {"REGISTER", "UNDO"} <= op_cls.bl_options and hasattr(op_cls, "modal")
    assert bpy.ops.caustic.bake_caustics_frames("INVOKE_DEFAULT", frame_start=2, frame_end=3) == {"FINISHED"}
    assert sorted(os.listdir(tmp_path / "caustics")) == ["Floor_caustics.0002.exr", "Floor_caustics.0003.exr"]


# --- the real bake ----------------------------------------------------------------------------------------


def test_real_bake_into_the_material(scene):
    bpy.context.scene.caustic.caustic_backend = "numpy"
    op = _bake_op(rays=48, size=24)
    assert caustic_operators.CAUSTIC_OT_bake_caustics.execute(op, bpy.context) == {"FINISHED"}, op.reports
    px = imageio.blender_image_pixels(bpy.data.images["Floor_caustics"])
    assert np.isfinite(px).all() and px[:, :, :3].max() > 0
    assert bpy.data.materials["Floor"].node_tree.nodes["Caustic Image"].image.name == "Floor_caustics"


# --- the bundled samples -------------------------------------------------------------------------------

SAMPLES = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "sample_blends")
CAUSTIC_SAMPLES = {
    "caustics_sphere.blend": "Floor",
    "caustics_water.blend": "PoolFloor",
    "caustics_ring.blend": "Table",
    "caustics_dispersion.blend": "Floor",
    "caustics_wine_glass.blend": "Table",
    "caustics_glass_of_water.blend": "Table",
}


@pytest.mark.parametrize("filename", sorted(CAUSTIC_SAMPLES))
def test_each_caustic_sample_opens_and_bakes_through_the_operators(filename):
    """Written by bpy 4.2 (make samples), opened by whichever bpy runs the suite; the roles come
    from the selection saved in the file, the bake is the real numpy one on a small grid."""
    path = os.path.join(SAMPLES, filename)
    assert os.path.getsize(path) < 2_000_000
    bpy.ops.wm.open_mainfile(filepath=path)
    caustic_addon.register()
    try:
        assert bpy.ops.caustic.roles_from_selection() == {"FINISHED"}
        s = bpy.context.scene.caustic
        assert s.receiver.name == CAUSTIC_SAMPLES[filename]
        s.caustic_backend = "numpy"
        assert bpy.ops.caustic.bake_caustics(rays=40, size=16) == {"FINISHED"}
        px = imageio.blender_image_pixels(bpy.data.images[f"{s.receiver.name}_caustics"])[:, :, :3]
        assert np.isfinite(px).all() and px.max() > 0
        if filename == "caustics_dispersion.blend":
            assert s.dispersion and len(s.glass["caustic_ior"]) == 3
            assert not np.allclose(px[..., 0], px[..., 2])  # red and blue focus apart
        if filename == "caustics_glass_of_water.blend":
            names = sorted(o.name for o in s.glass_collection.objects)
            assert names == ["Glass", "Water"]
        if filename == "caustics_ring.blend":
            from caustic_addon.blender import extract

            assert extract.read_glass(s.glass).model == "MIRROR"
    finally:
        caustic_addon.unregister()


def test_dragon_sample_is_small_credited_and_bakes_curvature():
    path = os.path.join(SAMPLES, "curvature_dragon.blend")
    assert os.path.getsize(path) < 2_000_000
    bpy.ops.wm.open_mainfile(filepath=path)
    dragon = bpy.data.objects["Dragon"]
    assert "Stanford Computer Graphics Laboratory" in dragon["credit"]
    assert "Stanford Computer Graphics Laboratory" in bpy.data.texts["CREDITS"].as_string()
    assert 10_000 < len(dragon.data.polygons) < 30_000
    caustic_addon.register()
    try:
        assert bpy.ops.caustic.bake_curvature_attributes() == {"FINISHED"}
        assert "mean_curvature" in dragon.data.attributes
    finally:
        caustic_addon.unregister()

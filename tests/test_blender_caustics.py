"""The caustic bake's Blender side: scene extraction, roles, the operator, the command line.

In-process with the ``bpy`` module. The operator tests run against a stand-in for
``caustic_addon.bake`` (a module put into ``sys.modules``) that returns a known image, so the
plumbing (roles, image orientation, re-use, reports) is tested apart from the physics; the end-to-end
tests at the bottom run the real bake once it is there.
"""

import importlib.util
import json
import os
import subprocess
import sys
import types

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import caustic_addon  # noqa: E402
from caustic_addon.blender import extract, imageio, samples  # noqa: E402
from caustic_addon.core.scene import BakeResult, SceneError  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SAMPLE = os.path.join(ROOT, "sample_blends", samples.CAUSTICS_FILE)
HAVE_BAKE = importlib.util.find_spec("caustic_addon.bake") is not None


@pytest.fixture
def empty():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy.context.scene


@pytest.fixture
def addon(empty):
    caustic_addon.register()
    yield empty
    caustic_addon.unregister()


def _dg():
    return bpy.context.evaluated_depsgraph_get()


def _material(kind, **values):
    mat = bpy.data.materials.new(kind)
    if mat.node_tree is None:
        mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    out = next(n for n in nodes if n.type == "OUTPUT_MATERIAL")
    if kind == "glass":
        node = nodes.new("ShaderNodeBsdfGlass")
    else:
        node = next(n for n in nodes if n.type == "BSDF_PRINCIPLED")
    for k, v in values.items():
        node.inputs[k].default_value = v
    links.new(node.outputs[0], out.inputs["Surface"])
    return mat


def _sphere(mat=None, segments=16, rings=8, **kw):
    bpy.ops.mesh.primitive_uv_sphere_add(segments=segments, ring_count=rings, **kw)
    obj = bpy.context.active_object
    bpy.ops.object.shade_smooth()
    if mat is not None:
        obj.data.materials.append(mat)
    return obj


def _light(kind="POINT", energy=1000.0, location=(0.0, 0.0, 5.0), **kw):
    data = bpy.data.lights.new(f"L_{kind}", kind)
    data.energy = energy
    for k, v in kw.items():
        setattr(data, k, v)
    obj = bpy.data.objects.new(f"L_{kind}", data)
    obj.location = location
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _plane(size=4.0, location=(0.0, 0.0, -2.0)):
    bpy.ops.mesh.primitive_plane_add(size=size, location=location)
    return bpy.context.active_object


# --- materials -------------------------------------------------------------------------------------


def test_ior_from_glass_bsdf_and_principled_transmission(empty):
    g = extract.glass_material(_material("glass", IOR=1.33))
    assert g.model == "SOLID" and g.ior == pytest.approx(1.33)
    p = extract.glass_material(_material("principled", **{"Transmission Weight": 1.0, "IOR": 1.7}))
    assert p.model == "SOLID" and p.ior == pytest.approx(1.7)
    # An opaque Principled BSDF is not glass.
    assert extract.glass_material(_material("principled", **{"Transmission Weight": 0.0})) is None
    m = extract.glass_material(_material("principled", Metallic=1.0, **{"Base Color": (0.9, 0.6, 0.2, 1)}))
    assert m.model == "MIRROR" and m.color == pytest.approx((0.9, 0.6, 0.2))


def test_glass_behind_a_mix_shader(empty):
    mat = bpy.data.materials.new("mixed")
    if mat.node_tree is None:
        mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    out = next(n for n in nodes if n.type == "OUTPUT_MATERIAL")
    for n in [n for n in nodes if n.type == "BSDF_PRINCIPLED"]:
        nodes.remove(n)
    mix = nodes.new("ShaderNodeMixShader")
    glass = nodes.new("ShaderNodeBsdfGlass")
    glass.inputs["IOR"].default_value = 1.45
    links.new(nodes.new("ShaderNodeBsdfTransparent").outputs[0], mix.inputs[1])
    links.new(glass.outputs[0], mix.inputs[2])
    links.new(mix.outputs[0], out.inputs["Surface"])
    assert extract.glass_material(mat).ior == pytest.approx(1.45)


# --- glass meshes ------------------------------------------------------------------------------------


def test_glass_in_world_space_with_smooth_normals(empty):
    obj = _sphere(_material("glass", IOR=1.5), radius=1.0, location=(10_000.0, -20.0, 3.0))
    obj.scale = (2.0, 2.0, 2.0)
    glass = extract.read_glass(obj, _dg())
    assert glass.vertices.dtype == np.float64
    assert glass.vertices.shape == (len(obj.data.vertices), 3)  # smooth: no vertex split
    assert glass.faces.shape == (len(obj.data.loop_triangles) or 16 * 6 + 2 * 16, 3)
    r = glass.vertices - [10_000.0, -20.0, 3.0]
    np.testing.assert_allclose(np.linalg.norm(r, axis=1), 2.0, rtol=1e-6)
    # Smooth vertex normals of a UV sphere point along the radius, outward.
    cos = np.einsum("ij,ij->i", r / np.linalg.norm(r, axis=1, keepdims=True), glass.normals)
    assert cos.min() > 0.999
    # Faces wind counter-clockwise seen from outside.
    t = glass.vertices[glass.faces]
    fn = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    assert (np.einsum("ij,ij->i", fn, t.mean(axis=1) - [10_000.0, -20.0, 3.0]) > 0).all()
    assert glass.model == "SOLID" and glass.ior == pytest.approx([1.5] * 3) and glass.name == obj.name


def test_flat_shading_splits_vertices_and_modifiers_apply(empty):
    bpy.ops.mesh.primitive_cube_add(size=2.0)
    cube = bpy.context.active_object
    cube.data.materials.append(_material("glass"))
    bpy.ops.object.shade_flat()
    glass = extract.read_glass(cube, _dg())
    assert glass.vertices.shape[0] == 24 and glass.faces.shape[0] == 12
    t_n = glass.normals[glass.faces]
    assert np.allclose(t_n[:, 0], t_n[:, 1]) and np.allclose(t_n[:, 0], t_n[:, 2])
    centroids = glass.vertices[glass.faces].mean(axis=1)
    assert (np.einsum("ij,ij->i", t_n[:, 0], centroids) > 0).all()  # outward
    cube.modifiers.new("Subdivision", "SUBSURF").levels = 1
    assert extract.read_glass(cube, _dg()).faces.shape[0] == 48


def test_mirror_transform_keeps_normals_and_winding_outward(empty):
    obj = _sphere(_material("glass"), radius=1.0)
    obj.scale = (-1.0, 1.0, 1.0)
    glass = extract.read_glass(obj, _dg())
    t = glass.vertices[glass.faces]
    fn = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    assert (np.einsum("ij,ij->i", fn, t.mean(axis=1)) > 0).all()
    assert (np.einsum("ij,ij->i", glass.normals, glass.vertices) > 0).all()


def test_models_from_material_open_mesh_and_properties(empty):
    plane = _plane()
    plane.data.materials.append(_material("glass", IOR=1.33))
    assert extract.read_glass(plane, _dg()).model == "SHEET"  # open: one interface
    ball = _sphere(_material("principled", Metallic=1.0))
    assert extract.read_glass(ball, _dg()).model == "MIRROR"
    ball2 = _sphere(_material("glass"))
    ball2["caustic_absorption"] = (0.1, 0.2, 0.3)
    ball2.active_material["caustic_ior"] = (1.51, 1.52, 1.53)
    g = extract.read_glass(ball2, _dg())
    assert g.absorption == pytest.approx([0.1, 0.2, 0.3]) and g.ior == pytest.approx([1.51, 1.52, 1.53])
    assert g.dispersive


# --- lights --------------------------------------------------------------------------------------------


def test_point_light_power_and_intensity(empty):
    light = extract.read_light(_light("POINT", 1000.0, (1.0, 2.0, 3.0), color=(1.0, 0.5, 0.25)))
    assert light.kind == "POINT" and light.power == 1000.0
    assert light.intensity == pytest.approx(1000.0 / (4.0 * np.pi))
    assert light.position == pytest.approx([1.0, 2.0, 3.0])
    assert light.color == pytest.approx([1.0, 0.5, 0.25])


def test_sun_strength_and_direction_is_minus_z(empty):
    obj = _light("SUN", 3.5)
    obj.rotation_euler = (np.pi / 2, 0.0, 0.0)  # -Z turns to +Y
    light = extract.read_light(obj)
    assert light.kind == "SUN" and light.strength == 3.5
    assert light.direction == pytest.approx([0.0, 1.0, 0.0], abs=1e-7)


def test_spot_cone_and_blend(empty):
    obj = _light("SPOT", 500.0, spot_size=np.radians(60.0), spot_blend=0.2)
    light = extract.read_light(obj)
    assert light.spot_size == pytest.approx(np.radians(60.0), rel=1e-6) and light.spot_blend == pytest.approx(
        0.2
    )
    assert light.direction == pytest.approx([0.0, 0.0, -1.0])
    inside = [0.0, 0.0, -1.0]
    outside = [np.sin(np.radians(31.0)), 0.0, -np.cos(np.radians(31.0))]
    assert light.spot_factor(np.array([inside, outside])) == pytest.approx([1.0, 0.0])


def test_area_light_with_its_size_and_spread_and_non_light_refused(empty):
    obj = _light("AREA", 200.0)
    obj.data.shape, obj.data.size, obj.data.size_y, obj.data.spread = "ELLIPSE", 0.5, 0.2, np.radians(60)
    obj.scale = (2.0, 1.0, 1.0)
    bpy.context.view_layer.update()
    light = extract.read_light(obj)
    assert light.kind == "AREA" and light.shape == "ELLIPSE" and light.power == pytest.approx(200.0)
    assert (light.size, light.size_y) == pytest.approx((1.0, 0.2))  # the object's scale applied
    assert light.spread == pytest.approx(np.radians(60))
    assert light.area == pytest.approx(np.pi / 4 * 0.2)
    with pytest.raises(SceneError, match="is a mesh object, not a light"):
        extract.read_light(_plane())


def test_point_radius_and_sun_angle_are_read(empty):
    p = _light("POINT", 1000.0)
    p.data.shadow_soft_size = 0.1
    light = extract.read_light(p)
    assert light.radius == pytest.approx(0.1) and light.soft_falloff == p.data.use_soft_falloff
    s = _light("SUN", 3.0)
    s.data.angle = np.radians(0.53)
    assert extract.read_light(s).angle == pytest.approx(np.radians(0.53), rel=1e-6)


# --- receiver ------------------------------------------------------------------------------------------


def _blender_corner_uvs(obj):
    me = obj.data
    me.calc_loop_triangles()
    uv = me.uv_layers.active.uv
    return np.array([[uv[i].vector[:] for i in tri.loops] for tri in me.loop_triangles])


def test_receiver_uvs_per_corner_equal_blenders(empty):
    obj = _sphere(segments=12, rings=6, location=(0.0, 0.0, 0.0))  # UV sphere: a seam, two UVs per vertex
    rec = extract.read_receiver(obj, _dg())
    np.testing.assert_allclose(rec.uv, _blender_corner_uvs(obj), atol=1e-7)
    assert rec.uv.shape == (rec.faces.shape[0], 3, 2)


def test_receiver_world_transform_and_mirror_keep_uvs_on_their_corners(empty):
    obj = _plane(size=2.0, location=(5.0, 0.0, 1.0))
    obj.scale = (-3.0, 2.0, 1.0)
    rec = extract.read_receiver(obj, _dg())
    # primitive_plane_add maps local (x, y) in [-1, 1] to UV ((x + 1) / 2, (y + 1) / 2).
    local = (rec.vertices - [5.0, 0.0, 1.0]) / [-3.0, 2.0, 1.0]
    np.testing.assert_allclose(rec.uv, (local[rec.faces][:, :, :2] + 1.0) / 2.0, atol=1e-7)
    point, normal = rec.plane()
    assert normal == pytest.approx([0.0, 0.0, 1.0])  # mirrored, still facing up


def test_receiver_errors(empty):
    obj = _plane()
    obj.data.uv_layers.remove(obj.data.uv_layers[0])
    with pytest.raises(SceneError, match=r"^The receiver 'Plane' has no UV map: add one"):
        extract.read_receiver(obj, _dg())
    empty_mesh = bpy.data.objects.new("Empty", bpy.data.meshes.new("Empty"))
    bpy.context.scene.collection.objects.link(empty_mesh)
    with pytest.raises(SceneError, match=r"^The receiver 'Empty' has no faces\.$"):
        extract.read_receiver(empty_mesh, _dg())
    nan = _plane()
    co = np.zeros(len(nan.data.vertices) * 3, dtype=np.float32)
    nan.data.vertices.foreach_get("co", co)
    co[4] = np.nan
    nan.data.vertices.foreach_set("co", co)
    nan.data.update()
    with pytest.raises(SceneError, match=r"has NaN or infinite vertex coordinates\.$"):
        extract.read_receiver(nan, _dg())
    with pytest.raises(SceneError, match=r"^The glass 'Empty' has no faces\.$"):
        extract.read_glass(empty_mesh, _dg())


def test_glass_without_glass_material_and_same_object_twice(empty):
    ball = _sphere()
    with pytest.raises(SceneError, match="has no transmissive or mirror material"):
        extract.read_glass(ball, _dg())
    ball.data.materials.append(_material("glass"))
    with pytest.raises(SceneError, match="cannot be both the glass and the receiver"):
        extract.scene_from_objects([ball], _light(), ball, _dg())
    with pytest.raises(SceneError, match="No glass object given"):
        extract.scene_from_objects([], _light(), _plane(), _dg())


def test_sample_scene_extracts(empty):
    bpy.ops.wm.open_mainfile(filepath=SAMPLE)
    roles = extract.roles_from_selection(bpy.context)
    assert roles.names() == {"glass": ["GlassSphere"], "light": "Light", "receiver": "Floor"}
    scene = extract.scene_from_objects(roles.glass, roles.light, roles.receiver, _dg())
    g = scene.glasses[0]
    assert g.faces.shape[0] == 2 * 96 * 47 and g.model == "SOLID" and g.ior[0] == pytest.approx(1.5)
    np.testing.assert_allclose(np.linalg.norm(g.vertices - [0, 0, 1], axis=1), 0.5, rtol=1e-5)
    assert scene.light.kind == "POINT" and scene.light.power == 1000.0
    assert (
        scene.receiver.plane() is not None
        and scene.receiver.uv.min() == 0.0
        and scene.receiver.uv.max() == 1.0
    )
    assert os.path.getsize(SAMPLE) < 1_000_000


# --- roles ---------------------------------------------------------------------------------------------


def test_roles_from_selection(empty):
    glass = _sphere(_material("glass"), location=(0, 0, 1))
    floor = _plane()
    light = _light()
    for o in bpy.context.view_layer.objects:
        o.select_set(o in (glass, floor, light))
    bpy.context.view_layer.objects.active = floor
    roles = extract.roles_from_selection(bpy.context)
    assert roles.glass == [glass] and roles.receiver == floor and roles.light == light
    glass.select_set(False)
    with pytest.raises(SceneError, match="Select the glass"):
        extract.roles_from_selection(bpy.context)


def test_roles_from_names(empty):
    glass = _sphere(_material("glass"), location=(0, 0, 1))
    floor = _plane()
    light = _light()
    objs = list(bpy.context.scene.objects)
    roles = extract.roles_from_names(None, None, None, objs)
    assert roles.glass == [glass] and roles.receiver == floor and roles.light == light
    with pytest.raises(SceneError, match=r"No object named 'Nope' in the scene for the light \(L_POINT\)\."):
        extract.roles_from_names(None, "Nope", None, objs)
    _light("SUN")
    with pytest.raises(SceneError, match=r"several lights \(L_POINT, L_SUN\)"):
        extract.roles_from_names(None, None, None, list(bpy.context.scene.objects))
    objs = list(bpy.context.scene.objects)
    # The floor named as the glass: the error says why no receiver is left, not "0 meshes could be it".
    why = r"left to be the receiver \('Plane' is named as glass, though its material is not glass\)"
    with pytest.raises(SceneError, match=why):
        extract.roles_from_names([floor.name], "L_POINT", None, objs)
    _plane(location=(0, 0, -1))
    with pytest.raises(SceneError, match=r"2 meshes with UVs could be it \(Plane, Plane\.001\)"):
        extract.roles_from_names([glass.name], "L_POINT", None, list(bpy.context.scene.objects))


# --- operator against a stand-in bake --------------------------------------------------------------------


class _FakeBake:
    """Returns row r = r (so orientation shows) and books that balance; records what it was given."""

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


def _sample_in_addon():
    bpy.ops.wm.open_mainfile(filepath=SAMPLE)
    caustic_addon.register()


class _FakeOperator:
    def __init__(self, rays=0, size=0):
        self.reports = []
        self.rays = rays
        self.size = size

    def report(self, kind, message):
        self.reports.append((set(kind), message))


def test_operator_bakes_into_a_float_image_and_reuses_it(empty, fake_bake):
    _sample_in_addon()
    try:
        assert bpy.ops.caustic.bake_caustics(rays=32, size=16) == {"FINISHED"}
        scene, settings, backend = fake_bake.calls[-1]
        assert (settings.rays, settings.size, backend) == (32, 16, "auto")
        assert scene.glasses[0].name == "GlassSphere" and scene.receiver.name == "Floor"
        img = bpy.data.images["Floor_caustics"]
        assert img.is_float and img.colorspace_settings.name == "Non-Color" and tuple(img.size) == (16, 16)
        px = imageio.blender_image_pixels(img)
        np.testing.assert_array_equal(px[:, 0, 0], np.arange(16))  # Blender's row 0 = v = 0 = bake's row 0
        n_images = len(bpy.data.images)
        bpy.context.scene.caustic.caustic_size = 8
        assert bpy.ops.caustic.bake_caustics() == {"FINISHED"}
        assert fake_bake.calls[-1][1].size == 8 and fake_bake.calls[-1][1].rays == 512
        assert len(bpy.data.images) == n_images and bpy.data.images["Floor_caustics"].size[0] == 8
        assert "received 9 W" in bpy.context.scene.caustic.caustic_last_result
        assert "UNDO" in bpy.types.CAUSTIC_OT_bake_caustics.bl_options
    finally:
        caustic_addon.unregister()


def test_operator_writes_exr_and_reports(empty, fake_bake, tmp_path):
    from caustic_addon.ui.operators import CAUSTIC_OT_bake_caustics as Op

    _sample_in_addon()
    try:
        bpy.context.scene.caustic.caustic_output = "EXR"
        bpy.context.scene.caustic.caustic_exr_path = str(tmp_path / "floor.exr")
        fake = _FakeOperator(rays=16, size=4)
        assert Op.execute(fake, bpy.context) == {"FINISHED"}
        ((kind, message),) = fake.reports
        assert kind == {"INFO"} and "16x16 rays" in message and "9 W received" in message
        back = imageio.read_exr(tmp_path / "floor.exr")
        np.testing.assert_array_equal(back["R"][:, 0], np.arange(4))
    finally:
        caustic_addon.unregister()


def test_operator_errors_leave_the_image_alone(empty, fake_bake):
    from caustic_addon.ui.operators import CAUSTIC_OT_bake_caustics as Op

    _sample_in_addon()
    try:
        assert bpy.ops.caustic.bake_caustics(rays=8, size=4) == {"FINISHED"}
        before = imageio.blender_image_pixels(bpy.data.images["Floor_caustics"]).copy()
        floor = bpy.data.objects["Floor"]
        floor.data.uv_layers.remove(floor.data.uv_layers[0])
        fake = _FakeOperator(size=8)
        assert Op.execute(fake, bpy.context) == {"CANCELLED"}
        assert fake.reports == [
            ({"ERROR"}, "The receiver 'Floor' has no UV map: add one (UV > Unwrap) to bake into.")
        ]
        np.testing.assert_array_equal(imageio.blender_image_pixels(bpy.data.images["Floor_caustics"]), before)
        floor.data.uv_layers.new(name="UVMap")
        light = bpy.data.objects["Light"]
        light.data.type = "AREA"
        light.rotation_euler = (np.pi, 0.0, 0.0)  # facing up, away from the glass
        bpy.context.view_layer.update()
        fake = _FakeOperator()
        assert Op.execute(fake, bpy.context) == {"CANCELLED"}
        assert fake.reports[0][1] == (
            "The area light 'Light' faces away from the glass; turn it so that its arrow points at the glass."
        )
        np.testing.assert_array_equal(imageio.blender_image_pixels(bpy.data.images["Floor_caustics"]), before)
    finally:
        caustic_addon.unregister()


def test_no_gl_context_is_a_report_not_a_traceback(empty, monkeypatch):
    from caustic_addon.gpu.host import GPUUnavailable
    from caustic_addon.ui.operators import CAUSTIC_OT_bake_caustics as Op

    def refuse(scene, settings, backend="auto"):
        raise GPUUnavailable("moderngl cannot create an EGL context here; use --backend numpy.")

    module = types.ModuleType("caustic_addon.bake")
    module.bake_caustics = refuse
    monkeypatch.setitem(sys.modules, "caustic_addon.bake", module)
    _sample_in_addon()
    try:
        fake = _FakeOperator(rays=4, size=4)
        assert Op.execute(fake, bpy.context) == {"CANCELLED"}
        assert fake.reports == [
            ({"ERROR"}, "moderngl cannot create an EGL context here; use --backend numpy.")
        ]
        assert "Floor_caustics" not in bpy.data.images
    finally:
        caustic_addon.unregister()


def test_missing_bake_module_is_a_clear_error(empty, monkeypatch):
    monkeypatch.setitem(sys.modules, "caustic_addon.bake", None)  # import raises ModuleNotFoundError
    bpy.ops.wm.open_mainfile(filepath=SAMPLE)
    roles = extract.roles_from_selection(bpy.context)
    with pytest.raises(SceneError):
        extract.run_bake(
            extract.scene_from_objects(roles.glass, roles.light, roles.receiver, _dg()), _settings()
        )


def _settings(**kw):
    from caustic_addon.core.scene import BakeSettings

    return BakeSettings(**kw)


# --- command line ------------------------------------------------------------------------------------------


def run(*args, timeout=600):
    env = dict(os.environ, PYTHONPATH=ROOT)
    return subprocess.run(
        [sys.executable, "-m", "caustic_addon", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=timeout,
    )


def one_line_error(proc):
    assert proc.returncode != 0
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("error: ")
    return lines[0]


def test_cli_errors(tmp_path):
    line = one_line_error(run("caustics", "--light", "Nope"))
    assert "No object named 'Nope'" in line and "(Light)" in line
    assert "'Floor' is a mesh object, not a light" in one_line_error(run("caustics", "--light", "Floor"))
    assert "The glass 'Light' is a light object" in one_line_error(run("caustics", "--glass", "Light"))
    assert "no such file" in one_line_error(run("caustics", str(tmp_path / "missing.blend")))
    (tmp_path / "t.blend").write_text("text")
    assert "not a .blend file" in one_line_error(run("caustics", str(tmp_path / "t.blend")))
    bad = run("caustics", "--rays", "0")
    assert bad.returncode == 2 and "not positive" in bad.stderr


STUB = """
import sys, types, numpy as np
from caustic_addon.core.scene import BakeResult
def bake_caustics(scene, settings, backend="auto"):
    n = settings.size
    img = np.repeat(np.arange(n, dtype=np.float32)[:, None, None], n, axis=1).repeat(3, axis=2)
    return BakeResult(img, 10.0, 9.0, 1.0, seconds=0.5, rays=settings.rays, size=n, backend=backend)
m = types.ModuleType("caustic_addon.bake")
m.bake_caustics = bake_caustics
sys.modules["caustic_addon.bake"] = m
from caustic_addon.cli import main
sys.exit(main(sys.argv[1:]))
"""


def run_stubbed(*args, timeout=600):
    """The command line with a stand-in bake: tests the plumbing whether or not the bake exists."""
    env = dict(os.environ, PYTHONPATH=ROOT)
    cmd = [sys.executable, "-c", STUB, *args]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=env, timeout=timeout)


def test_cli_json_is_the_last_line_and_files_are_written(tmp_path):
    exr, png, saved = tmp_path / "c.exr", tmp_path / "c.png", tmp_path / "c.blend"
    args = ["caustics", SAMPLE, "--glass", "GlassSphere", "--light", "Light", "--receiver", "Floor"]
    args += ["--rays", "8", "--size", "16", "--backend", "numpy", "--json"]
    proc = run_stubbed(*args, "--out", str(exr), "--png", str(png), "--save", str(saved))
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout.strip().splitlines()[-1])
    expected = {"seconds": 0.5, "rays": 8, "size": 16, "backend": "numpy"}
    assert {k: data[k] for k in expected} == expected
    assert (data["flux_emitted"], data["flux_received"], data["flux_dropped"]) == (10.0, 9.0, 1.0)
    assert data["glass"] == ["GlassSphere"] and data["image"] == "Floor_caustics" and data["exr"] == str(exr)
    r = imageio.read_exr(exr)["R"]
    np.testing.assert_array_equal(r[:, 3], np.arange(16))  # read back with row 0 = v = 0
    assert png.stat().st_size > 100
    code = "import bpy, sys; bpy.ops.wm.open_mainfile(filepath=sys.argv[1])"
    code += "; i = bpy.data.images['Floor_caustics']"
    code += "; print(i.is_float, i.size[0], i.packed_file is not None,"
    code += " bpy.path.abspath(i.filepath) == sys.argv[2])"
    out = subprocess.run(
        [sys.executable, "-c", code, str(saved), str(exr)], capture_output=True, text=True, timeout=600
    )
    # --out is where the image goes (as the panel's Output = EXR File): the saved scene shows that file
    assert out.stdout.strip().splitlines()[-1] == "True 16 False True", out.stderr
    # without --out the scene's Output (Packed) holds: the image travels inside the saved file
    proc = run_stubbed(*args, "--save", str(saved))
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    out = subprocess.run(
        [sys.executable, "-c", code, str(saved), "-"], capture_output=True, text=True, timeout=600
    )
    assert out.stdout.strip().splitlines()[-1] == "True 16 True False", out.stderr


def test_cli_unwritable_output_is_one_line(tmp_path):
    (tmp_path / "dir.exr").mkdir()
    line = one_line_error(
        run_stubbed("caustics", "--rays", "4", "--size", "4", "--out", str(tmp_path / "dir.exr"))
    )
    assert "it is a folder" in line


def test_demo_writes_the_caustic_outputs(tmp_path):
    out = tmp_path / "out"
    proc = run_stubbed("demo", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    for name in ("caustics.exr", "caustics.png", "caustics_figure.png", "caustics.blend", "caustics.json"):
        assert (out / name).stat().st_size > 100, name
    report = json.loads((out / "caustics.json").read_text())
    assert report["rays"] == 512 and report["size"] == 256 and report["receiver"] == "Floor"


@pytest.mark.skipif(not HAVE_BAKE, reason="caustic_addon.bake is not there yet")
def test_cli_bakes_the_sample_with_flux_books(tmp_path):
    exr, png, saved = tmp_path / "c.exr", tmp_path / "c.png", tmp_path / "c.blend"
    proc = run(
        "caustics",
        "--rays",
        "128",
        "--size",
        "64",
        "--out",
        str(exr),
        "--png",
        str(png),
        "--save",
        str(saved),
        "--json",
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout.strip().splitlines()[-1])
    for key in ("seconds", "rays", "size", "backend", "flux_emitted", "flux_received", "flux_dropped"):
        assert key in data, key
    assert data["rays"] == 128 and data["size"] == 64 and data["receiver"] == "Floor"
    assert data["flux_emitted"] > 0 and data["flux_received"] > 0
    # The books balance: what left toward the glass is received, dropped, or lost at the interfaces.
    assert data["flux_received"] + data["flux_dropped"] <= data["flux_emitted"] * 1.01
    # Light toward the ball: I * solid angle of its disc seen from the light (1000 W, R = 0.5 m).
    d = np.linalg.norm(np.subtract(samples.CAUSTICS_SPHERE["light"], samples.CAUSTICS_SPHERE["center"]))
    omega = 2.0 * np.pi * (1.0 - np.sqrt(1.0 - (0.5 / d) ** 2))
    assert data["flux_emitted"] == pytest.approx(1000.0 / (4.0 * np.pi) * omega, rel=0.01)
    assert 0.7 * data["flux_emitted"] < data["flux_received"]  # Fresnel takes some 10%, not more
    img = imageio.stack(imageio.read_exr(exr), "RGB")
    assert img.shape == (64, 64, 3) and np.isfinite(img).all() and img.max() > 0
    # The EXR holds W/m^2 per texel: times the texel area (3 m floor, UVs 0..1) it gives back the flux.
    texel_area = (samples.CAUSTICS_SPHERE["floor_size"] / 64) ** 2
    np.testing.assert_allclose(img.sum(axis=(0, 1)) * texel_area, data["flux_received"], rtol=1e-3)
    # The caustic sits opposite the light's offset: the light is at +x, -y, the focus at -x, +y.
    lum = img.mean(axis=2)
    iy, ix = np.unravel_index(np.argmax(lum), lum.shape)
    assert ix < 32 <= iy
    assert png.stat().st_size > 100 and saved.stat().st_size > 1000


@pytest.mark.skipif(not HAVE_BAKE, reason="caustic_addon.bake is not there yet")
def test_operator_real_bake_of_the_sample(empty):
    _sample_in_addon()
    try:
        assert bpy.ops.caustic.bake_caustics(rays=64, size=32) == {"FINISHED"}
        px = imageio.blender_image_pixels(bpy.data.images["Floor_caustics"])
        assert px.shape == (32, 32, 4) and px[:, :, :3].max() > 0 and np.isfinite(px).all()
    finally:
        caustic_addon.unregister()


def test_an_area_light_bakes_with_light_samples_and_says_how_many(empty):
    """The sample's point light turned into a disk area light: a real (small) bake, whose report and
    panel say how many light samples it used."""
    from caustic_addon.ui.operators import CAUSTIC_OT_bake_caustics as Op

    _sample_in_addon()
    try:
        light = bpy.data.objects["Light"]
        light.data.type = "AREA"
        light.data.shape, light.data.size = "DISK", 1.0
        bpy.context.scene.caustic.caustic_backend = "numpy"
        fake = _FakeOperator(rays=24, size=32)
        assert Op.execute(fake, bpy.context) == {"FINISHED"}, fake.reports
        ((kind, message),) = fake.reports
        assert "light samples (up to" in message and "over 'Light'" in message, message
        assert "light samples" in bpy.context.scene.caustic.caustic_last_result
        img = imageio.blender_image_pixels(bpy.data.images["Floor_caustics"])
        assert np.isfinite(img).all() and img.max() > 0
    finally:
        caustic_addon.unregister()

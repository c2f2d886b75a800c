"""The curvature bake through Blender: operator, attributes, transforms, modifiers, bad selections.

Runs in-process with the ``bpy`` module (Blender 5.0.1 from PyPI). Meshes are small to keep it fast.
Undo cannot be exercised here: ``bpy.ops.ed.undo`` needs a window, and the ``bpy`` module has none
(its poll fails in background mode), so the tests check that the operator asks for an undo step.
"""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import caustic_addon  # noqa: E402
from caustic_addon.blender import mesh_curvature, samples  # noqa: E402
from caustic_addon.ui.operators import CAUSTIC_OT_bake_curvature_attributes as BakeOp  # noqa: E402

R = 2.0


@pytest.fixture
def addon():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    caustic_addon.register()
    yield bpy.context.scene
    caustic_addon.unregister()


def _sphere(radius=R, location=(0.0, 0.0, 0.0)):
    bpy.ops.mesh.primitive_uv_sphere_add(radius=radius, segments=24, ring_count=12, location=location)
    return bpy.context.active_object


def _bake():
    return bpy.ops.caustic.bake_curvature_attributes()


# Bounds for the 24 x 12 UV sphere (measured with the core estimator on Blender's mesh): Max's
# normal weights (the default) are off by at most 1.6e-4 in H and 3.2e-4 in K (relative, every
# vertex); angle weights reach 3.9e-2 / 8.0e-2 at the poles and area weights 0.16 / 0.35 (medians
# 7.6e-5 and 5.9e-3 in H). 3x the default's worst error: 5e-4 in H, 1e-3 in K, so a regression
# to either other weighting fails.
H_TOL, K_TOL = 5e-4, 1e-3


def assert_sphere(H, K, radius):
    assert np.abs(H * radius - 1).max() < H_TOL, np.abs(H * radius - 1).max()
    if K is not None:
        assert np.abs(K * radius**2 - 1).max() < K_TOL, np.abs(K * radius**2 - 1).max()


def _attrs(obj):
    me = obj.data
    return (
        mesh_curvature.read_point_attribute(me, "mean_curvature"),
        mesh_curvature.read_point_attribute(me, "gaussian_curvature"),
    )


class _FakeOperator:
    """Stands in for the operator instance so execute()'s return value and reports can be seen."""

    def __init__(self):
        self.reports = []

    def report(self, kind, message):
        self.reports.append((set(kind), message))


def _execute_directly():
    fake = _FakeOperator()
    return BakeOp.execute(fake, bpy.context), fake.reports


def test_sphere_mean_curvature_is_one_over_radius(addon):
    obj = _sphere()
    assert _bake() == {"FINISHED"}
    for name in ("mean_curvature", "gaussian_curvature"):
        attr = obj.data.attributes[name]
        assert (attr.domain, attr.data_type) == ("POINT", "FLOAT")
    H, K = _attrs(obj)
    assert H.shape == (len(obj.data.vertices),)
    assert np.all(np.isfinite(H)) and np.all(np.isfinite(K))
    assert_sphere(H, K, R)
    assert "Sphere" in addon.caustic.last_result


def test_world_scale_rotation_and_far_location(addon):
    near = _sphere()
    assert _bake() == {"FINISHED"}
    H0, K0 = _attrs(near)
    far = _sphere(location=(10_000.0, -10_000.0, 10_000.0))
    far.scale = (3.0, 3.0, 3.0)
    far.rotation_euler = (0.3, 0.2, 1.1)
    bpy.context.view_layer.update()
    assert _bake() == {"FINISHED"}
    H1, K1 = _attrs(far)
    # Curvature scales as 1/s and 1/s^2; translation 10 km away must not cost precision.
    np.testing.assert_allclose(H1, H0 / 3.0, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(K1, K0 / 9.0, rtol=1e-5, atol=1e-7)


def test_mirrored_object_keeps_outward_normals(addon):
    obj = _sphere()
    obj.scale = (-1.0, 1.0, 1.0)
    bpy.context.view_layer.update()
    assert _bake() == {"FINISHED"}
    H, K = _attrs(obj)
    assert_sphere(H, K, R)


def test_rerun_replaces_attributes(addon):
    obj = _sphere()
    assert _bake() == {"FINISHED"}
    count = len(obj.data.attributes)
    names = sorted(a.name for a in obj.data.attributes)
    obj.scale = (2.0, 2.0, 2.0)
    bpy.context.view_layer.update()
    assert _bake() == {"FINISHED"}
    assert len(obj.data.attributes) == count
    assert sorted(a.name for a in obj.data.attributes) == names
    H, K = _attrs(obj)
    assert_sphere(H, K, 2.0 * R)


def test_attribute_of_another_type_is_replaced(addon):
    obj = _sphere()
    obj.data.attributes.new("mean_curvature", "INT", "FACE")
    assert _bake() == {"FINISHED"}
    attrs = [a for a in obj.data.attributes if a.name == "mean_curvature"]
    assert len(attrs) == 1
    assert (attrs[0].domain, attrs[0].data_type) == ("POINT", "FLOAT")


def test_modifiers_are_applied_when_they_keep_the_vertex_count(addon):
    obj = _sphere()
    mod = obj.modifiers.new("Grow", "DISPLACE")
    mod.strength = 2.0  # no texture: every vertex moves (1 - mid_level) * strength = 1 along its normal
    assert _bake() == {"FINISHED"}
    H, K = _attrs(obj)
    assert_sphere(H, K, R + 1.0)
    addon.caustic.use_modifiers = False
    assert _bake() == {"FINISHED"}
    H, K = _attrs(obj)
    assert_sphere(H, K, R)


def test_topology_changing_modifier_is_reported(addon):
    obj = _sphere()
    obj.modifiers.new("Subdivide", "SUBSURF")
    with pytest.raises(RuntimeError, match="change its vertex count .*turn off 'Use Modifiers'"):
        _bake()
    assert obj.data.attributes.get("mean_curvature") is None
    status, reports = _execute_directly()
    assert status == {"CANCELLED"}
    assert reports and reports[0][0] == {"ERROR"}
    addon.caustic.use_modifiers = False
    assert _bake() == {"FINISHED"}


def test_edit_mode_bake_survives_leaving_edit_mode(addon):
    obj = _sphere()
    bpy.ops.object.mode_set(mode="EDIT")
    assert _bake() == {"FINISHED"}
    assert obj.mode == "EDIT"
    bpy.ops.object.mode_set(mode="OBJECT")
    H, K = _attrs(obj)
    assert H is not None
    assert_sphere(H, K, R)


def test_no_active_object(addon):
    _sphere()
    bpy.context.view_layer.objects.active = None
    with pytest.raises(RuntimeError, match="No active object"):
        _bake()
    status, reports = _execute_directly()
    assert status == {"CANCELLED"}
    assert reports == [({"ERROR"}, "No active object: select a mesh object first.")]


def test_light_is_not_a_mesh(addon):
    light = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", "POINT"))
    addon.collection.objects.link(light)
    bpy.context.view_layer.objects.active = light
    with pytest.raises(RuntimeError, match="'Lamp' is a light object, not a mesh"):
        _bake()
    status, _ = _execute_directly()
    assert status == {"CANCELLED"}


def test_empty_mesh(addon):
    obj = bpy.data.objects.new("Empty Mesh", bpy.data.meshes.new("Empty Mesh"))
    addon.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    with pytest.raises(RuntimeError, match="has no faces"):
        _bake()
    status, _ = _execute_directly()
    assert status == {"CANCELLED"}
    assert len(obj.data.attributes) == 0 or obj.data.attributes.get("mean_curvature") is None


def test_nan_coordinates_are_a_clear_error(addon):
    obj = _sphere()
    obj.data.vertices[0].co = (float("nan"), 0.0, 0.0)
    with pytest.raises(RuntimeError, match="Sphere"):
        _bake()
    assert obj.data.attributes.get("mean_curvature") is None


def test_operator_asks_for_undo_and_panel_is_in_caustics_tab(addon):
    assert {"REGISTER", "UNDO"} <= set(BakeOp.bl_options)
    panel = bpy.types.CAUSTIC_PT_curvature
    assert (panel.bl_space_type, panel.bl_region_type, panel.bl_category) == ("VIEW_3D", "UI", "Caustics")


class _Layout:
    """Records what a panel draws; enough of UILayout's surface for our panel."""

    def __init__(self, log):
        self.log = log

    def column(self, **_):
        return self

    def box(self):
        return self

    def prop(self, data, name, **_):
        assert hasattr(data, name), name
        self.log.append(("prop", name))

    def label(self, text="", **_):
        self.log.append(("label", text))

    def operator(self, idname, **_):
        self.log.append(("operator", idname))


def test_panel_draw(addon):
    _sphere()
    assert _bake() == {"FINISHED"}
    log = []
    fake = type("P", (), {"layout": _Layout(log)})()
    bpy.types.CAUSTIC_PT_curvature.draw(fake, bpy.context)
    assert ("operator", "caustic.bake_curvature_attributes") in log
    assert ("prop", "use_modifiers") in log
    assert any(kind == "label" and text.startswith("H: ") for kind, text in log)


def test_register_unregister_twice():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    for _ in range(2):
        caustic_addon.register()
        assert hasattr(bpy.types.Scene, "caustic")
        assert hasattr(bpy.types, "CAUSTIC_OT_bake_curvature_attributes")
        assert hasattr(bpy.types, "CAUSTIC_PT_curvature")
        caustic_addon.unregister()
        assert not hasattr(bpy.types.Scene, "caustic")
        assert not hasattr(bpy.types, "CAUSTIC_OT_bake_curvature_attributes")
        assert not hasattr(bpy.types, "CAUSTIC_PT_curvature")


def test_register_does_not_import_gpu():
    import subprocess
    import sys

    code = (
        "import sys, bpy, caustic_addon; caustic_addon.register(); "
        "print('gpu' in sys.modules, 'caustic_addon.gpu' in sys.modules)"
    )
    # bpy itself may import gpu; what matters is that our package does not pull in its GPU side.
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1].endswith("False")


def test_bundled_sample_file_matches_sample_code(addon):
    path = samples.repo_sample_path()
    assert path is not None
    bpy.ops.wm.open_mainfile(filepath=path, load_ui=False)
    for name in (samples.DINI_OBJECT, samples.TORUS_OBJECT):
        obj = bpy.data.objects[name]
        pm = samples.truth_for(name)
        co = np.empty(len(obj.data.vertices) * 3, np.float32)
        obj.data.vertices.foreach_get("co", co)
        np.testing.assert_allclose(co.reshape(-1, 3), pm.vertices, atol=1e-6)
    assert bpy.context.view_layer.objects.active.name == samples.DINI_OBJECT


def test_in_memory_sample_bakes_close_to_truth(addon):
    objs = samples.build_curvature_scene(addon)
    dg = bpy.context.evaluated_depsgraph_get()
    for name, obj in objs.items():
        res = mesh_curvature.bake_curvature(obj, dg)
        pm = samples.truth_for(name)
        H, K = _attrs(obj)
        assert res.vertices == len(pm.vertices)
        # The estimator is deterministic, so the bound is the measured median error x 1.25 (room
        # for float32 attributes, not noise). Measured (default / area / angle weights): Torus H
        # 4.4e-3 / 7.9e-3 / 9.9e-3, K 1.26e-2 / 1.61e-2 / 1.94e-2; Dini H 2.6e-3 / 3.9e-3 / 1.5e-3,
        # K 1.36e-3 / 2.2e-3 / 1.6e-3: area weights fail both, angle weights the torus.
        h_tol, k_tol = {"Torus": (4.4e-3, 1.26e-2), "Dini": (2.6e-3, 1.36e-3)}[name]
        assert np.median(np.abs(H - pm.H)) < 1.25 * h_tol
        assert np.median(np.abs(K - pm.K)) < 1.25 * k_tol


def test_loose_vertex_gets_a_warning_not_nan(addon):
    obj = _sphere()
    obj.data.vertices.add(1)
    obj.data.vertices[-1].co = (5.0, 0.0, 0.0)
    obj.data.update()
    status, reports = _execute_directly()
    assert status == {"FINISHED"}
    assert reports[0][0] == {"WARNING"} and "1 vertices had no usable faces" in reports[0][1]
    H, K = _attrs(obj)
    assert np.all(np.isfinite(H)) and np.all(np.isfinite(K))
    assert_sphere(H[:-1], K[:-1], R)  # the sphere's own vertices are untouched by the loose one


def test_cli_builds_the_sample_in_memory_without_the_repo_file(addon, monkeypatch):
    from caustic_addon import cli
    from caustic_addon.blender import files

    monkeypatch.setattr(samples, "repo_sample_path", lambda: None)
    where = files.open_scene(None)
    assert "in memory" in where
    obj = cli._find_mesh_object(None, where)
    assert obj.name == samples.DINI_OBJECT
    assert len(obj.data.vertices) == len(samples.dini_surface().vertices)


def test_cycles_attribute_node_reads_the_baked_curvature(addon, tmp_path):
    """End to end: an Emission shader whose strength is the Attribute node 'mean_curvature'."""
    radius = 0.5
    obj = _sphere(radius=radius)
    bpy.ops.object.shade_smooth()
    assert _bake() == {"FINISHED"}
    mat = bpy.data.materials.new("Show H")
    if mat.node_tree is None:
        mat.use_nodes = True
    nt = mat.node_tree
    for node in list(nt.nodes):
        nt.nodes.remove(node)
    out, emission, attr = (
        nt.nodes.new(t) for t in ("ShaderNodeOutputMaterial", "ShaderNodeEmission", "ShaderNodeAttribute")
    )
    attr.attribute_name = "mean_curvature"
    nt.links.new(attr.outputs["Fac"], emission.inputs["Strength"])
    nt.links.new(emission.outputs["Emission"], out.inputs["Surface"])
    obj.data.materials.append(mat)
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    addon.collection.objects.link(cam)
    addon.camera = cam
    cam.location = (0.0, -3.0, 0.0)
    cam.rotation_euler = (np.pi / 2, 0.0, 0.0)
    addon.world = None
    addon.render.engine = "CYCLES"
    addon.cycles.device = "CPU"
    addon.cycles.samples = 1
    addon.render.resolution_x = addon.render.resolution_y = 16
    addon.render.resolution_percentage = 100
    addon.view_settings.view_transform = "Standard"
    addon.render.image_settings.file_format = "OPEN_EXR"
    addon.render.filepath = str(tmp_path / "h.exr")
    bpy.ops.render.render(write_still=True)
    img = bpy.data.images.load(str(tmp_path / "h.exr"))
    px = np.array(img.pixels[:]).reshape(16, 16, 4)
    assert np.mean(px[8, 8, :3]) == pytest.approx(1.0 / radius, rel=0.1)
    assert np.all(px[0, 0, :3] == 0.0)

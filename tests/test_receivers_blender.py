"""Several receivers in one bake, Blender side (issue 13): the Receiver Collection role, each
receiver's image ``<receiver>_caustics`` wired into its own material, one-sentence errors, the
command line's ``--receiver A,B``."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import caustic_addon  # noqa: E402
from caustic_addon.blender import caustic_bake, imageio, sample_scenes  # noqa: E402
from caustic_addon.core.scene import SceneError  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PATH = os.path.join(ROOT, "sample_blends", sample_scenes.STUDIO_FILE)


@pytest.fixture
def studio():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    caustic_addon.register()
    # a point light where the softbox is: one light sample, so the test is about receivers
    sample_scenes.build_studio_scene(bpy.context.scene)
    data = bpy.data.lights.new("Key", "POINT")
    data.energy, data.shadow_soft_size = 150.0, 0.0
    key = bpy.data.objects.new("Key", data)
    key.location = bpy.data.objects["Softbox"].location
    bpy.context.scene.collection.objects.link(key)
    settings = bpy.context.scene.caustic
    settings.light = key
    settings.caustic_rays, settings.caustic_size, settings.caustic_backend = 64, 16, "numpy"
    settings.caustic_margin = 0
    yield bpy.context.scene
    caustic_addon.unregister()
    bpy.ops.wm.read_factory_settings(use_empty=True)


def test_the_receiver_collection_bakes_each_receiver_into_its_own_image_and_material(studio):
    settings = studio.caustic
    assert settings.receiver_collection is not None
    roles = caustic_bake.resolve_roles(bpy.context, settings)
    assert [o.name for o in roles.all_receivers] == ["Table", "Backdrop"]
    info = caustic_bake.bake(bpy.context, settings)
    assert [i.name for i in info.images] == ["Table_caustics", "Backdrop_caustics"]
    flux = {}
    for obj, img in zip(roles.all_receivers, info.images, strict=True):
        px = imageio.blender_image_pixels(img)
        assert np.isfinite(px).all() and px.max() > 0
        mat = obj.material_slots[0].material
        assert mat.node_tree.nodes[caustic_bake.NODE_IMAGE].image == img
        flux[obj.name] = px
    # the two images are not one image twice: the table's and the backdrop's caustics differ
    assert not np.allclose(flux["Table"], flux["Backdrop"])
    d = info.as_dict()
    assert d["receivers"] == ["Table", "Backdrop"] and d["images"] == ["Table_caustics", "Backdrop_caustics"]
    per = d["received_per_receiver"]
    assert per["Table"] > 0 and per["Backdrop"] > 0
    assert per["Table"] + per["Backdrop"] == pytest.approx(info.result.flux_received, rel=1e-9)
    # the Receiver Collection stays the role; the single Receiver field is not rewritten from it
    assert settings.receiver_collection.name == "Receivers"


def test_a_mesh_without_uvs_in_the_receiver_collection_is_one_sentence(studio):
    settings = studio.caustic
    bpy.ops.mesh.primitive_plane_add(size=0.5, location=(0.5, 0.5, 0.76))
    wall = bpy.context.active_object
    wall.name = "Wall"
    wall.data.uv_layers.remove(wall.data.uv_layers[0])
    for c in list(wall.users_collection):
        c.objects.unlink(wall)
    settings.receiver_collection.objects.link(wall)
    n_images = len(bpy.data.images)
    with pytest.raises(SceneError) as exc:
        caustic_bake.bake(bpy.context, settings)
    msg = str(exc.value)
    assert (
        msg == "The mesh 'Wall' in the Receiver Collection has no UV map: add one (UV > Unwrap) to bake into."
    )
    assert len(bpy.data.images) == n_images  # nothing stored


def test_receivers_named_on_the_command_line_override_the_collection(studio):
    settings = studio.caustic
    roles = caustic_bake.named_roles(bpy.context, settings, None, "Key", ["Backdrop", "Table"])
    assert [o.name for o in roles.all_receivers] == ["Backdrop", "Table"]
    roles = caustic_bake.named_roles(bpy.context, settings, None, "Key", ["Table"])
    assert roles.receivers == [] and roles.receiver.name == "Table"
    with pytest.raises(SceneError, match=r"^No object named 'Floor' in the scene for the receiver"):
        caustic_bake.named_roles(bpy.context, settings, None, "Key", ["Table", "Floor"])


def test_a_frame_range_bakes_every_receiver_into_its_own_sequence(studio, tmp_path):
    settings = studio.caustic
    pattern = str(tmp_path / "studio.####.exr")
    job = caustic_bake.FrameBake(bpy.context, settings, frames=[1, 2], pattern=pattern)
    while job.step():
        pass
    names = sorted(os.listdir(tmp_path))
    want = [f"studio_{r}.{f:04d}.exr" for r in ("Backdrop", "Table") for f in (1, 2)]
    assert names == want
    # each receiver's image plays its own sequence
    for r in ("Table", "Backdrop"):
        img = bpy.data.images[f"{r}_caustics"]
        assert img.source == "SEQUENCE" and img.filepath.endswith(f"studio_{r}.0001.exr")
    d = job.as_dict()
    assert d["receiver_files"][1] == [
        str(tmp_path / "studio_Table.0002.exr"),
        str(tmp_path / "studio_Backdrop.0002.exr"),
    ]
    # resume: a frame is done when every receiver's file is there
    os.remove(tmp_path / "studio_Backdrop.0002.exr")
    again = caustic_bake.FrameBake(bpy.context, settings, frames=[1, 2], pattern=pattern, resume=True)
    while again.step():
        pass
    assert again.skipped == [1] and again.baked == [2]
    assert (tmp_path / "studio_Backdrop.0002.exr").is_file()


def test_an_empty_receiver_collection_is_one_sentence(studio):
    settings = studio.caustic
    settings.receiver_collection = bpy.data.collections.new("Nothing")
    with pytest.raises(SceneError, match=r"^The receiver collection 'Nothing' has no meshes\.$"):
        caustic_bake.resolve_roles(bpy.context, settings)


def test_the_studio_sample_bakes_table_and_backdrop_at_once_from_the_command_line(tmp_path):
    out = tmp_path / "studio.exr"
    env = dict(os.environ, PYTHONPATH=ROOT)
    # no --receiver: the sample's own roles (its Receiver Collection holds the table and the backdrop)
    args = [PATH, "--rays", "32", "--size", "16", "--light-samples", "2"]
    res = subprocess.run(
        [sys.executable, "-m", "caustic_addon", "caustics", *args, "--out", str(out), "--json"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    info = json.loads(res.stdout.strip().splitlines()[-1])
    assert info["receivers"] == ["Table", "Backdrop"]
    assert info["exrs"] == [str(tmp_path / "studio_Table.exr"), str(tmp_path / "studio_Backdrop.exr")]
    for path in info["exrs"]:
        img = imageio.read_exr(path)["G"]
        assert np.isfinite(img).all() and img.max() > 0
    assert sum(info["received_per_receiver"].values()) == pytest.approx(info["flux_received"], rel=1e-6)


class _Layout:
    """Records what a panel draws (props and labels); every other layout call returns itself."""

    def __init__(self, log):
        object.__setattr__(self, "log", log)

    def __setattr__(self, name, value):
        pass

    def __getattr__(self, name):
        return lambda *a, **k: self

    def prop(self, data, name, **_):
        assert hasattr(data, name), name
        self.log.append(("prop", name))
        return self

    def label(self, text="", **_):
        self.log.append(("label", text))
        return self


def test_the_panels_show_the_receiver_collection_and_each_image(studio):
    log = []
    fake = type("P", (), {"layout": _Layout(log)})()
    bpy.types.CAUSTIC_PT_caustics.draw(fake, bpy.context)
    assert ("prop", "receiver_collection") in log and ("prop", "receiver") not in log
    log.clear()
    bpy.types.CAUSTIC_PT_caustics_output.draw(fake, bpy.context)
    assert ("label", "Image: Table_caustics") in log and ("label", "Image: Backdrop_caustics") in log


def test_remove_bake_takes_every_receivers_bake_out(studio):
    settings = studio.caustic
    caustic_bake.bake(bpy.context, settings)
    assert {"Table_caustics", "Backdrop_caustics"} <= {i.name for i in bpy.data.images}
    assert bpy.ops.caustic.remove_bake() == {"FINISHED"}
    assert not {"Table_caustics", "Backdrop_caustics"} & {i.name for i in bpy.data.images}
    for name in ("Table", "Backdrop"):
        mat = bpy.data.objects[name].material_slots[0].material
        assert not [n for n in mat.node_tree.nodes if n.get(caustic_bake.TAG)]

"""EXR, PNG and Blender image output: channel names, the row convention, re-use of Blender images."""

import os

import numpy as np
import pytest

from caustic_addon.blender import imageio

OpenEXR = pytest.importorskip("OpenEXR")


def _ramp(h=6, w=5):
    """Row index r holds v = (r + 0.5) / h: row 0 is v = 0, as the bakes return it."""
    v = (np.arange(h) + 0.5) / h
    u = (np.arange(w) + 0.5) / w
    return np.stack(
        [np.broadcast_to(v[:, None], (h, w)), np.broadcast_to(u[None, :], (h, w)), np.full((h, w), 7.0)], -1
    )


def _raw_exr(path):
    """The file's own rows, read with OpenEXR directly (row 0 = first scanline = top)."""
    with OpenEXR.File(str(path), separate_channels=True) as f:
        return {name: ch.pixels.copy() for name, ch in f.channels().items()}


def test_round_trip_is_identity_and_file_top_row_is_v_one(tmp_path):
    img = _ramp().astype(np.float32)
    path = imageio.write_exr(tmp_path / "c.exr", img)
    back = imageio.read_exr(path)
    assert sorted(back) == ["B", "G", "R"]  # separate channels, not merged into "RGB"
    np.testing.assert_array_equal(imageio.stack(back, "RGB"), img)
    raw = _raw_exr(path)
    # First scanline of the file = highest v; last = lowest.
    assert raw["R"][0, 0] == pytest.approx(img[-1, 0, 0]) and raw["R"][0, 0] > 0.9
    assert raw["R"][-1, 0] == pytest.approx(img[0, 0, 0]) and raw["R"][-1, 0] < 0.1
    np.testing.assert_array_equal(raw["G"], img[::-1, :, 1])
    assert raw["R"].dtype == np.float32


def test_curvature_channel_names_and_mapping_input(tmp_path):
    img = _ramp(4, 3).astype(np.float32)
    imageio.write_exr(tmp_path / "hka.exr", img, ("H", "K", "A"))
    assert imageio.exr_channel_names(tmp_path / "hka.exr") == ["A", "H", "K"]
    planes = {"Y": img[:, :, 0], "mask": img[:, :, 2]}
    imageio.write_exr(tmp_path / "m.exr", planes, compression="PIZ")
    back = imageio.read_exr(tmp_path / "m.exr")
    np.testing.assert_array_equal(back["Y"], planes["Y"])
    np.testing.assert_array_equal(back["mask"], planes["mask"])


def test_non_square_and_extreme_values_survive(tmp_path):
    img = np.zeros((3, 8, 3), dtype=np.float32)
    img[0, 0] = 1e30
    img[2, 7] = 1e-30
    back = imageio.stack(imageio.read_exr(imageio.write_exr(tmp_path / "x.exr", img)), "RGB")
    np.testing.assert_array_equal(back, img)


def test_header_attributes(tmp_path):
    imageio.write_exr(tmp_path / "a.exr", _ramp(), attributes={"units": "W/m^2", "rays": 512})
    with OpenEXR.File(str(tmp_path / "a.exr")) as f:
        h = f.header()
        assert h["units"] == "W/m^2" and h["rays"] == 512


def test_errors_are_one_sentence(tmp_path):
    with pytest.raises(imageio.ImageIOError, match="2 channel names given for an image with 3 channels"):
        imageio.write_exr(tmp_path / "a.exr", _ramp(), ("H", "K"))
    with pytest.raises(imageio.ImageIOError, match="Name the 2 channels"):
        imageio.write_exr(tmp_path / "a.exr", np.zeros((2, 2, 2)))
    with pytest.raises(imageio.ImageIOError, match="it is a folder"):
        imageio.write_exr(tmp_path, _ramp())
    with pytest.raises(imageio.ImageIOError, match="no such file"):
        imageio.read_exr(tmp_path / "missing.exr")
    (tmp_path / "bad.exr").write_bytes(b"not an exr")
    with pytest.raises(imageio.ImageIOError, match="not a readable EXR"):
        imageio.read_exr(tmp_path / "bad.exr")
    if os.getuid() != 0:  # root can write anywhere
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        with pytest.raises(imageio.ImageIOError, match="not writable"):
            imageio.write_exr(ro / "a.exr", _ramp())


def test_png_preview_has_v_one_on_top(tmp_path):
    import matplotlib.image

    img = np.zeros((8, 8, 3), dtype=np.float32)
    img[-1] = 5.0  # v close to 1: the top row of the picture
    path = imageio.write_png(tmp_path / "p.png", img)
    px = matplotlib.image.imread(path)
    assert px.shape[:2] == (8, 8)
    assert px[0, :, :3].min() > 0.9 and px[-1, :, :3].max() < 0.05


def test_tone_map_range():
    img = np.random.default_rng(0).exponential(1.0, (16, 16, 3))
    img[0, 0] = np.inf
    img[1, 1] = np.nan
    out = imageio.tone_map(img)
    assert out.min() >= 0.0 and out.max() <= 1.0 and np.isfinite(out).all()
    assert imageio.tone_map(np.zeros((2, 2, 3))).max() == 0.0


# --- Blender images --------------------------------------------------------------------------------


@pytest.fixture
def bpy_empty():
    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy


def test_blender_image_is_float_non_colour_with_v_zero_at_row_zero(bpy_empty):
    bpy = bpy_empty
    img = _ramp(4, 6).astype(np.float32) * 100.0
    bimg = imageio.to_blender_image("Floor_caustics", img)
    assert bimg.is_float and bimg.colorspace_settings.name == "Non-Color"
    assert tuple(bimg.size) == (6, 4)
    px = imageio.blender_image_pixels(bimg)
    np.testing.assert_allclose(px[:, :, :3], img, rtol=1e-6)
    assert (px[:, :, 3] == 1.0).all()
    # Re-bake at another size: the same datablock, resized, still float; no second image.
    bimg2 = imageio.to_blender_image("Floor_caustics", np.ones((8, 8, 3)) * 3.0)
    assert bimg2 == bimg and len(bpy.data.images) == 1
    assert tuple(bimg2.size) == (8, 8) and bimg2.is_float
    np.testing.assert_allclose(imageio.blender_image_pixels(bimg2)[:, :, :3], 3.0)


def test_blender_image_survives_save_and_reload(bpy_empty, tmp_path):
    bpy = bpy_empty
    img = _ramp(4, 4).astype(np.float32) * 1000.0
    imageio.to_blender_image("R_caustics", img)
    path = str(tmp_path / "s.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path, compress=True)
    bpy.ops.wm.open_mainfile(filepath=path)
    bimg = bpy.data.images["R_caustics"]
    assert bimg.is_float
    np.testing.assert_allclose(imageio.blender_image_pixels(bimg)[:, :, :3], img, rtol=1e-6)


def test_byte_image_of_that_name_is_replaced_keeping_its_users(bpy_empty):
    bpy = bpy_empty
    old = bpy.data.images.new("F_caustics", 4, 4)
    mat = bpy.data.materials.new("M")
    if mat.node_tree is None:  # Blender 4.x; from 5.0 every material has nodes
        mat.use_nodes = True
    tex = mat.node_tree.nodes.new("ShaderNodeTexImage")
    tex.image = old
    new = imageio.to_blender_image("F_caustics", np.ones((4, 4, 3)))
    assert new.name == "F_caustics" and new.is_float
    assert tex.image == new


def test_blender_loads_our_exr_the_right_way_up(bpy_empty, tmp_path):
    """Blender's own EXR reader agrees: our file's pixel row 0 (bottom) is the bake's row 0."""
    bpy = bpy_empty
    img = _ramp(4, 6).astype(np.float32)
    path = imageio.write_exr(tmp_path / "b.exr", img)
    bimg = bpy.data.images.load(str(path))
    np.testing.assert_allclose(imageio.blender_image_pixels(bimg)[:, :, :3], img, rtol=1e-6)

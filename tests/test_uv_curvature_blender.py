"""The UV-space curvature bake through Blender: operator, images, EXR, UV maps, errors, command line.

The pass's accuracy is tested in test_gpu_uv_curvature.py; here the glue is: what is read from
Blender (corner UVs, world positions, normals), what is written (images reused, EXR rows), and
that bad input gets one clear sentence. Sizes are small to keep it fast.
"""

import os
import subprocess
import sys

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
OpenEXR = pytest.importorskip("OpenEXR")

import caustic_addon  # noqa: E402
from caustic_addon.blender import uv_curvature  # noqa: E402
from caustic_addon.core import surfaces as S  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
R = 2.0


@pytest.fixture
def addon():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    caustic_addon.register()
    scene = bpy.context.scene
    scene.caustic.curvature_size = 128
    scene.caustic.curvature_margin = 2
    yield scene
    caustic_addon.unregister()


def _sphere(radius=R, **kw):
    bpy.ops.mesh.primitive_uv_sphere_add(radius=radius, segments=48, ring_count=24, **kw)
    return bpy.context.active_object


def _pixels(img):
    w, h = img.size
    out = np.empty(w * h * 4, np.float32)
    img.pixels.foreach_get(out)
    return out.reshape(h, w, 4)


def _images(obj):
    mean, gauss = uv_curvature.image_names(obj.name)
    return bpy.data.images[mean], bpy.data.images[gauss]


def test_uv_sphere_mean_curvature_inside_islands(addon):
    obj = _sphere()
    assert bpy.ops.caustic.bake_curvature() == {"FINISHED"}
    img_h, img_k = _images(obj)
    for img in (img_h, img_k):
        assert img.is_float and img.colorspace_settings.name == "Non-Color"
        assert tuple(img.size) == (128, 128)
    H, K = _pixels(img_h), _pixels(img_k)
    cov = H[..., 3] > 0
    # Blender's UV sphere: UVs are the parameters, the whole square but the pole triangles' gaps
    assert 0.9 < cov.mean() < 1.0
    rows = (np.arange(128) + 0.5) / 128
    inner = cov & ((rows > 0.1) & (rows < 0.9))[:, None]
    h, k = H[..., 0][inner], K[..., 0][inner]
    assert np.median(h) == pytest.approx(1 / R, rel=3e-3)
    assert np.percentile(np.abs(h - 1 / R), 95) < 0.01 / R
    assert np.median(k) == pytest.approx(1 / R**2, rel=6e-3)
    assert np.array_equal(H[..., 0], H[..., 1]) and np.array_equal(H[..., 0], H[..., 2])
    assert "coverage" in addon.caustic.last_result


def test_torus_follows_its_minor_angle(addon):
    # Blender's torus: u along the ring, v around the tube starting at the inner equator.
    bpy.ops.mesh.primitive_torus_add(major_radius=1.0, minor_radius=0.4, major_segments=96, minor_segments=48)
    obj = bpy.context.active_object
    addon.caustic.curvature_margin = 0
    assert bpy.ops.caustic.bake_curvature() == {"FINISHED"}
    H = _pixels(_images(obj)[0])
    assert (H[..., 3] > 0).all()
    v = np.pi + 2 * np.pi * (np.arange(128) + 0.5) / 128
    truth = (1.0 + 0.8 * np.cos(v)) / (0.8 * (1.0 + 0.4 * np.cos(v)))
    err = np.abs(H[..., 0] - truth[:, None])
    # measured: median 0.004, p95 0.017 (|H| up to 1.6)
    assert np.median(err) < 0.01 and np.percentile(err, 95) < 0.04


def test_rebake_reuses_images_and_resizes(addon):
    obj = _sphere()
    assert bpy.ops.caustic.bake_curvature() == {"FINISHED"}
    first = _images(obj)
    count = len(bpy.data.images)
    assert bpy.ops.caustic.bake_curvature(size=64) == {"FINISHED"}
    assert bpy.ops.caustic.bake_curvature(size=64) == {"FINISHED"}
    assert len(bpy.data.images) == count
    again = _images(obj)
    assert all(a == b for a, b in zip(first, again, strict=True))
    assert tuple(again[0].size) == (64, 64)
    assert np.median(_pixels(again[0])[..., 0][_pixels(again[0])[..., 3] > 0]) == pytest.approx(
        1 / R, rel=0.01
    )


def test_long_object_name_keeps_one_image_pair(addon):
    obj = _sphere()
    obj.name = "n" * 250
    for _ in range(2):
        assert bpy.ops.caustic.bake_curvature() == {"FINISHED"}
    names = [i.name for i in bpy.data.images if i.name.endswith("_curvature")]
    assert sorted(names) == sorted(uv_curvature.image_names(obj.name))


def test_mirrored_far_object_keeps_outward_normals(addon):
    obj = _sphere(location=(10_000.0, -10_000.0, 10_000.0))
    obj.scale = (-1.5, 1.5, 1.5)
    assert bpy.ops.caustic.bake_curvature() == {"FINISHED"}
    H = _pixels(_images(obj)[0])
    h = H[..., 0][H[..., 3] > 0]
    assert np.median(h) == pytest.approx(1 / (1.5 * R), rel=5e-3)


def test_no_uv_map_is_a_clear_error_and_nothing_is_made(addon):
    bpy.ops.mesh.primitive_uv_sphere_add(radius=R, segments=16, ring_count=8, calc_uvs=False)
    obj = bpy.context.active_object
    count = len(bpy.data.images)
    with pytest.raises(RuntimeError, match="has no UV map to bake into") as info:
        bpy.ops.caustic.bake_curvature()
    assert str(info.value).count(".") == 1  # one sentence
    assert len(bpy.data.images) == count and len(obj.data.uv_layers) == 0


def test_generated_uv_map_on_request(addon):
    bpy.ops.mesh.primitive_uv_sphere_add(radius=R, segments=32, ring_count=16, calc_uvs=False)
    obj = bpy.context.active_object
    other = _sphere(location=(5.0, 0.0, 0.0))
    bpy.context.view_layer.objects.active = obj
    obj.select_set(False)
    other.select_set(True)
    addon.caustic.curvature_generate_uv = True
    assert bpy.ops.caustic.bake_curvature() == {"FINISHED"}
    assert obj.data.uv_layers.active.name == uv_curvature.GENERATED_UV_MAP
    assert len(obj.data.uv_layers) == 1 and len(other.data.uv_layers) == 1  # the other kept its own
    # the selection, the active object and the mode are as they were
    assert obj.mode == "OBJECT" and not obj.select_get() and other.select_get()
    assert bpy.context.view_layer.objects.active == obj
    H = _pixels(_images(obj)[0])
    cov = H[..., 3] > 0
    assert cov.mean() > 0.2
    # Smart UV Project cuts the sphere into many islands: loose, the borders are one-sided
    assert np.median(H[..., 0][cov]) == pytest.approx(1 / R, rel=0.02)
    # a second bake uses the generated map and makes no new one
    assert bpy.ops.caustic.bake_curvature() == {"FINISHED"}
    assert len(obj.data.uv_layers) == 1


def test_exr_next_to_the_saved_blend(addon, tmp_path):
    obj = _sphere()
    blend = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    addon.caustic.curvature_exr_path = "//bakes/"
    assert bpy.ops.caustic.bake_curvature() == {"FINISHED"}
    path = tmp_path / "bakes" / f"{obj.name}_curvature.exr"
    with OpenEXR.File(str(path), separate_channels=True) as exr:
        assert sorted(exr.channels()) == ["A", "H", "K"]
    addon.caustic.curvature_exr_path = "//named"
    assert bpy.ops.caustic.bake_curvature() == {"FINISHED"}
    assert (tmp_path / "named.exr").is_file()


def test_relative_exr_path_of_an_unsaved_file_is_refused(addon):
    _sphere()
    addon.caustic.curvature_exr_path = "//out.exr"
    with pytest.raises(RuntimeError, match="not saved yet"):
        bpy.ops.caustic.bake_curvature()


def test_operator_asks_for_undo_and_is_in_the_panel():
    from caustic_addon.ui import operators, panels

    assert operators.CAUSTIC_OT_bake_curvature.bl_options == {"REGISTER", "UNDO"}
    assert operators.CAUSTIC_OT_bake_curvature.bl_idname == "caustic.bake_curvature"
    src = open(panels.__file__).read()
    assert '"caustic.bake_curvature"' in src


# --- command line ---------------------------------------------------------------------------------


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


def one_line_error(proc, code=1):
    assert proc.returncode == code, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("error: ")
    return lines[0]


@pytest.fixture(scope="module")
def half_torus_blend(tmp_path_factory):
    """A half torus (tube angle v in [0, pi]: outer equator at v = 0, inner at v = 1) whose UVs are
    its parameters, so H falls from 1.61 at the bottom of the UV square to 0.42 at the top."""
    m = S.grid_mesh(
        "half torus",
        lambda u, v: ((1.0 + 0.4 * S.cos(v)) * S.cos(u), (1.0 + 0.4 * S.cos(v)) * S.sin(u), 0.4 * S.sin(v)),
        (0.0, 2 * np.pi),
        (0.0, np.pi),
        96,
        48,
        periodic_u=True,
    )
    cuv = m.uv[m.faces].copy()
    span = cuv[..., 0].max(1) - cuv[..., 0].min(1)
    cuv[..., 0][(span > 0.5)[:, None] & (cuv[..., 0] < 0.5)] += 1.0
    bpy.ops.wm.read_factory_settings(use_empty=True)
    me = bpy.data.meshes.new("HalfTorus")
    me.from_pydata(m.vertices.tolist(), [], m.faces.tolist())
    layer = me.uv_layers.new(name="UVMap")
    layer.uv.foreach_set("vector", cuv.reshape(-1).astype(np.float32))
    me.update()
    obj = bpy.data.objects.new("HalfTorus", me)
    bpy.context.scene.collection.objects.link(obj)
    path = tmp_path_factory.mktemp("blend") / "half_torus.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return path


def test_cli_exr_rows_channels_and_json(half_torus_blend, tmp_path):
    import json

    out = tmp_path / "ht.exr"
    proc = run(
        "curvature", str(half_torus_blend), "--object", "HalfTorus", "--space", "uv", "--size", "64",
        "--margin", "0", "--out", str(out), "--backend", "moderngl", "--json",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout.strip().splitlines()[-1])
    assert data["size"] == 64 and data["backend"] == "moderngl" and data["exr"] == str(out)
    assert 0.95 < data["coverage"] <= 1.0 and data["seconds"] > 0.0
    # the ranges span the truth's (0.417 at the inner equator, 1.607 at the outer one); the open
    # borders, with one-sided normals, reach a little beyond
    assert data["H_min"] < 0.43 and data["H_max"] > 1.58
    assert data["K_min"] < 0 < data["K_max"]
    # Read with OpenEXR directly (not our reader): the file's first row is the top, v = 1.
    with OpenEXR.File(str(out), separate_channels=True) as exr:
        ch = exr.channels()
        assert sorted(ch) == ["A", "H", "K"]
        H, A = ch["H"].pixels, ch["A"].pixels
    assert H.shape == (64, 64) and H.dtype == np.float32
    v = np.pi * (1.0 - (np.arange(64) + 0.5) / 64)  # file row 0 = top = v near 1 = inner equator
    truth = (1.0 + 0.8 * np.cos(v)) / (0.8 * (1.0 + 0.4 * np.cos(v)))
    rows = slice(2, -2)  # the open borders of the half torus are one-sided
    cov = A[rows] > 0
    err = np.abs(H[rows] - truth[rows, None])[cov]
    assert np.median(err) < 0.01 and np.percentile(err, 95) < 0.04
    assert H[2].mean() < 0.6 and H[-3].mean() > 1.4  # top: inner equator (v = 1), bottom: outer


def test_cli_uv_errors_are_one_line(half_torus_blend, tmp_path):
    dini = os.path.join(ROOT, "sample_blends", "curvature_dini.blend")
    line = one_line_error(
        run("curvature", dini, "--object", "Dini", "--space", "uv", "--out", str(tmp_path / "d.exr"))
    )
    assert "has no UV map" in line and "--generate-uv" in line
    assert "needs --out" in one_line_error(run("curvature", "--space", "uv"), 2)
    assert ".exr" in one_line_error(run("curvature", "--space", "uv", "--out", str(tmp_path / "x.png")), 2)
    assert "applies to --space uv only" in one_line_error(run("curvature", "--size", "64"), 2)
    bad = run("curvature", "--space", "uv", "--size", "0", "--out", str(tmp_path / "x.exr"))
    assert bad.returncode == 2 and "not positive" in bad.stderr
    line = one_line_error(
        run(
            "curvature",
            str(half_torus_blend),
            "--object",
            "Nope",
            "--space",
            "uv",
            "--out",
            str(tmp_path / "x.exr"),
        )
    )
    assert "No object named 'Nope'" in line


def test_cli_generate_uv(tmp_path):
    import json

    out = tmp_path / "dini.exr"
    proc = run(
        "curvature",
        "--object",
        "Dini",
        "--space",
        "uv",
        "--size",
        "64",
        "--generate-uv",
        "--out",
        str(out),
        "--json",
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout.strip().splitlines()[-1])
    assert data["generated_uv"] is True and data["uv_map"] == "CausticUV" and data["coverage"] > 0.1
    assert out.is_file()

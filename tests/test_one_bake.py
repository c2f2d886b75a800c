"""One bake behind every entry point: *Bake Caustics* and the command line give the same image.

Each caustic sample is baked by the operator (in this process, the scene's Output set to an EXR
file) and by ``python -m caustic_addon caustics SAMPLE --out FILE.exr`` (a fresh process), with the
ray grid lowered to 128^2 the same way on both sides (the scene's setting for the operator, the
``--rays`` flag for the command line). Everything else comes from the scene: the dispersion
sample's Dispersion and Abbe number, the glass's ``caustic_ior``, the margin, the energy scale.
The two EXR files are compared byte for byte (pixels and header): both sides run the same
function (``caustic_bake.bake_frame``) on the same GPU host kind (Blender's gpu under ``bpy``), so
nothing but a difference in what is baked can make them differ.

And a successful bake is quiet: nothing on stderr, from the command line or from the operator
(GPU start-up and its EGL probing included), each in a fresh process.
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import caustic_addon  # noqa: E402
from caustic_addon.blender import imageio  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SAMPLES = ("caustics_sphere", "caustics_ring", "caustics_water", "caustics_dispersion")
RAYS = 128


def _cli(*args, timeout=300):
    env = dict(os.environ, PYTHONPATH=ROOT)
    env.pop("CAUSTIC_GPU_BACKEND", None)
    return subprocess.run(
        [sys.executable, "-m", "caustic_addon", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=timeout,
    )


def _operator_bake(path, exr):
    bpy.ops.wm.open_mainfile(filepath=path)
    caustic_addon.register()
    try:
        s = bpy.context.scene.caustic
        s.caustic_rays = RAYS
        s.caustic_output, s.caustic_exr_path = "EXR", str(exr)
        assert bpy.ops.caustic.bake_caustics() == {"FINISHED"}
        settings = {"dispersion": s.dispersion, "margin": s.caustic_margin, "size": s.caustic_size}
    finally:
        caustic_addon.unregister()
        bpy.ops.wm.read_homefile(use_empty=True)
    return settings


@pytest.mark.parametrize("name", SAMPLES)
def test_operator_and_command_line_bake_the_same_image(name, tmp_path):
    path = os.path.join(ROOT, "sample_blends", name + ".blend")
    op_exr, cli_exr = tmp_path / "operator.exr", tmp_path / "cli.exr"
    scene_settings = _operator_bake(path, op_exr)
    proc = _cli("caustics", path, "--rays", str(RAYS), "--out", str(cli_exr), "--json")
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""  # quiet success: no EGL probing noise, no warnings
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    used = report["settings"]
    assert used["rays"] == RAYS  # the flag
    assert {k: used[k] for k in scene_settings} == scene_settings  # the rest: the scene's
    a, b = imageio.read_exr(op_exr), imageio.read_exr(cli_exr)
    assert sorted(a) == ["B", "G", "R"]
    for ch in "RGB":
        assert a[ch].shape == (scene_settings["size"],) * 2
        np.testing.assert_array_equal(a[ch], b[ch])
    assert a["G"].max() > 0  # a caustic, not an empty image
    assert op_exr.read_bytes() == cli_exr.read_bytes()  # pixels and header, byte for byte
    if scene_settings["dispersion"]:
        # the symptom: the command line used to bake R = G = B here
        assert used["dispersion"] is True
        peaks = [float(a[ch].max()) for ch in "RGB"]
        assert peaks[0] > 1.1 * peaks[1] > 1.2 * peaks[2], peaks


def test_command_line_flags_override_the_scene(tmp_path):
    path = os.path.join(ROOT, "sample_blends", "caustics_dispersion.blend")
    grey, scaled = tmp_path / "grey.exr", tmp_path / "scaled.exr"
    proc = _cli("caustics", path, "--rays", "64", "--no-dispersion", "--out", str(grey), "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout.strip().splitlines()[-1])["settings"]["dispersion"] is False
    proc = _cli(
        "caustics", path, "--rays", "64", "--no-dispersion", "--energy-scale", "2", "--out", str(scaled)
    )
    assert proc.returncode == 0, proc.stderr
    g, s = imageio.read_exr(grey), imageio.read_exr(scaled)
    np.testing.assert_array_equal(g["R"], g["B"])  # one IOR: one channel's image in R, G and B
    np.testing.assert_array_equal(s["R"], np.float32(2.0) * g["R"])


OPERATOR = """
import sys
import bpy
import caustic_addon
bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
caustic_addon.register()
bpy.context.scene.caustic.caustic_rays = 64
assert bpy.ops.caustic.bake_caustics() == {"FINISHED"}
print("baked", bpy.data.images["Floor_caustics"].size[0])
"""


def test_a_successful_operator_bake_writes_nothing_on_stderr():
    env = dict(os.environ, PYTHONPATH=ROOT)
    env.pop("CAUSTIC_GPU_BACKEND", None)
    sample = os.path.join(ROOT, "sample_blends", "caustics_sphere.blend")
    proc = subprocess.run(
        [sys.executable, "-c", OPERATOR, sample], capture_output=True, text=True, env=env, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    assert "baked 256" in proc.stdout
    assert proc.stderr == ""


def test_a_failing_command_line_bake_still_says_why_on_stderr(tmp_path):
    path = os.path.join(ROOT, "sample_blends", "caustics_sphere.blend")
    proc = _cli("caustics", path, "--rays", "16", "--receiver", "NoSuchObject")
    assert proc.returncode == 1
    (line,) = proc.stderr.strip().splitlines()
    assert line.startswith("error: No object named 'NoSuchObject'")

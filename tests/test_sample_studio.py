"""The studio sample: a glass paperweight on a table against a curved backdrop under a disk area
light, baked from the command line with its light samples into the table and into the backdrop."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from caustic_addon.blender import imageio, sample_scenes  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PATH = os.path.join(ROOT, "sample_blends", sample_scenes.STUDIO_FILE)


def test_studio_sample_roles():
    bpy.ops.wm.open_mainfile(filepath=PATH)
    try:
        objs = bpy.data.objects
        assert objs["Softbox"].data.type == "AREA" and objs["Softbox"].data.shape == "DISK"
        assert objs["Table"].data.uv_layers and objs["Backdrop"].data.uv_layers
        # both receivers bake at once: the scene's Receiver Collection holds them
        coll = bpy.data.collections["Receivers"]
        assert sorted(o.name for o in coll.objects) == ["Backdrop", "Table"]
        # the backdrop curves: its vertices are not on one plane
        v = np.array([list(p.co) for p in objs["Backdrop"].data.vertices])
        assert np.ptp(v[:, 2]) > 0.5 and np.ptp(v[:, 1]) > 0.3
    finally:
        bpy.ops.wm.read_homefile(use_empty=True)


@pytest.mark.parametrize("receiver", ["Table", "Backdrop"])
def test_studio_sample_bakes_from_the_command_line(receiver, tmp_path):
    exr = tmp_path / f"{receiver}.exr"
    env = dict(os.environ, PYTHONPATH=ROOT)
    args = [PATH, "--receiver", receiver, "--rays", "32", "--size", "32", "--light-samples", "2"]
    out = subprocess.run(
        [sys.executable, "-m", "caustic_addon", "caustics", *args, "--out", str(exr), "--json"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    info = json.loads(out.stdout.strip().splitlines()[-1])
    assert info["light"] == "Softbox" and info["receiver"] == receiver
    assert info["settings"]["light_samples"] == 2
    img = imageio.read_exr(exr)["G"]
    assert np.isfinite(img).all() and img.max() > 0
    assert 0 < info["flux_received"] <= info["flux_emitted"]

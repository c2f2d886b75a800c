"""Frame ranges from the command line, as a render farm runs them (``caustics --frames A-B``).

On the water sample, whose waves travel with the frame (a Geometry Nodes modifier): two processes
baking frames 1-2 and 3-4 at once write files byte-for-byte equal to one process baking 1-4; a
process killed while it writes a frame leaves no file under that frame's name, and the rerun
completes the set without touching the frames already there.
"""

import json
import os
import subprocess
import sys

import pytest

from caustic_addon.blender.caustic_bake import frame_path, parse_frames
from caustic_addon.core.scene import SceneError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
WATER = os.path.join(ROOT, "sample_blends", "caustics_water.blend")
LOW = ("--rays", "64", "--size", "128")


def test_frame_paths_follow_blenders_hashes():
    assert frame_path("/o/water.####.exr", 7) == "/o/water.0007.exr"
    assert frame_path("/o/water_##.exr", 7) == "/o/water_07.exr"
    assert frame_path("/o/water_##.exr", 123) == "/o/water_123.exr"
    assert frame_path("/o/water.exr", 7) == "/o/water.0007.exr"  # no '#': Blender appends 4 digits
    assert frame_path("/o/#_take_###.exr", 12) == "/o/#_take_012.exr"  # the last run of '#'


def test_frame_ranges_parse():
    assert parse_frames("1-4") == [1, 2, 3, 4]
    assert parse_frames("7") == [7]
    assert parse_frames("1-3,10,2") == [1, 2, 3, 10]
    assert parse_frames("-2-1") == [-2, -1, 0, 1]
    for bad in ("4-1", "a-b", "", "1-"):
        with pytest.raises(SceneError):
            parse_frames(bad)


def _env():
    env = dict(os.environ, PYTHONPATH=ROOT)
    env.pop("CAUSTIC_GPU_BACKEND", None)
    return env


def _start(args, script=None):
    cmd = [sys.executable, "-m", "caustic_addon"] if script is None else [sys.executable, "-c", script]
    return subprocess.Popen(
        [*cmd, *args], cwd=ROOT, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def _finish(proc, timeout=300):
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def _bake(frames, pattern, *extra):
    return _start(["caustics", WATER, *LOW, "--frames", frames, "--out", str(pattern), "--json", *extra])


@pytest.fixture(scope="module")
def one_process(tmp_path_factory):
    pytest.importorskip("bpy")
    folder = tmp_path_factory.mktemp("one")
    code, out, err = _finish(_bake("1-4", folder / "water.####.exr"))
    assert code == 0 and err == "", err
    report = json.loads(out.strip().splitlines()[-1])
    assert report["baked"] == [1, 2, 3, 4] and report["skipped"] == []
    return {f: (folder / f"water.{f:04d}.exr").read_bytes() for f in (1, 2, 3, 4)}


def test_disjoint_chunks_in_two_processes_equal_one_process(one_process, tmp_path):
    pattern = tmp_path / "water.####.exr"
    a, b = _bake("1-2", pattern), _bake("3-4", pattern)  # at once, into one folder
    for proc in (a, b):
        code, _out, err = _finish(proc)
        assert code == 0 and err == "", err
    assert sorted(os.listdir(tmp_path)) == [f"water.{f:04d}.exr" for f in (1, 2, 3, 4)]
    for f, data in one_process.items():
        assert (tmp_path / f"water.{f:04d}.exr").read_bytes() == data, f"frame {f}"
    # and the waves do move: every frame's caustic is its own
    assert len(set(one_process.values())) == 4


# The command line with the EXR writer replaced by one that dies (SIGKILL: no cleanup runs) after
# writing half of frame 3's file, the worst moment for a farm node to lose power.
DIES_WRITING_FRAME_3 = """
import os, signal, sys
from caustic_addon.blender import imageio
real = imageio.write_exr
def write_exr(path, *args, **kwargs):
    real(path, *args, **kwargs)
    if ".0003.exr" in os.path.basename(str(path)):
        with open(path, "r+b") as fh:
            fh.truncate(os.path.getsize(path) // 2)
        os.kill(os.getpid(), signal.SIGKILL)
    return path
imageio.write_exr = write_exr
from caustic_addon.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_a_killed_process_leaves_no_partial_frame_and_the_rerun_completes(one_process, tmp_path):
    pattern = tmp_path / "water.####.exr"
    args = ["caustics", WATER, *LOW, "--frames", "1-4", "--out", str(pattern), "--json"]
    code, _out, _err = _finish(_start(args, DIES_WRITING_FRAME_3))
    assert code == -9  # killed
    names = sorted(os.listdir(tmp_path))
    visible = [n for n in names if not n.startswith(".")]
    assert visible == ["water.0001.exr", "water.0002.exr"]  # frame 3 is absent, not half there
    assert any(n.startswith(".water.0003.exr.partial-") for n in names)  # the dead process's temp file
    before = {n: os.stat(tmp_path / n) for n in visible}
    code, out, err = _finish(_bake("1-4", pattern))
    assert code == 0 and err == "", err
    report = json.loads(out.strip().splitlines()[-1])
    assert report["skipped"] == [1, 2] and report["baked"] == [3, 4]
    assert sorted(os.listdir(tmp_path)) == [f"water.{f:04d}.exr" for f in (1, 2, 3, 4)]  # litter gone
    for n, st in before.items():  # finished frames were not rewritten
        now = os.stat(tmp_path / n)
        assert (now.st_ino, now.st_mtime_ns, now.st_size) == (st.st_ino, st.st_mtime_ns, st.st_size)
    for f, data in one_process.items():
        assert (tmp_path / f"water.{f:04d}.exr").read_bytes() == data, f"frame {f}"
    # --overwrite bakes them all again
    code, out, err = _finish(_bake("1-4", pattern, "--overwrite"))
    assert code == 0 and json.loads(out.strip().splitlines()[-1])["baked"] == [1, 2, 3, 4], err

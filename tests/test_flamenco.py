"""The caustic bake on a real render farm: Flamenco, the manager Blender Studio uses.

Builds (or reuses, from build/flamenco/) Flamenco's Manager and Worker from source, starts a
Manager and two Workers on 127.0.0.1 in a temporary folder (``tools/flamenco.py``), installs
``contrib/flamenco/caustic-bake.js`` as a custom job type, submits a 6-frame job of the water
sample through the Manager's REST API (chunks of 2 frames: three tasks for two Workers), waits
for it, and checks the EXR sequence byte for byte against a local bake of the same frames.

What it proves: the job type compiles in Flamenco's own JavaScript engine (goja) with its frame
chunker, the Manager expands ``{caustic_python}`` for the Workers, the Workers' ``exec`` command
runs the command line the job type writes, and chunks baked by separate Worker processes give
the sequence one local process gives. It does not prove anything about other platforms' Workers
or a real network share (it is one machine, one folder).

Without the binaries, Go or the source tarball the test is skipped, unless
``CAUSTIC_REQUIRE_FLAMENCO=1`` (set by .ci/run), where that is a failure.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("bpy")

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))
import flamenco  # noqa: E402

WATER = ROOT / "sample_blends" / "caustics_water.blend"
FRAMES, CHUNK, RAYS, SIZE = "1-6", 2, 64, 128


@pytest.fixture(scope="module")
def binaries():
    try:
        return flamenco.build()
    except flamenco.FlamencoUnavailable as exc:
        if os.environ.get("CAUSTIC_REQUIRE_FLAMENCO") == "1":
            pytest.fail(f"Flamenco is required here: {exc}")
        pytest.skip(f"Flamenco unavailable: {exc}")


def _local_bake(out):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("CAUSTIC_GPU_BACKEND", None)
    args = ["caustics", str(WATER), "--frames", FRAMES, "--rays", str(RAYS), "--size", str(SIZE)]
    proc = subprocess.run(
        [sys.executable, "-m", "caustic_addon", *args, "--out", str(out), "--json"],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_a_flamenco_job_bakes_the_water_sequence_as_a_local_bake_does(binaries, tmp_path):
    env = {"PYTHONPATH": str(ROOT)}
    with flamenco.LocalFarm(tmp_path / "farm", workers=2, env=env) as farm:
        farm.start(binaries)
        types = farm.get("/api/v3/jobs/types")["job_types"]
        assert "caustic-bake" in [t["name"] for t in types]
        output = farm.shared / "water" / "caustics.####.exr"
        settings = {
            "blendfile": str(WATER),
            "frames": FRAMES,
            "chunk_size": CHUNK,
            "rays": RAYS,
            "size": SIZE,
            "output": str(output),
        }
        job = farm.submit("caustic-bake", "water caustics", settings)
        done = farm.wait_job(job["id"], timeout=600)
        tasks = farm.tasks(job["id"])
        assert done["status"] == "completed", farm.tail()
        # Flamenco's chunker writes a two-frame chunk as "1,2"
        assert sorted(t["name"] for t in tasks) == ["caustics-1,2", "caustics-3,4", "caustics-5,6"]
        details = [farm.task(t["id"]) for t in tasks]
        command = details[0]["commands"][0]
        assert command["name"] == "exec" and command["parameters"]["exe"] == "{caustic_python}"
        workers = {d["worker"]["name"] for d in details if d.get("worker")}
        assert workers <= {"worker1", "worker2"} and workers, details
    farm_files = sorted(p.name for p in output.parent.iterdir())
    assert farm_files == [f"caustics.{f:04d}.exr" for f in range(1, 7)]  # no temporary file left
    local = tmp_path / "local" / "caustics.####.exr"
    report = _local_bake(local)
    assert report["baked"] == list(range(1, 7))
    for f in range(1, 7):
        name = f"caustics.{f:04d}.exr"
        assert (output.parent / name).read_bytes() == (local.parent / name).read_bytes(), name
    print(f"tasks ran on {sorted(workers)}")

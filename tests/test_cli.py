"""The command line as a person runs it: ``python -m caustic_addon ...`` in a subprocess."""

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SAMPLE = os.path.join(ROOT, "sample_blends", "curvature_dini.blend")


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


def test_help_does_not_import_bpy():
    code = "import sys, caustic_addon.cli as c; c._parser(); print('bpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
    assert run("--help").returncode == 0


def test_bench_is_routed_to_the_bench_package():
    proc = run("bench", "--help")
    assert proc.returncode == 0, proc.stderr
    assert "curvature" in proc.stdout


def test_uv_space_needs_an_output():
    # (the UV bake itself: tests/test_uv_curvature_blender.py)
    line = one_line_error(run("curvature", "--space", "uv"))
    assert "--space uv needs --out" in line


def test_unreadable_files(tmp_path):
    missing = tmp_path / "missing.blend"
    assert "no such file" in one_line_error(run("curvature", str(missing), "--object", "Dini"))
    text = tmp_path / "notes.blend"
    text.write_text("not a blend file\n")
    assert "not a .blend file" in one_line_error(run("curvature", str(text), "--object", "Dini"))
    broken = tmp_path / "broken.blend"
    broken.write_bytes(b"BLENDER-v500" + b"\0" * 64)
    assert "Cannot read" in one_line_error(run("curvature", str(broken), "--object", "Dini"))


pytest.importorskip("bpy")


def test_curvature_json_on_bundled_sample(tmp_path):
    saved = tmp_path / "baked.blend"
    proc = run("curvature", "--object", "Dini", "--json", "--save", str(saved))
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout.strip().splitlines()[-1])
    assert data["object"] == "Dini"
    assert data["vertices"] == 64 * 32
    assert data["faces"] == 2 * 63 * 31
    assert data["seconds"] > 0.0  # how long it takes is the benchmarks' business, not a test's
    # Dini's surface: K = -1 / 1.04 everywhere, H changes sign. (Loose: the rim is the core's business.)
    assert -1.5 < data["K_min"] < -0.9 and data["K_min"] <= data["K_max"]
    assert data["H_min"] < 0.0 < data["H_max"]
    assert saved.is_file() and data["saved"] == str(saved)
    # The saved file holds the attributes: bake it again with the attributes present.
    again = run("curvature", str(saved), "--object", "Torus", "--json")
    assert again.returncode == 0, again.stderr
    assert json.loads(again.stdout.strip().splitlines()[-1])["vertices"] == 48 * 24


def test_saved_file_has_attributes(tmp_path):
    saved = tmp_path / "baked.blend"
    assert run("curvature", SAMPLE, "--object", "Torus", "--save", str(saved)).returncode == 0
    code = (
        "import bpy, sys; bpy.ops.wm.open_mainfile(filepath=sys.argv[1]); "
        "a = bpy.data.objects['Torus'].data.attributes; "
        "print(a['mean_curvature'].domain, a['gaussian_curvature'].data_type, "
        "bpy.data.objects['Dini'].data.attributes.get('mean_curvature') is None)"
    )
    cmd = [sys.executable, "-c", code, str(saved)]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "POINT FLOAT True"


def test_unknown_and_non_mesh_objects():
    line = one_line_error(run("curvature", SAMPLE, "--object", "Nope"))
    assert "'Nope'" in line and "Dini" in line
    line = one_line_error(run("curvature", SAMPLE, "--object", "Sun"))
    assert "'Sun' is a light, not a mesh" in line


def test_demo_writes_outputs(tmp_path):
    out = tmp_path / "out"
    proc = run("demo", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    for name in ("demo.blend", "curvature.json", "curvature_dini.png"):
        assert (out / name).stat().st_size > 1000, name
    report = json.loads((out / "curvature.json").read_text())
    by_name = {o["object"]: o for o in report["objects"]}
    assert set(by_name) == {"Dini", "Torus"}
    assert by_name["Torus"]["H_error"]["median"] < 0.01
    assert by_name["Dini"]["K_error"]["median"] < 0.01

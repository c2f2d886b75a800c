"""The repository root is a valid Blender extension: validator, build contents, install and run."""

import os
import subprocess
import sys
import zipfile

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
bpy = pytest.importorskip("bpy")
SCRIPTS = bpy.utils.system_resource("SCRIPTS")
BLENDER_EXT = os.path.join(SCRIPTS, "addons_core", "bl_pkg", "cli", "blender_ext.py")


def test_validator_passes_on_root():
    out = subprocess.run(
        [sys.executable, BLENDER_EXT, "validate", ROOT], capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stdout + out.stderr
    assert "Success" in out.stdout


@pytest.fixture(scope="module")
def package(tmp_path_factory):
    dist = tmp_path_factory.mktemp("dist")
    out = subprocess.run(
        [sys.executable, BLENDER_EXT, "build", "--source-dir", ROOT, "--output-dir", str(dist)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    (zip_path,) = dist.glob("caustic_addon-*.zip")
    return zip_path


def test_build_leaves_out_tests_samples_and_tooling(package):
    names = zipfile.ZipFile(package).namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names
    assert "caustic_addon/ui/operators.py" in names and "caustic_addon/blender/mesh_curvature.py" in names
    excluded_dirs = ("tests/", "sample_blends/", ".venv/", ".ci/", "out/", "dist/", "tools/", "docs/")
    for excluded in (*excluded_dirs, "contrib/", "build/"):
        assert not any(n.startswith(excluded) for n in names), excluded
    for excluded in ("Makefile", "pyproject.toml"):
        assert excluded not in names
    assert not any("__pycache__" in n or n.endswith(".pyc") for n in names)


def test_installed_extension_registers_and_bakes(package, tmp_path):
    """Install the built zip into a throw-away user folder; the operator runs under bl_ext.*."""
    code = f"""
import bpy, sys
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.extensions.package_install_files(
    filepath={str(package)!r}, repo="user_default", enable_on_install=True)
assert "bl_ext.user_default.caustic_addon" in bpy.context.preferences.addons.keys()
assert "bl_ext.user_default.caustic_addon.caustic_addon.blender.mesh_curvature" in sys.modules
assert "caustic_addon" not in sys.modules
bpy.ops.mesh.primitive_uv_sphere_add(radius=2.0)
assert bpy.ops.caustic.bake_curvature_attributes() == {{"FINISHED"}}
print("OK", bpy.context.active_object.data.attributes["mean_curvature"].data[0].value)
"""
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    env.pop("PYTHONPATH", None)
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=600, env=env, cwd=str(tmp_path)
    )
    assert out.returncode == 0, out.stdout + out.stderr
    last = out.stdout.strip().splitlines()[-1].split()
    assert last[0] == "OK" and float(last[1]) == pytest.approx(0.5, rel=0.02)


def test_make_extension_bundles_wheels_and_installs(tmp_path):
    """`make extension`'s zip: Blender's tool validates it, and installing it brings moderngl along."""
    build = subprocess.run(
        [sys.executable, os.path.join(ROOT, "tools", "build_extension.py")],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
    )
    assert build.returncode == 0, build.stdout + build.stderr
    (zip_path,) = [p for p in os.listdir(os.path.join(ROOT, "dist")) if p.startswith("caustic_addon-")]
    zip_path = os.path.join(ROOT, "dist", zip_path)
    names = zipfile.ZipFile(zip_path).namelist()
    wheels = [n for n in names if n.startswith("wheels/") and n.endswith(".whl")]
    for platform_tag in ("manylinux", "win_amd64", "macosx_11_0_arm64"):
        for pkg in ("moderngl-", "glcontext-", "openexr-"):
            assert any(pkg in w.lower() and platform_tag in w for w in wheels), (pkg, platform_tag)
    for platform_tag in ("manylinux", "win_amd64"):  # embreex has no macOS wheel
        assert any("embreex-" in w and platform_tag in w for w in wheels), platform_tag
    assert "caustic_addon/gpu/glsl/rayspace.glsl" in names
    code = f"""
import bpy, sys
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.extensions.package_install_files(
    filepath={zip_path!r}, repo="user_default", enable_on_install=True)
import glob, os
site = [p for p in sys.path if os.sep + "extensions" + os.sep in p]
found = sorted(os.path.basename(p) for s in site for p in glob.glob(os.path.join(s, "*.dist-info")))
print("OK", *found)
"""
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    env.pop("PYTHONPATH", None)
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=600, env=env, cwd=str(tmp_path)
    )
    assert out.returncode == 0, out.stdout + out.stderr
    last = out.stdout.strip().splitlines()[-1].split()
    assert last[0] == "OK"
    # Blender unpacked this platform's wheels into the extensions' own site-packages
    installed = " ".join(last[1:]).lower()
    for pkg in ("moderngl-5.13.0", "glcontext-3.1.0", "openexr-3.5.3", "embreex-4.4.0.post1"):
        assert pkg in installed, installed

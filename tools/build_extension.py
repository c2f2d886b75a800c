"""Build dist/<id>-<version>.zip with Blender's own extension tool, bundling wheels.

The repository root is the extension (``blender_manifest.toml``). Blender ships numpy but not
moderngl, glcontext, OpenEXR or embreex, so their wheels travel inside the zip for Linux x64,
Windows x64 and macOS (arm64, x64) where they exist, for CPython 3.11 (Blender 4.2 to 5.0). The
wheels are downloaded with pip into ``build/wheels`` (kept as a cache), the add-on is staged in
``build/extension`` with a manifest that lists them, and ``blender_ext.py build`` (shipped in the
bpy wheel) makes the zip, which is then validated. The committed manifest lists no wheels, so the
repository root stays valid on its own.

Run with the project's venv: ``make extension``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BUILD = ROOT / "build"
WHEELS = BUILD / "wheels"
STAGE = BUILD / "extension"
DIST = ROOT / "dist"

# embreex: the exact CPU bake (concave glass, curved receivers) needs Embree to be usable on real
# meshes; it publishes Linux and Windows wheels only, so macOS falls back to numpy's slow tracer.
PACKAGES = ("moderngl==5.13.0", "glcontext==3.1.0", "OpenEXR==3.5.3", "embreex==4.4.0.post1")
# Blender platform name -> pip platform tags to try, newest first.
PLATFORMS = {
    "linux-x64": ("manylinux_2_28_x86_64", "manylinux2014_x86_64", "manylinux1_x86_64"),
    "windows-x64": ("win_amd64",),
    "macos-arm64": ("macosx_11_0_arm64",),
    "macos-x64": ("macosx_10_15_x86_64", "macosx_10_9_x86_64", "macosx_11_0_x86_64"),
}


def blender_ext_tool() -> Path:
    import importlib.util

    spec = importlib.util.find_spec("bpy")  # the wheel's folder, without starting Blender
    if spec is None or spec.origin is None:
        raise SystemExit("error: the bpy module is not installed (run make setup)")
    base = Path(spec.origin).resolve().parent
    found = sorted(base.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not found:
        raise SystemExit("error: blender_ext.py not found in the bpy wheel")
    return found[-1]


def fetch_wheels() -> tuple[list[Path], list[str]]:
    """Download each package for each platform; return the wheels and what had none."""
    WHEELS.mkdir(parents=True, exist_ok=True)
    missing = []
    for plat, tags in PLATFORMS.items():
        for pkg in PACKAGES:
            name = pkg.split("==")[0].lower()
            wheels = WHEELS.glob("*.whl")
            if any(w.name.lower().startswith(name + "-") and _fits(w, plat) for w in wheels):
                continue
            cmd = [sys.executable, "-m", "pip", "download", "-q", "--no-deps", "--only-binary=:all:"]
            cmd += ["--python-version", "3.11", "--implementation", "cp", "-d", str(WHEELS)]
            for t in tags:
                cmd += ["--platform", t]
            r = subprocess.run([*cmd, pkg], capture_output=True, text=True)
            if r.returncode != 0:
                missing.append(f"{pkg} for {plat}")
    return sorted(WHEELS.glob("*.whl")), missing


def _fits(wheel: Path, plat: str) -> bool:
    tag = wheel.name.rsplit("-", 1)[-1]
    return {
        "linux-x64": "linux_x86_64" in tag or "manylinux" in tag and "x86_64" in tag,
        "windows-x64": "win_amd64" in tag,
        "macos-arm64": "macosx" in tag and ("arm64" in tag or "universal2" in tag),
        "macos-x64": "macosx" in tag and ("x86_64" in tag or "universal2" in tag),
    }[plat]


def stage(wheels: list[Path]) -> None:
    if STAGE.exists():
        shutil.rmtree(STAGE)
    STAGE.mkdir(parents=True)
    shutil.copy2(ROOT / "__init__.py", STAGE / "__init__.py")
    shutil.copytree(
        ROOT / "caustic_addon",
        STAGE / "caustic_addon",
        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"),
    )
    (STAGE / "wheels").mkdir()
    for w in wheels:
        shutil.copy2(w, STAGE / "wheels" / w.name)
    manifest = (ROOT / "blender_manifest.toml").read_text(encoding="utf-8")
    listed = ",\n".join(f'  "./wheels/{w.name}"' for w in wheels)
    platforms = ", ".join(f'"{p}"' for p in PLATFORMS)
    extra = f"\nplatforms = [{platforms}]\nwheels = [\n{listed},\n]\n"
    # top-level keys must come before the first [table]
    head, sep, tail = manifest.partition("\n[")
    (STAGE / "blender_manifest.toml").write_text(head + "\n" + extra + sep + tail, encoding="utf-8")


def main() -> int:
    tool = blender_ext_tool()
    wheels, missing = fetch_wheels()
    for m in missing:
        print(f"note: no wheel of {m}; the add-on falls back to what that platform has", file=sys.stderr)
    stage(wheels)
    DIST.mkdir(exist_ok=True)
    env = dict(os.environ)
    for args in (["validate", str(STAGE)], ["build", "--source-dir", str(STAGE), "--output-dir", str(DIST)]):
        r = subprocess.run([sys.executable, str(tool), *args], env=env, text=True, capture_output=True)
        sys.stdout.write(r.stdout)
        if r.returncode != 0:
            sys.stderr.write(r.stderr)
            print(f"error: blender_ext.py {args[0]} failed", file=sys.stderr)
            return 1
    zips = sorted(DIST.glob("*.zip"), key=lambda p: p.stat().st_mtime)
    print(f"built {zips[-1].relative_to(ROOT)} with {len(wheels)} wheels")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

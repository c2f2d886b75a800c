"""Build the bundled sample scenes and save them as small compressed .blend files.

Run from the repository root with the Blender 4.2 LTS venv (``make samples``):

    .venv42/bin/python sample_blends/make_samples.py

Files saved by Blender 5.0 cannot be opened by 4.2 ("not a blend file"), while 4.2 files open in
every later version, so the committed samples are written by bpy 4.2 (the script refuses newer
bpy unless --any-version is given). The add-on is registered while building, so the scenes carry
their roles and settings in ``scene.caustic``. The same scene-building code lives in
caustic_addon/blender/samples.py and caustic_addon/blender/sample_scenes.py, so the command line
can build the scenes in memory when these files are not shipped (an installed extension).
"""

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

import bpy  # noqa: E402

import caustic_addon  # noqa: E402
from caustic_addon.blender import sample_scenes, samples  # noqa: E402


def _save(build, filename):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.preferences.filepaths.save_version = 0  # no .blend1 backups next to the samples
    build(bpy.context.scene)
    out = os.path.join(HERE, filename)
    bpy.ops.wm.save_as_mainfile(filepath=out, compress=True)
    print(f"wrote {out} ({os.path.getsize(out) / 1024:.0f} KiB)")


def main():
    """``make_samples.py [FILE.blend ...] [--any-version]``: every sample, or the ones named."""
    if bpy.app.version[:2] != (4, 2) and "--any-version" not in sys.argv:
        raise SystemExit(
            f"make_samples: bpy {bpy.app.version_string} would write files Blender 4.2 cannot open; "
            "run it with .venv42/bin/python (make samples) or pass --any-version"
        )
    builds = {
        samples.SAMPLE_FILE: samples.build_curvature_scene,
        samples.CAUSTICS_FILE: samples.build_caustics_scene,
        sample_scenes.WATER_FILE: sample_scenes.build_water_scene,
        sample_scenes.RING_FILE: sample_scenes.build_ring_scene,
        sample_scenes.DISPERSION_FILE: sample_scenes.build_dispersion_scene,
        sample_scenes.DRAGON_FILE: sample_scenes.build_dragon_scene,
    }
    wanted = [a for a in sys.argv[1:] if not a.startswith("--")] or list(builds)
    unknown = [w for w in wanted if w not in builds]
    if unknown:
        raise SystemExit(f"make_samples: no sample named {', '.join(unknown)} (samples: {', '.join(builds)})")
    caustic_addon.register()
    try:
        for filename in wanted:
            if filename == sample_scenes.DRAGON_FILE and sample_scenes.find_dragon() is None:
                print(
                    "make_samples: no dragon model found (../shared/models); "
                    "curvature_dragon.blend not rebuilt"
                )
                continue
            _save(builds[filename], filename)
    finally:
        caustic_addon.unregister()


if __name__ == "__main__":
    main()

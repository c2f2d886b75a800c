"""Build the bundled sample scenes and save them as small compressed .blend files.

Run from the repository root:  .venv/bin/python sample_blends/make_samples.py
The same scene-building code lives in caustic_addon/samples.py, so the command line can build the
scene in memory when these files are not shipped (an installed extension).
"""

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

import bpy  # noqa: E402

from caustic_addon import samples  # noqa: E402


def _save(build, filename):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    build(bpy.context.scene)
    out = os.path.join(HERE, filename)
    bpy.ops.wm.save_as_mainfile(filepath=out, compress=True)
    print(f"wrote {out} ({os.path.getsize(out) / 1024:.0f} KiB)")


def main():
    _save(samples.build_curvature_scene, samples.SAMPLE_FILE)
    _save(samples.build_caustics_scene, samples.CAUSTICS_FILE)


if __name__ == "__main__":
    main()

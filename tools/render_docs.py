"""Render the README's pictures: a sample baked through the operators, then Cycles on the CPU.

    .venv/bin/python tools/render_docs.py [SAMPLE.blend ...]

Writes docs/images/<sample>.png (320x240, 32 samples, denoiser off) with the caustic added to the
receiver's material by the bake (Emission + Add Shader), the glass casting its normal shadow and
Cycles' own refractive/reflective caustics off.
"""

import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import bpy  # noqa: E402

import caustic_addon  # noqa: E402

DEFAULT = ("caustics_sphere.blend", "caustics_ring.blend")


def render(filename, rays=384, size=256):
    bpy.ops.wm.open_mainfile(filepath=os.path.join(ROOT, "sample_blends", filename))
    caustic_addon.register()
    try:
        sc = bpy.context.scene
        sc.caustic.caustic_backend = "numpy"
        t0 = time.perf_counter()
        bpy.ops.caustic.roles_from_selection()
        bpy.ops.caustic.bake_caustics(rays=rays, size=size)
        bake_s = time.perf_counter() - t0
        world = bpy.data.worlds.new("Dark")
        if world.node_tree is None:
            world.use_nodes = True
        world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.02
        sc.world = world
        sc.render.engine = "CYCLES"
        sc.cycles.device = "CPU"
        sc.cycles.samples = 32
        sc.cycles.use_denoising = False
        # Cycles' own (noisy) caustics off: the baked texture is the caustic, don't count it twice.
        sc.cycles.caustics_refractive = False
        sc.cycles.caustics_reflective = False
        sc.render.resolution_x, sc.render.resolution_y = 320, 240
        sc.render.resolution_percentage = 100
        sc.render.image_settings.file_format = "PNG"
        name = os.path.splitext(filename)[0]
        sc.render.filepath = os.path.join(ROOT, "docs", "images", f"{name}.png")
        t1 = time.perf_counter()
        bpy.ops.render.render(write_still=True)
        print(f"{name}: bake {bake_s:.1f} s ({sc.caustic.caustic_last_result.splitlines()[0]}), "
              f"render {time.perf_counter() - t1:.1f} s -> {sc.render.filepath}")  # fmt: skip
    finally:
        caustic_addon.unregister()


if __name__ == "__main__":
    for f in [a for a in sys.argv[1:] if a.endswith(".blend")] or DEFAULT:
        render(f)

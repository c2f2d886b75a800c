"""Live-preview benchmark: milliseconds per preview update (passes + draw) against the ray grid.

``python -m caustic_addon bench preview [--rays 64,128,256] [--size 128] [--repeat 15]
[--width 960 --height 540]`` (needs bpy: the preview runs on Blender's gpu host).

On the sample scene (``sample_blends/caustics_sphere.blend``, else ``samples.build_caustics_scene``:
a 96 x 48 glass ball over a floor under a point light), the add-on registered and the preview on,
each update moves the light a little (as a drag does: the depsgraph handler marks the light dirty),
then times :func:`caustic_addon.blender.live_preview.draw_preview` into an offscreen of the sample camera's
view, finished with a one-pixel read so the GPU's work is inside the time (the interactive path
itself reads nothing). Columns: the whole update for a light drag (only the light re-read from
Blender) and for a glass edit (every role re-read), its parts for the light drag (extract: read the
dirty roles; upload: ``CausticPasses.set_scene`` on the CPU; passes + draw: the GPU work, to the
sync), and a redraw with nothing changed (draw only). Medians over ``--repeat`` updates; the CPU
column is the process's CPU time of a light drag (llvmpipe draws on the process's threads, so on a
shared machine it is steadier than wall time; on a GPU it leaves the GPU's time out).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

__all__ = ["preview_rows", "main"]


def _scene():
    import bpy

    from ..blender import samples

    path = samples.repo_sample_file(samples.CAUSTICS_FILE)
    if path:
        bpy.ops.wm.open_mainfile(filepath=path)
        objs = bpy.data.objects
        roles = {
            "glass": objs.get(samples.CAUSTICS_GLASS),
            "light": objs.get(samples.CAUSTICS_LIGHT),
            "receiver": objs.get(samples.CAUSTICS_RECEIVER),
        }
        if all(roles.values()):
            return roles, path
    bpy.ops.wm.read_homefile(use_empty=True)
    return samples.build_caustics_scene(), "samples.build_caustics_scene()"


def _camera_matrices(scene, width, height):
    cam = scene.camera
    view = np.array(cam.matrix_world.inverted(), dtype=np.float64)
    dg = __import__("bpy").context.evaluated_depsgraph_get()
    proj = np.array(cam.calc_matrix_camera(dg, x=width, y=height), dtype=np.float64)
    return view, proj


def preview_rows(rays=(64, 128, 256), size=128, repeat=15, width=960, height=540, notes=None):
    """One dict per ray grid: rays, size, drag_ms, glass_ms, extract_ms, upload_ms, gpu_ms, redraw_ms."""
    import bpy
    import gpu

    import caustic_addon
    from caustic_addon.blender import live_preview
    from caustic_addon.gpu.host import get_host

    get_host("blender")  # warms Blender's GPU context up in background mode
    roles, source = _scene()
    caustic_addon.register()
    rows = []
    try:
        scene = bpy.context.scene
        s = scene.caustic
        s.glass, s.light, s.receiver = roles["glass"], roles["light"], roles["receiver"]
        pv = scene.caustic_preview
        pv.show = True
        view, proj = _camera_matrices(scene, width, height)
        off = gpu.types.GPUOffScreen(width, height, format="RGBA16F")
        light = roles["light"]
        base = light.location.copy()
        try:
            for n in rays:
                pv.rays, pv.size = int(n), int(size)
                inputs = live_preview.preview_inputs(bpy.context)

                def one(dirty=None, inputs=inputs):
                    if dirty == "light":
                        light.location.x = base.x + 0.01 * np.random.uniform(-1, 1)
                        bpy.context.view_layer.update()
                    elif dirty == "all":
                        live_preview.state.dirty_roles |= set(live_preview.ROLES)
                        live_preview.state.dirty = True
                    dg = bpy.context.evaluated_depsgraph_get()
                    with off.bind():
                        fb = gpu.state.active_framebuffer_get()
                        fb.clear(color=(0.0, 0.0, 0.0, 1.0), depth=1.0)
                        t0, c0 = time.perf_counter(), time.process_time()
                        live_preview.draw_preview(dg, inputs, view, proj)
                        fb.read_color(0, 0, 1, 1, 4, 0, "FLOAT")  # sync (timing only)
                        return time.perf_counter() - t0, time.process_time() - c0

                one("all")  # first update: passes made, shaders built
                drag, drag_cpu, parts, glass, redraw = [], [], [], [], []
                for _ in range(repeat):
                    wall, cpu = one("light")
                    drag.append(wall)
                    drag_cpu.append(cpu)
                    t = dict(live_preview.state.timings)
                    parts.append((t["extract"], t["upload"], drag[-1] - t["extract"] - t["upload"]))
                    redraw.append(one()[0])
                for _ in range(max(3, repeat // 3)):
                    glass.append(one("all")[0])
                p = np.median(np.array(parts), axis=0)
                rows.append(
                    {
                        "rays": int(n),
                        "size": int(size),
                        "drag_ms": 1e3 * float(np.median(drag)),
                        "drag_cpu_ms": 1e3 * float(np.median(drag_cpu)),
                        "glass_ms": 1e3 * float(np.median(glass)),
                        "extract_ms": 1e3 * float(p[0]),
                        "upload_ms": 1e3 * float(p[1]),
                        "gpu_ms": 1e3 * float(p[2]),
                        "redraw_ms": 1e3 * float(np.median(redraw)),
                    }
                )
        finally:
            off.free()
            light.location = base
        if notes is not None:
            notes.append(
                f"preview on {source}, {width}x{height} view, {gpu.platform.renderer_get()}, "
                f"medians of {repeat} updates"
            )
    finally:
        caustic_addon.unregister()
    return rows


def format_rows(rows) -> str:
    head = (
        "| rays | texels | light drag ms | (CPU ms) | glass edit ms "
        "| extract | upload | passes+draw | redraw ms |"
    )
    lines = [head, "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(
            f"| {r['rays']}^2 | {r['size']}^2 | {r['drag_ms']:.1f} | {r['drag_cpu_ms']:.1f} "
            f"| {r['glass_ms']:.1f} | "
            f"{r['extract_ms']:.1f} | {r['upload_ms']:.1f} | {r['gpu_ms']:.1f} | {r['redraw_ms']:.2f} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m caustic_addon bench preview", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--rays", default="64,128,256", help="comma-separated ray grids")
    ap.add_argument("--size", type=int, default=128, help="preview texture size")
    ap.add_argument("--repeat", type=int, default=15, help="updates per grid")
    ap.add_argument("--width", type=int, default=960)
    ap.add_argument("--height", type=int, default=540)
    args = ap.parse_args(argv)
    try:
        import bpy  # noqa: F401
    except ImportError:
        print("error: 'bench preview' needs bpy (the preview runs on Blender's gpu)")
        return 2
    notes = []
    rows = preview_rows(
        tuple(int(x) for x in args.rays.split(",") if x),
        args.size,
        args.repeat,
        args.width,
        args.height,
        notes,
    )
    print(format_rows(rows))
    for n in notes:
        print(n)
    goal = [r for r in rows if r["rays"] == 128]
    if goal:
        ms = goal[0]["drag_ms"]
        print(f"goal: under 50 ms per update at 128^2 rays: {ms:.1f} ms ({'met' if ms < 50 else 'missed'})")
    return 0

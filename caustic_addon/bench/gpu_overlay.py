"""Overlay rows of ``bench curvature --gpu``: the image-space mean-curvature overlay per frame.

For the scanned models (bunny, dragon) and the finest analytic sphere and torus, on every host
that can be made here, :class:`caustic_addon.gpu.passes.overlay.MeanCurvatureOverlay` renders
1920 x 1080 frames (480 x 270 with ``--quick``) the way the viewport's draw handler does
(``keep_h=False``: raster with depth test, culling the hidden side of closed meshes, the
automatic range's 128 x 128 sample read back, curvature and colour in one pass over the meshes'
screen rectangle). The time is the median over ``repeat`` frames after one warm-up frame, each
frame ending with a 1 x 1 read of a pass that samples the overlay texture, so the GPU work is
finished; the note gives the process's CPU time per frame too (llvmpipe draws on this process's
threads, so on a machine shared with other work it is the steadier figure: wall time on an idle
machine lies between it and it divided by the cores), and the upload of the mesh (once per object
in the viewport). Blending the overlay over the view (one textured quad in Blender) is not
included.

Camera: 50 degrees vertical field of view, the mesh's bounding sphere filling 90 % of the frame
height, seen from the front and a little above and to the side (models: y up, as the files are;
analytic surfaces: z up). Errors (analytic surfaces only) come from one more frame of the full
path (``keep_h=True``): ``|H - truth| / max|truth|`` over the valid pixels, truth per pixel from
the closed form at the pixel's position (sphere 1/R; torus (R + 2 r cos v) / (2 r (R + r cos v))
with cos v = (rho - R) / r). 'invalid' counts covered pixels the mask leaves out (silhouettes,
occlusion edges).
"""

from __future__ import annotations

import time

import numpy as np

from ..gpu.host import ShaderSpec

SIZE = (1920, 1080)
QUICK_SIZE = (480, 270)
HOSTS = ("moderngl", "blender")
SHORT = {"moderngl": "mgl", "blender": "bpy"}
FOV_DEG = 50.0

EXPLANATION = (
    "overlay rows: 'ovlNp mgl' / 'ovlNp bpy' = the mean-curvature overlay at 16:9, N lines, on the\n"
    "  moderngl / Blender gpu host, median ms per frame (viewport path, GPU finished); H errors over\n"
    "  valid pixels (sphere, torus); 'invalid' = covered pixels masked at silhouettes and occlusion edges"
)

#: Reads the overlay texture into a 1 x 1 target: reading that back waits for the frame.
_PROBE = ShaderSpec(
    name="caustic_bench_probe",
    vertex_source="void main() { gl_Position = vec4(pos, 0.0, 1.0); }\n",
    fragment_source="void main() { out_color = texelFetch(tex, textureSize(tex, 0) / 2, 0); }\n",
    vertex_in=(("vec2", "pos"),),
    fragment_out=("out_color",),
    samplers=("tex",),
    libraries=(),
)


def look_at(eye, target, up) -> np.ndarray:
    """World-to-eye matrix (GL convention: the eye looks down -z)."""
    eye, target, up = (np.asarray(x, dtype=np.float64) for x in (eye, target, up))
    f = target - eye
    f /= np.linalg.norm(f)
    s = np.cross(f, up)
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def perspective(fovy_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    t = 1.0 / np.tan(np.radians(fovy_deg) / 2)
    m = np.zeros((4, 4))
    m[0, 0], m[1, 1] = t / aspect, t
    m[2, 2], m[2, 3], m[3, 2] = (far + near) / (near - far), 2 * far * near / (near - far), -1.0
    return m


def camera(vertices, width: int, height: int, z_up: bool):
    """(view, projection) framing the mesh's bounding sphere (see the module docstring)."""
    v = np.asarray(vertices, dtype=np.float64)
    lo, hi = v.min(0), v.max(0)
    c = 0.5 * (lo + hi)
    rad = 0.5 * float(np.linalg.norm(hi - lo)) or 1.0
    dist = rad / np.sin(np.radians(FOV_DEG) / 2) / 0.9
    if z_up:
        d, up = np.array([0.4, -1.0, 0.35]), (0.0, 0.0, 1.0)
    else:
        d, up = np.array([0.4, 0.35, 1.0]), (0.0, 1.0, 0.0)
    eye = c + dist * d / np.linalg.norm(d)
    return look_at(eye, c, up), perspective(FOV_DEG, width / height, 0.05 * dist, 4.0 * dist)


def _truth(mesh, position):
    if mesh is None:
        return None
    if mesh.name == "sphere":
        return np.full(position.shape[:2], 1.0 / float(mesh.params.get("R", 1.0)))
    if mesh.name == "torus":
        R, r = float(mesh.params["R"]), float(mesh.params["r"])
        cv = np.clip((np.hypot(position[..., 0], position[..., 1]) - R) / r, -1.0, 1.0)
        return (R + 2 * r * cv) / (2 * r * (R + r * cv))
    return None


def _inputs(case):
    t = case.truth
    if t is not None:
        if t.name not in ("sphere", "torus"):
            return None
        return t.vertices, t.normals, t.faces, t
    from ..core.curvature import prepare_mesh, vertex_normals

    v, f, _origin, _dropped = prepare_mesh(case.vertices, case.faces)
    nrm, _valid = vertex_normals(v, f, "max")
    return case.vertices, nrm, case.faces, None


def _make_hosts(names, notes):
    from ..gpu.host import GPUUnavailable, get_host

    hosts = {}
    for name in names:
        try:
            if name == "blender":
                import bpy  # noqa: F401  (Blender's gpu host lives under bpy)
            hosts[name] = get_host(name)
        except (ImportError, GPUUnavailable) as exc:
            notes.append(f"GPU host {name}: unavailable ({exc})")
    return hosts


def measure(host, vertices, normals, faces, width, height, repeat, z_up, truth_mesh=None):
    """(ms per frame median, upload ms, frame-info dict) of the viewport path on ``host``."""
    from ..gpu.passes.overlay import MeanCurvatureOverlay

    ov = MeanCurvatureOverlay(host, keep_h=False)
    probe = host.program(_PROBE)
    quad = host.fullscreen_mesh(probe)
    px = host.texture(1, 1)
    fb = host.framebuffer([px])
    try:
        t0 = time.perf_counter()
        mesh = ov.upload(vertices, normals, faces)
        upload_ms = 1e3 * (time.perf_counter() - t0)
        view, proj = camera(vertices, width, height, z_up)
        times, cpu = [], []
        for i in range(max(1, repeat) + 1):
            t0, c0 = time.perf_counter(), time.process_time()
            tex = ov.render([mesh], view, proj, width, height)
            host.draw(fb, probe, quad, textures={"tex": tex})
            host.read(fb)
            if i:  # the first frame allocates targets and compiles on first use
                times.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
        info = {
            "range": ov.last_range,
            "cull": ov._cull_mode(mesh, proj @ view, False),
            "cpu_ms": 1e3 * float(np.median(cpu)),
        }
    finally:
        ov.close()
        host.release(fb, px, quad, probe)
    from ..gpu.passes.overlay import render_mean_curvature

    r = render_mean_curvature(host, [(vertices, normals, faces)], view, proj, width, height)
    covered = r.mesh >= 0
    info["covered"] = float(covered.mean())
    info["valid"] = float(r.valid.mean())
    info["masked"] = int((covered & ~r.valid).sum())
    t = _truth(truth_mesh, r.position)
    if t is not None and r.valid.any():
        scale = float(np.abs(t[r.valid]).max())
        e = np.abs(r.H - t)[r.valid] / scale
        info["H"] = (float(np.median(e)), float(np.percentile(e, 95)))
    return 1e3 * float(np.median(times)), upload_ms, info


def overlay_rows(cases, *, repeat: int, notes: list, quick: bool = False, host_names=HOSTS):
    """Rows (:class:`caustic_addon.bench.curvature.Row`) of the overlay for the scanned models and
    the finest analytic sphere and torus, on each host."""
    from .curvature import Row

    width, height = QUICK_SIZE if quick else SIZE
    finest = {}
    for c in cases:  # the analytic rows of the finest grid only
        if c.truth is not None and c.truth.name in ("sphere", "torus"):
            finest[c.truth.name] = c
    chosen = [c for c in cases if c.truth is None or finest.get(c.truth.name) is c]
    hosts = _make_hosts(host_names, notes)
    rows = []
    try:
        for case in chosen:
            inputs = _inputs(case)
            if inputs is None:
                continue
            V, N, F, truth = inputs
            for hname, host in hosts.items():
                method = f"ovl{height}p {SHORT[hname]}"
                try:
                    ms, up_ms, info = measure(host, V, N, F, width, height, repeat, truth is not None, truth)
                except Exception as exc:  # a host failing must not stop the benchmark
                    rows.append(
                        Row(case.label, len(F), method, float("nan"), note=f"{type(exc).__name__}: {exc}")
                    )
                    continue
                row = Row(case.label, len(F), method, ms, H=info.get("H"), invalid=info["masked"])
                row.note = (
                    f"{1e3 / ms:.0f} fps, cpu {info['cpu_ms']:.0f} ms; upload {up_ms:.0f} ms; "
                    f"covered {100 * info['covered']:.1f}%, valid {100 * info['valid']:.1f}%; "
                    f"range {info['range']:.3g}; cull {info['cull']}"
                )
                rows.append(row)
    finally:
        for host in hosts.values():
            host.close()
    if rows:
        notes.append(EXPLANATION)
        for r in rows:
            if r.mesh == "dragon" and np.isfinite(r.ms):
                notes.append(
                    f"overlay goal: dragon {r.method} {r.ms:.1f} ms per frame at {width}x{height} (< 100)"
                )
    return rows

"""Section 3, growth: time and traced memory against rays, glass triangles and faces."""

from __future__ import annotations

import time
import tracemalloc
from pathlib import Path

import numpy as np

from .. import scenes as S
from .config import Config
from .plots import _plt
from .running import Log
from .stats import loglog_slope


def _traced(fn):
    """(result, seconds, peak traced MiB) of one ``fn()`` call under ``tracemalloc``.

    The bake's cost is in large numpy arrays (few allocations), so tracing adds little to the time
    (measured at 256^2 rays: within the run-to-run spread); one call gives both numbers.
    """
    tracemalloc.start()
    tracemalloc.reset_peak()
    base, _ = tracemalloc.get_traced_memory()
    try:
        t0 = time.perf_counter()
        res = fn()
        dt = time.perf_counter() - t0
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return res, dt, (peak - base) / 2**20


def _mem_available_gib():
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable"):
                return int(line.split()[1]) / 2**20
    except OSError:
        pass
    return float("inf")


def run_growth(cfg: Config, log: Log):
    from ...bake import bake_caustics
    from ...core import caustic_scenes as cs
    from ...core.curvature import vertex_curvature
    from ...core.scene import BakeSettings, CausticScene, Glass

    out = {"rays": [], "tris": [], "faces": [], "notes": []}
    sc = S.make_scene("sphere-point")
    per_ray = None
    t_prev = None
    for n in cfg.growth_rays:
        left = cfg.budget_s - (time.perf_counter() - log.t0) - 60.0 * (cfg.mode == "full")
        if n in cfg.growth_rays_optional and t_prev is not None and 4.5 * t_prev > left:
            out["notes"].append(
                f"{n}^2 rays skipped: about {4.5 * t_prev:.0f} s expected (4.5 x the last point, as "
                f"measured on a quiet machine), more than the {max(left, 0):.0f} s left of the report's "
                f"{cfg.budget_s / 60:.0f}-minute budget"
            )
            log("  " + out["notes"][-1])
            continue
        if per_ray is not None and per_ray * n * n / 2**10 > 0.6 * _mem_available_gib():
            out["notes"].append(
                f"{n}^2 rays skipped: it would need about {per_ray * n * n / 2**10:.1f} GiB "
                f"(measured {per_ray * 2**20:.0f} bytes per ray), more than 60% of the memory available now"
            )
            log("  " + out["notes"][-1])
            continue
        _, dt, mb = _traced(lambda n=n: bake_caustics(sc, BakeSettings(rays=n, size=cfg.growth_rays_size)))
        out["rays"].append((n * n, dt, mb))
        per_ray = mb / (n * n)
        t_prev = dt
        log(f"  growth rays {n}^2: {dt:.2f} s, {mb:.0f} MiB")
    light, rec = sc.light, sc.receiver
    series = []
    for target in cfg.growth_tris:
        rings = max(4, int(round(np.sqrt(target / 4.0))))
        v, f, nn = cs.uv_sphere(0.5, 2 * rings, rings, center=(0.0, 0.0, 1.0))
        series.append(("UV sphere", v, f, nn))
    if cfg.growth_bunny_levels >= 0:
        V, F, N = S.bunny_mesh(height=1.0, base=0.5)
        series.append(("bunny", V, F, N))
        for _ in range(cfg.growth_bunny_levels):
            V, F = S.subdivide(V, F)
            series.append(("bunny", V, F, S.vertex_normals(V, F)))
    for kind, v, f, nn in series:
        scene = CausticScene([Glass(v, f, nn)], light, rec)
        _, dt, mb = _traced(
            lambda scene=scene: bake_caustics(scene, BakeSettings(rays=cfg.growth_tris_rays, size=128))
        )
        out["tris"].append((kind, len(f), dt, mb))
        log(f"  growth glass {kind} {len(f)} triangles: {dt:.2f} s, {mb:.0f} MiB")
    from ...core import surfaces

    for target in cfg.growth_faces:
        nu = max(8, int(round(np.sqrt(target / 2.0))))  # a UV sphere has 2 nu^2 faces
        m = surfaces.sphere(nu, nu)
        V, F = m.vertices, m.faces
        _, dt, mb = _traced(lambda V=V, F=F: vertex_curvature(V, F))
        out["faces"].append((len(F), dt, mb))
        log(f"  growth curvature {len(F)} faces: {dt * 1e3:.0f} ms, {mb:.0f} MiB")
    return out


def plot_growth(gr, path):
    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(13, 7))
    sets = [
        ("caustic bake against rays", "rays", [(n, t, m) for n, t, m in gr["rays"]], {"sphere": None}),
        ("caustic bake against glass triangles", "glass triangles", None, None),
        ("mesh curvature against faces", "faces", [(n, t, m) for n, t, m in gr["faces"]], {"sphere": None}),
    ]
    for j, (title, xl, pts, _) in enumerate(sets):
        if j == 1:
            groups = {}
            for kind, n, t, m in gr["tris"]:
                groups.setdefault(kind, []).append((n, t, m))
        else:
            groups = {"": pts}
        for kind, g in groups.items():
            if not g:
                continue
            n = np.array([x[0] for x in g], float)
            t = np.array([x[1] for x in g], float)
            m = np.array([x[2] for x in g], float)
            st, sm = loglog_slope(n, t), loglog_slope(n, m)
            lt = f"{kind} slope {st:.2f}" if np.isfinite(st) else f"{kind} (one point)"
            lm = f"{kind} slope {sm:.2f}" if np.isfinite(sm) else f"{kind} (one point)"
            axes[0, j].loglog(n, t, "o-", label=lt.strip())
            axes[1, j].loglog(n, np.maximum(m, 1e-3), "o-", label=lm.strip())
        for i, yl in enumerate(("seconds", "peak traced MiB")):
            ax = axes[i, j]
            if len(ax.lines):
                n0 = ax.lines[0].get_xdata()
                y0 = ax.lines[0].get_ydata()
                ax.loglog(n0, y0[-1] * n0 / n0[-1], ":", color="gray", label="slope 1")
            ax.set_xlabel(xl)
            ax.set_ylabel(yl)
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=7)
        axes[0, j].set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=75)
    plt.close(fig)


def markdown(L, cfg, ctx):
    """The document's 'Growth' part, appended to ``L``."""
    gr = ctx.get("growth")
    if gr:
        L.append("## Growth\n")
        L.append(f"Command: `{ctx['command']}` (section `growth`).\n")
        L.append(
            "Seconds and memory from one call under `tracemalloc` (the bake's work is in a few large "
            "numpy arrays, so tracing costs little time): its peak traced allocation (numpy and Python "
            "allocations; Embree's BVH, allocated in C++, is not counted) above what was traced "
            "before the call. "
            "Slopes: least squares on log–log over the three largest sizes (1 = linear).\n"
        )
        L.append(f"Caustic bake against rays (sphere-point, {cfg.growth_rays_size}² texels, numpy):\n")
        L.append("| rays | seconds | peak MiB |\n|---|---|---|")
        for n, t, m in gr["rays"]:
            L.append(f"| {int(round(np.sqrt(n)))}² | {t:.3f} | {m:.1f} |")
        L.append(
            f"\nslope: time {loglog_slope([x[0] for x in gr['rays']], [x[1] for x in gr['rays']]):.2f}, "
            f"memory {loglog_slope([x[0] for x in gr['rays']], [x[2] for x in gr['rays']]):.2f}\n"
        )
        L.append(
            f"Caustic bake against glass triangles ({cfg.growth_tris_rays}² rays, 128² texels; UV "
            "spheres, and the bunny "
            "subdivided by midpoint subdivision, 4× per level):\n"
        )
        L.append("| glass | triangles | seconds | peak MiB |\n|---|---|---|---|")
        for kind, n, t, m in gr["tris"]:
            L.append(f"| {kind} | {n} | {t:.3f} | {m:.1f} |")
        for kind in sorted({x[0] for x in gr["tris"]}):
            g = [x for x in gr["tris"] if x[0] == kind]
            if len(g) >= 2:
                L.append(
                    f"\n{kind} slope: time {loglog_slope([x[1] for x in g], [x[2] for x in g]):.2f}, "
                    f"memory {loglog_slope([x[1] for x in g], [x[3] for x in g]):.2f}"
                )
        L.append("\nMesh-space curvature (`vertex_curvature`, H and K) against faces (UV spheres):\n")
        L.append("| faces | ms | peak MiB |\n|---|---|---|")
        for n, t, m in gr["faces"]:
            L.append(f"| {n} | {1e3 * t:.1f} | {m:.1f} |")
        L.append(
            f"\nslope: time {loglog_slope([x[0] for x in gr['faces']], [x[1] for x in gr['faces']]):.2f}, "
            f"memory {loglog_slope([x[0] for x in gr['faces']], [x[2] for x in gr['faces']]):.2f}\n"
        )
        for n in gr.get("notes", []):
            L.append(f"- note: {n}")
        for f in ctx["figs"].get("growth", []):
            L.append(f"![growth]({f})")
        L.append("")

"""The main job (``python -m caustic_addon`` with no arguments): bake the bundled samples into out/.

Caustics (the glass-sphere sample): ``caustics.exr`` (irradiance in W/m^2, channels R, G, B, top
row = v = 1), ``caustics.png`` (a tone-mapped preview), ``caustics_figure.png`` (the image in
metres with a colour bar and a profile through the brightest texel), ``caustics.blend`` (the scene
with the image packed) and ``caustics.json`` (time, rays, size, backend and the flux books).

Curvature: ``demo.blend`` (the sample with ``mean_curvature``/``gaussian_curvature`` attributes and a
material that shows H), ``curvature.json`` (timings, ranges and the error against the analytic
curvature of each parametric object) and ``curvature_dini.png`` (the paper's Figure 8 (b)/(c):
Dini's surface coloured by analytic and by estimated H, and the error).
"""

from __future__ import annotations

import json
import os
import sys

import numpy as np


def _errors(est: np.ndarray, truth: np.ndarray) -> dict:
    err = np.abs(est - truth)
    return {"median": float(np.median(err)), "p95": float(np.percentile(err, 95)), "max": float(err.max())}


def _plot(path: str, pm, H_est: np.ndarray) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    v = pm.vertices
    quads = pm.quads
    lo, hi = np.percentile(pm.H, [1, 99])
    norm = matplotlib.colors.TwoSlopeNorm(vmin=min(lo, -1e-6), vcenter=0.0, vmax=max(hi, 1e-6))
    err = np.abs(H_est - pm.H)
    panels = [
        ("analytic H", pm.H, "coolwarm", norm),
        ("estimated H (mesh space)", H_est, "coolwarm", norm),
        ("|error| of H", err, "magma", matplotlib.colors.Normalize(0.0, max(np.percentile(err, 99), 1e-9))),
    ]
    fig = plt.figure(figsize=(15, 5.4))
    for k, (title, values, cmap, nrm) in enumerate(panels):
        ax = fig.add_subplot(1, 3, k + 1, projection="3d")
        face_values = values[quads].mean(axis=1)
        poly = Poly3DCollection(v[quads], facecolors=plt.get_cmap(cmap)(nrm(face_values)), linewidths=0.1)
        poly.set_edgecolor((0, 0, 0, 0.15))
        ax.add_collection3d(poly)
        ax.set_xlim(v[:, 0].min(), v[:, 0].max())
        ax.set_ylim(v[:, 1].min(), v[:, 1].max())
        ax.set_zlim(v[:, 2].min(), v[:, 2].max())
        ax.set_box_aspect(np.ptp(v, axis=0))
        ax.view_init(elev=18, azim=-60)
        ax.set_axis_off()
        ax.set_title(title)
        sm = plt.cm.ScalarMappable(norm=nrm, cmap=cmap)
        fig.colorbar(sm, ax=ax, shrink=0.6, pad=0.02)
    fig.suptitle(
        f"Dini surface (eq. 14), {len(v)} vertices, {2 * len(quads)} triangles: "
        f"median |H error| {np.median(err):.2e}"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _caustics_figure(path: str, image: np.ndarray, extent, summary: str, zoom: float = 0.4) -> None:
    """The floor in log scale, a linear close-up of the brightest part, and a profile through it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lum = image[:, :, :3].mean(axis=2).astype(np.float64)
    iy, ix = np.unravel_index(np.argmax(lum), lum.shape)
    h, w = lum.shape
    x0, x1, y0, y1 = extent
    xs = x0 + (np.arange(w) + 0.5) / w * (x1 - x0)
    ys = y0 + (np.arange(h) + 0.5) / h * (y1 - y0)
    peak = max(float(lum.max()), 1e-12)
    fig, axes = plt.subplots(1, 3, figsize=(16, 5.0), gridspec_kw={"width_ratios": [1.15, 1.15, 1]})
    ax0, ax1, ax2 = axes
    log = matplotlib.colors.LogNorm(vmin=peak * 1e-4, vmax=peak)
    im0 = ax0.imshow(np.maximum(lum, peak * 1e-4), origin="lower", extent=extent, cmap="inferno", norm=log)
    ax0.set_title("whole floor, log scale")
    fig.colorbar(im0, ax=ax0, label="W/m$^2$")
    cx, cy = xs[ix], ys[iy]
    zx = (xs > cx - zoom) & (xs < cx + zoom)
    zy = (ys > cy - zoom) & (ys < cy + zoom)
    sub = lum[np.ix_(zy, zx)]
    vmax = float(np.percentile(sub, 99.0)) if sub.size else peak
    zext = (xs[zx][0], xs[zx][-1], ys[zy][0], ys[zy][-1]) if sub.size else extent
    im1 = ax1.imshow(sub, origin="lower", extent=zext, cmap="inferno", vmin=0.0, vmax=max(vmax, 1e-12))
    ax1.axhline(cy, color="c", lw=0.6)
    ax1.set_title(f"close-up, linear (clipped at the 99th percentile, peak {peak:.3g} W/m$^2$)", fontsize=9)
    fig.colorbar(im1, ax=ax1, label="W/m$^2$")
    for ax in (ax0, ax1):
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    ax2.plot(xs, lum[iy], lw=1.0)
    ax2.set_yscale("symlog", linthresh=max(peak * 1e-4, 1e-12))
    ax2.set_xlim(cx - 2 * zoom, cx + 2 * zoom)
    ax2.set_xlabel("x [m]")
    ax2.set_ylabel("W/m$^2$")
    ax2.set_title("profile through the brightest texel")
    fig.suptitle(summary, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_caustics(out_dir: str) -> tuple[int, list[str]]:
    """Bake the caustics sample into ``out_dir`` (its scene's settings, as *Bake Caustics* would);
    returns (exit status, files written)."""
    import bpy

    from ..core.scene import SceneError
    from . import caustic_bake, extract, imageio, samples
    from .files import FileError, ensure_registered, open_scene, save

    if not extract.bake_available():
        print(
            "warning: the caustic bake (caustic_addon.bake) is not here yet; skipped the caustics.",
            file=sys.stderr,
        )
        return 0, []
    ensure_registered()
    try:
        where = open_scene(None, "caustics")
        roles = extract.roles_from_names(
            [samples.CAUSTICS_GLASS],
            samples.CAUSTICS_LIGHT,
            samples.CAUSTICS_RECEIVER,
            list(bpy.data.objects),
        )
        exr = os.path.join(out_dir, "caustics.exr")
        png = os.path.join(out_dir, "caustics.png")
        info = caustic_bake.bake(
            bpy.context, bpy.context.scene.caustic, roles=roles, exr_path=exr, png_path=png
        )
        blend = os.path.join(out_dir, "caustics.blend")
        save(blend)
    except (SceneError, imageio.ImageIOError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1, []
    except FileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.code, []
    result = info.result
    summary = extract.result_summary(result, roles.receiver.name)
    print(summary)
    verts = roles.receiver.data.vertices
    xs = [v.co.x for v in verts]
    ys = [v.co.y for v in verts]
    figure = os.path.join(out_dir, "caustics_figure.png")
    _caustics_figure(figure, np.asarray(result.image), (min(xs), max(xs), min(ys), max(ys)), summary)
    report = info.as_dict(scene=where)
    report["peak"] = float(np.asarray(result.image)[:, :, :3].max())
    json_path = os.path.join(out_dir, "caustics.json")
    with open(json_path, "w") as fh:
        json.dump(report, fh, indent=2)
    return 0, [exr, png, figure, blend, json_path]


def run(out_dir: str = "out") -> int:
    import bpy

    from . import mesh_curvature, samples
    from .files import FileError, open_scene, save

    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as exc:
        print(f"error: Cannot create '{out_dir}': {exc.strerror}.", file=sys.stderr)
        return 1
    try:
        where = open_scene(None)
    except FileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.code
    depsgraph = bpy.context.evaluated_depsgraph_get()
    report = {"scene": where, "objects": []}
    dini_est = None
    for name in (samples.DINI_OBJECT, samples.TORUS_OBJECT):
        obj = bpy.data.objects.get(name)
        if obj is None:
            continue
        result = mesh_curvature.bake_curvature(obj, depsgraph)
        entry = result.as_dict()
        pm = samples.truth_for(name)
        H = mesh_curvature.read_point_attribute(obj.data, mesh_curvature.MEAN_ATTRIBUTE)
        K = mesh_curvature.read_point_attribute(obj.data, mesh_curvature.GAUSSIAN_ATTRIBUTE)
        if pm is not None and len(pm.vertices) == len(H):
            entry["H_error"] = _errors(H, pm.H)
            entry["K_error"] = _errors(K, pm.K)
            if name == samples.DINI_OBJECT:
                dini_est = (pm, H)
        report["objects"].append(entry)
        print(result.summary())
    blend_path = os.path.join(out_dir, "demo.blend")
    try:
        save(blend_path)
    except FileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.code
    json_path = os.path.join(out_dir, "curvature.json")
    with open(json_path, "w") as fh:
        json.dump(report, fh, indent=2)
    written = [blend_path, json_path]
    if dini_est is not None:
        png_path = os.path.join(out_dir, "curvature_dini.png")
        _plot(png_path, *dini_est)
        written.append(png_path)
    code, caustic_files = run_caustics(out_dir)
    written += caustic_files
    for path in written:
        print(f"wrote {path}")
    return code

"""Curvature at a scale: ``python -m caustic_addon bench scale [--quick] [--png out/scale.png]``.

Two parts, both timed in the same process:

1. **A noisy rounded box with truth.** A box of half-size 10 mm whose edges and corners are
   rounded with a radius rho = 2 mm (faces: H = 0; edges: a cylinder, H = 1/(2 rho) = 250 /m;
   corners: a sphere, H = 1/rho), meshed as a cube-sphere grid (0.2 mm edges) and shaken along its
   normals by scan-like noise (sigma 0.02 mm). For each radius it prints the median |H| on the
   faces (noise; truth 0), the median H along the middles of the edges (truth 250 /m) and their
   ratio, for ours at that radius, for the same heat kernel applied to the radius-0 H values
   instead of the normals, and for the cotangent Laplacian at radius 0.
2. **Scanned meshes** (the dragon and the Buddha of ``../shared/models``): the time of the
   estimate at each radius, the roughness of the H field (median over vertices of |H - mean of
   the neighbours' H| over the median |H|: high where the map is speckle) and, with ``--png``,
   pictures of H at each radius (moderngl; a diverging map, red convex, blue concave, the same
   range in every panel).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

RHO = 0.002
HALF = 0.010


def rounded_box(n: int, half: float = HALF, rho: float = RHO):
    """A cube-sphere grid of n x n quads per side mapped onto the box rounded by ``rho``:
    ``(vertices, faces, normals, H, K, kind)`` with kind 1 face, 2 edge, 3 corner."""
    t = np.linspace(-1.0, 1.0, n + 1)
    verts, faces = [], []
    base = 0
    for axis in range(3):
        for sign in (1.0, -1.0):
            a, b = np.meshgrid(t, t, indexing="ij")
            q = np.zeros((n + 1, n + 1, 3))
            q[..., axis] = sign
            q[..., (axis + 1) % 3] = a
            q[..., (axis + 2) % 3] = b
            verts.append(q.reshape(-1, 3))
            i = np.arange(n)[:, None] * (n + 1) + np.arange(n)[None, :]
            quad = np.stack([i, i + n + 1, i + n + 2, i + 1], -1).reshape(-1, 4) + base
            tri = np.concatenate([quad[:, [0, 1, 2]], quad[:, [0, 2, 3]]])
            if sign < 0:
                tri = tri[:, ::-1]
            faces.append(tri)
            base += (n + 1) ** 2
    q = np.concatenate(verts)
    f = np.concatenate(faces)
    # weld the cube's seams
    key = np.round(q * n).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    q, f = q[first], inv.reshape(-1)[f]
    p = q * half
    inner = half - rho
    c = np.clip(p, -inner, inner)
    d = p - c
    nrm = d / np.linalg.norm(d, axis=1, keepdims=True)
    v = c + rho * nrm
    kind = (np.abs(p) > inner + 1e-12).sum(axis=1)
    H = np.where(kind == 1, 0.0, np.where(kind == 2, 0.5 / rho, 1.0 / rho))
    K = np.where(kind == 3, 1.0 / rho**2, 0.0)
    # orient outwards
    e = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    if np.einsum("ij,ij->", e, v[f].mean(1)) < 0:
        f = f[:, ::-1]
    return v, f, nrm, H, K, kind


def _neighbour_mean(values, faces, n):
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = np.concatenate([e, e[:, ::-1]])
    cnt = np.bincount(e[:, 0], minlength=n)
    return np.bincount(e[:, 0], weights=values[e[:, 1]], minlength=n) / np.maximum(cnt, 1)


def roughness(H, faces, valid):
    """Median |H - neighbours' mean| over the median |H| (valid vertices)."""
    nb = _neighbour_mean(np.where(valid, H, 0.0), faces, len(H))
    return float(np.median(np.abs(H - nb)[valid]) / max(np.median(np.abs(H[valid])), 1e-300))


def _blur_values(v, f, values, radius):
    """The same heat step as the normals get, applied to a scalar field (for comparison)."""
    from ..core import curvature as cv

    vv, vt, fd, _o, _d = cv._prepare(v, f)
    field = np.stack([values, np.zeros_like(values), np.zeros_like(values)])
    (ei, ej), w, mass = cv._edges_and_weights(vt, fd)
    n = len(values)
    wt = (0.5 * radius) ** 2 * w
    diag = mass + np.bincount(ei, weights=wt, minlength=n) + np.bincount(ej, weights=wt, minlength=n)
    x = field[0].copy()
    b = mass * field[0]
    # a few hundred Jacobi-preconditioned CG steps, as in the normals' smoothing
    inv = 1.0 / np.where(diag > 0, diag, 1.0)

    def apply(z):
        d = wt * (z[ei] - z[ej])
        return mass * z + np.bincount(ei, weights=d, minlength=n) - np.bincount(ej, weights=d, minlength=n)

    r = b - apply(x)
    zz = r * inv
    p = zz.copy()
    rz = r @ zz
    stop = 1e-6 * (b @ (b * inv))
    for _ in range(400):
        if rz <= stop:
            break
        ap = apply(p)
        alpha = rz / (p @ ap)
        x += alpha * p
        r -= alpha * ap
        zz = r * inv
        rz_new = r @ zz
        p = zz + (rz_new / rz) * p
        rz = rz_new
    return x


def box_table(quick: bool) -> str:
    from ..core import baselines
    from ..core.curvature import vertex_curvature

    n = 48 if quick else 96
    v, f, nrm, H, K, kind = rounded_box(n)
    rng = np.random.default_rng(0)
    noisy = v + nrm * rng.normal(0.0, 0.00002, (len(v), 1))
    edge_len = float(np.median(np.linalg.norm(v[f[:, 1]] - v[f[:, 0]], axis=1)))
    # the middle of the edges: edge vertices whose two rounded coordinates sit at 45 degrees
    p = np.clip(np.abs(v), 0, None)
    inner = HALF - RHO
    over = np.maximum(p - inner, 0)
    two = kind == 2
    ratio = np.where(two, np.sort(over, axis=1)[:, 1] / np.maximum(np.sort(over, axis=1)[:, 2], 1e-30), 0)
    mid_edge = two & (ratio > 0.8)
    face = kind == 1
    face &= (np.abs(v) < inner - 2 * RHO).sum(axis=1) >= 2  # well inside a face, away from edges
    lines = [
        f"rounded box: half-size {HALF * 1e3:.0f} mm, rounding rho {RHO * 1e3:.0f} mm, {len(f)} faces, "
        f"edges {edge_len * 1e3:.2f} mm, noise 0.02 mm along the normals",
        f"truth: faces H = 0, middle of the edges H = {0.5 / RHO:.0f} /m",
        f"{'estimate':34s} {'radius':>7s} {'ms':>8s} {'face |H| med':>13s} {'edge H med':>11s} "
        f"{'edge/face':>10s} {'rough':>7s}",
    ]

    def add(name, radius, ms, h, valid):
        fm = float(np.median(np.abs(h[face & valid])))
        em = float(np.median(h[mid_edge & valid]))
        lines.append(
            f"{name:34s} {radius * 1e3:5.2f}mm {ms:8.1f} {fm:13.1f} {em:11.1f} {em / max(fm, 1e-9):10.1f} "
            f"{roughness(h, f, valid):7.2f}"
        )

    t0 = time.perf_counter()
    c = baselines.cotan_mean_curvature(noisy, f)
    add("cotan Laplacian", 0.0, 1e3 * (time.perf_counter() - t0), c, np.ones(len(v), bool))
    base = None
    for radius in (0.0, 0.25 * RHO, 0.5 * RHO, RHO):
        t0 = time.perf_counter()
        r = vertex_curvature(noisy, f, radius=radius)
        ms = 1e3 * (time.perf_counter() - t0)
        add("ours (normals at the radius)", radius, ms, r.H, r.valid)
        if radius == 0:
            base = r
        else:
            t0 = time.perf_counter()
            blurred = _blur_values(noisy, f, base.H, radius)
            add(
                "ours at 0, then H blurred alike",
                radius,
                1e3 * (time.perf_counter() - t0),
                blurred,
                base.valid,
            )
    return "\n".join(lines)


def _render(host, v, f, h, vmax, size=(480, 360), view=(0.0, -1.0, 0.0)):
    """Per-vertex H on the mesh, orthographic along ``view``, diverging colours, Lambert-lit."""
    from ..core.curvature import vertex_normals
    from ..gpu.host import ShaderSpec

    spec = ShaderSpec(
        name="caustic_bench_scale",
        vertex_source="""
void main()
{
  v_val = value;
  v_nrm = normal;
  gl_Position = mvp * vec4(position, 1.0);
}
""",
        fragment_source="""
void main()
{
  float t = clamp(v_val / vmax, -1.0, 1.0);
  vec3 c = t > 0.0 ? mix(vec3(0.95), vec3(0.75, 0.08, 0.1), t) : mix(vec3(0.95), vec3(0.1, 0.25, 0.8), -t);
  float shade = 0.35 + 0.65 * abs(dot(normalize(v_nrm), vec3(0.3, -0.8, 0.5)));
  out_color = vec4(c * shade, 1.0);
}
""",
        vertex_in=(("vec3", "position"), ("float", "value"), ("vec3", "normal")),
        varyings=(("smooth", "float", "v_val"), ("smooth", "vec3", "v_nrm")),
        uniforms=(("mat4", "mvp"), ("float", "vmax")),
        libraries=(),
    )
    w, hgt = size
    center = 0.5 * (v.min(0) + v.max(0))
    d = np.asarray(view, float)
    d /= np.linalg.norm(d)
    up = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    right = np.cross(d, up)
    right /= np.linalg.norm(right)
    up = np.cross(right, d)
    rel = v - center
    x, y, z = rel @ right, rel @ up, rel @ d
    s = 0.95 / max(np.abs(x).max() / (w / hgt), np.abs(y).max())
    zr = max(np.abs(z).max(), 1e-30)
    mvp = np.zeros((4, 4))
    mvp[0, :3] = right * s * hgt / w
    mvp[1, :3] = up * s
    mvp[2, :3] = d / zr * 0.9
    mvp[:3, 3] = -mvp[:3, :3] @ center
    mvp[3, 3] = 1.0
    nrm, _ = vertex_normals(v, f)
    tex = host.texture(w, hgt)
    fb = host.framebuffer([tex], depth=True)
    prog = host.program(spec)
    mesh = host.mesh(
        prog,
        {
            "position": v[f].reshape(-1, 3).astype(np.float32),
            "value": h[f].reshape(-1, 1).astype(np.float32),
            "normal": nrm[f].reshape(-1, 3).astype(np.float32),
        },
    )
    host.clear(fb, color=(1, 1, 1, 1))
    host.draw(fb, prog, mesh, uniforms={"mvp": mvp, "vmax": float(vmax)}, depth_test=True)
    img = host.read(fb)[::-1, :, :3]
    host.release(mesh, prog, fb, tex)
    return np.clip(img, 0, 1)


def scans(quick: bool, models: Path, png: str | None) -> str:
    from ..core.curvature import vertex_curvature
    from .models import load_mesh

    wanted = [("dragon", "dragon_vrip_res2.ply.gz", (0.0, -1.0, 0.0), (0.0, 0.001, 0.002))]
    if not quick:
        wanted.append(("buddha", "buddha.obj", (0.0, -1.0, 0.0), (0.0, 0.01, 0.02)))
    lines = [
        f"{'mesh':8s} {'faces':>7s} {'radius':>9s} {'ms':>8s} {'rough':>7s} {'|H| p50':>9s} {'|H| p99':>9s}"
    ]
    panels = []
    for label, fname, view, radii in wanted:
        path = models / fname
        if not path.exists():
            lines.append(f"{label}: {path} not found, skipped")
            continue
        V, F = load_mesh(path)
        edge = float(np.median(np.linalg.norm(V[F[:, 1]] - V[F[:, 0]], axis=1)))
        row = []
        for radius in radii:
            t0 = time.perf_counter()
            r = vertex_curvature(V, F, radius=radius)
            ms = 1e3 * (time.perf_counter() - t0)
            a = np.abs(r.H[r.valid])
            rough = roughness(r.H, r.faces, r.valid)
            lines.append(
                f"{label:8s} {len(F):7d} {radius * 1e3:6.1f}mm {ms:8.0f} {rough:7.2f} "
                f"{np.median(a):9.1f} {np.percentile(a, 99):9.1f}"
            )
            row.append((radius, r))
        lines.append(f"{label:8s} median edge {edge * 1e3:.2f} mm")
        panels.append((label, V, F, view, row))
    if png and panels:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from ..gpu.host import get_host

        host = get_host("moderngl")
        try:
            fig, axes = plt.subplots(
                len(panels), len(panels[0][4]), figsize=(5 * len(panels[0][4]), 4 * len(panels))
            )
            axes = np.atleast_2d(axes)
            for i, (label, V, F, view, row) in enumerate(panels):
                vmax = 2.0 * float(np.percentile(np.abs(row[-1][1].H[row[-1][1].valid]), 95))
                for j, (radius, r) in enumerate(row):
                    img = _render(host, V, F, r.H, vmax, view=view)
                    ax = axes[i, j]
                    ax.imshow(img)
                    ax.set_axis_off()
                    ax.set_title(
                        f"{label}: H at radius {radius * 1e3:g} mm (range +-{vmax:.0f} /m)", fontsize=9
                    )
            fig.tight_layout()
            Path(png).parent.mkdir(parents=True, exist_ok=True)
            fig.savefig(png, dpi=110)
            plt.close(fig)
        finally:
            host.close()
        lines.append(f"pictures written to {png}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m caustic_addon bench scale", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--quick", action="store_true", help="a coarser box and the dragon only")
    ap.add_argument("--png", metavar="PNG", help="also write pictures of H on the scans at each radius")
    ap.add_argument("--models", metavar="DIR", help="folder with dragon_vrip_res2.ply.gz and buddha.obj")
    args = ap.parse_args(argv)
    from .curvature import _models_dir

    print(box_table(args.quick))
    print()
    print(scans(args.quick, _models_dir(args.models), args.png))
    return 0

"""GPU rows of ``bench curvature --gpu``: the UV-space bake on each host, next to the mesh-space rows.

For each mesh of the benchmark that has (or gets) a UV layout, the UV bake
(:func:`caustic_addon.gpu.passes.uv_curvature.bake_uv_curvature`, margin 16) runs at 1024^2 and
2048^2 texels (128^2 and 256^2 with ``--quick``) on every host that can be made here (moderngl
on EGL, Blender's gpu under ``bpy``). The time is the median of whole calls after one warm-up call
(shader compilation): upload, rasterisation, the jump-flood margin (its passes drawn on the band
near the UV islands' borders where the texture is large enough for that to pay) and the read-back.

UV layouts:

* sphere and torus (the analytic meshes of the highest grid resolution): UVs = the surface
  parameters, per face corner so that the welded seams get u = 1 / v = 1 on their far side. The
  truth per texel is the closed form at the texel's parameters (sphere: H = 1/R, K = 1/R^2;
  torus: H = (R + 2 r cos v) / (2 r (R + r cos v)), K = cos v / (r (R + r cos v))). Errors are
  ``|estimate - truth| / max|truth|`` over the covered texels, like the mesh rows; 'bnd' columns
  are texels within 2 texels of the UV square's border (the seams, one-sided triplets).
* bunny and dragon (no UVs in the files): a **box projection** per face corner: each triangle
  goes to the chart of its dominant normal axis (+x, -x, +y, -y, +z, -z), is projected
  orthographically along that axis, and the six charts, each scaled by the same factor (the
  bounding box's largest side maps to one chart cell), sit in a 3 x 2 grid of square cells of a
  third of the texture. Distortion: a triangle is shrunk by the cosine between its normal and its
  chart axis (at least 1/sqrt(3), so texels stretch by up to 1.73 on the surface, unevenly
  between the two directions), and parts of the surface behind each other along an axis overlap
  in the chart: the last one drawn wins and texels across such overlaps are not neighbours (the
  pass rejects neighbours that are not close in 3D). Two thirds of the texture is used at most;
  the coverage column says how much got its own estimate. No truth, so no error columns.
"""

from __future__ import annotations

import time

import numpy as np

SIZES = (1024, 2048)
QUICK_SIZES = (128, 256)
MARGIN = 16
HOSTS = ("moderngl", "blender")
SHORT = {"moderngl": "mgl", "blender": "bpy"}
BIG = 4096  # the dragon's extra size (not with --quick)
S2A_SIZES = (256, 1024)
QUICK_S2A_SIZES = (128,)
EXPLANATION = (
    "GPU rows (--gpu): 'uvN mgl' / 'uvN bpy' = the UV-space bake at N x N texels (margin 16, the\n"
    "per-vertex curvature interpolated) on the moderngl (EGL) / Blender gpu host, median ms of whole\n"
    "calls after a warm-up (the per-vertex estimate included); 'txN' the same with the per-texel\n"
    "triplets (method='texel', first order inside a triangle); 's2aN' selected to active: the\n"
    "curvature of this mesh cast onto a low-poly copy's UVs (torus 24x12 with UVs = parameters, errors\n"
    "against the truth at the texel's parameters; dragon: a vertex-clustered copy, 3 mm cells, box\n"
    "projection), BVH build and ray cast included, 'invalid' = covered texels whose ray missed. Sphere\n"
    "and torus use UVs = parameters (errors over covered texels, 'bnd' = within 2 texels of the\n"
    "seams), bunny and dragon a box projection (6 axis charts; no truth)."
)


def box_projection_uv(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Per-corner UVs (m, 3, 2) of a box projection (see the module docstring)."""
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    p = V[F]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    axis = np.argmax(np.abs(n), axis=1)
    sign = np.take_along_axis(n, axis[:, None], 1)[:, 0] >= 0
    lo = V[np.unique(F)].min(0)
    extent = float((V[np.unique(F)].max(0) - lo).max()) or 1.0
    q = (p - lo) / extent  # in [0, 1]^3
    cell = 1.0 / 3.0
    pad = 0.02 * cell
    uv = np.empty(p.shape[:2] + (2,))
    others = {0: (1, 2), 1: (2, 0), 2: (0, 1)}
    for a in range(3):
        for positive in (True, False):
            sel = (axis == a) & (sign == positive)
            if not sel.any():
                continue
            i, j = others[a]
            s, t = q[sel][..., i], q[sel][..., j]
            if not positive:
                s = 1.0 - s  # seen from the other side: not mirrored
            chart = 2 * a + (0 if positive else 1)
            col, row = chart % 3, chart // 3
            uv[sel, :, 0] = col * cell + pad + s * (cell - 2 * pad)
            uv[sel, :, 1] = row * cell + pad + t * (cell - 2 * pad)
    return uv


def parameter_corner_uv(mesh) -> np.ndarray:
    """Per-corner UVs = parameters of a welded periodic mesh: the far side of a seam gets 1, not 0."""
    cuv = mesh.uv[mesh.faces].copy()
    for a in (0, 1):
        span = cuv[..., a].max(1) - cuv[..., a].min(1)
        fix = (span > 0.5)[:, None] & (cuv[..., a] < 0.5)
        cuv[..., a][fix] += 1.0
    return cuv


def texel_truth(mesh, n: int):
    """Closed-form H and K at the texel centres of an n x n bake of a sphere or torus, or None."""
    t = (np.arange(n) + 0.5) / n
    if mesh.name == "sphere":
        R = float(mesh.params.get("R", 1.0))
        return np.full((n, n), 1.0 / R), np.full((n, n), 1.0 / R**2)
    if mesh.name == "torus":
        R, r = float(mesh.params["R"]), float(mesh.params["r"])
        v = 2 * np.pi * t
        H = (R + 2 * r * np.cos(v)) / (2 * r * (R + r * np.cos(v)))
        K = np.cos(v) / (r * (R + r * np.cos(v)))
        return np.broadcast_to(H[:, None], (n, n)), np.broadcast_to(K[:, None], (n, n))
    return None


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


def _uv_inputs(case):
    """(vertices, normals, corner uv, faces, truth-or-None) of a benchmark case, or None to skip."""
    from ..core.curvature import prepare_mesh, vertex_normals

    t = case.truth
    if t is not None:
        if t.name not in ("sphere", "torus"):
            return None
        return t.vertices, t.normals, parameter_corner_uv(t), t.faces, t
    V, F = case.vertices, case.faces
    v, f, _origin, _dropped = prepare_mesh(V, F)
    nrm, _valid = vertex_normals(v, f, "max")
    # all the file's faces are drawn (prepare_mesh's drop list only keeps degenerate and duplicated
    # faces out of the normals), so the faces column matches the mesh rows
    return V, nrm, box_projection_uv(V, F), F, None


def _row(case, faces, method, ms, res, truth_mesh, n):
    from .curvature import Row

    cov = res.coverage > 0
    row = Row(case.label, faces, method, ms)
    row.invalid = int((cov & ~np.isfinite(res.H)).sum())
    row.note = f"coverage {100 * cov.mean():.1f}%"
    truth = texel_truth(truth_mesh, n) if truth_mesh is not None else None
    if truth is not None:
        Ht, Kt = truth
        border = np.zeros((n, n), bool)
        border[:2] = border[-2:] = border[:, :2] = border[:, -2:] = True
        sH, sK = float(np.abs(Ht).max()), float(np.abs(Kt).max())
        eh, ek = np.abs(res.H - Ht) / sH, np.abs(res.K - Kt) / sK
        inner, outer = cov & ~border, cov & border
        if inner.any():
            row.H = (float(np.median(eh[inner])), float(np.percentile(eh[inner], 95)))
            row.K = (float(np.median(ek[inner])), float(np.percentile(ek[inner], 95)))
        if outer.any():
            row.bH, row.bK = float(np.median(eh[outer])), float(np.median(ek[outer]))
    return row


def cluster_decimate(vertices, faces, cell: float):
    """A crude low-poly copy: vertices merged per cubic cell of size ``cell`` (their mean),
    faces that collapse dropped. (A stand-in for an artist's retopology in the benchmark.)"""
    V = np.asarray(vertices, np.float64)
    F = np.asarray(faces, np.int64)
    key = np.floor((V - V.min(0)) / cell).astype(np.int64)
    _, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    n = inv.max() + 1
    cnt = np.bincount(inv, minlength=n)
    nv = np.stack([np.bincount(inv, V[:, k], minlength=n) for k in range(3)], 1) / cnt[:, None]
    nf = inv[F]
    ok = (nf[:, 0] != nf[:, 1]) & (nf[:, 1] != nf[:, 2]) & (nf[:, 0] != nf[:, 2])
    nf = nf[ok]
    srt = np.sort(nf, axis=1)
    _, first = np.unique(srt, axis=0, return_index=True)
    return nv, nf[np.sort(first)]


def s2a_rows(cases, repeat: int, notes: list, quick: bool = False, host_names=HOSTS):
    """Selected-to-active rows: the finest torus onto a 24x12 torus, the dragon onto a clustered copy."""
    from ..core import surfaces
    from ..core.curvature import vertex_normals
    from ..gpu.passes.uv_curvature import bake_selected_to_active
    from .curvature import Row

    sizes = QUICK_S2A_SIZES if quick else S2A_SIZES
    hosts = _make_hosts(host_names, notes)
    rows = []
    tori = [c for c in cases if c.truth is not None and c.truth.name == "torus"]
    try:
        for case in cases:
            t = case.truth
            if tori and case is tori[-1]:  # the finest grid
                low = surfaces.torus(24, 12, t.params["R"], t.params["r"])
                target = (low.vertices, low.normals, parameter_corner_uv(low), low.faces)
                kw = {"extrusion": 0.05}
            elif case.label == "dragon":
                lv, lf = cluster_decimate(case.vertices, case.faces, 0.003)
                ln, _ = vertex_normals(lv, lf)
                target = (lv, ln, box_projection_uv(lv, lf), lf)
                kw = {"extrusion": 0.002, "max_ray_distance": 0.006}
            else:
                continue
            for n in sizes:
                for hname, host in hosts.items():
                    label = f"s2a{n} {SHORT[hname]}"
                    try:
                        args = (*target, case.vertices, case.faces)
                        res = bake_selected_to_active(host, *args, size=n, margin=MARGIN, **kw)
                        times = []
                        for _ in range(max(1, repeat)):
                            t0 = time.perf_counter()
                            res = bake_selected_to_active(host, *args, size=n, margin=MARGIN, **kw)
                            times.append(time.perf_counter() - t0)
                    except Exception as exc:
                        rows.append(Row(case.label, len(case.faces), label, float("nan"), note=str(exc)))
                        continue
                    row = _row(case, len(case.faces), label, 1e3 * float(np.median(times)), res, t, n)
                    missed = int((res.covered & (res.coverage == 0)).sum())
                    row.invalid = missed
                    row.note = (
                        f"target {len(target[3])} faces, covered {100 * res.covered.mean():.1f}%, "
                        f"hit {100 * res.stats['hit_fraction']:.2f}%"
                    )
                    rows.append(row)
    finally:
        for host in hosts.values():
            host.close()
    return rows


def uv_rows(cases, repeat: int, notes: list, quick: bool = False, host_names=HOSTS):
    """Rows of the UV bake for the analytic sphere/torus of the finest grid and the scanned models."""
    from ..gpu.passes.uv_curvature import bake_uv_curvature

    sizes = QUICK_SIZES if quick else SIZES
    hosts = _make_hosts(host_names, notes)
    rows = []
    finest = {}
    for c in cases:  # the analytic rows of the finest grid only (one torus, one sphere)
        if c.truth is not None and c.truth.name in ("sphere", "torus"):
            finest[c.truth.name] = c
    chosen = [c for c in cases if c.truth is None or finest.get(c.truth.name) is c]
    try:
        for case in chosen:
            inputs = _uv_inputs(case)
            if inputs is None:
                continue
            V, N, UV, F, truth = inputs
            runs = [(n, "vertex") for n in sizes] + [(n, "texel") for n in sizes]
            if not quick and case.label == "dragon":
                runs.insert(len(sizes), (BIG, "vertex"))
            for n, method in runs:
                for hname, host in hosts.items():
                    label = f"{'uv' if method == 'vertex' else 'tx'}{n} {SHORT[hname]}"
                    try:
                        res = bake_uv_curvature(host, V, N, UV, F, size=n, margin=MARGIN, method=method)
                        times = []
                        for _ in range(max(1, repeat if n < BIG else 1)):
                            t0 = time.perf_counter()
                            res = bake_uv_curvature(host, V, N, UV, F, size=n, margin=MARGIN, method=method)
                            times.append(time.perf_counter() - t0)
                    except Exception as exc:  # a host failing must not stop the benchmark
                        from .curvature import Row

                        rows.append(Row(case.label, len(F), label, float("nan"), note=str(exc)))
                        continue
                    ms = 1e3 * float(np.median(times))
                    rows.append(_row(case, len(F), label, ms, res, truth, n))
    finally:
        for host in hosts.values():
            host.close()
    return rows


def gpu_rows(cases, rows, repeat: int, notes: list, quick: bool = False, host_names=HOSTS):
    """``rows`` with the GPU rows (UV bake, and the overlay's where ``gpu_overlay`` exists) placed
    right after each mesh's own rows.

    The overlay hook's contract: ``caustic_addon.bench.gpu_overlay.overlay_rows(cases, *, repeat,
    notes, quick)`` returns :class:`caustic_addon.bench.curvature.Row` objects whose ``mesh`` is a
    case's ``label`` (they are sorted in next to that mesh); it may append to ``notes``. A missing
    module is skipped silently, a failing call becomes a note.
    """
    extra = uv_rows(cases, repeat, notes, quick=quick, host_names=host_names)
    extra += s2a_rows(cases, repeat, notes, quick=quick, host_names=host_names)
    try:
        from .gpu_overlay import overlay_rows
    except ImportError:
        overlay_rows = None
    if overlay_rows is not None:
        try:
            extra += list(overlay_rows(cases, repeat=repeat, notes=notes, quick=quick))
        except Exception as exc:  # the overlay benchmark is another module's business
            notes.append(f"overlay rows failed: {type(exc).__name__}: {exc}")
    order = {c.label: i for i, c in enumerate(cases)}
    merged = list(rows) + extra
    # stable: mesh rows first within each mesh, then the GPU rows in the order they were made
    return sorted(merged, key=lambda r: order.get(r.mesh, len(order)))

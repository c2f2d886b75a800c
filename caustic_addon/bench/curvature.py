"""Curvature benchmark: our normal-ray estimator against the two classical baselines.

``python -m caustic_addon bench curvature [--quick] [--plot out/bench_curvature.png] [--repeat N]
[--models DIR]``

For each mesh it times, interleaved and in the same process, ``vertex_curvature`` (H and K
together), the cotangent-Laplacian mean curvature and the angle-defect Gaussian curvature (each
over the mixed Voronoi area), and prints the median time and the median and 95th percentile of the
error against the analytic truth where there is one (parametric meshes from
:mod:`caustic_addon.core.surfaces`). Boundary vertices are left out of the error statistics and
reported in their own columns; vertices our estimator marks invalid are left out and counted.
Scanned models (bunny, dragon) come from ``../shared/models`` next to the repository, or
``--models`` / ``$CAUSTIC_MODELS``; missing files are skipped with a note.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core import baselines, surfaces

OURS, COTAN, DEFECT = "ray (ours)", "cotan", "angle-defect"
IGL = "libigl quadric"
POINTINESS = "Cycles pointiness"


@dataclass
class Row:
    mesh: str
    faces: int
    method: str
    ms: float
    H: tuple | None = None  # (median, p95) interior
    K: tuple | None = None
    bH: float | None = None  # boundary median
    bK: float | None = None
    invalid: int | None = None
    note: str = ""


@dataclass
class Case:
    label: str
    vertices: np.ndarray
    faces: np.ndarray
    truth: surfaces.SurfaceMesh | None = None
    boundary: np.ndarray | None = None
    rows: list = field(default_factory=list)


def _analytic_cases(quick: bool):
    lo, hi = (16, 32) if quick else (64, 256)
    cases = []
    for n in (lo, hi):
        for m in (
            surfaces.sphere(n, n),
            surfaces.torus(n, n, 1.0, 0.4),
            surfaces.ellipsoid(n, n, 1.0, 0.75, 0.5),
            *([surfaces.dini(n, n)] if n != 32 else []),  # 32x32 is the paper's row below
            surfaces.catenoid(n, n),
            surfaces.saddle(n, n),
        ):
            cases.append((f"{m.name} {n}x{n}", m))
    sub = 3 if quick else 5
    cases.append((f"icosphere s{sub}", surfaces.icosphere(sub)))
    cases.append(("dini 32x32 (paper)", surfaces.dini(32, 32)))
    return [Case(lbl, m.vertices, m.faces, truth=m, boundary=m.boundary) for lbl, m in cases]


def _models_dir(arg):
    if arg:
        return Path(arg)
    if os.environ.get("CAUSTIC_MODELS"):
        return Path(os.environ["CAUSTIC_MODELS"])
    repo = Path(__file__).resolve().parents[2]
    for up in (repo.parent, repo.parent.parent):  # a clone next to shared/, or a worktree below it
        if (up / "shared" / "models").is_dir():
            return up / "shared" / "models"
    return repo.parent / "shared" / "models"


def _model_cases(directory: Path, quick: bool, notes: list):
    from .models import load_mesh

    wanted = [("bunny", "stanford-bunny.obj")]
    if not quick:
        wanted.append(("dragon", "dragon_vrip_res2.ply.gz"))
    cases = []
    for label, fname in wanted:
        path = directory / fname
        if not path.exists():
            notes.append(f"{label}: {path} not found, skipped")
            continue
        try:
            V, F = load_mesh(path)
        except Exception as exc:  # a broken file must not stop the benchmark
            notes.append(f"{label}: could not read {path}: {exc}")
            continue
        cases.append(Case(label, V, F, boundary=baselines.boundary_vertex_mask(F, len(V), exact=True)))
    return cases


def _methods(notes: list, igl: bool = True):
    methods = {}
    try:
        from ..core.curvature import vertex_curvature

        methods[OURS] = lambda V, F: vertex_curvature(V, F)
    except Exception as exc:  # the estimator may not exist yet in a partial checkout
        notes.append(f"{OURS}: unavailable ({type(exc).__name__}: {exc})")
    methods[COTAN] = lambda V, F: baselines.cotan_mean_curvature(V, F)
    methods[DEFECT] = lambda V, F: baselines.angle_defect_gaussian_curvature(V, F)
    if igl:
        fn = _igl_method(notes)
        if fn is not None:
            methods[IGL] = fn
    return methods


def _igl_method(notes: list):
    """libigl's principal curvatures (quadric fitting on the 5-ring, its default), where the
    ``libigl`` wheel is installed (``pip install libigl==2.6.3 scipy==1.13.1`` works with the
    project's numpy 1.26). H = (k1 + k2) / 2, K = k1 k2; libigl's H is positive on a sphere
    with outward normals, as ours."""
    try:
        import igl
    except Exception as exc:
        notes.append(f"{IGL}: not installed ({type(exc).__name__}); pip install libigl for its rows")
        return None

    def run(V, F):
        _d1, _d2, k1, k2, bad = igl.principal_curvature(np.asarray(V, np.float64), np.asarray(F, np.int64))
        valid = np.ones(len(V), bool)
        valid[np.asarray(bad, np.int64)] = False
        return 0.5 * (k1 + k2), k1 * k2, valid

    return run


def pointiness(V, F):
    """Cycles' Pointiness per vertex, baked through Blender's own bake (EMIT into a float colour
    attribute on the points, 1 sample, CPU): ``(values, seconds of the bake call)``. Needs bpy."""
    import warnings

    import bpy

    scene = bpy.data.scenes.new("caustic_pointiness_bench")
    me = bpy.data.meshes.new("caustic_pointiness_bench")
    mat = bpy.data.materials.new("caustic_pointiness_bench")
    ob = None
    try:
        scene.render.engine = "CYCLES"
        scene.cycles.device = "CPU"
        scene.cycles.samples = 1
        V = np.asarray(V, np.float64)
        F = np.asarray(F, np.int64)
        me.vertices.add(len(V))
        me.vertices.foreach_set("co", V.astype(np.float32).ravel())
        me.loops.add(3 * len(F))
        me.loops.foreach_set("vertex_index", F.astype(np.int32).ravel())
        me.polygons.add(len(F))
        me.polygons.foreach_set("loop_start", np.arange(0, 3 * len(F), 3, dtype=np.int32))
        me.update(calc_edges=True)
        ob = bpy.data.objects.new("caustic_pointiness_bench", me)
        scene.collection.objects.link(ob)
        attr = me.color_attributes.new("pointiness", "FLOAT_COLOR", "POINT")
        me.color_attributes.active_color = attr
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # use_nodes: needed in 4.2
            mat.use_nodes = True
        nt = mat.node_tree
        nt.nodes.clear()
        geo = nt.nodes.new("ShaderNodeNewGeometry")
        em = nt.nodes.new("ShaderNodeEmission")
        out = nt.nodes.new("ShaderNodeOutputMaterial")
        nt.links.new(geo.outputs["Pointiness"], em.inputs["Color"])
        nt.links.new(em.outputs["Emission"], out.inputs["Surface"])
        me.materials.append(mat)
        vl = scene.view_layers[0]
        ctx = dict(scene=scene, view_layer=vl, active_object=ob, object=ob, selected_objects=[ob])
        with bpy.context.temp_override(selected_editable_objects=[ob], **ctx):
            ob.select_set(True, view_layer=vl)
            vl.objects.active = ob
            t0 = time.perf_counter()
            bpy.ops.object.bake(type="EMIT", target="VERTEX_COLORS")
            dt = time.perf_counter() - t0
        col = np.empty(4 * len(V), np.float32)
        attr.data.foreach_get("color", col)
        return col.reshape(-1, 4)[:, 0].astype(np.float64), dt
    finally:
        if ob is not None:
            bpy.data.objects.remove(ob)
        bpy.data.meshes.remove(me)
        bpy.data.materials.remove(mat)
        bpy.data.scenes.remove(scene)


def _pointiness_row(case: Case, repeat: int, notes: list):
    """A row for Cycles' Pointiness: a unitless 0..1 value (0.5 flat) that scales with the edge
    length, so its error is taken after the best affine map a + b p to H fitted on the truth
    (no user can do that; it is the most any scaling could give)."""
    try:
        times = []
        for _ in range(max(1, repeat)):
            p, dt = pointiness(case.vertices, case.faces)
            times.append(dt)
    except Exception as exc:
        notes.append(f"{POINTINESS}: {type(exc).__name__}: {exc}")
        return None
    row = Row(case.label, len(case.faces), POINTINESS, 1e3 * float(np.median(times)))
    t = case.truth
    if t is not None and np.std(t.H[~case.boundary]) > 1e-6 * (np.abs(t.H).max() + 1e-300):
        inner = ~case.boundary
        A = np.stack([np.ones(inner.sum()), p[inner]], axis=1)
        coef, *_ = np.linalg.lstsq(A, t.H[inner], rcond=None)
        fit = coef[0] + coef[1] * p
        k_max = _scale(np.abs(t.H[inner]) + np.sqrt(np.maximum(t.H[inner] ** 2 - t.K[inner], 0)), 1.0)
        row.H = _stats(fit, t.H, inner, _scale(t.H[inner], k_max))
        row.note = f"affine fit H = {coef[0]:.3g} + {coef[1]:.3g} p"
    elif t is not None:
        row.note = "H is constant here: no fit to measure"
    return row


def _scale(values, fallback):
    """max|values|, or ``fallback`` where the values are zero up to rounding (catenoid H)."""
    s = float(np.max(np.abs(values))) if values.size else 0.0
    return s if s > 1e-9 * fallback else fallback


def _stats(est, truth, mask, scale):
    e = np.abs(est[mask] - truth[mask]) / scale
    if e.size == 0:
        return None
    return float(np.median(e)), float(np.percentile(e, 95))


def _measure(case: Case, methods: dict, repeat: int):
    times = {m: [] for m in methods}
    results, failed = {}, {}
    for _ in range(repeat):  # interleaved, so load from others on the machine hits all alike
        for name, fn in methods.items():
            if name in failed:
                continue
            t0 = time.perf_counter()
            try:
                res = fn(case.vertices, case.faces)
            except Exception as exc:
                failed[name] = f"{type(exc).__name__}: {exc}"
                continue
            times[name].append(time.perf_counter() - t0)
            results[name] = res
    rows = []
    t = case.truth
    if t is not None:
        interior = ~case.boundary
        k_max = _scale(
            np.abs(t.H[interior]) + np.sqrt(np.maximum(t.H[interior] ** 2 - t.K[interior], 0)), 1.0
        )
        sH = _scale(t.H[interior], k_max)
        sK = _scale(t.K[interior], k_max**2)
    for name in methods:
        if name in failed:
            rows.append(Row(case.label, len(case.faces), name, float("nan"), note=failed[name]))
            continue
        res = results[name]
        ms = 1e3 * float(np.median(times[name]))
        row = Row(case.label, len(case.faces), name, ms)
        if name == OURS:
            H, K = res
            valid = np.asarray(getattr(res, "valid", np.ones(len(H), bool)))
            row.invalid = int((~valid).sum())
        elif name == IGL:
            H, K, valid = res
            row.invalid = int((~valid).sum())
        elif name == COTAN:
            H, K, valid = res, None, np.ones(len(res), bool)
        else:
            H, K, valid = None, res, np.ones(len(res), bool)
        if t is not None:
            inner = ~case.boundary & valid
            outer = case.boundary & valid
            if H is not None:
                row.H = _stats(H, t.H, inner, sH)
                b = _stats(H, t.H, outer, sH)
                row.bH = b[0] if b else None
            if K is not None:
                row.K = _stats(K, t.K, inner, sK)
                b = _stats(K, t.K, outer, sK)
                row.bK = b[0] if b else None
        rows.append(row)
    case.rows = rows
    return rows


def _fmt(x, spec=".2e"):
    return "-" if x is None else format(x, spec)


def format_table(rows) -> str:
    head = (
        f"{'mesh':22s} {'faces':>7s} {'method':13s} {'ms':>8s} {'H med':>9s} {'H p95':>9s} "
        f"{'K med':>9s} {'K p95':>9s} {'bndH med':>9s} {'bndK med':>9s} {'invalid':>7s}"
    )
    lines = [head, "-" * len(head)]
    last = None
    for r in rows:
        if last is not None and r.mesh != last:
            lines.append("")
        last = r.mesh
        lines.append(
            f"{r.mesh:22s} {r.faces:7d} {r.method:13s} {r.ms:8.1f} "
            f"{_fmt(r.H and r.H[0]):>9s} {_fmt(r.H and r.H[1]):>9s} "
            f"{_fmt(r.K and r.K[0]):>9s} {_fmt(r.K and r.K[1]):>9s} "
            f"{_fmt(r.bH):>9s} {_fmt(r.bK):>9s} {_fmt(r.invalid, 'd'):>7s}"
            + (f"  ({r.note})" if r.note else "")
        )
    return "\n".join(lines)


def _goals(cases, quick: bool) -> list[str]:
    out = []
    hi = "32x32" if quick else "256x256"
    for c in cases:
        by = {r.method: r for r in c.rows}
        if OURS not in by or c.truth is None:
            continue
        o = by[OURS]
        if c.label.endswith(hi) or "paper" in c.label:
            parts = []
            for q, base in (("H", COTAN), ("K", DEFECT)):
                ov, bv = getattr(o, q), getattr(by.get(base), q, None)
                if ov and bv and bv[0] > 0:
                    parts.append(f"{q} {ov[0] / bv[0]:.3g}x {base}")
            out.append(f"  {c.label:22s} median error ours / baseline: " + ", ".join(parts))
    # observed convergence order between the two grid resolutions: log(e_lo / e_hi) / log(hi / lo)
    lo, hi_n = (16, 32) if quick else (64, 256)
    by_label = {c.label: c for c in cases}
    for c in cases:
        if not c.label.endswith(f" {lo}x{lo}"):
            continue
        base = c.label[: -len(f"{lo}x{lo}")]
        other = by_label.get(f"{base}{hi_n}x{hi_n}") or (
            by_label.get("dini 32x32 (paper)") if base == "dini " else None
        )
        if other is None:
            continue
        parts = []
        for r_lo, r_hi in zip(c.rows, other.rows, strict=True):
            for q in ("H", "K"):
                a, b = getattr(r_lo, q), getattr(r_hi, q)
                if a and b and a[0] > 0 and b[0] > 0:
                    parts.append(f"{r_lo.method} {q} {np.log(a[0] / b[0]) / np.log(hi_n / lo):.2f}")
        out.append(f"  {base.strip():22s} order of median error {lo}->{hi_n}: " + ", ".join(parts))
    for c in cases:
        if c.label == "dragon":
            by = {r.method: r for r in c.rows}
            if OURS in by:
                o = by[OURS]
                out.append(
                    f"  dragon: ours {o.ms:.1f} ms for H and K (goal < 100 ms), {o.invalid} invalid vertices"
                )
                if COTAN in by and DEFECT in by:
                    both = by[COTAN].ms + by[DEFECT].ms
                    out.append(
                        f"  dragon: ours / (cotan + angle-defect) = {o.ms:.1f} / {both:.1f} = "
                        f"{o.ms / both:.2f} (goal <= 0.6)"
                    )
    return out


def plot(cases, path: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(13, 5.5))
    colors = {OURS: "tab:red", COTAN: "tab:blue", DEFECT: "tab:green"}
    for ax, q in zip(axes, ("H", "K"), strict=True):
        for c in cases:
            for r in c.rows:
                v = getattr(r, q)
                if not v or not np.isfinite(r.ms) or v[0] <= 0:
                    continue
                ax.loglog(r.ms, v[0], "o", color=colors[r.method], alpha=0.8)
                ax.annotate(c.label, (r.ms, v[0]), fontsize=6, alpha=0.7)
        for name, col in colors.items():
            ax.plot([], [], "o", color=col, label=name)
        ax.set_xlabel("time per call [ms] (median)")
        ax.set_ylabel(f"median |{q} error| / max|{q} truth| (interior vertices)")
        ax.set_title(f"{q}: speed against error")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m caustic_addon bench curvature", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--quick", action="store_true", help="small meshes, 2 repeats, no dragon: a smoke run")
    ap.add_argument("--repeat", type=int, default=None, help="timed runs per method (default 7, quick 2)")
    ap.add_argument("--plot", metavar="PNG", help="also write an error-vs-time plot")
    ap.add_argument("--models", metavar="DIR", help="folder with stanford-bunny.obj, dragon_vrip_res2.ply.gz")
    ap.add_argument(
        "--gpu", action="store_true", help="add the GPU rows: UV bake at 1024^2 and 2048^2 on each host"
    )
    ap.add_argument(
        "--cycles",
        action="store_true",
        help="add Cycles' Pointiness rows, baked through Blender's bake (needs bpy; about a second a mesh)",
    )
    ap.add_argument("--no-igl", action="store_true", help="leave out libigl even where it is installed")
    args = ap.parse_args(argv)
    repeat = args.repeat or (2 if args.quick else 7)
    notes: list[str] = []
    methods = _methods(notes, igl=not args.no_igl)
    cases = _analytic_cases(args.quick) + _model_cases(_models_dir(args.models), args.quick, notes)
    rows = []
    for case in cases:
        rows += _measure(case, methods, repeat)
        if args.cycles:
            extra = _pointiness_row(case, 1 if repeat > 1 else repeat, notes)
            if extra is not None:
                rows.append(extra)
    if args.gpu:
        from .gpu_uv import EXPLANATION, gpu_rows

        rows = gpu_rows(cases, rows, min(repeat, 3), notes, quick=args.quick)
    print(
        "Curvature: median time of "
        f"{repeat} interleaved runs; errors are |estimate - truth| / max|truth| over interior vertices\n"
        "(max over the mesh's interior; for a truth that is 0 everywhere, e.g. catenoid H, the scale\n"
        "is the largest principal curvature |k|, or k^2 for K); 'bnd' columns: boundary vertices only;\n"
        "'invalid': vertices the estimator masks (left out of its statistics). cotan gives H only,\n"
        "angle-defect K only (pi - angle sum on boundaries); ours gives both in one call; libigl\n"
        "(quadric fit on the 5-ring, where installed) both, from its principal curvatures."
    )
    if args.cycles:
        print(
            "Cycles pointiness (--cycles): Blender's bake of the Pointiness attribute (EMIT into a\n"
            "point colour attribute, CPU, 1 sample), time of the bake call; a unitless 0..1 value, so\n"
            "its H error is after the best affine map to the truth (fitted per mesh, see the note)."
        )
    if args.gpu:
        print(EXPLANATION)
    print(format_table(rows))
    goals = _goals(cases, args.quick)
    if goals:
        print("\nGoals (issue 2):")
        print("\n".join(goals))
    for n in notes:
        print(f"note: {n}")
    if args.plot:
        plot(cases, Path(args.plot))
        print(f"plot written to {args.plot}")
    return 0

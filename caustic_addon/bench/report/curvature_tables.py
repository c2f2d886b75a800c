"""Section 4, curvature: the ``bench curvature`` tables and optional libraries' rows."""

from __future__ import annotations

import time

import numpy as np

from .config import Config
from .running import _capture
from .stats import _med


def run_curvature(cfg: Config, plot_path, log):
    from .. import curvature

    args = list(cfg.curvature_args) + ["--plot", str(plot_path)]
    text, rc, dt = _capture(curvature.main, args)
    log(f"  bench curvature {' '.join(cfg.curvature_args)}: {dt:.0f} s")
    return {"text": text, "rc": rc, "seconds": dt, "args": args[:-2]}


def optional_curvature_rows(cfg: Config, log):
    """libigl's quadric fitting and trimesh's measures, where installed (never required)."""
    from ...core import surfaces
    from ...core.curvature import vertex_curvature

    rows, notes = [], []
    try:
        import igl
    except Exception:
        igl = None
        notes.append("libigl not installed (pip install libigl): no quadric-fitting rows")
    try:
        import trimesh
        from trimesh import curvature as tcurv
    except Exception:
        trimesh = None
        notes.append("trimesh not installed (pip install trimesh): no trimesh rows")
    if igl is None and trimesh is None:
        return rows, notes
    n = {"tiny": 24, "quick": 32, "full": 64}[cfg.mode]
    for m in (surfaces.sphere(n, n), surfaces.torus(n, n, 1.0, 0.4)):
        inner = ~m.boundary
        sH = float(np.max(np.abs(m.H[inner])))
        sK = float(np.max(np.abs(m.K[inner])))
        meths = {"ray (ours)": lambda V, F: vertex_curvature(V, F)}
        if igl is not None:

            def _igl(V, F):
                pd1, pd2, k1, k2 = igl.principal_curvature(V, F.astype(np.int64))[:4]
                return 0.5 * (k1 + k2), k1 * k2

            meths["libigl quadric"] = _igl
        if trimesh is not None:

            def _tm(V, F):
                tm = trimesh.Trimesh(V, F, process=False)
                r = float(np.median(np.linalg.norm(V[F[:, 0]] - V[F[:, 1]], axis=1))) * 2
                K = tcurv.discrete_gaussian_curvature_measure(tm, V, r) / (np.pi * r * r)
                H = tcurv.discrete_mean_curvature_measure(tm, V, r) / (np.pi * r * r)
                return H, K

            meths["trimesh measure"] = _tm
        for name, fn in meths.items():
            ts = []
            try:
                for _ in range(3):
                    t0 = time.perf_counter()
                    H, K = fn(m.vertices, m.faces)
                    ts.append(time.perf_counter() - t0)
            except Exception as exc:
                notes.append(f"{name} on {m.name}: {type(exc).__name__}: {exc}")
                continue
            H, K = np.asarray(H), np.asarray(K)
            eH = np.abs(np.abs(H[inner]) - np.abs(m.H[inner])) / sH
            eK = np.abs(K[inner] - m.K[inner]) / sK
            rows.append((f"{m.name} {n}x{n}", len(m.faces), name, 1e3 * _med(ts), _med(eH), _med(eK)))
    log("  optional curvature rows: " + (", ".join(sorted({r[2] for r in rows})) or "none"))
    return rows, notes


def markdown(L, cfg, ctx):
    """The document's 'Curvature' part, appended to ``L``."""
    cv = ctx.get("curvature")
    if cv:
        L.append("## Curvature\n")
        L.append(
            f"Command: `python -m caustic_addon bench curvature {' '.join(cv['args'])}` "
            f"({cv['seconds']:.0f} s)\n"
        )
        L.append("```\n" + cv["text"].rstrip() + "\n```\n")
        for f in ctx["figs"].get("curvature", []):
            L.append(f"![curvature]({f})")
        opt_rows, opt_notes = ctx.get("curvature_optional", ([], []))
        if opt_rows:
            L.append(
                "\nOptional libraries (median of 3 calls; median |error| / max|truth| over "
                "interior vertices; "
                "trimesh's measures are integrals over a ball of radius two edge lengths, divided "
                "by its disk area):\n"
            )
            L.append("| mesh | faces | method | ms | H error | K error |\n|---|---|---|---|---|---|")
            for r in opt_rows:
                L.append(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]:.1f} | {r[4]:.2e} | {r[5]:.2e} |")
        for n in opt_notes:
            L.append(f"- {n}")
        L.append("")

"""``python -m caustic_addon bench all``: run the sections, plot, write the document."""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import time
from pathlib import Path

import numpy as np

from .. import scenes as S
from .config import MNEE, MODES, OURS, PHOTON, REPO
from .curvature_tables import optional_curvature_rows, run_curvature
from .document import write_markdown
from .growth import plot_growth, run_growth
from .machine import machine_info, versions
from .other_benchmarks import run_bench_caustics, run_other_benchmarks
from .running import Log
from .speed_error import _ours_backends, headline, plot_error_time, plot_images, run_scene
from .stats import _med
from .temporal import plot_temporal, run_temporal
from .text import _pct


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m caustic_addon bench all", description=__doc__.split("\n")[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true", help="a check run (< 3 min on 2 cores)")
    g.add_argument("--tiny", action="store_true", help="the smoke test's mode (seconds; numbers meaningless)")
    ap.add_argument("--out", metavar="MD", default=None, help="markdown path (default docs/benchmarks.md)")
    ap.add_argument(
        "--skip",
        default="",
        help="comma-separated sections to leave out: caustics,temporal,growth,curvature,bench-caustics,other",
    )
    args = ap.parse_args(argv)
    mode = "tiny" if args.tiny else "quick" if args.quick else "full"
    cfg = MODES[mode]
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    md = Path(args.out) if args.out else REPO / "docs" / "benchmarks.md"
    figdir = md.parent / md.stem
    figdir.mkdir(parents=True, exist_ok=True)
    log = Log()
    command = "python -m caustic_addon bench all" + {"full": "", "quick": " --quick", "tiny": " --tiny"}[mode]
    ctx = {
        "command": command,
        "date": _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z"),
        "machine": machine_info(),
        "versions": versions(),
        "scenes": [],
        "figs": {},
        "headlines": [],
    }
    log(f"bench all ({mode}) -> {md}")
    backends, ctx["backend_notes"] = _ours_backends(log)
    rel = lambda p: os.path.relpath(p, md.parent)  # noqa: E731
    if "caustics" not in skip:
        from .. import cycles_ref

        if cycles_ref.available() is None:
            ctx["units"] = {}
            for name in ("sphere-point", "sphere-sun30"):
                ctx["units"][name] = cycles_ref.unit_check(
                    S.make_scene(name),
                    size=min(cfg.size, 32),
                    samples=4,
                    radius=cfg.radius,
                    sun_angle=np.radians(cfg.sun_angle_deg),
                )
            log("  units: " + ", ".join(f"{k} {v[0]:.4f}" for k, v in ctx["units"].items()))
        for name in cfg.scenes:
            sc = run_scene(name, cfg, backends, log)
            sc["size"] = cfg.size
            p1 = figdir / f"{name}_error_time.png"
            p2 = figdir / f"{name}_images.png"
            plot_error_time(sc, p1)
            plot_images(sc, cfg, p2)
            ctx["figs"][name] = [rel(p1), rel(p2)]
            h = headline(sc, cfg)
            if h:
                ctx["headlines"].append(h)
            for pts in sc["points"].values():
                for p in pts:
                    p.pop("image", None)
            sc.pop("images", None)
            ctx["scenes"].append(sc)
    if "temporal" not in skip:
        log(f"temporal: {cfg.tt_frames} frames of {cfg.tt_scene}")
        tt = run_temporal(cfg, backends, log)
        p = figdir / "temporal.png"
        plot_temporal(tt, p)
        ctx["figs"]["temporal"] = [rel(p)]
        ctx["temporal"] = tt
        st = tt["stats"]
        if OURS in st and PHOTON in st:
            parts = [
                f"ours {_pct(_med(st[OURS]['excess']))}",
                f"photon histogram {_pct(_med(st[PHOTON]['excess']))}",
            ]
            if MNEE in st:
                parts.append(f"Cycles MNEE {_pct(_med(st[MNEE]['excess']))}")
            ctx["tt_headline"] = (
                f"**turntable** ({tt['scene']}, equal time per frame): frame-to-frame flicker "
                "(change not explained by "
                f"the motion) "
                + ", ".join(parts)
                + f" (errors against the frame's reference: ours {_pct(_med(st[OURS]['err']))}, photon "
                f"histogram {_pct(_med(st[PHOTON]['err']))}; reference noise {_pct(tt['ref_noise'])})."
            )
    if "curvature" not in skip:
        log("curvature")
        p = figdir / "curvature.png"
        ctx["curvature"] = run_curvature(cfg, p, log)
        if p.exists():
            ctx["figs"]["curvature"] = [rel(p)]
        ctx["curvature_optional"] = optional_curvature_rows(cfg, log)
    if "bench-caustics" not in skip:
        ctx["bench_caustics"] = run_bench_caustics(cfg, log)
    if "other" not in skip:
        ctx["other"] = run_other_benchmarks(cfg, log)
    if "growth" not in skip:
        log("growth")
        gr = run_growth(cfg, log)
        p = figdir / "growth.png"
        plot_growth(gr, p)
        ctx["figs"]["growth"] = [rel(p)]
        ctx["growth"] = gr
    ctx["seconds"] = time.perf_counter() - log.t0
    try:
        import resource

        ru = resource.getrusage(resource.RUSAGE_SELF)
        ctx["machine"]["this run: wall, CPU (user + sys) seconds"] = (
            f"{ctx['seconds']:.0f} s, {ru.ru_utime + ru.ru_stime:.0f} s"
        )
        ctx["machine"]["load average (1, 5, 15 min) at the end"] = ", ".join(
            f"{x:.2f}" for x in os.getloadavg()
        )
    except (ImportError, OSError):
        pass
    write_markdown(md, cfg, ctx)
    log(f"wrote {md} and {len(list(figdir.glob('*.png')))} PNGs in {figdir}")
    return 0

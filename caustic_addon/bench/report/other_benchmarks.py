"""Sections 5 and on: ``bench caustics`` and every other benchmark, output captured as is."""

from __future__ import annotations

from .config import Config
from .running import _capture

#: arguments for the other benchmarks of ``bench`` per mode (None: not run in that mode)
#: a benchmark not listed runs with no arguments, except in tiny mode (the smoke test), where it is
#: not run: a benchmark's default is its full run (``bench soft``: 2 x 4096 Cycles samples per pixel)
OTHER_ARGS = {
    "preview": {"full": (), "quick": ("--rays", "64,128", "--repeat", "5"), "tiny": None},
    # on llvmpipe the GPU bake is the CPU's: 2048^2 rays would take most of an hour here
    "gpu": {
        "full": ("--rays", "256,512,1024", "--repeat", "1"),
        "quick": ("--quick", "--scenes", "ball"),
        "tiny": None,
    },
    # its dense references take ~20 min of CPU at full size uncached: the quick sizes in the report
    "soft": {"full": ("--quick",), "quick": ("--quick",), "tiny": None},
}


#: benchmarks the report runs in their own sections (or that are the report)
OWN_SECTIONS = ("all", "curvature", "caustics")


def run_other_benchmarks(cfg: Config, log):
    """Every other benchmark of ``bench`` (e.g. ``preview``), its output captured as is."""
    from .. import BENCHMARKS
    from .. import main as bench_main

    out = []
    for name in BENCHMARKS:
        if name in OWN_SECTIONS:
            continue
        args = OTHER_ARGS.get(name, {}).get(cfg.mode, None if cfg.mode == "tiny" else ())
        if args is None:
            out.append({"name": name, "text": None, "note": f"not run in {cfg.mode} mode"})
            continue
        text, rc, dt = _capture(bench_main, [name, *args])
        log(f"  bench {name} {' '.join(args)}: {dt:.0f} s (exit {rc})")
        out.append({"name": name, "text": text, "rc": rc, "seconds": dt, "args": list(args)})
    return out


def run_bench_caustics(cfg: Config, log):
    import importlib.util

    if cfg.caustics_args is None:
        return {"text": None, "note": "skipped in this mode"}
    if importlib.util.find_spec(f"{__package__.rpartition('.')[0]}.caustics") is None:
        return {"text": None, "note": "caustic_addon/bench/caustics.py does not exist in this checkout yet"}
    from .. import caustics

    text, rc, dt = _capture(caustics.main, list(cfg.caustics_args))
    log(f"  bench caustics {' '.join(cfg.caustics_args)}: {dt:.0f} s")
    return {"text": text, "rc": rc, "seconds": dt, "args": list(cfg.caustics_args)}


def markdown(L, cfg, ctx):
    """The document's 'bench caustics and the other benchmarks' part, appended to ``L``."""
    bc = ctx.get("bench_caustics")
    if bc is not None:
        L.append("## bench caustics\n")
        if bc.get("text") is not None:
            L.append(
                f"Command: `python -m caustic_addon bench caustics {' '.join(bc['args'])}` "
                f"({bc['seconds']:.0f} s)\n"
            )
            L.append("```\n" + bc["text"].rstrip() + "\n```\n")
            if "--quick" in bc["args"] and cfg.mode == "full":
                L.append(
                    "(`--quick` inside the report: the full mode's 256² reference of 2 × 5792² photons takes "
                    "minutes on two cores when it is not cached, which the 15-minute budget does not hold.)\n"
                )
        else:
            L.append(f"Not run: {bc['note']}.\n")
    for ob in ctx.get("other", []):
        L.append(f"## bench {ob['name']}\n")
        if ob.get("text") is None:
            L.append(f"Not run: {ob['note']}.\n")
            continue
        L.append(
            f"Command: `python -m caustic_addon bench {ob['name']} {' '.join(ob['args'])}`".rstrip()
            + f" ({ob['seconds']:.0f} s, exit status {ob['rc']})\n"
        )
        L.append("```\n" + ob["text"].rstrip() + "\n```\n")

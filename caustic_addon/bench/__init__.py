"""Benchmarks: ``python -m caustic_addon bench NAME [options]``.

The command line hands everything after ``bench`` to :func:`main`. Benchmarks print speed against
error, side by side with classical baselines computed in the same process.
"""

from __future__ import annotations

import sys

__all__ = ["main", "BENCHMARKS"]

BENCHMARKS = {
    "curvature": "mesh-space curvature (normal rays) vs cotangent Laplacian and angle defect",
    "scale": "curvature at a radius: a noisy rounded box (truth) and the scanned dragon and Buddha",
    "caustics": "caustic bake (flux per ray triangle) vs photon histograms, against an exact trace",
    "soft": "lights with extent over the ball: the bake's light samples vs Cycles path tracing (needs bpy)",
    "gpu": "GPU caustic bake: passes and whole-bake ms at 256^2..2048^2 rays, L1 against saved numpy bakes",
    "preview": "live viewport preview: ms per update (passes + draw) against the ray grid (needs bpy)",
    "all": "every benchmark, written to docs/benchmarks.md with PNG plots (bench/report/)",
}


def main(argv=None) -> int:
    """Run one benchmark; ``argv`` excludes the word ``bench`` (e.g. ``["curvature", "--quick"]``)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: python -m caustic_addon bench NAME [options]\n\nbenchmarks:")
        for name, text in BENCHMARKS.items():
            print(f"  {name:12s} {text}")
        print("\n'bench NAME --help' lists a benchmark's options.")
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name == "curvature":
        from . import curvature

        return int(curvature.main(rest) or 0)
    if name == "scale":
        from . import curvature_scale

        return int(curvature_scale.main(rest) or 0)
    if name == "caustics":
        from . import caustics

        return int(caustics.main(rest) or 0)
    if name == "soft":
        from . import soft_lights

        return int(soft_lights.main(rest) or 0)
    if name == "gpu":
        from . import gpu

        return int(gpu.main(rest) or 0)
    if name == "preview":
        from . import preview

        return int(preview.main(rest) or 0)
    if name == "all":
        from . import report

        return int(report.main(rest) or 0)
    print(f"error: unknown benchmark {name!r} (known: {', '.join(BENCHMARKS)})", file=sys.stderr)
    return 2

"""The benchmark report: ``python -m caustic_addon bench all [--quick]`` (``make bench``).

Runs every benchmark in one process and writes ``docs/benchmarks.md`` with PNG plots under
``docs/benchmarks/``:

1. Caustics, speed against error, on three scenes (:mod:`.scenes`), each against an exact
   reference (:func:`.photons.exact_reference`, noise below 0.5 % L1, measured from two halves):
   this add-on's bake on each host that works here, the photon histogram with the same rays and
   more (:class:`.photons.PhotonHistogram`), and Blender Cycles with plain path tracing and with
   shadow caustics (MNEE, :mod:`.cycles_ref`). All methods of a scene run interleaved, a round
   of every method and setting per repeat; each figure is the median of the repeats with its
   min-max. Equal-time errors and equal-error speed-ups are interpolated on the log-log curves.
2. Temporal coherence: a turntable of the glass, frame-to-frame differences at equal time per
   frame, and a determinism check (a still scene baked twice is bitwise identical).
3. Growth: time and peak traced memory (``tracemalloc``: numpy and Python allocations; Embree's
   BVH lives in C++ and is not counted) against rays, glass triangles and curvature faces, with
   the log-log slope.
4. Curvature: the ``bench curvature --gpu`` tables, plus libigl / trimesh rows where installed.
5. ``bench caustics`` (the caustics engineer's resolution sweep), included when that module
   exists.

``--quick`` is a check run (smaller textures and budgets, fewer frames; under 3 minutes on two
cores); ``--tiny`` is the smoke test's mode (seconds; numbers meaningless).
"""

from .cli import main
from .config import MODES, Config
from .stats import error_at_time, loglog_slope, time_to_error

__all__ = ["main", "Config", "MODES", "error_at_time", "time_to_error", "loglog_slope"]

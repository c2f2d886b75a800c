"""Growth of the numpy caustic bake: time against glass triangles, memory against rays.

``python -m caustic_addon bench caustics --growth [--rays N] [--size N]`` prints, from one run:

* **triangles**: the bake at one ray budget (default 256^2) on a smooth UV sphere of ~36k and
  ~1M triangles, and on the Stanford bunny (69k) and the bunny subdivided twice (1.1M), each
  with the same light and floor; the ratio of the big mesh's seconds to the small one's (target:
  within 2x). Seconds are the whole call (Embree build and the smoothing patches included).
* **memory**: the bake of the bunny at 1024^2 and 2048^2 rays, each in a fresh process; the peak
  resident memory (``VmHWM``) above what the process held just before the bake (its scene, numpy,
  Embree loaded), against the texture's own bytes (target: at most 1 GiB above the texture).
* **sizes the machine cannot hold**: a 100000^2 texture, the sentence the bake answers and how
  long it took to say it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

from ..core import caustic_scenes as cs
from ..core.caustics import bake_caustics
from ..core.scene import BakeSettings, CausticScene, Glass, SceneError
from . import scenes as S


def _status_kib(field):
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    return 0


def _child(rays: int, size: int) -> None:
    """In a fresh process: the bunny bake at ``rays``^2; prints JSON (seconds, MiB above)."""
    sc = S.make_scene("bunny")
    bake_caustics(sc, BakeSettings(rays=16, size=size))  # loads Embree and numpy's paths
    before = _status_kib("VmRSS")
    t = time.perf_counter()
    r = bake_caustics(sc, BakeSettings(rays=rays, size=size))
    sec = time.perf_counter() - t
    peak = _status_kib("VmHWM")
    out = {
        "seconds": sec,
        "above_mib": (peak - before) / 1024.0,
        "peak_mib": peak / 1024.0,
        "texture_mib": r.image.nbytes / 2**20,
        "traced": int(r.extra["rays_traced"]),
        "tiles": int(r.extra["tiles"]),
    }
    print(json.dumps(out))


def _time_bake(scene, rays, size, repeat=3):
    """Best of ``repeat`` whole calls (the machine is shared: the best is the least disturbed)."""
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        bake_caustics(scene, BakeSettings(rays=rays, size=size))
        best = min(best, time.perf_counter() - t)
    return best


def run(rays: int = 256, size: int = 128, mem_rays=(1024, 2048)) -> int:
    print(f"load average at start: {os.getloadavg()[0]:.1f} (2 shared cores)")
    base = S.make_scene("sphere-point")
    light, rec = base.light, base.receiver
    print(
        f"\ntriangles: the numpy bake at {rays}^2 rays into {size}^2 texels "
        "(seconds: the whole call, best of 3)"
    )
    print("| glass | triangles | seconds | vs the small one |\n|---|---|---|---|")
    pairs = []
    for rings in (96, 512):  # 2 * rings * (rings - 1) triangles: 36k and 1.0M
        v, f, n = cs.uv_sphere(0.5, 2 * rings, rings, center=(0.0, 0.0, 1.0))
        pairs.append(("UV sphere", CausticScene([Glass(v, f, n)], light, rec), len(f)))
    try:
        V, F, N = S.bunny_mesh(height=1.0, base=0.25)
        bl = S.make_scene("bunny").light
        fr = S.make_scene("bunny").receiver
        pairs.append(("bunny", CausticScene([Glass(V, F, N)], bl, fr), len(F)))
        for _ in range(2):
            V, F = S.subdivide(V, F)
        pairs.append(
            ("bunny subdivided twice", CausticScene([Glass(V, F, S.vertex_normals(V, F))], bl, fr), len(F))
        )
    except FileNotFoundError as exc:
        print(f"(bunny skipped: {exc})")
    small = {}
    for name, scene, nf in pairs:
        sec = _time_bake(scene, rays, size)
        kind = name.split()[0]
        ratio = f"{sec / small[kind]:.2f}x" if kind in small else "1"
        small.setdefault(kind, sec)
        print(f"| {name} | {nf} | {sec:.2f} | {ratio} |")

    if not mem_rays:
        return 0
    print(
        f"\nmemory: the bunny at {', '.join(f'{m}^2' for m in mem_rays)} rays into {size}^2 texels, "
        "each in a fresh process"
    )
    print(
        "| rays | seconds | tiles | rays traced | peak RSS above the pre-bake process | texture |\n"
        "|---|---|---|---|---|---|"
    )
    for m in mem_rays:
        p = subprocess.run(
            [sys.executable, "-m", "caustic_addon.bench.caustics_growth", "--child", str(m), str(size)],
            capture_output=True,
            text=True,
            check=False,
        )
        if p.returncode != 0:
            print(f"| {m}^2 | failed: {p.stderr.strip().splitlines()[-1:]} | | | | |")
            continue
        o = json.loads(p.stdout.strip().splitlines()[-1])
        print(
            f"| {m}^2 | {o['seconds']:.1f} | {o['tiles']} | {o['traced']} | {o['above_mib']:.0f} MiB "
            f"(peak {o['peak_mib']:.0f} MiB) | {o['texture_mib']:.2f} MiB |"
        )

    print("\na texture the machine cannot hold: BakeSettings(size=100000) on the ball")
    t = time.perf_counter()
    try:
        bake_caustics(base, BakeSettings(rays=256, size=100000))
        print("  no error (the machine holds it?)")
    except SceneError as exc:
        print(f"  SceneError after {time.perf_counter() - t:.3f} s: {exc}")
    print(f"\nload average at the end: {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    if len(sys.argv) == 4 and sys.argv[1] == "--child":
        _child(int(sys.argv[2]), int(sys.argv[3]))
    else:
        raise SystemExit(run())

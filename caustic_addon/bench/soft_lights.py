"""Soft lights over the glass ball: the bake with light samples against Cycles path tracing.

``python -m caustic_addon bench soft [--size 128] [--samples 4096] [--quick] [--cache DIR]``

The bench's ball (radius 0.5 m, 1 m over a 2 m floor, IOR 1.5) under a 1000 W light 4 m above
the floor with extent: a point light of radius 0.1 m (a sphere, Soft Falloff off, and Blender's
default Soft Falloff) and a 0.3 m disk area light facing down. For each: the ideal-light bake at
512^2 rays (the cost baseline, measured in the same run), the bake with light samples at 512^2
rays (the number of samples from the blur at the texel size) and Cycles path tracing of the same
scene (CPU, at ``--samples`` per pixel; the caustic alone is the render minus the same render with
the light's MIS off, which leaves only the direct light, shadowed by the glass: see
:func:`cycles_caustic`). Cycles' own noise is measured from two halves (two seeds) and printed.

Soft caustics are where path tracing converges: the floor sees the light through the ball as an
image of finite size, so a diffuse bounce finds it with a probability that does not go to zero.
"""

from __future__ import annotations

import argparse
import hashlib
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..core.scene import BakeSettings, CausticScene, Light
from . import scenes as bench_scenes

__all__ = ["soft_scenes", "cycles_caustic", "main"]


def soft_scenes() -> dict:
    base = bench_scenes.make_scene("sphere-point")
    L = base.light
    return {
        "point r=0.1 sphere": replace(base, light=replace(L, radius=0.1, soft_falloff=False)),
        "point r=0.1 soft falloff": replace(base, light=replace(L, radius=0.1, soft_falloff=True)),
        "area disk 0.3 m": replace(
            base,
            light=Light(
                "AREA", position=L.position, direction=(0, 0, -1.0), power=1000.0, shape="DISK", size=0.3
            ),
        ),
    }


def cycles_caustic(scene: CausticScene, size: int, samples: int, seed: int = 0):
    """Cycles' caustic on the floor (pi L with glass minus pi L of the direct light alone), seconds.

    The full render has the light's multiple importance sampling on (a diffuse bounce through the
    glass that hits the light is the caustic); the second has it off, so that diffuse bounces
    cannot hit the light and only light sampling (shadow rays, blocked by the glass) remains: the
    direct light with the glass's shadow, the same in both.
    """
    from .cycles_ref import CyclesScene

    cyc = CyclesScene(scene, size)
    try:
        cyc.light_data.cycles.use_multiple_importance_sampling = True
        full, t1 = cyc.render(samples, mode="pt", seed=seed)
        cyc.light_data.cycles.use_multiple_importance_sampling = False
        direct, t2 = cyc.render(max(16, samples // 16), mode="pt", seed=seed + 7919)
    finally:
        cyc.close()
    return full - direct, t1 + t2


def _cache_key(scene, size, samples, seed):
    h = hashlib.sha1()
    for g in scene.glasses:
        h.update(np.ascontiguousarray(g.vertices).tobytes())
    L = scene.light
    h.update(
        repr((L.kind, L.position.tolist(), L.direction.tolist(), L.power, L.radius, L.soft_falloff)).encode()
    )
    h.update(repr((L.shape, L.size, L.size_y, L.spread, size, samples, seed)).encode())
    return h.hexdigest()[:16]


def _cycles_cached(scene, size, samples, seed, cache: Path | None, log):
    if cache is not None:
        f = cache / f"cycles_soft_{_cache_key(scene, size, samples, seed)}.npz"
        if f.exists():
            d = np.load(f)
            return d["img"], float(d["seconds"])
    img, dt = cycles_caustic(scene, size, samples, seed)
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
        np.savez(f, img=img, seconds=dt)
    log(f"    Cycles {samples} spp seed {seed}: {dt:.0f} s")
    return img, dt


def rel_l1(a, b):
    return float(np.abs(a - b).sum() / np.abs(b).sum())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m caustic_addon bench soft", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--rays", type=int, default=512)
    ap.add_argument("--samples", type=int, default=4096, help="Cycles samples per pixel (each of two halves)")
    ap.add_argument("--quick", action="store_true", help="64^2 texels, 128^2 rays, 256 Cycles samples")
    ap.add_argument("--cache", default=None, help="folder to keep Cycles renders in")
    args = ap.parse_args(argv)
    if args.quick:
        args.size, args.rays, args.samples = 64, 128, 256
    from ..bake import bake_caustics

    cache = Path(args.cache) if args.cache else None
    print(
        f"soft lights over the ball: {args.size}^2 texels, {args.rays}^2 rays, Cycles {args.samples} spp x 2"
    )
    ideal = bench_scenes.make_scene("sphere-point")
    st = BakeSettings(rays=args.rays, size=args.size)
    t0 = time.perf_counter()
    bake_caustics(ideal, st)
    t_ideal = time.perf_counter() - t0
    print(f"ideal point light (baseline): {t_ideal:.2f} s")
    print("| light | samples | rays/sample | bake s | x ideal | L1 vs Cycles | Cycles noise | Cycles s |")
    print("|---|---|---|---|---|---|---|---|")
    for name, sc in soft_scenes().items():
        a, ta = _cycles_cached(sc, args.size, args.samples, 0, cache, print)
        b, tb = _cycles_cached(sc, args.size, args.samples, 1, cache, print)
        cyc = 0.5 * (a + b)
        noise = 0.5 * rel_l1(a, b)  # L1 of the mean against the truth ~ half the halves' difference
        t0 = time.perf_counter()
        r = bake_caustics(sc, st)
        dt = time.perf_counter() - t0
        img = r.image[..., 1].astype(np.float64)
        print(
            f"| {name} | {r.extra.get('light_samples')} | {r.extra.get('rays_per_sample', args.rays)} | "
            f"{dt:.2f} | {dt / t_ideal:.1f} | {100 * rel_l1(img, cyc):.2f}% | {100 * noise:.2f}% | "
            f"{ta + tb:.0f} |",
            flush=True,
        )
    return 0

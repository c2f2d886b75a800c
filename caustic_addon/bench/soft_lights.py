"""Soft lights over the glass ball: the bake with light samples against Cycles path tracing.

``python -m caustic_addon bench soft [--size 128] [--rays 512] [--photons N] [--samples SPP] [--quick]
[--cache DIR]``

The bench's ball (radius 0.5 m, 1 m over a 2 m floor, IOR 1.5) under a 1000 W light 4 m above
the floor with extent: a point light of radius 0.1 m (a sphere, Soft Falloff off, and Blender's
default Soft Falloff) and a 0.3 m disk area light facing down. For each: the ideal light's bake
at ``--rays`` (the cost baseline, measured in the same run, CPU seconds of this process: the
machine is shared; wall seconds beside them, as one light's samples run side by side), the bake
with light samples at ``--rays`` (samples from the blur at the texel size, each spread over its
footprint), and its L1 against a dense reference: the same bake
with ``--dense``^2 light samples of ``--dense-rays``^2 rays each (cached). With ``--photons N``,
also against the independent photon trace (``tests/caustic_reference.py``, 2 x N^2 photons, its
own noise printed next to it; cached). With ``--samples``, also Cycles path tracing of the
same scene (CPU; the caustic alone is the render minus the same render with the light's MIS off,
which leaves only the direct light, shadowed by the glass: :func:`cycles_caustic`); its own noise
from two halves (two seeds) is printed next to it.

Measured here (2 shared cores): Cycles does not converge on this scene in reach of this machine
(2 x 2048 spp at 128^2 px: halves 47 % L1 apart, so its mean is 23 % off the truth by its own
noise), so the independent checks of the light models are the bare-floor units (every light type
against Cycles, tests/test_light_units.py) and the photon trace (``--photons``, which samples
the light's extent on its own); this bench measures the sampling's convergence and cost.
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


def _cache_key(scene, size, samples, seed):  # (samples, seed): what the cached image depends on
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


def _cpu_bake(scene, st):
    from ..bake import bake_caustics

    c0, w0 = time.process_time(), time.perf_counter()
    r = bake_caustics(scene, st)
    return r, time.process_time() - c0, time.perf_counter() - w0


def _dense_reference(name, scene, size, per_axis, rays, cache: Path | None, log):
    """The same bake with ``per_axis``^2 light samples of ``rays``^2 rays each (cached)."""
    key = _cache_key(scene, size, per_axis, rays)
    f = cache / f"dense_soft_{key}.npy" if cache is not None else None
    if f is not None and f.exists():
        return np.load(f)
    r, c, _ = _cpu_bake(scene, BakeSettings(rays=rays * per_axis, size=size, light_samples=per_axis))
    img = r.image[..., 1].astype(np.float64)
    log(
        f"    dense reference {name}: {r.extra['light_samples']} samples of "
        f"{r.extra['rays_per_sample']}^2 rays, {c:.0f} s CPU"
    )
    if f is not None:
        cache.mkdir(parents=True, exist_ok=True)
        np.save(f, img)
    return img


def _photon_reference(scene, size, m, cache: Path | None, log):
    """The independent photon trace (``tests/caustic_reference.py``) of ``scene``: 2 x m^2 photons,
    the mean image and its noise (cached)."""
    key = _cache_key(scene, size, "photons", m)
    f = cache / f"photons_soft_{key}.npz" if cache is not None else None
    if f is not None and f.exists():
        d = np.load(f)
        return d["img"], float(d["noise"])
    from .photons import load_reference_module

    t0 = time.perf_counter()
    pair, noise = load_reference_module().Reference(scene, size, cache=False).pair(m, channels=(1,))
    img = pair.images[0, ..., 1].astype(np.float64)
    log(f"    photon trace: 2 x {m}^2 photons, noise {100 * noise[1]:.2f}%, {time.perf_counter() - t0:.0f} s")
    if f is not None:
        cache.mkdir(parents=True, exist_ok=True)
        np.savez(f, img=img, noise=noise[1])
    return img, noise[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m caustic_addon bench soft", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--rays", type=int, default=512)
    ap.add_argument("--dense", type=int, default=16, help="light samples per axis of the dense reference")
    ap.add_argument("--dense-rays", type=int, default=128, help="rays per axis of each dense sample")
    ap.add_argument("--samples", type=int, default=0, help="Cycles samples per pixel per half (0: no Cycles)")
    ap.add_argument(
        "--photons", type=int, default=0, help="also L1 against the photon trace, 2 x N^2 photons (0: none)"
    )
    ap.add_argument("--quick", action="store_true", help="64^2 texels, 256^2 rays, 8x8 dense samples of 64^2")
    ap.add_argument("--cache", default=None, help="folder to keep the references in")
    args = ap.parse_args(argv)
    if args.quick:
        args.size, args.rays, args.dense, args.dense_rays = 64, 256, 8, 64
    cache = Path(args.cache) if args.cache else None
    print(
        f"soft lights over the ball: {args.size}^2 texels, {args.rays}^2 rays; the reference: the bake with "
        f"{args.dense}^2 light samples of {args.dense_rays}^2 rays"
        + (f"; Cycles path tracing {args.samples} spp x 2" if args.samples else "")
    )
    st = BakeSettings(rays=args.rays, size=args.size)
    _, c_ideal, w_ideal = _cpu_bake(bench_scenes.make_scene("sphere-point"), st)
    print(f"ideal point light (the cost baseline): {c_ideal:.2f} s CPU, {w_ideal:.2f} s wall")
    head = "| light | samples | footprint | rays/sample | CPU s | x ideal | wall x ideal | L1 vs dense |"
    rule = "|---|---|---|---|---|---|---|---|"
    if args.photons:
        head += " L1 vs photons | photon noise |"
        rule += "---|---|"
    if args.samples:
        head += " L1 vs Cycles | Cycles noise | Cycles s |"
        rule += "---|---|---|"
    print(head)
    print(rule)
    for name, sc in soft_scenes().items():
        dense = _dense_reference(name, sc, args.size, args.dense, args.dense_rays, cache, print)
        r, c, w = _cpu_bake(sc, st)
        img = r.image[..., 1].astype(np.float64)
        fp = r.extra["lights"][0].get("footprint_per_axis", 1)
        row = (
            f"| {name} | {r.extra.get('light_samples')} | {fp}x{fp} | "
            f"{r.extra.get('rays_per_sample', args.rays)} | "
            f"{c:.2f} | {c / c_ideal:.1f} | {w / w_ideal:.1f} | {100 * rel_l1(img, dense):.2f}% |"
        )
        if args.photons:
            ph, noise = _photon_reference(sc, args.size, args.photons, cache, print)
            row += f" {100 * rel_l1(img, ph):.2f}% | {100 * noise:.2f}% |"
        if args.samples:
            a, ta = _cycles_cached(sc, args.size, args.samples, 0, cache, print)
            b, tb = _cycles_cached(sc, args.size, args.samples, 1, cache, print)
            cyc = 0.5 * (a + b)
            noise = 0.5 * rel_l1(a, b)  # the mean's L1 to the truth ~ half the halves' difference
            row += f" {100 * rel_l1(img, cyc):.2f}% | {100 * noise:.2f}% | {ta + tb:.0f} |"
        print(row, flush=True)
    return 0

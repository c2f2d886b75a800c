"""GPU caustic benchmark, ready for a machine with a GPU: ``python -m caustic_addon bench gpu``.

Needs only numpy, moderngl (EGL) and the project's files: the scenes and the numpy bakes they are
compared with are saved beforehand in ``caustic_addon/bench/data/gpu/`` (``--make-data`` writes
them: that needs Embree and the bunny's model, and takes minutes). Three scenes: the glass ball
under a point light (``ball``, the bench's ``sphere-point``), the Stanford bunny (``bunny``) and
the thin-walled wine glass (``wine``, :func:`caustic_addon.core.caustic_scenes.wine_glass_scene`:
a lathe line solidified). For each host (``--hosts``, default moderngl) and each ray grid
(``--rays``, default 256..2048), printed:

* ``passes ms``: the GPU's share of a bake (its path-search passes: upload, draw, read-back),
* ``bake ms``: the whole bake (scene upload with the BVH build, refinement and deposit),
* ``cpu ms``: the process's CPU time during the bake (on llvmpipe the GPU is this CPU),
* ``L1``: relative L1 (green channel) against the saved numpy bake at the same rays, and
  ``floor``: the numpy bake against itself with the glass's vertices jittered by 1e-7 (relative,
  float32's rounding; :func:`jittered`), which is as close as any float32 tracer can come where
  paths are chaotic (saved with the data at 256^2 and 512^2),
* ``numpy ms``, ``numpy cpu``: that numpy bake's wall and CPU time when it was made
  (``--make-data``; another machine, another day: ``--numpy`` bakes it again here, in the same
  run, when Embree is installed), and ``cpu ratio`` = numpy cpu / GPU bake cpu (on a machine
  shared with other jobs wall times say more about the others than about us; CPU time counts
  every thread of the process, llvmpipe's included).

Best of ``--repeat`` bakes. The run stops starting new bakes after ``--budget`` seconds (default
300) and says what it skipped. The GPU and the renderer are printed first: on a machine without
a GPU moderngl runs on Mesa's llvmpipe (the CPU), and the figures say so.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from ..core.scene import BakeSettings, CausticScene, Glass, Light, Receiver

__all__ = ["main", "SCENES", "DATA", "save_scene", "load_scene"]

DATA = Path(__file__).resolve().parent / "data" / "gpu"
SCENES = ("ball", "bunny", "wine")
RAYS = (256, 512, 1024, 2048)
#: numpy bakes saved with the data (2048^2 is compared against the 1024^2 one where it is missing)
REF_RAYS = (256, 512, 1024)
SIZE = 128


def _scene(name: str) -> CausticScene:
    from ..core import caustic_scenes as cs
    from .scenes import make_scene

    if name == "ball":
        return make_scene("sphere-point")
    if name == "bunny":
        return make_scene("bunny")
    if name == "wine":
        if not hasattr(cs, "wine_glass_scene"):
            raise SystemExit("error: core.caustic_scenes has no wine_glass_scene (the 'any glass' work)")
        return cs.wine_glass_scene()
    raise SystemExit(f"error: unknown scene {name!r} (known: {', '.join(SCENES)})")


# ---------------------------------------------------------------------------------------------
# scenes as plain arrays


def save_scene(path: Path, sc: CausticScene):
    arrays = {"n_glass": np.array(len(sc.glasses))}
    for k, g in enumerate(sc.glasses):
        arrays[f"g{k}_vertices"] = g.vertices
        arrays[f"g{k}_faces"] = g.faces.astype(np.int32)
        if g.normals is not None:
            arrays[f"g{k}_normals"] = g.normals
        arrays[f"g{k}_ior"] = g.ior
        arrays[f"g{k}_absorption"] = g.absorption
        arrays[f"g{k}_color"] = g.color
        arrays[f"g{k}_model"] = np.array(g.model)
        arrays[f"g{k}_name"] = np.array(g.name)
    lt = sc.light
    arrays.update(
        light_kind=np.array(lt.kind),
        light_position=lt.position,
        light_direction=lt.direction,
        light_power=np.array(lt.power),
        light_strength=np.array(lt.strength),
        light_spot=np.array([lt.spot_size, lt.spot_blend]),
        light_color=lt.color,
        rec_vertices=sc.receiver.vertices,
        rec_faces=sc.receiver.faces.astype(np.int32),
        rec_uv=sc.receiver.uv,
    )
    np.savez_compressed(path, **arrays)


def load_scene(path: Path) -> CausticScene:
    z = np.load(path)
    glasses = []
    for k in range(int(z["n_glass"])):
        glasses.append(
            Glass(
                z[f"g{k}_vertices"],
                z[f"g{k}_faces"].astype(np.int64),
                z[f"g{k}_normals"].astype(np.float64) if f"g{k}_normals" in z else None,
                ior=z[f"g{k}_ior"],
                absorption=z[f"g{k}_absorption"],
                color=z[f"g{k}_color"],
                model=str(z[f"g{k}_model"]),
                name=str(z[f"g{k}_name"]),
            )
        )
    light = Light(
        str(z["light_kind"]),
        position=z["light_position"],
        direction=z["light_direction"],
        power=float(z["light_power"]),
        strength=float(z["light_strength"]),
        spot_size=float(z["light_spot"][0]),
        spot_blend=float(z["light_spot"][1]),
        color=z["light_color"],
    )
    rec = Receiver(z["rec_vertices"], z["rec_faces"].astype(np.int64), z["rec_uv"])
    return CausticScene(glasses, light, rec)


def jittered(sc: CausticScene, rel: float = 1e-7, seed: int = 1) -> CausticScene:
    """The scene with every glass vertex moved by ``rel`` (relative, normal noise): float32's
    rounding, so the numpy bake of it against the numpy bake of ``sc`` is the floor below which
    no float32 tracer can agree with float64 (chaotic paths amplify any rounding)."""
    from dataclasses import replace

    rng = np.random.default_rng(seed)
    glasses = [
        replace(g, vertices=g.vertices * (1 + rel * rng.standard_normal(g.vertices.shape)))
        for g in sc.glasses
    ]
    return CausticScene(glasses, sc.light, sc.receiver)


def make_data(names, rays, size, out: Path, floor_rays=(256, 512)):
    """Save the scenes and their numpy bakes (needs Embree, the models, minutes); at
    ``floor_rays`` also the L1 between the numpy bakes of the scene and of :func:`jittered`."""
    from ..core.caustics import bake_caustics

    out.mkdir(parents=True, exist_ok=True)
    meta = {"size": size, "made": time.strftime("%Y-%m-%d %H:%M"), "machine": platform.node(), "bakes": {}}
    for name in names:
        sc = _scene(name)
        save_scene(out / f"scene_{name}.npz", sc)
        for n in rays:
            t = time.perf_counter()
            c = time.process_time()
            r = bake_caustics(sc, BakeSettings(rays=n, size=size))
            wall, cpu = time.perf_counter() - t, time.process_time() - c
            np.savez_compressed(out / f"ref_{name}_{n}.npz", image=r.image[..., 1].astype(np.float32))
            meta["bakes"][f"{name}_{n}"] = {"seconds": wall, "cpu_seconds": cpu}
            if n in floor_rays:
                j = bake_caustics(jittered(sc), BakeSettings(rays=n, size=size))
                meta["bakes"][f"{name}_{n}"]["floor"] = _rel_l1(j.image[..., 1], r.image[..., 1])
            print(f"  {name} {n}^2: numpy {wall:.1f} s (cpu {cpu:.1f} s)", flush=True)
    (out / "meta.json").write_text(json.dumps(meta, indent=1))


# ---------------------------------------------------------------------------------------------
# the run


def _host(name):
    from ..gpu.host import GPUUnavailable, get_host

    try:
        if name == "blender":
            import bpy  # noqa: F401
        return get_host(name)
    except (ImportError, GPUUnavailable) as e:
        print(f"  host {name}: unavailable ({e})")
        return None


def _rel_l1(a, b):
    return float(np.abs(np.asarray(a, float) - b).sum() / max(np.abs(b).sum(), 1e-300))


def gpu_bake_timed(scene, rays, size, host, repeat):
    """(best wall ms, its cpu ms, its passes ms, result) of the GPU bake."""
    from ..gpu.passes.caustics import bake_caustics_gpu

    best = None
    for _ in range(repeat):
        t = time.perf_counter()
        c = time.process_time()
        r = bake_caustics_gpu(scene, BakeSettings(rays=rays, size=size), host)
        wall = 1e3 * (time.perf_counter() - t)
        cpu = 1e3 * (time.process_time() - c)
        if best is None or wall < best[0]:
            best = (wall, cpu, 1e3 * r.extra["timings"].get("gpu", np.nan), r)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m caustic_addon bench gpu", description=__doc__.split("\n")[0])
    ap.add_argument("--rays", default=",".join(map(str, RAYS)), help="ray grids (comma separated)")
    ap.add_argument("--scenes", default=",".join(SCENES))
    ap.add_argument("--hosts", default="moderngl", help="moderngl and/or blender (needs bpy)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--budget", type=float, default=300.0, help="seconds before no new bake starts")
    ap.add_argument("--data", default=str(DATA))
    ap.add_argument("--numpy", action="store_true", help="bake the numpy reference again here")
    ap.add_argument("--make-data", action="store_true", help="save the scenes and numpy bakes (Embree)")
    ap.add_argument("--ref-rays", default=",".join(map(str, REF_RAYS)))
    ap.add_argument("--quick", action="store_true", help="256^2 and 512^2 only, one bake each")
    args = ap.parse_args(argv)
    data = Path(args.data)
    names = [s for s in args.scenes.split(",") if s]
    if args.make_data:
        make_data(names, [int(x) for x in args.ref_rays.split(",")], SIZE, data)
        return 0
    rays = [int(x) for x in args.rays.split(",")]
    repeat = args.repeat
    if args.quick:
        rays, repeat = [n for n in rays if n <= 512], 1
    meta_path = data / "meta.json"
    if not meta_path.exists():
        print(f"error: no saved scenes in {data}: run 'bench gpu --make-data' first", file=sys.stderr)
        return 2
    meta = json.loads(meta_path.read_text())
    size = int(meta["size"])
    t_start = time.perf_counter()
    print(f"GPU caustic bake: {', '.join(names)} at {size}^2 texels")
    print(f"  numpy bakes saved {meta['made']} on {meta['machine']}")
    print(f"  machine: {platform.node()}, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}")
    skipped = []
    for hname in args.hosts.split(","):
        host = _host(hname)
        if host is None:
            continue
        renderer = getattr(host, "renderer", "?")
        soft = " (software: the CPU)" if "llvmpipe" in str(renderer).lower() else ""
        print(f"\nhost {hname}: {renderer}{soft}")
        cols = ("passes ms", 10), ("bake ms", 9), ("cpu ms", 8), ("L1", 8), ("floor", 7), ("numpy ms", 9)
        cols += (("numpy cpu", 9), ("cpu ratio", 9))
        print(f"{'scene':>6} {'rays':>6} " + " ".join(f"{c:>{w}}" for c, w in cols) + "  notes")
        for name in names:
            sc = load_scene(data / f"scene_{name}.npz")
            for n in rays:
                if time.perf_counter() - t_start > args.budget:
                    skipped.append(f"{hname} {name} {n}^2")
                    continue
                ref_n = max([r for r in map(int, args.ref_rays.split(",")) if r <= n] or [0])
                ref_path = data / f"ref_{name}_{ref_n}.npz"
                wall, cpu, gpu_ms, r = gpu_bake_timed(sc, n, size, host, repeat)
                note = []
                err = np.nan
                if ref_path.exists():
                    err = _rel_l1(r.image[..., 1], np.load(ref_path)["image"])
                    if ref_n != n:
                        note.append(f"L1 against the numpy {ref_n}^2 bake")
                saved = meta["bakes"].get(f"{name}_{n}", {})
                np_ms = 1e3 * saved.get("seconds", np.nan)
                np_cpu = 1e3 * saved.get("cpu_seconds", np.nan)
                if args.numpy:
                    from ..core.caustics import bake_caustics

                    t = time.perf_counter()
                    c = time.process_time()
                    bake_caustics(sc, BakeSettings(rays=n, size=size))
                    np_ms = 1e3 * (time.perf_counter() - t)
                    np_cpu = 1e3 * (time.process_time() - c)
                    note.append("numpy baked in this run")
                if r.extra.get("splat_share") is not None:
                    note.append(f"corner shares {100 * r.extra['splat_share']:.1f}% of landed")
                floor = 100 * saved.get("floor", np.nan)
                row = f"{name:>6} {n:>5}² {gpu_ms:>10.0f} {wall:>9.0f} {cpu:>8.0f} {100 * err:>7.2f}%"
                row += f" {floor:>6.2f}% {np_ms:>9.0f} {np_cpu:>9.0f} {np_cpu / cpu:>8.2f}x"
                print(f"{row}  " + "; ".join(note), flush=True)
    if skipped:
        print(f"\nskipped (over the {args.budget:.0f} s budget): {', '.join(skipped)}")
    print(f"\n{time.perf_counter() - t_start:.0f} s")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())

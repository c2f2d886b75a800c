"""Caustic benchmark: the flux-per-triangle bake against photon histograms, speed against error.

``python -m caustic_addon bench caustics [--quick] [--plot out/bench_caustics.png]
[--models DIR] [--cache DIR]``

For a glass UV sphere (96 x 48 faces, point light, the ball lens focusing on the receiver) and
the Stanford bunny (69k faces, smooth vertex normals) over a plane, at 256^2 texels: the numpy
bake at 64^2 .. 1024^2 rays (milliseconds per bake, relative L1 against the reference) and, in
the same run, a plain photon histogram with the same number of photons as rays and with 16x more.
The reference is the stratified exact photon trace of ``tests/caustic_reference.py`` (two
independent halves: their difference gives the reference's own noise, printed), cached under
``--cache`` because it takes minutes. The last lines give the two numbers the paper claims:
the histogram's error at equal rays, and how many photons it needs to match our 256^2 error
(extrapolated with the histogram's measured N^-1/2 law).
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import os
import sys
import time
from pathlib import Path

import numpy as np

from ..core import caustic_scenes as cs
from ..core.caustics import bake_caustics
from ..core.scene import BakeSettings, CausticScene, Glass, Light
from ..core.tracing import vertex_normals

ROOT = Path(__file__).resolve().parents[2]


def _reference_module():
    path = ROOT / "tests" / "caustic_reference.py"
    if not path.exists():
        raise SystemExit(f"error: the reference tracer {path} is not here (a source checkout is needed)")
    spec = importlib.util.spec_from_file_location("caustic_reference", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["caustic_reference"] = mod
    spec.loader.exec_module(mod)
    return mod


def _models_dir(arg):
    for c in (
        arg,
        os.environ.get("CAUSTIC_MODELS"),
        ROOT.parent / "shared" / "models",
        "/work/shared/models",
    ):
        if c and Path(c, "stanford-bunny.obj").exists():
            return Path(c)
    return None


def bunny_scene(models: Path, ior=1.5):
    from .models import load_mesh

    v, f = load_mesh(models / "stanford-bunny.obj")
    used = np.unique(f)
    c = 0.5 * (v[used].min(axis=0) + v[used].max(axis=0))
    r = np.sqrt(((v[used] - c) ** 2).sum(axis=1)).max()
    # the bunny's y is up: turn it to Blender's z-up, radius 0.5, 1 m above the receiver
    v = (v - c) / r * 0.5
    v = v[:, [0, 2, 1]] * [1, -1, 1]
    v = v + [0, 0, 1.0]
    n = vertex_normals(v, f)
    light = Light("POINT", position=(0.3, -0.2, 4.0), power=1000.0)
    return CausticScene([Glass(v, f, n, ior=ior, name="bunny")], light, cs.plane_receiver(half=(1.0, 1.0)))


def scenes(models):
    out = {"sphere": cs.sphere_scene("POINT", segments=96, rings=48)}
    if models is not None:
        out["bunny"] = bunny_scene(models)
    return out


def _key(scene, size, m):
    h = hashlib.sha1()
    # a cached reference is stale when the tracer's transport changes
    h.update(str(getattr(sys.modules.get("caustic_reference"), "VERSION", 1)).encode())
    for g in scene.glasses:
        h.update(np.ascontiguousarray(g.vertices).tobytes())
        h.update(np.ascontiguousarray(g.faces).tobytes())
        h.update(g.ior.tobytes())
    h.update(scene.light.position.tobytes() + scene.light.direction.tobytes())
    h.update(np.ascontiguousarray(scene.receiver.vertices).tobytes())
    return f"{h.hexdigest()[:12]}_{size}_{m}"


def reference(ref_mod, name, scene, size, m, cache: Path):
    cache.mkdir(parents=True, exist_ok=True)
    path = cache / f"{name}_{_key(scene, size, m)}.npz"
    if path.exists():
        z = np.load(path)
        return z["a"], z["b"], float(z["seconds"])
    ref = ref_mod.Reference(scene, size)
    t = time.perf_counter()
    a, _ = ref.image(m, seed=1)
    b, _ = ref.image(m, seed=2)
    sec = time.perf_counter() - t
    np.savez(path, a=a[1], b=b[1], seconds=sec)
    return a[1], b[1], sec


def rel_l1(a, b):
    return float(np.abs(np.asarray(a, float) - b).sum() / np.abs(b).sum())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m caustic_addon bench caustics", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--quick", action="store_true", help="64^2..256^2 rays, 128^2 texels, small reference")
    ap.add_argument("--plot", metavar="PNG", help="curves and images side by side")
    ap.add_argument("--models", metavar="DIR", help="folder with stanford-bunny.obj")
    ap.add_argument(
        "--cache", metavar="DIR", default=str(ROOT / "out" / "caustic_ref"), help="reference cache"
    )
    ap.add_argument("--scenes", default="sphere,bunny", help="comma-separated: sphere, bunny")
    ap.add_argument("--gpu", default="moderngl,blender", help="GPU hosts to time ('' for none)")
    args = ap.parse_args(argv)
    ref_mod = _reference_module()
    size = 128 if args.quick else 256
    rays_list = (64, 128, 256) if args.quick else (64, 128, 256, 512, 1024)
    m_ref = 1448 if args.quick else 5792
    models = _models_dir(args.models)
    all_scenes = scenes(models)
    if models is None:
        print("note: stanford-bunny.obj not found (--models or $CAUSTIC_MODELS); bunny skipped")
    rows = []
    images = {}
    for name in args.scenes.split(","):
        if name not in all_scenes:
            continue
        sc = all_scenes[name]
        a, b, sec = reference(ref_mod, name, sc, size, m_ref, Path(args.cache))
        truth = 0.5 * (a + b)
        noise = float(np.abs(a - b).sum() / 2 / truth.sum())
        faces = sum(g.faces.shape[0] for g in sc.glasses)
        print(
            f"\n{name}: {faces} faces, {size}^2 texels; reference 2 x {m_ref}^2 stratified photons "
            f"({sec:.0f} s when computed), its own noise {100 * noise:.2f}% L1"
        )
        head = ("rays", "ours ms", "ours L1", "hist ms", "hist L1", "16x ms", "16x L1")
        print(f"{head[0]:>6}" + "".join(f" {h:>9}" for h in head[1:]))
        ref = ref_mod.Reference(sc, size)
        images[name] = {"reference": truth}
        for n in rays_list:
            st = BakeSettings(rays=n, size=size)
            t = time.perf_counter()
            r = bake_caustics(sc, st)
            ms = 1e3 * (time.perf_counter() - t)
            e = rel_l1(r.image[..., 1], truth)
            t = time.perf_counter()
            h, _ = ref.image(n, seed=100 + n, stratified=False)
            hms = 1e3 * (time.perf_counter() - t)
            he = rel_l1(h[1], truth)
            if n <= (256 if args.quick else 512):
                t = time.perf_counter()
                h16, _ = ref.image(4 * n, seed=200 + n, stratified=False)
                h16ms = 1e3 * (time.perf_counter() - t)
                h16e = rel_l1(h16[1], truth)
            else:
                h16, h16ms, h16e = None, float("nan"), float("nan")
            rows.append((name, n, ms, e, hms, he, h16ms, h16e))
            cols = (
                f"{ms:.0f}",
                f"{100 * e:.2f}%",
                f"{hms:.0f}",
                f"{100 * he:.2f}%",
                f"{h16ms:.0f}",
                f"{100 * h16e:.2f}%",
            )
            print(f"{n:>5}²" + "".join(f" {c:>9}" for c in cols))
            if n == 256:
                images[name].update(
                    ours=r.image[..., 1], hist=h[1], hist16=h16[1] if h16 is not None else None
                )
        for hname in [h for h in args.gpu.split(",") if h]:
            _gpu_rows(hname, name, sc, size, rays_list, truth)
        # photons the histogram needs to match our 256^2 error: fit err = c / sqrt(N) to its points
        pts = [(rw[1] ** 2, rw[5]) for rw in rows if rw[0] == name] + [
            ((4 * rw[1]) ** 2, rw[7]) for rw in rows if rw[0] == name and np.isfinite(rw[7])
        ]
        N = np.array([p[0] for p in pts], float)
        E = np.array([p[1] for p in pts], float)
        slope, icpt = np.polyfit(np.log(N), np.log(E), 1)
        ours256 = [rw[3] for rw in rows if rw[0] == name and rw[1] == 256][0]
        need = float(np.exp((np.log(ours256) - icpt) / slope))  # on the fitted line, extrapolated
        eq = [rw for rw in rows if rw[0] == name and rw[1] == 256][0]
        print(
            f"  at 256^2 rays: ours {100 * ours256:.2f}% vs histogram {100 * eq[5]:.2f}% with the same "
            f"photons, {100 * eq[7]:.2f}% with 16x; the histogram's error falls as N^{slope:.2f}; it "
            f"needs about {need / 1e6:.0f}M photons ({need / 256**2:.0f}x our rays) to reach our error"
        )
    if args.plot:
        _plot(args.plot, rows, images)
        print(f"\nwrote {args.plot}")
    return 0


def gpu_timing(host, scene, rays, size, repeat=3):
    """(ms passes only: all draws + the image read, ms whole bake with the per-ray read-back and
    books, result) of the GPU passes on ``host``; best of ``repeat``."""
    from ..gpu.passes.caustics import CausticPasses, bake_caustics_gpu

    st = BakeSettings(rays=rays, size=size)
    best_bake, r = float("inf"), None
    for _ in range(repeat):
        t = time.perf_counter()
        r = bake_caustics_gpu(scene, st, host)
        best_bake = min(best_bake, 1e3 * (time.perf_counter() - t))
    p = CausticPasses(host, rays, size)
    try:
        p.set_scene(scene.localized())
        p.run()
        p.image()
        best = float("inf")
        for _ in range(repeat):
            t = time.perf_counter()
            p.run()
            p.image()  # the read makes the timing wait for the GPU
            best = min(best, 1e3 * (time.perf_counter() - t))
    finally:
        p.release()
    return best, best_bake, r


def _gpu_rows(hname, name, sc, size, rays_list, truth):
    from ..gpu.host import GPUUnavailable, get_host

    try:
        if hname == "blender":
            import bpy  # noqa: F401
        host = get_host(hname)
    except (ImportError, GPUUnavailable) as e:
        print(f"  GPU {hname}: unavailable ({e})")
        return
    print(f"  GPU passes on {hname} ({getattr(host, 'renderer', '')}):")
    print(f"{'rays':>6} {'passes ms':>10} {'bake ms':>9} {'L1':>8}  search")
    for n in rays_list:
        ms, ms_bake, r = gpu_timing(host, sc, n, size)
        # the path search (bvh) and how many triangles the refinement split
        how = f"{r.extra.get('search', '')}, {r.extra.get('split_triangles', 0)} split"
        print(f"{n:>5}² {ms:>10.0f} {ms_bake:>9.0f} {100 * rel_l1(r.image[..., 1], truth):>7.2f}%  {how}")


def _plot(path, rows, images):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(images)
    fig, axes = plt.subplots(len(names), 5, figsize=(22, 4.4 * len(names)), squeeze=False)
    for k, name in enumerate(names):
        rr = [r for r in rows if r[0] == name]
        ax = axes[k, 0]
        n = np.array([r[1] for r in rr])
        ax.loglog(n**2, [r[3] for r in rr], "o-", label="ours (flux per triangle)")
        ax.loglog(n**2, [r[5] for r in rr], "s--", label="photon histogram, same photons")
        ok = np.isfinite([r[7] for r in rr])
        ax.loglog(
            (16 * n**2)[ok], np.array([r[7] for r in rr])[ok], "^--", label="photon histogram, 16x photons"
        )
        ax.set_xlabel("rays / photons")
        ax.set_ylabel("relative L1 vs reference")
        ax.set_title(f"{name}: error")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        ims = images[name]
        vmax = np.percentile(ims["reference"], 99.5)
        for j, (key, title) in enumerate(
            [
                ("reference", "reference (exact trace)"),
                ("ours", "ours, 256² rays"),
                ("hist", "histogram, 256² photons"),
                ("hist16", "histogram, 16 x 256² photons"),
            ]
        ):
            ax = axes[k, j + 1]
            im = ims.get(key)
            if im is None:
                ax.axis("off")
                continue
            ax.imshow(im, origin="lower", cmap="inferno", vmin=0, vmax=vmax)
            ax.set_title(title)
            ax.set_xticks([])
            ax.set_yticks([])
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())

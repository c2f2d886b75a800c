"""Caustic benchmark: the numpy bake against photon histograms at equal time, against an exact trace.

``python -m caustic_addon bench caustics [--quick] [--scenes a,b] [--size N] [--rays 128,256,512]
[--cache DIR] [--gpu moderngl,blender] [--plot PNG] [--receivers yes|no|only]``

For each scene of ``bench/scenes.py`` (default: the ball under the point light and the 30 degree
sun, the bunny, the wine glass, the glass of water): the reference is the independent photon
trace of ``tests/caustic_reference.py`` (docs/TRANSPORT.md: every surface, TIR followed), two halves
until their noise is under 0.5% or a time budget is spent, cached under ``--cache``. Then the
numpy bake at each ray budget (seconds = the whole call, its Embree builds included; L1 against
the reference; rays actually traced) and the stratified photon histogram of the same tracer at
a range of photon counts (seconds = the trace and histogram after its Embree build). The last
line per scene compares at equal time: the histogram's error at our time (log-log interpolation
of its curve) and the time it needs for our error. Every figure comes from this one run; the
machine's load goes in the header (2 shared cores: times are noisy, ratios less so).

Last, several receivers in one bake (:func:`receivers_section`): the studio's table and backdrop
baked alone and at once, the CPU time of each and its ratio to one receiver, and each image's L1
against the photon trace with both receivers present.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import time
from pathlib import Path

import numpy as np

from ..core.caustics import bake_caustics
from ..core.scene import BakeSettings
from . import photons
from . import scenes as S

ROOT = Path(__file__).resolve().parents[2]

DEFAULT_SCENES = ("sphere-point", "sphere-sun30", "bunny", "wineglass", "water-glass")


def _key(scene, size, extra=""):
    h = hashlib.sha1()
    for g in scene.glasses:
        for a in (g.vertices, g.faces, g.normals, g.ior, g.absorption, g.color):
            h.update(np.ascontiguousarray(a).tobytes())
    L = scene.light
    h.update(L.position.tobytes() + L.direction.tobytes() + str((L.kind, L.power, L.strength)).encode())
    h.update(np.ascontiguousarray(scene.receiver.vertices).tobytes())
    h.update(str(getattr(photons.load_reference_module(), "VERSION", 1)).encode())
    return f"{h.hexdigest()[:12]}_{size}{extra}"


def reference(name, scene, size, cache: Path, budget_s: float, log=print):
    """The exact reference (mean image, noise, photons, seconds), cached by scene and size."""
    cache.mkdir(parents=True, exist_ok=True)
    path = cache / f"{name}_{_key(scene, size)}.npz"
    if path.exists():
        z = np.load(path)
        return {k: (z[k] if k == "image" else float(z[k])) for k in z.files}
    ref = photons.exact_reference(scene, size, m=1024, target=0.005, budget_s=budget_s, log=log)
    np.savez(path, **{k: ref[k] for k in ("image", "noise", "photons", "seconds")})
    return ref


def rel_l1(a, b):
    return float(np.abs(np.asarray(a, float) - b).sum() / np.abs(b).sum())


def _interp_loglog(xs, ys, x):
    """y at x on the log-log polyline through (xs, ys) (extrapolated from the end segments)."""
    lx, ly = np.log(np.asarray(xs, float)), np.log(np.asarray(ys, float))
    o = np.argsort(lx)
    lx, ly = lx[o], ly[o]
    if lx.size == 1:
        return float(np.exp(ly[0]))
    k = int(np.clip(np.searchsorted(lx, np.log(x)) - 1, 0, lx.size - 2))
    t = (np.log(x) - lx[k]) / (lx[k + 1] - lx[k])
    return float(np.exp(ly[k] + t * (ly[k + 1] - ly[k])))


def equal_time(ours, hist):
    """(the histogram's L1 at our time, the histogram's time for our L1) for one of our points
    (seconds, L1) against the histogram's curve [(seconds, L1), ...]."""
    t, e = ours
    ht = [p[0] for p in hist]
    he = [p[1] for p in hist]
    # time for our error: the curve as error -> time (errors fall as time grows)
    return _interp_loglog(ht, he, t), _interp_loglog(he, ht, e)


def run_scene(name, scene, size, rays_list, photon_list, cache, ref_budget, log=print):
    faces = sum(g.faces.shape[0] for g in scene.glasses)
    ref = reference(name, scene, size, cache, ref_budget, log=lambda m: None)
    R = ref["image"]
    print(
        f"\n{name}: {faces} glass faces, {size}^2 texels; reference 2 x {int(np.sqrt(ref['photons'] / 2))}^2 "
        f"stratified photons (docs/TRANSPORT.md), its own noise {100 * ref['noise']:.2f}% L1"
    )
    print("| method | setting | seconds | L1 | rays traced |\n|---|---|---|---|---|")
    ours, images = [], {"reference": R}
    for n in rays_list:
        t = time.perf_counter()
        r = bake_caustics(scene, BakeSettings(rays=n, size=size))
        sec = time.perf_counter() - t
        e = rel_l1(r.image[..., 1], R)
        ours.append((n, sec, e, r))
        print(f"| ours (numpy) | {n}^2 | {sec:.2f} | {100 * e:.2f}% | {r.extra['rays_traced']} |")
        images[f"ours {n}"] = r.image[..., 1]
    ph = photons.PhotonHistogram(scene, size, stratified=True)
    hist = []
    for m in photon_list:
        img, sec = ph.run(m, seed=700 + m)
        e = rel_l1(img, R)
        hist.append((sec, e))
        print(f"| photon histogram (stratified) | {m}^2 | {sec:.2f} | {100 * e:.2f}% | {m * m} |")
        images[f"hist {m}"] = img
    lines = []
    for n, sec, e, _r in ours:
        he, ht = equal_time((sec, e), hist)
        verdict = "ours ahead" if e < he else "**the histogram is ahead**"
        lines.append(
            f"  {n}^2 rays: ours {100 * e:.2f}% in {sec:.2f} s; the stratified histogram {100 * he:.2f}% "
            f"at that time, {ht:.2f} s ({ht / sec:.2g}x ours) for our error: {verdict}"
        )
    print("\n".join(lines))
    books = ours[-1][3].extra["books"]
    print(
        "  books at the largest budget (W, green): "
        + ", ".join(f"{k} {v[1]:.4g}" for k, v in books.items() if abs(v[1]) > 0)
        + f"; imbalance {ours[-1][3].extra['imbalance'][1]:.1e}"
    )
    return {"name": name, "ours": ours, "hist": hist, "ref": ref, "images": images}


def receivers_section(size, rays, photons=1024, rounds=3, log=print, gpu=()):
    """Several receivers in one bake against one: the studio's table and backdrop (a 150 W point
    light where the sample's softbox is) baked alone and at once, CPU time (process time, the
    Embree builds included; the best of ``rounds`` interleaved rounds) and L1 of each image against
    the photon trace with both receivers present. ``gpu``: host names whose bakes are timed too
    (wall time, best of ``rounds``; L1 against the numpy image). Returns the rows."""
    import sys

    sys.path.insert(0, str(ROOT / "tests"))
    from caustic_reference import Reference

    from ..core.caustic_scenes import studio_scene
    from ..core.scene import CausticScene

    sc = studio_scene()
    table, backdrop = sc.receivers
    bakes = {
        "table alone": CausticScene(sc.glasses, sc.light, table),
        "backdrop alone": CausticScene(sc.glasses, sc.light, backdrop),
        "table + backdrop at once": sc,
    }
    st = BakeSettings(rays=rays, size=size)
    t0 = time.perf_counter()
    ref = Reference(sc, size, cache=False)  # benchmarks trace their reference (never a cached image)
    pair, noise = ref.pair(photons, seed=1, channels=(1,))
    t_ref = time.perf_counter() - t0
    cpu = {k: np.inf for k in bakes}
    images = {}
    for _ in range(rounds):
        for k, scene in bakes.items():
            c0 = time.process_time()
            r = bake_caustics(scene, st)
            cpu[k] = min(cpu[k], time.process_time() - c0)
            images[k] = r.images or [r.image]
    truth = {"Table": pair.images[0, ..., 1], "Backdrop": pair.images[1, ..., 1]}
    log(
        f"\nseveral receivers (the studio: paperweight, table, cyclorama backdrop; 150 W point light), "
        f"{rays}^2 rays, {size}^2 texels each; photon trace with both receivers {photons}^2 x 2 "
        f"({t_ref:.0f} s, noise {100 * noise[1]:.2f}%)"
    )
    log(f"| bake | CPU s (best of {rounds}) | ratio to the table alone | L1 table | L1 backdrop |")
    log("|---|---|---|---|---|")
    rows = []
    for k in bakes:
        imgs = images[k]
        names = {"table alone": ["Table"], "backdrop alone": ["Backdrop"]}.get(k, ["Table", "Backdrop"])
        err = {n: rel_l1(im[..., 1], truth[n]) for n, im in zip(names, imgs, strict=True)}
        cells = [f"{100 * err[n]:.2f}%" if n in err else "-" for n in ("Table", "Backdrop")]
        ratio = cpu[k] / cpu["table alone"]
        log(f"| {k} | {cpu[k]:.2f} | {ratio:.2f}x | {cells[0]} | {cells[1]} |")
        rows.append({"bake": k, "cpu": cpu[k], "ratio": ratio, **{f"l1_{n}": e for n, e in err.items()}})
    both = cpu["table + backdrop at once"]
    log(
        f"at once / table alone: {both / cpu['table alone']:.2f}x (target <= 1.5x); at once / both "
        f"alone: {both / (cpu['table alone'] + cpu['backdrop alone']):.2f}x. The table baked alone "
        "holds the light the backdrop takes first (its L1 against the scene with both)."
    )
    for hname in gpu:
        _receivers_gpu_rows(hname, bakes, st, images, rounds, log)
    return rows


def _receivers_gpu_rows(hname, bakes, st, images, rounds, log):
    from ..bake import bake_caustics as bake_any
    from ..gpu.host import GPUUnavailable, get_host

    try:
        host = get_host(hname)
    except GPUUnavailable as e:
        log(f"  GPU {hname}: unavailable ({e})")
        return
    log(f"\nthe same on the GPU host {hname} ({getattr(host, 'renderer', '')}): wall s, best of {rounds}")
    log("| bake | wall s | ratio to the table alone | L1 vs numpy (each image) |\n|---|---|---|---|")
    wall = {k: np.inf for k in bakes}
    err = {}
    for _ in range(rounds):
        for k, scene in bakes.items():
            t0 = time.perf_counter()
            r = bake_any(scene, st, backend=hname)
            wall[k] = min(wall[k], time.perf_counter() - t0)
            imgs = r.images or [r.image]
            err[k] = [rel_l1(b[..., 1], a[..., 1]) for a, b in zip(images[k], imgs, strict=True)]
            err[k + " backend"] = r.backend
    for k in bakes:
        e = ", ".join(f"{100 * x:.3f}%" for x in err[k])
        log(f"| {k} ({err[k + ' backend']}) | {wall[k]:.2f} | {wall[k] / wall['table alone']:.2f}x | {e} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m caustic_addon bench caustics", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--quick", action="store_true", help="the ball and the wine glass, 64^2..256^2 rays")
    ap.add_argument(
        "--scenes", default=None, help=f"comma-separated, of {', '.join(S.SCENES + S.EXTRA_SCENES)}"
    )
    ap.add_argument("--size", type=int, default=128, help="texels per axis (default 128)")
    ap.add_argument("--rays", default=None, help="comma-separated ray budgets (default 128,256,512)")
    ap.add_argument("--ref-budget", type=float, default=600.0, help="seconds for each reference")
    ap.add_argument(
        "--cache", metavar="DIR", default=str(ROOT / "out" / "caustic_ref"), help="reference cache"
    )
    ap.add_argument("--gpu", default="", help="GPU hosts to time as well (moderngl,blender)")
    ap.add_argument("--plot", metavar="PNG", help="images side by side")
    ap.add_argument(
        "--receivers",
        choices=("yes", "no", "only"),
        default="yes",
        help="the several-receivers section (the studio's table and backdrop at once vs one): yes, no, only",
    )
    args = ap.parse_args(argv)
    if not os.environ.get("CAUSTIC_MODELS"):
        for c in (ROOT.parent / "shared" / "models", ROOT.parent.parent / "shared" / "models"):
            if (c / "stanford-bunny.obj").exists():
                os.environ["CAUSTIC_MODELS"] = str(c)
                break
    if args.quick:
        names = ("sphere-point", "wineglass")
        rays = (64, 128, 256)
        phot = (128, 256, 512, 1024)
        size = min(args.size, 64)
    else:
        names = DEFAULT_SCENES
        rays = (128, 256, 512)
        phot = (256, 512, 1024, 2048)
        size = args.size
    if args.scenes:
        names = tuple(x.strip() for x in args.scenes.split(",") if x.strip())
    if args.rays:
        rays = tuple(int(x) for x in args.rays.split(","))
    print(f"load average at start: {os.getloadavg()[0]:.1f} (2 shared cores)")
    out = []
    if args.receivers == "only":
        names = ()
    for name in names:
        try:
            scene = S.make_scene(name)
        except FileNotFoundError as exc:
            print(f"\n{name}: skipped ({exc})")
            continue
        out.append(run_scene(name, scene, size, rays, phot, Path(args.cache), args.ref_budget))
        for hname in [h for h in args.gpu.split(",") if h]:
            _gpu_rows(hname, name, scene, size, rays, out[-1]["ref"]["image"])
    if args.receivers != "no":
        receivers_section(size, 256 if args.quick else 512, gpu=[h for h in args.gpu.split(",") if h])
    print(f"\nload average at the end: {os.getloadavg()[0]:.1f}")
    if args.plot:
        _plot(args.plot, out)
        print(f"wrote {args.plot}")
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


def _plot(path, results):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(results), 4, figsize=(18, 4.4 * len(results)), squeeze=False)
    for k, res in enumerate(results):
        ax = axes[k, 0]
        ax.loglog([o[1] for o in res["ours"]], [o[2] for o in res["ours"]], "o-", label="ours (numpy)")
        ax.loglog(
            [h[0] for h in res["hist"]], [h[1] for h in res["hist"]], "s--", label="photons (stratified)"
        )
        ax.set_xlabel("seconds")
        ax.set_ylabel("relative L1 vs reference")
        ax.set_title(res["name"])
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        ims = res["images"]
        vmax = np.percentile(ims["reference"], 99.5)
        big = max((key for key in ims if key.startswith("ours")), key=lambda x: int(x.split()[1]))
        hist = sorted((key for key in ims if key.startswith("hist")), key=lambda x: int(x.split()[1]))
        for j, key in enumerate(["reference", big, hist[len(hist) // 2] if hist else None]):
            ax = axes[k, j + 1]
            if key is None:
                ax.axis("off")
                continue
            ax.imshow(ims[key], origin="lower", cmap="inferno", vmin=0, vmax=vmax)
            ax.set_title(key)
            ax.set_xticks([])
            ax.set_yticks([])
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=70)
    plt.close(fig)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())

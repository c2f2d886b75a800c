"""The pool sample's caustic as an animation: the bake beside a photon histogram at equal time.

    .venv/bin/python tools/pool_animation.py [--frames 1-48] [--rays 384] [--size 256]
        [--work DIR] [--out docs/pool]

1. Bakes the frames with the command line's frame range, as a render farm would:
   ``python -m caustic_addon caustics sample_blends/caustics_water.blend --frames 1-48
   --out WORK/pool.####.exr --rays R --size S --json`` (one process, its seconds from the report).
2. For each frame, the photon histogram an artist's light tracer computes (plain random photons
   through the same water, ``caustic_addon.bench.photons.PhotonHistogram`` on the reference's
   tracer), with as many photons as fit in the bake's seconds per frame (calibrated on the
   first frame; the Embree scene's build is not counted, which favours the photons).
3. Writes ``OUT/pool.gif`` (bake | photons, one tone scale for every frame, 24 fps, looping;
   written by Pillow, which matplotlib brings), ``OUT/pool_frame1.png`` and ``OUT/README.md``
   (times, and each sequence's flicker: the mean change from one frame to the next against
   the bake's, and the photons' noise against the bake per frame).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import numpy as np  # noqa: E402

SAMPLE = os.path.join(ROOT, "sample_blends", "caustics_water.blend")


def bake_frames(frames: str, rays: int, size: int, work: str) -> tuple[list[np.ndarray], float, dict]:
    """The frame range through the command line; (images, seconds per frame, its JSON report)."""
    from caustic_addon.blender import imageio

    pattern = os.path.join(work, "pool.####.exr")
    cmd = [sys.executable, "-m", "caustic_addon", "caustics", SAMPLE, "--frames", frames]
    cmd += ["--out", pattern, "--rays", str(rays), "--size", str(size), "--overwrite", "--json"]
    env = dict(os.environ, PYTHONPATH=ROOT)
    run = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=env, check=False)
    if run.returncode != 0:
        raise SystemExit(f"the frame bake failed: {run.stderr.strip()}")
    report = json.loads(run.stdout.strip().splitlines()[-1])
    images = [imageio.stack(imageio.read_exr(p), ("R", "G", "B"))[..., 1] for p in report["files"]]
    return images, report["seconds"] / len(images), report


def photon_frames(frames: list[int], size: int, seconds: float, log=print) -> tuple[list[np.ndarray], int]:
    """Each frame's plain photon histogram with the photons that fit in ``seconds``."""
    import bpy

    from caustic_addon import cli
    from caustic_addon.bench.photons import PhotonHistogram
    from caustic_addon.blender import caustic_bake, extract, files

    cli.ensure_registered()
    files.open_scene(SAMPLE)
    ctx = bpy.context
    out, m = [], None
    for f in frames:
        ctx.scene.frame_set(f)
        roles = caustic_bake.resolve_roles(ctx, ctx.scene.caustic)
        cs = extract.scene_from_objects(
            roles.glass, roles.light, roles.receiver, ctx.evaluated_depsgraph_get()
        )
        caustic_bake.apply_overrides(cs, caustic_bake.effective_settings(ctx.scene.caustic))
        hist = PhotonHistogram(cs, size)
        if m is None:  # calibrate: time grows with photons (m^2)
            _img, t = hist.run(256, seed=10_000)
            m = max(64, int(256 * np.sqrt(seconds / t)))
            _img, t = hist.run(m, seed=10_001)
            m = max(64, int(m * np.sqrt(seconds / t)))
            log(f"photons: {m}^2 per frame to match {seconds:.1f} s")
        img, t = hist.run(m, seed=f)
        out.append(np.asarray(img, np.float64))
        log(f"  frame {f}: photons {t:.1f} s")
    return out, m


def flicker(seq: list[np.ndarray], against: list[np.ndarray] | None = None) -> float:
    """Mean |frame k+1 - frame k| over the mean irradiance; with ``against``, of the difference
    to that sequence (the part of the change that is not the water's)."""
    a = seq if against is None else [s - t for s, t in zip(seq, against, strict=True)]
    mean = float(np.mean([s.mean() for s in seq]))
    return float(np.mean([np.abs(a[k + 1] - a[k]).mean() for k in range(len(a) - 1)]) / mean)


def write_gif(path: str, bake: list, photons: list, captions: tuple[str, str], panel: int = 192) -> None:
    """bake | photons per frame, one tone scale (the bake's 99.5th percentile over all frames)."""
    from PIL import Image, ImageDraw

    white = float(np.percentile(np.stack(bake), 99.5))
    frames = []
    for k, (b, p) in enumerate(zip(bake, photons, strict=True)):
        panels = []
        for img in (b, p):
            v = np.clip(img / white, 0.0, 1.0) ** (1 / 2.2)  # display gamma
            im = Image.fromarray((255 * v[::-1]).astype(np.uint8), "L")  # v = 1 at the top
            panels.append(im.resize((panel, panel), Image.BILINEAR))
        canvas = Image.new("L", (2 * panel + 6, panel + 20), 0)
        for i, im in enumerate(panels):
            canvas.paste(im, (i * (panel + 6), 20))
        draw = ImageDraw.Draw(canvas)
        for i, text in enumerate(captions):
            draw.text((i * (panel + 6) + 4, 4), f"{text}  f{k + 1}", fill=255)
        frames.append(canvas.convert("P", palette=Image.ADAPTIVE, colors=32))
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=42, loop=0, optimize=True)


def main(argv=None):
    from caustic_addon.blender import caustic_bake

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", default="1-48")
    p.add_argument("--rays", type=int, default=384)
    p.add_argument("--size", type=int, default=256)
    p.add_argument("--work", default=os.path.join(ROOT, "build", "pool_frames"))
    p.add_argument("--out", default=os.path.join(ROOT, "docs", "pool"))
    args = p.parse_args(argv)
    os.makedirs(args.work, exist_ok=True)
    os.makedirs(args.out, exist_ok=True)
    frames = caustic_bake.parse_frames(args.frames)
    t0 = time.perf_counter()
    bake, per_frame, report = bake_frames(args.frames, args.rays, args.size, args.work)
    print(f"bake: {len(bake)} frames, {per_frame:.1f} s each ({report['backend']})", flush=True)
    photons, m = photon_frames(frames, args.size, per_frame)
    noise = [float(np.abs(p - b).sum() / b.sum()) for p, b in zip(photons, bake, strict=True)]
    rows = {
        "frames": args.frames,
        "rays": args.rays,
        "size": args.size,
        "backend": report["backend"],
        "bake_s_per_frame": round(per_frame, 2),
        "bake_s_total": round(report["seconds"], 1),
        "photons_per_frame": m * m,
        "photon_l1_vs_bake_median": round(float(np.median(noise)), 4),
        "flicker_bake": round(flicker(bake), 4),
        "flicker_photons": round(flicker(photons), 4),
        "flicker_photons_beyond_bake": round(flicker(photons, bake), 4),
        "seconds": round(time.perf_counter() - t0, 1),
    }
    print(json.dumps(rows), flush=True)
    captions = (f"bake {args.rays}^2 rays, {per_frame:.1f} s", f"photons {m * m / 1e6:.1f}M, same time")
    write_gif(os.path.join(args.out, "pool.gif"), bake, photons, captions)
    write_still(os.path.join(args.out, "pool_frame1.png"), bake[0], photons[0], captions)
    write_readme(os.path.join(args.out, "README.md"), rows)
    with open(os.path.join(args.out, "pool.json"), "w") as fh:
        json.dump(rows, fh, indent=1)
    return rows


def write_still(path, bake, photons, captions) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    white = float(np.percentile(bake, 99.5))
    fig, ax = plt.subplots(1, 2, figsize=(10, 5.2))
    for a, img, text in zip(ax, (bake, photons), captions, strict=True):
        a.imshow(np.clip(img / white, 0, 1)[::-1] ** (1 / 2.2), cmap="gray", vmin=0, vmax=1)
        a.set_title(f"{text} (frame 1)")
        a.set_xticks([])
        a.set_yticks([])
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def write_readme(path, r) -> None:
    lines = [
        "# The pool's caustic, frame by frame: the bake beside photons at equal time",
        "",
        "Made by `tools/pool_animation.py` from `sample_blends/caustics_water.blend` (ten ripples "
        "of 8–28 cm, the floor 1.5 m down, a sun 9° off vertical; frames "
        f"{r['frames']} at 24 fps). The bake is the command line's frame range "
        f"(`caustics caustics_water.blend --frames {r['frames']} --rays {r['rays']} --size {r['size']}`, "
        f"backend {', '.join(r['backend'])}; llvmpipe on 2 shared cores, no GPU); the photons are "
        "plain random photons through the same water (the reference tracer, binned per texel), "
        "as many as fit in the bake's time per frame.",
        "",
        "![bake | photons at equal time](pool.gif)",
        "",
        "| | bake | photons |",
        "|---|---|---|",
        f"| seconds per frame | {r['bake_s_per_frame']:.1f} | {r['bake_s_per_frame']:.1f} (calibrated) |",
        f"| rays / photons per frame | {r['rays']}² | {r['photons_per_frame'] / 1e6:.2f}M |",
        f"| change frame to frame (mean, / mean irradiance) | {100 * r['flicker_bake']:.1f}% | "
        f"{100 * r['flicker_photons']:.1f}% |",
        f"| L1 against the bake, median frame | – | {100 * r['photon_l1_vs_bake_median']:.1f}% |",
        "",
        "The bake's frame-to-frame change is the water's own motion; the photons' is that plus their "
        f"noise, which changes every frame (the flicker): {100 * r['flicker_photons_beyond_bake']:.1f}% "
        "of the mean irradiance per frame beyond the bake's.",
        "",
    ]
    with open(path, "w") as fh:
        fh.write("\n".join(lines))


if __name__ == "__main__":
    main()

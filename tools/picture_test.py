"""The picture test: each caustic sample's baked texture against the independent photon tracer.

    .venv/bin/python tools/picture_test.py [SAMPLE.blend ...] [--rays 512] [--size 256]
        [--photons M] [--target 0.01] [--budget 240] [--out docs/pictures]

Each sample is baked as the command line bakes it (``caustics SAMPLE --rays 512 --size 256``: the
scene's roles and settings through :func:`caustic_addon.blender.caustic_bake.compute`, the
``auto`` backend unless the scene names another) and traced by ``tests/caustic_reference.py``
(written apart from the bake: its own light model, Embree scene and optics) as two independent
halves of M x M stratified photons, M doubling from ``--photons`` until the reference's noise
(the halves' difference) is under ``--target`` or ``--budget`` seconds are spent.

Writes ``OUT/<sample>.png`` (bake | reference | bake - reference, the first two on one tone
scale, the difference in W/m^2 on a diverging scale) and ``OUT/README.md`` (the table: L1 per
channel, the reference's noise, photons and seconds, the bake's seconds and backend). A bake at
the reference's noise floor has L1 about the noise (its own error is then below what the
reference can see); a larger L1 is a difference in the light, which the picture locates.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import numpy as np  # noqa: E402


def sample_files() -> list[str]:
    """Every caustic sample in sample_blends/ (caustics_*.blend), sorted."""
    return sorted(glob.glob(os.path.join(ROOT, "sample_blends", "caustics_*.blend")))


def load(path: str, rays: int, size: int):
    """Open a sample; its extracted scene (the scene's settings applied), roles and settings."""
    import bpy

    from caustic_addon import cli
    from caustic_addon.blender import caustic_bake, extract, files

    cli.ensure_registered()
    files.open_scene(path)
    ctx = bpy.context
    settings = ctx.scene.caustic
    roles = caustic_bake.resolve_roles(ctx, settings)
    eff = caustic_bake.effective_settings(settings)
    eff.rays, eff.size = rays, size
    cs = extract.scene_from_objects(
        roles.glass, roles.lights or roles.light, roles.receiver, ctx.evaluated_depsgraph_get()
    )
    caustic_bake.apply_overrides(cs, eff)
    return ctx, cs, roles, eff


def bake(ctx, roles, eff):
    """The texture the command line writes (energy scale and margin included) and its seconds."""
    from caustic_addon.blender import caustic_bake

    t0 = time.perf_counter()
    result, img = caustic_bake.compute(ctx, roles, eff)
    return result, np.asarray(img, np.float64), time.perf_counter() - t0


def reference(cs, size, m0, target, budget, log=print):
    """The photon reference (mean of two halves), its noise per channel, photons and seconds."""
    from caustic_addon.bench.photons import load_reference_module

    cr = load_reference_module()
    ref = cr.Reference(cs, size)
    t0 = time.perf_counter()
    m = m0
    while True:
        t1 = time.perf_counter()
        img, noise = ref.pair(m)
        spent = time.perf_counter() - t0
        worst = max(noise.values())
        log(f"    reference 2 x {m}^2 photons: noise {100 * worst:.2f}% ({time.perf_counter() - t1:.0f} s)")
        # the next doubling costs ~4x this one: go on only where that fits the budget
        if worst <= target or spent + 4 * (time.perf_counter() - t1) > budget:
            return img.images[0], noise, 2 * m * m, spent
        m *= 2


def rel_l1(a, b) -> float:
    return float(np.abs(a - b).sum() / max(np.abs(b).sum(), 1e-300))


def box5(img):
    """Each texel's 5 x 5 mean (edges clamped): the reference's photon noise drops ~5x in it,
    a difference in the light (an edge, a focus, a missing path) stays."""
    from numpy.lib.stride_tricks import sliding_window_view

    pad = np.pad(img, ((2, 2), (2, 2)) + ((0, 0),) * (img.ndim - 2), mode="edge")
    return sliding_window_view(pad, (5, 5), axis=(0, 1)).mean(axis=(-2, -1))


def figure(path, name, bake_img, ref_img, l1, noise, caption):
    """bake | reference | difference, one row; v = 1 at the top as in Blender's image editor."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from caustic_addon.blender.imageio import tone_map

    lum = ref_img.max(axis=2)
    lit = lum[lum > 0]
    white = float(np.percentile(lit, 99.5)) if lit.size else 1.0
    diff = (bake_img - ref_img).mean(axis=2)
    span = float(np.percentile(np.abs(diff), 99.9)) or white
    fig, ax = plt.subplots(1, 3, figsize=(13.5, 4.9))
    ax[0].imshow(tone_map(bake_img, white)[::-1], interpolation="nearest")
    ax[0].set_title(f"bake: {caption}")
    ax[1].imshow(tone_map(ref_img, white)[::-1], interpolation="nearest")
    ax[1].set_title(f"photon reference (noise {100 * max(noise.values()):.1f}%)")
    im = ax[2].imshow(diff[::-1], cmap="RdBu_r", vmin=-span, vmax=span, interpolation="nearest")
    ax[2].set_title(f"bake - reference (L1 {100 * l1:.1f}%)")
    fig.colorbar(im, ax=ax[2], fraction=0.046, pad=0.03, label="W/m² (mean of R, G, B)")
    for a in ax:
        a.set_xticks([])
        a.set_yticks([])
    fig.suptitle(name)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("samples", nargs="*", help="sample .blend files (default: sample_blends/caustics_*.blend)")
    p.add_argument("--rays", type=int, default=512)
    p.add_argument("--size", type=int, default=256)
    p.add_argument("--photons", type=int, default=1024, help="photons per axis per half to start with")
    p.add_argument("--target", type=float, default=0.01, help="reference noise to stop at")
    p.add_argument("--budget", type=float, default=240.0, help="seconds per reference at most")
    p.add_argument("--out", default=os.path.join(ROOT, "docs", "pictures"))
    p.add_argument("--npz", action="store_true", help="also keep OUT/<sample>.npz (bake, reference)")
    args = p.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    rows = []
    for path in args.samples or sample_files():
        name = os.path.splitext(os.path.basename(path))[0]
        print(f"{name}:", flush=True)
        ctx, cs, roles, eff = load(path, args.rays, args.size)
        result, img, bake_s = bake(ctx, roles, eff)
        ref, noise, photons, ref_s = reference(cs, args.size, args.photons, args.target, args.budget)
        # the margin (dilation into texels outside the UV islands) is not light: compare where
        # the receiver has surface
        area = (result.extra or {}).get("texel_area")
        if area is not None:
            img = np.where((np.asarray(area) > 0)[..., None], img, 0.0)
        l1 = [rel_l1(img[..., c], ref[..., c]) for c in range(3)]
        l1_all = rel_l1(img, ref)
        l1_box = rel_l1(box5(img), box5(ref))
        caption = f"{result.backend}, {args.rays}² rays, {bake_s:.1f} s"
        figure(os.path.join(args.out, f"{name}.png"), name, img, ref, l1_all, noise, caption)
        if args.npz:
            np.savez_compressed(os.path.join(args.out, f"{name}.npz"), bake=img, ref=ref)
        row = {
            "sample": name,
            "backend": result.backend,
            "note": (result.extra or {}).get("note"),
            "bake_s": round(bake_s, 2),
            "l1": [round(x, 5) for x in l1],
            "l1_rgb": round(l1_all, 5),
            "l1_box5": round(l1_box, 5),
            "ref_noise": [round(noise[c], 5) for c in range(3)],
            "ref_photons": photons,
            "ref_s": round(ref_s, 1),
            "flux_ratio": round(float(img.sum() / max(ref.sum(), 1e-300)), 5),
        }
        print("   ", json.dumps(row), flush=True)
        rows.append(row)
    write_table(os.path.join(args.out, "README.md"), rows, args)
    return rows


def write_table(path, rows, args):
    lines = [
        "# The picture test: each caustic sample's bake against the photon tracer",
        "",
        f"Made by `tools/picture_test.py` ({args.rays}² rays into {args.size}² texels, as "
        f"`caustics SAMPLE --rays {args.rays} --size {args.size}` bakes it; the reference is "
        "`tests/caustic_reference.py`, two independent halves of stratified photons). L1 = "
        "Σ|bake − reference| / Σ reference over the receiver, per channel; the reference's own noise "
        "(from its two halves) is a floor under it: a bake at that floor has L1 ≈ noise. "
        "L1 at 5×5 compares each texel's 5×5 mean: the photon noise falls ~5× there while a "
        "difference in the light (a shifted edge, a dimmer focus, a missing path) stays, so it "
        "tells the bake's own error from the reference's noise. Flux = Σ bake / Σ reference.",
        "",
        "| sample | backend | bake | L1 R / G / B | reference noise | L1 at 5×5 | reference | flux |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        l1 = " / ".join(f"{100 * x:.2f}%" for x in r["l1"])
        lines.append(
            f"| {r['sample']} | {r['backend']} | {r['bake_s']:.1f} s | {l1} | "
            f"{100 * max(r['ref_noise']):.2f}% | {100 * r['l1_box5']:.2f}% | "
            f"{r['ref_photons'] / 1e6:.0f}M photons, {r['ref_s']:.0f} s | "
            f"{r['flux_ratio']:.4f} |"
        )
    lines.append("")
    for r in rows:
        lines.append(f"![{r['sample']}]({r['sample']}.png)")
        lines.append("")
    with open(path, "w") as fh:
        fh.write("\n".join(lines))


if __name__ == "__main__":
    main()

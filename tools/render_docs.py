"""The README's pictures: each caustic sample rendered three ways with its own camera.

    .venv/bin/python tools/render_docs.py [SAMPLE.blend ...] [--samples 8] [--res 960x540]
        [--rays 512] [--size 256] [--photons 2048] [--out docs/renders]

For each sample (default: every ``sample_blends/caustics_*.blend``), with one camera and one
Cycles setting (CPU, ``--samples`` per pixel and OpenImageDenoise, a dim grey world, the exposure set
from a tiny linear render of the baked scene: its bright end, the world left out, a light grey):

1. **Cycles without caustics**: the file as an artist opens it; Cycles' refractive and reflective
   caustics are off (its default for glass lit by a small light: they would be fireflies), so
   the glass casts a dark shadow.
2. **Cycles with the baked caustic**: ``caustic_bake.bake`` (what *Bake Caustics* runs) at
   ``--rays`` into ``--size`` texels, the texture added to the receiver's material; same render.
3. **Reference**: the independent photon tracer's texture (``tests/caustic_reference.py``, two
   halves of ``--photons``² photons) put in place of the bake's, the same render: what the
   caustic converges to. A Cycles render cannot converge on these scenes (a point or small light
   seen through glass is a caustic path Cycles samples only by chance).

Under each picture: its cost (the render's seconds; for 2 and 3 also the bake's or the photon
trace's). Writes ``OUT/<sample>_{plain,baked,reference}.png``, ``OUT/renders.json`` and
``OUT/README.md`` (the pictures and their costs).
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


def setup_render(scene, samples: int, res: tuple[int, int]) -> None:
    import bpy

    world = bpy.data.worlds.new("Docs Grey")
    world.use_nodes = True
    bg = world.node_tree.nodes["Background"]
    bg.inputs["Color"].default_value = (0.5, 0.5, 0.5, 1.0)
    bg.inputs["Strength"].default_value = 0.3
    scene.world = world
    scene.render.engine = "CYCLES"
    c = scene.cycles
    c.device = "CPU"
    c.samples = samples
    c.use_adaptive_sampling = True
    c.use_denoising = True
    c.denoiser = "OPENIMAGEDENOISE"
    # Cycles' own caustics off: they are the noise this add-on replaces (and the baked texture
    # must not be counted twice)
    c.caustics_refractive = False
    c.caustics_reflective = False
    c.max_bounces, c.transmission_bounces, c.glossy_bounces = 12, 12, 4
    scene.render.resolution_x, scene.render.resolution_y = res
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"


def auto_exposure(scene, work: str, target: float = 0.8) -> float:
    """Expose for what the picture shows: a tiny linear (EXR) render of the baked scene with the
    world transparent, the 90th percentile of the scene's own pixels' luminance (the world left
    out: the lit receiver, mostly) mapped to ``target``; the same exposure for all three
    pictures, AgX rolling off the caustic's peaks."""
    from caustic_addon.blender import imageio

    r, c = scene.render, scene.cycles
    keep = (
        r.resolution_percentage,
        c.samples,
        r.image_settings.file_format,
        c.use_denoising,
        r.film_transparent,
    )
    r.resolution_percentage, c.samples, c.use_denoising, r.film_transparent = 10, 4, False, True
    r.image_settings.file_format = "OPEN_EXR"
    r.image_settings.color_mode = "RGBA"
    path = os.path.join(work, "exposure.exr")
    render(scene, path)
    ch = imageio.read_exr(path)
    lum = 0.2126 * ch["R"] + 0.7152 * ch["G"] + 0.0722 * ch["B"]
    own = lum[ch["A"] > 0.5] if "A" in ch and (ch["A"] > 0.5).any() else lum
    (
        r.resolution_percentage,
        c.samples,
        r.image_settings.file_format,
        c.use_denoising,
        r.film_transparent,
    ) = keep
    r.image_settings.color_mode = "RGB"
    scene.view_settings.exposure = float(np.log2(target / max(float(np.percentile(own, 90)), 1e-6)))
    return scene.view_settings.exposure


def render(scene, path: str) -> float:
    import bpy

    scene.render.filepath = path
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    return time.perf_counter() - t0


def reference_texture(cs, eff, photons: int):
    """The photon tracer's texture of the receiver (mean of two halves), its noise and seconds."""
    from caustic_addon.bench.photons import load_reference_module
    from caustic_addon.blender import caustic_bake

    caustic_bake.apply_overrides(cs, eff)
    cr = load_reference_module()
    t0 = time.perf_counter()
    ref = cr.Reference(cs, eff.size)
    img, noise = ref.pair(photons)
    return (
        img.images[0].astype(np.float32) * np.float32(eff.energy_scale),
        max(noise.values()),
        time.perf_counter() - t0,
    )


def frame_camera(context, cs, texture, lit: float = 0.1, margin: float = 0.12) -> None:
    """Move the scene's camera (keeping its direction) so that the glass and the lit part of
    the caustic fill the 16:9 frame: the samples' cameras were set for 4:3 thumbnails."""
    from mathutils import Vector

    rc = cs.receiver
    k = 8
    w = np.array([(i / k, j / k, 1 - (i + j) / k) for i in range(k + 1) for j in range(k + 1 - i)])
    pts = np.einsum("sk,mkd->msd", w, rc.vertices[rc.faces]).reshape(-1, 3)
    uv = np.einsum("sk,mkd->msd", w, rc.uv).reshape(-1, 2)
    lum = np.asarray(texture).max(axis=-1)
    n = lum.shape[0]
    ij = np.clip((uv * n).astype(int), 0, n - 1)
    # "lit": against the bright end of the lit texels, not the focus's peak (hundreds of times
    # the caustic's mean irradiance under a ball)
    on = lum[lum > 0]
    bright = float(np.percentile(on, 90)) if on.size else 0.0
    shown = pts[lum[ij[:, 1], ij[:, 0]] > lit * bright]  # row 0 = v = 0
    glass = np.concatenate([g.vertices for g in cs.glasses])
    coords = np.concatenate([shown, glass.min(0)[None], glass.max(0)[None], glass])
    cam = context.scene.camera
    loc, _scale = cam.camera_fit_coords(context.evaluated_depsgraph_get(), coords.ravel().tolist())
    loc = Vector(loc)
    centre = Vector(coords.mean(axis=0).tolist())
    cam.location = loc + (loc - centre) * margin
    context.view_layer.update()


def caption(path: str, text: str) -> None:
    """Write ``text`` in a dark strip under the picture (Pillow, which matplotlib brings)."""
    from PIL import Image, ImageDraw, ImageFont

    im = Image.open(path).convert("RGB")
    strip = 34
    out = Image.new("RGB", (im.width, im.height + strip), (20, 20, 20))
    out.paste(im, (0, 0))
    draw = ImageDraw.Draw(out)
    try:
        font = ImageFont.load_default(size=20)
    except TypeError:  # Pillow < 10.1
        font = ImageFont.load_default()
    draw.text((10, im.height + 6), text, fill=(235, 235, 235), font=font)
    out.save(path, optimize=True)


def one(path: str, args) -> dict:
    import bpy

    from caustic_addon import cli
    from caustic_addon.blender import caustic_bake, extract, files, imageio

    name = os.path.splitext(os.path.basename(path))[0]
    cli.ensure_registered()
    files.open_scene(path)
    ctx = bpy.context
    scene = ctx.scene
    setup_render(scene, args.samples, args.res)
    out = {}
    # the bake first: the camera is framed on the glass and the light it casts
    info = caustic_bake.bake(ctx, scene.caustic, rays=args.rays, size=args.size)
    out["bake_s"] = info.seconds
    out["backend"] = str(info.result.backend)
    roles = caustic_bake.resolve_roles(ctx, scene.caustic)
    eff = caustic_bake.effective_settings(scene.caustic)
    eff.rays, eff.size = args.rays, args.size
    cs = extract.scene_from_objects(
        roles.glass, roles.lights or roles.light, roles.receiver, ctx.evaluated_depsgraph_get()
    )
    baked = imageio.blender_image_pixels(info.image)[..., :3]
    frame_camera(ctx, cs, baked)
    out["exposure"] = auto_exposure(scene, args.out)
    p = os.path.join(args.out, f"{name}_baked.png")
    out["baked_s"] = render(scene, p)
    cost = f"{out['bake_s']:.0f} s bake + {out['baked_s']:.0f} s render"
    caption(p, f"+ baked caustic ({args.rays}x{args.rays} rays): {cost}")
    ref, noise, ref_s = reference_texture(cs, eff, args.photons)
    caustic_bake.store_result(roles, eff, ref, None)
    out["ref_s"], out["ref_noise"] = ref_s, noise
    p = os.path.join(args.out, f"{name}_reference.png")
    out["reference_s"] = render(scene, p)
    photons = 2 * args.photons**2 / 1e6
    caption(
        p,
        f"reference: {photons:.3g}M photons ({100 * noise:.1f}% noise) "
        f"{ref_s:.0f} s + {out['reference_s']:.0f} s render",
    )
    caustic_bake.remove_bake(roles.receiver)  # back to the file as the artist opened it
    p = os.path.join(args.out, f"{name}_plain.png")
    out["plain_s"] = render(scene, p)
    caption(p, f"Cycles, caustics off: {out['plain_s']:.0f} s render")
    out = {k: round(v, 4) if isinstance(v, float) else v for k, v in out.items()}
    print(name, json.dumps(out), flush=True)
    return {"sample": name, **out}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("samples_", nargs="*", metavar="SAMPLE.blend")
    p.add_argument("--samples", type=int, default=8, help="Cycles samples per pixel (denoised)")
    p.add_argument("--res", default="960x540")
    p.add_argument("--rays", type=int, default=512)
    p.add_argument("--size", type=int, default=256)
    p.add_argument("--photons", type=int, default=2048, help="photons per axis per half")
    p.add_argument("--out", default=os.path.join(ROOT, "docs", "renders"))
    args = p.parse_args(argv)
    args.res = tuple(int(x) for x in args.res.lower().split("x"))
    os.makedirs(args.out, exist_ok=True)
    paths = args.samples_ or sorted(glob.glob(os.path.join(ROOT, "sample_blends", "caustics_*.blend")))
    meta = {k: getattr(args, k) for k in ("samples", "res", "rays", "size", "photons")}
    jpath = os.path.join(args.out, "renders.json")
    rows = []
    for path in paths:
        rows.append(one(path, args))
        old = {}
        if os.path.exists(jpath):  # keep the other samples' rows: one sample can be redone alone
            with open(jpath) as fh:
                old = {r["sample"]: r for r in json.load(fh).get("rows", [])}
        old.update({r["sample"]: r for r in rows})
        with open(jpath, "w") as fh:
            json.dump({**meta, "rows": sorted(old.values(), key=lambda r: r["sample"])}, fh, indent=1)
        write_readme(os.path.join(args.out, "README.md"), jpath)
    exr = os.path.join(args.out, "exposure.exr")
    if os.path.exists(exr):
        os.remove(exr)
    return rows


NAMES = {
    "caustics_sphere": "glass ball",
    "caustics_ring": "polished ring",
    "caustics_water": "pool",
    "caustics_wine_glass": "wine glass",
    "caustics_glass_of_water": "glass of water",
    "caustics_dispersion": "dispersive ball",
    "caustics_studio": "studio (disk area light)",
}


def write_readme(path: str, jpath: str) -> None:
    """The pictures, three to a row, and what each cost (from renders.json)."""
    with open(jpath) as fh:
        data = json.load(fh)
    w, h = data["res"]
    lines = [
        "# Each caustic sample three ways: Cycles alone, with the baked caustic, with the converged one",
        "",
        f"Made by `tools/render_docs.py`: {w}×{h}, Cycles on the CPU (2 shared cores), {data['samples']} "
        "samples per pixel and OpenImageDenoise, Cycles' own caustics off; the bake at "
        f"{data['rays']}² rays into {data['size']}² texels (llvmpipe: no GPU); the reference is the "
        f"photon tracer's texture (2 × {data['photons']}² photons) in place of the bake's, rendered the "
        "same way. Seconds as measured here, while other jobs shared the machine.",
        "",
        "| sample | Cycles, caustics off | + baked caustic | + reference caustic |",
        "|---|---|---|---|",
    ]
    for r in data["rows"]:
        name = NAMES.get(r["sample"], r["sample"])
        lines.append(
            f"| {name} | {r['plain_s']:.0f} s render | {r['bake_s']:.0f} s bake + {r['baked_s']:.0f} s "
            f"render | {r['ref_s']:.0f} s photons ({100 * r['ref_noise']:.1f}% noise) + "
            f"{r['reference_s']:.0f} s render |"
        )
    lines.append("")
    for r in data["rows"]:
        s = r["sample"]
        lines.append(f"**{NAMES.get(s, s)}**")
        lines.append("")
        for kind, alt in (
            ("plain", "without caustics"),
            ("baked", "with the baked caustic"),
            ("reference", "with the reference"),
        ):
            lines.append(f'<img src="{s}_{kind}.png" width="32%" alt="{s} {alt}">')
        lines.append("")
    with open(path, "w") as fh:
        fh.write("\n".join(lines))


if __name__ == "__main__":
    main()

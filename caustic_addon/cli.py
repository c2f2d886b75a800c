"""Command line: the same bakes as the operators, headless through the ``bpy`` module.

    python -m caustic_addon                      bake the bundled sample, write out/ (the main job)
    python -m caustic_addon curvature [SCENE.blend] --object NAME --space mesh [--save OUT.blend] [--json]
    python -m caustic_addon curvature [SCENE.blend] --object NAME --space uv --size N --out FILE.exr
                            [--margin N] [--backend auto|blender|moderngl] [--generate-uv]
                            [--radius R] [--outputs H,K,k1,k2,d1,d2]
                            [--source NAME [--extrusion X] [--max-ray-distance X] [--cage NAME]]
                            [--png-radius R | --png-range C] [--png-bits 8|16]
                            [--png-maps curvature,convexity,concavity] [--save OUT.blend] [--json]
    python -m caustic_addon caustics [SCENE.blend] [--glass NAME[,NAME...]] [--light NAME]
                            [--receiver NAME[,NAME...]]
                            [--rays N] [--size N] [--backend auto|blender|moderngl|numpy] [--ior N]
                            [--absorption KA[,KA,KA]] [--dispersion|--no-dispersion] [--abbe V]
                            [--epsilon E] [--energy-scale S] [--margin N]
                            [--out FILE.exr] [--png FILE.png] [--save OUT.blend] [--json]
    python -m caustic_addon caustics SCENE.blend --frames A-B --out DIR/NAME.####.exr [--overwrite] ...
    python -m caustic_addon bench ...            benchmarks (caustic_addon.bench)

``bpy`` is imported only by the subcommands that need it. Errors print one line on stderr and exit
with status 1 (bad input) or 2 (bad usage); a successful bake writes nothing on stderr.

``caustics`` bakes what *Bake Caustics* bakes (``blender.caustic_bake.bake``): the roles and settings
saved in the scene (its Caustics panel), each flag replacing one of them; ``--json`` reports the
settings used. ``--frames`` bakes a frame range into an EXR sequence (``#`` runs in ``--out`` become
the zero-padded frame number, as in Blender's output paths), each file written atomically; frames
whose file exists are skipped (a rerun resumes; ``--overwrite`` bakes them again), so separate
processes can bake disjoint chunks of one sequence (a render farm, see contrib/flamenco/).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from .blender.files import FileError, open_scene, save


class CliError(FileError):
    """A one-line message for stderr; the command exits with ``code``."""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m caustic_addon",
        description="Image-space caustics and curvatures. No command: bake the bundled sample into out/.",
    )
    sub = p.add_subparsers(dest="command")
    c = sub.add_parser(
        "curvature",
        help="bake mean and Gaussian curvature into point attributes (mesh) or float images (uv)",
    )
    c.add_argument("scene", nargs="?", help=".blend file (default: the bundled sample)")
    c.add_argument("--object", dest="object_name", help="mesh object name (default: the active object)")
    c.add_argument("--space", choices=("mesh", "uv"), default="mesh", help="where curvature is estimated")
    c.add_argument("--no-modifiers", action="store_true", help="measure the base mesh, not the evaluated one")
    c.add_argument("--save", metavar="OUT.blend", help="save the scene with the attributes to this file")
    c.add_argument("--json", action="store_true", help="print one JSON object as the last line of stdout")
    c.add_argument(
        "--radius",
        type=_non_negative_float,
        help="curvature at this scale (scene units): normals averaged over about this radius first, "
        "so scan noise narrower than it goes (default 0: the mesh as it is)",
    )
    uv = c.add_argument_group("--space uv", "bake H, K and coverage into the active UV map on the GPU")
    uv.add_argument("--size", type=_positive_int, help="texture is N x N texels (default 1024)")
    uv.add_argument("--margin", type=_non_negative_int, help="bake margin in pixels (default 16)")
    uv.add_argument("--out", metavar="FILE.exr", help="write an EXR with channels H, K, A (row 0 = v = 1)")
    uv.add_argument("--backend", choices=("auto", "blender", "moderngl"), help="GPU host (default auto)")
    uv.add_argument(
        "--generate-uv", action="store_true", help="a mesh without a UV map gets one (Smart UV Project)"
    )
    uv.add_argument("--outputs", type=_outputs, help="EXR channels besides H, K, A: any of k1,k2,d1,d2")
    uv.add_argument(
        "--source", metavar="NAME", help="selected to active: bake this (high-poly) mesh's curvature"
    )
    uv.add_argument("--extrusion", type=_non_negative_float, help="rays start this far out along the normal")
    uv.add_argument("--max-ray-distance", type=_non_negative_float, help="longest ray (0: no limit)")
    uv.add_argument("--cage", metavar="NAME", help="rays start on this copy of the object instead")
    maps = uv.add_mutually_exclusive_group()
    maps.add_argument(
        "--png-radius",
        type=_positive_float,
        help="also write 0-1 PNG maps next to --out (0.5 flat), 1 at the H of a sphere of this radius",
    )
    maps.add_argument("--png-range", type=_positive_float, help="the same, the range as a curvature H [1/m]")
    uv.add_argument("--png-bits", type=int, choices=(8, 16), help="PNG maps' depth (default 16)")
    uv.add_argument("--png-maps", type=_png_maps, help="which maps: curvature,convexity,concavity")
    k = sub.add_parser("caustics", help="bake the caustic a light casts through glass onto a receiver's UVs")
    k.add_argument("scene", nargs="?", help=".blend file (default: the bundled glass-sphere sample)")
    roles = k.add_argument_group("roles", "default: the scene's Caustics panel fields, else the selection")
    roles.add_argument("--glass", help="glass mesh object name(s), comma-separated")
    roles.add_argument("--light", help="light object (point, spot, sun or area)")
    roles.add_argument(
        "--receiver",
        help="mesh with a UV map to bake into; several, comma-separated, bake at once (one EXR each: "
        "--out OUT.exr writes OUT_<receiver>.exr)",
    )
    s = k.add_argument_group("settings", "default: the scene's caustic settings (the Caustics panel)")
    s.add_argument("--rays", type=_positive_int, help="ray grid is N x N")
    s.add_argument("--size", type=_positive_int, help="texture is N x N texels")
    s.add_argument("--backend", choices=("auto", "blender", "moderngl", "numpy"))
    s.add_argument("--ior", type=_positive_float, help="one IOR for all (non-mirror) glass")
    s.add_argument("--absorption", type=_absorption, metavar="KA[,KA,KA]", help="Ka [1/m], one or R,G,B")
    s.add_argument("--dispersion", action=argparse.BooleanOptionalAction, help="R, G, B with their own IOR")
    s.add_argument("--abbe", type=_positive_float, help="Abbe number of the dispersion")
    s.add_argument("--epsilon", type=_non_negative_float, help="eq. 10's regulariser")
    s.add_argument("--energy-scale", type=_non_negative_float, help="multiplies the baked irradiance")
    s.add_argument("--margin", type=_non_negative_int, help="bake margin in texels")
    s.add_argument(
        "--light-samples",
        type=_non_negative_int,
        help="samples per axis over a light with size (0: as the blur needs)",
    )
    o = k.add_argument_group("outputs")
    o.add_argument(
        "--out",
        metavar="FILE.exr",
        help="write the irradiance [W/m^2] as a float EXR (R, G, B); with --frames a pattern NAME.####.exr",
    )
    o.add_argument("--frames", metavar="A-B", help="bake these frames (1-48, or 1-3,10) into an EXR sequence")
    o.add_argument("--overwrite", action="store_true", help="with --frames: bake frames whose file exists")
    o.add_argument("--png", metavar="FILE.png", help="write a tone-mapped preview")
    o.add_argument(
        "--save", metavar="OUT.blend", help="save the scene with the baked image (packed, or the --out EXR)"
    )
    o.add_argument("--json", action="store_true", help="print one JSON object as the last line of stdout")
    d = sub.add_parser("demo", help="the main job (also what runs with no command)")
    d.add_argument("--out", default="out", help="output folder (default: out)")
    sub.add_parser("bench", help="benchmarks; arguments go to caustic_addon.bench", add_help=False)
    return p


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is not positive")
    return value


def _positive_float(text: str) -> float:
    value = _float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{value} is not positive")
    return value


def _non_negative_float(text: str) -> float:
    value = _float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} is negative")
    return value


def _float(text: str) -> float:
    import math

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"'{text}' is not a finite number")
    return value


def _absorption(text: str) -> tuple:
    values = [_non_negative_float(x) for x in text.split(",")]
    if len(values) == 1:
        values *= 3
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"'{text}' is not one value or three (R,G,B)")
    return tuple(values)


def _outputs(text: str) -> tuple:
    names = tuple(x.strip() for x in text.split(",") if x.strip())
    known = ("H", "K", "k1", "k2", "d1", "d2")
    bad = [x for x in names if x not in known]
    if bad:
        raise argparse.ArgumentTypeError(f"'{bad[0]}' is not one of {','.join(known)}")
    return names


def _png_maps(text: str) -> tuple:
    names = tuple(x.strip() for x in text.split(",") if x.strip())
    known = ("curvature", "convexity", "concavity")
    bad = [x for x in names if x not in known]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"'{text}' is not a list of {','.join(known)}")
    return names


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a whole number") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} is negative")
    return value


def _find_mesh_object(name: str | None, where: str):
    import bpy

    if name is None:
        obj = bpy.context.view_layer.objects.active
        if obj is None:
            raise CliError(f"{where} has no active object: name one with --object.", 2)
    else:
        obj = bpy.data.objects.get(name)
        if obj is None:
            meshes = sorted(o.name for o in bpy.data.objects if o.type == "MESH")
            hint = f" (mesh objects: {', '.join(meshes[:10])})" if meshes else " (it has no mesh objects)"
            raise CliError(f"No object named '{name}' in {where}{hint}.")
    if obj.type != "MESH":
        raise CliError(f"Object '{obj.name}' is a {obj.type.lower()}, not a mesh.")
    return obj


def _bake(obj, use_modifiers: bool, radius: float = 0.0):
    import bpy

    from .blender import mesh_curvature

    try:
        return mesh_curvature.bake_curvature(
            obj, bpy.context.evaluated_depsgraph_get(), use_modifiers, radius
        )
    except mesh_curvature.BakeError as exc:
        raise CliError(str(exc)) from exc


UV_ONLY = (
    "size",
    "margin",
    "out",
    "backend",
    "generate_uv",
    "outputs",
    "source",
    "extrusion",
    "max_ray_distance",
    "cage",
    "png_radius",
    "png_range",
    "png_bits",
    "png_maps",
)


def _check_uv_args(args) -> None:
    if not args.out and not args.save:
        raise CliError("--space uv needs --out FILE.exr (or --save OUT.blend to keep the images).", 2)
    if args.out and not args.out.lower().endswith(".exr"):
        raise CliError(f"--out '{args.out}' must name an .exr file.", 2)
    if args.out:
        folder = os.path.dirname(os.path.abspath(args.out))
        if os.path.isdir(args.out) or (os.path.isdir(folder) and not os.access(folder, os.W_OK)):
            raise CliError(f"Cannot write '{args.out}': it is a folder or its folder is not writable.")
    if (args.png_radius or args.png_range) and not args.out:
        raise CliError("--png-radius/--png-range write the maps next to --out FILE.exr: give --out.", 2)
    if (args.png_bits or args.png_maps) and not (args.png_radius or args.png_range):
        raise CliError("--png-bits/--png-maps need --png-radius or --png-range.", 2)
    for flag in ("extrusion", "max_ray_distance", "cage"):
        if getattr(args, flag) is not None and not args.source:
            raise CliError(f"--{flag.replace('_', '-')} applies to --source (selected to active) only.", 2)


def cmd_curvature_uv(args, where: str) -> int:
    from .blender import mesh_curvature, uv_curvature

    place = where if args.scene is None else f"'{args.scene}'"
    obj = _find_mesh_object(args.object_name, place)
    source = _find_mesh_object(args.source, place) if args.source else None
    cage = _find_mesh_object(args.cage, place) if args.cage else None
    png_range = args.png_range or (1.0 / args.png_radius if args.png_radius else None)
    try:
        info, _result = uv_curvature.bake_uv_curvature(
            obj,
            size=args.size or 1024,
            margin=16 if args.margin is None else args.margin,
            backend=args.backend or "auto",
            use_modifiers=not args.no_modifiers,
            generate_uv=args.generate_uv,
            exr_path=args.out,
            radius=args.radius or 0.0,
            outputs=args.outputs or ("H", "K"),
            source=source,
            cage=cage,
            extrusion=args.extrusion or 0.0,
            max_ray_distance=args.max_ray_distance or 0.0,
            png_range=png_range,
            png_maps=args.png_maps or ("curvature",),
            png_bits=args.png_bits or 16,
        )
    except mesh_curvature.BakeError as exc:
        raise CliError(str(exc)) from exc
    if args.save:
        save(args.save)
    if args.json:
        out = info.as_dict()
        out["scene"] = where
        out["saved"] = os.path.abspath(args.save) if args.save else None
        print(json.dumps(out))
    else:
        print(info.summary())
        for w in info.warnings():
            print(f"warning: {w}")
        if args.save:
            print(f"saved {args.save}")
    return 0


def cmd_curvature(args) -> int:
    if args.space == "mesh":
        given = [name for name in UV_ONLY if getattr(args, name) not in (None, False)]
        if given:
            flag = "--" + given[0].replace("_", "-")
            raise CliError(f"{flag} applies to --space uv only.", 2)
    else:
        _check_uv_args(args)
    where = open_scene(args.scene)
    if args.space == "uv":
        return cmd_curvature_uv(args, where)
    where = open_scene(args.scene)
    obj = _find_mesh_object(args.object_name, where if args.scene is None else f"'{args.scene}'")
    result = _bake(obj, not args.no_modifiers, args.radius or 0.0)
    if args.save:
        save(args.save)
    if args.json:
        out = result.as_dict()
        out["scene"] = where
        out["space"] = args.space
        out["saved"] = os.path.abspath(args.save) if args.save else None
        print(json.dumps(out))
    else:
        print(result.summary())
        if args.save:
            print(f"saved {args.save}")
    return 0


def _names(text: str | None, flag: str = "--glass") -> list[str] | None:
    if text is None:
        return None
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise CliError(f"{flag} needs at least one object name.", 2)
    return names


def ensure_registered() -> None:
    """Register the add-on unless it is: its properties (``scene.caustic``: a bake's roles and
    settings) must exist before a scene's are read."""
    import bpy

    from . import register

    if not hasattr(bpy.types.Scene, "caustic"):
        register()


def _overrides(args) -> dict:
    names = ("rays", "size", "backend", "ior", "absorption", "dispersion", "abbe", "epsilon", "energy_scale")
    return {
        **{n: getattr(args, n) for n in names},
        "margin": args.margin,
        "light_samples": args.light_samples,
    }


def cmd_caustics(args) -> int:
    import bpy

    from .blender import caustic_bake
    from .blender.imageio import ImageIOError
    from .core.scene import SceneError

    if args.frames is not None and args.png:
        raise CliError("--png applies to one frame: leave it out with --frames.", 2)
    if args.overwrite and args.frames is None:
        raise CliError("--overwrite applies to --frames only.", 2)
    if args.out and not args.out.lower().endswith(".exr"):
        raise CliError(f"--out '{args.out}' must name an .exr file.", 2)
    ensure_registered()
    where = open_scene(args.scene, "caustics")
    label = where if args.scene is None else f"'{args.scene}'"
    context = bpy.context
    settings = context.scene.caustic
    try:
        roles = caustic_bake.named_roles(
            context, settings, _names(args.glass), args.light, _names(args.receiver, "--receiver"), label
        )
        if args.frames is not None:
            return _bake_frames(args, context, settings, roles, where)
        info = caustic_bake.bake(
            context, settings, roles=roles, overrides=_overrides(args), exr_path=args.out, png_path=args.png
        )
    except (SceneError, ImageIOError, ValueError) as exc:
        raise CliError(str(exc)) from exc
    if args.save:
        save(args.save)
    if args.json:
        extra = {
            "scene": where,
            "png": os.path.abspath(args.png) if args.png else None,
            "saved": os.path.abspath(args.save) if args.save else None,
        }
        print(json.dumps(info.as_dict(**extra)))
    else:
        print(info.summary())
        for path in [*(info.pngs or [args.png]), args.save]:
            if path:
                print(f"wrote {path}")
    return 0


def _bake_frames(args, context, settings, roles, where) -> int:
    from .blender import caustic_bake

    frames = caustic_bake.parse_frames(args.frames)
    job = caustic_bake.FrameBake(
        context,
        settings,
        frames=frames,
        roles=roles,
        overrides=_overrides(args),
        pattern=args.out,
        resume=not args.overwrite,
        store=bool(args.save),
    )
    while job.step():
        pass
    if args.save:
        save(args.save)
    if args.json:
        print(json.dumps(job.as_dict(scene=where, saved=os.path.abspath(args.save) if args.save else None)))
    else:
        print(job.summary())
        if args.save:
            print(f"wrote {args.save}")
    return 0


def cmd_demo(args) -> int:
    from .blender import demo

    ensure_registered()  # the caustics sample's settings live in scene.caustic
    return demo.run(args.out)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "bench":
        import importlib.util

        if importlib.util.find_spec(f"{__package__}.bench") is None:
            msg = "The benchmarks (caustic_addon.bench) are not part of this installation."
            print(f"error: {msg}", file=sys.stderr)
            return 1
        from . import bench

        return int(bench.main(argv[1:]) or 0)
    args = _parser().parse_args(argv)
    try:
        if args.command == "curvature":
            return cmd_curvature(args)
        if args.command == "caustics":
            return cmd_caustics(args)
        if args.command in (None, "demo"):
            return cmd_demo(args if args.command else argparse.Namespace(out="out"))
    except FileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.code
    return 2

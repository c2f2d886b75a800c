"""Section 1, caustics: speed against error per scene (runs, plots, tables, headlines)."""

from __future__ import annotations

import numpy as np

from .. import scenes as S
from .config import MNEE, OURS, PHOTON, PHOTON_S, PT, Config
from .plots import _color, _plt
from .stats import _curve, _med, error_at_time, time_to_error
from .text import _pct, _sec


def _ours_backends(log):
    """The bake's backends that run here: {name: None} plus notes for the rest."""
    from ...bake import BACKENDS, bake_caustics
    from ...core import caustic_scenes as cs
    from ...core.scene import BakeSettings

    ok, notes = [], []
    sc = cs.sphere_scene("POINT", segments=16, rings=8)
    for b in BACKENDS:
        if b == "auto":
            continue
        try:
            r = bake_caustics(sc, BakeSettings(rays=8, size=8), backend=b)
            ok.append(b)
            if getattr(r, "backend", b) != b:
                notes.append(f"backend {b!r} ran as {r.backend!r}")
        except Exception as exc:
            notes.append(f"backend {b!r} unavailable: {type(exc).__name__}: {str(exc).splitlines()[0]}")
    log("  bake backends: " + ", ".join(ok) + (f" ({'; '.join(notes)})" if notes else ""))
    return ok, notes


def run_scene(name, cfg: Config, backends, log):
    """All methods on one scene; returns a dict with points, reference, images, notes."""
    from ...bake import bake_caustics
    from ...core.scene import BakeSettings
    from .. import cycles_ref, photons

    scene = S.make_scene(name)
    size = cfg.size
    out = {"name": name, "notes": [], "points": {}, "images": {}}
    log(f"scene {name}: {sum(len(g.faces) for g in scene.glasses)} glass triangles, {size}^2 texels")
    ref = photons.exact_reference(scene, size, m=cfg.ref_m, budget_s=cfg.ref_budget_s, log=log)
    out["ref"] = {k: v for k, v in ref.items() if k != "image"}
    R = ref["image"]
    out["images"]["reference"] = R
    runners = {}  # label -> (family, param, fn() -> (image, seconds))
    for b in backends:

        def fn(n, b=b, rep=0):
            r = bake_caustics(scene, BakeSettings(rays=n, size=size), backend=b)
            return np.asarray(r.image[..., 1], np.float64), r.seconds

        for n in cfg.rays if b == "numpy" else cfg.gpu_rays:
            runners[f"{OURS} ({b}) {n}^2"] = (f"{OURS} ({b})", n, fn)
    ph = photons.PhotonHistogram(scene, size)
    phs = photons.PhotonHistogram(scene, size, stratified=True)
    for m in cfg.photons:
        runners[f"{PHOTON} {m}^2"] = (PHOTON, m, lambda m, rep=0: ph.run(m, seed=100 + rep))
    for m in cfg.strat_photons:
        runners[f"{PHOTON_S} {m}^2"] = (PHOTON_S, m, lambda m, rep=0: phs.run(m, seed=300 + rep))
    cyc = None
    why = cycles_ref.available()
    if why is None:
        try:
            cyc = cycles_ref.CyclesScene(
                scene, size, radius=cfg.radius, sun_angle=np.radians(cfg.sun_angle_deg)
            )
            direct = cycles_ref.direct_irradiance(
                scene, size, radius=cfg.radius, angle=np.radians(cfg.sun_angle_deg)
            )
            out["direct_flux_ratio"] = float(direct.sum() / max(R.sum(), 1e-300))
            for fam, mode, spps in ((MNEE, "mnee", cfg.mnee_spp), (PT, "pt", cfg.pt_spp)):
                for spp in spps:

                    def cfn(spp, mode=mode, rep=0):
                        img, dt = cyc.render(spp, mode, seed=rep)
                        return img - direct, dt

                    runners[f"{fam} {spp} spp"] = (fam, spp, cfn)
            cyc.render(1, "mnee")  # warm-up (kernels, first sync)
        except Exception as exc:
            out["notes"].append(f"Cycles baseline failed: {type(exc).__name__}: {exc}")
            cyc = None
    else:
        out["notes"].append(f"Cycles baseline unavailable: {why}")
    # warm-up: one small bake per backend (imports, first Embree build)
    for b in backends:
        bake_caustics(scene, BakeSettings(rays=16, size=size), backend=b)
    # interleave the families: a round of every setting per repeat, settings of different
    # families alternating so that load on the machine hits all alike
    fams = {}
    for label, (fam, _p, _fn) in runners.items():
        fams.setdefault(fam, []).append(label)
    order = []
    for i in range(max(len(v) for v in fams.values())):
        for labels in fams.values():
            if i < len(labels):
                order.append(labels[i])
    res = {label: {"ts": [], "es": []} for label in order}
    for rep in range(cfg.repeats):
        for label in order:
            fam, p, fn = runners[label]
            try:
                img, dt = fn(p, rep=rep)
            except Exception as exc:
                out["notes"].append(f"{label} failed: {type(exc).__name__}: {exc}")
                res[label]["failed"] = True
                continue
            res[label]["ts"].append(dt)
            res[label]["es"].append(photons.rel_l1(img, R))
            if rep == 0:
                res[label]["image"] = img
            if rep > 0 and fam.startswith(OURS) and "image" in res[label]:
                res[label]["deterministic"] = bool(np.array_equal(res[label]["image"], img))
        log(f"  repeat {rep + 1}/{cfg.repeats} done")
    for label in order:
        fam, p, _ = runners[label]
        r = res[label]
        if not r["ts"]:
            continue
        pt = {
            "label": label,
            "param": p,
            "t": _med(r["ts"]),
            "t_lo": min(r["ts"]),
            "t_hi": max(r["ts"]),
            "e": _med(r["es"]),
            "e_lo": min(r["es"]),
            "e_hi": max(r["es"]),
            "n": len(r["ts"]),
            "image": r.get("image"),
            "deterministic": r.get("deterministic"),
        }
        out["points"].setdefault(fam, []).append(pt)
    if cyc is not None:
        cyc.close()
    return out


def comparisons(sc, cfg):
    """Equal-time and equal-error rows for every ours point against every baseline."""
    rows = []
    fams = sc["points"]
    ours = [f for f in fams if f.startswith(OURS)]
    bases = [f for f in fams if not f.startswith(OURS)]
    for of in ours:
        for p in fams[of]:
            row = {"method": of, "rays": p["param"], "t": p["t"], "e": p["e"], "vs": {}}
            for bf in bases:
                c = _curve(fams[bf])
                e_b, ekind = error_at_time(c, p["t"])
                t_b, kind = time_to_error(c, p["e"])
                row["vs"][bf] = {
                    "e_at_t": e_b,
                    "ekind": ekind,
                    "t_at_e": t_b,
                    "kind": kind,
                    "best": min(x[1] for x in c) if c else None,
                    "t_max": c[-1][0] if c else None,
                }
            rows.append(row)
    return rows


def plot_error_time(sc, path):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 5))
    for fam, pts in sc["points"].items():
        pts = sorted(pts, key=lambda p: p["t"])
        t = np.array([p["t"] for p in pts])
        e = np.array([p["e"] for p in pts])
        xerr = [t - [p["t_lo"] for p in pts], np.array([p["t_hi"] for p in pts]) - t]
        yerr = [e - [p["e_lo"] for p in pts], np.array([p["e_hi"] for p in pts]) - e]
        ax.errorbar(t, e, xerr=xerr, yerr=yerr, fmt="o-", color=_color(fam), label=fam, ms=4, capsize=2)
        for p in pts:
            lab = f"{p['param']}²" if not fam.startswith("Cycles") else f"{p['param']}spp"
            ax.annotate(
                lab, (p["t"], p["e"]), fontsize=6, alpha=0.7, xytext=(3, 3), textcoords="offset points"
            )
    ax.axhline(sc["ref"]["noise"], color="gray", ls="--", lw=1, label="reference noise")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("seconds per image (median; bars: min–max)")
    ax.set_ylabel("relative L1 error vs exact reference")
    ax.set_title(f"{sc['name']}: error against time ({sc['size']}² texels)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _closest(pts, t):
    pts = [p for p in pts if p.get("image") is not None]
    if not pts:
        return None
    return min(pts, key=lambda p: abs(np.log(p["t"] / t)))


def image_row(sc, cfg):
    """[(title, image)] for the row: reference, ours, each baseline at equal time to ours."""
    fams = sc["points"]
    ours_f = next((f for f in fams if f.startswith(OURS)), None)
    if ours_f is None:
        return None, []
    op = min(fams[ours_f], key=lambda p: abs(p["param"] - cfg.image_rays))
    row = [
        ("exact reference", sc["images"]["reference"], None),
        (f"{ours_f} {op['param']}²", op["image"], op),
    ]
    for f in fams:
        if f.startswith(OURS):
            continue
        p = _closest(fams[f], op["t"])
        if p is not None:
            lab = f"{p['param']} spp" if f.startswith("Cycles") else f"{p['param']}²"
            row.append((f"{f} {lab}", p["image"], p))
    return op, row


def plot_images(sc, cfg, path):
    plt = _plt()
    op, row = image_row(sc, cfg)
    if not row:
        return None
    R = sc["images"]["reference"]
    vmax = float(np.percentile(R, 99.5)) or 1.0
    k = len(row)
    fig, axes = plt.subplots(2, k, figsize=(2.3 * k, 5.4))
    axes = np.atleast_2d(axes)
    for j, (title, img, p) in enumerate(row):
        ax = axes[0, j]
        ax.imshow(np.clip(img, 0, None) / vmax, origin="lower", cmap="inferno", vmin=0, vmax=1)
        sub = "" if p is None else f"\n{p['t']:.2f} s, L1 {100 * p['e']:.1f}%"
        ax.set_title(title + sub, fontsize=7)
        ax.set_xticks([])
        ax.set_yticks([])
        ax2 = axes[1, j]
        if p is None:
            ax2.axis("off")
            ax2.text(
                0.5,
                0.5,
                "difference maps:\n(method − reference)\n/ reference's 99.5th pct",
                ha="center",
                va="center",
                fontsize=7,
            )
            continue
        d = (img - R) / vmax
        ax2.imshow(d, origin="lower", cmap="coolwarm", vmin=-0.25, vmax=0.25)
        ax2.set_xticks([])
        ax2.set_yticks([])
        ax2.set_title("difference (±25%)", fontsize=7)
    fig.suptitle(f"{sc['name']}: equal time to ours at {op['param']}² rays", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=72)
    plt.close(fig)
    return row


def _param(fam, p):
    if fam.startswith("Cycles"):
        return f"{p} spp"
    return f"{p}²"


def scene_markdown(sc, cfg, figs):
    L = []
    ref = sc["ref"]
    L.append(f"### {sc['name']}\n")
    L.append(
        f"Exact reference: 2 × {ref['m']}² stratified photons ({ref['photons'] / 1e6:.1f} M, "
        f"{ref['seconds']:.0f} s), noise **{100 * ref['noise']:.2f}% L1** "
        f"(target {100 * ref['target']:.1f}%; estimated from its two halves: L1(a − b) / 2 / L1(mean))"
        + (
            " — **above the target**: the errors below that level are the reference's own noise."
            if ref["noise"] > ref["target"]
            else "."
        )
    )
    if "direct_flux_ratio" in sc:
        L.append(
            f"Cycles' caustic = π·L − E_direct; the subtracted direct light carries "
            f"{sc['direct_flux_ratio']:.2f}× the caustic's flux."
        )
    L.append("")
    L.append("| method | setting | runs | seconds (median, min–max) | L1 error (median, min–max) |")
    L.append("|---|---|---|---|---|")
    for fam, pts in sc["points"].items():
        for p in pts:
            det = " (bitwise identical)" if p.get("deterministic") else ""
            L.append(
                f"| {fam} | {_param(fam, p['param'])} | {p['n']} | {_sec(p['t'])} "
                f"({_sec(p['t_lo'])}–{_sec(p['t_hi'])}) "
                f"| {_pct(p['e'])} ({_pct(p['e_lo'])}–{_pct(p['e_hi'])}){det} |"
            )
    L.append("")
    rows = comparisons(sc, cfg)
    bases = [f for f in sc["points"] if not f.startswith(OURS)]
    if rows and bases:
        L.append(
            "**Equal time**: the baseline's error at our seconds, interpolated on its log–log curve. "
            "**Equal error**: the baseline's seconds to reach our error, over ours (> 1: we are faster). "
            "'≈': extrapolated along the power law of the baseline's three slowest points (it was still "
            "falling); 'never: stalls': its three slowest points fall slower than t^-0.15 and stay above "
            "our error (a biased or hopelessly noisy estimator; the ratio is a lower bound); "
            "'≤': its fastest setting already beat our error (an upper bound); '–': not defined (our time "
            "is below the baseline's fastest, or its curve stalled)."
        )
        L.append("")
        head = "| ours | s | error |" + "".join(
            f" {b}: error at equal time | {b}: equal-error speed-up |" for b in bases
        )
        L.append(head)
        L.append("|" + "---|" * (3 + 2 * len(bases)))
        for r in rows:
            cells = [f"{r['method']} {r['rays']}²", _sec(r["t"]), _pct(r["e"])]
            for b in bases:
                v = r["vs"][b]
                cells.append(_err_cell(v))
                cells.append(_speedup_cell(v, r["t"]))
            L.append("| " + " | ".join(cells) + " |")
        L.append("")
    for f in figs:
        L.append(f"![{sc['name']}]({f})")
    L.append("")
    for n in sc["notes"]:
        L.append(f"- note: {n}")
    L.append("")
    return "\n".join(L)


_MARK = {"=": "", "~": "≈ ", ">": "> ", "<=": "≤ ", "-": ""}


def _err_cell(v):
    if v["e_at_t"] is None:
        return "–"
    return _MARK[v["ekind"]] + _pct(v["e_at_t"])


def _times(x):
    """A ratio for people: 0.15x, 9.6x, 210x."""
    return f"{x:.0f}×" if x >= 100 else f"{x:.2g}×"


def _speedup_cell(v, t_ours, with_time=True):
    if v["t_at_e"] is None:
        return "–"
    if v["kind"] == ">":
        return f"never: stalls at {_pct(v['best'])} by {_sec(v['t_max'])} (> {_times(v['t_max'] / t_ours)})"
    sp = v["t_at_e"] / t_ours
    txt = f"{_MARK[v['kind']]}{_times(sp)}"
    return txt + (f" ({_MARK[v['kind']]}{_sec(v['t_at_e'])})" if with_time else "")


def headline(sc, cfg):
    """One sentence per scene from the interpolated curves, at the ours point shown in the images."""
    rows = [r for r in comparisons(sc, cfg) if r["method"].endswith("(numpy)")] or comparisons(sc, cfg)
    if not rows:
        return None
    r = min(rows, key=lambda r: abs(r["rays"] - cfg.image_rays))
    parts = [f"ours at {r['rays']}² rays: {_sec(r['t'])}, {_pct(r['e'])} L1"]
    for b, v in r["vs"].items():
        s = []
        if v["e_at_t"] is not None:
            s.append(f"{_err_cell(v)} at equal time")
        if v["t_at_e"] is not None and v["kind"] == ">":
            s.append(f"does not reach our error (stalls at {_pct(v['best'])} by {_sec(v['t_max'])})")
        elif v["t_at_e"] is not None:
            s.append(f"needs {_speedup_cell(v, r['t'], with_time=False)} our time for our error")
        if s:
            parts.append(f"{b} " + ", ".join(s))
    lose = [
        b
        for b, v in r["vs"].items()
        if v["t_at_e"] is not None and v["kind"] in ("=", "~", "<=") and v["t_at_e"] < r["t"]
    ]
    tail = ""
    if lose:
        tail = (
            " **This goes against us**: "
            + ", ".join(lose)
            + " reach our error in less time than ours on this scene."
        )
    return f"**{sc['name']}** ({sc['size']}² texels): " + "; ".join(parts) + "." + tail


def markdown(L, cfg, ctx):
    """The document's 'Caustics: error against time' part, appended to ``L``."""
    L.append("## Caustics: error against time\n")
    L.append(f"Command: `{ctx['command']}` (section `caustics`).\n")
    L.append(
        "Scenes (`caustic_addon/bench/scenes.py`): a glass UV sphere (r = 0.5 m, 96 × 48, IOR 1.5) 1 m above "
        "a 2 m × 2 m white floor under a 1000 W point light 4 m up (the ball focuses onto the "
        "floor); the same under "
        "a 1 W/m² sun 30° from vertical; the Stanford bunny of the paper's Figure 1 (69,451 "
        "triangles; Stanford 3D "
        "Scanning Repository, via alecjacobson/common-3d-test-models) as 1 m tall glass, 0.25 m "
        "above the floor. "
        f"Images are {cfg.size}² texels over the floor's UV square, green channel, texel-averaged irradiance "
        "[W/m²] of the light that went through the glass. Error: relative L1, Σ|x − ref| / Σ ref.\n"
    )
    L.append(
        "Methods, all in this process, interleaved (one round of every method and setting per repeat, "
        f"{cfg.repeats} repeats; median and min–max):\n"
        "- **ours**: `bake_caustics(scene, BakeSettings(rays=n, size), backend)` on each backend that "
        f"runs here (numpy at {', '.join(f'{n}²' for n in cfg.rays)}; the GPU hosts at "
        f"{', '.join(f'{n}²' for n in cfg.gpu_rays)}: their GL here is llvmpipe, Mesa's CPU rasteriser, "
        "so their seconds are not a GPU's); seconds = the whole call (its own Embree build and, on a "
        "GPU host, upload and read-back included).\n"
        "- **photon histogram**: the exact photon tracer of `tests/caustic_reference.py` with m² "
        "independent random photons binned per texel (the paper's Figure 6 baseline, photon mapping "
        "without a gather filter; m² = our rays and 4×, 16×, 64× more, within the budget listed); "
        "**(stratified)**: one jittered photon per cell of an m × m grid over the light's cone, the "
        "stronger variant; seconds = the trace and histogram after the Embree build.\n"
        "- **Cycles** (`caustic_addon/bench/cycles_ref.py`): bpy Cycles on the CPU, all threads, an "
        "orthographic camera covering the floor's UV square, glass and light hidden from the camera, box "
        "filter of one pixel, no denoising or clamping, EXR float output; a point light of radius "
        f"{cfg.radius} m "
        f"(a sun of {cfg.sun_angle_deg}°). **path tracing** as is; **MNEE**: light "
        "`cycles.is_caustics_light`, glass "
        "`cycles.is_caustics_caster`, floor `cycles.is_caustics_receiver`. Glass = Refraction "
        "BSDF × (1 − Fresnel), "
        "the bake's transport (a Glass BSDF adds reflected light the bake leaves out). Seconds = "
        "`bpy.ops.render.render`.\n"
    )
    uc = ctx.get("units")
    if uc:
        L.append(
            "**Units, by the physics**: a Cycles point light of P W has I = P/(4π) W/sr and a sun "
            "of S W/m² gives "
            "irradiance S; a white (albedo 1) Lambertian floor renders L = E/π, so **E = π·L**. "
            "Checked on the bare "
            "floor (no glass) against the closed form I cosθ/d² (texel-averaged) and S cosθ:"
        )
        for name, (ratio, l1, _) in uc.items():
            L.append(f"  - {name}: Σ π·L / Σ E_closed-form = **{ratio:.4f}**, L1 {_pct(l1)}")
        L.append(
            "  The factor π is applied as derived, not fitted. The floor's direct light (what the "
            "glass does not "
            "block, soft shadow of the same light radius, traced with Embree) is subtracted from "
            "π·L to leave the "
            "caustic.\n"
        )
    if ctx.get("backend_notes"):
        for n in ctx["backend_notes"]:
            L.append(f"- {n}")
        L.append("")
    for sc in ctx["scenes"]:
        L.append(scene_markdown(sc, cfg, ctx["figs"][sc["name"]]))

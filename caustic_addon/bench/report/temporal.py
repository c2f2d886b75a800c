"""Section 2, temporal coherence: a turntable's flicker at equal time per frame, determinism."""

from __future__ import annotations

import numpy as np

from .. import scenes as S
from .config import MNEE, OURS, PHOTON, Config
from .plots import COLORS, _plt
from .stats import _med
from .text import _pct, _sec


def run_temporal(cfg: Config, backends, log):
    from ...bake import bake_caustics
    from ...core.scene import BakeSettings
    from .. import cycles_ref, photons

    base = S.make_scene(cfg.tt_scene)
    size, n = cfg.tt_size, cfg.tt_rays
    b = backends[0]
    out = {"scene": cfg.tt_scene, "frames": cfg.tt_frames, "size": size, "rays": n, "backend": b, "notes": []}
    # determinism: the still scene twice
    r1 = bake_caustics(base, BakeSettings(rays=n, size=size), backend=b)
    r2 = bake_caustics(base, BakeSettings(rays=n, size=size), backend=b)
    out["deterministic"] = bool(np.array_equal(r1.image, r2.image))
    # equal time per frame: calibrate the photon count and the Cycles samples on frame 0
    t_ours = _med([bake_caustics(base, BakeSettings(rays=n, size=size), backend=b).seconds for _ in range(2)])
    ph0 = photons.PhotonHistogram(base, size)
    m0 = 256
    t0 = _med([ph0.run(m0)[1] for _ in range(2)])
    m_eq = max(16, int(round(m0 * np.sqrt(t_ours / max(t0, 1e-9)))))
    out["photons"] = m_eq
    cyc = None
    if cfg.tt_cycles and cycles_ref.available() is None:
        try:
            cyc = cycles_ref.CyclesScene(
                base,
                size,
                radius=cfg.radius,
                sun_angle=np.radians(cfg.sun_angle_deg),
                name="caustic_turntable",
            )
            cyc.render(1, "mnee")
            t1 = _med([cyc.render(1, "mnee")[1] for _ in range(2)])
            t4 = _med([cyc.render(4, "mnee")[1] for _ in range(2)])
            # per-sample cost; on a tiny image t4 - t1 is timing noise (even <= 0), which used to
            # give per = 1e-6 s and so ~10^5 spp per frame: bound it below by a sixteenth of t4
            per = max((t4 - t1) / 3.0, t4 / 16.0, 1e-6)
            spp = int(max(1, round(1 + (t_ours - t1) / per)))
            if spp > cfg.tt_max_spp:
                out["notes"].append(f"Cycles MNEE capped at {cfg.tt_max_spp} spp (equal time asked {spp})")
                spp = cfg.tt_max_spp
            out["spp"] = spp
        except Exception as exc:
            out["notes"].append(f"Cycles: {type(exc).__name__}: {exc}")
            cyc = None
    seq = {OURS: [], PHOTON: [], MNEE: [], "reference": []}
    times = {OURS: [], PHOTON: [], MNEE: []}
    ref_noise = []
    for k in range(cfg.tt_frames):
        ang = 2 * np.pi * k / 48.0
        sc = S.rotate_glass(base, ang)
        ref = photons.exact_reference(
            sc, size, m=cfg.tt_ref_m, target=1.0, seed=5000 + 2 * k, log=lambda s: None
        )
        seq["reference"].append(ref["image"])
        ref_noise.append(ref["noise"])
        r = bake_caustics(sc, BakeSettings(rays=n, size=size), backend=b)
        seq[OURS].append(np.asarray(r.image[..., 1], np.float64))
        times[OURS].append(r.seconds)
        img, dt = photons.PhotonHistogram(sc, size).run(m_eq, seed=k)
        seq[PHOTON].append(img)
        times[PHOTON].append(dt)
        if cyc is not None:
            cyc.set_glass_rotation(ang)
            direct = cycles_ref.direct_irradiance(
                sc, size, radius=cfg.radius, angle=np.radians(cfg.sun_angle_deg)
            )
            img, dt = cyc.render(out["spp"], "mnee")
            seq[MNEE].append(img - direct)
            times[MNEE].append(dt)
        if (k + 1) % 8 == 0 or k + 1 == cfg.tt_frames:
            log(f"  turntable frame {k + 1}/{cfg.tt_frames}")
    if cyc is not None:
        cyc.close()
    out["ref_noise"] = _med(ref_noise)
    stats = {}
    refs = seq["reference"]
    for meth in (OURS, PHOTON, MNEE, "reference"):
        imgs = seq[meth]
        if len(imgs) < 2:
            continue
        raw, excess, err = [], [], []
        for k in range(1, len(imgs)):
            norm = max(np.abs(refs[k]).sum(), 1e-300)
            raw.append(np.abs(imgs[k] - imgs[k - 1]).sum() / norm)
            excess.append(np.abs((imgs[k] - imgs[k - 1]) - (refs[k] - refs[k - 1])).sum() / norm)
        for k in range(len(imgs)):
            err.append(np.abs(imgs[k] - refs[k]).sum() / max(np.abs(refs[k]).sum(), 1e-300))
        stats[meth] = {
            "raw": raw,
            "excess": excess,
            "err": err,
            "t": _med(times[meth]) if meth in times else None,
        }
    out["stats"] = stats
    out["last"] = {m: seq[m][-1] for m in seq if seq[m]}
    return out


def plot_temporal(tt, path):
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for meth, st in tt["stats"].items():
        col = COLORS.get(meth, "gray") if meth != OURS else "tab:red"
        axes[0].plot(range(1, len(st["raw"]) + 1), st["raw"], "-", color=col, label=meth)
        if meth != "reference":
            axes[1].plot(range(len(st["err"])), st["err"], "-", color=col, label=meth)
    axes[0].set_title("frame-to-frame difference L1(f_k − f_{k−1}) / L1(ref_k)", fontsize=9)
    axes[1].set_title("error against the frame's reference", fontsize=9)
    for ax in axes:
        ax.set_xlabel("frame")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def markdown(L, cfg, ctx):
    """The document's 'Temporal coherence' part, appended to ``L``."""
    tt = ctx.get("temporal")
    if tt:
        L.append("## Temporal coherence\n")
        L.append(f"Command: `{ctx['command']}` (section `temporal`).\n")
        L.append(
            f"A turntable of the {tt['scene']} glass about the vertical axis, 7.5° per frame (48 "
            "frames a turn), "
            f"{tt['frames']} frames at {tt['size']}² texels. Equal time per frame: ours {tt['rays']}² rays "
            f"({tt['backend']}); the photon histogram with {tt['photons']}² photons (a new random "
            "jitter each frame), "
            f"Cycles MNEE at {tt.get('spp', '–')} spp (default fixed seed), both calibrated on "
            "frame 0 to our time. "
            f"A reference per frame (2 × {cfg.tt_ref_m}² photons, noise {_pct(tt['ref_noise'])}). "
            "'excess' = L1((f_k − f_{k−1}) − (ref_k − ref_{k−1})) / L1(ref_k): change between "
            "frames that the true "
            "motion does not explain (flicker); 'reference' itself shows its own noise level there.\n"
        )
        L.append(
            "| method | s per frame (median) | frame-to-frame difference (median) | excess "
            "(flicker, median) | error (median) |"
        )
        L.append("|---|---|---|---|---|")
        for meth, st in tt["stats"].items():
            L.append(
                f"| {meth} | {_sec(st['t'])} | {_pct(_med(st['raw']))} | "
                f"{'–' if meth == 'reference' else _pct(_med(st['excess']))} | "
                f"{'–' if meth == 'reference' else _pct(_med(st['err']))} |"
            )
        L.append("")
        L.append(
            "Determinism: the still scene baked twice is "
            f"**{'bitwise identical' if tt['deterministic'] else 'NOT identical'}** "
            "(also `tests/test_bench_report.py`).\n"
        )
        for f in ctx["figs"].get("temporal", []):
            L.append(f"![temporal]({f})")
        for n in tt["notes"]:
            L.append(f"- note: {n}")
        L.append("")

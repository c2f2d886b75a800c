"""The benchmark report: ``python -m caustic_addon bench all [--quick]`` (``make bench``).

Runs every benchmark in one process and writes ``docs/benchmarks.md`` with PNG plots under
``docs/benchmarks/``:

1. Caustics, speed against error, on three scenes (:mod:`.scenes`), each against an exact
   reference (:func:`.photons.exact_reference`, noise below 0.5 % L1, measured from two halves):
   this add-on's bake on each host that works here, the photon histogram with the same rays and
   more (:class:`.photons.PhotonHistogram`), and Blender Cycles with plain path tracing and with
   shadow caustics (MNEE, :mod:`.cycles_ref`). All methods of a scene run interleaved, a round
   of every method and setting per repeat; each figure is the median of the repeats with its
   min-max. Equal-time errors and equal-error speed-ups are interpolated on the log-log curves.
2. Temporal coherence: a turntable of the glass, frame-to-frame differences at equal time per
   frame, and a determinism check (a still scene baked twice is bitwise identical).
3. Growth: time and peak traced memory (``tracemalloc``: numpy and Python allocations; Embree's
   BVH lives in C++ and is not counted) against rays, glass triangles and curvature faces, with
   the log-log slope.
4. Curvature: the ``bench curvature --gpu`` tables, plus libigl / trimesh rows where installed.
5. ``bench caustics`` (the caustics engineer's resolution sweep), included when that module
   exists.

``--quick`` is a check run (smaller textures and budgets, fewer frames; under 3 minutes on two
cores); ``--tiny`` is the smoke test's mode (seconds; numbers meaningless).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import io
import os
import platform
import sys
import time
import tracemalloc
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import scenes as S

__all__ = ["main", "Config", "MODES"]

REPO = Path(__file__).resolve().parents[2]

OURS = "ours"
PHOTON = "photon histogram"
PHOTON_S = "photon histogram (stratified)"
MNEE = "Cycles MNEE"
PT = "Cycles path tracing"


@dataclass
class Config:
    mode: str
    size: int  #: comparison texture / Cycles image: size x size
    rays: tuple  #: our ray grids (per axis), numpy backend
    gpu_rays: tuple  #: our ray grids on the GPU hosts (llvmpipe here: slower than numpy at 1024^2)
    photons: tuple  #: photon histogram photons per axis (plain)
    strat_photons: tuple  #: stratified photon histogram photons per axis
    mnee_spp: tuple
    pt_spp: tuple
    repeats: int
    ref_m: int  #: reference photons per axis per half (start)
    ref_budget_s: float  #: seconds the reference may take per scene
    scenes: tuple = S.SCENES
    image_rays: int = 256  #: the ours run shown in the image row
    tt_scene: str = "bunny"
    tt_frames: int = 48
    tt_size: int = 64
    tt_rays: int = 128
    tt_ref_m: int = 768
    budget_s: float = float("inf")  #: optional growth points are skipped past this total
    growth_rays: tuple = ()
    growth_rays_size: int = 256
    growth_rays_optional: tuple = (2048,)  #: rays points run only while the budget allows
    growth_tris: tuple = ()
    growth_bunny_levels: int = 2
    growth_tris_rays: int = 128
    growth_faces: tuple = ()
    curvature_args: tuple = ()
    caustics_args: tuple = ()
    radius: float = 0.02
    sun_angle_deg: float = 0.5
    extra: dict = field(default_factory=dict)


MODES = {
    "full": Config(
        "full",
        size=128,
        rays=(64, 128, 256, 512, 1024),
        gpu_rays=(64, 128, 256, 512),
        photons=(64, 128, 256, 512, 1024),
        strat_photons=(64, 128, 256, 512, 1024),
        mnee_spp=(1, 4, 16),
        pt_spp=(4, 16, 64),
        repeats=3,
        ref_m=2048,
        ref_budget_s=100.0,
        budget_s=840.0,
        tt_frames=48,
        tt_ref_m=384,
        growth_rays=(64, 128, 256, 512, 1024, 2048),
        growth_tris=(1000, 4000, 16000, 64000),
        growth_bunny_levels=2,
        growth_faces=(10000, 40000, 160000, 640000, 1000000),
        curvature_args=("--gpu", "--repeat", "3"),
        caustics_args=("--quick",),
    ),
    "quick": Config(
        "quick",
        size=64,
        rays=(64, 128, 256),
        gpu_rays=(64, 128, 256),
        photons=(64, 128, 256, 512),
        strat_photons=(64, 128, 256, 512),
        mnee_spp=(1, 4, 16),
        pt_spp=(4, 16),
        repeats=2,
        ref_m=1024,
        ref_budget_s=30.0,
        image_rays=128,
        tt_frames=6,
        tt_size=32,
        tt_rays=64,
        tt_ref_m=384,
        growth_rays=(64, 128, 256, 512),
        growth_tris=(1000, 4000, 16000, 64000),
        growth_bunny_levels=0,
        growth_tris_rays=64,
        growth_faces=(10000, 40000, 160000),
        curvature_args=("--quick", "--gpu"),
        caustics_args=("--quick",),
        budget_s=170.0,
    ),
    "tiny": Config(
        "tiny",
        size=16,
        rays=(16, 32),
        gpu_rays=(16, 32),
        photons=(32, 64),
        strat_photons=(32, 64),
        mnee_spp=(1,),
        pt_spp=(1,),
        repeats=1,
        ref_m=128,
        ref_budget_s=0.0,
        scenes=("sphere-point",),
        image_rays=32,
        tt_scene="sphere-point",
        tt_frames=3,
        tt_size=16,
        tt_rays=16,
        tt_ref_m=64,
        growth_rays=(16, 32),
        growth_rays_size=32,
        growth_tris=(500, 1000),
        growth_bunny_levels=-1,
        growth_tris_rays=16,
        growth_faces=(2000, 4000),
        curvature_args=("--quick", "--repeat", "1"),
        caustics_args=None,
    ),
}


class Log:
    def __init__(self):
        self.t0 = time.perf_counter()

    def __call__(self, msg):
        print(f"[{time.perf_counter() - self.t0:7.1f} s] {msg}", flush=True)


# ---------------------------------------------------------------------------------------------
# statistics


def _med(x):
    return float(np.median(x)) if len(x) else float("nan")


def _curve(points):
    """(median seconds, median error) per point, sorted by time, finite only."""
    c = [(p["t"], p["e"]) for p in points if np.isfinite(p["t"]) and np.isfinite(p["e"]) and p["e"] > 0]
    return sorted(c)


def _tail_slope(curve, k=3):
    """Slope of log error against log seconds over the ``k`` slowest points of ``curve``."""
    c = curve[-k:]
    if len(c) < 2:
        return float("nan")
    t = np.log([x[0] for x in c])
    e = np.log([x[1] for x in c])
    if np.ptp(t) <= 0:
        return float("nan")
    return float(np.polyfit(t, e, 1)[0])


#: a curve whose tail falls slower than this (log-log) has stalled: no extrapolation
MIN_SLOPE = -0.15


def error_at_time(curve, t):
    """Error of ``curve`` at ``t`` seconds: (value, kind), log-log interpolated ('=').

    Past its slowest point the tail's power law is extrapolated ('~') if it still falls (slope
    below ``MIN_SLOPE``); before its fastest point, or past a stalled tail: (None, '-').
    """
    if not curve or t < curve[0][0]:
        return None, "-"
    for (t0, e0), (t1, e1) in zip(curve, curve[1:], strict=False):
        if t0 <= t <= t1:
            if t1 == t0:
                return min(e0, e1), "="
            w = np.log(t / t0) / np.log(t1 / t0)
            return float(np.exp((1 - w) * np.log(e0) + w * np.log(e1))), "="
    if np.isclose(t, curve[-1][0]):
        return curve[-1][1], "="
    s = _tail_slope(curve)
    if np.isfinite(s) and s < MIN_SLOPE:
        return float(curve[-1][1] * (t / curve[-1][0]) ** s), "~"
    return None, "-"


def time_to_error(curve, e):
    """Seconds at which ``curve`` first reaches error ``e``: (seconds, kind).

    kind '=': log-log interpolated; '<=': already at the fastest point (seconds = its time, an
    upper bound); '~': extrapolated along the tail's power law (it still falls, slope below
    ``MIN_SLOPE``); '>': not reached and stalled (seconds = the slowest point measured, a lower
    bound).
    """
    if not curve:
        return None, ">"
    if curve[0][1] <= e:
        return curve[0][0], "<="
    for (t0, e0), (t1, e1) in zip(curve, curve[1:], strict=False):
        if e0 > e >= e1:
            w = np.log(e / e0) / np.log(e1 / e0)
            return float(np.exp((1 - w) * np.log(t0) + w * np.log(t1))), "="
    s = _tail_slope(curve)
    if np.isfinite(s) and s < MIN_SLOPE:
        return float(curve[-1][0] * (e / curve[-1][1]) ** (1.0 / s)), "~"
    return curve[-1][0], ">"


def loglog_slope(n, y, top=3):
    """Least-squares slope of log y against log n over the ``top`` largest n."""
    n = np.asarray(n, float)[-top:]
    y = np.asarray(y, float)[-top:]
    ok = (n > 0) & (y > 0)
    if ok.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(n[ok]), np.log(y[ok]), 1)[0])


# ---------------------------------------------------------------------------------------------
# machine and versions


def machine_info():
    info = {}
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    info["CPU"] = cpu
    try:
        info["cores (usable)"] = f"{len(os.sched_getaffinity(0))} of {os.cpu_count()}"
    except AttributeError:
        info["cores (usable)"] = str(os.cpu_count())
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                info["memory"] = f"{int(line.split()[1]) / 2**20:.1f} GiB"
    except OSError:
        pass
    try:
        info["load average (1, 5, 15 min) at start"] = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        pass
    info["OS"] = platform.platform()
    return info


def versions():
    v = {"python": platform.python_version(), "numpy": np.__version__}
    for mod in ("bpy", "moderngl", "embreex", "matplotlib", "OpenEXR", "igl", "trimesh", "mitsuba"):
        try:
            m = __import__(mod)
        except Exception:
            v[mod] = "not installed"
            continue
        if mod == "bpy":
            v[mod] = m.app.version_string
        else:
            v[mod] = str(getattr(m, "__version__", "?"))
    try:
        # through the host, which puts back the EGL context it found: a bare
        # moderngl.create_context() would leave its own current and break Blender's gpu module
        from ..gpu.hosts.moderngl_host import ModernGLHost

        host = ModernGLHost()
        try:
            v["GL renderer (moderngl, EGL)"] = host.renderer
            v["GL version"] = host.ctx.info.get("GL_VERSION", "?")
        finally:
            host.close()
    except Exception as exc:
        v["GL renderer (moderngl, EGL)"] = f"unavailable ({type(exc).__name__})"
    return v


# ---------------------------------------------------------------------------------------------
# caustics: speed against error


def _ours_backends(log):
    """The bake's backends that run here: {name: None} plus notes for the rest."""
    from ..bake import BACKENDS, bake_caustics
    from ..core import caustic_scenes as cs
    from ..core.scene import BakeSettings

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
    from ..bake import bake_caustics
    from ..core.scene import BakeSettings
    from . import cycles_ref, photons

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


# ---------------------------------------------------------------------------------------------
# temporal coherence


def run_temporal(cfg: Config, backends, log):
    from ..bake import bake_caustics
    from ..core.scene import BakeSettings
    from . import cycles_ref, photons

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
    if cycles_ref.available() is None:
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
            per = max((t4 - t1) / 3.0, 1e-6)
            out["spp"] = int(max(1, round(1 + (t_ours - t1) / per)))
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


# ---------------------------------------------------------------------------------------------
# growth


def _traced(fn):
    """(result, seconds, peak traced MiB) of one ``fn()`` call under ``tracemalloc``.

    The bake's cost is in large numpy arrays (few allocations), so tracing adds little to the time
    (measured at 256^2 rays: within the run-to-run spread); one call gives both numbers.
    """
    tracemalloc.start()
    tracemalloc.reset_peak()
    base, _ = tracemalloc.get_traced_memory()
    try:
        t0 = time.perf_counter()
        res = fn()
        dt = time.perf_counter() - t0
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return res, dt, (peak - base) / 2**20


def _mem_available_gib():
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable"):
                return int(line.split()[1]) / 2**20
    except OSError:
        pass
    return float("inf")


def run_growth(cfg: Config, log: Log):
    from ..bake import bake_caustics
    from ..core import caustic_scenes as cs
    from ..core.curvature import vertex_curvature
    from ..core.scene import BakeSettings, CausticScene, Glass

    out = {"rays": [], "tris": [], "faces": [], "notes": []}
    sc = S.make_scene("sphere-point")
    per_ray = None
    t_prev = None
    for n in cfg.growth_rays:
        left = cfg.budget_s - (time.perf_counter() - log.t0) - 60.0 * (cfg.mode == "full")
        if n in cfg.growth_rays_optional and t_prev is not None and 4.5 * t_prev > left:
            out["notes"].append(
                f"{n}^2 rays skipped: about {4.5 * t_prev:.0f} s expected (4.5 x the last point, as "
                f"measured on a quiet machine), more than the {max(left, 0):.0f} s left of the report's "
                f"{cfg.budget_s / 60:.0f}-minute budget"
            )
            log("  " + out["notes"][-1])
            continue
        if per_ray is not None and per_ray * n * n / 2**10 > 0.6 * _mem_available_gib():
            out["notes"].append(
                f"{n}^2 rays skipped: it would need about {per_ray * n * n / 2**10:.1f} GiB "
                f"(measured {per_ray * 2**20:.0f} bytes per ray), more than 60% of the memory available now"
            )
            log("  " + out["notes"][-1])
            continue
        _, dt, mb = _traced(lambda n=n: bake_caustics(sc, BakeSettings(rays=n, size=cfg.growth_rays_size)))
        out["rays"].append((n * n, dt, mb))
        per_ray = mb / (n * n)
        t_prev = dt
        log(f"  growth rays {n}^2: {dt:.2f} s, {mb:.0f} MiB")
    light, rec = sc.light, sc.receiver
    series = []
    for target in cfg.growth_tris:
        rings = max(4, int(round(np.sqrt(target / 4.0))))
        v, f, nn = cs.uv_sphere(0.5, 2 * rings, rings, center=(0.0, 0.0, 1.0))
        series.append(("UV sphere", v, f, nn))
    if cfg.growth_bunny_levels >= 0:
        V, F, N = S.bunny_mesh(height=1.0, base=0.5)
        series.append(("bunny", V, F, N))
        for _ in range(cfg.growth_bunny_levels):
            V, F = S.subdivide(V, F)
            series.append(("bunny", V, F, S.vertex_normals(V, F)))
    for kind, v, f, nn in series:
        scene = CausticScene([Glass(v, f, nn)], light, rec)
        _, dt, mb = _traced(
            lambda scene=scene: bake_caustics(scene, BakeSettings(rays=cfg.growth_tris_rays, size=128))
        )
        out["tris"].append((kind, len(f), dt, mb))
        log(f"  growth glass {kind} {len(f)} triangles: {dt:.2f} s, {mb:.0f} MiB")
    from ..core import surfaces

    for target in cfg.growth_faces:
        nu = max(8, int(round(np.sqrt(target / 2.0))))  # a UV sphere has 2 nu^2 faces
        m = surfaces.sphere(nu, nu)
        V, F = m.vertices, m.faces
        _, dt, mb = _traced(lambda V=V, F=F: vertex_curvature(V, F))
        out["faces"].append((len(F), dt, mb))
        log(f"  growth curvature {len(F)} faces: {dt * 1e3:.0f} ms, {mb:.0f} MiB")
    return out


# ---------------------------------------------------------------------------------------------
# curvature, bench caustics


def _capture(fn, *a):
    buf = io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(buf):
        try:
            rc = fn(*a)
        except SystemExit as exc:
            rc = exc.code
        except Exception as exc:
            print(f"failed: {type(exc).__name__}: {exc}")
            rc = 1
    return buf.getvalue(), rc, time.perf_counter() - t0


def run_curvature(cfg: Config, plot_path, log):
    from . import curvature

    args = list(cfg.curvature_args) + ["--plot", str(plot_path)]
    text, rc, dt = _capture(curvature.main, args)
    log(f"  bench curvature {' '.join(cfg.curvature_args)}: {dt:.0f} s")
    return {"text": text, "rc": rc, "seconds": dt, "args": args[:-2]}


def optional_curvature_rows(cfg: Config, log):
    """libigl's quadric fitting and trimesh's measures, where installed (never required)."""
    from ..core import surfaces
    from ..core.curvature import vertex_curvature

    rows, notes = [], []
    try:
        import igl
    except Exception:
        igl = None
        notes.append("libigl not installed (pip install libigl): no quadric-fitting rows")
    try:
        import trimesh
        from trimesh import curvature as tcurv
    except Exception:
        trimesh = None
        notes.append("trimesh not installed (pip install trimesh): no trimesh rows")
    if igl is None and trimesh is None:
        return rows, notes
    n = {"tiny": 24, "quick": 32, "full": 64}[cfg.mode]
    for m in (surfaces.sphere(n, n), surfaces.torus(n, n, 1.0, 0.4)):
        inner = ~m.boundary
        sH = float(np.max(np.abs(m.H[inner])))
        sK = float(np.max(np.abs(m.K[inner])))
        meths = {"ray (ours)": lambda V, F: vertex_curvature(V, F)}
        if igl is not None:

            def _igl(V, F):
                pd1, pd2, k1, k2 = igl.principal_curvature(V, F.astype(np.int64))[:4]
                return 0.5 * (k1 + k2), k1 * k2

            meths["libigl quadric"] = _igl
        if trimesh is not None:

            def _tm(V, F):
                tm = trimesh.Trimesh(V, F, process=False)
                r = float(np.median(np.linalg.norm(V[F[:, 0]] - V[F[:, 1]], axis=1))) * 2
                K = tcurv.discrete_gaussian_curvature_measure(tm, V, r) / (np.pi * r * r)
                H = tcurv.discrete_mean_curvature_measure(tm, V, r) / (np.pi * r * r)
                return H, K

            meths["trimesh measure"] = _tm
        for name, fn in meths.items():
            ts = []
            try:
                for _ in range(3):
                    t0 = time.perf_counter()
                    H, K = fn(m.vertices, m.faces)
                    ts.append(time.perf_counter() - t0)
            except Exception as exc:
                notes.append(f"{name} on {m.name}: {type(exc).__name__}: {exc}")
                continue
            H, K = np.asarray(H), np.asarray(K)
            eH = np.abs(np.abs(H[inner]) - np.abs(m.H[inner])) / sH
            eK = np.abs(K[inner] - m.K[inner]) / sK
            rows.append((f"{m.name} {n}x{n}", len(m.faces), name, 1e3 * _med(ts), _med(eH), _med(eK)))
    log("  optional curvature rows: " + (", ".join(sorted({r[2] for r in rows})) or "none"))
    return rows, notes


#: arguments for the other benchmarks of ``bench`` per mode (None: not run in that mode)
OTHER_ARGS = {
    "preview": {"full": (), "quick": ("--rays", "64,128", "--repeat", "5"), "tiny": None},
}
#: benchmarks the report runs in their own sections (or that are the report)
OWN_SECTIONS = ("all", "curvature", "caustics")


def run_other_benchmarks(cfg: Config, log):
    """Every other benchmark of ``bench`` (e.g. ``preview``), its output captured as is."""
    from . import BENCHMARKS
    from . import main as bench_main

    out = []
    for name in BENCHMARKS:
        if name in OWN_SECTIONS:
            continue
        args = OTHER_ARGS.get(name, {}).get(cfg.mode, ())
        if args is None:
            out.append({"name": name, "text": None, "note": f"not run in {cfg.mode} mode"})
            continue
        text, rc, dt = _capture(bench_main, [name, *args])
        log(f"  bench {name} {' '.join(args)}: {dt:.0f} s (exit {rc})")
        out.append({"name": name, "text": text, "rc": rc, "seconds": dt, "args": list(args)})
    return out


def run_bench_caustics(cfg: Config, log):
    import importlib.util

    if cfg.caustics_args is None:
        return {"text": None, "note": "skipped in this mode"}
    if importlib.util.find_spec(f"{__package__}.caustics") is None:
        return {"text": None, "note": "caustic_addon/bench/caustics.py does not exist in this checkout yet"}
    from . import caustics

    text, rc, dt = _capture(caustics.main, list(cfg.caustics_args))
    log(f"  bench caustics {' '.join(cfg.caustics_args)}: {dt:.0f} s")
    return {"text": text, "rc": rc, "seconds": dt, "args": list(cfg.caustics_args)}


# ---------------------------------------------------------------------------------------------
# plots

COLORS = {OURS: "tab:red", PHOTON: "tab:blue", PHOTON_S: "tab:cyan", MNEE: "tab:green", PT: "tab:olive"}


def _color(fam):
    if fam.startswith(OURS):
        return {"numpy": "tab:red", "moderngl": "tab:purple", "blender": "tab:pink"}.get(
            fam[len(OURS) + 2 : -1], "tab:red"
        )
    return COLORS.get(fam, "k")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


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


def plot_growth(gr, path):
    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(13, 7))
    sets = [
        ("caustic bake against rays", "rays", [(n, t, m) for n, t, m in gr["rays"]], {"sphere": None}),
        ("caustic bake against glass triangles", "glass triangles", None, None),
        ("mesh curvature against faces", "faces", [(n, t, m) for n, t, m in gr["faces"]], {"sphere": None}),
    ]
    for j, (title, xl, pts, _) in enumerate(sets):
        if j == 1:
            groups = {}
            for kind, n, t, m in gr["tris"]:
                groups.setdefault(kind, []).append((n, t, m))
        else:
            groups = {"": pts}
        for kind, g in groups.items():
            if not g:
                continue
            n = np.array([x[0] for x in g], float)
            t = np.array([x[1] for x in g], float)
            m = np.array([x[2] for x in g], float)
            st, sm = loglog_slope(n, t), loglog_slope(n, m)
            lt = f"{kind} slope {st:.2f}" if np.isfinite(st) else f"{kind} (one point)"
            lm = f"{kind} slope {sm:.2f}" if np.isfinite(sm) else f"{kind} (one point)"
            axes[0, j].loglog(n, t, "o-", label=lt.strip())
            axes[1, j].loglog(n, np.maximum(m, 1e-3), "o-", label=lm.strip())
        for i, yl in enumerate(("seconds", "peak traced MiB")):
            ax = axes[i, j]
            if len(ax.lines):
                n0 = ax.lines[0].get_xdata()
                y0 = ax.lines[0].get_ydata()
                ax.loglog(n0, y0[-1] * n0 / n0[-1], ":", color="gray", label="slope 1")
            ax.set_xlabel(xl)
            ax.set_ylabel(yl)
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=7)
        axes[0, j].set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=75)
    plt.close(fig)


# ---------------------------------------------------------------------------------------------
# markdown


def _pct(x):
    return "–" if x is None or not np.isfinite(x) else f"{100 * x:.2f}%"


def _sec(x):
    if x is None or not np.isfinite(x):
        return "–"
    return f"{x * 1e3:.0f} ms" if x < 1 else f"{x:.2f} s"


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


def write_markdown(path, cfg, ctx):
    L = []
    L.append("# Benchmarks: speed against error\n")
    L.append(
        f"Generated by `{ctx['command']}` on {ctx['date']} in {ctx['seconds']:.0f} s "
        f"(mode: {cfg.mode}). Every number below comes from that one run; regenerate with `make bench`.\n"
    )
    if cfg.mode != "full":
        L.append(
            f"> **{cfg.mode} mode**: small textures and budgets for checking; not the figures to quote.\n"
        )
    L.append("## Machine and versions\n")
    L.append("| | |\n|---|---|")
    for k, v in {**ctx["machine"], **ctx["versions"]}.items():
        L.append(f"| {k} | {v} |")
    L.append("")
    L.append("## Headlines\n")
    for h in ctx["headlines"]:
        L.append(f"- {h}")
    if ctx.get("tt_headline"):
        L.append(f"- {ctx['tt_headline']}")
    L.append("")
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
    gr = ctx.get("growth")
    if gr:
        L.append("## Growth\n")
        L.append(f"Command: `{ctx['command']}` (section `growth`).\n")
        L.append(
            "Seconds and memory from one call under `tracemalloc` (the bake's work is in a few large "
            "numpy arrays, so tracing costs little time): its peak traced allocation (numpy and Python "
            "allocations; Embree's BVH, allocated in C++, is not counted) above what was traced "
            "before the call. "
            "Slopes: least squares on log–log over the three largest sizes (1 = linear).\n"
        )
        L.append(f"Caustic bake against rays (sphere-point, {cfg.growth_rays_size}² texels, numpy):\n")
        L.append("| rays | seconds | peak MiB |\n|---|---|---|")
        for n, t, m in gr["rays"]:
            L.append(f"| {int(round(np.sqrt(n)))}² | {t:.3f} | {m:.1f} |")
        L.append(
            f"\nslope: time {loglog_slope([x[0] for x in gr['rays']], [x[1] for x in gr['rays']]):.2f}, "
            f"memory {loglog_slope([x[0] for x in gr['rays']], [x[2] for x in gr['rays']]):.2f}\n"
        )
        L.append(
            f"Caustic bake against glass triangles ({cfg.growth_tris_rays}² rays, 128² texels; UV "
            "spheres, and the bunny "
            "subdivided by midpoint subdivision, 4× per level):\n"
        )
        L.append("| glass | triangles | seconds | peak MiB |\n|---|---|---|---|")
        for kind, n, t, m in gr["tris"]:
            L.append(f"| {kind} | {n} | {t:.3f} | {m:.1f} |")
        for kind in sorted({x[0] for x in gr["tris"]}):
            g = [x for x in gr["tris"] if x[0] == kind]
            if len(g) >= 2:
                L.append(
                    f"\n{kind} slope: time {loglog_slope([x[1] for x in g], [x[2] for x in g]):.2f}, "
                    f"memory {loglog_slope([x[1] for x in g], [x[3] for x in g]):.2f}"
                )
        L.append("\nMesh-space curvature (`vertex_curvature`, H and K) against faces (UV spheres):\n")
        L.append("| faces | ms | peak MiB |\n|---|---|---|")
        for n, t, m in gr["faces"]:
            L.append(f"| {n} | {1e3 * t:.1f} | {m:.1f} |")
        L.append(
            f"\nslope: time {loglog_slope([x[0] for x in gr['faces']], [x[1] for x in gr['faces']]):.2f}, "
            f"memory {loglog_slope([x[0] for x in gr['faces']], [x[2] for x in gr['faces']]):.2f}\n"
        )
        for n in gr.get("notes", []):
            L.append(f"- note: {n}")
        for f in ctx["figs"].get("growth", []):
            L.append(f"![growth]({f})")
        L.append("")
    cv = ctx.get("curvature")
    if cv:
        L.append("## Curvature\n")
        L.append(
            f"Command: `python -m caustic_addon bench curvature {' '.join(cv['args'])}` "
            f"({cv['seconds']:.0f} s)\n"
        )
        L.append("```\n" + cv["text"].rstrip() + "\n```\n")
        for f in ctx["figs"].get("curvature", []):
            L.append(f"![curvature]({f})")
        opt_rows, opt_notes = ctx.get("curvature_optional", ([], []))
        if opt_rows:
            L.append(
                "\nOptional libraries (median of 3 calls; median |error| / max|truth| over "
                "interior vertices; "
                "trimesh's measures are integrals over a ball of radius two edge lengths, divided "
                "by its disk area):\n"
            )
            L.append("| mesh | faces | method | ms | H error | K error |\n|---|---|---|---|---|---|")
            for r in opt_rows:
                L.append(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]:.1f} | {r[4]:.2e} | {r[5]:.2e} |")
        for n in opt_notes:
            L.append(f"- {n}")
        L.append("")
    bc = ctx.get("bench_caustics")
    if bc is not None:
        L.append("## bench caustics\n")
        if bc.get("text") is not None:
            L.append(
                f"Command: `python -m caustic_addon bench caustics {' '.join(bc['args'])}` "
                f"({bc['seconds']:.0f} s)\n"
            )
            L.append("```\n" + bc["text"].rstrip() + "\n```\n")
            if "--quick" in bc["args"] and cfg.mode == "full":
                L.append(
                    "(`--quick` inside the report: the full mode's 256² reference of 2 × 5792² photons takes "
                    "minutes on two cores when it is not cached, which the 15-minute budget does not hold.)\n"
                )
        else:
            L.append(f"Not run: {bc['note']}.\n")
    for ob in ctx.get("other", []):
        L.append(f"## bench {ob['name']}\n")
        if ob.get("text") is None:
            L.append(f"Not run: {ob['note']}.\n")
            continue
        L.append(
            f"Command: `python -m caustic_addon bench {ob['name']} {' '.join(ob['args'])}`".rstrip()
            + f" ({ob['seconds']:.0f} s, exit status {ob['rc']})\n"
        )
        L.append("```\n" + ob["text"].rstrip() + "\n```\n")
    Path(path).write_text("\n".join(L) + "\n")


# ---------------------------------------------------------------------------------------------


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m caustic_addon bench all", description=__doc__.split("\n")[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true", help="a check run (< 3 min on 2 cores)")
    g.add_argument("--tiny", action="store_true", help="the smoke test's mode (seconds; numbers meaningless)")
    ap.add_argument("--out", metavar="MD", default=None, help="markdown path (default docs/benchmarks.md)")
    ap.add_argument(
        "--skip",
        default="",
        help="comma-separated sections to leave out: caustics,temporal,growth,curvature,bench-caustics,other",
    )
    args = ap.parse_args(argv)
    mode = "tiny" if args.tiny else "quick" if args.quick else "full"
    cfg = MODES[mode]
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    md = Path(args.out) if args.out else REPO / "docs" / "benchmarks.md"
    figdir = md.parent / md.stem
    figdir.mkdir(parents=True, exist_ok=True)
    log = Log()
    command = "python -m caustic_addon bench all" + {"full": "", "quick": " --quick", "tiny": " --tiny"}[mode]
    ctx = {
        "command": command,
        "date": _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z"),
        "machine": machine_info(),
        "versions": versions(),
        "scenes": [],
        "figs": {},
        "headlines": [],
    }
    log(f"bench all ({mode}) -> {md}")
    backends, ctx["backend_notes"] = _ours_backends(log)
    rel = lambda p: os.path.relpath(p, md.parent)  # noqa: E731
    if "caustics" not in skip:
        from . import cycles_ref

        if cycles_ref.available() is None:
            ctx["units"] = {}
            for name in ("sphere-point", "sphere-sun30"):
                ctx["units"][name] = cycles_ref.unit_check(
                    S.make_scene(name),
                    size=min(cfg.size, 32),
                    samples=4,
                    radius=cfg.radius,
                    sun_angle=np.radians(cfg.sun_angle_deg),
                )
            log("  units: " + ", ".join(f"{k} {v[0]:.4f}" for k, v in ctx["units"].items()))
        for name in cfg.scenes:
            sc = run_scene(name, cfg, backends, log)
            sc["size"] = cfg.size
            p1 = figdir / f"{name}_error_time.png"
            p2 = figdir / f"{name}_images.png"
            plot_error_time(sc, p1)
            plot_images(sc, cfg, p2)
            ctx["figs"][name] = [rel(p1), rel(p2)]
            h = headline(sc, cfg)
            if h:
                ctx["headlines"].append(h)
            for pts in sc["points"].values():
                for p in pts:
                    p.pop("image", None)
            sc.pop("images", None)
            ctx["scenes"].append(sc)
    if "temporal" not in skip:
        log(f"temporal: {cfg.tt_frames} frames of {cfg.tt_scene}")
        tt = run_temporal(cfg, backends, log)
        p = figdir / "temporal.png"
        plot_temporal(tt, p)
        ctx["figs"]["temporal"] = [rel(p)]
        ctx["temporal"] = tt
        st = tt["stats"]
        if OURS in st and PHOTON in st:
            parts = [
                f"ours {_pct(_med(st[OURS]['excess']))}",
                f"photon histogram {_pct(_med(st[PHOTON]['excess']))}",
            ]
            if MNEE in st:
                parts.append(f"Cycles MNEE {_pct(_med(st[MNEE]['excess']))}")
            ctx["tt_headline"] = (
                f"**turntable** ({tt['scene']}, equal time per frame): frame-to-frame flicker "
                "(change not explained by "
                f"the motion) "
                + ", ".join(parts)
                + f" (errors against the frame's reference: ours {_pct(_med(st[OURS]['err']))}, photon "
                f"histogram {_pct(_med(st[PHOTON]['err']))}; reference noise {_pct(tt['ref_noise'])})."
            )
    if "curvature" not in skip:
        log("curvature")
        p = figdir / "curvature.png"
        ctx["curvature"] = run_curvature(cfg, p, log)
        if p.exists():
            ctx["figs"]["curvature"] = [rel(p)]
        ctx["curvature_optional"] = optional_curvature_rows(cfg, log)
    if "bench-caustics" not in skip:
        ctx["bench_caustics"] = run_bench_caustics(cfg, log)
    if "other" not in skip:
        ctx["other"] = run_other_benchmarks(cfg, log)
    if "growth" not in skip:
        log("growth")
        gr = run_growth(cfg, log)
        p = figdir / "growth.png"
        plot_growth(gr, p)
        ctx["figs"]["growth"] = [rel(p)]
        ctx["growth"] = gr
    ctx["seconds"] = time.perf_counter() - log.t0
    try:
        import resource

        ru = resource.getrusage(resource.RUSAGE_SELF)
        ctx["machine"]["this run: wall, CPU (user + sys) seconds"] = (
            f"{ctx['seconds']:.0f} s, {ru.ru_utime + ru.ru_stime:.0f} s"
        )
        ctx["machine"]["load average (1, 5, 15 min) at the end"] = ", ".join(
            f"{x:.2f}" for x in os.getloadavg()
        )
    except (ImportError, OSError):
        pass
    write_markdown(md, cfg, ctx)
    log(f"wrote {md} and {len(list(figdir.glob('*.png')))} PNGs in {figdir}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

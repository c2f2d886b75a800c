"""The caustic bake's entry point: ``bake_caustics(scene, settings, backend=...)``.

``backend``: ``'numpy'`` is the CPU bake with exact intersections and exact texel coverage
(:mod:`caustic_addon.core.caustics`). ``'auto'``, ``'moderngl'`` and ``'blender'`` name the GPU
passes (``caustic_addon.gpu.passes.caustics``): ``'auto'`` runs them on the host
:func:`caustic_addon.gpu.host.get_host` finds (Blender's gpu inside Blender, else moderngl) and the
numpy bake where no host can draw; a scene the GPU passes do not handle (a receiver that is not a
plane with an affine UV map) is baked with numpy, with a note in ``BakeResult.extra['note']``.
So is, under ``'auto'``, a glass the GPU passes cannot follow exactly: a ray from the light
crosses it more than twice (measured on the GPU), a mirror (light may meet it again), or total
internal reflection carrying more than 1% of the landed light on 48^2 probe rays (the GPU passes
drop it, the numpy bake follows it); the note says which. An explicit GPU backend bakes it
anyway and says so in ``extra['note']`` and ``extra['warning']`` (shown in the Blender report).
Hosts are made once per process and kept.

A light with extent (a radius, a sun's angle, an area light) is baked as light samples, each an
ideal light baked as above, summed (:mod:`caustic_addon.core.lights`); ``extra['light_samples']``
says how many. A light without extent is one bake, as before.
"""

from __future__ import annotations

from .core.scene import BakeResult, BakeSettings, CausticScene, SceneError

__all__ = ["bake_caustics", "BACKENDS"]

BACKENDS = ("numpy", "auto", "moderngl", "blender")


def bake_caustics(
    scene: CausticScene, settings: BakeSettings | None = None, backend: str = "numpy"
) -> BakeResult:
    """Bake the caustic of ``scene`` into its receiver's UV space (W/m^2 per texel)."""
    settings = settings or BakeSettings()
    if backend not in BACKENDS:
        raise ValueError(f"unknown caustic backend {backend!r}: use one of {', '.join(BACKENDS)}")
    from .core.lights import bake_lights

    return bake_lights(scene, settings, lambda sc, st: _bake_one(sc, st, backend))


def _bake_one(scene: CausticScene, settings: BakeSettings, backend: str) -> BakeResult:
    """One ideal light's bake on ``backend``."""
    if backend != "numpy":
        host = _host(backend)
        if host is not None:
            from .gpu.passes.caustics import bake_caustics_gpu

            auto = backend == "auto"
            why = _mirror(scene) if auto else None
            if why is None:
                # the GPU passes' own check first (light-view depth complexity: concave glass)
                r = bake_caustics_gpu(scene, settings, host, fallback=auto)
                why = _gpu_drops_tir(scene) if auto and r.backend != "numpy" else None
                if why is None:
                    return r
            from .core import caustics

            result = caustics.bake_caustics(scene, settings)
            result.backend = "numpy"
            result.extra["note"] = f"GPU passes skipped ({why}); baked with numpy instead"
            return result
    from .core import caustics

    result = caustics.bake_caustics(scene, settings)
    result.backend = "numpy"
    return result


#: share of the landed light (on the probe rays) on TIR paths, which the GPU passes drop, above
#: which 'auto' bakes with numpy
GPU_WRONG_SHARE = 0.01


def _mirror(scene: CausticScene) -> str | None:
    """A mirror: today's GPU passes stop after one reflection, light may meet it again."""
    if any(g.model == "MIRROR" for g in scene.glasses):
        return (
            "a mirror: reflected light may meet the mirror or glass again, the GPU passes stop "
            "after one reflection"
        )
    return None


def _gpu_drops_tir(scene: CausticScene, probe: int = 48) -> str | None:
    """Total internal reflection that the GPU passes drop (their depth check does not see it: a
    prism guiding light by TIR has depth 2): ``probe`` x ``probe`` rays of TRANSPORT.md (the
    numpy tracer); None unless the paths with TIR carry more than ``GPU_WRONG_SHARE`` of the
    light that lands (a ray grazing a ball's silhouette may meet TIR: that changes nothing)."""
    import numpy as np

    from .core import caustics as cc
    from .core import transport as tp

    sc = scene.localized()
    G = tp.prepare_glass(sc.glasses)
    R = tp.prepare_receivers([sc.receiver])
    frame = cc.fit_light_frame(sc.light, sc.glasses, G.tracer)
    g = np.linspace(-1.0, 1.0, probe)
    s, t = np.meshgrid(g, g)
    rec = tp.trace(G, R, *frame.rays(s.ravel(), t.ravel()), 1)
    landed = rec.weight[:, 1]
    tir = ((rec.events % 8 == tp.TIR) & (rec.events >= 0)).any(axis=1)
    share = float(landed[tir].sum()) / max(float(landed.sum()), 1e-300)
    if share > GPU_WRONG_SHARE:
        return (
            f"total internal reflection carries {100 * share:.0f}% of the light that lands: the numpy "
            "bake follows it, the GPU passes drop it"
        )
    return None


_HOSTS: dict = {}


def _host(backend: str):
    """The GPU host for ``backend`` (kept per process); None for 'auto' where none can draw."""
    from .gpu.host import GPUUnavailable, get_host

    if backend not in _HOSTS:
        try:
            _HOSTS[backend] = get_host(backend)
        except GPUUnavailable:
            if backend != "auto":
                raise
            _HOSTS[backend] = None
    return _HOSTS[backend]


__all__ += ["SceneError"]

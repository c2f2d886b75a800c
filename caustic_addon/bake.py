"""The caustic bake's entry point: ``bake_caustics(scene, settings, backend=...)``.

``backend``: ``'numpy'`` is the CPU bake with exact intersections and exact texel coverage
(:mod:`caustic_addon.core.caustics`). ``'auto'``, ``'moderngl'`` and ``'blender'`` name the GPU
passes (:mod:`caustic_addon.gpu.passes.caustics`: the same transport, exact hits on the glass's
BVH, exact deposit): ``'auto'`` runs them on the host :func:`caustic_addon.gpu.host.get_host` finds
(Blender's gpu inside Blender, else moderngl). The choice between numpy and a GPU host is made
here, once: a scene the GPU passes do not take (flat receivers with affine UV maps on more than
one plane: the GPU path search extends one plane past its outline; receivers of any shape, and
several at once, it takes), or ``'auto'`` where no host can draw, is baked with numpy, with a note
in ``BakeResult.extra['note']`` saying why. Hosts are made once per process and kept.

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

    # one light's samples are baked side by side where they are numpy bakes (not on a GPU host:
    # its context belongs to this thread)
    return bake_lights(
        scene, settings, lambda sc, st: _bake_one(sc, st, backend), together=_numpy_bakes(scene, backend)
    )


def _numpy_bakes(scene: CausticScene, backend: str) -> bool:
    """Whether :func:`_bake_one` bakes ``scene`` (any of its lights' samples) with numpy."""
    if backend == "numpy" or _host(backend) is None:
        return True
    from .gpu.passes.caustics import supported

    return supported(scene) is not None


def _bake_one(scene: CausticScene, settings: BakeSettings, backend: str) -> BakeResult:
    """One ideal light's bake on ``backend``."""
    note = None
    if backend != "numpy":
        host = _host(backend)
        if host is None:
            note = "no GPU host can draw here; baked with numpy"
        else:
            from .gpu.passes.caustics import bake_caustics_gpu, supported

            if not scene.glasses:
                raise SceneError("No glass to bake.")
            why = supported(scene)
            if why is None:
                return bake_caustics_gpu(scene, settings, host)
            note = f"GPU passes skipped ({why}); baked with numpy instead"
    from .core import caustics

    result = caustics.bake_caustics(scene, settings)
    result.backend = "numpy"
    if note:
        result.extra["note"] = note
    return result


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

"""The caustic bake's entry point: ``bake_caustics(scene, settings, backend=...)``.

``backend``: ``'numpy'`` is the CPU bake with exact intersections and exact texel coverage
(:mod:`caustic_addon.core.caustics`). ``'auto'``, ``'moderngl'`` and ``'blender'`` name the GPU
passes (``caustic_addon.gpu.passes.caustics``); until those land, ``'auto'`` runs the numpy bake
and the two GPU names raise :class:`NotImplementedError`.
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
    if backend in ("moderngl", "blender"):
        raise NotImplementedError(
            f"the GPU caustic passes ({backend}) are not written yet; use backend='numpy'"
        )
    from .core import caustics

    result = caustics.bake_caustics(scene, settings)
    result.backend = "numpy"
    return result


__all__ += ["SceneError"]

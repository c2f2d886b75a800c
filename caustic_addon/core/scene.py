"""The caustic scene as plain arrays: what the Blender glue extracts and every bake consumes.

Units and conventions (DESIGN §2): world space in metres, right-handed, Blender's axes. A point or
spot light of power P [W] has radiant intensity I = P / (4 pi) W/sr (a spot limits it to its cone,
with a smooth blend); a sun of strength S [W/m^2] gives irradiance S on a surface facing it. A
caustic image holds texel-averaged irradiance [W/m^2]: flux landing in a texel over the texel's
world-space area.

Everything is float64 here. :meth:`CausticScene.localized` moves the scene to a local origin (the
glass's bounding-box centre) so that what reaches float32 (the GPU) is small numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

__all__ = ["Light", "Glass", "Receiver", "CausticScene", "BakeSettings", "BakeResult", "SceneError"]

LIGHT_KINDS = ("POINT", "SPOT", "SUN")
GLASS_MODELS = ("SOLID", "SHEET", "MIRROR")


class SceneError(ValueError):
    """The scene cannot be baked; the message is one sentence for a user."""


def _f64(a, shape_tail, what):
    a = np.asarray(a, dtype=np.float64)
    if a.shape[-len(shape_tail) :] != shape_tail:
        raise SceneError(f"{what} must have shape (..., {', '.join(map(str, shape_tail))}), got {a.shape}.")
    if not np.isfinite(a).all():
        raise SceneError(f"{what} has NaN or infinite values.")
    return a


@dataclass
class Light:
    """One light. ``direction`` is where the light travels (spot axis, sun rays), unit length."""

    kind: str
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    direction: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -1.0]))
    power: float = 1000.0  #: W, point and spot
    strength: float = 1.0  #: W/m^2, sun
    spot_size: float = np.pi / 4  #: full cone angle [rad], spot
    spot_blend: float = 0.15  #: Blender's spot blend in [0, 1], spot
    color: np.ndarray = field(default_factory=lambda: np.ones(3))
    name: str = "Light"

    def __post_init__(self):
        if self.kind not in LIGHT_KINDS:
            raise SceneError(f"Light '{self.name}' is a {self.kind.lower()} light; use a point, spot or sun.")
        self.position = _f64(self.position, (3,), f"Light '{self.name}' position")
        d = _f64(self.direction, (3,), f"Light '{self.name}' direction")
        n = np.linalg.norm(d)
        if n == 0:
            raise SceneError(f"Light '{self.name}' has no direction.")
        self.direction = d / n
        self.color = _f64(self.color, (3,), f"Light '{self.name}' colour")

    @property
    def intensity(self) -> float:
        """Radiant intensity I = P / (4 pi) [W/sr] on the axis (point and spot)."""
        return float(self.power) / (4.0 * np.pi)

    def spot_factor(self, directions) -> np.ndarray:
        """Fraction of ``intensity`` sent along unit ``directions`` (1 for a point light).

        Blender's spot: zero outside the half angle, a smoothstep ramp over the inner ``blend``
        part of the cone (in the cosine of the angle).
        """
        d = np.asarray(directions, dtype=np.float64)
        if self.kind != "SPOT":
            return np.ones(d.shape[:-1])
        cos_t = d @ self.direction
        half = 0.5 * self.spot_size
        outer = np.cos(half)
        spotmask = np.clip((cos_t - outer) / max(self.spot_blend * (1.0 - outer), 1e-12), 0.0, 1.0)
        smooth = spotmask * spotmask * (3.0 - 2.0 * spotmask)
        return np.where(cos_t > outer, smooth if self.spot_blend > 0 else 1.0, 0.0)


@dataclass
class Glass:
    """A refracting (or reflecting) mesh in world space with smooth vertex normals.

    ``ior`` is one index or three (R, G, B) for dispersion; ``absorption`` is Ka [1/m] per
    channel (Beer-Lambert, E = E0 exp(-Ka d) along the inside path); ``model`` says which optics
    run: ``SOLID`` (two interfaces, in and out), ``SHEET`` (one open surface: refract once, as a
    water surface), ``MIRROR`` (reflect).
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray | None = None
    ior: np.ndarray | float = 1.5
    absorption: np.ndarray | float = 0.0
    color: np.ndarray = field(default_factory=lambda: np.ones(3))
    model: str = "SOLID"
    name: str = "Glass"

    def __post_init__(self):
        if self.model not in GLASS_MODELS:
            raise SceneError(f"Glass '{self.name}' has unknown model {self.model!r}.")
        self.vertices = _f64(self.vertices, (3,), f"Glass '{self.name}' vertices")
        self.faces = np.asarray(self.faces, dtype=np.int64)
        if self.vertices.shape[0] == 0 or self.faces.size == 0:
            raise SceneError(f"Glass '{self.name}' has no faces.")
        if self.normals is not None:
            self.normals = _f64(self.normals, (3,), f"Glass '{self.name}' normals")
        self.ior = np.broadcast_to(np.asarray(self.ior, dtype=np.float64), (3,)).copy()
        self.absorption = np.broadcast_to(np.asarray(self.absorption, dtype=np.float64), (3,)).copy()
        self.color = _f64(self.color, (3,), f"Glass '{self.name}' colour")
        if (self.ior <= 0).any():
            raise SceneError(f"Glass '{self.name}' has a non-positive IOR.")

    @property
    def dispersive(self) -> bool:
        return not np.allclose(self.ior, self.ior[0])


@dataclass
class Receiver:
    """The mesh the caustic lands on, with its active UV map per face corner (Blender's loops)."""

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray  #: (m, 3, 2) per face corner
    name: str = "Receiver"

    def __post_init__(self):
        self.vertices = _f64(self.vertices, (3,), f"Receiver '{self.name}' vertices")
        self.faces = np.asarray(self.faces, dtype=np.int64)
        if self.faces.size == 0:
            raise SceneError(f"Receiver '{self.name}' has no faces.")
        self.uv = _f64(self.uv, (3, 2), f"Receiver '{self.name}' UVs")
        if self.uv.shape[0] != self.faces.shape[0]:
            raise SceneError(f"Receiver '{self.name}' needs one UV per face corner.")

    def plane(self, rtol: float = 1e-9):
        """``(point, unit normal)`` if every vertex lies on one plane, else None."""
        used = self.vertices[np.unique(self.faces)]
        c = used.mean(axis=0)
        _, s, vt = np.linalg.svd(used - c, full_matrices=False)
        extent = s[0] if s[0] > 0 else 1.0
        if s[-1] <= rtol * extent:
            n = vt[-1]
            p = self.vertices[self.faces[0]]
            face_n = np.cross(p[1] - p[0], p[2] - p[0])
            if face_n @ n < 0:
                n = -n
            return c, n
        return None


@dataclass
class CausticScene:
    glasses: list[Glass]
    light: Light
    receiver: Receiver
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))  #: world position of local 0

    def localized(self) -> CausticScene:
        """The same scene about a local origin (the glass's bounding-box centre).

        Positions move by -origin in float64; directions and everything else are unchanged, and
        ``origin`` records the shift (images do not depend on it).
        """
        allv = np.concatenate([g.vertices for g in self.glasses])
        o = 0.5 * (allv.min(axis=0) + allv.max(axis=0))
        glasses = [replace(g, vertices=g.vertices - o) for g in self.glasses]
        light = replace(self.light, position=self.light.position - o)
        receiver = replace(self.receiver, vertices=self.receiver.vertices - o)
        return CausticScene(glasses, light, receiver, origin=self.origin + o)


@dataclass
class BakeSettings:
    rays: int = 512  #: ray grid is rays x rays
    size: int = 256  #: texture is size x size
    epsilon: float = 1e-6  #: eq. 10's regulariser, relative to a cell's flux density (see README)
    dispersion: bool = False
    supersample: int = 4  #: texel coverage samples per axis where the bake rasterises
    margin: int = 0  #: pixels to dilate the baked image by (islands' borders)


@dataclass
class BakeResult:
    image: np.ndarray  #: (size, size, 3) float32 irradiance [W/m^2]; row 0 is v = 0
    flux_emitted: float  #: W that left the light toward the glass
    flux_received: float  #: W that reached the receiver through the glass
    flux_dropped: float  #: W of ray cells dropped (split across faces, missed, TIR)
    seconds: float = 0.0
    rays: int = 0
    size: int = 0
    backend: str = "numpy"
    extra: dict = field(default_factory=dict)
    #: W reflected away (Fresnel) or absorbed inside: received + dropped + lost = emitted
    flux_lost: float = 0.0

"""The caustic scene as plain arrays: what the Blender glue extracts and every bake consumes.

Units and conventions (DESIGN §2): world space in metres, right-handed, Blender's axes. A point or
spot light of power P [W] has radiant intensity I = P / (4 pi) W/sr (a spot limits it to its cone,
with a smooth blend); a sun of strength S [W/m^2] gives irradiance S on a surface facing it. A
caustic image holds texel-averaged irradiance [W/m^2]: flux landing in a texel over the texel's
world-space area.

Lights with extent are emitted as Cycles emits them (measured against Cycles in
tests/test_light_units.py; :mod:`caustic_addon.core.lights` samples them for the bake): a point or
spot light of radius r is a sphere of uniform radiance L = P / (4 pi^2 r^2) (``soft_falloff`` off)
or, with Blender's default Soft Falloff, a disk of that radiance facing the lit point; a spot's
blend applies to each direction it emits along; a sun of angle a is a cone of directions of
radiance S / (pi sin^2(a/2)); an area light of power P and area A is a one-sided Lambertian
emitter of flux P (radiance L = P / (pi A)), times Blender's spread profile (which keeps the flux).

Everything is float64 here. :meth:`CausticScene.localized` moves the scene to a local origin (the
glass's bounding-box centre) so that what reaches float32 (the GPU) is small numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .tracing import bounds

__all__ = [
    "Light",
    "spread_profile",
    "Glass",
    "Receiver",
    "CausticScene",
    "BakeSettings",
    "BakeResult",
    "SceneError",
]

LIGHT_KINDS = ("POINT", "SPOT", "SUN", "AREA")
AREA_SHAPES = ("SQUARE", "RECTANGLE", "DISK", "ELLIPSE")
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
    """One light. ``direction`` is where the light travels (spot axis, sun rays, the side an area
    light emits to), unit length.

    The extent fields default to today's ideal lights (radius 0, angle 0): such a light is a point
    or a single direction. ``AREA``: ``size`` x ``size_y`` metres in the world (the object's scale
    applied) along ``axis_u`` and ``axis_v = cross(-direction, axis_u)`` (Blender's local X and Y),
    ``power`` is Blender's power P. A ``POINT`` light with ``area_patch`` set is a piece of an area
    light (one light sample): it emits with a cosine about ``direction`` and the area light's
    ``spread``, and ``power`` is its flux.
    """

    kind: str
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    direction: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -1.0]))
    power: float = 1000.0  #: W, point, spot and area
    strength: float = 1.0  #: W/m^2, sun
    spot_size: float = np.pi / 4  #: full cone angle [rad], spot
    spot_blend: float = 0.15  #: Blender's spot blend in [0, 1], spot
    color: np.ndarray = field(default_factory=lambda: np.ones(3))
    name: str = "Light"
    radius: float = 0.0  #: m, point and spot (Blender's Radius, shadow_soft_size)
    soft_falloff: bool = True  #: point and spot: Blender's Soft Falloff (a disk facing the lit point)
    angle: float = 0.0  #: rad, sun: the angular diameter of its disk
    shape: str = "SQUARE"  #: area: one of AREA_SHAPES
    size: float = 0.0  #: m, area: world extent along axis_u
    size_y: float = 0.0  #: m, area: world extent along axis_v (square and disk: = size)
    spread: float = np.pi  #: rad, area: Blender's spread (pi: a plain Lambertian emitter)
    axis_u: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))  #: area: local X
    area_patch: bool = False  #: a POINT sample of an area light (cosine and spread profile)
    #: a light sample's stratum: (m, 3) world shifts [m] of its caustic across the receiver
    #: (perpendicular to the direction from the light to the glass), each deposited with 1/m of
    #: the flux; None: the caustic where it lands (see :mod:`caustic_addon.core.lights`)
    footprint: np.ndarray | None = None

    def __post_init__(self):
        if self.kind not in LIGHT_KINDS:
            raise SceneError(
                f"Light '{self.name}' is a {self.kind.lower()} light; use a point, spot, sun or area light."
            )
        self.position = _f64(self.position, (3,), f"Light '{self.name}' position")
        d = _f64(self.direction, (3,), f"Light '{self.name}' direction")
        n = np.linalg.norm(d)
        if n == 0:
            raise SceneError(f"Light '{self.name}' has no direction.")
        self.direction = d / n
        self.color = _f64(self.color, (3,), f"Light '{self.name}' colour")
        for what in ("radius", "angle", "size", "size_y", "spread", "power", "strength"):
            v = float(getattr(self, what))
            if not np.isfinite(v) or v < 0:
                raise SceneError(f"Light '{self.name}' has a negative or invalid {what.replace('_', ' ')}.")
        if self.kind == "AREA":
            if self.shape not in AREA_SHAPES:
                raise SceneError(f"Area light '{self.name}' has an unknown shape {self.shape!r}.")
            if self.shape in ("SQUARE", "DISK"):
                self.size_y = self.size
            if self.size <= 0 or self.size_y <= 0:
                raise SceneError(f"Area light '{self.name}' has no size; give it a size above zero.")
        u = _f64(self.axis_u, (3,), f"Light '{self.name}' axis")
        u = u - (u @ self.direction) * self.direction
        nu = np.linalg.norm(u)
        if nu < 1e-12:
            u = np.cross(self.direction, [1.0, 0.0, 0.0] if abs(self.direction[0]) < 0.9 else [0.0, 1.0, 0.0])
            nu = np.linalg.norm(u)
        self.axis_u = u / nu
        if self.footprint is not None:
            self.footprint = np.asarray(self.footprint, np.float64).reshape(-1, 3)

    @property
    def axis_v(self) -> np.ndarray:
        """Blender's local Y of an area light: Z x X with Z = -direction."""
        return np.cross(-self.direction, self.axis_u)

    @property
    def area(self) -> float:
        """m^2 of an area light (an ellipse is pi/4 of its rectangle)."""
        a = float(self.size) * float(self.size_y)
        return a * np.pi / 4 if self.shape in ("DISK", "ELLIPSE") else a

    @property
    def has_extent(self) -> bool:
        """Whether the light has a size (needs more than one light sample to bake)."""
        if self.kind == "AREA":
            return True
        if self.kind == "SUN":
            return self.angle > 0
        return self.radius > 0

    @property
    def intensity(self) -> float:
        """Radiant intensity I = P / (4 pi) [W/sr] on the axis (point and spot)."""
        return float(self.power) / (4.0 * np.pi)

    def spot_factor(self, directions) -> np.ndarray:
        """Fraction of ``intensity`` sent along unit ``directions`` (1 for a point light).

        Blender's spot: zero outside the half angle, a smoothstep ramp over the inner ``blend``
        part of the cone (in the cosine of the angle). An area patch: 4 cos(theta) times the spread
        profile (:func:`spread_profile`), so that its flux is ``power``.
        """
        d = np.asarray(directions, dtype=np.float64)
        if self.area_patch:
            return 4.0 * spread_profile(d @ self.direction, self.spread)
        if self.kind != "SPOT":
            return np.ones(d.shape[:-1])
        cos_t = d @ self.direction
        half = 0.5 * self.spot_size
        outer = np.cos(half)
        spotmask = np.clip((cos_t - outer) / max(self.spot_blend * (1.0 - outer), 1e-12), 0.0, 1.0)
        smooth = spotmask * spotmask * (3.0 - 2.0 * spotmask)
        return np.where(cos_t > outer, smooth if self.spot_blend > 0 else 1.0, 0.0)


def spread_profile(cos_t, spread: float) -> np.ndarray:
    """cos(theta) times Cycles' spread attenuation of an area light at angle theta from its normal.

    Cycles models a soft-box grid: the radiance is scaled by max(0, (tan h - tan theta) / (tan h - h))
    with h = spread / 2 (the third-order series 3 / h^3 below h = 0.05), which keeps the flux of
    every spread that of a plain Lambertian emitter: the integral of this over the hemisphere is
    pi. Spread pi: the plain cosine. Zero behind the emitter.
    """
    c = np.asarray(cos_t, dtype=np.float64)
    front = c > 0
    cc = np.where(front, c, 1.0)
    h = 0.5 * max(float(spread), 0.0)
    if h >= 0.5 * np.pi * (1 - 1e-7):
        att = np.ones_like(cc)
    elif h <= 0:
        raise SceneError("An area light with spread 0 emits along one direction only; give it a spread.")
    else:
        tan_t = np.sqrt(np.clip(1.0 - cc * cc, 0.0, None)) / cc
        norm = 1.0 / (np.tan(h) - h) if h > 0.05 else 3.0 / h**3
        att = np.clip((np.tan(h) - tan_t) * norm, 0.0, None)
    return np.where(front, cc * att, 0.0)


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
    """Glass, light and receiver. ``lights``: every light of a bake with several (each baked and
    summed); empty means just ``light``, and where it is given ``light`` is its first.
    ``receivers``: every receiver of a bake into several at once (each its own image, one pass of
    rays, the nearest hit wins: docs/TRANSPORT.md); empty means just ``receiver``, and where it is given
    ``receiver`` is its first."""

    glasses: list[Glass]
    light: Light
    receiver: Receiver
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))  #: world position of local 0
    lights: list[Light] = field(default_factory=list)
    receivers: list[Receiver] = field(default_factory=list)

    def __post_init__(self):
        if self.lights and self.light is not self.lights[0]:
            raise SceneError("CausticScene.light must be the first of CausticScene.lights.")
        if self.receivers and self.receiver is not self.receivers[0]:
            raise SceneError("CausticScene.receiver must be the first of CausticScene.receivers.")

    @property
    def all_lights(self) -> list[Light]:
        """Every light of the bake: ``lights``, or ``[light]``."""
        return list(self.lights) if self.lights else [self.light]

    @property
    def all_receivers(self) -> list[Receiver]:
        """Every receiver of the bake: ``receivers``, or ``[receiver]``."""
        return list(self.receivers) if self.receivers else [self.receiver]

    def localized(self) -> CausticScene:
        """The same scene about a local origin (the glass's bounding-box centre).

        Positions move by -origin in float64; directions and everything else are unchanged, and
        ``origin`` records the shift (images do not depend on it).
        """
        box = [bounds(g.vertices) for g in self.glasses]
        o = 0.5 * (np.min([lo for lo, _ in box], axis=0) + np.max([hi for _, hi in box], axis=0))
        glasses = [replace(g, vertices=g.vertices - o) for g in self.glasses]
        lights = [replace(L, position=L.position - o) for L in self.all_lights]
        recs = [replace(r, vertices=r.vertices - o) for r in self.all_receivers]
        return CausticScene(
            glasses,
            lights[0],
            recs[0],
            origin=self.origin + o,
            lights=lights if self.lights else [],
            receivers=recs if self.receivers else [],
        )


@dataclass
class BakeSettings:
    rays: int = 512  #: ray grid is rays x rays
    size: int = 256  #: texture is size x size
    epsilon: float = 1e-6  #: eq. 10's regulariser, relative to a cell's flux density (see README)
    dispersion: bool = False
    supersample: int = 4  #: texel coverage samples per axis where the bake rasterises
    margin: int = 0  #: pixels to dilate the baked image by (islands' borders)
    light_samples: int = 0  #: light samples per axis for a light with extent; 0: as the blur needs
    cap: int = 16  #: glass events per path before it ends (counted in the books as "cap")
    #: refine a ray cell while it would put more than this share of its flux in wrong texels
    tolerance: float = 1e-3
    depth: int = 4  #: quadtree levels of refinement below the coarse grid (rays / 4 per axis)


@dataclass
class BakeResult:
    image: np.ndarray  #: (size, size, 3) float32 irradiance [W/m^2]; row 0 is v = 0
    flux_emitted: float  #: W that left the light and reached the glass
    flux_received: float  #: W that reached the receiver through the glass
    #: W that reached the glass and then missed the receiver or the texture, hit the cap, grazed
    flux_dropped: float
    seconds: float = 0.0
    rays: int = 0
    size: int = 0
    backend: str = "numpy"
    extra: dict = field(default_factory=dict)
    #: W reflected away (Fresnel) or absorbed (Beer-Lambert, colour): received + dropped + lost =
    #: emitted, each counted on its own (the numpy bake's ``extra['books']`` has every cause)
    flux_lost: float = 0.0
    #: one image per receiver (``CausticScene.all_receivers``) of a bake into several; empty: ``[image]``
    images: list = field(default_factory=list)

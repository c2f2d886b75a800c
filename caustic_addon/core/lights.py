"""Lights with extent in the bake: stratified light samples, each a caustic of its own.

A point or spot light of radius r, a sun of angle a and an area light are baked as a set of ideal
lights, each baked by the one core bake (any backend) and summed; a light without extent is one
sample and the bake is exactly today's (the same call, bitwise).

The samples follow Cycles' emission models (measured in tests/test_light_units.py, see
:mod:`caustic_addon.core.scene`):

* **Point / spot, radius r**: a sphere (Soft Falloff off) sends along every direction what a disk
  of radius r perpendicular to it sends, at radiance L = P / (4 pi^2 r^2); a disk facing the lit
  point (Soft Falloff on) the same. The samples are points on the disk of radius r facing the
  glass (its bounding-box centre), stratified (k x k concentric strata, equal area), each an ideal
  point (or spot: the blend applies along each sample's own directions, as Cycles evaluates it)
  of power P / N. Their flux into the glass is scaled by one factor so that it matches the model's
  at the glass's distance d: the sphere's I / d^2 (exact inverse square), the soft disk's
  I / (d^2 + r^2), against the samples' mean of 1 / (d^2 + rho^2). What is left is the tilt of
  that disk seen from the glass's edge, of order (glass radius / d)^2 in the blur's shape.
* **Sun, angle a**: k x k directions stratified in solid angle over the cone of half angle a / 2,
  each a sun of strength L dOmega = 2 S / (N (1 + cos(a / 2))), so that a surface facing the sun
  gets S.
* **Area light**: points stratified over its rectangle or ellipse (per axis in proportion to the
  size), each a patch (``Light.area_patch``) of flux P / N that emits with a cosine and the
  light's spread about its normal.

How many: as many as the blur needs at the texel size. The blur on the receiver is estimated as
the light's angular extent seen from the glass times the glass-to-receiver distance (the image of
the light through the glass's centre); samples per axis ``k`` = blur / texel rounded up to an even
number (1 below a texel), at most ``MAX_PER_AXIS``; a curved receiver's distance is its farthest
point in the glass's cone from the light (widened to twice its angle).

Each sample stands for its stratum of the light (its *footprint*): on a plane receiver with an
affine UV chart, its caustic is deposited at m x m shifts (each 1/m^2 of its flux), the image on
the receiver of the m x m finer strata inside its stratum (their offsets from the sample, times
the receiver's distance over the light's: how the caustic moves as the light does, through the
glass's centre), m per axis so that they lie at most ``FOOTPRINT_SPACING`` texels apart. Where the
glass focuses the light (a ball's image of the light on the floor) each sample's caustic is a
sharp spot, and k x k such spots under a texel apart alias into texels unevenly (the 0.3 m disk
over the ball at 64^2 texels: 4 x 4 samples were 2.67 % L1 off the photon trace, the central
texels 6.5 % low); with the footprints they are (k m)^2 spots, for the cost of the deposit only
(0.81 %). On a curved receiver each sample lands once. The rays stay a budget: the
N samples together trace ``RAY_FACTOR`` times the ideal light's ``rays^2``, each
``rays * sqrt(RAY_FACTOR / N)`` per axis (at least ``MIN_RAYS``, at most ``rays``), so the cost of a
light with extent is about RAY_FACTOR bakes plus N bakes' fixed overhead (on the CPU the N bakes
run side by side, their traces batched: :func:`caustic_addon.core.caustics.bake_together`), until ``MIN_RAYS``
holds: coarser grids lose a little flux at the glass's silhouette (the core bake at 64^2 rays
through the ball receives 0.9 % less than at 512^2), and every sample's grid has the same
orientation, so the ray triangles' traces line up into streaks where they are long (a backdrop
far behind the glass; seen at 64^2 per sample, gone at 128^2). Large lights close to the glass
then cost more (the studio sample's 19-degree softbox: 144 samples of 128^2 rays). Measured
figures are in the README's *Lights* section and ``bench soft``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from .scene import BakeResult, CausticScene, Light, SceneError
from .transport import _affine_chart

__all__ = [
    "RAY_FACTOR",
    "LightPlan",
    "ideal_light",
    "plan_light",
    "light_samples",
    "bake_lights",
    "MAX_PER_AXIS",
    "MIN_RAYS",
]

MAX_PER_AXIS = 12  #: light samples per axis at most (N <= 144)
#: a sample's footprint: its caustic shifted over its stratum's image at most this far apart
FOOTPRINT_SPACING = 0.5  #: texels
#: shifts per axis at most (a rigid move over a larger stratum measured worse: see plan_light)
MAX_FOOTPRINT = 3
MIN_RAYS = 128  #: rays per axis of one light sample at least (or the whole budget, if smaller)
RAY_FACTOR = 1.5  #: a light with extent traces this many times the ideal light's ray budget


def _concentric_map(a, b):
    """Shirley-Chiu concentric map of [-1, 1]^2 onto the unit disk (area-preserving up to pi / 4)."""
    big = np.abs(a) > np.abs(b)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(big, a, b)
        phi = np.where(
            big, np.pi / 4 * b / np.where(a == 0, 1, a), np.pi / 2 - np.pi / 4 * a / np.where(b == 0, 1, b)
        )
    r = np.where((a == 0) & (b == 0), 0.0, r)
    return r * np.cos(phi), r * np.sin(phi)


def _concentric(k: int) -> np.ndarray:
    """One point per stratum of k x k equal-area strata of the unit disk (the concentric map of a
    k x k grid), (k*k, 2): each stratum's centroid, all scaled radially so that the set's mean r^2
    is the disk's 1/2 (the centroids alone would make the light's image too narrow by the strata's
    own spread: at k = 5 its variance by 8 %)."""
    m = 16  # sub-points per stratum and axis for its centroid
    sub = (np.arange(m) + 0.5) / m
    cells = (np.arange(k) / k) * 2 - 1.0
    A = (cells[:, None] + 2 * sub[None, :] / k).reshape(-1)  # (k*m,)
    a, b = np.meshgrid(A, A, indexing="ij")
    x, y = _concentric_map(a, b)
    x = x.reshape(k, m, k, m).mean(axis=(1, 3)).reshape(-1)
    y = y.reshape(k, m, k, m).mean(axis=(1, 3)).reshape(-1)
    r2 = float(np.mean(x * x + y * y))
    s = np.sqrt(0.5 / r2) if r2 > 0 else 1.0
    return np.stack([x * s, y * s], axis=1)


def _square(ku: int, kv: int) -> np.ndarray:
    """Centres of ku x kv cells of [-1, 1]^2, (ku*kv, 2), each axis with more than one cell scaled so
    that the set's mean square is the square's 1/3 (the centres' is (1 - 1/k^2) / 3)."""
    a = (2 * np.arange(ku) + 1) / ku - 1.0
    b = (2 * np.arange(kv) + 1) / kv - 1.0
    if ku > 1:
        a = a * np.sqrt(ku * ku / (ku * ku - 1.0))
    if kv > 1:
        b = b * np.sqrt(kv * kv / (kv * kv - 1.0))
    A, B = np.meshgrid(a, b, indexing="ij")
    return np.stack([A.reshape(-1), B.reshape(-1)], axis=1)


def _perp(w):
    w = np.asarray(w, float)
    h = np.array([1.0, 0.0, 0.0]) if abs(w[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(w, h)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(w, e1)


def _glass_sphere(glasses):
    v = np.concatenate([g.vertices[np.unique(g.faces)] for g in glasses])
    c = 0.5 * (v.min(axis=0) + v.max(axis=0))
    return c, float(np.sqrt(((v - c) ** 2).sum(axis=1).max())), v


def _texel_metres(receiver, size: int) -> float:
    """Side [m] of a texel on the receiver (its world area over its UV area, per texel)."""
    p = receiver.vertices[receiver.faces]
    wa = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum()
    e1 = receiver.uv[:, 1] - receiver.uv[:, 0]
    e2 = receiver.uv[:, 2] - receiver.uv[:, 0]
    ua = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum()
    if not (wa > 0 and ua > 0):
        return np.inf
    return float(np.sqrt(wa / (ua * size * size)))


def _receiver_distance(c, r, w, origin, receiver) -> float:
    """How far past the glass (centre ``c``, radius ``r``) the caustic lands, for the blur estimate.

    A planar receiver: the distance from ``c`` to its plane along the light's direction ``w``. A
    curved one: the farthest of its vertices and face centres inside the glass's cone from the light
    (``origin``; None for a sun: the glass's cylinder) widened to twice its angle, where the light the
    glass bends mostly goes; the nearest vertex if none is there."""
    v = receiver.vertices[np.unique(receiver.faces)]
    plane = receiver.plane()
    if plane is not None:
        p0, n = plane
        den = float(w @ n)
        if abs(den) > 1e-9:
            t = float((p0 - c) @ n) / den
            if t > 0:
                return t
    pts = np.concatenate([v, receiver.vertices[receiver.faces].mean(axis=1)])
    rel = pts - c
    along = rel @ w
    if origin is None:
        off = np.linalg.norm(rel - along[:, None] * w, axis=1)
        inside = (along > 0) & (off <= 2 * r)
    else:
        to = pts - origin
        dist = np.linalg.norm(to, axis=1)
        half = np.arcsin(min(1.0, r / max(float(np.linalg.norm(c - origin)), 1e-300)))
        cos_off = (to @ w) / np.maximum(dist, 1e-300)
        inside = (along > 0) & (cos_off >= np.cos(min(np.pi / 2, 2 * half)))
    if inside.any():
        return float(np.linalg.norm(rel[inside], axis=1).max())
    return float(np.linalg.norm(v - c, axis=1).min())


@dataclass
class LightPlan:
    """How a light is baked: its samples, how many per axis, rays per axis of each, and why."""

    samples: list
    per_axis: int
    rays: int
    blur: float  #: m, the blur the light's extent makes on the receiver (estimate)
    texel: float  #: m, a texel's side on the receiver
    footprint: int = 1  #: each sample's caustic deposited at footprint^2 shifts over its stratum

    @property
    def count(self) -> int:
        return len(self.samples)


def _check_outside(light: Light, glasses):
    """A light (or a part of it) inside the glass's bounding sphere is one sentence naming it: the
    core bake's own (inside the glass, or within its bounding sphere), else that its size reaches in."""
    if light.kind == "SUN":
        return
    c, r, _ = _glass_sphere(glasses)
    d = float(np.linalg.norm(c - light.position))
    reach = light.radius if light.kind != "AREA" else 0.5 * float(np.hypot(light.size, light.size_y))
    if d > r * (1 + 1e-9) + reach:
        return
    from .caustics import fit_light_frame
    from .tracing import MeshTracer

    if d <= r * (1 + 1e-9):
        vs, fs, off = [], [], 0
        for g in glasses:
            vs.append(g.vertices)
            fs.append(g.faces + off)
            off += g.vertices.shape[0]
        fit_light_frame(ideal_light(light), glasses, MeshTracer(np.concatenate(vs), np.concatenate(fs)))
    names = ", ".join(f"'{g.name}'" for g in glasses)
    raise SceneError(
        f"Light '{light.name}' reaches into the bounding sphere of the glass {names} with its size "
        f"({d:.4g} m from its centre, radius {r:.4g} m); move it farther than {r + reach:.4g} m away "
        "or make it smaller."
    )


def _check_reaches(light: Light, glasses):
    """A light that cannot send anything to the glass is one sentence, before any work."""
    _check_outside(light, glasses)
    c, r, v = _glass_sphere(glasses)
    if light.kind == "AREA":
        if ((v - light.position) @ light.direction <= 0).all():
            raise SceneError(
                f"The area light '{light.name}' faces away from the glass; turn it so that its arrow "
                "points at the glass."
            )
    if light.kind == "SPOT":
        to = c - light.position
        d = float(np.linalg.norm(to))
        if d > r + light.radius:
            off = np.arccos(np.clip((to / d) @ light.direction, -1, 1))
            reach = np.arcsin(min(1.0, (r + light.radius) / d))
            if off - reach > 0.5 * light.spot_size:
                raise SceneError(
                    f"The spot light '{light.name}' points away from the glass (its cone misses it); "
                    "aim it at the glass or widen its spot size."
                )


def _nested(points, k: int, m: int, ku: int | None = None, kv: int | None = None):
    """Group the ``(k m)^2`` points of a finer stratification by the ``k^2`` strata they lie in:
    (each stratum's mean point (k^2, 2), each point's offset from it (k^2, m^2, 2)). ``points``
    are indexed ``I * (kv m) + J`` (I, J the fine cells per axis; ``ku x kv`` strata, default
    ``k x k``)."""
    ku = k if ku is None else ku
    kv = k if kv is None else kv
    g = points.reshape(ku, m, kv, m, 2).transpose(0, 2, 1, 3, 4).reshape(ku * kv, m * m, 2)
    mean = g.mean(axis=1)
    return mean, g - mean[:, None]


def light_samples(light: Light, k: int, glasses, m: int = 1, shift: float = 0.0) -> list:
    """The ideal lights (k per axis) that together emit as ``light`` does toward ``glasses``.

    ``m`` > 1: each sample stands for its stratum, cut into m x m (the strata of a k m x k m
    stratification that lie in it): the sample is their mean point, and its ``footprint`` the
    shifts of its caustic that their offsets from it make on the receiver, ``shift`` times the
    offset across the direction to the glass (m per m for a light with a position: minus the
    receiver's distance over the light's; m per rad for a sun: the receiver's distance)."""
    if not light.has_extent or k <= 1 and light.kind != "AREA":
        return [light]
    c, _, _ = _glass_sphere(glasses)
    m = max(1, int(m))
    if light.kind in ("POINT", "SPOT"):
        to = c - light.position
        d = float(np.linalg.norm(to))
        e1, e2 = _perp(to / d)
        if m > 1:
            xy, off = _nested(_concentric(k * m), k, m)
            xy = xy * light.radius
            fps = [shift * light.radius * (o[:, :1] * e1 + o[:, 1:] * e2) for o in off]
        else:
            xy = _concentric(k) * light.radius
            fps = [None] * xy.shape[0]
        rho2 = (xy**2).sum(axis=1)
        target = 1.0 / (d * d + light.radius**2) if light.soft_falloff else 1.0 / (d * d)
        scale = target / np.mean(1.0 / (d * d + rho2))
        n = xy.shape[0]
        return [
            replace(
                light,
                position=light.position + x * e1 + y * e2,
                power=light.power * scale / n,
                radius=0.0,
                name=light.name,
                footprint=fp,
            )
            for (x, y), fp in zip(xy, fps, strict=True)
        ]
    if light.kind == "SUN":
        h = 0.5 * light.angle
        w = light.direction
        e1, e2 = _perp(w)

        def dirs(xy):
            rho2 = (xy**2).sum(axis=1)
            cos_t = 1.0 - rho2 * (1.0 - np.cos(h))  # equal solid angle per stratum
            sin_t = np.sqrt(np.clip(1.0 - cos_t**2, 0.0, None))
            phi = np.arctan2(xy[:, 1], xy[:, 0])
            across = np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2
            return cos_t[:, None] * w + sin_t[:, None] * across

        if m > 1:
            fine = dirs(_concentric(k * m)).reshape(k, m, k, m, 3).transpose(0, 2, 1, 3, 4)
            fine = fine.reshape(k * k, m * m, 3)
            D = fine.mean(axis=1)
            D /= np.linalg.norm(D, axis=1, keepdims=True)
            # a direction's offset across its stratum's mean, in radians (to first order)
            fps = [shift * (f - np.outer(f @ dd, dd)) for f, dd in zip(fine, D, strict=True)]
        else:
            D = dirs(_concentric(k))
            fps = [None] * D.shape[0]
        n = D.shape[0]
        s = 2.0 * light.strength / (n * (1.0 + np.cos(h)))
        return [
            replace(light, direction=dd, strength=s, angle=0.0, name=light.name, footprint=fp)
            for dd, fp in zip(D, fps, strict=True)
        ]
    # AREA: stratified over the shape, per axis in proportion to its sides
    su, sv = light.size, light.size_y
    if light.shape in ("DISK", "ELLIPSE"):
        ku = kv = k
        fine = (lambda m: _concentric(k * m)) if m > 1 else None
        xy = _concentric(k)
    else:
        long_ = max(su, sv)
        ku, kv = max(1, int(np.ceil(k * su / long_))), max(1, int(np.ceil(k * sv / long_)))
        fine = (lambda m: _square(ku * m, kv * m)) if m > 1 else None
        xy = _square(ku, kv)
    n = xy.shape[0]
    fps = [None] * n
    if fine is not None:
        xy, off = _nested(fine(m), k, m, ku, kv)
        w = c - light.position
        w /= np.linalg.norm(w)
        fps = []
        for o in off:
            q = (0.5 * su * o[:, :1]) * light.axis_u + (0.5 * sv * o[:, 1:]) * light.axis_v
            fps.append(shift * (q - np.outer(q @ w, w)))
    return [
        Light(
            "POINT",
            position=light.position + (0.5 * su * x) * light.axis_u + (0.5 * sv * y) * light.axis_v,
            direction=light.direction,
            power=light.power / n,
            color=light.color,
            spread=light.spread,
            area_patch=True,
            name=light.name,
            footprint=fp,
        )
        for (x, y), fp in zip(xy, fps, strict=True)
    ]


def ideal_light(light: Light) -> Light:
    """The light as one ideal light with the same emission along its axis: a radius, a sun's angle
    dropped; an area light as one patch of its whole power at its centre (the live preview's
    light: sharp, in the right units)."""
    if light.kind == "AREA":
        return Light(
            "POINT",
            position=light.position,
            direction=light.direction,
            power=light.power,
            color=light.color,
            spread=light.spread,
            area_patch=True,
            name=light.name,
        )
    if light.kind == "SUN":
        return replace(light, angle=0.0)
    return replace(light, radius=0.0)


def plan_light(light: Light, glasses, receiver, settings) -> LightPlan:
    """Samples per axis from the blur at the texel size (or ``settings.light_samples``), rays each.

    ``receiver``: one, or a list (a bake into several): the one whose blur spans most texels."""
    if isinstance(receiver, (list, tuple)):
        plans = [plan_light(light, glasses, rc, settings) for rc in receiver]
        ratio = [p.blur / p.texel if np.isfinite(p.texel) and p.texel > 0 else 0.0 for p in plans]
        return plans[int(np.argmax(ratio))]
    _check_reaches(light, glasses)
    rays = int(settings.rays)
    if not light.has_extent:
        return LightPlan([light], 1, rays, 0.0, _texel_metres(receiver, int(settings.size)))
    c, r, _ = _glass_sphere(glasses)
    texel = _texel_metres(receiver, int(settings.size))
    if light.kind == "SUN":
        ang = light.angle
        w = light.direction
        origin = None
    else:
        to = c - light.position
        d = float(np.linalg.norm(to))
        w = to / d
        ext = 2 * light.radius if light.kind != "AREA" else max(light.size, light.size_y)
        ang = ext / d
        origin = light.position
    dist = _receiver_distance(c, r, w, origin, receiver)
    blur = ang * dist
    x = blur / texel if np.isfinite(texel) else 0.0
    k = int(getattr(settings, "light_samples", 0) or 0)
    # each sample's caustic spread over its stratum's image (FOOTPRINT_SPACING texels apart), on
    # a receiver whose UV the bake shifts exactly (a plane with an affine chart)
    planar = _affine_chart(receiver) is not None
    if k <= 0:
        # one sample per texel of blur, rounded up to an even count (no sample at the centre: an
        # odd grid's middle stratum sits on the axis and measured worse, k = 5 and 7 against 6)
        k = 1 if x <= 1 else int(min(MAX_PER_AXIS, 2 * np.ceil(x / 2)))
        if planar and k > 1:
            # with footprints: no more samples than the ray budget gives MIN_RAYS^2 rays each
            # (more would trace more than RAY_FACTOR bakes' rays), unless the footprints cannot
            # reach FOOTPRINT_SPACING then. Measured over the ball at 128^2 texels against the
            # photon trace: the 0.1 m point light's 4 x 4 samples of 157^2 rays with 3 x 3 shifts
            # 1.11% in 2.3x the ideal light's time, 6 x 6 of 135^2 with 2 x 2 1.13% in 3.1x; the
            # 0.3 m disk's 6 x 6 with 3 x 3 1.02%, 4 x 4 with 4 x 4 shifts 1.25%
            budget = 2 * int(rays * np.sqrt(RAY_FACTOR) / MIN_RAYS / 2)
            reach = 2 * int(np.ceil(x / (MAX_FOOTPRINT * FOOTPRINT_SPACING) / 2))
            k = min(k, max(budget, reach, 2))
    m = 1
    if k > 1 and planar:
        m = int(min(MAX_FOOTPRINT, np.ceil(x / (k * FOOTPRINT_SPACING) - 1e-9)))
    shift = dist if light.kind == "SUN" else -dist / d
    samples = light_samples(light, k, glasses, m=m, shift=shift)
    if len(samples) == 1:
        return LightPlan(samples, 1, rays, blur, texel)
    per = int(np.ceil(rays * np.sqrt(RAY_FACTOR / len(samples))))
    per = min(rays, max(per, min(rays, MIN_RAYS)))
    return LightPlan(samples, k, per, blur, texel, max(m, 1))


def _sum_rgb(acc, fr):
    if fr is None:
        return acc
    fr = {k: np.asarray(v, float) for k, v in fr.items()}
    return fr if acc is None else {k: acc[k] + fr[k] for k in acc}


def bake_lights(scene: CausticScene, settings, bake_one, together: bool = False) -> BakeResult:
    """Bake ``scene`` with every light (``scene.all_lights``), each sampled as :func:`plan_light`
    says, with ``bake_one(scene, settings)`` (the one core bake of a backend) per sample; images and
    flux books summed, and kept per light in ``extra['lights']``.

    ``together``: ``bake_one`` is the numpy bake, and one light's samples run side by side with
    their traces batched (:func:`caustic_addon.core.caustics.bake_together`: the same images).

    One light without extent is ``bake_one(scene, settings)`` itself (the same image, bitwise).
    """
    t0 = time.perf_counter()
    lights = scene.all_lights
    recs = scene.all_receivers
    plans = [plan_light(L, scene.glasses, recs if len(recs) > 1 else recs[0], settings) for L in lights]

    def one(light):
        return CausticScene(
            scene.glasses, light, recs[0], scene.origin, receivers=list(recs) if len(recs) > 1 else []
        )

    if len(lights) == 1 and plans[0].count == 1 and plans[0].samples[0] is lights[0]:
        r = bake_one(one(lights[0]), settings)
        r.extra["light_samples"] = 1
        r.extra["lights"] = [_light_books(lights[0], plans[0], [r], r.seconds)]
        return r
    image = None
    images = None
    per_rec = None
    rgb = None
    first = None
    per_light = []
    notes = []
    from .caustics import bake_together, shared_preparation, together_workers

    for L, plan in zip(lights, plans, strict=True):
        st = replace(settings, rays=plan.rays)
        tl = time.perf_counter()
        jobs = [lambda s=s, st=st: bake_one(one(s), st) for s in plan.samples]
        workers = together_workers(len(jobs), int(st.size), len(recs), plan.rays) if together else 1
        with shared_preparation():  # the glass and receivers' tracers built once for all samples
            results = bake_together(jobs, workers)
        for r in results:
            first = first or r
            image = r.image.astype(np.float64) if image is None else image + r.image
            if r.images:
                im = [np.asarray(x, np.float64) for x in r.images]
                images = im if images is None else [a + b for a, b in zip(images, im, strict=True)]
            if r.extra.get("receivers"):
                pr = r.extra["receivers"]
                if per_rec is None:
                    per_rec = [dict(x) for x in pr]
                else:
                    for acc, x in zip(per_rec, pr, strict=True):
                        for key in ("received", "off_texture", "off_outline"):
                            acc[key] = acc[key] + x[key]
            rgb = _sum_rgb(rgb, r.extra.get("flux_rgb"))
            for k in ("note", "warning"):
                if r.extra.get(k) and r.extra[k] not in notes:
                    notes.append(r.extra[k])
        per_light.append(_light_books(L, plan, results, time.perf_counter() - tl))
    extra = {
        k: v for k, v in first.extra.items() if k in ("texel_area", "origin", "coverage", "note", "warning")
    }
    extra.update(
        light_samples=sum(p.count for p in plans),
        lights=per_light,
        rays_per_sample=max(p.rays for p in plans),
    )
    if rgb is not None:
        extra["flux_rgb"] = rgb
    if per_rec is not None:
        extra["receivers"] = per_rec
    for k in ("texel_areas",):
        if k in first.extra:
            extra[k] = first.extra[k]
    tot = {k: sum(b[k] for b in per_light) for k in ("emitted", "received", "dropped", "lost")}
    return BakeResult(
        image=image.astype(np.float32),
        images=[x.astype(np.float32) for x in images] if images is not None else [],
        flux_emitted=tot["emitted"],
        flux_received=tot["received"],
        flux_dropped=tot["dropped"],
        flux_lost=tot["lost"],
        seconds=time.perf_counter() - t0,
        rays=int(settings.rays),
        size=first.size,
        backend=first.backend,
        extra=extra,
    )


def _light_books(light, plan, results, seconds) -> dict:
    """One light's flux books (W, summed over its samples) and how it was sampled."""
    return {
        "name": light.name,
        "kind": light.kind,
        "samples": plan.count,
        "samples_per_axis": plan.per_axis,
        "rays_per_sample": plan.rays,
        "footprint_per_axis": plan.footprint,
        "blur_m": plan.blur,
        "texel_m": plan.texel,
        "emitted": float(sum(r.flux_emitted for r in results)),
        "received": float(sum(r.flux_received for r in results)),
        "dropped": float(sum(r.flux_dropped for r in results)),
        "lost": float(sum(r.flux_lost for r in results)),
        "seconds": float(seconds),
    }

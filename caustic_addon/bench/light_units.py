"""Units of every Blender light against Cycles: a bare white floor, E = pi L against a closed form.

The closed forms integrate Cycles' emission models exactly (read from Cycles' kernel, Blender 4.2
and 5.0: ``intern/cycles/kernel/light/{point,spot,distant,area}.h``, ``scene/light.cpp``,
``blender/light.cpp``), written here on their own, not with the bake's light sampling
(:mod:`caustic_addon.core.lights`):

* point / spot of power P and radius r (normalised): radiance L = P / (4 pi^2 r^2) over the cone a
  lit point x sees, of half angle asin(r / d) (a sphere: Soft Falloff off) or atan(r / d) (a disk
  facing x: Soft Falloff on, Blender's default); a spot's smoothstep blend applies per direction
  of emission. r = 0: I = P / (4 pi).
* sun of strength S and angle a: radiance S / (pi sin^2(a / 2)) over the cone of half angle a / 2.
* area of power P, area A (ellipses pi/4 of the rectangle) and spread s: one-sided, radiance
  L = P / (pi A) times max(0, (tan h - tan theta) / (tan h - h)), h = s / 2 (1 at s = pi): a
  Lambertian emitter of flux P for every spread. (The ``area.h`` read has ``eval_fac = 0.25 *
  invarea``, which would make it pi P / 4; Cycles 4.2 and 5.0 render P / (pi A), measured: the
  radiance assumed here is what the renders say, 1.0000 +- 0.0001 on the disk.)

``E(x) = integral of L(omega) (n . omega) d omega`` over what x sees of the light, by product
Gauss-Legendre rules (composite where the spread has a kink), texel-averaged with k x k Gauss points
per texel; :func:`render_floor` renders the same floor with Cycles (box filter of one pixel, no
denoising, no clamping) and returns pi L. :func:`unit_check` gives ``sum(pi L) / sum(E)``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["CASES", "case", "closed_form", "floor_points", "render_floor", "unit_check", "blender_light"]


def _gl(n, a=0.0, b=1.0, panels=1):
    """Composite Gauss-Legendre nodes and weights on [a, b]."""
    x, w = np.polynomial.legendre.leggauss(n)
    edges = np.linspace(a, b, panels + 1)
    xs, ws = [], []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        xs.append(0.5 * (hi - lo) * x + 0.5 * (hi + lo))
        ws.append(0.5 * (hi - lo) * w)
    return np.concatenate(xs), np.concatenate(ws)


def _frame(a):
    """Two unit vectors perpendicular to the unit rows of ``a`` (m, 3)."""
    helper = np.where(np.abs(a[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    e1 = np.cross(a, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(a, e1)


def _spot(light, emit):
    """Cycles' spot attenuation along unit emission directions ``emit`` (..., 3)."""
    if light.kind != "SPOT":
        return np.ones(emit.shape[:-1])
    cos_half = np.cos(0.5 * light.spot_size)
    if light.spot_blend <= 0:
        return (emit @ light.direction > cos_half).astype(float)
    x = np.clip((emit @ light.direction - cos_half) / ((1.0 - cos_half) * light.spot_blend), 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _cone_integral(points, normal, axis, half_angle, radiance, n_t=24, n_phi=64):
    """Integral over the cone (unit ``axis`` (m, 3), ``half_angle`` (m,)) of radiance(omega) (n . omega)+."""
    m = points.shape[0]
    u, wu = _gl(n_t)
    phi = (np.arange(n_phi) + 0.5) * (2 * np.pi / n_phi)
    e1, e2 = _frame(axis)
    one_minus = 1.0 - np.cos(half_angle)  # (m,)
    out = np.zeros(m)
    for ui, wi in zip(u, wu, strict=True):
        cos_t = 1.0 - ui * one_minus
        sin_t = np.sqrt(np.clip(1 - cos_t * cos_t, 0, None))
        for p in phi:
            om = cos_t[:, None] * axis + (sin_t * np.cos(p))[:, None] * e1 + (sin_t * np.sin(p))[:, None] * e2
            out += wi * (2 * np.pi / n_phi) * one_minus * radiance(om) * np.clip(om @ normal, 0.0, None)
    return out


def _spread_att(cos_t, spread):
    """Cycles' area-light spread attenuation (area.h ``area_light_spread_attenuation``)."""
    h = 0.5 * spread
    if spread >= np.pi:
        return np.ones_like(cos_t)
    tan_a = np.sqrt(np.clip(1 - cos_t**2, 0, None)) / np.maximum(cos_t, 1e-300)
    norm = 1.0 / (np.tan(h) - h) if h > 0.05 else 3.0 / h**3
    return np.clip((np.tan(h) - tan_a) * norm, 0.0, None)


def closed_form(light, points, normal) -> np.ndarray:
    """Irradiance [W/m^2] at ``points`` (m, 3) on a surface of unit ``normal``, nothing in between."""
    p = np.asarray(points, float)
    n = np.asarray(normal, float)
    if light.kind in ("POINT", "SPOT"):
        to = light.position - p
        d = np.linalg.norm(to, axis=1)
        a = to / d[:, None]
        if light.radius <= 0:
            return light.power / (4 * np.pi) * _spot(light, -a) * np.clip(a @ n, 0, None) / d**2
        L = light.power / (4 * np.pi**2 * light.radius**2)
        half = (
            np.arctan(light.radius / d) if light.soft_falloff else np.arcsin(np.clip(light.radius / d, 0, 1))
        )
        return _cone_integral(p, n, a, half, lambda om: L * _spot(light, -om))
    if light.kind == "SUN":
        a = np.broadcast_to(-light.direction, p.shape).copy()
        if light.angle <= 0:
            return light.strength * np.clip(a @ n, 0, None)
        h = 0.5 * light.angle
        L = light.strength / (np.pi * np.sin(h) ** 2)
        return _cone_integral(p, n, a, np.full(p.shape[0], h), lambda om: np.full(om.shape[0], L))
    if light.kind == "AREA":
        L = light.power / (np.pi * light.area)
        hu, hv = 0.5 * light.size, 0.5 * light.size_y
        panels = 1 if light.spread >= np.pi else 8
        if light.shape in ("SQUARE", "RECTANGLE"):
            s, ws = _gl(12, -1, 1, panels)
            S, T = np.meshgrid(s, s, indexing="ij")
            W = np.outer(ws, ws) * hu * hv
        else:
            r, wr = _gl(12, 0, 1, panels)
            ph = (np.arange(96) + 0.5) * (2 * np.pi / 96)
            R, P = np.meshgrid(r, ph, indexing="ij")
            S, T = R * np.cos(P), R * np.sin(P)
            W = (wr * r)[:, None] * np.full(ph.size, 2 * np.pi / ph.size)[None, :] * hu * hv
        q = (
            light.position + (S.reshape(-1, 1) * hu) * light.axis_u + (T.reshape(-1, 1) * hv) * light.axis_v
        )  # (k, 3)
        W = W.reshape(-1)
        out = np.zeros(p.shape[0])
        for j in range(0, q.shape[0], 64):
            v = q[None, j : j + 64] - p[:, None]  # from x to the light point
            t2 = np.einsum("mkc,mkc->mk", v, v)
            t = np.sqrt(t2)
            om = v / t[..., None]
            cos_l = -(om @ light.direction)  # emission leaves along -om
            front = cos_l > 0
            att = _spread_att(np.where(front, cos_l, 1.0), light.spread)
            g = np.where(front, cos_l * att, 0.0) * np.clip(om @ n, 0, None) / t2
            out += (g * W[None, j : j + 64]).sum(axis=1) * L
        return out
    raise ValueError(light.kind)


def floor_points(half, size, k=3):
    """Gauss points, k x k per texel, of the floor [-half, half]^2 at z = 0: (size, size, k*k, 3)."""
    x, w = np.polynomial.legendre.leggauss(k)
    sub = 0.5 * (x + 1)
    c = (np.arange(size)[:, None] + sub[None, :]) / size  # (size, k) in [0, 1]
    U = c.reshape(-1)
    gx = np.broadcast_to((-half + 2 * half * U)[None, :], (size * k, size * k))
    gy = np.broadcast_to((-half + 2 * half * U)[:, None], (size * k, size * k))
    pts = np.stack([gx, gy, np.zeros_like(gx)], -1).reshape(size, k, size, k, 3).transpose(0, 2, 1, 3, 4)
    ww = np.outer(w, w).reshape(-1) / 4.0
    return pts.reshape(size, size, k * k, 3), ww


def texel_irradiance(light, half, size, k=3):
    pts, ww = floor_points(half, size, k)
    e = closed_form(light, pts.reshape(-1, 3), np.array([0.0, 0.0, 1.0]))
    return (e.reshape(size, size, k * k) * ww).sum(axis=2)


# --- the cases measured in tests/test_light_units.py ---------------------------------------------


def _look(frm, to):
    d = np.asarray(to, float) - np.asarray(frm, float)
    return d / np.linalg.norm(d)


def case(name):
    """A light over the 2 m floor at z = 0, each exercising one part of its emission model."""
    from ..core.scene import Light

    C = {
        "point": dict(kind="POINT", position=(0.3, -0.2, 1.2), power=100.0),
        "point-r0.3-sphere": dict(
            kind="POINT", position=(0.3, -0.2, 0.8), power=100.0, radius=0.3, soft_falloff=False
        ),
        "point-r0.3-soft": dict(
            kind="POINT", position=(0.3, -0.2, 0.8), power=100.0, radius=0.3, soft_falloff=True
        ),
        "spot-r0.2-blend": dict(
            kind="SPOT",
            position=(-0.4, 0.2, 1.0),
            direction=_look((-0.4, 0.2, 1.0), (0.3, 0.0, 0.0)),
            power=200.0,
            radius=0.2,
            soft_falloff=False,
            spot_size=np.radians(50),
            spot_blend=0.6,
        ),
        "spot-r0.2-soft": dict(
            kind="SPOT",
            position=(-0.4, 0.2, 1.0),
            direction=_look((-0.4, 0.2, 1.0), (0.3, 0.0, 0.0)),
            power=200.0,
            radius=0.2,
            soft_falloff=True,
            spot_size=np.radians(50),
            spot_blend=0.6,
        ),
        "sun-angle20": dict(
            kind="SUN", direction=(0.0, np.sin(0.5), -np.cos(0.5)), strength=3.0, angle=np.radians(20)
        ),
        "area-square": dict(
            kind="AREA",
            position=(0.1, 0.0, 0.7),
            direction=_look((0.1, 0.0, 0.7), (0.4, 0.2, 0.0)),
            power=100.0,
            shape="SQUARE",
            size=0.6,
            axis_u=(1.0, 0.3, 0.0),
        ),
        "area-rectangle": dict(
            kind="AREA",
            position=(0.0, 0.2, 0.6),
            power=100.0,
            shape="RECTANGLE",
            size=0.9,
            size_y=0.3,
            axis_u=(0.8, 0.6, 0.0),
        ),
        "area-disk": dict(kind="AREA", position=(0.0, 0.0, 0.5), power=100.0, shape="DISK", size=0.6),
        "area-ellipse-spread60": dict(
            kind="AREA",
            position=(0.1, -0.1, 0.5),
            direction=_look((0.1, -0.1, 0.5), (0.2, -0.3, 0.0)),
            power=100.0,
            shape="ELLIPSE",
            size=0.8,
            size_y=0.4,
            spread=np.radians(60),
            axis_u=(0.0, 1.0, 0.0),
        ),
        "area-rectangle-spread30": dict(
            kind="AREA",
            position=(0.0, 0.0, 0.6),
            power=100.0,
            shape="RECTANGLE",
            size=0.5,
            size_y=0.8,
            spread=np.radians(30),
        ),
    }
    return Light(name=name, **C[name])


CASES = (
    "point",
    "point-r0.3-sphere",
    "point-r0.3-soft",
    "spot-r0.2-blend",
    "spot-r0.2-soft",
    "sun-angle20",
    "area-square",
    "area-rectangle",
    "area-disk",
    "area-ellipse-spread60",
    "area-rectangle-spread30",
)


# --- Cycles --------------------------------------------------------------------------------------


def blender_light(light, name="light"):
    """A Blender light object for ``light`` (not linked): Blender's own parameters, unit scale."""
    import bpy
    from mathutils import Matrix

    L = light
    ld = bpy.data.lights.new(name, L.kind)
    if L.kind == "SUN":
        ld.energy = float(L.strength)
        ld.angle = float(L.angle)
    else:
        ld.energy = float(L.power)
    if L.kind in ("POINT", "SPOT"):
        ld.shadow_soft_size = float(L.radius)
        if hasattr(ld, "use_soft_falloff"):
            ld.use_soft_falloff = bool(L.soft_falloff)
    if L.kind == "SPOT":
        ld.spot_size = float(L.spot_size)
        ld.spot_blend = float(L.spot_blend)
    if L.kind == "AREA":
        ld.shape = L.shape
        ld.size = float(L.size)
        if L.shape in ("RECTANGLE", "ELLIPSE"):
            ld.size_y = float(L.size_y)
        ld.spread = float(L.spread)
    ld.color = tuple(float(c) for c in L.color)
    obj = bpy.data.objects.new(name, ld)
    M = np.eye(4)
    M[:3, 0] = L.axis_u
    M[:3, 1] = L.axis_v
    M[:3, 2] = -L.direction
    M[:3, 3] = L.position
    obj.matrix_world = Matrix(M.tolist())
    return obj


def render_floor(light, size=16, samples=64, half=1.0, seed=0, mis=False, blender_object=None):
    """Cycles' pi L of a bare white floor [-half, half]^2 under ``light``: (size, size), row 0 = v 0.

    ``blender_object``: render this Blender light object instead of one made from ``light`` (it is
    linked into the render scene for the render only). ``mis``: Cycles' multiple importance
    sampling on the light (off by default: light sampling alone is unbiased and quieter on a bare
    floor; the units do not depend on it).
    """
    from ..core.caustic_scenes import plane_receiver
    from ..core.scene import CausticScene, Glass
    from .cycles_ref import CyclesScene

    rec = plane_receiver(half=(half, half))
    dummy = Glass(np.eye(3), np.array([[0, 1, 2]]))
    cyc = CyclesScene(CausticScene([dummy], light, rec), size, glass=False, name="caustic_units")
    try:
        if blender_object is not None:
            cyc.bscene.collection.objects.unlink(cyc.light)
            cyc.bscene.collection.objects.link(blender_object)
            cyc.light_data = blender_object.data
        if hasattr(cyc.light_data, "cycles"):
            cyc.light_data.cycles.use_multiple_importance_sampling = bool(mis)
        img, dt = cyc.render(samples, mode="pt", seed=seed)
    finally:
        if blender_object is not None:
            cyc.bscene.collection.objects.unlink(blender_object)
        cyc.close()
    return img, dt


def unit_check(light, size=16, samples=64, half=1.0, seed=0):
    """``(ratio, rel_l1, seconds)``: Cycles' sum(pi L) over the closed form's, and their L1."""
    img, dt = render_floor(light, size, samples, half, seed)
    truth = texel_irradiance(light, half, size)
    return float(img.sum() / truth.sum()), float(np.abs(img - truth).sum() / truth.sum()), dt

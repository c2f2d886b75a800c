"""An independent reference for the caustic bake: an exact photon trace of docs/TRANSPORT.md, histogrammed.

Written apart from the bake (it reads only the scene dataclasses of ``caustic_addon.core.scene``,
and of those only the plain fields: no ``Light.intensity``, no ``Light.spot_factor``): its own
light model and units, its own light sampling, its own Embree scene, Snell, Fresnel, medium stack,
vertex normals and texel areas.

Light model (Cycles' definitions, read from Blender's source, ``intern/cycles``):

* point and spot light of power P [W]: radiant intensity ``P / (4 pi)`` W/sr in every direction
  (Cycles' ``eval_fac = 1 / (4 pi)`` for a radius-0 light; a spot is NOT renormalised to its cone);
* spot: times ``smoothstep((cos t - cos(size / 2)) / ((1 - cos(size / 2)) blend))``, t the angle
  to the spot's axis (``kernel/light/spot.h`` ``spot_light_attenuation`` with ``spot_smooth`` set
  in ``scene/light.cpp``), and 0 outside the cone; blend 0 is a hard edge;
* sun of strength S [W/m^2]: irradiance S on a surface facing it; with an angle a, a cone of
  half angle a/2 of uniform radiance S / (pi sin^2(a/2)) (``distant.h``: directions uniform in
  the cone; ``light.cpp``: eval_fac = 1 / (pi sin^2(a/2)));
* point or spot light of radius r: Soft Falloff off, a sphere of uniform radiance P / (4 pi^2 r^2)
  (``point.h``/``spot.h`` ``is_sphere``), so across every ray direction a disk of radius r emits
  uniformly; Soft Falloff on (Blender's default), a disk of that radiance facing each lit point
  (``disk_light_sample(lightN)``), i.e. across the ray a disk of radius rho with
  rho^2 (1 + rho^2 / d^2) = r^2 for a lit point at distance d (the glass's centre); a spot's
  attenuation applies to each ray's own direction;
* area light (square, rectangle, disk, ellipse; size along ``axis_u`` and ``axis_v``): a one-sided
  Lambertian emitter of radiance P / (pi A) (``area.h``: eval_fac = invarea / pi) times the spread's
  soft-box factor max(0, (tan h - tan t) / (tan h - h)), h = spread / 2 (``area.h``
  ``area_light_spread_attenuation``, ``light.cpp`` ``normalize_spread``), which keeps its flux P;
* every light times its colour, per channel; ``CausticScene.lights`` all traced, images summed,
  books per light in ``extra['books_per_light']``.

Transport (docs/TRANSPORT.md, every rule): a photon leaves the light, is intersected with every glass
object and every receiver at once, and the nearest hit wins. A receiver hit after at least one
glass event lands (two-sided receivers); before any, it is direct light and ends (booked as
"missed_glass"). Glass events: MIRROR reflects about the shading normal (weight x colour);
SOLID and SHEET refract with a medium stack (n1 = IOR of the most recently entered object still on
the stack, air 1; entering = d . ng < 0 pushes, leaving removes the object wherever it is; n1 = n2
passes straight; total internal reflection reflects and is followed inside; Fresnel transmittance
(exact unpolarised dielectric) multiplies the weight and the reflected share is lost; entering
multiplies by the object's colour). Beer-Lambert on every segment inside a medium (the top of the
stack). One IOR per channel (dispersion): channels whose IORs differ trace their own paths. A cap
on glass events per path (default 16): a photon hitting glass once more ends there ("cap").
Shading normal: the vertex normals interpolated barycentrically and normalised, or the geometric
normal where that one is on the other side of the ray (as Cycles shades).

Books per channel [W], each counted where it happens: ``emitted`` (the sum of the photons'
initial weights = the light's flux into the sampled cone or sun window), ``received`` (deposited
in the image), ``off_image`` (landed on a receiver outside the unit UV square), ``missed_glass``,
``missed_receiver``, ``cap``, ``fresnel`` (reflected shares), ``absorbed`` (Beer-Lambert and the
colour filters of glass and mirrors). Every photon ends in exactly one line and every loss is
booked at its event, so emitted = the sum of the others up to rounding.

Photons are stratified: one jittered photon per cell of an m x m grid mapped to the sampled cone
of directions (point, spot) or the sun's window by an equal-area polar map (radius^2, angle), so
every cell carries the same solid angle (or area). A texel's count then
fluctuates only through the cells that straddle its preimage's boundary. :meth:`Reference.pair`
traces two independent jitters and measures the noise from their difference.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

#: bumped when the transport changes (caches of reference images key on it): 2 = docs/TRANSPORT.md
VERSION = 2

__all__ = ["Reference", "RefImage", "BOOKS", "rel_l1", "reference_noise", "cycles_spot_attenuation"]

BOOKS = (
    "emitted",
    "received",
    "off_image",
    "missed_glass",
    "missed_receiver",
    "cap",
    "fresnel",
    "absorbed",
)
_B = {k: i for i, k in enumerate(BOOKS)}

# fates of a photon (trace_rays)
LANDED, MISSED_GLASS, MISSED_RECEIVER, CAP = 0, 1, 2, 3
_MODELS = {"SOLID": 0, "SHEET": 1, "MIRROR": 2}


# ---------------------------------------------------------------------------------------------
# light model (Cycles' definitions)


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def cycles_spot_attenuation(cos_t, spot_size, spot_blend):
    """Cycles' spot attenuation for directions at cosine ``cos_t`` to the axis (1 inside, 0 out).

    ``smoothstep((cos_t - cos_half) * spot_smooth)`` with ``cos_half = cos(spot_size / 2)`` and
    ``spot_smooth = 1 / ((1 - cos_half) * blend)``: the ramp spans the outer ``blend`` share of
    the cone's ``1 - cos`` (of its solid angle), not of its angle.
    """
    cos_t = np.asarray(cos_t, np.float64)
    cos_half = np.cos(0.5 * spot_size)
    if spot_blend <= 0:
        return np.where(cos_t > cos_half, 1.0, 0.0)
    return _smoothstep((cos_t - cos_half) / ((1.0 - cos_half) * spot_blend))


def _spread(cos_t, spread):
    """Cycles' area-light spread factor at angle t from the normal (area.h's soft-box grid):
    max(0, (tan h - tan t) / (tan h - h)) with h = spread / 2 (3 / h^3 for the normaliser when
    h <= 0.05), 1 for a spread of pi; it keeps the emitted flux of every spread."""
    c = np.clip(np.asarray(cos_t, np.float64), 1e-300, 1.0)
    h = 0.5 * spread
    if h >= 0.5 * np.pi - 1e-12:
        return np.ones_like(c)
    tan_t = np.sqrt(np.clip(1 - c * c, 0, None)) / c
    norm = 1.0 / (np.tan(h) - h) if h > 0.05 else 3.0 / h**3
    return np.maximum((np.tan(h) - tan_t) * norm, 0.0)


def _basis(w):
    w = np.asarray(w, np.float64)
    e1 = np.cross(w, [1.0, 0, 0] if abs(w[0]) < 0.9 else [0, 1.0, 0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(w, e1)


# ---------------------------------------------------------------------------------------------
# geometry


def _angle_weighted_normals(v, f):
    """Blender's vertex normals: face normals weighted by the corner angle, normalised."""
    p = v[f]
    fn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    ln = np.linalg.norm(fn, axis=1)
    fn = fn / np.where(ln > 0, ln, 1)[:, None]
    out = np.zeros_like(v)
    for k in range(3):
        a = p[:, (k + 1) % 3] - p[:, k]
        b = p[:, (k + 2) % 3] - p[:, k]
        la = np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1)
        ang = np.arccos(np.clip(np.sum(a * b, axis=1) / np.where(la > 0, la, 1), -1, 1))
        np.add.at(out, f[:, k], fn * ang[:, None])
    ln = np.linalg.norm(out, axis=1)
    return out / np.where(ln > 0, ln, 1)[:, None]


def _clip(poly, cnt, axis, bound, sign):
    """Sutherland-Hodgman, vectorised over polygons: keep sign * (x[axis] - bound) >= 0."""
    n, m = poly.shape[:2]
    out = np.zeros((n, m + 1, 2))
    oc = np.zeros(n, np.int64)
    rows = np.arange(n)
    for j in range(m):
        live = j < cnt
        a = poly[:, j]
        b = poly[rows, np.where(j + 1 < cnt, j + 1, 0)]
        sa = sign * (a[:, axis] - bound)
        sb = sign * (b[:, axis] - bound)
        put = live & (sa >= 0)
        out[rows[put], oc[put]] = a[put]
        oc += put
        cross = live & ((sa >= 0) != (sb >= 0))
        with np.errstate(divide="ignore", invalid="ignore"):
            s = sa / (sa - sb)
            x = a + s[:, None] * (b - a)
        out[rows[cross], oc[cross]] = x[cross]
        oc += cross
    return out, oc


def texel_world_area(vertices, faces, uv, size):
    """World area [m^2] of a mesh inside each texel of its UV map (size, size), row = v.

    Each UV triangle is clipped exactly against the texels of its bounding box (Sutherland-
    Hodgman) and the clipped UV area scaled by the triangle's world / UV area ratio.
    """
    p = vertices[faces]
    wa = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    q = uv * size
    e1, e2 = q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]
    ua = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    ok = ua > 0
    q, dens = q[ok], wa[ok] / ua[ok]
    lo = np.clip(np.floor(q.min(axis=1)).astype(np.int64), 0, size - 1)
    hi = np.clip(np.ceil(q.max(axis=1)).astype(np.int64), 1, size)
    out = np.zeros(size * size)
    nx, ny = hi[:, 0] - lo[:, 0], hi[:, 1] - lo[:, 1]
    count = nx * ny
    tri = np.repeat(np.arange(q.shape[0]), count)
    k = np.arange(tri.size) - np.repeat(np.cumsum(count) - count, count)
    col = lo[tri, 0] + k % nx[tri]
    row = lo[tri, 1] + k // nx[tri]
    for s in range(0, tri.size, 1 << 20):
        t, c, r = tri[s : s + (1 << 20)], col[s : s + (1 << 20)], row[s : s + (1 << 20)]
        poly = np.zeros((t.size, 3, 2))
        poly[:] = q[t]
        cnt = np.full(t.size, 3)
        for axis, bound, sign in ((0, c, 1), (0, c + 1, -1), (1, r, 1), (1, r + 1, -1)):
            poly, cnt = _clip(poly, cnt, axis, bound, sign)
        x, y = poly[..., 0], poly[..., 1]
        m = poly.shape[1]
        idx = np.arange(m)
        nxt = np.where(idx[None, :] + 1 < cnt[:, None], idx[None, :] + 1, 0)
        live = idx[None, :] < cnt[:, None]
        xn = np.take_along_axis(x, nxt, 1)
        yn = np.take_along_axis(y, nxt, 1)
        area = 0.5 * np.abs(np.sum(np.where(live, x * yn - xn * y, 0), axis=1))
        np.add.at(out, r * size + c, area * dens[t])
    return out.reshape(size, size)


# ---------------------------------------------------------------------------------------------
# optics (written here, not imported)


def _fresnel_snell(d, n, n1, n2):
    """Refraction of unit d at a surface with unit normal n (either orientation) from n1 into n2.

    Returns (t, tir, T): the refracted direction, the total-internal-reflection mask and the
    unpolarised Fresnel transmittance 1 - (rs^2 + rp^2) / 2 with
    rs = (n1 ci - n2 ct) / (n1 ci + n2 ct), rp = (n2 ci - n1 ct) / (n2 ci + n1 ct).
    """
    c = np.sum(d * n, axis=1)
    m = n * np.where(c > 0, -1.0, 1.0)[:, None]  # faces the incoming ray
    ci = np.abs(c)
    eta = n1 / n2
    s2 = eta * eta * (1 - ci * ci)
    tir = s2 >= 1
    ct = np.sqrt(np.clip(1 - s2, 0, 1))
    t = eta[:, None] * d + (eta * ci - ct)[:, None] * m
    t /= np.linalg.norm(t, axis=1)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        rs = (n1 * ci - n2 * ct) / (n1 * ci + n2 * ct)
        rp = (n2 * ci - n1 * ct) / (n2 * ci + n1 * ct)
    R = 0.5 * (rs * rs + rp * rp)
    R = np.where(tir | ~np.isfinite(R), 1.0, np.clip(R, 0.0, 1.0))
    return t, tir, 1.0 - R


def _reflect(d, n):
    return d - 2 * np.sum(d * n, axis=1)[:, None] * n


# ---------------------------------------------------------------------------------------------
# the world: every glass object and every receiver in one Embree scene


class _World:
    def __init__(self, glasses, receivers, origin):
        vs, fs, ns, obj = [], [], [], []
        off = 0
        for k, g in enumerate(glasses):
            v = np.asarray(g.vertices, np.float64) - origin
            f = np.asarray(g.faces, np.int64)
            if g.normals is not None and np.shape(g.normals) == v.shape:
                n = np.asarray(g.normals, np.float64)
                ln = np.linalg.norm(n, axis=1)
                n = n / np.where(ln > 0, ln, 1)[:, None]
            else:
                n = _angle_weighted_normals(v, f)
            vs.append(v)
            fs.append(f + off)
            ns.append(n)
            obj.append(np.full(f.shape[0], k))
            off += v.shape[0]
        self.n_glass_faces = sum(x.shape[0] for x in fs)
        for k, r in enumerate(receivers):
            v = np.asarray(r.vertices, np.float64) - origin
            f = np.asarray(r.faces, np.int64)
            vs.append(v)
            fs.append(f + off)
            ns.append(np.zeros_like(v))
            obj.append(np.full(f.shape[0], -1 - k))  # receivers: -1, -2, ...
            off += v.shape[0]
        self.v = np.concatenate(vs)
        self.f = np.concatenate(fs)
        self.vn = np.concatenate(ns)
        self.obj = np.concatenate(obj)
        p = self.v[self.f]
        g = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        ln = np.linalg.norm(g, axis=1)
        self.ng = g / np.where(ln > 0, ln, 1)[:, None]
        self.uv = np.zeros((self.f.shape[0], 3, 2))
        base = self.n_glass_faces
        for r in receivers:
            m = r.faces.shape[0]
            self.uv[base : base + m] = r.uv
            base += m
        self.scene = rtcore_scene.EmbreeScene()
        self.mesh = TriangleMesh(self.scene, self.v.astype(np.float32), self.f.astype(np.int32))
        # per face: corner 0 and the two edges, of positions, vertex normals and UVs
        self.p0, self.p1, self.p2 = (self.v[self.f[:, j]] for j in range(3))
        self.n0, self.n1, self.n2 = (self.vn[self.f[:, j]] for j in range(3))
        self.has_ns = np.linalg.norm(self.vn[self.f], axis=2).min(axis=1) > 0

    def hit(self, o, d):
        """Nearest hit of each ray: (ok, face, b1, b2) with the barycentrics of corners 1 and 2."""
        r = self.scene.run(o.astype(np.float32), d.astype(np.float32), output=1)
        prim = r["primID"].astype(np.int64)
        ok = prim >= 0
        prim = np.where(ok, prim, 0)
        return ok, prim, r["u"].astype(np.float64), r["v"].astype(np.float64)

    @staticmethod
    def _lerp(a0, a1, a2, prim, b1, b2):
        b0 = 1 - b1 - b2
        return b0[:, None] * a0[prim] + b1[:, None] * a1[prim] + b2[:, None] * a2[prim]

    def point(self, prim, b1, b2):
        """The hit point on the triangle (float64, from the barycentrics, on its plane)."""
        return self._lerp(self.p0, self.p1, self.p2, prim, b1, b2)

    def uv_at(self, prim, b1, b2):
        q = self.uv[prim]
        b0 = 1 - b1 - b2
        return b0[:, None] * q[:, 0] + b1[:, None] * q[:, 1] + b2[:, None] * q[:, 2]

    def shading_normal(self, prim, b1, b2, d):
        """(shading normal, geometric normal): the interpolated vertex normal, normalised, where
        it is on the same side of the ray as the geometric one, else the geometric normal."""
        ng = self.ng[prim]
        ns = self._lerp(self.n0, self.n1, self.n2, prim, b1, b2)
        ln = np.sqrt(np.sum(ns * ns, axis=1))
        ns /= np.where(ln > 0, ln, 1)[:, None]
        same = (np.sum(d * ns, axis=1) > 0) == (np.sum(d * ng, axis=1) > 0)
        same &= ln > 0
        return np.where(same[:, None], ns, ng), ng


# ---------------------------------------------------------------------------------------------


@dataclass
class RefImage:
    """What :meth:`Reference.run` returns."""

    images: np.ndarray  #: (n_receivers, size, size, 3) texel-averaged irradiance [W/m^2]
    books: dict  #: channel -> {book name: W}
    photons: int
    extra: dict = field(default_factory=dict)

    def balance(self, ch):
        """emitted - sum(others), relative to emitted (0 up to rounding when the books count)."""
        b = self.books[ch]
        return (b["emitted"] - sum(b[k] for k in BOOKS[1:])) / max(b["emitted"], 1e-300)


class Reference:
    """Photon-trace reference for a scene.

    ``run(m)`` traces m x m stratified photons and returns a :class:`RefImage`; ``image(m)`` is the
    older interface ({channel: image of the first receiver}, {channel: books}); ``pair(m)`` traces
    two independent halves and gives their mean and noise; ``trace_rays(o, d)`` follows given rays
    (world space) and tells each one's fate, for closed-form tests.
    """

    def __init__(self, scene, size, cap=16, eps=2e-6, cache=True):
        self.sc = scene
        self.cache = bool(cache)  #: False: never a cached image (benchmarks time the tracing)
        self.size = int(size)
        self.cap = int(cap)
        self.glasses = list(scene.glasses)
        recs = getattr(scene, "receivers", None)
        self.receivers = list(recs) if recs else [scene.receiver]
        allg = np.concatenate([np.asarray(g.vertices, np.float64) for g in self.glasses])
        self.origin = 0.5 * (allg.min(axis=0) + allg.max(axis=0))
        self.world = _World(self.glasses, self.receivers, self.origin)
        gv = allg - self.origin
        self.c = np.zeros(3)
        self.r = float(np.sqrt((gv**2).sum(axis=1)).max()) * 1.001 + 1e-12
        self.far = float(np.sqrt((self.world.v**2).sum(axis=1)).max()) + self.r
        self.eps = eps * self.r
        self.ior = np.array([np.broadcast_to(np.asarray(g.ior, float), (3,)) for g in self.glasses])
        self.ka = np.array([np.broadcast_to(np.asarray(g.absorption, float), (3,)) for g in self.glasses])
        self.color = np.array([np.broadcast_to(np.asarray(g.color, float), (3,)) for g in self.glasses])
        self.model = np.array([_MODELS[g.model] for g in self.glasses])
        self.texel_area = np.stack(
            [
                texel_world_area(np.asarray(r.vertices, float), r.faces, r.uv, self.size)
                for r in self.receivers
            ]
        )

    # light ------------------------------------------------------------------------------------
    @property
    def lights(self):
        """Every light of the scene (``CausticScene.lights``, else ``light``)."""
        ls = list(getattr(self.sc, "lights", None) or [])
        return ls if ls else [self.sc.light]

    def light_domain(self, light=None):
        """How photons leave ``light`` (default: the first): a dict with kind 'cone' (apex, axis,
        cos_max, solid angle omega; radius of the disk each ray leaves from) or 'window' (the
        sun's disk: dir, radius, area, and the cone of directions), or 'area'."""
        L = light if light is not None else self.lights[0]
        if getattr(L, "area_patch", False):
            raise ValueError("the reference models whole lights, not the bake's area-light samples")
        if L.kind == "SUN":
            w = np.asarray(L.direction, float)
            w = w / np.linalg.norm(w)
            h = 0.5 * float(getattr(L, "angle", 0.0))
            rad = self.r + (self.far * np.tan(h) if h > 0 else 0.0)
            return {"kind": "window", "dir": w, "radius": rad, "area": np.pi * rad**2, "half_angle": h}
        lp = np.asarray(L.position, float) - self.origin
        if L.kind == "AREA":
            n = np.asarray(L.direction, float) / np.linalg.norm(L.direction)
            u = np.asarray(L.axis_u, float)
            v = np.cross(-n, u)
            reach = 0.5 * np.hypot(L.size, L.size_y)
            dist = np.linalg.norm(self.c - lp)
            cands = [(n, 0.0)]  # the front hemisphere
            if dist > self.r + reach:
                cands.append(((self.c - lp) / dist, np.sqrt(1 - ((self.r + reach) / dist) ** 2)))
            h = 0.5 * float(L.spread)
            if h < 0.5 * np.pi:
                cands.append((n, np.cos(h)))
            axis, cmax = max(cands, key=lambda t: t[1])  # the narrowest cone that holds the light
            return {
                "kind": "area",
                "apex": lp,
                "axis": axis,
                "cos_max": cmax,
                "omega": 2 * np.pi * (1 - cmax),
                "n": n,
                "u": u,
                "v": v,
            }
        r = float(getattr(L, "radius", 0.0))
        dist = np.linalg.norm(self.c - lp)
        if dist > self.r + r:
            axis = (self.c - lp) / dist
            cmax = np.sqrt(1 - ((self.r + r) / dist) ** 2)
        else:  # the light among the glass: every direction
            axis, cmax = np.array([0.0, 0, -1]), -1.0
        if L.kind == "SPOT":
            ch = np.cos(0.5 * L.spot_size)
            if 1 - ch < 1 - cmax:
                axis = np.asarray(L.direction, float) / np.linalg.norm(L.direction)
                cmax = ch
        # Blender's Soft Falloff (the default) makes the light a disk of radius r facing each lit
        # point; the rays toward a point at distance d leave through that disk seen obliquely,
        # which for the lit point d along the ray is a disk of radius rho across the ray with
        # rho^2 (1 + rho^2 / d^2) = r^2 (d: the distance to the glass centre). Off, the light is
        # a sphere of radius r: across every ray direction the full disk of radius r.
        rho = r
        if r > 0 and getattr(L, "soft_falloff", True):
            rho = np.sqrt(0.5 * (-(dist**2) + np.sqrt(dist**4 + 4 * dist**2 * r * r)))
        return {
            "kind": "cone",
            "apex": lp,
            "axis": axis,
            "cos_max": cmax,
            "omega": 2 * np.pi * (1 - cmax),
            "radius": r,
            "rho": rho,
        }

    @staticmethod
    def _cone(a, b, axis, cmax):
        """Directions in the cone about ``axis`` (cos >= cmax), equal solid angle per (a, b) cell."""
        e1, e2 = _basis(axis)
        ct = 1 - a * (1 - cmax)
        st = np.sqrt(np.clip(1 - ct * ct, 0, 1))
        ph = 2 * np.pi * b
        return ct[:, None] * axis + (st * np.cos(ph))[:, None] * e1 + (st * np.sin(ph))[:, None] * e2

    def _light_photons(self, a, b, channels, light=None, a2=None, b2=None):
        """Origins, directions and initial weights (n, k) [W] of photons from unit-square samples:
        (a, b) pick the direction, (a2, b2) the point on a light with extent (independent)."""
        L = light if light is not None else self.lights[0]
        dom = self.light_domain(L)
        col = np.asarray(L.color, float)[list(channels)]
        n = a.size
        if a2 is None:
            a2, b2 = a, b
        # equal-area polar map of the unit square to the unit disk (a: radius^2, b: angle); on
        # the tests' round glass it stratifies better than the concentric map (0.63% against
        # 0.89% noise on the ball lens, equal on a bumpy sphere lit off axis)
        x, y = np.sqrt(a) * np.cos(2 * np.pi * b), np.sqrt(a) * np.sin(2 * np.pi * b)
        x2, y2 = np.sqrt(a2) * np.cos(2 * np.pi * b2), np.sqrt(a2) * np.sin(2 * np.pi * b2)
        if dom["kind"] == "window":
            w = dom["dir"]
            e1, e2 = _basis(w)
            h = dom["half_angle"]
            if h > 0:
                # a sun of angle 2h: radiance S / (pi sin^2 h) over the cone of half angle h
                # (Cycles: eval_fac = 1 / (pi sin^2 h), directions uniform in the cone), from a
                # window across the mean direction wide enough for every ray toward the glass
                d = self._cone(a, b, w, np.cos(h))
                o = self.c - self.far * w + dom["radius"] * (x2[:, None] * e1 + y2[:, None] * e2)
                L_sun = float(L.strength) / (np.pi * np.sin(h) ** 2)
                flux = L_sun * (d @ w) * dom["area"] * 2 * np.pi * (1 - np.cos(h))
            else:
                o = self.c - self.far * w + dom["radius"] * (x[:, None] * e1 + y[:, None] * e2)
                d = np.broadcast_to(w, o.shape).copy()
                flux = np.full(n, float(L.strength) * dom["area"])
        elif dom["kind"] == "area":
            # one-sided Lambertian emitter of radiance P / (pi A) (Cycles: eval_fac = invarea / pi),
            # times the spread's soft-box factor, which keeps the flux at P
            d = self._cone(a, b, dom["axis"], dom["cos_max"])
            hu, hv = 0.5 * float(L.size), 0.5 * float(L.size_y)
            if L.shape in ("DISK", "ELLIPSE"):
                pu, pv = hu * x2, hv * y2
                area = np.pi * hu * hv
            else:
                pu, pv = hu * (2 * a2 - 1), hv * (2 * b2 - 1)
                area = 4 * hu * hv
            nrm = dom["n"]
            o = dom["apex"] + pu[:, None] * dom["u"] + pv[:, None] * dom["v"] + 1e-9 * self.r * nrm
            ct = d @ nrm
            radiance = float(L.power) / (np.pi * area)
            flux = radiance * np.clip(ct, 0, None) * _spread(ct, float(L.spread)) * area * dom["omega"]
        else:
            d = self._cone(a, b, dom["axis"], dom["cos_max"])
            o = np.broadcast_to(dom["apex"], d.shape).copy()
            intensity = float(L.power) / (4 * np.pi)  # Cycles: eval_fac = 1 / (4 pi) per unit disk
            if dom["radius"] > 0:
                # the ray leaves from a point of the disk across it (uniform: uniform radiance);
                # a sphere light emits it from the sphere's front, on the same line
                e1 = np.cross(d, np.where(np.abs(d[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
                e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
                e2 = np.cross(d, e1)
                p = dom["rho"] * (x2[:, None] * e1 + y2[:, None] * e2)
                o = o + p
                intensity *= (dom["rho"] / dom["radius"]) ** 2
            flux = np.full(n, intensity * dom["omega"])
            if L.kind == "SPOT":
                sd = np.asarray(L.direction, float) / np.linalg.norm(L.direction)
                flux = flux * cycles_spot_attenuation(d @ sd, L.spot_size, L.spot_blend)
        return o, d, flux[:, None] * col[None, :]

    # transport --------------------------------------------------------------------------------
    def _walk(self, o, d, w, ior, ka, col, record=False):
        """Follow photons (local coordinates) through the scene for one IOR set.

        ``w`` (n, k) initial weights; ``ior`` (n_glass,), ``ka`` and ``col`` (n_glass, k) for the
        k channels that share these paths. Returns books (len(BOOKS), k) and the landings
        (photon index, receiver number, uv, weight); with ``record`` also per-ray fate and the
        last glass event's point and outgoing direction.
        """
        W = self.world
        n, k = w.shape
        books = np.zeros((len(BOOKS), k))
        books[_B["emitted"]] = w.sum(axis=0)
        ior_x = np.append(ior, 1.0)  # index -1 = air
        ka_x = np.vstack([ka, np.zeros((1, k))])
        absorbing = bool((ka > 0).any())
        tinted = bool((col != 1).any())
        C = self.cap + 1  # at most cap entries
        cols = np.arange(C)
        stack = np.full((n, C), -1, np.int16)
        depth = np.zeros(n, np.int64)
        events = np.zeros(n, np.int64)
        top = np.full(n, -1, np.int64)  # the current medium (air = -1)
        idx = np.arange(n)
        land_i, land_r, land_uv, land_w = [], [], [], []
        fate = np.full(n, -1, np.int8) if record else None
        last_p = o.copy() if record else None
        last_d = d.copy() if record else None
        ev_all = np.zeros(n, np.int64) if record else None
        o = o.copy()
        d = d.copy()
        w = w.copy()
        prev = o  # where the current segment began (the last event's point, not the offset origin)
        while idx.size:
            ok, prim, b1, b2 = W.hit(o, d)
            had = events > 0
            # no hit: the photon leaves the scene
            gone = ~ok
            books[_B["missed_receiver"]] += w[gone & had].sum(axis=0)
            books[_B["missed_glass"]] += w[gone & ~had].sum(axis=0)
            if record:
                fate[idx[gone]] = np.where(had[gone], MISSED_RECEIVER, MISSED_GLASS)
            p = W.point(prim, b1, b2)
            # Beer-Lambert on the segment just travelled, in the medium on top of the stack
            if absorbing:
                seg = np.linalg.norm(p - prev, axis=1)
                att = np.where(ok[:, None], np.exp(-ka_x[top] * seg[:, None]), 1.0)
                books[_B["absorbed"]] += (w * (1 - att)).sum(axis=0)
                w = w * att
            obj = np.where(ok, W.obj[prim], -1)
            # receivers: land after a glass event, else direct light (not the caustic)
            rec = ok & (obj < 0)
            direct = rec & ~had
            books[_B["missed_glass"]] += w[direct].sum(axis=0)
            land = rec & had
            if land.any():
                land_i.append(idx[land])
                land_r.append(-1 - obj[land])
                land_uv.append(W.uv_at(prim[land], b1[land], b2[land]))
                land_w.append(w[land])
            # glass: the cap first
            gl = ok & (obj >= 0)
            capped = gl & (events >= self.cap)
            books[_B["cap"]] += w[capped].sum(axis=0)
            if record:
                fate[idx[direct]] = MISSED_GLASS
                fate[idx[land]] = LANDED
                fate[idx[capped]] = CAP
            go = gl & ~capped
            idx, d, w, p, prim, b1, b2 = idx[go], d[go], w[go], p[go], prim[go], b1[go], b2[go]
            stack, depth, events, top, X = stack[go], depth[go], events[go] + 1, top[go], obj[go]
            m = idx.size
            if not m:
                break
            nrm, ng = W.shading_normal(prim, b1, b2, d)
            model = self.model[X]
            newd = np.empty_like(d)
            mir = model == 2
            die = ~mir
            # MIRROR: reflect, weight x colour, media unchanged
            if mir.any():
                newd[mir] = _reflect(d[mir], nrm[mir])
                cx = col[X[mir]]
                books[_B["absorbed"]] += (w[mir] * (1 - cx)).sum(axis=0)
                w[mir] *= cx
            # SOLID and SHEET: the medium stack. Entering (d . ng < 0) pushes X; leaving removes X
            # wherever it is; leaving an X not on the stack (an inconsistent mesh) goes from X into
            # the current medium with the stack unchanged.
            entering = np.sum(d * ng, axis=1) < 0
            enter = die & entering
            leave = die & ~entering
            pos = np.full(m, -1)
            if leave.any():
                li = np.nonzero(leave)[0]
                on = (stack[li] == X[li, None]) & (cols[None, :] < depth[li, None])
                f = on.any(axis=1)
                pos[li[f]] = C - 1 - np.argmax(on[f, ::-1], axis=1)
            stray = leave & (pos < 0)
            leave &= pos >= 0
            new_top = top.copy()
            new_top[enter] = X[enter]
            lt = np.nonzero(leave & (pos == depth - 1))[0]  # leaving the current medium
            new_top[lt] = np.where(depth[lt] >= 2, stack[lt, np.maximum(depth[lt] - 2, 0)], -1)
            n1 = np.where(stray, ior_x[X], ior_x[top])
            n2 = np.where(stray, ior_x[top], ior_x[new_top])
            straight = die & (n1 == n2)
            newd[straight] = d[straight]
            bend = np.nonzero(die & ~straight)[0]
            if bend.size:
                t, tir, T = _fresnel_snell(d[bend], nrm[bend], n1[bend], n2[bend])
                ti = bend[tir]  # total internal reflection: reflect, stack and weight unchanged
                newd[ti] = _reflect(d[ti], nrm[ti])
                enter[ti] = False
                leave[ti] = False
                new_top[ti] = top[ti]
                ri = bend[~tir]
                newd[ri] = t[~tir]
                Tr = T[~tir][:, None]
                books[_B["fresnel"]] += (w[ri] * (1 - Tr)).sum(axis=0)
                w[ri] *= Tr
            if enter.any():
                ei = np.nonzero(enter)[0]
                stack[ei, np.minimum(depth[ei], C - 1)] = X[ei]
                depth[ei] += 1
                if tinted:  # the colour of an entered object, once per entry
                    cx = col[X[ei]]
                    books[_B["absorbed"]] += (w[ei] * (1 - cx)).sum(axis=0)
                    w[ei] *= cx
            if leave.any():
                li = np.nonzero(leave)[0]
                sub = stack[li]
                shifted = np.concatenate([sub[:, 1:], np.full((li.size, 1), -1, sub.dtype)], axis=1)
                stack[li] = np.where(cols[None, :] >= pos[li, None], shifted, sub)
                depth[li] -= 1
            top = new_top
            # the next segment starts a little off the surface, on the side it goes to
            side = np.where(np.sum(newd * ng, axis=1) >= 0, self.eps, -self.eps)
            o = p + side[:, None] * ng + self.eps * newd
            prev = p
            d = newd
            if record:
                last_p[idx] = p
                last_d[idx] = newd
                ev_all[idx] = events
        if land_i:
            li = np.concatenate(land_i)
            lr = np.concatenate(land_r)
            lu = np.concatenate(land_uv)
            lw = np.concatenate(land_w)
        else:
            li, lr, lu, lw = np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, k))
        out = {"i": li, "receiver": lr, "uv": lu, "w": lw}
        if record:
            out.update(fate=fate, last_p=last_p, last_d=last_d, events=ev_all)
        return books, out

    def _groups(self, channels):
        """Channels that share their paths (the same IOR in every glass)."""
        out = {}
        for ch in channels:
            out.setdefault(tuple(self.ior[:, ch]), []).append(ch)
        return list(out.values())

    def trace_rays(self, o, d, channel=1, weight=None):
        """Follow given world-space rays for one channel: fate (LANDED, MISSED_GLASS,
        MISSED_RECEIVER, CAP), receiver, uv and weight of the landed ones, and each ray's last
        glass event (point in world space, outgoing direction)."""
        o = np.atleast_2d(np.asarray(o, float)) - self.origin
        d = np.atleast_2d(np.asarray(d, float))
        d = d / np.linalg.norm(d, axis=1)[:, None]
        n = o.shape[0]
        w = np.ones((n, 1)) if weight is None else np.asarray(weight, float).reshape(n, 1)
        ch = [channel]
        books, rec = self._walk(o, d, w, self.ior[:, channel], self.ka[:, ch], self.color[:, ch], record=True)
        out_w = np.zeros(n)
        out_w[rec["i"]] = rec["w"][:, 0]
        uv = np.full((n, 2), np.nan)
        uv[rec["i"]] = rec["uv"]
        r = np.full(n, -1)
        r[rec["i"]] = rec["receiver"]
        return {
            "fate": rec["fate"],
            "weight": out_w,
            "uv": uv,
            "receiver": r,
            "last_p": rec["last_p"] + self.origin,
            "last_d": rec["last_d"],
            "events": rec["events"],
            "books": dict(zip(BOOKS, books[:, 0], strict=True)),
        }

    def run(self, m, seed=0, channels=(0, 1, 2), stratified=True, chunk=1 << 19):
        """m x m photons (stratified, or independent uniform with ``stratified=False``).

        Deterministic for a seed, so kept on disk (:func:`_cached`) where ``CAUSTIC_REFERENCE_CACHE``
        names a folder: keyed by this file's source, numpy's version, every field of the scene and
        every argument, so the second suite of CI (bpy 4.2) reuses the first's photons."""
        args = (self.size, self.cap, self.eps, m, seed, tuple(channels), stratified, chunk)
        run = lambda: self._run(m, seed, channels, stratified, chunk)  # noqa: E731
        return _cached((self.sc, args), run) if self.cache else run()

    def _run(self, m, seed, channels, stratified, chunk):
        rng = np.random.default_rng(seed)
        s = self.size
        nrec = len(self.receivers)
        acc = np.zeros((3, nrec * s * s))
        books = np.zeros((len(BOOKS), 3))
        groups = self._groups(channels)
        N = m * m
        jj, ii = np.divmod(np.arange(N), m)
        per_light = []
        for light in self.lights:
            # a second stratified set for where on a light with extent a photon leaves, paired
            # with the directions by a random permutation (padded 2D + 2D stratification)
            perm = rng.permutation(N)
            before = books.copy()
            for st in range(0, N, chunk):
                i = ii[st : st + chunk]
                j = jj[st : st + chunk]
                i2, j2 = ii[perm[st : st + chunk]], jj[perm[st : st + chunk]]
                if stratified:
                    a = (i + rng.random(i.size)) / m
                    b = (j + rng.random(j.size)) / m
                    a2 = (i2 + rng.random(i.size)) / m
                    b2 = (j2 + rng.random(j.size)) / m
                else:
                    a, b, a2, b2 = (rng.random(i.size) for _ in range(4))
                o, d, w = self._light_photons(a, b, (0, 1, 2), light, a2, b2)
                w = w / N
                live = w.max(axis=1) > 0
                for grp in groups:
                    bk, rec = self._walk(
                        o[live],
                        d[live],
                        w[live][:, grp],
                        self.ior[:, grp[0]],
                        self.ka[:, grp],
                        self.color[:, grp],
                    )
                    books[:, grp] += bk
                    # photons that start with zero weight (outside a spot's cone) emit nothing
                    col = np.floor(rec["uv"][:, 0] * s).astype(np.int64)
                    row = np.floor(rec["uv"][:, 1] * s).astype(np.int64)
                    inb = (col >= 0) & (col < s) & (row >= 0) & (row < s)
                    cell = rec["receiver"] * (s * s) + row * s + col
                    for q, c in enumerate(grp):
                        acc[c] += np.bincount(cell[inb], weights=rec["w"][inb, q], minlength=nrec * s * s)
                        books[_B["received"], c] += rec["w"][inb, q].sum()
                        books[_B["off_image"], c] += rec["w"][~inb, q].sum()
            per_light.append(
                {c: dict(zip(BOOKS, (books - before)[:, c].tolist(), strict=True)) for c in channels}
            )
        acc = acc.T.reshape(nrec, s * s, 3)
        area = self.texel_area.reshape(nrec, s * s, 1)
        img = np.where(area > 0, acc / np.where(area > 0, area, 1), 0.0)
        return RefImage(
            images=img.reshape(nrec, s, s, 3),
            books={c: dict(zip(BOOKS, books[:, c].tolist(), strict=True)) for c in channels},
            photons=N,
            extra={
                "domain": self.light_domain(),
                "off_texels_flux": float((acc * (area == 0)).sum()),
                "books_per_light": per_light,
            },
        )

    def image(self, photons_per_axis, seed=0, chunk=1 << 19, channels=(1,), stratified=True):
        """({channel: (size, size) image of the first receiver}, {channel: books dict})."""
        r = self.run(photons_per_axis, seed=seed, channels=channels, stratified=stratified, chunk=chunk)
        return {c: r.images[0, ..., c] for c in channels}, r.books

    def pair(self, m, seed=1, channels=(0, 1, 2)):
        """Two independent halves of m x m photons: (mean RefImage, {channel: noise of the mean}).

        noise(mean) = L1(a - b) / 2 / L1(mean) over all receivers (each half's noise is
        L1(a - b) / sqrt 2, and the mean of two independent halves has 1 / sqrt 2 of that).
        """
        a = self.run(m, seed=seed, channels=channels)
        b = self.run(m, seed=seed + 1, channels=channels)
        mean = 0.5 * (a.images + b.images)
        noise = {}
        for c in channels:
            tot = np.abs(mean[..., c]).sum()
            noise[c] = float(np.abs(a.images[..., c] - b.images[..., c]).sum() / 2 / tot) if tot > 0 else 0.0
        books = {c: {k: 0.5 * (a.books[c][k] + b.books[c][k]) for k in BOOKS} for c in channels}
        extra = {"noise": noise, "halves": (a.images, b.images)}
        return RefImage(mean, books, a.photons + b.photons, extra=extra), noise


def _digest(h, x):
    """Feed ``x`` (dataclasses, arrays, numbers, strings, sequences, dicts) into hash ``h``."""
    import dataclasses

    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        h.update(type(x).__name__.encode())
        for f in dataclasses.fields(x):
            h.update(f.name.encode())
            _digest(h, getattr(x, f.name))
    elif isinstance(x, np.ndarray):
        h.update(str((x.dtype.str, x.shape)).encode())
        h.update(np.ascontiguousarray(x).tobytes())
    elif isinstance(x, (list, tuple)):
        h.update(f"[{len(x)}".encode())
        for y in x:
            _digest(h, y)
    elif isinstance(x, dict):
        for k in sorted(x, key=repr):
            _digest(h, k)
            _digest(h, x[k])
    else:
        h.update(repr(x).encode())


def _cached(key, compute):
    """``compute()`` once per key in the folder ``$CAUSTIC_REFERENCE_CACHE`` (no folder: always)."""
    import hashlib
    import os
    import pickle

    folder = os.environ.get("CAUSTIC_REFERENCE_CACHE")
    if not folder:
        return compute()
    h = hashlib.sha256()
    with open(__file__, "rb") as fh:
        h.update(fh.read())
    from importlib.metadata import version

    _digest(h, (np.__version__, version("embreex"), key))
    path = os.path.join(folder, h.hexdigest()[:32] + ".pkl")
    if os.path.exists(path):
        with open(path, "rb") as fh:
            return pickle.load(fh)
    out = compute()
    os.makedirs(folder, exist_ok=True)
    tmp = f"{path}.{os.getpid()}.tmp"
    with open(tmp, "wb") as fh:
        pickle.dump(out, fh)
    os.replace(tmp, path)
    return out


def rel_l1(a, b):
    return float(np.abs(np.asarray(a, float) - b).sum() / np.abs(b).sum())


def reference_noise(ref, m, channel=1):
    """Relative L1 noise of ONE half's image (L1(a - b) / sqrt 2 against the mean) and the mean
    image of the first receiver."""
    a, _ = ref.image(m, seed=1, channels=(channel,))
    b, _ = ref.image(m, seed=2, channels=(channel,))
    a, b = a[channel], b[channel]
    return float(np.abs(a - b).sum() / np.sqrt(2) / (0.5 * (a + b)).sum()), 0.5 * (a + b)

"""The caustic bake on the CPU, numpy only (no bpy, no GL): the paper's passes with exact hits.

Pipeline (DESIGN §3, issue 4), one pass per colour channel with dispersion, one otherwise:

1. :func:`fit_light_frame`: a perspective frustum from a point or spot light that just encloses
   the glass's bounding sphere, an orthographic box for a sun. A light inside that sphere is a
   :class:`SceneError`.
2. A ray grid of ``rays x rays`` vertices over the frame, split into triangles (two per cell).
   Each triangle's emitted flux is exact for its footprint: the solid angle of the spherical
   triangle of its three corner directions times I (times the spot factor, averaged over the
   corners), or its area times S for a sun.
3. First interface (exact, :class:`~caustic_addon.core.tracing.MeshTracer`), smooth normals as
   Cycles shades them; triangles that straddle the glass's silhouette are clipped to it: the
   silhouette point on each crossing grid edge is found by bisection and becomes a ray of its
   own, so those triangles carry the flux of their part on the glass instead of being dropped.
4. Snell + Fresnel in, second interface exact, Snell + Fresnel out (TIR marked, not NaN),
   Beer-Lambert along the inside path; a SHEET refracts once, a MIRROR reflects.
5. Receiver hit: analytic for a planar receiver with an affine UV map (the hit's UV is the map's
   value, extended past the border so that triangles straddling it are clipped by the texel grid,
   not dropped), an exact mesh hit otherwise.
6. Per ray, the four neighbour triplets in a 2PP frame perpendicular to the exit ray give A, B, C
   (eq. 7, :mod:`caustic_addon.core.rayspace`) and the area at the receiver (eq. 8); their
   E / (|Area| + eps) averaged (eq. 10) is returned per ray in ``extra['eq8_irradiance']``.
7. The bake: each ray-grid triangle lands on the receiver's UV map and deposits exactly its own
   flux, uniformly over its |landing area| (no culling by winding: folds flip triangles), with
   exact texel coverage (:func:`caustic_addon.core.raster.splat_exact`); each texel is divided
   by its world-space area. Triangles whose corners entered or left the glass on different smooth
   patches (a sharp edge), or that had TIR, got lost inside, or missed the receiver are dropped
   and their flux is counted.

Flux books (W; the mean of the three channels, per channel in ``extra['flux_rgb']``):
``flux_emitted`` is what left the light toward the glass (the triangles on the glass after the
silhouette clip); ``flux_received`` what the texture holds; ``flux_dropped`` what dropped
triangles carried (after Fresnel); ``flux_lost`` Fresnel reflection and absorption. They balance:
received + dropped + lost = emitted.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from . import optics, rayspace
from .raster import splat_exact, splat_supersampled
from .scene import BakeResult, BakeSettings, CausticScene, SceneError
from .tracing import MeshTracer, face_components

__all__ = [
    "LightFrame",
    "fit_light_frame",
    "glass_bounds",
    "bake_caustics",
    "texel_world_area",
    "trace_paths",
    "MODEL_CODES",
]

MODEL_CODES = {"SOLID": 0, "SHEET": 1, "MIRROR": 2}

# per-ray status after a trace
OK, MISS_GLASS, TIR, LOST_INSIDE, MISS_RECEIVER, TIR_IN = 0, 1, 2, 3, 4, 5

#: ray start offsets (second interface), relative to the glass's size
_OFFSET = 1e-7
#: inward shift of the second interface's float32 search start, relative to the glass's size
_NUDGE = 1e-6


def glass_bounds(glasses):
    """Centre (bounding-box centre) and radius (farthest vertex) of all glass vertices."""
    v = np.concatenate([g.vertices[np.unique(g.faces)] for g in glasses])
    c = 0.5 * (v.min(axis=0) + v.max(axis=0))
    r = float(np.sqrt(((v - c) ** 2).sum(axis=1).max()))
    return c, r


def _basis(w):
    f = rayspace.frame_from_direction(np.asarray(w, dtype=np.float64))
    return f[0], f[1], f[2]


@dataclass
class LightFrame:
    """Where the ray grid lives. Grid parameters (s, t) in [-1, 1]^2.

    PERSPECTIVE: rays from ``origin`` (the light) through ``w + half (s x + t y)``.
    ORTHOGRAPHIC: rays along ``w`` from ``origin + half (s x + t y)``.
    """

    kind: str
    origin: np.ndarray
    x: np.ndarray
    y: np.ndarray
    w: np.ndarray
    half: float

    def rays(self, s, t):
        s = np.asarray(s, dtype=np.float64)[..., None]
        t = np.asarray(t, dtype=np.float64)[..., None]
        if self.kind == "PERSPECTIVE":
            d = self.w + self.half * (s * self.x + t * self.y)
            d = d / np.linalg.norm(d, axis=-1, keepdims=True)
            o = np.broadcast_to(self.origin, d.shape).copy()
        else:
            o = self.origin + self.half * (s * self.x + t * self.y)
            d = np.broadcast_to(self.w, o.shape).copy()
        return o, d


def fit_light_frame(light, glasses, tracer: MeshTracer | None = None) -> LightFrame:
    """The frame that just encloses the glass's bounding sphere (DESIGN §3.1)."""
    c, r = glass_bounds(glasses)
    if light.kind == "SUN":
        x, y, w = _basis(light.direction)
        return LightFrame("ORTHOGRAPHIC", c - w * (2.0 * r), x, y, w, r * (1 + 1e-9))
    to_c = c - light.position
    dist = float(np.linalg.norm(to_c))
    if dist <= r * (1 + 1e-9):
        inside = tracer is not None and _inside_mesh(tracer, light.position)
        names = ", ".join(f"'{g.name}'" for g in glasses)
        if inside:
            raise SceneError(f"Light '{light.name}' is inside the glass {names}; move it outside the glass.")
        raise SceneError(
            f"Light '{light.name}' is within the bounding sphere of the glass {names} "
            f"({dist:.4g} m from its centre, radius {r:.4g} m); move it farther than {r:.4g} m away."
        )
    x, y, w = _basis(to_c / dist)
    sin_a = r / dist
    half = sin_a / np.sqrt(max(1 - sin_a * sin_a, 1e-300)) * (1 + 1e-9)
    return LightFrame("PERSPECTIVE", light.position.copy(), x, y, w, float(half))


def _inside_mesh(tracer, p):
    """Parity of crossings along three directions (majority), for a closed mesh."""
    votes = 0
    for d in ([0.577, 0.577, 0.578], [-0.3, 0.8, -0.52], [0.1, -0.2, 0.97]):
        d = np.asarray(d) / np.linalg.norm(d)
        o = np.asarray(p, dtype=np.float64)[None]
        n_hit = 0
        for _ in range(1000):
            h = tracer.intersect(o, d[None])
            if not h["hit"][0]:
                break
            n_hit += 1
            o = h["p"] + d[None] * (1e-6 * tracer.scale)
        votes += n_hit % 2
    return votes >= 2


# ---------------------------------------------------------------------------------------------
# scene preparation


@dataclass
class _Glass:
    tracer: MeshTracer
    glass_of_face: np.ndarray
    patch: np.ndarray  #: smooth patch label per face
    ior: np.ndarray  #: (n_glass, 3)
    ka: np.ndarray  #: (n_glass, 3)
    color: np.ndarray  #: (n_glass, 3)
    model: np.ndarray  #: (n_glass,) MODEL_CODES


def _prepare_glass(glasses) -> _Glass:
    vs, fs, ns, gof = [], [], [], []
    off = 0
    for k, g in enumerate(glasses):
        vs.append(g.vertices)
        fs.append(g.faces + off)
        if g.normals is not None and g.normals.shape == g.vertices.shape:
            ns.append(g.normals / np.linalg.norm(g.normals, axis=1, keepdims=True).clip(1e-300))
        else:
            from .tracing import vertex_normals

            ns.append(vertex_normals(g.vertices, g.faces))
        gof.append(np.full(g.faces.shape[0], k))
        off += g.vertices.shape[0]
    v, f, n = np.concatenate(vs), np.concatenate(fs), np.concatenate(ns)
    tracer = MeshTracer(v, f, n)
    return _Glass(
        tracer=tracer,
        glass_of_face=np.concatenate(gof),
        patch=face_components(f),
        ior=np.array([g.ior for g in glasses]),
        ka=np.array([g.absorption for g in glasses]),
        color=np.array([g.color for g in glasses]),
        model=np.array([MODEL_CODES[g.model] for g in glasses]),
    )


@dataclass
class _Receiver:
    plane: tuple | None
    affine: np.ndarray | None  #: (4, 2): uv = [p, 1] @ affine
    tracer: MeshTracer | None
    uv: np.ndarray  #: (m, 3, 2)
    island: np.ndarray  #: per face


def _prepare_receiver(rec) -> _Receiver:
    uv = rec.uv
    e1 = uv[:, 1] - uv[:, 0]
    e2 = uv[:, 2] - uv[:, 0]
    uv_area = np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum()
    if not uv_area > 0:
        raise SceneError(f"Receiver '{rec.name}' has no UV layout (every face has zero UV area); unwrap it.")
    plane = rec.plane()
    affine = None
    if plane is not None:
        p = rec.vertices[rec.faces].reshape(-1, 3)
        q = uv.reshape(-1, 2)
        a = np.concatenate([p - plane[0], np.ones((p.shape[0], 1))], axis=1)
        x, *_ = np.linalg.lstsq(a, q, rcond=None)
        err = np.abs(a @ x - q).max()
        if err <= 1e-9 * max(np.ptp(q, axis=0).max(), 1e-300):
            affine = x
    tracer = None
    island = np.zeros(rec.faces.shape[0], dtype=np.int64)
    if affine is None:
        tracer = MeshTracer(rec.vertices, rec.faces)
        f = rec.faces

        def same_uv(fa, fb, edge):
            ok = np.ones(fa.size, bool)
            for vid in (edge[:, 0], edge[:, 1]):
                ka = np.argmax(f[fa] == vid[:, None], axis=1)
                kb = np.argmax(f[fb] == vid[:, None], axis=1)
                ok &= np.all(np.abs(uv[fa, ka] - uv[fb, kb]) <= 1e-9, axis=1)
            return ok

        island = face_components(f, same_uv)
    return _Receiver(plane, affine, tracer, uv, island)


def texel_world_area(receiver, size: int) -> np.ndarray:
    """World-space area [m^2] of the receiver inside each texel of its UV map, (size, size)."""
    p = receiver.vertices[receiver.faces]
    wa = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    return splat_exact(receiver.uv * size, wa, size, size)


# ---------------------------------------------------------------------------------------------
# tracing


def _orient_normal(d, ns, ng):
    """The smooth normal where it agrees with the geometric side of the ray, else the geometric."""
    agree = np.sign(np.sum(d * ns, axis=1)) == np.sign(np.sum(d * ng, axis=1))
    return np.where(agree[:, None], ns, ng)


def trace_paths(gl: _Glass, rc: _Receiver, o, d, first, channel: int):
    """Trace rays from the light through the glass to the receiver for one channel's IOR.

    ``first`` is the first glass hit of (o, d). Returns a dict of per-ray arrays: ``status``,
    ``patch_in``, ``patch_out``, ``island``, ``uv``, ``trans`` (n, 3) (Fresnel x absorption x
    colour of what reaches the receiver), ``carried`` (n, 3) (what was still travelling where the
    path ended), exit ray ``S``, ``D``, receiver distance ``t_r``, receiver normal ``n_r``.
    """
    n = o.shape[0]
    status = np.full(n, MISS_GLASS, dtype=np.int8)
    hit = first["hit"]
    face = np.where(hit, first["prim"], 0)
    gid = gl.glass_of_face[face]
    model = gl.model[gid]
    ior = gl.ior[gid, channel]
    ka = gl.ka[gid]
    color = gl.color[gid]
    trans = np.zeros((n, 3))
    carried = np.zeros((n, 3))
    S = first["p"].copy()
    D = d.copy()
    patch_in = np.where(hit, gl.patch[face], -1)
    patch_out = patch_in.copy()
    ng1 = first["ng"]
    n1 = _orient_normal(d, first["ns"], ng1)
    entering = np.sum(d * ng1, axis=1) < 0
    eta1 = np.where(entering, 1.0 / ior, ior)
    t1, tir1 = optics.refract(d, n1, eta1)
    _, T1, _ = optics.fresnel_dielectric(d, n1, eta1)
    status[hit] = OK
    # MIRROR: reflect, keep the colour
    mir = hit & (model == 2)
    D[mir] = optics.reflect(d[mir], n1[mir])
    trans[mir] = color[mir]
    # SHEET: refract once; the inside path runs to the receiver (absorption added below)
    sheet = hit & (model == 1)
    D[sheet] = t1[sheet]
    trans[sheet] = (T1[sheet])[:, None] * color[sheet]
    # SOLID: in, through, out
    solid = hit & (model == 0)
    tir_in = solid & tir1
    status[tir_in | (sheet & tir1)] = TIR_IN  # reflected at entry: T1 = 0, nothing travels on
    go = solid & ~tir1
    idx = np.nonzero(go)[0]
    if idx.size:
        # start the search a little inside: a ray refracted almost along the surface (IOR < 1
        # near TIR) must not begin outside the glass after float32 rounding
        inward = np.where(entering[idx, None], -ng1[idx], ng1[idx]) * (_NUDGE * gl.tracer.scale)
        sec = gl.tracer.intersect(S[idx], t1[idx], offset=_OFFSET, exclude=first["prim"][idx], nudge=inward)
        h2 = sec["hit"]
        # no second hit: in a closed mesh only a ray grazing the silhouette does that (it touched
        # the mesh at an edge and left within the start offset: inside path 0), so it goes on
        # refracted back out where it came in
        graze = ~h2
        gi = idx[graze]
        if gi.size:
            t_out, tir_g = optics.refract(t1[gi], n1[gi], ior[gi])
            _, T1b, _ = optics.fresnel_dielectric(t1[gi], n1[gi], ior[gi])
            D[gi] = t_out
            trans[gi] = (T1[gi] * T1b)[:, None] * color[gi]
            status[gi[tir_g]] = TIR
            carried[gi[tir_g]] = T1[gi[tir_g], None] * color[gi[tir_g]]
        lost = idx[~h2 & ~graze]
        status[lost] = LOST_INSIDE
        carried[lost] = T1[lost, None] * color[lost]
        j = idx[h2]
        dj = t1[j]
        ng2 = sec["ng"][h2]
        n2 = _orient_normal(dj, sec["ns"][h2], ng2)
        leaving = np.sum(dj * ng2, axis=1) > 0
        eta2 = np.where(leaving, ior[j], 1.0 / ior[j])
        t2, tir2 = optics.refract(dj, n2, eta2)
        _, T2, _ = optics.fresnel_dielectric(dj, n2, eta2)
        path = sec["t"][h2]
        absorb = optics.beer_lambert(ka[j], path[:, None])
        S[j] = sec["p"][h2]
        D[j] = t2
        patch_out[j] = gl.patch[sec["prim"][h2]]
        trans[j] = (T1[j] * T2)[:, None] * absorb * color[j]
        jt = j[tir2]
        status[jt] = TIR
        carried[jt] = (T1[jt])[:, None] * absorb[tir2] * color[jt]
    # receiver
    uv = np.zeros((n, 2))
    island = np.zeros(n, dtype=np.int64)
    t_r = np.full(n, np.inf)
    n_r = np.zeros((n, 3))
    live = np.nonzero(status == OK)[0]
    if live.size:
        So, Do = S[live], D[live]
        if rc.affine is not None:
            p0, nn = rc.plane
            den = Do @ nn
            with np.errstate(divide="ignore", invalid="ignore"):
                tt = ((p0 - So) @ nn) / den
            okr = np.isfinite(tt) & (tt > 0)
            pr = So + np.where(okr, tt, 0)[:, None] * Do
            uv[live] = np.concatenate([pr - p0, np.ones((live.size, 1))], axis=1) @ rc.affine
            n_r[live] = nn
        else:
            hr = rc.tracer.intersect(So, Do)
            okr = hr["hit"]
            tt = hr["t"]
            fr = np.where(okr, hr["prim"], 0)
            uv[live] = np.einsum("nk,nkj->nj", hr["b"], rc.uv[fr])
            island[live] = rc.island[fr]
            n_r[live] = hr["ng"]
        t_r[live] = np.where(okr, tt, np.inf)
        miss = live[~okr]
        status[miss] = MISS_RECEIVER
        carried[miss] = trans[miss]
        # the sheet's inside path (to the receiver) absorbs
        sl = live[okr & sheet[live] & entering[live]]
        if sl.size:
            trans[sl] *= optics.beer_lambert(ka[sl], t_r[sl, None])
    ok = status == OK
    carried[ok] = trans[ok]
    return {
        "status": status,
        "patch_in": patch_in,
        "patch_out": patch_out,
        "island": island,
        "uv": uv,
        "trans": trans,
        "carried": carried,
        "S": S,
        "D": D,
        "t_r": t_r,
        "n_r": n_r,
    }


# ---------------------------------------------------------------------------------------------
# the ray grid and its triangles


def _grid(frame: LightFrame, n: int):
    g = np.linspace(-1.0, 1.0, n)
    s, t = np.meshgrid(g, g)  # [j, i]: s varies along axis 1
    return s.reshape(-1), t.reshape(-1)


def _grid_triangles(n: int) -> np.ndarray:
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1))
    v00 = (j * n + i).reshape(-1)
    v10 = v00 + 1
    v01 = v00 + n
    v11 = v01 + 1
    return np.concatenate([np.stack([v00, v10, v11], 1), np.stack([v00, v11, v01], 1)])


def _class_key(path):
    """One integer per ray naming everything that must agree across a landing triangle: the
    fate (status), the smooth patches it entered and left by, the receiver's UV island."""
    st = path["status"].astype(np.int64)
    pin = path["patch_in"].astype(np.int64) + 1
    pout = path["patch_out"].astype(np.int64) + 1
    isl = path["island"].astype(np.int64)
    return ((st * 1_000_003 + pin) * 1_000_003 + pout) * 1_000_003 + isl


class _Tracer:
    """Traces grid rays (s, t) of the frame all the way, for one channel."""

    def __init__(self, frame, gl, rc, channel):
        self.frame, self.gl, self.rc, self.channel = frame, gl, rc, channel

    def __call__(self, s, t):
        o, d = self.frame.rays(s, t)
        first = self.gl.tracer.intersect(o, d)
        return o, d, trace_paths(self.gl, self.rc, o, d, first, self.channel)


def _clip_by_class(key_fn, s, t, tris, key, iters=36):
    """Split ray-grid triangles whose corners differ in class (missed the glass, TIR, another
    smooth patch or UV island) along the boundary between the classes.

    The boundary on each crossing grid edge is found by bisection with full traces; the two
    rays that bracket it (2^-iters of the edge apart) become corners of the two parts, each on
    its own side. A triangle with two classes becomes a triangle and a quad (two triangles);
    with three classes it is left whole (and so dropped). Returns the new rays' (s, t) and the
    triangles as indices into the extended ray arrays, with a flag for unresolved ones.
    """
    k = key[tris]
    n_cls = 1 + (k[:, 0] != k[:, 1]) + ((k[:, 2] != k[:, 0]) & (k[:, 2] != k[:, 1]))
    same = (k[:, 0] == k[:, 1]) & (k[:, 1] == k[:, 2])
    two = ~same & (n_cls == 2)
    keep = tris[same | (n_cls == 3)]
    unresolved = np.concatenate([np.zeros((same).sum(), bool), np.ones((n_cls == 3).sum(), bool)])
    keep = np.concatenate([tris[same], tris[n_cls == 3]])
    mixed = tris[two]
    if mixed.size == 0:
        return s, t, keep, unresolved
    a = mixed.reshape(-1)
    b = np.roll(mixed, -1, axis=1).reshape(-1)
    cross = key[a] != key[b]
    pair = np.unique(np.sort(np.stack([a[cross], b[cross]], 1), axis=1), axis=0)
    pa, pb = pair[:, 0], pair[:, 1]
    lo = np.zeros(pa.size)
    hi = np.ones(pa.size)
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        on_a = key_fn(s[pa] + mid * (s[pb] - s[pa]), t[pa] + mid * (t[pb] - t[pa])) == key[pa]
        lo = np.where(on_a, mid, lo)
        hi = np.where(on_a, hi, mid)
    base = s.size
    npair = pa.size
    # new rays: index base + i is pair i's ray on a's side, base + npair + i on b's side
    s2 = np.concatenate([s, s[pa] + lo * (s[pb] - s[pa]), s[pa] + hi * (s[pb] - s[pa])])
    t2 = np.concatenate([t, t[pa] + lo * (t[pb] - t[pa]), t[pa] + hi * (t[pb] - t[pa])])
    code = pa * (base + 1) + pb
    order = np.argsort(code)
    code_sorted = code[order]

    def boundary(ci, cj, side_of):
        """Ray on ``side_of``'s side of the boundary on edge (ci, cj)."""
        x, y = np.minimum(ci, cj), np.maximum(ci, cj)
        # (edges that do not cross get a meaningless index; the caller masks them)
        i = order[np.minimum(np.searchsorted(code_sorted, x * (base + 1) + y), npair - 1)]
        return np.where(side_of == x, base + i, base + npair + i)

    out = []
    km = key[mixed]
    for cls_pick in (0, 1):
        # class X: that of corner 0, then the other one
        if cls_pick == 0:
            X = km[:, 0]
        else:
            X = np.where(km[:, 1] != km[:, 0], km[:, 1], km[:, 2])
        poly = np.full((mixed.shape[0], 4), -1, dtype=np.int64)
        cnt = np.zeros(mixed.shape[0], dtype=np.int64)
        rows = np.arange(mixed.shape[0])
        for e in range(3):
            ci, cj = mixed[:, e], mixed[:, (e + 1) % 3]
            in_i = km[:, e] == X
            in_j = km[:, (e + 1) % 3] == X
            m1 = in_i
            poly[rows[m1], cnt[m1]] = ci[m1]
            cnt += m1
            m2 = in_i != in_j
            side = np.where(in_i, ci, cj)
            br = boundary(ci, cj, side)
            poly[rows[m2], cnt[m2]] = br[m2]
            cnt += m2
        for j in (1, 2):
            ok = cnt > j + 0
            ok &= cnt >= j + 2
            out.append(np.stack([poly[ok, 0], poly[ok, j], poly[ok, j + 1]], 1))
    clipped = np.concatenate(out) if out else np.zeros((0, 3), np.int64)
    tris_all = np.concatenate([keep, clipped])
    unresolved = np.concatenate([unresolved, np.zeros(clipped.shape[0], bool)])
    return s2, t2, tris_all, unresolved


def _emitted(frame, light, o, d, tris):
    """Flux (m, 3) that each ray triangle carries from the light."""
    if frame.kind == "PERSPECTIVE":
        a, b, c = d[tris[:, 0]], d[tris[:, 1]], d[tris[:, 2]]
        num = np.abs(np.sum(a * np.cross(b, c), axis=1))
        den = 1 + np.sum(a * b, axis=1) + np.sum(b * c, axis=1) + np.sum(c * a, axis=1)
        omega = 2 * np.arctan2(num, den)
        spot = light.spot_factor(np.stack([a, b, c], 1)).mean(axis=1)
        flux = omega * light.intensity * spot
    else:
        a, b, c = o[tris[:, 0]], o[tris[:, 1]], o[tris[:, 2]]
        flux = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1) * light.strength
    return flux[:, None] * light.color[None, :]


def _triplet_flux(frame, light, o, d, tri3):
    return _emitted(frame, light, o, d, tri3)


def _eq8(frame, light, o, d, path, n, eps_rel):
    """Per-ray eq. 8-10 irradiance on the grid (n x n): the four triplets around each ray."""
    N = n
    S = path["S"][: N * N].reshape(N, N, 3)
    D = path["D"][: N * N].reshape(N, N, 3)
    t_r = path["t_r"][: N * N].reshape(N, N)
    n_r = path["n_r"][: N * N].reshape(N, N, 3)
    okr = (path["status"][: N * N] == OK).reshape(N, N)
    tr = path["trans"][: N * N, 1].reshape(N, N)
    frame_r = rayspace.frame_from_direction(D)
    acc = np.zeros((N, N))
    cnt = np.zeros((N, N))
    ids = np.arange(N * N).reshape(N, N)
    # neighbour offsets (di, dj) in [j, i] layout for the four triplets, counter-clockwise
    nb = [((0, 1), (1, 0)), ((1, 0), (0, -1)), ((0, -1), (-1, 0)), ((-1, 0), (0, 1))]
    for (a0, a1), (b0, b1) in nb:
        js = slice(max(0, -a0, -b0), N - max(0, a0, b0))
        is_ = slice(max(0, -a1, -b1), N - max(0, a1, b1))
        c = ids[js, is_]
        jj, ii = np.unravel_index(c.reshape(-1), (N, N))
        r1 = (jj + a0) * N + (ii + a1)
        r2 = (jj + b0) * N + (ii + b1)
        r0 = c.reshape(-1)
        valid = okr.reshape(-1)[r0] & okr.reshape(-1)[r1] & okr.reshape(-1)[r2]
        oo = np.stack([S.reshape(-1, 3)[r] for r in (r0, r1, r2)], 1)
        dd = np.stack([D.reshape(-1, 3)[r] for r in (r0, r1, r2)], 1)
        fr = frame_r.reshape(-1, 3, 3)[r0]
        A, B, C = rayspace.triplet_coefficients_from_rays(oo, dd, frame=fr, frame_origin=S.reshape(-1, 3)[r0])
        lam = t_r.reshape(-1)[r0]
        with np.errstate(invalid="ignore"):
            area = 0.5 * np.abs(rayspace.area_at_depth(A, B, C, np.where(valid, lam, 0)))
            cosr = np.abs(np.sum(D.reshape(-1, 3)[r0] * n_r.reshape(-1, 3)[r0], axis=1))
            area_r = area / np.maximum(cosr, 1e-300)
        E = _triplet_flux(frame, light, o, d, np.stack([r0, r1, r2], 1))[:, 1]
        E = E * (tr.reshape(-1)[r0] + tr.reshape(-1)[r1] + tr.reshape(-1)[r2]) / 3
        eps = eps_rel * 0.5 * np.abs(C) / np.maximum(cosr, 1e-300)
        with np.errstate(divide="ignore", invalid="ignore"):
            val = E / (area_r + eps)
        valid &= np.isfinite(val)
        acc.reshape(-1)[r0[valid]] += val[valid]
        cnt.reshape(-1)[r0[valid]] += 1
    return np.where(cnt > 0, acc / np.maximum(cnt, 1), 0.0)


# ---------------------------------------------------------------------------------------------


def bake_caustics(scene: CausticScene, settings: BakeSettings, coverage: str = "exact") -> BakeResult:
    """The CPU bake (numpy + exact intersections). See the module docstring.

    ``coverage``: ``'exact'`` (each triangle's exact texel overlap) or ``'supersample'`` (GPU
    style: density at ``settings.supersample``^2 points per texel, for measuring that choice).
    """
    t0 = time.perf_counter()
    if not scene.glasses:
        raise SceneError("No glass to bake.")
    n = int(settings.rays)
    size = int(settings.size)
    if n < 2 or size < 1:
        raise SceneError(f"Need at least 2x2 rays and 1x1 texels (got rays={n}, size={size}).")
    sc = scene.localized()
    timings = {}
    gl = _prepare_glass(sc.glasses)
    rc = _prepare_receiver(sc.receiver)
    frame = fit_light_frame(sc.light, sc.glasses, gl.tracer)
    timings["prepare"] = time.perf_counter() - t0

    dispersive = settings.dispersion and any(g.dispersive for g in sc.glasses)
    passes = [(0, [0]), (1, [1]), (2, [2])] if dispersive else [(1, [0, 1, 2])]
    flux_img = np.zeros((size, size, 3))
    emitted_tot = np.zeros(3)
    dropped = np.zeros(3)
    lost = np.zeros(3)
    eq8 = None
    n_dropped = 0
    n_tris = 0
    grid_tris = _grid_triangles(n)
    s0, t0_ = _grid(frame, n)
    o0, d0 = frame.rays(s0, t0_)
    frustum_flux = _emitted(frame, sc.light, o0, d0, grid_tris).sum(axis=0)

    # the silhouette first (it does not depend on the IOR): triangles on the glass's edge keep
    # their part on the glass
    def hits(s_, t_):
        o_, d_ = frame.rays(s_, t_)
        return gl.tracer.intersect(o_, d_)["hit"].astype(np.int64)

    tt = time.perf_counter()
    s1, t1, tris1, _ = _clip_by_class(hits, s0, t0_, grid_tris, hits(s0, t0_))
    tris1 = tris1[hits(s1, t1)[tris1].all(axis=1)]
    timings["silhouette"] = time.perf_counter() - tt
    t2 = time.perf_counter()
    for ior_ch, chans in passes:
        trace = _Tracer(frame, gl, rc, ior_ch)
        o, d, path = trace(s1, t1)
        if eq8 is None:
            eq8 = _eq8(frame, sc.light, o, d, path, n, settings.epsilon)
        tt = time.perf_counter()

        def classes(s_, t_, trace=trace):
            return _class_key(trace(s_, t_)[2])

        s, t, tris, unresolved = _clip_by_class(classes, s1, t1, tris1, _class_key(path))
        if s.size > s1.size:
            o2, d2, p2 = trace(s[s1.size :], t[s1.size :])
            o = np.concatenate([o, o2])
            d = np.concatenate([d, d2])
            path = {k: np.concatenate([path[k], p2[k]]) for k in path}
        timings["clip"] = timings.get("clip", 0) + time.perf_counter() - tt
        st = path["status"][tris]
        on_glass = ~(st == MISS_GLASS).all(axis=1)
        tris, st, unresolved = tris[on_glass], st[on_glass], unresolved[on_glass]
        valid = (st == OK).all(axis=1) & ~unresolved
        for key in ("patch_in", "patch_out", "island"):
            v = path[key][tris]
            valid &= (v[:, 0] == v[:, 1]) & (v[:, 1] == v[:, 2])
        mask = np.zeros(3)
        mask[chans] = 1
        em = _emitted(frame, sc.light, o, d, tris) * mask
        # a triangle left whole where three classes meet may still have a corner off the glass:
        # only its corners on the glass count toward the glass (a share each), and only they
        # say what it carried
        on = (st != MISS_GLASS)[..., None]
        share = on.sum(axis=1) / 3.0
        em = em * share
        tr = path["trans"][tris].mean(axis=1)
        ca = (path["carried"][tris] * on).sum(axis=1) / np.maximum(on.sum(axis=1), 1)
        w = em[valid] * tr[valid]
        emitted_tot += em.sum(axis=0)
        lost += (em[valid] * (1 - tr[valid])).sum(axis=0) + (em[~valid] * (1 - ca[~valid])).sum(axis=0)
        dropped += (em[~valid] * ca[~valid]).sum(axis=0)
        n_dropped = max(n_dropped, int((~valid & (ca.sum(axis=1) > 0)).sum()))
        n_tris = max(n_tris, int(tris.shape[0]))
        uv = path["uv"][tris[valid]] * size
        tt = time.perf_counter()
        if coverage == "exact":
            dep = splat_exact(uv, w, size, size)
        elif coverage == "supersample":
            dep = splat_supersampled(uv, w, size, size, max(1, int(settings.supersample)))
        else:
            raise ValueError(f"unknown coverage {coverage!r}")
        timings["deposit"] = timings.get("deposit", 0) + time.perf_counter() - tt
        flux_img += dep * mask
    timings["trace_and_bake"] = time.perf_counter() - t2

    area = texel_world_area(sc.receiver, size)
    typical = area[area > 0].mean() if (area > 0).any() else 1.0
    on = area > 1e-9 * typical
    if rc.affine is not None:
        # the affine chart extends the plane past the receiver's outline, so a texel on the
        # outline holds the flux over its whole world area: divide by that, and count as
        # received only the part over the receiver
        j = rc.affine[:3].T  # d(uv)/d(world), (2, 3)
        full = 1.0 / (np.sqrt(max(np.linalg.det(j @ j.T), 1e-300)) * size * size)
        image = np.where(on[..., None], flux_img / full, 0.0)
        got = (image * area[..., None]).sum(axis=(0, 1))
    else:
        image = np.where(on[..., None], flux_img / np.where(on, area, 1)[..., None], 0.0)
        got = (flux_img * on[..., None]).sum(axis=(0, 1))
    landed_total = emitted_tot - lost - dropped
    dropped += landed_total - got  # landed off the texture or on texels with no receiver
    received = got
    em_tot = emitted_tot
    result = BakeResult(
        image=image.astype(np.float32),
        flux_emitted=float(em_tot.mean()),
        flux_received=float(received.mean()),
        flux_dropped=float(dropped.mean()),
        seconds=time.perf_counter() - t0,
        rays=n,
        size=size,
        backend="numpy",
        flux_lost=float(lost.mean()),
        extra={
            "flux_rgb": {"emitted": em_tot, "received": received, "dropped": dropped, "lost": lost},
            "flux_frustum": float(frustum_flux.mean()),
            "triangles": n_tris,
            "dropped_triangles": n_dropped,
            "eq8_irradiance": eq8.astype(np.float32),
            "texel_area": area,
            "timings": timings,
            "light_frame": frame,
            "origin": sc.origin,
            "coverage": coverage,
        },
    )
    return result

"""The two-interface model that today's GPU passes implement: in, through, out (TIR dropped).

Kept only as what ``caustic_addon.gpu.passes.caustics`` and its tests compare against (its
status codes, per-ray fields and the uniform ray grid), until the GPU passes follow
docs/TRANSPORT.md's paths too (the GPU issue). The CPU bake no longer uses it: it traces with
:mod:`caustic_addon.core.transport` and deposits with :mod:`caustic_addon.core.refine`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import optics
from .scene import SceneError
from .tracing import MeshTracer, face_components

MODEL_CODES = {"SOLID": 0, "SHEET": 1, "MIRROR": 2}

# per-ray status after a trace
OK, MISS_GLASS, TIR, LOST_INSIDE, MISS_RECEIVER, TIR_IN = 0, 1, 2, 3, 4, 5

#: ray start offsets (second interface), relative to the glass's size
_OFFSET = 1e-7
#: inward shift of the second interface's float32 search start, relative to the glass's size
_NUDGE = 1e-6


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
    from .transport import merged_glass

    v, f, n, gof, patch = merged_glass(glasses)
    tracer = MeshTracer(v, f, n)
    return _Glass(
        tracer=tracer,
        glass_of_face=gof.astype(np.int64),
        patch=patch,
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


def _grid(frame, n: int):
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

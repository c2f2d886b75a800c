"""The light transport of docs/TRANSPORT.md for a batch of rays: one record per ray (CPU tracer).

This module is the per-ray trace and nothing else: rays in, :class:`PathRecord` out. The bake's
refinement and deposit (:mod:`caustic_addon.core.caustics`) run on top of the record, so any
tracer that fills the same record (the GPU passes of ``caustic_addon.gpu``) can drive them.

A path (docs/TRANSPORT.md): each segment is intersected with every glass object and every receiver,
the nearest hit wins.

* Receiver first (or within rounding of the glass hit, where a glass stands on the receiver):
  the path LANDS there if it had a glass event (its weight is deposited at the
  hit's UV), else it is direct light (fate ``DIRECT``, not glass flux). Receivers are two-sided.
* Nothing hit: ``MISSED_GLASS`` (no glass event yet), ``GRAZING`` (inside a closed SOLID: only a
  ray grazing the silhouette, which touched the mesh at an edge and left within the start
  offset, does that), else ``MISSED_RECEIVER``. A planar receiver with an affine UV chart is
  extended past its outline for the last case: a path that leaves the glass toward the plane
  lands on the plane (the deposit then counts what falls outside the receiver's outline, so a
  ray-grid triangle straddling the outline is clipped by the texels, not dropped); the nearest
  such plane, and of several receivers on one plane the one whose bounding box is nearest.
* Glass hit: the shading normal is the smooth normal where it is on the geometric normal's side
  of the ray, else the geometric normal. MIRROR reflects (weight x colour). SOLID and SHEET keep a
  medium stack: entering (d . ng < 0) pushes the object, leaving removes it from wherever it is
  (leaving an object not on the stack goes from it into the current medium). n1 = IOR of the top
  before, n2 = IOR of the top after; n1 == n2 passes straight (``PASS``); otherwise Snell, the
  weight times the Fresnel transmittance T (the reflected share R goes to the ``fresnel`` book),
  or total internal reflection (``TIR``: reflected, stack unchanged, weight unchanged).
  Entering multiplies by the object's colour (the rest goes to the ``colour`` book).
* Every segment inside a medium (top of the stack) absorbs exp(-Ka length) per channel
  (``absorbed`` book). A path that meets ``cap`` glass events and reaches one more ends (``CAP``).
* Each segment starts a small relative offset from the face it leaves, excluding that face.

One IOR per call (``channel`` picks the column of the glass's (R, G, B) IORs): with dispersion
each channel is its own path and the bake calls this once per channel. The weights are per
channel (R, G, B) either way (absorption and colour are).

The record (what a GPU tracer must fill the same way; arrays of length n, one row per ray):

======================  ========  =============================================================
field                   dtype     meaning
======================  ========  =============================================================
``fate``                int8      ``LANDED``, ``MISSED_GLASS``, ``DIRECT``, ``MISSED_RECEIVER``,
                                  ``CAP``, ``GRAZING``
``n_events``            int16     glass events on the path (0 .. cap)
``events``              int32     (n, cap): event ``k`` is ``patch * 8 + kind`` (kind: ``ENTER``,
                                  ``LEAVE``, ``PASS``, ``TIR``, ``MIRROR``, ``MIRROR_BACK``: a
                                  mirror's back face, against its winding), -1 past ``n_events``;
                                  ``patch`` is the global smoothing-patch id of the face hit
                                  (:attr:`GlassSet.patch`; its object is
                                  :attr:`GlassSet.object_of_patch`)
``receiver``            int16     receiver index where LANDED, else -1
``island``              int32     UV island of the receiver face landed on, else -1
``uv``                  float64   (n, 2) landing UV (0 where not LANDED)
``weight``              float64   (n, 3) landed fraction of the ray's emitted flux, per channel
``books``               float64   (n, len(BOOKS), 3) fraction of the ray's emitted flux that each
                                  cause took, per channel; weight + books.sum(1) == 1 per ray
``exit_o``, ``exit_d``  float64   (n, 3) the last segment (origin: the last glass event's point)
``t_r``                 float64   distance along it to the receiver (inf where not LANDED)
``n_r``                 float64   (n, 3) receiver normal at the landing (geometric, unit)
======================  ========  =============================================================

:meth:`PathRecord.key` folds fate, events, receiver and island into one 64-bit path signature:
two rays have the same key when they took the same path (the deposit's test that a ray-grid
triangle can be deposited whole).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from . import optics
from .scene import SceneError
from .tracing import MeshTracer, _dot, _row_norm, face_components, vertex_normals

__all__ = [
    "LANDED",
    "MISSED_GLASS",
    "DIRECT",
    "MISSED_RECEIVER",
    "CAP",
    "GRAZING",
    "FATES",
    "ENTER",
    "LEAVE",
    "PASS",
    "TIR",
    "MIRROR",
    "MIRROR_BACK",
    "KINDS",
    "BOOKS",
    "DEFAULT_CAP",
    "MODEL_CODES",
    "merged_glass",
    "PathRecord",
    "GlassSet",
    "ReceiverSet",
    "prepare_glass",
    "prepare_receivers",
    "trace",
]

# fates
LANDED, MISSED_GLASS, DIRECT, MISSED_RECEIVER, CAP, GRAZING = 0, 1, 2, 3, 4, 5
FATES = ("landed", "missed_glass", "direct", "missed_receiver", "cap", "grazing")
# event kinds (3 bits of an event code)
ENTER, LEAVE, PASS, TIR, MIRROR, MIRROR_BACK = 0, 1, 2, 3, 4, 5
KINDS = ("enter", "leave", "pass", "tir", "mirror", "mirror back")
#: the per-ray books: where each share of a ray's flux went that did not land
BOOKS = ("missed_glass", "direct", "missed_receiver", "cap", "grazing", "fresnel", "absorbed", "colour")
_B = {name: k for k, name in enumerate(BOOKS)}
_FATE_BOOK = {
    MISSED_GLASS: _B["missed_glass"],
    DIRECT: _B["direct"],
    MISSED_RECEIVER: _B["missed_receiver"],
    CAP: _B["cap"],
    GRAZING: _B["grazing"],
}
DEFAULT_CAP = 16
MODEL_CODES = {"SOLID": 0, "SHEET": 1, "MIRROR": 2}
_AIR = 3  #: model code of the medium "air" (the row after the glasses)

#: a receiver hit this close (relative to the glass's size) behind a glass hit counts as first
CONTACT = 1e-9
#: segment start offset along the ray, relative to the glass's size
OFFSET = 1e-7
#: sideways shift of the float32 candidate search start off the face a ray leaves, relative size
NUDGE = 1e-6


# ---------------------------------------------------------------------------------------------
# the record


@dataclass
class PathRecord:
    """Per-ray outcome of a trace (see the module docstring for every field)."""

    fate: np.ndarray
    n_events: np.ndarray
    events: np.ndarray
    receiver: np.ndarray
    island: np.ndarray
    uv: np.ndarray
    weight: np.ndarray
    books: np.ndarray
    exit_o: np.ndarray
    exit_d: np.ndarray
    t_r: np.ndarray
    n_r: np.ndarray

    @classmethod
    def empty(cls, n: int, cap: int = DEFAULT_CAP) -> PathRecord:
        return cls(
            fate=np.full(n, -1, np.int8),
            n_events=np.zeros(n, np.int16),
            events=np.full((n, cap), -1, np.int32),
            receiver=np.full(n, -1, np.int16),
            island=np.full(n, -1, np.int32),
            uv=np.zeros((n, 2)),
            weight=np.zeros((n, 3)),
            books=np.zeros((n, len(BOOKS), 3)),
            exit_o=np.zeros((n, 3)),
            exit_d=np.zeros((n, 3)),
            t_r=np.full(n, np.inf),
            n_r=np.zeros((n, 3)),
        )

    def __len__(self) -> int:
        return int(self.fate.shape[0])

    @property
    def cap(self) -> int:
        return int(self.events.shape[1])

    def take(self, idx) -> PathRecord:
        return PathRecord(**{f.name: getattr(self, f.name)[idx] for f in fields(self)})

    @staticmethod
    def concat(records) -> PathRecord:
        records = list(records)
        return PathRecord(
            **{f.name: np.concatenate([getattr(r, f.name) for r in records]) for f in fields(PathRecord)}
        )

    @staticmethod
    def interleave(a: PathRecord, rows_a, b: PathRecord, rows_b) -> PathRecord:
        """One record of ``len(a) + len(b)`` rays: ``a``'s at ``rows_a``, ``b``'s at ``rows_b``
        (together every row once); one copy of each field (not a concatenation and a take)."""
        n = len(a) + len(b)
        out = {}
        for f in fields(PathRecord):
            x, y = getattr(a, f.name), getattr(b, f.name)
            z = np.empty((n,) + x.shape[1:], x.dtype)
            z[rows_a] = x
            z[rows_b] = y
            out[f.name] = z
        return PathRecord(**out)

    def key(self) -> np.ndarray:
        """64-bit path signature per ray (uint64): fate, the event sequence, receiver, island.

        FNV-1a style folding of the integers, so any tracer that fills the same integer fields
        gets the same keys.
        """
        prime = np.uint64(0x100000001B3)
        h = np.full(len(self), 0xCBF29CE484222325, dtype=np.uint64)

        def fold(h, x):
            return (h ^ (np.asarray(x, np.int64).astype(np.uint64) + np.uint64(0x9E3779B9))) * prime

        with np.errstate(over="ignore"):
            h = fold(h, self.fate)
            for k in range(self.events.shape[1]):
                h = fold(h, self.events[:, k])
            h = fold(h, self.receiver)
            h = fold(h, self.island)
        return h

    def nbytes(self) -> int:
        return sum(getattr(self, f.name).nbytes for f in fields(self))


BYTES_PER_RAY = PathRecord.empty(1).nbytes()  #: at the default cap


# ---------------------------------------------------------------------------------------------
# the scene as the tracer needs it


@dataclass
class GlassSet:
    """Every glass object merged into one mesh for the tracer, with per-object optics.

    ``ior``, ``ka``, ``color`` have one row per object plus a last row for air (IOR 1, Ka 0,
    colour 1), so that index -1 ("no object": the stack is empty) reads air.
    """

    tracer: MeshTracer
    object_of_face: np.ndarray
    patch: np.ndarray  #: global smoothing-patch id per face (faces joined by shared vertices)
    object_of_patch: np.ndarray
    ior: np.ndarray  #: (k + 1, 3)
    ka: np.ndarray  #: (k + 1, 3)
    color: np.ndarray  #: (k + 1, 3)
    model: np.ndarray  #: (k + 1,) MODEL_CODES, air last
    names: list

    @property
    def scale(self) -> float:
        return self.tracer.scale


def merged_glass(glasses):
    """Every glass as one mesh: vertices, faces, unit vertex normals (the glass's own where it
    has them), the glass index of each face and its smooth patch (faces connected through shared
    vertices). Of a single glass the vertices and faces are its own arrays (read only)."""
    vs, fs, ns, gof = [], [], [], []
    off = 0
    for k, g in enumerate(glasses):
        vs.append(g.vertices)
        fs.append(g.faces + off if off else g.faces)
        if g.normals is not None and g.normals.shape == g.vertices.shape:
            ns.append(g.normals / _row_norm(g.normals)[:, None].clip(1e-300))
        else:
            ns.append(vertex_normals(g.vertices, g.faces))
        gof.append(np.full(g.faces.shape[0], k, np.int32))
        off += g.vertices.shape[0]

    def cat(parts):
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    f = cat(fs)
    return cat(vs), f, cat(ns), cat(gof), face_components(f)


def prepare_glass(glasses, queries=None) -> GlassSet:
    """``queries``: about how many rays the trace will send into the glass (the tracer's build
    hint, :class:`MeshTracer`)."""
    v, f, n, gof, patch = merged_glass(glasses)
    patch = patch.astype(np.int32)
    obj_of_patch = np.zeros(int(patch.max()) + 1, np.int32)
    obj_of_patch[patch] = gof

    def with_air(rows, air):
        return np.concatenate([np.asarray(rows, np.float64).reshape(len(glasses), -1), [air]])

    return GlassSet(
        tracer=MeshTracer(v, f, n, queries=queries),
        object_of_face=gof,
        patch=patch,
        object_of_patch=obj_of_patch,
        ior=with_air([g.ior for g in glasses], [1.0, 1.0, 1.0]),
        ka=with_air([g.absorption for g in glasses], [0.0, 0.0, 0.0]),
        color=with_air([g.color for g in glasses], [1.0, 1.0, 1.0]),
        model=np.array([MODEL_CODES[g.model] for g in glasses] + [_AIR], np.int8),
        names=[g.name for g in glasses],
    )


@dataclass
class ReceiverSet:
    """Every receiver merged into one mesh for the tracer, with UVs and islands per face.

    ``affine[k]`` is ``(p0, normal, A)`` for a planar receiver with an affine UV chart
    (uv = [p - p0, 1] @ A, exact on the plane and extended past the outline), else None.
    """

    tracer: MeshTracer
    receiver_of_face: np.ndarray
    uv: np.ndarray  #: (m, 3, 2)
    island: np.ndarray  #: per face
    affine: list
    names: list
    boxes: np.ndarray | None = None  #: (k, 2, 3) each receiver's bounding box (min, max)

    def nearest_box(self, p, candidates, allowed=None) -> np.ndarray:
        """For points ``p`` (n, 3): the receiver of ``candidates`` (a list of indices) whose
        bounding box is nearest (the first on a tie); ``allowed`` (len(candidates), n): which
        candidates each point may take (at least one per point)."""
        best = np.full(p.shape[0], -1, np.int64)
        dbest = np.full(p.shape[0], np.inf)
        for j, k in enumerate(candidates):
            lo, hi = self.boxes[k]
            dist = np.linalg.norm(np.maximum(np.maximum(lo - p, p - hi), 0.0), axis=1)
            ok = np.ones(p.shape[0], bool) if allowed is None else allowed[j]
            better = ok & ((dist < dbest) | (best < 0))
            best = np.where(better, k, best)
            dbest = np.where(better, dist, dbest)
        return best


def _affine_chart(rec):
    plane = rec.plane()
    if plane is None:
        return None
    p = rec.vertices[rec.faces].reshape(-1, 3)
    q = rec.uv.reshape(-1, 2)
    a = np.concatenate([p - plane[0], np.ones((p.shape[0], 1))], axis=1)
    x, *_ = np.linalg.lstsq(a, q, rcond=None)
    err = np.abs(a @ x - q).max()
    if err <= 1e-9 * max(np.ptp(q, axis=0).max(), 1e-300):
        return plane[0], plane[1], x
    return None


def _uv_islands(rec):
    f, uv = rec.faces, rec.uv

    def same_uv(fa, fb, edge):
        ok = np.ones(fa.size, bool)
        for vid in (edge[:, 0], edge[:, 1]):
            ka = np.argmax(f[fa] == vid[:, None], axis=1)
            kb = np.argmax(f[fb] == vid[:, None], axis=1)
            ok &= np.all(np.abs(uv[fa, ka] - uv[fb, kb]) <= 1e-9, axis=1)
        return ok

    return face_components(f, same_uv)


def prepare_receivers(receivers) -> ReceiverSet:
    vs, fs, uvs, isl, rof, aff = [], [], [], [], [], []
    off = 0
    isl_off = 0
    for k, rec in enumerate(receivers):
        e1 = rec.uv[:, 1] - rec.uv[:, 0]
        e2 = rec.uv[:, 2] - rec.uv[:, 0]
        if not np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum() > 0:
            raise SceneError(
                f"Receiver '{rec.name}' has no UV layout (every face has zero UV area); unwrap it."
            )
        chart = _affine_chart(rec)
        aff.append(chart)
        island = np.zeros(rec.faces.shape[0], np.int64) if chart is not None else _uv_islands(rec)
        vs.append(rec.vertices)
        fs.append(rec.faces + off)
        uvs.append(rec.uv)
        isl.append(island + isl_off)
        rof.append(np.full(rec.faces.shape[0], k, np.int16))
        off += rec.vertices.shape[0]
        isl_off += int(island.max()) + 1
    return ReceiverSet(
        tracer=MeshTracer(np.concatenate(vs), np.concatenate(fs)),
        receiver_of_face=np.concatenate(rof),
        uv=np.concatenate(uvs),
        island=np.concatenate(isl).astype(np.int32),
        affine=aff,
        names=[r.name for r in receivers],
        boxes=np.array(
            [
                [r.vertices[np.unique(r.faces)].min(0), r.vertices[np.unique(r.faces)].max(0)]
                for r in receivers
            ]
        ),
    )


# ---------------------------------------------------------------------------------------------
# the trace


#: a ray is not tested against plane receivers whose plane it meets this much (relative to the
#: glass's size) beyond its glass hit, or behind it: that hit could not be the nearest
PLANE_SKIP = 1e-4


def _receiver_hits(receivers: ReceiverSet, p, dd, tg, offset, scale):
    """The receivers' hits of rays ``p + t dd`` whose glass hit is at ``tg`` (inf: none).
    Where every receiver is a plane (an affine chart), rays that meet all of them behind their
    start or well beyond their glass hit are not traced against them: those hits could not
    be the nearest (the result is the same)."""
    if any(c is None for c in receivers.affine):
        return receivers.tracer.intersect(p, dd, offset=offset, smooth=False)
    need = np.zeros(p.shape[0], bool)
    margin = PLANE_SKIP * scale
    for p0, nn, _ in receivers.affine:
        den = dd @ nn
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = ((p0 - p) @ nn) / den
        # keep: not clearly behind, not clearly beyond the glass hit, or nearly parallel
        need |= ~np.isfinite(tt) | (np.abs(den) < 1e-6) | ((tt > -margin) & (tt <= tg + margin))
    if need.all():
        return receivers.tracer.intersect(p, dd, offset=offset, smooth=False)
    n = p.shape[0]
    out = {
        "hit": np.zeros(n, bool),
        "t": np.full(n, np.inf),
        "prim": np.full(n, -1, np.int64),
        "b": np.zeros((n, 3)),
        "p": p.copy(),
        "ns": np.zeros((n, 3)),
        "ng": np.zeros((n, 3)),
    }
    k = np.nonzero(need)[0]
    if k.size:
        sub = receivers.tracer.intersect(p[k], dd[k], offset=offset, smooth=False)
        for key, val in sub.items():
            out[key][k] = val
    return out


def trace(
    glass: GlassSet, receivers: ReceiverSet, o, d, channel: int = 1, cap: int = DEFAULT_CAP
) -> PathRecord:
    """Trace rays ``o + t d`` (float64, d unit) from the light along docs/TRANSPORT.md's paths.

    ``channel`` picks the IOR (0, 1, 2 = R, G, B); weights and books are per channel.
    """
    o = np.asarray(o, np.float64)
    d = np.asarray(d, np.float64)
    n = o.shape[0]
    rec = PathRecord.empty(n, cap)
    if n == 0:
        return rec
    scale = glass.scale
    w = np.ones((n, 3))
    books = rec.books
    stack = np.full((n, cap + 1), -1, np.int32)
    depth = np.zeros(n, np.int32)
    last_face = np.full(n, -1, np.int64)
    nudge = np.zeros((n, 3))
    pos = o.copy()
    dirs = d.copy()
    ior_ch = glass.ior[:, channel]
    tinted = bool((glass.color != 1).any())
    col = np.arange(cap + 1)
    alive = np.arange(n)
    first = True
    while alive.size:
        i = alive
        p, dd = pos[i], dirs[i]
        if first:
            g = glass.tracer.intersect(p, dd)
        else:
            g = glass.tracer.intersect(p, dd, offset=OFFSET, exclude=last_face[i], nudge=nudge[i])
        tg = np.where(g["hit"], g["t"], np.inf)
        r = _receiver_hits(receivers, p, dd, tg, 0.0 if first else OFFSET, scale)
        first = False
        tr = np.where(r["hit"], r["t"], np.inf)
        # a glass standing on the receiver touches it: there the receiver wins the tie (within
        # rounding), so a ray inside the glass lands where the two surfaces coincide
        rec_first = r["hit"] & (tr <= tg + CONTACT * scale)
        glass_hit = g["hit"] & ~rec_first
        none = ~g["hit"] & ~r["hit"]
        nev = rec.n_events[i]
        top = np.where(depth[i] > 0, stack[i, np.maximum(depth[i] - 1, 0)], -1)
        top_model = glass.model[top]

        # rays that hit nothing: where they end, and the extended affine plane for a last segment
        plane_t = np.full(i.size, np.inf)
        plane_k = np.full(i.size, -1)
        cand = none & (nev > 0) & (top_model != MODEL_CODES["SOLID"])
        if cand.any():
            charts = [k for k, chart in enumerate(receivers.affine) if chart is not None]
            tts = []
            for k in charts:
                p0, nn, _ = receivers.affine[k]
                with np.errstate(divide="ignore", invalid="ignore"):
                    tt = ((p0 - p) @ nn) / (dd @ nn)
                tts.append(np.where(cand & np.isfinite(tt) & (tt > 0), tt, np.inf))
            if tts:
                T = np.array(tts)
                plane_t = T.min(axis=0)
                hit_plane = np.isfinite(plane_t)
                plane_k = np.where(hit_plane, np.array(charts)[T.argmin(axis=0)], -1)
                # receivers on one plane: the one whose outline (its box) is nearest the landing,
                # so that its outline texels get the part of a ray triangle past the outline
                tied = (T <= plane_t + 1e-9 * scale) & hit_plane
                several = tied.sum(axis=0) > 1
                if several.any():
                    q = p[several] + plane_t[several, None] * dd[several]
                    plane_k[several] = receivers.nearest_box(q, charts, tied[:, several])
        on_plane = plane_k >= 0

        # absorption along this segment (to whatever it hits), in the current medium
        seg = np.where(rec_first, tr, np.where(glass_hit, tg, np.where(on_plane, plane_t, 0.0)))
        ka = glass.ka[top]
        absorbing = (seg > 0) & (top >= 0) & np.isfinite(seg)
        if absorbing.any():
            ja = i[absorbing]
            a = optics.beer_lambert(ka[absorbing], seg[absorbing, None])
            books[ja, _B["absorbed"]] += w[ja] * (1 - a)
            w[ja] *= a

        # paths that end here without landing
        fate = np.full(i.size, -1, np.int8)
        fate[none & (nev == 0)] = MISSED_GLASS
        fate[none & (nev > 0) & (top_model == MODEL_CODES["SOLID"])] = GRAZING
        fate[none & (nev > 0) & (top_model != MODEL_CODES["SOLID"]) & ~on_plane] = MISSED_RECEIVER
        fate[rec_first & (nev == 0)] = DIRECT
        fate[glass_hit & (nev >= cap)] = CAP
        ended = fate >= 0
        for f_code, b in _FATE_BOOK.items():
            j = i[fate == f_code]
            if j.size:
                rec.fate[j] = f_code
                books[j, b] += w[j]
                w[j] = 0

        # landings: on a receiver face, or on an affine receiver's plane past its outline
        land_face = rec_first & (nev > 0)
        for mask, kind in ((land_face, "face"), (on_plane & ~ended, "plane")):
            if not mask.any():
                continue
            j = i[mask]
            if kind == "face":
                prim = r["prim"][mask]
                k = receivers.receiver_of_face[prim].astype(np.int64)
                hitp = r["p"][mask]
                uv = np.einsum("nk,nkj->nj", r["b"][mask], receivers.uv[prim])
                isl = receivers.island[prim]
                nr = r["ng"][mask]
                t_hit = tr[mask]
                for kk in np.unique(k):  # affine receivers: the chart's UV (exact on the plane)
                    chart = receivers.affine[kk]
                    if chart is not None:
                        m = k == kk
                        uv[m] = np.concatenate([hitp[m] - chart[0], np.ones((m.sum(), 1))], 1) @ chart[2]
            else:
                k = plane_k[mask]
                t_hit = plane_t[mask]
                hitp = p[mask] + t_hit[:, None] * dd[mask]
                uv = np.zeros((j.size, 2))
                nr = np.zeros((j.size, 3))
                for kk in np.unique(k):
                    p0, nn, A = receivers.affine[kk]
                    m = k == kk
                    uv[m] = np.concatenate([hitp[m] - p0, np.ones((m.sum(), 1))], 1) @ A
                    nr[m] = nn
                isl = np.zeros(j.size, np.int32)
                for kk in np.unique(k):  # the plane's island: the receiver's (one chart: one island)
                    isl[k == kk] = receivers.island[np.nonzero(receivers.receiver_of_face == kk)[0][0]]
            rec.fate[j] = LANDED
            rec.receiver[j] = k
            rec.island[j] = isl
            rec.uv[j] = uv
            rec.weight[j] = w[j]
            rec.t_r[j] = t_hit
            rec.n_r[j] = nr
            w[j] = 0
            ended |= mask

        # glass events
        ev = glass_hit & ~ended
        if ev.any():
            j = i[ev]
            dj = dd[ev]
            face = g["prim"][ev]
            X = glass.object_of_face[face].astype(np.int64)
            ng = g["ng"][ev]
            ns = g["ns"][ev]
            agree = np.sign(_dot(dj, ns)) == np.sign(_dot(dj, ng))
            nsh = np.where(agree[:, None], ns, ng)
            model = glass.model[X]
            kind = np.full(j.size, ENTER, np.int32)
            new_d = dj.copy()
            # mirrors
            mir = model == MODEL_CODES["MIRROR"]
            if mir.any():
                new_d[mir] = optics.reflect(dj[mir], nsh[mir])
                c = glass.color[X[mir]]
                books[j[mir], _B["colour"]] += w[j[mir]] * (1 - c)
                w[j[mir]] *= c
                # the side matters: a band lit inside and outside sends light two ways, and a ray
                # triangle whose corners reflect off opposite sides must not be deposited whole
                kind[mir] = np.where(_dot(dj[mir], ng[mir]) > 0, MIRROR_BACK, MIRROR)
            # dielectrics: the medium stack
            die = ~mir
            if die.any():
                every = bool(die.all())  # no mirror among them: the rows themselves, no copies
                jd = j if every else j[die]
                Xd = X if every else X[die]
                dd_d = dj if every else dj[die]
                ng_d = ng if every else ng[die]
                nsh_d = nsh if every else nsh[die]
                dep = depth[jd]
                top_d = np.where(dep > 0, stack[jd, np.maximum(dep - 1, 0)], -1)
                entering = _dot(dd_d, ng_d) < 0
                # leaving: the topmost occurrence of X on the stack (only leaving rows look)
                found = np.zeros(jd.size, bool)
                last = np.zeros(jd.size, np.int64)
                lv = np.nonzero(~entering)[0]
                st_l = None
                if lv.size:
                    st_l = stack[jd[lv]]
                    match = (st_l == Xd[lv, None]) & (col[None] < dep[lv, None])
                    found[lv] = match.any(axis=1)
                    last[lv] = cap - np.argmax(match[:, ::-1], axis=1)  # index of the topmost match
                dep_new = dep + np.where(entering, 1, np.where(found, -1, 0)).astype(dep.dtype)
                # the new top: X where it enters; where X leaves from the top the entry below it,
                # else (X left from below the top, or was not on the stack) the old top
                top_new = np.where(entering, Xd, top_d)
                from_top = found & (last == dep - 1)
                if from_top.any():
                    ft = np.nonzero(from_top)[0]
                    below = stack[jd[ft], np.maximum(dep[ft] - 2, 0)]
                    top_new[ft] = np.where(dep[ft] >= 2, below, -1)
                n1 = np.where(~entering & ~found, ior_ch[Xd], ior_ch[top_d])
                n2 = ior_ch[top_new]
                same = n1 == n2
                eta = n1 / n2
                t_dir, tir = optics.refract(dd_d, nsh_d, eta)
                tir &= ~same
                R, T, _ = optics.fresnel_dielectric(dd_d, nsh_d, eta)
                refr = ~same & ~tir
                nd = np.where(same[:, None], dd_d, t_dir)  # t_dir holds the reflection at TIR
                kd = np.where(entering, ENTER, LEAVE)
                kd = np.where(same, PASS, np.where(tir, TIR, kd)).astype(np.int32)
                # weights: Fresnel where it refracts, colour where it enters (not at TIR)
                jr = jd[refr]
                wr = w[jr]
                books[jr, _B["fresnel"]] += wr * R[refr, None]
                w[jr] = wr * T[refr, None]
                if tinted:  # (a colour of 1 changes nothing)
                    enter_ok = entering & ~tir
                    je = jd[enter_ok]
                    c = glass.color[Xd[enter_ok]]
                    books[je, _B["colour"]] += w[je] * (1 - c)
                    w[je] *= c
                # commit the stack (not at TIR): push X where it enters, remove it where it leaves
                commit = ~tir
                push = np.nonzero(entering & commit)[0]
                stack[jd[push], dep[push]] = Xd[push]
                pull = found & commit
                if pull.any():
                    k_l = np.nonzero(pull[lv])[0]  # rows of st_l
                    sub = st_l[k_l]
                    shifted = np.concatenate([sub[:, 1:], np.full((k_l.size, 1), -1, sub.dtype)], 1)
                    stack[jd[lv[k_l]]] = np.where(col[None] >= last[lv[k_l], None], shifted, sub)
                depth[jd[commit]] = dep_new[commit]
                if every:
                    new_d = nd
                    kind = kd
                else:
                    new_d[die] = nd
                    kind[die] = kd
            code = glass.patch[face].astype(np.int64) * 8 + kind
            rec.events[j, rec.n_events[j]] = code
            rec.n_events[j] += 1
            pg = g["p"][ev]
            pos[j] = pg
            dirs[j] = new_d
            last_face[j] = face
            side = np.where(_dot(new_d, ng) < 0, -1.0, 1.0)
            nudge[j] = ng * (side * NUDGE * scale)[:, None]
        alive = i[~ended]
    # the last segment of every path with a glass event starts at that event's point (landed
    # paths included: their position and direction are not changed after the landing)
    had = rec.n_events > 0
    rec.exit_o[had] = pos[had]
    rec.exit_d[had] = dirs[had]
    return rec

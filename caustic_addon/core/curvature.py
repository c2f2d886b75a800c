"""Mesh-space curvature from normal rays (the paper's section 6, applied per triangle).

Each triangle's three vertex normals are a ray triplet. In the 2PP frame of the triangle (z along
the mean of the three normals, uv plane through the centroid) the ray characteristic equation
gives K = A / C and 2H = B / C for the triangle (eq. 13); a vertex takes the area-weighted mean of
its triangles.

The coefficients are computed in a frame-free vector form that is algebraically the same as
:func:`caustic_addon.core.rayspace.triplet_coefficients_from_rays`: with d the unit frame axis,
w_k = n_k / (d . n_k) (the ray direction scaled to z = 1) and x_k the ray's crossing of the uv
plane, the in-plane differences give A = d . (dw1 x dw2), B = d . (dw1 x dx2 + dx1 x dw2) and
C = d . (dx1 x dx2). No basis is built, so it runs at numpy speed on 250k triangles.

All work is float64 relative to a local origin (the vertices' bounding-box centre), so a mesh 10 km
from the world origin gives the curvature of the same geometry at the origin.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "MeshError",
    "CurvatureResult",
    "prepare_mesh",
    "vertex_normals",
    "face_coefficients",
    "face_curvature",
    "vertex_curvature",
]

NORMAL_WEIGHTINGS = ("max", "area", "angle")


class MeshError(ValueError):
    """The mesh cannot be used; the message is one sentence for a user."""


class CurvatureResult(tuple):
    """``(H, K)`` per vertex, float64; unpacks as a pair.

    Attributes: ``H``, ``K``, ``valid`` (vertex has a trustworthy estimate: it is used by a face,
    its normal did not cancel to zero and at least one of its faces gave finite coefficients),
    ``boundary`` (vertex lies on an open border, or its faces are wound inconsistently),
    ``face_H``, ``face_K`` and ``face_valid`` for the kept faces, ``faces`` (the faces that were
    used, after dropping degenerate and duplicated ones) and ``dropped_faces`` (how many input
    faces were dropped).
    """

    def __new__(cls, h, k, **extra):
        self = super().__new__(cls, (h, k))
        for name, value in extra.items():
            setattr(self, name, value)
        return self

    @property
    def H(self):  # noqa: N802 - the paper's symbol
        return self[0]

    @property
    def K(self):  # noqa: N802 - the paper's symbol
        return self[1]


def _check_arrays(vertices, faces):
    v = np.asarray(vertices)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[-1] != 3:
        raise MeshError(f"Vertices must be an (n, 3) array, got shape {v.shape}.")
    if v.shape[0] == 0:
        raise MeshError("The mesh has no vertices.")
    if f.size == 0:
        raise MeshError("The mesh has no faces.")
    if f.ndim != 2 or f.shape[-1] != 3:
        raise MeshError(f"Faces must be an (m, 3) array of triangles, got shape {f.shape}.")
    if not np.issubdtype(f.dtype, np.integer):
        raise MeshError("Face indices must be integers.")
    if f.min() < 0 or f.max() >= v.shape[0]:
        raise MeshError("Face indices point outside the vertex array.")
    v = v.astype(np.float64)
    if not np.isfinite(v).all():
        bad = ~np.isfinite(v).all(axis=1)
        raise MeshError(
            f"The mesh has {int(bad.sum())} vertices with NaN or infinite coordinates "
            f"(first at index {int(np.flatnonzero(bad)[0])})."
        )
    return v, f.astype(np.int64, copy=False)


CHUNK = 16384  # faces per step: the temporaries of one step stay in cache (2x faster on 200k)


def _chunks(m):
    return [slice(i, min(i + CHUNK, m)) for i in range(0, m, CHUNK)]


def _run_chunks(fn, m):
    """Call ``fn(slice)`` for every chunk of ``m`` faces. (Two threads were tried: no faster on
    the 2-core machines here, so the chunks run in turn.)"""
    for sl in _chunks(m):
        fn(sl)


def _corners(v, f):
    """Values of ``v`` (n, 3) at the three corners of every face as component tuples:
    ``out[k][i]`` is component i at corner k, an (m,) array."""
    vt = np.ascontiguousarray(v.T)
    return tuple(tuple(vt[i][f[:, k]] for i in range(3)) for k in range(3))


def _part(p, sl):
    """A chunk of corner component tuples (views, no copies)."""
    return tuple(tuple(x[sl] for x in pk) for pk in p)


def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _scale(a, s):
    return (a[0] * s, a[1] * s, a[2] * s)


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def prepare_mesh(vertices, faces):
    """Checked float64 vertices about a local origin, and the faces worth using.

    Returns ``(v, faces, origin, dropped)``. Faces with a repeated index, zero area, or the same
    three vertices as an earlier face (a double-sided duplicate, whose normal would cancel its
    twin's) are dropped; ``dropped`` counts them.
    """
    v, f = _check_arrays(vertices, faces)
    origin = 0.5 * (v.min(axis=0) + v.max(axis=0))
    v = v - origin
    vt = np.ascontiguousarray(v.T)
    m0 = f.shape[0]
    a, b, c = f[:, 0], f[:, 1], f[:, 2]
    lo = np.minimum(np.minimum(a, b), c)
    hi = np.maximum(np.maximum(a, b), c)
    mid = a + b + c - lo - hi
    keep = (lo != mid) & (mid != hi)
    area2 = np.empty(m0)
    edge2 = np.empty(m0)
    p_all = _corners(v, f)

    def measure(sl):
        p = _part(p_all, sl)
        e1, e2 = _sub(p[1], p[0]), _sub(p[2], p[0])
        cr = _cross(e1, e2)
        area2[sl] = _dot(cr, cr)
        edge2[sl] = np.maximum(_dot(e1, e1), _dot(e2, e2))

    _run_chunks(measure, m0)
    edge2 = float(edge2.max())
    keep &= area2 > (np.finfo(np.float64).eps * edge2) ** 2
    n = np.int64(v.shape[0])
    idx = np.flatnonzero(keep)
    if n < 2**21:
        key = (lo[idx] * n + mid[idx]) * n + hi[idx]
    else:  # huge meshes: rows as bytes for uniqueness
        rows = np.ascontiguousarray(np.stack([lo[idx], mid[idx], hi[idx]], axis=1))
        key = rows.view(np.dtype((np.void, 24))).ravel()
    ordered = np.sort(key)
    if (ordered[1:] == ordered[:-1]).any():  # duplicates are rare: find which only then
        _, first = np.unique(key, return_index=True)
        keep[:] = False
        keep[idx[first]] = True
    if not keep.all():
        f = f.take(np.flatnonzero(keep), axis=0)
    return vt.T, f, origin, int(m0 - f.shape[0])


def vertex_normals(v, f, weighting="max"):
    """Unit vertex normals and a mask of vertices whose normal did not cancel to zero.

    ``weighting``: ``"max"`` (Max 1999: each face's cross product over the product of its two edge
    lengths squared; exact for vertices on a sphere), ``"area"`` (plain cross products) or
    ``"angle"`` (unit face normals weighted by the corner angle).
    """
    if weighting not in NORMAL_WEIGHTINGS:
        raise ValueError(f"Unknown normal weighting {weighting!r}; use one of {NORMAL_WEIGHTINGS}.")
    n = v.shape[0]
    m = f.shape[0]
    contrib = np.empty((4, 3, m))  # x, y, z and length of each corner's weighted cross product
    p_all = _corners(v, f)

    def weigh(sl):
        p = _part(p_all, sl)
        e = [_sub(p[(k + 1) % 3], p[k]) for k in range(3)]  # edge k runs from corner k to k + 1
        cr = _cross(e[0], _sub(p[2], p[0]))  # the same at every corner of a face
        if weighting == "max":
            l2 = [_dot(x, x) for x in e]
            w = [1.0 / (l2[k] * l2[k - 1]) for k in range(3)]  # corner k: edges k and k - 1
        elif weighting == "area":
            w = [np.ones(sl.stop - sl.start)] * 3
        else:
            ln = [np.sqrt(_dot(x, x)) for x in e]
            twice_area = np.sqrt(_dot(cr, cr))
            w = [
                np.arccos(np.clip(-_dot(e[k], e[k - 1]) / (ln[k] * ln[k - 1]), -1.0, 1.0)) / twice_area
                for k in range(3)
            ]
        length = np.sqrt(_dot(cr, cr))
        for k in range(3):
            for i in range(3):
                contrib[i, k, sl] = cr[i] * w[k]
            contrib[3, k, sl] = length * w[k]

    _run_chunks(weigh, m)
    idx = f.T.ravel()
    acc = [np.bincount(idx, weights=contrib[i].ravel(), minlength=n) for i in range(4)]
    length = np.sqrt(acc[0] ** 2 + acc[1] ** 2 + acc[2] ** 2)
    # A sum that cancelled down to rounding (the two sides of a sheet) is no normal either.
    valid = (length > 0) & (length > 1e-9 * acc[3])
    out = np.zeros((n, 3))
    out[valid] = np.stack([acc[i][valid] / length[valid] for i in range(3)], axis=1)
    return out, valid


def face_coefficients(p, nrm, on_surface=True):
    """A, B, C of each triangle's normal-ray triplet.

    ``p`` and ``nrm`` are (m, 3, 3): the three corners' positions and unit normals. The 2PP frame
    has its z axis d along n0 + n1 + n2 and its uv plane through the centroid, moved onto the
    surface (``on_surface``, a second-order correction measured from the rays) unless asked not
    to, since curvature from the coefficients is that of the plane's depth. Returns
    ``(A, B, C, d)``; a triangle whose normals sum to zero or lie in the uv plane gets NaN.
    """
    p = tuple(tuple(np.moveaxis(np.asarray(p, float), (1, 2), (0, 1))[k]) for k in range(3))
    nr = tuple(tuple(np.moveaxis(np.asarray(nrm, float), (1, 2), (0, 1))[k]) for k in range(3))
    a, b, c, d = _face_coefficients(p, nr, on_surface)
    return a, b, c, np.stack(d, axis=1)


def _face_coefficients(p, nr, on_surface=True):
    """:func:`face_coefficients` on component tuples: ``p[k]`` and ``nr[k]`` are corner k's (x, y, z)."""
    d = _add(_add(nr[0], nr[1]), nr[2])
    with np.errstate(divide="ignore", invalid="ignore"):
        d = _scale(d, 1.0 / np.sqrt(_dot(d, d)))
        w = [_scale(nk, 1.0 / _dot(nk, d)) for nk in nr]  # direction scaled to z = 1
    centroid = _scale(_add(_add(p[0], p[1]), p[2]), 1.0 / 3.0)
    x = []
    for k in range(3):
        rel = _sub(p[k], centroid)
        x.append(_sub(rel, _scale(w[k], _dot(rel, d))))  # crossing of the uv plane
    dw1, dw2 = _sub(w[1], w[0]), _sub(w[2], w[0])
    dx1, dx2 = _sub(x[1], x[0]), _sub(x[2], x[0])
    a = _dot(_cross(dw1, dw2), d)
    b = _dot(_add(_cross(dw1, dx2), _cross(dx1, dw2)), d)
    c = _dot(_cross(dx1, dx2), d)
    if on_surface:
        # The centroid lies below the surface by half the mean of the second fundamental form
        # over the corners' offsets, which the rays measure: II(dx) ~ dx . dw. Moving the uv
        # plane up by that height puts it on the surface; the area polynomial is re-centred:
        # A(l + s)**2 + B(l + s) + C.
        xm = _scale(_add(_add(x[0], x[1]), x[2]), 1.0 / 3.0)
        wm = _scale(_add(_add(w[0], w[1]), w[2]), 1.0 / 3.0)
        s = sum(_dot(_sub(x[k], xm), _sub(w[k], wm)) for k in range(3)) / 6.0
        c = c + s * (b + s * a)
        b = b + 2.0 * s * a
    return a, b, c, d


def face_curvature(v, f, normals):
    """Per-face ``(H, K, valid, area)`` from the normal-ray triplets (eq. 13)."""
    m = f.shape[0]
    h, k, area = np.empty(m), np.empty(m), np.empty(m)
    p_all, n_all = _corners(v, f), _corners(normals, f)

    def estimate(sl):
        p, nr = _part(p_all, sl), _part(n_all, sl)
        with np.errstate(divide="ignore", invalid="ignore"):
            a, b, c, _ = _face_coefficients(p, nr)
            h[sl] = 0.5 * b / c
            k[sl] = a / c
        cr = _cross(_sub(p[1], p[0]), _sub(p[2], p[0]))
        area[sl] = 0.5 * np.sqrt(_dot(cr, cr))

    _run_chunks(estimate, m)
    valid = np.isfinite(h) & np.isfinite(k)
    h[~valid] = 0.0
    k[~valid] = 0.0
    return h, k, valid, area


def _on_any_corner(mask, f):
    return mask[f[:, 0]] | mask[f[:, 1]] | mask[f[:, 2]]


def _on_all_corners(mask, f):
    return mask[f[:, 0]] & mask[f[:, 1]] & mask[f[:, 2]]


def _boundary_vertices(f, n):
    """Vertices whose fan of faces does not close: an open border, or faces wound inconsistently.

    Around a vertex of a closed, consistently wound fan every neighbour follows the vertex in one
    face and precedes it in another. Each vertex gets a random integer label; the sum of the
    labels that follow minus the sum of those that precede is exactly zero (integers below 2**53
    add exactly in float64) for a closed fan and nonzero for an open one, but for a chance of
    2**-40 per vertex. Two bincounts instead of sorting every edge.
    """
    label = np.random.default_rng(0x5EED).integers(1, 2**40, size=n).astype(np.float64)
    idx = f.ravel()
    after = label[np.roll(f, -1, axis=1).ravel()]
    before = label[np.roll(f, 1, axis=1).ravel()]
    return np.bincount(idx, weights=after, minlength=n) != np.bincount(idx, weights=before, minlength=n)


def vertex_curvature(vertices, faces, normals=None, *, weighting="max", boundary="interior"):
    """Per-vertex mean and Gaussian curvature ``(H, K)`` from normal-ray triplets.

    ``vertices`` (n, 3) and ``faces`` (m, 3) are any real / integer arrays (float32 is fine: the
    work is float64 about a local origin). ``normals`` (n, 3), if given, are used as the normal
    rays (they need not be unit length); otherwise they are computed with ``weighting`` (see
    :func:`vertex_normals`; Max's weights are the default, see the README for the measurements).

    Open borders: a vertex on a border has a one-sided normal, which biases every triangle that
    touches it. With ``boundary="interior"`` (default) a vertex averages only its triangles whose
    three corners are interior when it has any; border vertices, and vertices with no such
    triangle, take the mean of their neighbours' interior values. ``boundary="plain"`` keeps the
    plain area-weighted mean everywhere. (Normals fitted to a quadric of the two-ring at the
    border were tried and were worse on the Dini surface's rim; see the README.)

    Returns a :class:`CurvatureResult` (unpacks as ``H, K``) with the mask ``valid``: vertices no
    face uses, vertices whose normal cancelled to zero and vertices with no usable triangle get
    H = K = 0 and ``valid = False``; no value is ever NaN. Raises :class:`MeshError` for an empty
    mesh or non-finite coordinates.
    """
    if boundary not in ("interior", "plain"):
        raise ValueError(f"Unknown boundary treatment {boundary!r}; use 'interior' or 'plain'.")
    v, f, _origin, dropped = prepare_mesh(vertices, faces)
    n = v.shape[0]
    if f.shape[0] == 0:
        raise MeshError("The mesh has no faces with area.")
    if normals is None:
        nrm, nvalid = vertex_normals(v, f, weighting)
    else:
        nrm = np.asarray(normals, dtype=np.float64)
        if nrm.shape != v.shape:
            raise MeshError(f"Normals must have the vertices' shape {v.shape}, got {nrm.shape}.")
        ln = np.linalg.norm(nrm, axis=1)
        nvalid = np.isfinite(ln) & (ln > 0)
        nrm = np.where(nvalid[:, None], nrm / np.where(nvalid, ln, 1.0)[:, None], 0.0)

    on_border = _boundary_vertices(f, n)

    fh, fk, fvalid, area = face_curvature(v, f, nrm)
    if not nvalid.all():
        fvalid &= _on_all_corners(nvalid, f)

    used = np.zeros(n, bool)
    used[f] = True

    def mean_over(face_mask):
        w = np.where(face_mask, area, 0.0)
        wh, wk = w * fh, w * fk
        wsum, hsum, ksum = np.zeros(n), np.zeros(n), np.zeros(n)
        for c in range(3):
            idx = f[:, c]
            wsum += np.bincount(idx, weights=w, minlength=n)
            hsum += np.bincount(idx, weights=wh, minlength=n)
            ksum += np.bincount(idx, weights=wk, minlength=n)
        ok = wsum > 0
        ws = np.where(ok, wsum, 1.0)
        return hsum / ws, ksum / ws, ok

    if boundary == "plain" or not on_border.any():
        h, k, ok = mean_over(fvalid)
    else:
        interior_face = fvalid & ~_on_any_corner(on_border, f)
        h, k, ok = mean_over(interior_face)
        ok &= ~on_border
        h = np.where(ok, h, 0.0)
        k = np.where(ok, k, 0.0)
        # Vertices left without an interior face: the mean of their neighbours that have one,
        # then (for wide borders) the plain mean of their own faces.
        todo = ~ok & used
        if todo.any():
            near = f.take(np.flatnonzero(_on_any_corner(todo, f)), axis=0)
            e = np.concatenate([near[:, [0, 1]], near[:, [1, 2]], near[:, [2, 0]]])
            e = np.concatenate([e, e[:, ::-1]])
            src_ok = ok[e[:, 1]] & todo[e[:, 0]]
            cnt = np.bincount(e[src_ok, 0], minlength=n)
            hn = np.bincount(e[src_ok, 0], weights=h[e[src_ok, 1]], minlength=n)
            kn = np.bincount(e[src_ok, 0], weights=k[e[src_ok, 1]], minlength=n)
            got = todo & (cnt > 0)
            h[got] = hn[got] / cnt[got]
            k[got] = kn[got] / cnt[got]
            ok |= got
            rest = todo & ~got
            if rest.any():
                hp, kp, okp = mean_over(fvalid & _on_any_corner(rest, f))
                take = rest & okp
                h[take] = hp[take]
                k[take] = kp[take]
                ok |= take

    valid = ok & used & nvalid
    h = np.where(valid, h, 0.0)
    k = np.where(valid, k, 0.0)
    return CurvatureResult(
        h,
        k,
        valid=valid,
        boundary=on_border,
        face_H=fh,
        face_K=fk,
        face_valid=fvalid,
        faces=f,
        dropped_faces=dropped,
    )

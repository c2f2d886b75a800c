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
    ``boundary`` (vertex lies on an open border), ``face_H``, ``face_K`` and ``face_valid`` for the
    kept faces, ``faces`` (the faces that were used, after dropping degenerate and duplicated ones)
    and ``dropped_faces`` (how many input faces were dropped).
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
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        raise MeshError(
            f"The mesh has {int(bad.sum())} vertices with NaN or infinite coordinates "
            f"(first at index {int(np.flatnonzero(bad)[0])})."
        )
    return v, f.astype(np.int64)


def prepare_mesh(vertices, faces):
    """Checked float64 vertices about a local origin, and the faces worth using.

    Returns ``(v, faces, origin, dropped)``. Faces with a repeated index, zero area, or the same
    three vertices as an earlier face (a double-sided duplicate, whose normal would cancel its
    twin's) are dropped; ``dropped`` counts them.
    """
    v, f = _check_arrays(vertices, faces)
    origin = 0.5 * (v.min(axis=0) + v.max(axis=0))
    v = v - origin
    m0 = f.shape[0]
    s = np.sort(f, axis=1)
    keep = (s[:, 0] != s[:, 1]) & (s[:, 1] != s[:, 2])
    p = v[f]
    cross = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    area2 = np.einsum("ij,ij->i", cross, cross)
    edge2 = max(float(np.einsum("ij,ij->i", p[:, 1] - p[:, 0], p[:, 1] - p[:, 0]).max()), 0.0)
    keep &= area2 > (np.finfo(np.float64).eps * edge2) ** 2
    n = np.int64(v.shape[0])
    key = (s[:, 0] * n + s[:, 1]) * n + s[:, 2] if n < 2**21 else None
    if key is not None:
        idx = np.flatnonzero(keep)
        _, first = np.unique(key[idx], return_index=True)
        keep_dup = np.zeros_like(keep)
        keep_dup[idx[first]] = True
        keep &= keep_dup
    else:  # huge meshes: rows as void for uniqueness
        idx = np.flatnonzero(keep)
        rows = np.ascontiguousarray(s[idx]).view(np.dtype((np.void, 24))).ravel()
        _, first = np.unique(rows, return_index=True)
        keep_dup = np.zeros_like(keep)
        keep_dup[idx[first]] = True
        keep &= keep_dup
    f = f[keep]
    return v, f, origin, int(m0 - f.shape[0])


def _scatter3(index, values, n):
    """Sum (k, 3) ``values`` into ``n`` rows by ``index`` (bincount is much faster than add.at)."""
    return np.stack([np.bincount(index, weights=values[:, i], minlength=n) for i in range(3)], axis=1)


def vertex_normals(v, f, weighting="max"):
    """Unit vertex normals and a mask of vertices whose normal did not cancel to zero.

    ``weighting``: ``"max"`` (Max 1999: each face's cross product over the product of its two edge
    lengths squared; exact for vertices on a sphere), ``"area"`` (plain cross products) or
    ``"angle"`` (unit face normals weighted by the corner angle).
    """
    if weighting not in NORMAL_WEIGHTINGS:
        raise ValueError(f"Unknown normal weighting {weighting!r}; use one of {NORMAL_WEIGHTINGS}.")
    p = v[f]
    n = v.shape[0]
    acc = np.zeros((n, 3))
    mag = np.zeros(n)  # the sum of the contributions' lengths, to see cancellation
    for corner in range(3):
        a = p[:, (corner + 1) % 3] - p[:, corner]
        b = p[:, (corner + 2) % 3] - p[:, corner]
        c = np.cross(a, b)
        if weighting == "max":
            w = 1.0 / (np.einsum("ij,ij->i", a, a) * np.einsum("ij,ij->i", b, b))
        elif weighting == "area":
            w = np.ones(len(f))
        else:
            la = np.linalg.norm(a, axis=1)
            lb = np.linalg.norm(b, axis=1)
            cosang = np.clip(np.einsum("ij,ij->i", a, b) / (la * lb), -1.0, 1.0)
            w = np.arccos(cosang) / np.linalg.norm(c, axis=1)
        c = c * w[:, None]
        acc += _scatter3(f[:, corner], c, n)
        mag += np.bincount(f[:, corner], weights=np.linalg.norm(c, axis=1), minlength=n)
    length = np.linalg.norm(acc, axis=1)
    # A sum that cancelled down to rounding (the two sides of a sheet) is no normal either.
    valid = (length > 0) & (length > 1e-9 * mag)
    out = np.zeros((n, 3))
    out[valid] = acc[valid] / length[valid, None]
    return out, valid


def face_coefficients(p, nrm, on_surface=True):
    """A, B, C of each triangle's normal-ray triplet.

    ``p`` and ``nrm`` are (m, 3, 3): the three corners' positions and unit normals. The 2PP frame
    has its z axis d along n0 + n1 + n2 and its uv plane through the centroid, moved onto the
    surface (``on_surface``, a second-order correction measured from the rays) unless asked not
    to, since curvature from the coefficients is that of the plane's depth. Returns
    ``(A, B, C, d)``; a triangle whose normals sum to zero or lie in the uv plane gets NaN.
    """
    d = nrm.sum(axis=1)
    dl = np.linalg.norm(d, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        d = d / dl[:, None]
        dn = np.einsum("mkj,mj->mk", nrm, d)  # d . n_k, (m, 3)
        w = nrm / dn[:, :, None]  # direction scaled to z = 1
    rel = p - p.mean(axis=1, keepdims=True)
    h = np.einsum("mkj,mj->mk", rel, d)  # height of each origin above the uv plane
    x = rel - h[:, :, None] * w  # crossing of the uv plane
    dw1, dw2 = w[:, 1] - w[:, 0], w[:, 2] - w[:, 0]
    dx1, dx2 = x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]
    a = np.einsum("mj,mj->m", np.cross(dw1, dw2), d)
    b = np.einsum("mj,mj->m", np.cross(dw1, dx2) + np.cross(dx1, dw2), d)
    c = np.einsum("mj,mj->m", np.cross(dx1, dx2), d)
    if on_surface:
        # The centroid lies below the surface by half the mean of the second fundamental form
        # over the corners' offsets, which the rays measure: II(dx) ~ dx . dw. Moving the uv
        # plane up by that height puts it on the surface; the area polynomial is re-centred:
        # A(l + s)**2 + B(l + s) + C.
        xm = x - x.mean(axis=1, keepdims=True)
        wm = w - w.mean(axis=1, keepdims=True)
        s = 0.5 * np.einsum("mkj,mkj->m", xm, wm) / 3.0
        c = c + s * (b + s * a)
        b = b + 2.0 * s * a
    return a, b, c, d


def face_curvature(v, f, normals):
    """Per-face ``(H, K, valid)`` from the normal-ray triplets (eq. 13)."""
    a, b, c, _ = face_coefficients(v[f], normals[f])
    valid = np.isfinite(a) & np.isfinite(b) & np.isfinite(c) & (np.abs(c) > 0)
    cs = np.where(valid, c, 1.0)
    h = np.where(valid, 0.5 * b / cs, 0.0)
    k = np.where(valid, a / cs, 0.0)
    return h, k, valid


def _boundary_vertices(f, n):
    """Vertices on an edge that only one face uses (an open border)."""
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e.sort(axis=1)
    key = e[:, 0] * np.int64(n) + e[:, 1]
    key.sort()
    if key.size == 0:
        return np.zeros(n, bool)
    starts = np.concatenate([[True], key[1:] != key[:-1]])
    counts = np.diff(np.concatenate([np.flatnonzero(starts), [key.size]]))
    single = key[starts][counts == 1]
    out = np.zeros(n, bool)
    out[single // n] = True
    out[single % n] = True
    return out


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
    plain area-weighted mean everywhere.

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

    fh, fk, fvalid = face_curvature(v, f, nrm)
    fvalid &= nvalid[f].all(axis=1)
    p = v[f]
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)

    on_border = _boundary_vertices(f, n)
    used = np.bincount(f.ravel(), minlength=n) > 0

    def mean_over(face_mask):
        w = np.where(face_mask, area, 0.0)
        wsum = np.zeros(n)
        hsum = np.zeros(n)
        ksum = np.zeros(n)
        for corner in range(3):
            idx = f[:, corner]
            wsum += np.bincount(idx, weights=w, minlength=n)
            hsum += np.bincount(idx, weights=w * fh, minlength=n)
            ksum += np.bincount(idx, weights=w * fk, minlength=n)
        ok = wsum > 0
        ws = np.where(ok, wsum, 1.0)
        return hsum / ws, ksum / ws, ok

    if boundary == "plain" or not on_border.any():
        h, k, ok = mean_over(fvalid)
    else:
        interior_face = fvalid & ~on_border[f].any(axis=1)
        h, k, ok = mean_over(interior_face)
        ok &= ~on_border
        h = np.where(ok, h, 0.0)
        k = np.where(ok, k, 0.0)
        # Vertices left without an interior face: the mean of their neighbours that have one,
        # then (for wide borders) the plain mean of their own faces.
        todo = ~ok & used
        if todo.any():
            e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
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
                hp, kp, okp = mean_over(fvalid)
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

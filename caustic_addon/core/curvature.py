"""Mesh-space curvature from normal rays (the paper's section 6, applied per triangle).

Each triangle's three vertex normals are a ray triplet. In the 2PP frame of the triangle (z along
the mean of the three normals, uv plane through the centroid) the ray characteristic equation
gives K = A / C and 2H = B / C for the triangle (eq. 13); a vertex takes the area-weighted mean of
its triangles (for H, less that mean's second-order smoothing bias).

The coefficients are computed in a frame-free vector form that is algebraically the same as
:func:`caustic_addon.core.rayspace.triplet_coefficients_from_rays`: with d the unit frame axis,
w_k = n_k / (d . n_k) (the ray direction scaled to z = 1) and x_k the ray's crossing of the uv
plane, the in-plane differences give A = d . (dw1 x dw2), B = d . (dw1 x dx2 + dx1 x dw2) and
C = d . (dx1 x dx2). No basis is built, so it runs at numpy speed on 250k triangles. The per-vertex
path (:func:`vertex_curvature`) goes one step further: it never normalises d (D = n0 + n1 + n2
enters only through dot products, and the powers of |D| are put back at the end), measures every
triangle's cross product once for the dropped-face test, the normals and the area weights, and
scatters with one ``bincount`` per quantity and corner.

Scale (:func:`smooth_normals`, ``vertex_curvature(radius=...)``): the normals are first averaged
over a geodesic neighbourhood of the given radius (one implicit heat step on the mesh), so that
bumps narrower than the radius (scan noise) are flattened while wider shapes and edges keep their
curvature; the triplets then measure the curvature of that smoothed normal field.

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
    "smooth_normals",
    "principal_curvatures",
    "principal_directions",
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
    used, after dropping degenerate and duplicated ones), ``dropped_faces`` (how many input
    faces were dropped), ``normals`` (the unit normal rays used, after smoothing when a radius
    was given) and ``radius``.
    """

    def __new__(cls, h, k, **extra):
        self = super().__new__(cls, (h, k))
        for name, value in extra.items():
            setattr(self, name, value)
        return self

    # ``faces`` and ``normals`` are kept corner- / component-major as the estimator used them
    # and turned row-major when first read (a millisecond on a 200k-face mesh that most
    # callers never spend)
    @property
    def faces(self):
        if self._faces is None:
            self._faces = np.ascontiguousarray(self._ft.T)
        return self._faces

    @faces.setter
    def faces(self, value):
        self._faces, self._ft = value, None

    @property
    def normals(self):
        if self._normals is None:
            self._normals = np.ascontiguousarray(self._nt.T)
        return self._normals

    @normals.setter
    def normals(self, value):
        self._normals, self._nt = value, None

    @classmethod
    def _lazy(cls, h, k, ft, nt, **extra):
        self = cls(h, k, **extra)
        self._ft, self._faces, self._nt, self._normals = ft, None, nt, None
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
    v = np.asarray(v, dtype=np.float64)  # (never written to; copied about the origin next)
    _check_finite(v)
    return v, f.astype(np.int64, copy=False)


def _check_finite(v):
    if not np.isfinite(v).all():
        bad = ~np.isfinite(v).all(axis=1)
        raise MeshError(
            f"The mesh has {int(bad.sum())} vertices with NaN or infinite coordinates "
            f"(first at index {int(np.flatnonzero(bad)[0])})."
        )


CHUNK = 16384  # faces per step: the temporaries of one step stay in cache (2x faster on 200k)


def _chunks(m):
    return [slice(i, min(i + CHUNK, m)) for i in range(0, m, CHUNK)]


def _run_chunks(fn, m):
    """Call ``fn(slice)`` for every chunk of ``m`` faces. (Two threads were tried: no faster on
    the 2-core machines here, so the chunks run in turn.)"""
    for sl in _chunks(m):
        fn(sl)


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


def _gather(vt, idx):
    """Rows of the (3, n) component array ``vt`` at ``idx``, as a component tuple."""
    return (vt[0].take(idx), vt[1].take(idx), vt[2].take(idx))


class _Faces:
    """The kept faces of a checked mesh, with what the first pass over them measured.

    ``ft`` (3, m) corner-major indices, ``cross`` (3, m) the cross products (p1 - p0) x (p2 - p0),
    ``edge2`` (3, m) the squared lengths of the edges k -> k + 1, ``area`` (m,).
    """

    __slots__ = ("ft", "cross", "edge2", "area")

    def __init__(self, ft, cross, edge2, area):
        self.ft, self.cross, self.edge2, self.area = ft, cross, edge2, area

    @property
    def faces(self):
        return np.ascontiguousarray(self.ft.T)


def _hash(key, bits):
    """Fibonacci hash of int64 keys into ``bits`` bits."""
    h = key.astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)
    return (h >> np.uint64(64 - bits)).astype(np.intp)


def _duplicate_mask(lo, mid, hi, n):
    """The faces (sorted corner indices lo <= mid <= hi) that repeat an earlier face's three
    vertices. One sort of the faces' keys says whether any repeat; only then are the repeated
    keys put in a small hash table, the faces that hit it checked exactly, and the first face
    of each repeated key kept."""
    m = lo.size
    dup = np.zeros(m, bool)
    if m < 2:
        return dup
    if n >= 2**21:  # huge meshes: rows as bytes for uniqueness, one full sort
        rows = np.ascontiguousarray(np.stack([lo, mid, hi], axis=1))
        _, first = np.unique(rows.view(np.dtype((np.void, 24))).ravel(), return_index=True)
        dup[:] = True
        dup[first] = False
        return dup
    key = (lo * n + mid) * n + hi
    ordered = np.sort(key)
    same = ordered[1:] == ordered[:-1]
    if not same.any():
        return dup
    repeated = np.unique(ordered[1:][same])
    bits = max(8, int(np.ceil(np.log2(repeated.size))) + 6)  # about 1% false candidates
    table = np.zeros(1 << bits, bool)
    table[_hash(repeated, bits)] = True
    cand = np.flatnonzero(table[_hash(key, bits)])
    ck = key[cand]
    pos = np.minimum(np.searchsorted(repeated, ck), repeated.size - 1)
    cand = cand[repeated[pos] == ck]
    _, first = np.unique(key[cand], return_index=True)  # first occurrence of each key
    dup[cand] = True
    dup[cand[first]] = False
    return dup


def _measure(vt, ft):
    """Every face's cross product (p1 - p0) x (p2 - p0) and its squared edge lengths, each a
    (3, m) array, from the (3, n) vertices and (3, m) corners (in chunks)."""
    m = ft.shape[1]
    cross = np.empty((3, m))
    edge2 = np.empty((3, m))

    def measure(sl):
        p0, p1, p2 = (vt.take(ft[k, sl], axis=1) for k in range(3))
        e0, e1, e2 = p1 - p0, p2 - p1, p0 - p2
        cross[:, sl] = _cross(e2, e0)  # (p0 - p2) x (p1 - p0) = (p1 - p0) x (p2 - p0)
        edge2[0, sl] = _dot3(e0, e0)
        edge2[1, sl] = _dot3(e1, e1)
        edge2[2, sl] = _dot3(e2, e2)

    _run_chunks(measure, m)
    return cross, edge2


def _prepare(vertices, faces):
    """``(v, vt, faces, origin, dropped)``: checked float64 vertices about the local origin (also
    as a (3, n) array; ``v`` is its transposed view) and the kept :class:`_Faces`.

    The faces to drop by their indices (a repeated corner, a repeat of an earlier face) go
    before anything is measured, so only the kept faces are measured and nothing measured is
    copied again, but where a face has zero area (rare). (The checks of :func:`_check_arrays`,
    in its order, on the arrays this makes anyway.)"""
    v = np.asarray(vertices)
    f = np.asarray(faces)
    if not (
        v.ndim == 2 and v.shape[-1] == 3 and v.shape[0] and f.ndim == 2 and f.shape[-1] == 3 and f.size
    ) or not np.issubdtype(f.dtype, np.integer):
        v, f = _check_arrays(v, f)  # (raises the error that applies)
    n = v.shape[0]
    ft = np.ascontiguousarray(f.T, dtype=np.int64)
    m0 = ft.shape[1]
    a, b, c = ft
    lo = np.minimum(np.minimum(a, b), c)
    hi = np.maximum(np.maximum(a, b), c)
    if lo.min() < 0 or hi.max() >= n:
        raise MeshError("Face indices point outside the vertex array.")
    vt = np.array(v.T, dtype=np.float64, order="C")
    _check_finite(vt.T)
    origin = 0.5 * (vt.min(axis=1) + vt.max(axis=1))
    vt -= origin[:, None]
    mid = a + b + c - lo - hi
    keep = (lo != mid) & (mid != hi)
    # (a repeat of a dropped face is dropped with it: same corners, same area)
    keep &= ~_duplicate_mask(lo, mid, hi, np.int64(n))
    if not keep.all():
        ft = ft.take(np.flatnonzero(keep), axis=1)
    m = ft.shape[1]
    cross, edge2 = _measure(vt, ft)
    area2 = cross[0] ** 2 + cross[1] ** 2 + cross[2] ** 2
    if m:
        flat = ~(area2 > (np.finfo(np.float64).eps * float(edge2.max())) ** 2)
        if flat.any():
            sel = np.flatnonzero(~flat)
            ft, cross, edge2 = ft.take(sel, axis=1), cross.take(sel, axis=1), edge2.take(sel, axis=1)
            area2 = area2.take(sel)
    return vt.T, vt, _Faces(ft, cross, edge2, 0.5 * np.sqrt(area2)), origin, int(m0 - ft.shape[1])


def prepare_mesh(vertices, faces):
    """Checked float64 vertices about a local origin, and the faces worth using.

    Returns ``(v, faces, origin, dropped)``. Faces with a repeated index, zero area, or the same
    three vertices as an earlier face (a double-sided duplicate, whose normal would cancel its
    twin's) are dropped; ``dropped`` counts them.
    """
    v, _vt, fd, origin, dropped = _prepare(vertices, faces)
    return np.ascontiguousarray(v), fd.faces, origin, dropped


def _normals(vt, fd: _Faces, weighting="max"):
    """Unit vertex normals (3, n) and their validity from the measured faces (see
    :func:`vertex_normals`)."""
    if weighting not in NORMAL_WEIGHTINGS:
        raise ValueError(f"Unknown normal weighting {weighting!r}; use one of {NORMAL_WEIGHTINGS}.")
    n = vt.shape[1]
    ft, cr, l2 = fd.ft, fd.cross, fd.edge2
    m = ft.shape[1]
    twice_area = 2.0 * fd.area
    acc = np.zeros((4, n))
    if weighting == "max":
        inv_l2 = 1.0 / l2
    for k in range(3):  # corner k lies between edges k - 1 and k
        if weighting == "max":
            w = inv_l2[k] * inv_l2[k - 1]
        elif weighting == "area":
            w = np.ones(m)
        else:
            e_in = _sub(_gather(vt, ft[k]), _gather(vt, ft[k - 1]))
            e_out = _sub(_gather(vt, ft[(k + 1) % 3]), _gather(vt, ft[k]))
            cos = -_dot(e_in, e_out) / np.sqrt(l2[k] * l2[k - 1])
            w = np.arccos(np.clip(cos, -1.0, 1.0)) / twice_area
        idx = ft[k]
        for i in range(3):
            acc[i] += np.bincount(idx, weights=cr[i] * w, minlength=n)
        acc[3] += np.bincount(idx, weights=twice_area * w, minlength=n)
    length = np.sqrt(acc[0] ** 2 + acc[1] ** 2 + acc[2] ** 2)
    # A sum that cancelled down to rounding (the two sides of a sheet) is no normal either.
    valid = (length > 0) & (length > 1e-9 * acc[3])
    inv = np.divide(1.0, length, out=np.zeros(n), where=valid)
    return acc[:3] * inv, valid


def vertex_normals(v, f, weighting="max"):
    """Unit vertex normals and a mask of vertices whose normal did not cancel to zero.

    ``weighting``: ``"max"`` (Max 1999: each face's cross product over the product of its two edge
    lengths squared; exact for vertices on a sphere), ``"area"`` (plain cross products) or
    ``"angle"`` (unit face normals weighted by the corner angle).
    """
    v = np.asarray(v, dtype=np.float64)
    vt = np.ascontiguousarray(v.T)
    ft = np.ascontiguousarray(np.asarray(f, dtype=np.int64).T)
    cross, edge2 = _measure(vt, ft)
    area = 0.5 * np.sqrt(cross[0] ** 2 + cross[1] ** 2 + cross[2] ** 2)
    nt, valid = _normals(vt, _Faces(ft, cross, edge2, area), weighting)
    return np.ascontiguousarray(nt.T), valid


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
    """:func:`face_coefficients` on component tuples: ``p[k]`` and ``nr[k]`` are corner k's (x, y, z).

    This is the reference form, written as the paper reads; :func:`_face_hk` is the same
    algebra rearranged for speed, and a test holds the two together."""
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


def _dot3(a, b):
    """Column-wise dot products of two (3, c) arrays."""
    p = a * b
    p[0] += p[1]
    p[0] += p[2]
    return p[0]


def _cross3(a, b):
    """Column-wise cross products of two (3, c) arrays, as a (3, c) array."""
    out = np.empty_like(a)
    np.multiply(a[1], b[2], out=out[0])
    out[0] -= a[2] * b[1]
    np.multiply(a[2], b[0], out=out[1])
    out[1] -= a[0] * b[2]
    np.multiply(a[0], b[1], out=out[2])
    out[2] -= a[1] * b[0]
    return out


def _in_plane(vt, nt, ft, sl):
    """The in-plane differences of one chunk of faces, unnormalised (see :func:`_face_hk`):
    ``(D, dw1, dw2, dx1, dx2)``, each a (3, c) array (rows x, y, z). The vectors are worked on
    whole (one call for three components)."""
    i0, i1, i2 = ft[0, sl], ft[1, sl], ft[2, sl]
    p0 = vt.take(i0, axis=1)
    e1 = vt.take(i1, axis=1)
    e1 -= p0
    e2 = vt.take(i2, axis=1)
    e2 -= p0
    n0, n1, n2 = nt.take(i0, axis=1), nt.take(i1, axis=1), nt.take(i2, axis=1)
    d = n0 + n1
    d += n2
    ia0, ia1, ia2 = 1.0 / _dot3(n0, d), 1.0 / _dot3(n1, d), 1.0 / _dot3(n2, d)
    t1, t2 = _dot3(e1, d), _dot3(e2, d)
    r0 = (t1 + t2) * (-1.0 / 3.0)  # (p0 - centroid) . D
    s0, s1, s2 = r0 * ia0, (r0 + t1) * ia1, (r0 + t2) * ia2
    w0 = n0 * ia0
    dw1 = n1 * ia1
    dw1 -= w0
    dw2 = n2 * ia2
    dw2 -= w0
    q0 = n0 * s0
    n1 *= s1
    n2 *= s2
    e1 -= n1  # dx1 = e1 - (n1 s1 - n0 s0)
    e1 += q0
    e2 -= n2
    e2 += q0
    return d, dw1, dw2, e1, e2


def _face_hk(vt, nt, ft, h, k):
    """Per-face H and K (eq. 13, with the on-surface shift of :func:`_face_coefficients`) into
    ``h`` and ``k``, for the faces ``ft`` (3, m) of positions ``vt`` (3, n) and unit normals
    ``nt`` (3, n).

    With D = n0 + n1 + n2 unnormalised, w^_k = n_k / (n_k . D) and x_k = rel_k - (rel_k . D) w^_k
    (the same crossing points as with the unit axis), the coefficients of the unit frame are
    A = |D| D.(dw^1 x dw^2), B = D.(dw^1 x dx2 + dx1 x dw^2), C = D.(dx1 x dx2) / |D| and the
    shift s = |D| S / 18 with S the corners' pairwise products; so H = |D| B' / (2 C') and
    K = |D|^2 A^ / C' with C' = C^ + q (B^ + q A^), B' = B^ + 2 q A^, q = |D|^2 S / 18, and one
    square root per face. The triple products D.(a x b) = (D x a).b share two cross products.
    """
    m = ft.shape[1]
    with np.errstate(divide="ignore", invalid="ignore"):
        for sl in _chunks(m):
            d, dw1, dw2, dx1, dx2 = _in_plane(vt, nt, ft, sl)
            cx, cw = _cross3(d, dx1), _cross3(d, dw1)
            a = _dot3(cw, dw2)
            b = _dot3(cw, dx2)
            b += _dot3(cx, dw2)
            c = _dot3(cx, dx2)
            dd = _dot3(d, d)
            # 2 (dx1.dw1 + dx2.dw2) - (dx1.dw2 + dx2.dw1), as two dots
            other = 2.0 * dw2
            other -= dw1  # 2 dw2 - dw1
            dw1 *= 2.0
            dw1 -= dw2  # 2 dw1 - dw2
            pairs = _dot3(dx1, dw1)
            pairs += _dot3(dx2, other)
            q = dd * pairs * (1.0 / 18.0)
            bq = b + q * a
            c = c + q * bq
            b = bq + q * a
            h[sl] = (0.5 * np.sqrt(dd)) * b / c
            k[sl] = dd * a / c


def face_curvature(v, f, normals):
    """Per-face ``(H, K, valid, area)`` from the normal-ray triplets (eq. 13)."""
    v = np.asarray(v, dtype=np.float64)
    f = np.asarray(f, dtype=np.int64)
    vt = np.ascontiguousarray(v.T)
    nt = np.ascontiguousarray(np.asarray(normals, dtype=np.float64).T)
    ft = np.ascontiguousarray(f.T)
    m = ft.shape[1]
    h, k = np.empty(m), np.empty(m)
    _face_hk(vt, nt, ft, h, k)
    p0 = _gather(vt, ft[0])
    cr = _cross(_sub(_gather(vt, ft[1]), p0), _sub(_gather(vt, ft[2]), p0))
    area = 0.5 * np.sqrt(_dot(cr, cr))
    valid = np.isfinite(h) & np.isfinite(k)
    h[~valid] = 0.0
    k[~valid] = 0.0
    return h, k, valid, area


def _on_any_corner(mask, ft):
    return mask[ft[0]] | mask[ft[1]] | mask[ft[2]]


def _on_all_corners(mask, ft):
    return mask[ft[0]] & mask[ft[1]] & mask[ft[2]]


def _boundary_vertices(ft, n):
    """Vertices whose fan of faces does not close: an open border, or faces wound inconsistently.

    Around a vertex of a closed, consistently wound fan every neighbour follows the vertex in one
    face and precedes it in another. Each vertex gets a random integer label; the sum of the
    labels that follow minus the sum of those that precede is exactly zero (integers below 2**53
    add exactly in float64) for a closed fan and nonzero for an open one, but for a chance of
    2**-40 per vertex. One bincount instead of sorting every edge.
    """
    label = np.random.default_rng(0x5EED).integers(1, 2**40, size=n).astype(np.float64)
    l0, l1, l2 = label.take(ft[0]), label.take(ft[1]), label.take(ft[2])
    # corner k: the next corner follows it, the previous one precedes it
    acc = np.bincount(ft[0], weights=l1 - l2, minlength=n)
    acc += np.bincount(ft[1], weights=l2 - l0, minlength=n)
    acc += np.bincount(ft[2], weights=l0 - l1, minlength=n)
    return acc != 0


def _mean_over(ft, weights, values, n, faces=None):
    """Weighted means per vertex of per-face ``values`` (a list of (m,) arrays) over the faces
    (all, or the indices ``faces``); returns ``(means, ok)``."""
    if faces is not None:
        ft = ft[:, faces]
        weights = weights[faces]
        values = [x[faces] for x in values]
    wsum = np.zeros(n)
    sums = [np.zeros(n) for _ in values]
    wv = [weights * x for x in values]
    for c in range(3):
        idx = ft[c]
        wsum += np.bincount(idx, weights=weights, minlength=n)
        for s, x in zip(sums, wv, strict=True):
            s += np.bincount(idx, weights=x, minlength=n)
    ok = wsum > 0
    inv = np.divide(1.0, wsum, out=np.zeros(n), where=ok)
    return [s * inv for s in sums], ok, wsum


def _vertex_means(ft, area, fvalid, face_values, on_border, used, n, boundary):
    """Per-vertex area-weighted means of ``face_values`` with the border treatment of
    :func:`vertex_curvature`; returns ``(means, ok, wsum)``, ``wsum`` the sums of the areas
    that entered a vertex's own mean."""
    if boundary == "plain" or not on_border.any():
        return _mean_over(ft, area if fvalid.all() else np.where(fvalid, area, 0.0), face_values, n)
    interior_face = fvalid & ~_on_any_corner(on_border, ft)
    means, ok, wsum = _mean_over(ft, np.where(interior_face, area, 0.0), face_values, n)
    ok &= ~on_border
    means = [np.where(ok, x, 0.0) for x in means]
    # Vertices left without an interior face: the mean of their neighbours that have one,
    # then (for wide borders) the plain mean of their own faces.
    todo = ~ok & used
    if todo.any():
        near_sel = np.flatnonzero(_on_any_corner(todo, ft))
        near = ft[:, near_sel]
        e = np.concatenate([near[[0, 1]], near[[1, 2]], near[[2, 0]]], axis=1)
        e = np.concatenate([e, e[::-1]], axis=1)
        src_ok = ok[e[1]] & todo[e[0]]
        dst, src = e[0, src_ok], e[1, src_ok]
        cnt = np.bincount(dst, minlength=n)
        got = todo & (cnt > 0)
        for x in means:
            s = np.bincount(dst, weights=x[src], minlength=n)
            x[got] = s[got] / cnt[got]
        ok = ok | got
        rest = todo & ~got
        if rest.any():  # (their faces are among the near ones)
            sel = near_sel[fvalid[near_sel] & _on_any_corner(rest, near)]
            plain, okp, _ = _mean_over(ft, area, face_values, n, faces=sel)
            take = rest & okp
            for x, p in zip(means, plain, strict=True):
                x[take] = p[take]
            ok = ok | take
    return means, ok, wsum


def _second_order(ft, fd: _Faces, fvalid, x, ok, n, wsum):
    """``x`` (per-vertex means of the faces' values) less the one-ring mean's second-order
    smoothing bias.

    A face's value belongs to its centroid c_f, so the area-weighted mean M over a vertex's
    faces is H + 1/2 tr(S Hess H) + ..., with S the faces' second moment of (c_f - p) about
    the vertex p. The neighbours' mean N (each neighbour counted once per face it shares, with
    that face's area) adds 1/2 tr(R Hess) + ..., R the neighbours' second moment; so
    M - (tr S / tr R)(N(M) - M) cancels the isotropic part of the bias, all of it where S and
    R are proportional (a regular grid: a third of the step to the neighbours' mean). The step
    is taken as N(N(M)) - N(M) instead, the same second-order term measured on the smoothed
    field: the plain step made white noise on the vertices 25% worse, this one 3-4%.

    Per face only sums are scattered: with T = x0 + x1 + x2 a corner's two neighbours add up to
    T - x_k, and with L = l0 + l1 + l2 (squared edge lengths) and l_opp the edge opposite the
    corner, |c_f - p_k|^2 = (2 (L - l_opp) - l_opp) / 9 and the neighbours' |p_j - p_k|^2 sum
    to L - l_opp. ``wsum`` is the vertices' sum of face areas (that of their mean, which for the
    vertices used here is over all their faces). Applied from the fourth ring inside a border
    (or a vertex that is not ``ok``) on, so that no one-sided mean enters."""
    x0 = x
    w = fd.area if fvalid.all() else np.where(fvalid, fd.area, 0.0)
    l2 = fd.edge2
    wl = w * (l2[0] + l2[1] + l2[2])
    # The rings to leave out come with the sums: NaN on the faces with a corner that is not ok
    # (and the invalid ones) marks their corners' sum_l, the first ring, whose means are
    # one-sided; put into x, it spreads one ring further with each neighbour mean.
    all_valid = fvalid.all()
    if not ok.all() or not all_valid:
        bad_face = _on_any_corner(~ok, ft)
        if not all_valid:
            bad_face |= ~fvalid
        wl[bad_face] = np.nan
    sum_l, sum_opp = np.zeros(n), np.zeros(n)
    for k in range(3):
        idx = ft[k]
        sum_l += np.bincount(idx, weights=wl, minlength=n)
        sum_opp += np.bincount(idx, weights=w * l2[(k + 1) % 3], minlength=n)
    tr_r = sum_l - sum_opp  # (times 2, as tr S below times 9, and both times wsum; > 0 with faces)
    with np.errstate(divide="ignore"):
        inv = 0.5 / wsum  # (inf where a vertex has no face of its own mean: NaN after it)

    def neighbour_mean(y):  # (sum of T over the faces / wsum - y) / 2
        wt = w * (y.take(ft[0]) + y.take(ft[1]) + y.take(ft[2]))
        acc = np.bincount(ft[0], weights=wt, minlength=n)
        acc += np.bincount(ft[1], weights=wt, minlength=n)
        acc += np.bincount(ft[2], weights=wt, minlength=n)
        return acc * inv - 0.5 * y

    with np.errstate(invalid="ignore", divide="ignore"):
        n1 = neighbour_mean(x + 0.0 * sum_l)  # (NaN from the first ring on)
        step = neighbour_mean(n1) - n1
        # alpha = tr S / tr R = (2 (sum_l - sum_opp) - sum_opp) / 9 / ((sum_l - sum_opp) / 2)
        alpha = (4.0 / 9.0) - (2.0 / 9.0) * (sum_opp / tr_r)
        return np.where(np.isfinite(step), x0 - alpha * step, x0)


def _touches(face_mask, ft, n):
    """Vertices that are a corner of at least one face in ``face_mask``."""
    hit = np.zeros(n, bool)
    if face_mask.any():
        hit[ft[:, face_mask].ravel()] = True
    return hit


def _given_normals(normals, shape):
    nrm = np.asarray(normals, dtype=np.float64)
    if nrm.shape != shape:
        raise MeshError(f"Normals must have the vertices' shape {shape}, got {nrm.shape}.")
    ln = np.linalg.norm(nrm, axis=1)
    valid = np.isfinite(ln) & (ln > 0)
    nrm = np.where(valid[:, None], nrm / np.where(valid, ln, 1.0)[:, None], 0.0)
    return np.ascontiguousarray(nrm.T), valid


def vertex_curvature(
    vertices,
    faces,
    normals=None,
    *,
    weighting="max",
    boundary="interior",
    radius: float = 0.0,
    second_order: bool = True,
):
    """Per-vertex mean and Gaussian curvature ``(H, K)`` from normal-ray triplets.

    ``vertices`` (n, 3) and ``faces`` (m, 3) are any real / integer arrays (float32 is fine: the
    work is float64 about a local origin). ``normals`` (n, 3), if given, are used as the normal
    rays (they need not be unit length); otherwise they are computed with ``weighting`` (see
    :func:`vertex_normals`; Max's weights are the default, see the README for the measurements).

    ``radius`` (scene units): the curvature at that scale. The normals are averaged over a
    geodesic neighbourhood of about that radius first (:func:`smooth_normals`), so scan noise
    and bumps narrower than the radius are flattened and wider shapes keep their curvature;
    0 (default) is the per-triangle estimate of the mesh as it is.

    Open borders: a vertex on a border has a one-sided normal, which biases every triangle that
    touches it. With ``boundary="interior"`` (default) a vertex averages only its triangles whose
    three corners are interior when it has any; border vertices, and vertices with no such
    triangle, take the mean of their neighbours' interior values. ``boundary="plain"`` keeps the
    plain area-weighted mean everywhere. (Normals fitted to a quadric of the two-ring at the
    border were tried and were worse on the Dini surface's rim; see the README.)

    ``second_order`` (default True): H at a vertex is the area-weighted mean of its faces' H
    less that mean's second-order smoothing bias, estimated from the neighbours' means
    (:func:`_second_order`), from the fourth ring inside a border on. K keeps the plain mean
    (the same correction made the catenoid's K worse). False gives the plain mean for H too.

    Returns a :class:`CurvatureResult` (unpacks as ``H, K``) with the mask ``valid``: vertices no
    face uses, vertices whose normal cancelled to zero and vertices with no usable triangle get
    H = K = 0 and ``valid = False``; no value is ever NaN. Raises :class:`MeshError` for an empty
    mesh or non-finite coordinates.
    """
    if boundary not in ("interior", "plain"):
        raise ValueError(f"Unknown boundary treatment {boundary!r}; use 'interior' or 'plain'.")
    radius = float(radius)
    if not np.isfinite(radius) or radius < 0:
        raise ValueError(f"The curvature radius must be 0 or positive, got {radius!r}.")
    v, vt, fd, _origin, dropped = _prepare(vertices, faces)
    n = v.shape[0]
    ft = fd.ft
    if ft.shape[1] == 0:
        raise MeshError("The mesh has no faces with area.")
    if normals is None:
        nt, nvalid = _normals(vt, fd, weighting)
    else:
        nt, nvalid = _given_normals(normals, v.shape)
    if radius > 0:
        nt, nvalid = _smooth(vt, fd, nt, nvalid, radius)

    on_border = _boundary_vertices(ft, n)
    m = ft.shape[1]
    fh, fk = np.empty(m), np.empty(m)
    _face_hk(vt, nt, ft, fh, fk)
    fvalid = np.isfinite(fh) & np.isfinite(fk)
    if not fvalid.all():
        fh[~fvalid] = 0.0
        fk[~fvalid] = 0.0
    if not nvalid.all():
        fvalid &= _on_all_corners(nvalid, ft)

    used = np.zeros(n, bool)
    used[ft.ravel()] = True
    (h, k), ok, wsum = _vertex_means(ft, fd.area, fvalid, [fh, fk], on_border, used, n, boundary)
    valid = ok & used & nvalid
    if second_order:
        h = _second_order(ft, fd, fvalid, h, valid & ~on_border, n, wsum)
    h = np.where(valid, h, 0.0)
    k = np.where(valid, k, 0.0)
    return CurvatureResult._lazy(
        h,
        k,
        ft,
        nt,
        valid=valid,
        boundary=on_border,
        face_H=fh,
        face_K=fk,
        face_valid=fvalid,
        dropped_faces=dropped,
        radius=radius,
    )


# --------------------------------------------------------------------------------------------
# Scale: normals averaged over a geodesic neighbourhood
# --------------------------------------------------------------------------------------------


def _edges_and_weights(vt, fd: _Faces):
    """Undirected edges (2, e) with cotangent weights clamped at 0 (a Laplacian that is
    positive semi-definite on any mesh), and the vertex areas (a third of each face's)."""
    ft, l2 = fd.ft, fd.edge2
    n = vt.shape[1]
    twice = 2.0 * fd.area
    # edge k runs k -> k+1; the corner opposite it is k+2, whose cosine side is
    # (l2[k+1] + l2[k+2] - l2[k]) / 2; cot = that / (2A)
    rows, cols, wts = [], [], []
    for k in range(3):
        dotp = 0.5 * (l2[(k + 1) % 3] + l2[(k + 2) % 3] - l2[k])
        rows.append(ft[k])
        cols.append(ft[(k + 1) % 3])
        wts.append(np.maximum(dotp / twice, 0.0) * 0.5)
    i, j, w = np.concatenate(rows), np.concatenate(cols), np.concatenate(wts)
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    key = lo * np.int64(n) + hi
    uniq, inv = np.unique(key, return_inverse=True)
    w = np.bincount(inv, weights=w, minlength=uniq.size)
    mass = np.zeros(n)
    for k in range(3):
        mass += np.bincount(ft[k], weights=fd.area / 3.0, minlength=n)
    return np.stack([uniq // n, uniq % n]), w, mass


def _smooth(vt, fd: _Faces, nt, nvalid, radius, tol=1e-3, max_iter=400):
    """:func:`smooth_normals` on the internal arrays; returns ``(nt, valid)``.

    The three components are solved together (one conjugate-gradient iteration updates all
    three, each with its own step); ``tol`` is the residual relative to the right-hand side in
    the preconditioned norm."""
    n = vt.shape[1]
    (ei, ej), w, mass = _edges_and_weights(vt, fd)
    wt = (0.5 * radius) ** 2 * w
    diag = mass + np.bincount(ei, weights=wt, minlength=n) + np.bincount(ej, weights=wt, minlength=n)
    inv_diag = np.divide(1.0, diag, out=np.zeros(n), where=diag > 0)

    def apply(x):  # (M + tau L) x per row, L the cotangent Laplacian (positive semi-definite)
        d = wt * (x.take(ei, axis=1) - x.take(ej, axis=1))
        y = mass * x
        for c in range(3):
            y[c] += np.bincount(ei, weights=d[c], minlength=n) - np.bincount(ej, weights=d[c], minlength=n)
        return y

    b = mass * np.where(nvalid, nt, 0.0)
    x = b * inv_diag
    r = b - apply(x)
    z = r * inv_diag
    p = z.copy()
    rz = np.einsum("ij,ij->i", r, z)
    stop = tol * tol * np.einsum("ij,ij->i", b, b * inv_diag)
    for _ in range(max_iter):
        if (rz <= stop).all():
            break
        ap = apply(p)
        pap = np.einsum("ij,ij->i", p, ap)
        alpha = np.divide(rz, pap, out=np.zeros(3), where=pap > 0)
        x += alpha[:, None] * p
        r -= alpha[:, None] * ap
        z = r * inv_diag
        rz_new = np.einsum("ij,ij->i", r, z)
        beta = np.divide(rz_new, rz, out=np.zeros(3), where=rz > 0)
        p = z + beta[:, None] * p
        rz = rz_new
    length = np.sqrt(x[0] ** 2 + x[1] ** 2 + x[2] ** 2)
    used = np.zeros(n, bool)
    used[fd.ft.ravel()] = True
    valid = used & (length > 1e-6)
    x *= np.divide(1.0, length, out=np.zeros(n), where=valid)
    return x, valid


def smooth_normals(vertices, faces, normals=None, radius: float = 0.0, *, weighting="max"):
    """Unit normals averaged over a geodesic neighbourhood of ``radius`` (scene units), and their
    validity mask.

    One implicit heat step on the mesh: (M + tau L) n = M n0, with M the vertex areas, L the
    cotangent Laplacian (weights clamped at 0) and tau = (radius / 2)^2, solved per component by
    conjugate gradients with a Jacobi preconditioner. The result is a weighted mean of the
    normals over the surface around each vertex that falls off over about ``radius / 2`` and
    follows the surface, so the two sides of a thin part (a wing, an ear) do not mix as they
    would in a Euclidean ball. Normals that average out to (nearly) zero are marked invalid.
    ``radius`` 0 returns the normals as they are.
    """
    v, vt, fd, _origin, _dropped = _prepare(vertices, faces)
    if normals is None:
        nt, nvalid = _normals(vt, fd, weighting)
    else:
        nt, nvalid = _given_normals(normals, v.shape)
    if radius > 0:
        nt, nvalid = _smooth(vt, fd, nt, nvalid, float(radius))
    return np.ascontiguousarray(nt.T), nvalid


# --------------------------------------------------------------------------------------------
# Principal curvatures and directions
# --------------------------------------------------------------------------------------------


def principal_curvatures(h, k):
    """``(k1, k2)`` with k1 >= k2 from H and K; H^2 - K slightly negative (an umbilic, rounding)
    counts as 0."""
    h = np.asarray(h, dtype=np.float64)
    d = np.sqrt(np.maximum(h * h - np.asarray(k, dtype=np.float64), 0.0))
    return h + d, h - d


def principal_directions(vertices, faces, result: CurvatureResult):
    """Unit principal directions ``(d1, d2)`` (n, 3) per vertex for a :func:`vertex_curvature`
    result: d1 is the direction of k1 (the larger principal curvature), d2 = n x d1 of k2.

    Each face's ray triplet gives the derivative J of its normal-ray field in the frame plane
    (dx -> dw, the 2x2 map whose trace and determinant are 2H and K, eq. 13); shifted onto the
    surface like H and K, symmetrised, lifted to a 3x3 tensor and averaged over the vertex's
    faces with area weights; the eigenvector of its restriction to the vertex's tangent plane
    with the larger eigenvalue is d1. Umbilics (k1 = k2) get an arbitrary tangent direction;
    invalid vertices get zeros.
    """
    v, vt, fd, _origin, _dropped = _prepare(vertices, faces)
    n = v.shape[0]
    nt = np.ascontiguousarray(np.asarray(result.normals, dtype=np.float64).T)
    ft = fd.ft
    m = ft.shape[1]
    tens = np.zeros((6, m))  # xx, yy, zz, xy, xz, yz
    with np.errstate(divide="ignore", invalid="ignore"):
        for sl in _chunks(m):
            d, dw1, dw2, dx1, dx2 = _in_plane(vt, nt, ft, sl)
            dd = _dot(d, d)
            ln = np.sqrt(dd)
            # orthonormal in-plane basis b1 along dx1, b2 = d^ x b1
            l1 = np.sqrt(_dot(dx1, dx1))
            b1 = _scale(dx1, 1.0 / l1)
            b2 = _scale(_cross(d, b1), 1.0 / ln)
            # 2D coordinates: G = [dx1 dx2], W = [dw1 dw2] (dw = |D| dw^)
            g11, g12, g22 = l1, _dot(dx2, b1), _dot(dx2, b2)
            w11, w12 = ln * _dot(dw1, b1), ln * _dot(dw2, b1)
            w21, w22 = ln * _dot(dw1, b2), ln * _dot(dw2, b2)
            # J = W G^-1, G upper triangular [[g11, g12], [0, g22]]
            j11 = w11 / g11
            j21 = w21 / g11
            j12 = (w12 - j11 * g12) / g22
            j22 = (w22 - j21 * g12) / g22
            # onto the surface: J (I + s J)^-1, s the shift of _face_hk in unit-frame terms
            pairs = 2.0 * (_dot(dx1, dw1) + _dot(dx2, dw2)) - (_dot(dx1, dw2) + _dot(dx2, dw1))
            s = ln * pairs * (1.0 / 18.0)
            a11, a12, a21, a22 = 1.0 + s * j11, s * j12, s * j21, 1.0 + s * j22
            det = a11 * a22 - a12 * a21
            i11, i12, i21, i22 = a22 / det, -a12 / det, -a21 / det, a11 / det
            t11 = j11 * i11 + j12 * i21
            t12 = j11 * i12 + j12 * i22
            t21 = j21 * i11 + j22 * i21
            t22 = j21 * i12 + j22 * i22
            sym = 0.5 * (t12 + t21)
            # S = t11 b1 b1' + sym (b1 b2' + b2 b1') + t22 b2 b2'
            for row, (i, j) in enumerate(((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))):
                tens[row, sl] = (
                    t11 * b1[i] * b1[j] + sym * (b1[i] * b2[j] + b2[i] * b1[j]) + t22 * b2[i] * b2[j]
                )
    fvalid = np.isfinite(tens).all(axis=0) & np.asarray(result.face_valid)
    tens[:, ~fvalid] = 0.0
    on_border = np.asarray(result.boundary)
    used = np.zeros(n, bool)
    used[ft.ravel()] = True
    means, ok, _ = _vertex_means(ft, fd.area, fvalid, list(tens), on_border, used, n, "interior")
    sxx, syy, szz, sxy, sxz, syz = means
    nrm = nt.T
    # tangent basis at each vertex
    helper = np.where(np.abs(nrm[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(nrm, helper)
    t1 /= np.maximum(np.linalg.norm(t1, axis=1, keepdims=True), 1e-300)
    t2 = np.cross(nrm, t1)

    def quad(a, b):
        return (
            sxx * a[:, 0] * b[:, 0]
            + syy * a[:, 1] * b[:, 1]
            + szz * a[:, 2] * b[:, 2]
            + sxy * (a[:, 0] * b[:, 1] + a[:, 1] * b[:, 0])
            + sxz * (a[:, 0] * b[:, 2] + a[:, 2] * b[:, 0])
            + syz * (a[:, 1] * b[:, 2] + a[:, 2] * b[:, 1])
        )

    e, f, g = quad(t1, t1), quad(t1, t2), quad(t2, t2)
    theta = 0.5 * np.arctan2(2.0 * f, e - g)  # the eigenvector of the larger eigenvalue
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    d1 = c * t1 + s * t2
    d2 = np.cross(nrm, d1)
    good = ok & np.asarray(result.valid)
    d1[~good] = 0.0
    d2[~good] = 0.0
    return d1, d2

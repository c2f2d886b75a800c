"""A bounding-volume hierarchy of triangles laid out for a shader, and the same ray cast in numpy.

The tree is implicit: triangles are sorted along a Morton curve of their centroids and cut into
leaves of ``leaf_size``; the leaves, padded to a power of two, are the bottom row of a complete
binary tree stored as a heap (node i has children 2i + 1 and 2i + 2, the leaves are nodes
``first_leaf`` .. ``2 first_leaf``). No child pointers, so the shader's traversal is index
arithmetic and a small stack; a build is one sort and a few reductions (about 60 ms for the
200k-triangle dragon). The split is by count along the curve, not by surface area: traversal
visits more nodes than an SAH tree would, but the rays of a selected-to-active bake are short
(bounded by the ray distance), which keeps them cheap.

:func:`ray_cast` is the numpy reference of the shader's traversal (nearest hit, two-sided,
``0 <= t <= t_max``), used by the tests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["TriangleBVH", "build_bvh", "ray_cast", "brute_force_ray_cast"]


@dataclass
class TriangleBVH:
    """``node_min``/``node_max`` (2 * first_leaf - 1, 3) boxes (empty boxes have min > max);
    ``triangles`` (first_leaf * leaf_size,) indices into the input faces in leaf order, -1 for
    padding; ``origin`` the point positions were taken relative to (float32 in the shader)."""

    node_min: np.ndarray
    node_max: np.ndarray
    triangles: np.ndarray
    leaf_size: int
    first_leaf: int
    origin: np.ndarray

    @property
    def levels(self) -> int:
        return int(np.log2(self.first_leaf)) + 1


def _spread_bits(x):
    """10-bit integers with two zero bits between their bits (for 30-bit Morton codes)."""
    x = x.astype(np.uint64) & np.uint64(0x3FF)
    x = (x | (x << np.uint64(16))) & np.uint64(0x030000FF)
    x = (x | (x << np.uint64(8))) & np.uint64(0x0300F00F)
    x = (x | (x << np.uint64(4))) & np.uint64(0x030C30C3)
    x = (x | (x << np.uint64(2))) & np.uint64(0x09249249)
    return x


def build_bvh(vertices, faces, leaf_size: int = 4, origin=None) -> TriangleBVH:
    """The implicit tree over ``faces`` (m, 3) of ``vertices`` (n, 3); boxes are relative to
    ``origin`` (default: the vertices' bounding-box centre) and padded by a float32 rounding
    margin so that the shader's float32 box test never misses a hit the triangle test finds."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if f.shape[0] == 0:
        raise ValueError("the mesh has no faces to cast rays against")
    if origin is None:
        origin = 0.5 * (v.min(axis=0) + v.max(axis=0))
    origin = np.asarray(origin, dtype=np.float64)
    p = v[f] - origin  # (m, 3, 3)
    lo, hi = p.min(axis=1), p.max(axis=1)
    c = 0.5 * (lo + hi)
    cmin, cmax = c.min(axis=0), c.max(axis=0)
    q = np.clip(((c - cmin) / np.maximum(cmax - cmin, 1e-30) * 1023.0).astype(np.int64), 0, 1023)
    code = (
        (_spread_bits(q[:, 0]) << np.uint64(2))
        | (_spread_bits(q[:, 1]) << np.uint64(1))
        | _spread_bits(q[:, 2])
    )
    order = np.argsort(code, kind="stable")
    m = f.shape[0]
    leaves = max(1, -(-m // leaf_size))
    first_leaf = 1 << int(np.ceil(np.log2(leaves)))
    slots = first_leaf * leaf_size
    tri = np.full(slots, -1, dtype=np.int64)
    tri[:m] = order
    # leaf boxes: reduce each leaf's triangles (padding slots get an empty box)
    big = np.finfo(np.float64).max
    tlo = np.full((slots, 3), big)
    thi = np.full((slots, 3), -big)
    tlo[:m], thi[:m] = lo[order], hi[order]
    lmin = tlo.reshape(first_leaf, leaf_size, 3).min(axis=1)
    lmax = thi.reshape(first_leaf, leaf_size, 3).max(axis=1)
    # float32 rounding of the positions and of the shader's slab test: pad by a few ulps of the
    # extent (a box can only grow)
    pad = 4.0 * np.finfo(np.float32).eps * max(float(np.abs(p).max()), 1e-30)
    filled = lmin[:, 0] <= lmax[:, 0]
    lmin[filled] -= pad
    lmax[filled] += pad
    node_min = np.empty((2 * first_leaf - 1, 3))
    node_max = np.empty((2 * first_leaf - 1, 3))
    node_min[first_leaf - 1 :] = lmin
    node_max[first_leaf - 1 :] = lmax
    start = first_leaf - 1
    while start > 0:
        parent = (start - 1) // 2
        count = start - parent  # nodes on the parent level
        kids_min = node_min[start : start + 2 * count].reshape(count, 2, 3)
        kids_max = node_max[start : start + 2 * count].reshape(count, 2, 3)
        node_min[parent:start] = kids_min.min(axis=1)
        node_max[parent:start] = kids_max.max(axis=1)
        start = parent
    return TriangleBVH(node_min, node_max, tri, int(leaf_size), int(first_leaf), origin)


def _intersect(o, d, p0, p1, p2):
    """Möller-Trumbore, two-sided: ``(t, u, v)`` with t = inf where there is no hit."""
    e1, e2 = p1 - p0, p2 - p0
    pv = np.cross(d, e2)
    det = np.einsum("...i,...i", e1, pv)
    ok = np.abs(det) > 1e-30
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tv = o - p0
    u = np.einsum("...i,...i", tv, pv) * inv
    qv = np.cross(tv, e1)
    v = np.einsum("...i,...i", d, qv) * inv
    t = np.einsum("...i,...i", e2, qv) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1)
    return np.where(hit, t, np.inf), u, v


def brute_force_ray_cast(vertices, faces, origins, directions, t_max):
    """Nearest hit of every ray against every triangle (small meshes only): ``(face, t, u, v)``
    with face = -1 where nothing lies in ``0 <= t <= t_max``."""
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    o = np.asarray(origins, float)[:, None]
    d = np.asarray(directions, float)[:, None]
    p = v[f]
    t, u, w = _intersect(o, d, p[None, :, 0], p[None, :, 1], p[None, :, 2])
    t = np.where((t >= 0) & (t <= np.asarray(t_max, float).reshape(-1, 1)), t, np.inf)
    best = np.argmin(t, axis=1)
    rows = np.arange(len(o))
    tb = t[rows, best]
    face = np.where(np.isfinite(tb), best, -1)
    return face, tb, u[rows, best], w[rows, best]


def ray_cast(bvh: TriangleBVH, vertices, faces, origins, directions, t_max):
    """The shader's traversal in numpy, one ray at a time (a reference for tests, not fast):
    ``(face, t, u, v)`` as :func:`brute_force_ray_cast`. Positions are world space."""
    v = np.asarray(vertices, float) - bvh.origin
    f = np.asarray(faces, np.int64)
    origins = np.asarray(origins, float) - bvh.origin
    directions = np.asarray(directions, float)
    t_max = np.broadcast_to(np.asarray(t_max, float), (len(origins),))
    out = (
        np.full(len(origins), -1),
        np.full(len(origins), np.inf),
        np.zeros(len(origins)),
        np.zeros(len(origins)),
    )
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        for r in range(len(origins)):
            _cast_one(bvh, v, f, origins[r], directions[r], t_max[r], out, r)
    return out


def _cast_one(bvh, v, f, o, d, t_max, out, r):
    """One ray of :func:`ray_cast`, written into row ``r`` of ``out``."""
    inv = 1.0 / d
    best, bf, bu, bv = t_max, -1, 0.0, 0.0
    stack = [0]
    while stack:
        node = stack.pop()
        t0 = (bvh.node_min[node] - o) * inv
        t1 = (bvh.node_max[node] - o) * inv
        near = np.nanmax(np.minimum(t0, t1))
        far = np.nanmin(np.maximum(t0, t1))
        if not (near <= far and far >= 0 and near <= best):
            continue
        if node >= bvh.first_leaf - 1:
            leaf = node - (bvh.first_leaf - 1)
            for tri in bvh.triangles[leaf * bvh.leaf_size : (leaf + 1) * bvh.leaf_size]:
                if tri < 0:
                    break
                p = v[f[tri]]
                t, u, w = _intersect(o, d, p[0], p[1], p[2])
                if 0 <= t <= best and (bf < 0 or t < best):
                    best, bf, bu, bv = float(t), int(tri), float(u), float(w)
        else:
            stack += [2 * node + 2, 2 * node + 1]
    if bf >= 0:
        out[0][r], out[1][r], out[2][r], out[3][r] = bf, best, bu, bv

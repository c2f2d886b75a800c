"""The two classical discrete curvature baselines (Meyer, Desbrun, Schroeder, Barr 2003).

* :func:`cotan_mean_curvature`: the cotangent Laplacian (the mean-curvature normal
  K(x_i) = 1/(2 A_i) sum_j (cot a_ij + cot b_ij) (x_i - x_j) = 2 H n) divided by the mixed Voronoi
  area; H = |K(x_i)| / 2, signed by the vertex normal so a sphere with outward normals gives +1/R.
* :func:`angle_defect_gaussian_curvature`: K = (2 pi - sum of corner angles) / A_mixed. On boundary
  vertices the defect is taken against pi instead of 2 pi (the flat half-disk), which is the usual
  convention; it is a rough value there, and the benchmark leaves boundary vertices out of the
  error statistics. Gauss-Bonnet holds exactly on closed meshes: sum K A_mixed = 2 pi chi.

Everything is vectorised numpy (``np.bincount`` scatters), float64. Degenerate faces (zero area up
to rounding) are skipped: they contribute no angle, no cotangent weight and no area. Vertices with
no area (unreferenced, or only degenerate faces) get 0; :func:`mixed_voronoi_area` tells them apart.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "mixed_voronoi_area",
    "cotan_mean_curvature",
    "angle_defect_gaussian_curvature",
    "boundary_vertex_mask",
    "area_weighted_vertex_normals",
]

_DEGENERATE = 1e-12  # 2A <= this * (sum of squared edge lengths) counts as a degenerate face


class _FaceData:
    """Per-face edge vectors, squared lengths, corner dot products and doubled areas."""

    __slots__ = ("F", "n", "e", "l", "d", "dbl", "ok", "cross")

    def __init__(self, vertices, faces):
        V = np.asarray(vertices, dtype=np.float64)
        F = np.asarray(faces)
        if F.ndim != 2 or F.shape[1] != 3:
            raise ValueError(f"faces must be (m, 3), got {F.shape}")
        if V.ndim != 2 or V.shape[1] != 3:
            raise ValueError(f"vertices must be (n, 3), got {V.shape}")
        if F.size and (F.min() < 0 or F.max() >= V.shape[0]):
            raise ValueError("faces index vertices that do not exist")
        self.n = V.shape[0]
        self.F = F
        # Structure of arrays: P[c, k] is coordinate c of corner k, contiguous over faces.
        P = np.take(np.ascontiguousarray(V.T), np.ascontiguousarray(F.T), axis=1)
        e0 = P[:, 2] - P[:, 1]  # opposite corner 0
        e1 = P[:, 0] - P[:, 2]  # opposite corner 1
        e2 = P[:, 1] - P[:, 0]  # opposite corner 2
        self.e = (e0, e1, e2)
        l0 = e0[0] * e0[0] + e0[1] * e0[1] + e0[2] * e0[2]
        l1 = e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2]
        l2 = e2[0] * e2[0] + e2[1] * e2[1] + e2[2] * e2[2]
        self.l = (l0, l1, l2)
        # corner dot products by the law of cosines: d_i = (l_j + l_k - l_i) / 2
        self.d = (0.5 * (l1 + l2 - l0), 0.5 * (l2 + l0 - l1), 0.5 * (l0 + l1 - l2))
        # (p1 - p0) x (p2 - p0) = e2 x (-e1) = e1 x e2
        cx = e1[1] * e2[2] - e1[2] * e2[1]
        cy = e1[2] * e2[0] - e1[0] * e2[2]
        cz = e1[0] * e2[1] - e1[1] * e2[0]
        self.cross = (cx, cy, cz)
        self.dbl = np.sqrt(cx * cx + cy * cy + cz * cz)  # twice the area
        if not np.all(np.isfinite(self.dbl)):
            raise ValueError("vertices contain NaN or infinite coordinates")
        self.ok = self.dbl > _DEGENERATE * (l0 + l1 + l2)

    def scatter(self, w0, w1, w2):
        """Sum per-corner weights (each (m,)) onto vertices."""
        w = np.stack([w0, w1, w2], axis=1)
        return np.bincount(self.F.ravel(), weights=w.ravel(), minlength=self.n)

    def mixed_area(self):
        d0, d1, d2 = self.d
        l0, l1, l2 = self.l
        dbl = np.where(self.ok, self.dbl, 1.0)
        A = np.where(self.ok, 0.5 * self.dbl, 0.0)
        # Voronoi part for non-obtuse triangles: (|PR|^2 cot Q + |PQ|^2 cot R) / 8, cot = d / 2A
        inv = 1.0 / (8.0 * dbl)
        a0 = (l1 * d1 + l2 * d2) * inv
        a1 = (l2 * d2 + l0 * d0) * inv
        a2 = (l0 * d0 + l1 * d1) * inv
        obt0, obt1, obt2 = d0 < 0, d1 < 0, d2 < 0
        obtuse = obt0 | obt1 | obt2
        half, quarter = 0.5 * A, 0.25 * A
        a0 = np.where(obtuse, np.where(obt0, half, quarter), a0)
        a1 = np.where(obtuse, np.where(obt1, half, quarter), a1)
        a2 = np.where(obtuse, np.where(obt2, half, quarter), a2)
        ok = self.ok
        return self.scatter(np.where(ok, a0, 0.0), np.where(ok, a1, 0.0), np.where(ok, a2, 0.0))


def mixed_voronoi_area(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Per-vertex mixed Voronoi area of Meyer et al. (2003); sums to the total surface area."""
    return _FaceData(vertices, faces).mixed_area()


def boundary_vertex_mask(faces: np.ndarray, n_vertices: int, *, exact: bool = False) -> np.ndarray:
    """Vertices on an edge used by exactly one face (holes and open borders).

    ``exact=True`` counts edge uses (a sort of all edges). The default is a faster equivalent for
    consistently wound meshes: around an interior vertex the edges opposite it, as wound, form a
    closed loop, so the sum of ``h(end) - h(start)`` over them is zero for any integer labels h;
    at a boundary vertex it is ``h(last) - h(first)``, nonzero unless two random 30-bit labels
    collide. The sums are integers below 2**53, exact in float64. Where winding is inconsistent or
    edges are non-manifold the loop need not close, and such vertices are reported too.
    """
    F = np.asarray(faces)
    if exact:
        e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
        e.sort(axis=1)
        key = e[:, 0].astype(np.int64) * n_vertices + e[:, 1]
        uniq, counts = np.unique(key, return_counts=True)
        once = uniq[counts == 1]
        mask = np.zeros(n_vertices, dtype=bool)
        mask[once // n_vertices] = True
        mask[once % n_vertices] = True
        return mask
    rng = np.random.default_rng(0x5EED)
    mask = np.zeros(n_vertices, dtype=bool)
    idx = F.ravel()
    FT = np.ascontiguousarray(F.T)
    for _ in range(2):
        h = rng.integers(0, 1 << 30, n_vertices).astype(np.float64)
        h0, h1, h2 = np.take(h, FT)
        # corner 0 sees edge 1 -> 2, corner 1 sees 2 -> 0, corner 2 sees 0 -> 1
        w = np.stack([h2 - h1, h0 - h2, h1 - h0], axis=1)
        mask |= np.bincount(idx, weights=w.ravel(), minlength=n_vertices) != 0
    return mask


def area_weighted_vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit vertex normals from the sum of incident face cross products (zero where they cancel)."""
    fd = _FaceData(vertices, faces)
    return _vertex_normals(fd)


def _vertex_normals(fd: _FaceData) -> np.ndarray:
    idx = fd.F.ravel()
    out = np.empty((fd.n, 3))
    for k, c in enumerate(fd.cross):
        out[:, k] = np.bincount(idx, weights=np.repeat(c, 3), minlength=fd.n)
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    return np.divide(out, norm, out=np.zeros_like(out), where=norm > 0)


def cotan_mean_curvature(
    vertices: np.ndarray,
    faces: np.ndarray,
    normals: np.ndarray | None = None,
    *,
    project: bool = False,
) -> np.ndarray:
    """Mean curvature per vertex from the cotangent Laplacian over the mixed Voronoi area.

    H = |K(x_i)| / 2 with the sign of K(x_i) . n_i (``normals``, or area-weighted vertex normals
    when None); ``project=True`` returns K(x_i) . n_i / 2 instead. Boundary vertices get the
    one-sided value (biased; mask them with :func:`boundary_vertex_mask`).
    """
    fd = _FaceData(vertices, faces)
    ok = fd.ok
    dbl = np.where(ok, fd.dbl, 1.0)
    w0, w1, w2 = (np.where(ok, d / dbl, 0.0) for d in fd.d)  # cotangents of the corners
    e0, e1, e2 = fd.e
    idx = fd.F.ravel()
    vec = np.empty((fd.n, 3))
    for k in range(3):
        # vertex 0: w1 e1 - w2 e2, vertex 1: w2 e2 - w0 e0, vertex 2: w0 e0 - w1 e1
        t0 = w0 * e0[k]
        t1 = w1 * e1[k]
        t2 = w2 * e2[k]
        c = np.stack([t1 - t2, t2 - t0, t0 - t1], axis=1)
        vec[:, k] = np.bincount(idx, weights=c.ravel(), minlength=fd.n)
    area = fd.mixed_area()
    n = _vertex_normals(fd) if normals is None else np.asarray(normals, dtype=np.float64)
    s = np.einsum("ij,ij->i", vec, n)
    if project:
        num = s
    else:
        num = np.sqrt(np.einsum("ij,ij->i", vec, vec))
        num = np.where(s < 0, -num, num)
    return np.divide(num, 4.0 * area, out=np.zeros(fd.n), where=area > 0)


def angle_defect_gaussian_curvature(
    vertices: np.ndarray, faces: np.ndarray, *, boundary: np.ndarray | None = None
) -> np.ndarray:
    """Gaussian curvature per vertex: angle defect over the mixed Voronoi area.

    Interior vertices: (2 pi - sum theta) / A; boundary vertices (``boundary`` mask, computed from
    the faces when None): (pi - sum theta) / A.
    """
    fd = _FaceData(vertices, faces)
    ok = fd.ok
    th = [np.where(ok, np.arctan2(fd.dbl, d), 0.0) for d in fd.d]
    theta = fd.scatter(*th)
    area = fd.mixed_area()
    if boundary is None:
        boundary = boundary_vertex_mask(fd.F, fd.n)
    full = np.where(boundary, np.pi, 2.0 * np.pi)
    return np.divide(full - theta, area, out=np.zeros(fd.n), where=area > 0)

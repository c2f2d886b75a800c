"""Exact ray-triangle-mesh intersection for the CPU bake, float64 results.

Embree (the ``embreex`` package) finds the hit triangle in float32; the hit is then recomputed
in float64 on that triangle (Moeller-Trumbore), so positions and barycentrics are float64 exact
up to the choice of triangle at an edge, where the smooth normal is continuous anyway. Without
embreex a chunked numpy Moeller-Trumbore over all triangles does the same (small meshes only).

Shading follows Cycles: flat triangles, the smooth normal interpolated barycentrically from the
vertex normals and normalised.
"""

from __future__ import annotations

import ctypes
import os
from pathlib import Path

import numpy as np

__all__ = ["MeshTracer", "vertex_normals", "face_components", "have_embree", "bounds"]

try:  # pragma: no cover - depends on the environment
    from embreex import rtcore_scene as _rtcs
    from embreex.mesh_construction import TriangleMesh as _EmbreeMesh
except Exception:  # noqa: BLE001
    _rtcs = None


#: meshes of at most this many faces keep a per-face table for the hits (bigger ones gather)
FACE_TABLE = 1 << 18
#: hand Embree the mesh's buffers with two array copies (:func:`_attach_triangles`) instead of
#: embreex's ``TriangleMesh``, which reads every vertex and index through Python (0.37 s of a
#: 1M-triangle glass's bake); the same buffers, so the same BVH and hits. False: TriangleMesh
FAST_MESH = True
#: a mesh that will see fewer rays than it has triangles gets Embree's low build quality (see
#: :class:`MeshTracer`); False: always the default (medium) quality
QUICK_BUILD = True


def have_embree() -> bool:
    return _rtcs is not None


_LIB = []  #: [the ctypes handle of the Embree that embreex loaded, or None], once looked up


def _embree_lib():
    """The Embree library embreex's modules are linked to, through ctypes; None where it cannot
    be had for certain (no embreex; a platform without ``RTLD_NOLOAD``, such as Windows; no
    bundled library in the wheel's folders). ``RTLD_NOLOAD`` opens only a library that is
    already loaded, so this is never a second copy of Embree."""
    if not _LIB:
        _LIB.append(None)
        if _rtcs is not None and hasattr(os, "RTLD_NOLOAD"):
            pkg = Path(_rtcs.__file__).parent
            for folder in (pkg.parent / "embreex.libs", pkg / ".dylibs", pkg):
                for path in sorted(folder.glob("*embree4*")) if folder.is_dir() else ():
                    try:
                        lib = ctypes.CDLL(str(path), mode=os.RTLD_NOLOAD | os.RTLD_LAZY)
                    except OSError:
                        continue
                    _LIB[0] = _declare(lib)
                    break
                if _LIB[0] is not None:
                    break
    return _LIB[0]


def _declare(lib):
    p, u, i, z = ctypes.c_void_p, ctypes.c_uint, ctypes.c_int, ctypes.c_size_t
    for name, res, args in (
        ("rtcGetSceneDevice", p, [p]),
        ("rtcReleaseDevice", None, [p]),
        ("rtcNewGeometry", p, [p, i]),
        ("rtcSetGeometryBuildQuality", None, [p, i]),
        ("rtcSetSceneBuildQuality", None, [p, i]),
        ("rtcSetNewGeometryBuffer", p, [p, i, u, i, z, z]),
        ("rtcCommitGeometry", None, [p]),
        ("rtcAttachGeometry", u, [p, p]),
        ("rtcReleaseGeometry", None, [p]),
    ):
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = res, args
    return lib


def _scene_handle(scene):
    """The ``RTCScene`` inside an embreex ``EmbreeScene``: its first C field after the object
    header (``scene_i``, then ``is_committed``, then the device, as embreex declares them). The
    layout is checked first: the object's size is that of those fields, and its public
    ``is_committed`` reads back at the offset they give it. None where it is not so."""
    head, word = object.__basicsize__, ctypes.sizeof(ctypes.c_void_p)
    if type(scene).__basicsize__ != head + 3 * word:
        return None
    at = id(scene)  # CPython: the object's address
    committed = scene.is_committed
    try:
        for probe in (0x2A5A17, 0):
            scene.is_committed = probe
            if ctypes.c_int.from_address(at + head + word).value != probe:
                return None
    finally:
        scene.is_committed = committed
    return ctypes.c_void_p.from_address(at + head).value or None


def _attach_triangles(scene, v32, f32, quick: bool = False) -> bool:
    """Add the triangle mesh (float32 vertices, int32 faces) to an uncommitted embreex scene as
    embreex's ``TriangleMesh`` does (a FLOAT3 vertex buffer of stride 16, a UINT3 index buffer,
    the geometry committed and attached), the buffers filled by numpy; ``quick``: Embree's low
    build quality (a Morton-code BVH: built about 3x faster, traced about 1.4x slower). False
    where this cannot be done (then nothing was added)."""
    lib = _embree_lib()
    handle = _scene_handle(scene) if lib is not None else None
    nv, nt = v32.shape[0], f32.shape[0]
    if handle is None or nv == 0 or nt == 0:
        return False
    device = lib.rtcGetSceneDevice(handle)  # (a reference, released at once)
    geom = lib.rtcNewGeometry(device, 0)  # RTC_GEOMETRY_TYPE_TRIANGLE
    lib.rtcReleaseDevice(device)
    if not geom:
        return False
    vb = lib.rtcSetNewGeometryBuffer(geom, 1, 0, 0x9003, 16, nv)  # VERTEX, slot 0, FLOAT3
    ib = lib.rtcSetNewGeometryBuffer(geom, 0, 0, 0x5003, 12, nt)  # INDEX, slot 0, UINT3
    if not vb or not ib:
        lib.rtcReleaseGeometry(geom)
        return False
    vert = np.zeros((nv, 4), np.float32)
    vert[:, :3] = v32
    tri = np.ascontiguousarray(f32, dtype=np.uint32)
    ctypes.memmove(vb, vert.ctypes.data, vert.nbytes)
    ctypes.memmove(ib, tri.ctypes.data, tri.nbytes)
    if quick:  # RTC_BUILD_QUALITY_LOW for the scene and the mesh (the mesh's alone: no faster)
        lib.rtcSetSceneBuildQuality(handle, 0)
        lib.rtcSetGeometryBuildQuality(geom, 0)
    lib.rtcCommitGeometry(geom)
    lib.rtcAttachGeometry(handle, geom)
    lib.rtcReleaseGeometry(geom)  # the scene holds it
    return True


def vertex_normals(vertices, faces) -> np.ndarray:
    """Angle-weighted vertex normals (unit; zero-area faces add nothing)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    p = v[f]
    fn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    ln = np.linalg.norm(fn, axis=1, keepdims=True)
    fn = np.where(ln > 0, fn / np.where(ln > 0, ln, 1), 0)
    out = np.zeros_like(v)
    for k in range(3):
        e1 = p[:, (k + 1) % 3] - p[:, k]
        e2 = p[:, (k + 2) % 3] - p[:, k]
        c = np.sum(e1 * e2, axis=1) / np.maximum(
            np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1), 1e-300
        )
        ang = np.arccos(np.clip(c, -1, 1))
        np.add.at(out, f[:, k], fn * ang[:, None])
    ln = np.linalg.norm(out, axis=1, keepdims=True)
    return np.where(ln > 0, out / np.where(ln > 0, ln, 1), 0)


def face_components(faces, same=None) -> np.ndarray:
    """Label faces by connected component through shared edges (vertex index pairs).

    ``same(f1, f2, edge)`` may veto an adjacency (vectorised: arrays of face ids and the edge's
    two vertex ids, returns a boolean mask), e.g. for UV seams. Labels are 0..k-1.
    Without ``same`` the faces are joined through shared vertices (the smoothing patches of a
    glass: a sharp edge in Blender splits the vertices), found by a union-find in whole-array
    steps (:func:`_vertex_components`).
    """
    if same is None:
        return _vertex_components(faces)
    f = np.asarray(faces, dtype=np.int64)
    m = f.shape[0]
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    owner = np.tile(np.arange(m), 3)
    key = np.sort(e, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    ks = key[order]
    dup = np.all(ks[1:] == ks[:-1], axis=1)
    fa = owner[order][:-1][dup]
    fb = owner[order][1:][dup]
    if same is not None and fa.size:
        ok = same(fa, fb, ks[:-1][dup])
        fa, fb = fa[ok], fb[ok]
    parent = np.arange(m)
    while True:
        pa, pb = parent[fa], parent[fb]
        lo = np.minimum(pa, pb)
        new = parent.copy()
        np.minimum.at(new, pa, lo)
        np.minimum.at(new, pb, lo)
        new = _flatten(new)
        if np.array_equal(new, parent):
            break
        parent = new
    _, labels = np.unique(parent, return_inverse=True)
    return labels


def _flatten(parent):
    """Pointer jumping: a union-find forest whose every node points straight at its root."""
    while True:
        pp = parent[parent]
        if np.array_equal(pp, parent):
            return parent
        parent = pp


def _vertex_components(faces) -> np.ndarray:
    """Faces labelled by connected component through shared vertices, 0..k-1 in order of each
    component's first face.

    A union-find over the vertices in whole-array steps: each round hooks the roots of a face's
    three corners onto the smallest of them, then pointer jumping flattens the trees (every
    vertex points at its root); a face whose corners share a root stays so and drops out. The
    roots only merge and fall, so the rounds end; a mesh takes a handful of them.
    """
    f = np.asarray(faces, dtype=np.int64)
    m = f.shape[0]
    if m == 0:
        return np.zeros(0, np.int64)
    parent = np.arange(int(f.max()) + 1)
    a, b, c = f[:, 0], f[:, 1], f[:, 2]
    while a.size:
        ra, rb, rc = parent[a], parent[b], parent[c]
        lo = np.minimum(np.minimum(ra, rb), rc)
        live = (ra != lo) | (rb != lo) | (rc != lo)
        if not live.all():
            a, b, c, ra, rb, rc, lo = (x[live] for x in (a, b, c, ra, rb, rc, lo))
            if not a.size:
                break
        for r in (ra, rb, rc):  # roots hooked onto smaller roots: no cycles
            np.minimum.at(parent, r, lo)
        parent = _flatten(parent)
    root = parent[f[:, 0]]
    first = np.full(parent.size, m)
    np.minimum.at(first, root, np.arange(m))  # each component's first face, at its root
    first = first[root]
    return (np.cumsum(first == np.arange(m)) - 1)[first]


def bounds(v):
    """Per-axis minimum and maximum of points ``v`` (n, 3): ``v.min(axis=0)``, ``v.max(axis=0)``,
    one column at a time (numpy reduces an (n, 3) array over its rows some 30 times slower: 37 ms
    against 1 ms for the half million vertices of a 1M-triangle mesh)."""
    return np.array([v[:, k].min() for k in range(3)]), np.array([v[:, k].max() for k in range(3)])


def _row_norm(x):
    """Row-wise length of an (n, 3) array: ``np.linalg.norm(x, axis=1)``'s numbers (it adds the
    squares in the order (x + y) + z), a column at a time."""
    return np.sqrt(x[:, 0] * x[:, 0] + x[:, 1] * x[:, 1] + x[:, 2] * x[:, 2])


def _cross(a, b):
    """Row-wise cross product of (n, 3) arrays, written column by column into one array (the
    same numbers as ``np.cross``, several times faster at these shapes)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    np.subtract(a1 * b2, a2 * b1, out=out[:, 0])
    np.subtract(a2 * b0, a0 * b2, out=out[:, 1])
    np.subtract(a0 * b1, a1 * b0, out=out[:, 2])
    return out


def _dot(a, b):
    """Row-wise dot product of (n, 3) arrays: ``einsum('ij,ij->i')``'s numbers (it adds the
    products in the order (x + z) + y), in three products and two sums instead."""
    return (a[:, 0] * b[:, 0] + a[:, 2] * b[:, 2]) + a[:, 1] * b[:, 1]


class MeshTracer:
    """Closest-hit queries against one triangle mesh (several glasses merged are fine)."""

    def __init__(self, vertices, faces, normals=None, use_embree: bool | None = None, queries=None):
        """``queries``: about how many rays will be traced against the mesh, where known; a mesh
        of more triangles than that gets Embree's quick build (:data:`QUICK_BUILD`), whose build
        saves about as much per triangle (0.3 us) as its BVH costs more per ray (0.2 us). Its
        hits are Embree's robust ones on the same triangles (a BVH of another shape could only
        break a tie at an edge otherwise: the bench scenes' images are bitwise the same)."""
        self.v = np.asarray(vertices, dtype=np.float64)
        self.f = np.asarray(faces, dtype=np.int64)
        self.n = vertex_normals(self.v, self.f) if normals is None else np.asarray(normals, np.float64)
        # a table of every face's corner, edges and normal where the mesh is small; on a big mesh
        # they are gathered per hit instead, so that its cost is Embree's build, not numpy work
        # per triangle (the same numbers either way)
        self._face = np.stack(self._edges(), axis=1) if self.f.shape[0] <= FACE_TABLE else None
        self._fn = self.n[self.f] if self._face is not None else None  # (m, 3, 3) corner normals
        lo, hi = bounds(self.v)
        self.scale = float(np.linalg.norm(hi - lo)) or 1.0
        self.embree = have_embree() if use_embree is None else bool(use_embree and have_embree())
        self.fast_mesh = False  #: whether Embree got the mesh by :func:`_attach_triangles`
        self.quick_build = False  #: whether its BVH is Embree's quick one
        if self.embree:
            self._scene = _rtcs.EmbreeScene(robust=True)
            v32, f32 = self.v.astype(np.float32), self.f.astype(np.int32)
            self.quick_build = bool(QUICK_BUILD and queries is not None and queries < self.f.shape[0])
            self.fast_mesh = FAST_MESH and _attach_triangles(self._scene, v32, f32, self.quick_build)
            self.quick_build &= self.fast_mesh
            self._mesh = None if self.fast_mesh else _EmbreeMesh(self._scene, v32, f32)

    def _edges(self, pr=None):
        """Corner 0, the edges from it and the unit geometric normal of faces ``pr`` (all faces
        where None)."""
        p = self.v[self.f if pr is None else self.f[pr]]
        e1 = p[:, 1] - p[:, 0]
        e2 = p[:, 2] - p[:, 0]
        ng = _cross(e1, e2)
        return p[:, 0], e1, e2, ng / _row_norm(ng)[:, None].clip(1e-300)

    # ------------------------------------------------------------------------------------------
    def _candidates(self, o, d):
        """Triangle index of the first hit (or -1) for rays o + t d, t > 0."""
        if self.embree:
            out = np.full(o.shape[0], -1, dtype=np.int64)
            step = 2_000_000
            for s in range(0, o.shape[0], step):
                r = self._scene.run(
                    np.ascontiguousarray(o[s : s + step], dtype=np.float32),
                    np.ascontiguousarray(d[s : s + step], dtype=np.float32),
                    output=1,
                )
                out[s : s + step] = r["primID"]
            return out
        return self._brute(o, d)

    def _brute(self, o, d):
        out = np.full(o.shape[0], -1, dtype=np.int64)
        best = np.full(o.shape[0], np.inf)
        nt = self.f.shape[0]
        p0, e1, e2, _ = self._edges()
        step = max(1, 4_000_000 // max(nt, 1))
        for s in range(0, o.shape[0], step):
            oo = o[s : s + step, None, :]
            dd = d[s : s + step, None, :]
            pv = np.cross(dd, e2[None])
            det = np.sum(e1[None] * pv, axis=-1)
            with np.errstate(divide="ignore", invalid="ignore"):
                inv = 1.0 / det
                tv = oo - p0[None]
                u = np.sum(tv * pv, axis=-1) * inv
                qv = np.cross(tv, e1[None])
                v = np.sum(dd * qv, axis=-1) * inv
                t = np.sum(e2[None] * qv, axis=-1) * inv
            ok = (det != 0) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
            t = np.where(ok, t, np.inf)
            j = np.argmin(t, axis=1)
            tb = t[np.arange(t.shape[0]), j]
            out[s : s + step] = np.where(np.isfinite(tb), j, -1)
            best[s : s + step] = tb
        return out

    def intersect(self, o, d, offset: float = 0.0, exclude=None, nudge=None, smooth: bool = True):
        """First hit of rays ``o + t d`` (d unit, float64) with t > offset * scale.

        ``exclude`` (n,) triangle ids that may not be hit (the face a ray starts on). ``nudge``
        (n, 3) moves the start of the float32 candidate search only (e.g. a little inside the
        surface a ray leaves, so that a ray running almost along the surface cannot start on its
        wrong side after rounding); the hit itself is recomputed from ``o``. Returns a
        dict: ``hit`` (bool), ``t``, ``prim``, ``b`` (barycentrics (n, 3)), ``p`` (point),
        ``ns`` (smooth unit normal; zeros where ``smooth`` is False), ``ng`` (geometric unit
        normal, the faces' winding).
        """
        o = np.asarray(o, dtype=np.float64)
        d = np.asarray(d, dtype=np.float64)
        n = o.shape[0]
        delta = offset * self.scale
        start = o + delta * d
        if nudge is not None:
            start = start + nudge
        prim = self._candidates(start, d)
        if exclude is not None:
            again = (prim >= 0) & (prim == exclude)
            for _ in range(3):
                if not again.any():
                    break
                idx = np.nonzero(again)[0]
                p2 = self._candidates(start[idx] + 4 * delta * d[idx], d[idx])
                prim[idx] = p2
                again = np.zeros(n, bool)
                again[idx] = (p2 >= 0) & (p2 == exclude[idx])
            prim[again] = -1
        hit = prim >= 0
        i = np.nonzero(hit)[0]
        every = i.size == n  # every ray hit: no scatter into full-size arrays
        t = np.full(n, np.inf)
        b = np.zeros((n, 3))
        ns = np.zeros((n, 3))
        ng = np.zeros((n, 3))
        if i.size:
            pr = prim if every else prim[i]
            oo, dd = (o, d) if every else (o[i], d[i])
            if self._face is not None:
                face = self._face[pr]  # (k, 4, 3): p0, e1, e2, ng
                p0, e1, e2, ngi = face[:, 0], face[:, 1], face[:, 2], face[:, 3]
            else:
                p0, e1, e2, ngi = self._edges(pr)
            pv = _cross(dd, e2)
            det = _dot(e1, pv)
            tv = oo - p0
            with np.errstate(divide="ignore", invalid="ignore"):
                inv = 1.0 / det
                u = _dot(tv, pv) * inv
                qv = _cross(tv, e1)
                v = _dot(dd, qv) * inv
                tt = _dot(e2, qv) * inv
            good = np.isfinite(tt) & (det != 0)
            all_good = bool(good.all())
            # parallel to the triangle (grazing): fall back to the closest point of the ray's plane
            if not all_good:
                u = np.where(good, u, 1 / 3)
                v = np.where(good, v, 1 / 3)
            # clip to the triangle (np.clip's numbers, without its overhead)
            u = np.minimum(np.maximum(u, 0.0), 1.0)
            v = np.minimum(np.maximum(v, 0.0), 1.0)
            s = u + v
            over = s > 1
            if over.any():
                s = np.where(over, s, 1.0)
                u = u / s
                v = v / s
            w0 = 1 - u - v
            if not all_good:
                pnt = p0 + u[:, None] * e1 + v[:, None] * e2
                tt = np.where(good, tt, _dot(pnt - oo, dd))
            if smooth:
                if self._fn is not None:
                    fn = self._fn[pr]  # (k, 3, 3) vertex normals
                else:
                    fn = self.n[self.f[pr]]
                nsi = w0[:, None] * fn[:, 0] + u[:, None] * fn[:, 1] + v[:, None] * fn[:, 2]
                ln = np.sqrt(_dot(nsi, nsi))[:, None]
                pos = ln > 0
                nsi = np.where(pos, nsi / np.where(pos, ln, 1), ngi) if not pos.all() else nsi / ln
            if every:
                t = tt
                b[:, 0], b[:, 1], b[:, 2] = w0, u, v
                ng = np.ascontiguousarray(ngi)
                if smooth:
                    ns = nsi
            else:
                t[i] = tt
                b[i, 0], b[i, 1], b[i, 2] = w0, u, v
                ng[i] = ngi
                if smooth:
                    ns[i] = nsi
        p = o + np.where(hit, t, 0)[:, None] * d
        return {"hit": hit, "t": t, "prim": np.where(hit, prim, -1), "b": b, "p": p, "ns": ns, "ng": ng}

"""Small caustic scenes as plain arrays: a UV sphere over a plane, slabs, a prism.

Used by the tests, the benchmark and as a bpy-free sample. Meshes follow Blender's conventions:
outward normals, counter-clockwise faces seen from outside, smooth vertex normals.
"""

from __future__ import annotations

import numpy as np

from .scene import CausticScene, Glass, Light, Receiver

__all__ = ["uv_sphere", "box", "plane_receiver", "sphere_scene", "slab_scene", "prism", "bumpy_sphere_scene"]


def uv_sphere(radius=1.0, segments=96, rings=48, center=(0.0, 0.0, 0.0)):
    """Blender-like UV sphere: (vertices, faces, normals), poles as single vertices."""
    c = np.asarray(center, dtype=np.float64)
    th = np.linspace(0, np.pi, rings + 1)[1:-1]  # polar angle, poles excluded
    ph = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    T, P = np.meshgrid(th, ph, indexing="ij")
    ring = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], -1).reshape(-1, 3)
    nrm = np.concatenate([[[0, 0, 1.0]], ring, [[0, 0, -1.0]]])
    top, bot = 0, nrm.shape[0] - 1
    faces = []
    idx = lambda i, j: 1 + i * segments + (j % segments)  # noqa: E731
    for j in range(segments):
        faces.append((top, idx(0, j), idx(0, j + 1)))
    for i in range(rings - 2):
        for j in range(segments):
            a, b, cc, d = idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)
            faces.append((a, b, cc))
            faces.append((a, cc, d))
    for j in range(segments):
        faces.append((bot, idx(rings - 2, j + 1), idx(rings - 2, j)))
    f = np.array(faces, dtype=np.int64)
    return c + radius * nrm, f, nrm.copy()


def box(lo, hi):
    """Axis-aligned box with split (flat) normals: 24 vertices, 12 faces, each side its own patch."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    verts, faces, normals = [], [], []
    for axis in range(3):
        for sign in (-1, 1):
            nrm = np.zeros(3)
            nrm[axis] = sign
            u, v = (axis + 1) % 3, (axis + 2) % 3
            quad = []
            for a, b in ((0, 0), (1, 0), (1, 1), (0, 1)):
                p = np.where(nrm > 0, hi, lo).astype(float)
                p[axis] = hi[axis] if sign > 0 else lo[axis]
                p[u] = (lo[u], hi[u])[a]
                p[v] = (lo[v], hi[v])[b]
                quad.append(p)
            base = len(verts)
            verts += quad
            normals += [nrm] * 4
            q = [base, base + 1, base + 2, base + 3]
            # orient counter-clockwise seen from outside
            e = np.cross(quad[1] - quad[0], quad[2] - quad[0])
            if e @ nrm < 0:
                q = q[::-1]
            faces += [(q[0], q[1], q[2]), (q[0], q[2], q[3])]
    return np.array(verts), np.array(faces, dtype=np.int64), np.array(normals)


def prism(length=1.0, side=1.0, center=(0.0, 0.0, 0.0)):
    """Equilateral triangular prism along x, flat-shaded (each face its own patch)."""
    c = np.asarray(center, float)
    h = side * np.sqrt(3) / 2
    tri = np.array([[-side / 2, -h / 3], [side / 2, -h / 3], [0, 2 * h / 3]])  # (y, z)
    verts, faces, normals = [], [], []

    def add(poly, nrm):
        base = len(verts)
        verts.extend(poly)
        normals.extend([nrm] * len(poly))
        e = np.cross(poly[1] - poly[0], poly[2] - poly[0])
        q = list(range(base, base + len(poly)))
        if e @ nrm < 0:
            q = q[::-1]
        for k in range(1, len(q) - 1):
            faces.append((q[0], q[k], q[k + 1]))

    x0, x1 = -length / 2, length / 2
    for x, s in ((x0, -1), (x1, 1)):
        add([np.array([x, y, z]) for y, z in tri], np.array([s, 0.0, 0.0]))
    for k in range(3):
        a, b = tri[k], tri[(k + 1) % 3]
        e = b - a
        nrm = np.array([0.0, e[1], -e[0]])
        nrm /= np.linalg.norm(nrm)
        mid = 0.5 * (a + b)
        if np.array([mid[0], mid[1]]) @ nrm[1:] < 0:
            nrm = -nrm
        add([np.array([x0, *a]), np.array([x1, *a]), np.array([x1, *b]), np.array([x0, *b])], nrm)
    return np.array(verts) + c, np.array(faces, dtype=np.int64), np.array(normals)


def plane_receiver(center=(0, 0, 0), half=(1.0, 1.0), z_axis=(0, 0, 1.0), uv_scale=(1.0, 1.0), nx=1, ny=1):
    """A planar receiver facing ``z_axis`` with UVs spanning [0, uv_scale] (nx x ny quads)."""
    from .rayspace import frame_from_direction

    f = frame_from_direction(np.asarray(z_axis, float))
    ex, ey = f[0], f[1]
    c = np.asarray(center, float)
    gx = np.linspace(-1, 1, nx + 1)
    gy = np.linspace(-1, 1, ny + 1)
    X, Y = np.meshgrid(gx, gy)
    verts = c + half[0] * X.reshape(-1, 1) * ex + half[1] * Y.reshape(-1, 1) * ey
    uvs = np.stack([(X.reshape(-1) + 1) / 2 * uv_scale[0], (Y.reshape(-1) + 1) / 2 * uv_scale[1]], 1)
    faces = []
    for j in range(ny):
        for i in range(nx):
            a = j * (nx + 1) + i
            faces += [(a, a + 1, a + nx + 2), (a, a + nx + 2, a + nx + 1)]
    faces = np.array(faces, dtype=np.int64)
    return Receiver(verts, faces, uvs[faces])


def sphere_scene(
    kind="POINT",
    radius=0.5,
    height=1.0,
    light_height=4.0,
    ior=1.5,
    segments=96,
    rings=48,
    half=1.0,
    power=1000.0,
    strength=1.0,
    offset=(0.0, 0.0, 0.0),
    scale=1.0,
    absorption=0.0,
    model="SOLID",
):
    """A glass UV sphere at ``height`` above a square receiver at z = 0, lit from above."""
    off = np.asarray(offset, float)
    v, f, nrm = uv_sphere(radius * scale, segments, rings, center=np.array([0, 0, height]) * scale + off)
    glass = Glass(v, f, nrm, ior=ior, absorption=absorption, model=model)
    rec = plane_receiver(center=off, half=(half * scale, half * scale))
    if kind == "SUN":
        light = Light("SUN", direction=(0, 0, -1.0), strength=strength)
    else:
        light = Light(
            kind, position=np.array([0, 0, light_height]) * scale + off, direction=(0, 0, -1.0), power=power
        )
    return CausticScene([glass], light, rec)


def slab_scene(
    thickness=0.2, width=0.6, height=1.0, tilt=0.0, ior=1.5, kind="SUN", half=1.0, light_height=4.0
):
    """A box slab (flat, split normals) above the receiver, tilted by ``tilt`` rad about x."""
    v, f, nrm = box([-width / 2, -width / 2, -thickness / 2], [width / 2, width / 2, thickness / 2])
    c, s = np.cos(tilt), np.sin(tilt)
    R = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    v = v @ R.T + [0, 0, height]
    nrm = nrm @ R.T
    glass = Glass(v, f, nrm, ior=ior)
    rec = plane_receiver(half=(half, half))
    if kind == "SUN":
        light = Light("SUN", direction=(0, 0, -1.0), strength=1.0)
    else:
        light = Light(kind, position=(0, 0, light_height), power=1000.0)
    return CausticScene([glass], light, rec)


def bumpy_sphere_scene(
    kind="POINT", amplitude=0.18, lobes=4, radius=0.5, segments=96, rings=48, ior=1.5, **kw
):
    """A concave glass: the sphere of :func:`sphere_scene` with its radius modulated by
    ``1 + amplitude sin(lobes theta) cos(lobes phi)`` (closed, same winding, smooth vertex normals of
    the bumped mesh). Refracted rays often leave through a bump turned toward the light or through
    a deeper layer."""
    from .tracing import vertex_normals

    sc = sphere_scene(kind, radius=radius, segments=segments, rings=rings, ior=ior, **kw)
    g = sc.glasses[0]
    c = g.vertices.mean(axis=0)
    u = (g.vertices - c) / radius
    th = np.arccos(np.clip(u[:, 2], -1, 1))
    ph = np.arctan2(u[:, 1], u[:, 0])
    v = c + u * (radius * (1 + amplitude * np.sin(lobes * th) * np.cos(lobes * ph)))[:, None]
    sc.glasses = [Glass(v, g.faces, vertex_normals(v, g.faces), ior=ior)]
    return sc

"""Small caustic scenes as plain arrays: a UV sphere over a plane, slabs, a prism.

Used by the tests, the benchmark and as a bpy-free sample. Meshes follow Blender's conventions:
outward normals, counter-clockwise faces seen from outside, smooth vertex normals.
"""

from __future__ import annotations

import numpy as np

from .scene import CausticScene, Glass, Light, Receiver

__all__ = [
    "cyclorama",
    "studio_scene",
    "uv_sphere",
    "box",
    "plane_receiver",
    "sphere_scene",
    "slab_scene",
    "prism",
    "bumpy_sphere_scene",
    "lathe",
    "solidify_profile",
    "wine_glass_profile",
    "wine_glass",
    "wine_glass_scene",
    "tumbler",
    "water_glass_scene",
]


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


# ---------------------------------------------------------------------------------------------
# glass as artists model it: lathe profiles, Solidify, water in a glass


def lathe(profile, segments=96, center=(0.0, 0.0, 0.0)):
    """Surface of revolution about z of a closed (r, z) profile polygon, counter-clockwise in
    the (r, z) half plane (outward normals). Profile points with r = 0 become single vertices
    (poles). Returns (vertices, faces, smooth angle-weighted vertex normals)."""
    from .tracing import vertex_normals

    prof = np.asarray(profile, float)
    m = prof.shape[0]
    ph = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    verts, index = [], []
    for r, z in prof:
        if r <= 1e-12:
            index.append([len(verts)] * segments)
            verts.append([0.0, 0.0, z])
        else:
            index.append(list(range(len(verts), len(verts) + segments)))
            verts.extend(np.stack([r * np.cos(ph), r * np.sin(ph), np.full(segments, z)], 1).tolist())
    idx = np.array(index)
    faces = []
    for k in range(m):
        a, b = idx[k], idx[(k + 1) % m]
        for j in range(segments):
            j2 = (j + 1) % segments
            # profile step a -> b, around from j to j2; skip the degenerate halves at poles
            q = [a[j], a[j2], b[j2], b[j]]
            tri1, tri2 = (q[0], q[1], q[2]), (q[0], q[2], q[3])
            for t in (tri1, tri2):
                if len(set(t)) == 3:
                    faces.append(t)
    v = np.asarray(verts) + np.asarray(center, float)
    f = np.array(faces, dtype=np.int64)
    # orient outward: the profile walks counter-clockwise in (r, z), so (around, along) faces
    # point inward; flip if the signed volume says so
    p = v[f]
    vol = np.einsum("ij,ij->i", p[:, 0] - v.mean(0), np.cross(p[:, 1] - v.mean(0), p[:, 2] - v.mean(0))).sum()
    if vol < 0:
        f = f[:, ::-1]
    return v, f, vertex_normals(v, f)


def solidify_profile(outer, thickness):
    """The closed (r, z) profile that Blender's Solidify (offset -1, even thickness, rim filled)
    makes of a lathe line ``outer`` (from the axis at the bottom to the rim), walking
    counter-clockwise: the line, then its copy ``thickness`` inside (along the line's normals,
    mitred at the corners, ending on the axis), back to the start."""
    P = np.asarray(outer, float)
    t = np.gradient(P, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    n = np.stack([t[:, 1], -t[:, 0]], 1)  # right of the walking direction: out of the glass
    inner = P - thickness * n
    inner[:, 0] = np.maximum(inner[:, 0], 0.0)
    inner[0, 0] = 0.0
    return np.concatenate([P, inner[::-1]])


def wine_glass_profile(height=0.2, bowl_radius=0.045, stem_radius=0.005, foot_radius=0.035, foot=0.008):
    """The outer line of a goblet as artists draw it for a lathe (Screw) and Solidify, from the
    foot's centre underneath to the rim: the foot's underside and edge, its top back in to the
    stem, the stem, a bowl that widens and closes in a little toward the rim. Solidified, the
    foot and the stem are hollow (a thin shell all round), as Solidify makes them."""
    H = height
    stem_top = 0.42 * H
    pts = [(0.0, 0.0)]
    pts += [(r, 0.0) for r in np.linspace(0.25, 1.0, 4) * foot_radius]
    pts += [(foot_radius, foot)]
    pts += [(r, foot) for r in np.linspace(0.8, 0.3, 4) * foot_radius]
    pts += [(stem_radius * 1.5, foot + 0.01 * H), (stem_radius, foot + 0.03 * H)]
    pts += [(stem_radius, z) for z in np.linspace(0.12 * H, stem_top - 0.05 * H, 5)]
    pts += [(stem_radius * 1.4, stem_top - 0.02 * H)]
    # the bowl: r(z) from the stem's top to the rim, a widening cup that closes in near the rim
    zb = np.linspace(stem_top, H, 48)
    u = (zb - stem_top) / (H - stem_top)
    r = bowl_radius * np.sin(np.pi * 0.5 * np.minimum(u / 0.7, 1.0)) ** 0.7
    r *= 1 - 0.1 * np.maximum(u - 0.7, 0) / 0.3
    r = np.maximum(r, stem_radius * 2.0)
    pts += list(zip(r, zb, strict=True))
    return np.array(pts)


def wine_glass(segments=128, height=0.2, wall=0.002, ior=1.5, z0=0.001, name="Wine glass"):
    """A thin-walled goblet: :func:`wine_glass_profile` solidified by ``wall`` and lathed, its foot
    ``z0`` above the floor (standing exactly on it, its foot would be coplanar with the floor)."""
    prof = solidify_profile(wine_glass_profile(height=height), wall)
    v, f, n = lathe(prof, segments, center=(0.0, 0.0, z0))
    return Glass(v, f, n, ior=ior, name=name)


def wine_glass_scene(segments=128, kind="POINT", light=(0.25, -0.15, 0.75), half=0.25, ior=1.5):
    """The goblet (20 cm tall) on a 50 cm square floor, a point light up to one side."""
    g = wine_glass(segments=segments, ior=ior)
    if kind == "SUN":
        lt = Light("SUN", direction=-np.asarray(light, float), strength=1.0)
    else:
        lt = Light("POINT", position=light, power=100.0)
    return CausticScene([g], lt, plane_receiver(half=(half, half)))


def tumbler(radius=0.035, height=0.1, wall=0.0025, bottom=0.008, segments=96, ior=1.5, z0=0.0, name="Glass"):
    """A straight glass: outer wall, a thick flat bottom, open at the top (lathed closed profile)."""
    prof = [
        (0.0, 0.0),
        (radius, 0.0),
        (radius, height),
        (radius - wall, height),
        (radius - wall, bottom),
        (0.0, bottom),
    ]
    # more rings along the walls so smooth normals stay flat there
    fine = []
    for a, b in zip(prof, prof[1:] + prof[:1], strict=True):
        k = 8 if abs(a[1] - b[1]) > 0.02 else 1
        for s in np.linspace(0, 1, k, endpoint=False):
            fine.append((a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1])))
    v, f, _ = lathe(fine, segments, center=(0.0, 0.0, z0))
    # flat-shaded caps and walls: split normals per face direction like Blender's auto smooth
    return _split_sharp(v, f, ior=ior, name=name)


def _split_sharp(v, f, angle_deg=30.0, **kw):
    """A Glass whose faces meeting at more than ``angle_deg`` get their own vertices (Blender's
    sharp edges / auto smooth): smooth normals within each patch."""
    from .tracing import vertex_normals

    p = v[f]
    fn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)
    # cluster faces by normal direction class: walls (horizontal normal) vs caps (vertical)
    cls = np.where(np.abs(fn[:, 2]) > np.cos(np.radians(angle_deg)), np.sign(fn[:, 2]).astype(int), 0)
    nv, nf = [], []
    off = 0
    for c in np.unique(cls):
        sel = f[cls == c]
        used, inv = np.unique(sel, return_inverse=True)
        nv.append(v[used])
        nf.append(inv.reshape(-1, 3) + off)
        off += used.size
    V = np.concatenate(nv)
    F = np.concatenate(nf)
    return Glass(V, F, vertex_normals(V, F), **kw)


def water_glass_scene(fill=0.07, overlap=0.0005, kind="POINT", light=(0.2, -0.1, 0.5), half=0.2, lift=0.001):
    """A glass of water: the tumbler and a water cylinder filling it to ``fill`` m, the water's
    outer surface pushed ``overlap`` into the glass's wall and bottom (as Cycles tutorials
    model it), each its own object with its own IOR (1.5, 1.33). The glass stands ``lift`` above
    the floor: a glass exactly on it is coplanar with it (Cycles z-fights there)."""
    glass = tumbler(z0=lift)
    r_in = 0.035 - 0.0025
    bottom = 0.0025
    prof = [(0.0, bottom - overlap), (r_in + overlap, bottom - overlap), (r_in + overlap, fill), (0.0, fill)]
    fine = []
    for a, b in zip(prof, prof[1:] + prof[:1], strict=True):
        k = 8 if abs(a[1] - b[1]) > 0.02 else 1
        for s in np.linspace(0, 1, k, endpoint=False):
            fine.append((a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1])))
    v, f, _ = lathe(fine, 96, center=(0.0, 0.0, lift))
    water = _split_sharp(v, f, ior=1.33, name="Water")
    if kind == "SUN":
        lt = Light("SUN", direction=-np.asarray(light, float), strength=1.0)
    else:
        lt = Light("POINT", position=light, power=100.0)
    return CausticScene([glass, water], lt, plane_receiver(half=(half, half)))


def cyclorama(width=1.6, depth=0.5, height=0.7, radius=0.25, z=0.0, y0=-0.1, nu=16, arc=12):
    """A photo backdrop: a sheet lying on the table (from ``y0`` back to where the cove starts),
    curving up through a quarter cylinder of ``radius`` into a wall; its UV map runs along the width
    (u) and the sheet's length (v), so texels are square in the world wherever it bends.

    Returns (vertices (n, 3), quads (m, 4), uv per quad corner (m, 4, 2)).
    """
    flat = depth - radius
    wall = height - radius
    # the profile in (y, z) by arc length s: flat part, the quarter circle, the wall
    s_flat = np.linspace(0.0, flat, 5)
    ang = np.linspace(0.0, 0.5 * np.pi, arc + 1)[1:]
    s_arc = flat + radius * ang
    s_wall = flat + radius * 0.5 * np.pi + np.linspace(0.0, wall, 6)[1:]
    prof_y = np.concatenate([y0 + s_flat, y0 + flat + radius * np.sin(ang), np.full(s_wall.size, y0 + depth)])
    prof_z = np.concatenate(
        [np.zeros(s_flat.size), radius * (1 - np.cos(ang)), radius + (s_wall - s_arc[-1])]
    )
    s_all = np.concatenate([s_flat, s_arc, s_wall])
    length = s_all[-1]
    x = np.linspace(-0.5 * width, 0.5 * width, nu + 1)
    X, J = np.meshgrid(x, np.arange(s_all.size), indexing="ij")
    verts = np.stack([X, prof_y[J], z + prof_z[J]], axis=-1).reshape(-1, 3)
    nv = s_all.size
    i, j = np.meshgrid(np.arange(nu), np.arange(nv - 1), indexing="ij")
    a = (i * nv + j).reshape(-1)
    quads = np.stack([a, a + nv, a + nv + 1, a + 1], axis=1)  # counter-clockwise seen from the front
    scale = max(width, length)
    uvv = np.stack([(X + 0.5 * width) / scale, s_all[J] / scale], axis=-1).reshape(-1, 2)
    return verts, quads, uvv[quads]


def studio_scene(light=None, segments=64, rings=32, table_z=0.75):
    """The studio sample without Blender (``blender.sample_scenes.build_studio_scene``): a glass
    ball of 0.12 m on a 1.6 m table, a cyclorama backdrop lying on the table behind it (1 mm
    above), both receivers (table first); ``light`` defaults to a 150 W point light where the
    sample's softbox is."""
    from .scene import CausticScene, Glass, Light, Receiver

    v, f, n = uv_sphere(0.12, segments, rings, center=(0.0, -0.05, table_z + 0.12))
    table = plane_receiver(center=(0.0, 0.0, table_z), half=(0.8, 0.8))
    table.name = "Table"
    bv, bq, buv = cyclorama(z=table_z + 0.001, y0=0.05)
    tri = np.concatenate([bq[:, [0, 1, 2]], bq[:, [0, 2, 3]]])
    tuv = np.concatenate([buv[:, [0, 1, 2]], buv[:, [0, 2, 3]]])
    backdrop = Receiver(bv, tri, tuv, name="Backdrop")
    if light is None:
        light = Light("POINT", position=(-0.35, -0.55, table_z + 0.75), power=150.0, name="Softbox")
    return CausticScene([Glass(v, f, n, name="Paperweight")], light, table, receivers=[table, backdrop])

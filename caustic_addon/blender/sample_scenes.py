"""More sample scenes for artists (issue 5): water, a polished ring, a dispersive sphere, the dragon.

Each ``build_*`` fills a scene and selects the roles the way the panel's *Use Selection* reads them
(glass and light selected, receiver active), and fills ``scene.caustic``'s role fields when the
add-on is registered. ``sample_blends/make_samples.py`` saves them (with bpy 4.2, so that Blender
4.2 LTS and later open them).
"""

from __future__ import annotations

import gzip
import os

import numpy as np

from ..core.caustic_scenes import cyclorama  # noqa: F401  (the backdrop, bpy-free)
from . import samples

WATER_FILE = "caustics_water.blend"
RING_FILE = "caustics_ring.blend"
DISPERSION_FILE = "caustics_dispersion.blend"
STUDIO_FILE = "caustics_studio.blend"
DRAGON_FILE = "curvature_dragon.blend"
WINE_GLASS_FILE = "caustics_wine_glass.blend"
GLASS_OF_WATER_FILE = "caustics_glass_of_water.blend"

#: The Stanford dragon as shipped next to the repository (../shared/models, see its SOURCES.md).
DRAGON_SOURCES = ("dragon.ply", "dragon_vrip_res2.ply.gz")
DRAGON_CREDIT = (
    "Stanford dragon: Stanford 3D Scanning Repository, Stanford Computer Graphics Laboratory "
    "(graphics.stanford.edu/data/3Dscanrep). Research use; credit the Stanford Computer Graphics "
    "Laboratory; not for commercial use without their permission. Decimated for this sample."
)


def _link(scene, obj):
    scene.collection.objects.link(obj)
    return obj


def _floor(scene, name, size, z=0.0, color=(0.8, 0.8, 0.8, 1.0)):
    import bpy

    half = 0.5 * size
    me = bpy.data.meshes.new(name)
    me.from_pydata(
        [(-half, -half, z), (half, -half, z), (half, half, z), (-half, half, z)], [], [(0, 1, 2, 3)]
    )
    uv = me.uv_layers.new(name="UVMap")
    uv.uv.foreach_set("vector", np.array([0, 0, 1, 0, 1, 1, 0, 1], dtype=np.float32))
    mat = samples.floor_material(f"{name} Material")
    bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Base Color"].default_value = color
    me.materials.append(mat)
    return _link(scene, bpy.data.objects.new(name, me))


def _camera(scene, location, rotation_deg):
    import bpy

    cam = _link(scene, bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera")))
    cam.location = location
    cam.rotation_euler = tuple(np.radians(a) for a in rotation_deg)
    scene.camera = cam
    return cam


def _light(scene, kind, energy, location, rotation_deg=(0.0, 0.0, 0.0)):
    import bpy

    data = bpy.data.lights.new("Light", kind)
    data.energy = energy
    if kind == "SUN":
        data.angle = 0.0
    else:
        data.shadow_soft_size = 0.0
    obj = _link(scene, bpy.data.objects.new("Light", data))
    obj.location = location
    obj.rotation_euler = tuple(np.radians(a) for a in rotation_deg)
    return obj


def _roles(scene, glass, light, receiver):
    import bpy

    view_layer = bpy.context.view_layer
    for o in view_layer.objects:
        o.select_set(o in (glass, light, receiver))
    view_layer.objects.active = receiver
    settings = getattr(scene, "caustic", None)
    if settings is not None:
        settings.glass, settings.light, settings.receiver = glass, light, receiver
    return {"glass": glass, "light": light, "receiver": receiver}


def _principled(name, **values):
    import bpy

    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:
        mat.use_nodes = True
    bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    for key, value in values.items():
        bsdf.inputs[key].default_value = value
    return mat


#: The pool's ripples: (amplitude [m], kx, ky [rad/m], phase [rad]), ten waves of 8 to 28 cm in
#: every direction, as wind ripples on a pool are; each travels with deep water's dispersion,
#: omega = sqrt(g |k|) (0.4 to 1.2 rad per frame at 24 fps: the pattern moves at 0.3 to 0.7 m/s).
#: Each amplitude is ~1/k^2 (every wave bends the surface alike, a few mm at most), scaled so the
#: surface's RMS curvature is 3 /m: its lenses focus near 4/3 m in water, so the floor 1.5 m down
#: lies just past the focus and shows the bright network of lines a sunlit pool floor shows.
WATER_WAVES = (
    (0.000224, -59.949, 48.820, 0.009),  # 8.1 cm
    (0.000380, -59.077, -6.237, 6.116),  # 10.6 cm
    (0.002720, -20.133, 9.377, 1.875),  # 28.3 cm
    (0.001267, -27.819, -16.879, 1.973),  # 19.3 cm
    (0.000231, -5.816, -75.956, 5.603),  # 8.2 cm
    (0.000754, 40.608, -11.448, 3.677),  # 14.9 cm
    (0.000885, -8.305, 38.050, 2.961),  # 16.1 cm
    (0.000291, -40.438, -54.603, 4.859),  # 9.2 cm
    (0.002156, -8.271, -23.537, 0.191),  # 25.2 cm
    (0.000247, -19.527, 70.990, 4.442),  # 8.5 cm
)
GRAVITY = 9.81
WATER_FRAMES = (1, 48)


def water_height(x, y, t: float = 0.0, depth: float = 1.5):
    """The water surface's height at (x, y) and time ``t`` [s]: what the Waves modifier computes."""
    z = depth
    for a, kx, ky, p in WATER_WAVES:
        omega = float(np.sqrt(GRAVITY * np.hypot(kx, ky)))
        z = z + a * np.sin(kx * x + ky * y + p - omega * t)
    return z


def water_waves_node_group(depth: float = 1.5):
    """A Geometry Nodes group that sets every vertex's height to :func:`water_height` at the scene's
    time (Scene Time > Seconds): the waves travel as the frame changes, the mesh stays the sample."""
    import bpy

    tree = bpy.data.node_groups.new("Water Waves", "GeometryNodeTree")
    tree.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    tree.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    if hasattr(tree, "is_modifier"):
        tree.is_modifier = True
    nodes, links = tree.nodes, tree.links
    gin, gout = nodes.new("NodeGroupInput"), nodes.new("NodeGroupOutput")
    setpos = nodes.new("GeometryNodeSetPosition")
    position = nodes.new("GeometryNodeInputPosition")
    xyz = nodes.new("ShaderNodeSeparateXYZ")
    time = nodes.new("GeometryNodeInputSceneTime")
    links.new(position.outputs["Position"], xyz.inputs[0])

    def math(op, a, b, c=None):
        node = nodes.new("ShaderNodeMath")
        node.operation = op
        for i, v in enumerate((a, b, c)[: 3 if c is not None else 2]):
            if isinstance(v, (int, float)):
                node.inputs[i].default_value = float(v)
            else:
                links.new(v, node.inputs[i])
        return node.outputs[0]

    x, y, seconds = xyz.outputs["X"], xyz.outputs["Y"], time.outputs["Seconds"]
    height = None
    for a, kx, ky, p in WATER_WAVES:
        omega = float(np.sqrt(GRAVITY * np.hypot(kx, ky)))
        phase = math("MULTIPLY_ADD", seconds, -omega, p)
        phase = math("MULTIPLY_ADD", y, ky, phase)
        phase = math("MULTIPLY_ADD", x, kx, phase)
        wave = math("MULTIPLY", math("SINE", phase, 0.0), a)
        height = wave if height is None else math("ADD", height, wave)
    z = math("ADD", height, depth)
    combine = nodes.new("ShaderNodeCombineXYZ")
    links.new(x, combine.inputs["X"])
    links.new(y, combine.inputs["Y"])
    links.new(z, combine.inputs["Z"])
    links.new(gin.outputs[0], setpos.inputs["Geometry"])
    links.new(combine.outputs[0], setpos.inputs["Position"])
    links.new(setpos.outputs["Geometry"], gout.inputs[0])
    for i, node in enumerate(nodes):
        node.location = (200.0 * (i % 8), -160.0 * (i // 8))
    return tree


def build_water_scene(scene=None, n: int = 160, size: float = 2.0, depth: float = 1.5, floor: float = 1.6):
    """A sunlit pool: an open water surface (a grid of ``n`` x ``n`` quads over ``size`` m, 1.25 cm
    apart, Glass BSDF IOR 1.33: one interface, SHEET) ``depth`` m above a tiled pool floor of
    ``floor`` m, under a sun 9 degrees off vertical (the floor lies wholly in the light that came
    through the water). Its ripples (:data:`WATER_WAVES`) travel with the frame (a Geometry Nodes
    modifier, :func:`water_waves_node_group`; frames 1-48); the mesh holds them at t = 0."""
    import bpy

    scene = scene or bpy.context.scene
    x = np.linspace(-0.5 * size, 0.5 * size, n + 1)
    X, Y = np.meshgrid(x, x)
    Z = water_height(X, Y, 0.0, depth)
    verts = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    i = np.arange(n)
    a = (i[None, :] + (n + 1) * i[:, None]).ravel()
    quads = np.column_stack([a, a + 1, a + n + 2, a + n + 1])
    me = samples.mesh_from_arrays("Water", verts, quads)
    me.materials.append(samples.glass_material("Water", ior=1.33))
    water = _link(scene, bpy.data.objects.new("Water", me))
    waves = water.modifiers.new("Waves", "NODES")
    waves.node_group = water_waves_node_group(depth)
    scene.frame_start, scene.frame_end = WATER_FRAMES
    scene.frame_set(WATER_FRAMES[0])
    floor = _floor(scene, "PoolFloor", floor, color=(0.55, 0.75, 0.85, 1.0))
    sun = _light(scene, "SUN", 4.0, (0.0, 0.0, 3.0), (8.0, 4.0, 0.0))
    _camera(scene, (0.0, -2.9, 3.6), (40.0, 0.0, 0.0))
    return _roles(scene, water, sun, floor)


def build_ring_scene(scene=None, radius: float = 0.5, height: float = 0.12, segments: int = 128):
    """A polished ring (an open cylinder band, metallic Principled: a mirror) on a floor, lit from
    low at the side: the reflected rays inside the band fold into the cardioid (the coffee-cup
    caustic)."""
    import bpy

    scene = scene or bpy.context.scene
    t = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    ring = np.column_stack([radius * np.cos(t), radius * np.sin(t)])
    verts = np.concatenate(
        [
            np.column_stack([ring, np.full(segments, 0.002)]),
            np.column_stack([ring, np.full(segments, height)]),
        ]
    )
    j = np.arange(segments)
    quads = np.column_stack([j, (j + 1) % segments, (j + 1) % segments + segments, j + segments])
    me = samples.mesh_from_arrays("Ring", verts, quads)
    me.materials.append(
        _principled("Polished Metal", Metallic=1.0, Roughness=0.05, **{"Base Color": (0.95, 0.8, 0.5, 1.0)})
    )
    ring_obj = _link(scene, bpy.data.objects.new("Ring", me))
    floor = _floor(scene, "Table", 1.6, color=(0.7, 0.7, 0.7, 1.0))
    # A point light far to the side and low: its rays enter over the near rim and reflect off the
    # far inside of the band onto the table.
    light = _light(scene, "POINT", 20000.0, (-4.0, 0.0, 0.9))
    _camera(scene, (0.0, -1.9, 1.7), (42.0, 0.0, 0.0))
    return _roles(scene, ring_obj, light, floor)


def build_dispersion_scene(scene=None):
    """The glass-on-floor demo with a flint-like sphere whose R, G, B bend apart: the custom
    property ``caustic_ior`` = (1.60, 1.62, 1.65) on the glass and Dispersion on in the scene."""
    import bpy

    scene = scene or bpy.context.scene
    objs = samples.build_caustics_scene(scene, {"ior": 1.62})
    objs["glass"]["caustic_ior"] = (1.60, 1.62, 1.65)
    settings = getattr(scene, "caustic", None)
    if settings is not None:
        settings.dispersion = True
        settings.abbe_number = 20.0
    return _roles(scene, objs["glass"], objs["light"], objs["receiver"])


# --- the studio: glass on a table against a curved backdrop under an area light ---------------------


def build_studio_scene(scene=None):
    """A glass paperweight on a table against a curved backdrop (a cyclorama), lit by a disk area
    light up to the front left: the caustic falls on the table and climbs the backdrop's cove.

    Roles: the glass, the area light, and a Receiver Collection 'Receivers' holding the table and
    the backdrop (each its own UV map and image), baked at once; the table is also the Receiver."""
    import bmesh
    import bpy

    scene = scene or bpy.context.scene
    table_z = 0.75
    table = _floor(scene, "Table", 1.6, z=table_z, color=(0.75, 0.72, 0.68, 1.0))
    v, q, uv = cyclorama(z=table_z + 0.001, y0=0.05)
    me = samples.mesh_from_arrays("Backdrop", v, q)
    layer = me.uv_layers.new(name="UVMap")
    layer.uv.foreach_set("vector", uv.reshape(-1).astype(np.float32))
    me.materials.append(samples.floor_material("Backdrop Material"))
    me.shade_smooth()
    backdrop = _link(scene, bpy.data.objects.new("Backdrop", me))

    gme = bpy.data.meshes.new("Paperweight")
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=64, v_segments=32, radius=0.12)
    bm.to_mesh(gme)
    bm.free()
    gme.shade_smooth()
    gme.materials.append(samples.glass_material("Paperweight Glass", ior=1.5))
    glass = _link(scene, bpy.data.objects.new("Paperweight", gme))
    glass.location = (0.0, -0.05, table_z + 0.12)

    data = bpy.data.lights.new("Softbox", "AREA")
    data.shape, data.size, data.energy = "DISK", 0.3, 150.0
    light = _link(scene, bpy.data.objects.new("Softbox", data))
    light.location = (-0.35, -0.55, table_z + 0.75)
    d = np.asarray(glass.location) - np.asarray(light.location)
    from mathutils import Vector

    light.rotation_euler = Vector((-d).tolist()).to_track_quat("Z", "Y").to_euler()
    _camera(scene, (0.0, -1.9, table_z + 0.55), (78.0, 0.0, 0.0))
    out = _roles(scene, glass, light, table)
    # both receivers in one Receiver Collection: the table and the backdrop bake at once (the
    # backdrop's sheet lies on the table and takes the light that falls on it first)
    coll = bpy.data.collections.new("Receivers")
    scene.collection.children.link(coll)
    for obj in (table, backdrop):
        coll.objects.link(obj)
        scene.collection.objects.unlink(obj)
    settings = getattr(scene, "caustic", None)
    if settings is not None:
        settings.receiver_collection = coll
    out["backdrop"] = backdrop
    out["receivers"] = coll
    return out


# --- glass as artists model it: a lathe line with Screw and Solidify ---------------------------------


def _lathe(scene, name, profile, steps=128, z0=0.0, solidify=None):
    """A mesh object from an (r, z) line in the XZ plane turned about Z by a Screw modifier
    (merged on the axis, smooth), optionally with a Solidify modifier of ``solidify`` m (even
    thickness, inward, rim filled): the way artists model a glass."""
    import bpy

    prof = np.asarray(profile, float)
    verts = [(float(r), 0.0, float(z) + z0) for r, z in prof]
    edges = [(k, k + 1) for k in range(len(verts) - 1)]
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, edges, [])
    obj = _link(scene, bpy.data.objects.new(name, me))
    screw = obj.modifiers.new("Screw", "SCREW")
    screw.axis = "Z"
    screw.steps = screw.render_steps = steps
    screw.use_merge_vertices = True
    screw.merge_threshold = 1e-5
    screw.use_smooth_shade = True
    screw.use_normal_calculate = True
    if solidify is not None:
        sol = obj.modifiers.new("Solidify", "SOLIDIFY")
        sol.thickness = solidify
        sol.offset = -1.0
        sol.use_even_offset = True
        sol.use_rim = True
    return obj


def _outward(obj):
    """Flip the Screw's normals if the finished (evaluated) mesh points them inward."""
    import bpy

    from . import extract

    g = extract.read_glass(obj)
    p = g.vertices[g.faces]
    c = g.vertices.mean(axis=0)
    vol = np.einsum("ij,ij->i", p[:, 0] - c, np.cross(p[:, 1] - c, p[:, 2] - c)).sum()
    if vol < 0:
        obj.modifiers["Screw"].use_normal_flip = True
        bpy.context.view_layer.update()


def _water_cylinder(scene, radius, z0, z1, segments, rings=8):
    """A closed cylinder of water: smooth sides, flat top and bottom (sharp at the rims)."""
    import bpy

    t = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    zs = np.linspace(z0, z1, rings + 1)
    ring = np.column_stack([radius * np.cos(t), radius * np.sin(t)])
    verts = np.concatenate([np.column_stack([ring, np.full(segments, z)]) for z in zs])
    j = np.arange(segments)
    sides = []
    for k in range(rings):
        a, b = k * segments + j, k * segments + (j + 1) % segments
        sides += np.column_stack([a, b, b + segments, a + segments]).tolist()
    bottom = list(j[::-1])
    top = list(rings * segments + j)
    me = bpy.data.meshes.new("Water")
    me.from_pydata(verts.tolist(), [], sides + [bottom, top])
    me.polygons.foreach_set("use_smooth", [True] * len(sides) + [False, False])
    me.update()
    return _link(scene, bpy.data.objects.new("Water", me))


def build_wine_glass_scene(scene=None, steps: int = 128):
    """A thin-walled wine glass as artists model it: the goblet's outer line (foot, stem, bowl;
    ``core.caustic_scenes.wine_glass_profile``) turned by a Screw modifier and given a 2 mm wall by
    Solidify (hollow foot and stem, as Solidify makes them), 1 mm above a table, glass IOR 1.5,
    under a small point light up to one side: light crosses the near and the far wall (four
    surfaces) and runs along the stem by total internal reflection."""
    import bpy

    from ..core.caustic_scenes import wine_glass_profile

    scene = scene or bpy.context.scene
    glass = _lathe(scene, "Wine Glass", wine_glass_profile(), steps, z0=0.001, solidify=0.002)
    glass.data.materials.append(samples.glass_material("Glass", ior=1.5))
    bpy.context.view_layer.update()
    _outward(glass)
    table = _floor(scene, "Table", 0.5, color=(0.8, 0.8, 0.8, 1.0))
    light = _light(scene, "POINT", 100.0, (0.25, -0.15, 0.75))
    _camera(scene, (0.42, -0.42, 0.36), (62.0, 0.0, 45.0))
    return _roles(scene, glass, light, table)


def build_glass_of_water_scene(scene=None, steps: int = 96, fill: float = 0.07, overlap: float = 0.0005):
    """A glass of water: a straight glass (a lathe line of bottom and wall, Screw + Solidify 2.5
    mm) and the water as its own object (IOR 1.33) whose outer surface is pushed ``overlap``
    into the glass's wall and bottom, as Cycles tutorials model it
    (``core.caustic_scenes.water_glass_scene`` as arrays). Both are in the collection "Glass of
    Water", the bake's Glass Collection; the glass stands 1 mm above the table."""
    import bpy

    scene = scene or bpy.context.scene
    coll = bpy.data.collections.new("Glass of Water")
    scene.collection.children.link(coll)
    r, h, wall = 0.035, 0.1, 0.0025
    # the outer line: out along the underside from the axis, up the wall to the rim
    line = [(0.0, 0.0), (r, 0.0)] + [(r, z) for z in np.linspace(0.0, h, 12)[1:]]
    glass = _lathe(scene, "Glass", line, steps, z0=0.001, solidify=wall)
    glass.data.materials.append(samples.glass_material("Glass", ior=1.5))
    water = _water_cylinder(scene, r - wall + overlap, wall - overlap + 0.001, fill + 0.001, steps)
    water.data.materials.append(samples.glass_material("Water", ior=1.33))
    bpy.context.view_layer.update()
    for o in (glass, water):
        scene.collection.objects.unlink(o)
        coll.objects.link(o)
    _outward(glass)
    table = _floor(scene, "Table", 0.4, color=(0.8, 0.8, 0.8, 1.0))
    light = _light(scene, "POINT", 100.0, (0.2, -0.1, 0.5))
    _camera(scene, (-0.17, -0.34, 0.25), (65.0, 0.0, -27.0))  # from the side: the caustic beside the glass
    out = _roles(scene, water, light, table)
    glass.select_set(True)
    settings = getattr(scene, "caustic", None)
    if settings is not None:
        settings.glass_collection = coll
    out["glass_collection"] = coll
    return out


# --- the dragon ----------------------------------------------------------------------------------------


def find_dragon() -> str | None:
    """The dragon next to the repository (``../shared/models``) or in $CAUSTIC_MODELS, if there."""
    here = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # the repository
    folders = [os.environ.get("CAUSTIC_MODELS", ""), os.path.join(os.path.dirname(here), "shared", "models")]
    for folder in folders:
        for name in DRAGON_SOURCES:
            path = os.path.join(folder, name)
            if folder and os.path.isfile(path):
                return path
    return None


def read_ply(path: str) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 3) and triangles (m, 3) of a binary little-endian or ASCII PLY (gzip allowed)."""
    opener = gzip.open if path.endswith(".gz") else open
    with opener(path, "rb") as f:
        data = f.read()
    end = data.index(b"end_header") + len(b"end_header")
    end = data.index(b"\n", end) + 1
    header = data[:end].decode("ascii").splitlines()
    fmt = next(line.split()[1] for line in header if line.startswith("format"))
    elements, current = [], None
    for line in header:
        parts = line.split()
        if parts[0] == "element":
            current = {"name": parts[1], "count": int(parts[2]), "props": []}
            elements.append(current)
        elif parts[0] == "property":
            current["props"].append(parts[1:])
    types = {"float": "f4", "float32": "f4", "double": "f8", "uchar": "u1", "uint8": "u1", "int": "i4",
             "int32": "i4", "uint": "u4", "short": "i2", "ushort": "u2", "char": "i1"}  # fmt: skip
    body = data[end:]
    if fmt == "ascii":
        rows = iter(body.decode("ascii").split("\n"))
        verts = faces = None
        for el in elements:
            vals = [next(rows).split() for _ in range(el["count"])]
            if el["name"] == "vertex":
                verts = np.array([[float(v) for v in r[:3]] for r in vals])
            elif el["name"] == "face":
                faces = np.array([[int(v) for v in r[1:4]] for r in vals if r and r[0] == "3"])
        return verts, faces
    offset, verts, faces = 0, None, None
    for el in elements:
        if el["props"] and el["props"][0][0] == "list":
            count_t, index_t = types[el["props"][0][1]], types[el["props"][0][2]]
            dt = np.dtype([("n", "<" + count_t), ("i", "<" + index_t, (3,))])
            arr = np.frombuffer(body, dtype=dt, count=el["count"], offset=offset)
            if not (arr["n"] == 3).all():
                raise ValueError(f"{path}: only triangle faces are read")
            offset += arr.nbytes
            if el["name"] == "face":
                faces = arr["i"].astype(np.int64)
        else:
            dt = np.dtype([(p[1], "<" + types[p[0]]) for p in el["props"]])
            arr = np.frombuffer(body, dtype=dt, count=el["count"], offset=offset)
            offset += arr.nbytes
            if el["name"] == "vertex":
                verts = np.column_stack([arr["x"], arr["y"], arr["z"]]).astype(np.float64)
    return verts, faces


def build_dragon_scene(scene=None, path: str | None = None, faces: int = 20000):
    """The Stanford dragon, decimated to about ``faces`` triangles, scaled to ~1.5 m, with the
    curvature material (mean curvature attribute): the curvature sample. Credit in the object's
    ``credit`` property and a text block 'CREDITS'."""
    import bpy

    scene = scene or bpy.context.scene
    path = path or find_dragon()
    if path is None:
        raise FileNotFoundError("The Stanford dragon (../shared/models/dragon.ply) is not here.")
    v, f = read_ply(path)
    lo, hi = v.min(axis=0), v.max(axis=0)
    v = (v - 0.5 * (lo + hi)) * (1.5 / float((hi - lo).max()))
    v = v[:, [0, 2, 1]] * np.array([1.0, -1.0, 1.0])  # PLY y-up to Blender z-up
    v[:, 2] -= v[:, 2].min()
    f = f[:, ::-1]  # the axis swap mirrors: keep the winding outward
    me = samples.mesh_from_arrays("Dragon", v, f)
    obj = _link(scene, bpy.data.objects.new("Dragon", me))
    ratio = min(1.0, faces / max(1, len(me.polygons)))
    if ratio < 1.0:
        mod = obj.modifiers.new("Decimate", "DECIMATE")
        mod.ratio = ratio
        dg = bpy.context.evaluated_depsgraph_get()
        small = bpy.data.meshes.new_from_object(obj.evaluated_get(dg))
        obj.modifiers.remove(mod)
        old = obj.data
        obj.data = small
        bpy.data.meshes.remove(old)
        small.name = "Dragon"
        small.shade_smooth()
    obj.data.materials.append(samples.curvature_material(lo=-20.0, hi=20.0))
    obj["credit"] = DRAGON_CREDIT
    obj["source_file"] = os.path.basename(path)
    text = bpy.data.texts.get("CREDITS") or bpy.data.texts.new("CREDITS")
    text.from_string(DRAGON_CREDIT + "\n")
    _camera(scene, (2.6, -2.6, 1.9), (68.0, 0.0, 45.0))
    sun = _link(scene, bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN")))
    sun.rotation_euler = (np.radians(40.0), 0.0, np.radians(30.0))
    view_layer = bpy.context.view_layer
    for o in view_layer.objects:
        o.select_set(o == obj)
    view_layer.objects.active = obj
    return {"Dragon": obj}

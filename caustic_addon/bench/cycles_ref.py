"""Blender Cycles (CPU, through ``bpy``) on the same caustic scene: the artist's baseline.

The :class:`CyclesScene` builds the scene's glass, floor and light in a new Blender scene and
renders the floor through an orthographic camera that looks straight at it and covers exactly
its UV square, so that pixel (row, col) is texel (row, col) of the bake (rows flipped: an EXR's
first row is v = 1). Two modes:

* ``pt``: plain path tracing, nothing marked;
* ``mnee``: shadow caustics (manifold next-event estimation): ``light.cycles.is_caustics_light``,
  ``glass.cycles.is_caustics_caster``, ``floor.cycles.is_caustics_receiver``.

Matching the physics of the bake:

* Light: a point light of power P [W] with a small radius ``radius`` (a sphere light; MNEE and
  path tracing both need one to be hit; ``use_soft_falloff`` off), or a sun of strength S with a
  small ``angle``. Units: DESIGN §2 says a point light of P W has I = P / (4 pi) W/sr and a sun of
  S W/m^2 gives irradiance S; a white Lambertian floor (albedo 1) then renders radiance
  L = E / pi, so **E = pi L**. :func:`unit_check` renders the floor with no glass and compares
  pi L with the closed form I cos(theta) / d^2 (texel-averaged) or S cos(theta): the ratio is
  reported, never fitted into the numbers.
* Glass: the same triangles with the same smooth normals (custom normals from the vertex
  normals), a sharp Refraction BSDF tinted by 1 - Fresnel(IOR): the bake's light transport
  (Fresnel transmittance at each interface, the reflected part lost). A Glass BSDF would add the
  light reflected off the ball onto the floor and internally reflected paths, which the bake
  leaves out; the glass is hidden from the camera (``visible_camera = False``), and so is the
  light.
* The caustic alone: the bake's texture holds only light that passed through the glass, Cycles'
  floor also gets the direct light. :func:`direct_irradiance` computes the direct light that the
  glass does not block (texel-averaged, soft shadow of the same light radius, traced with
  Embree), and the Cycles caustic is ``pi L - E_direct``. That subtraction is exact up to the
  direct light's own sampling (4 x 4 positions per texel, 16 light samples each by default).
* Film: box pixel filter of one pixel (a texel average), no denoising, no adaptive sampling, no
  clamping (Cycles clamps indirect light at 10 by default, which would cut the caustic), one
  diffuse bounce, 8 transmission bounces, black world, EXR float32 output.

Times are wall seconds of ``bpy.ops.render.render`` (scene sync, BVH, rendering, EXR write) on
Cycles' CPU device with all threads (``render.threads_mode = 'AUTO'``).
"""

from __future__ import annotations

import os
import tempfile
import time

import numpy as np

__all__ = ["CyclesScene", "direct_irradiance", "unit_check", "available"]

SUN_ANGLE = float(np.radians(0.5))  #: the sun's angular diameter [rad]


def available() -> str | None:
    """None if bpy with Cycles imports here, else the reason."""
    try:
        import _cycles  # noqa: F401
        import bpy  # noqa: F401
    except Exception as exc:  # pragma: no cover - depends on the environment
        return f"{type(exc).__name__}: {exc}"
    return None


def _uv_frame(receiver):
    """World origin of uv (0, 0), the world vectors U, V of uv (1, 0) and (0, 1), and the normal."""
    f = 0
    P = receiver.vertices[receiver.faces[f]]
    Q = receiver.uv[f]
    M = np.array([[Q[1, 0] - Q[0, 0], Q[2, 0] - Q[0, 0]], [Q[1, 1] - Q[0, 1], Q[2, 1] - Q[0, 1]]])
    E = np.stack([P[1] - P[0], P[2] - P[0]], axis=1)  # (3, 2)
    UV = E @ np.linalg.inv(M)  # columns U, V
    U, V = UV[:, 0], UV[:, 1]
    o = P[0] - Q[0, 0] * U - Q[0, 1] * V
    n = np.cross(U, V)
    n /= np.linalg.norm(n)
    if not (np.isclose(np.linalg.norm(U), np.linalg.norm(V), rtol=1e-6) and abs(U @ V) < 1e-9 * (U @ U)):
        raise ValueError("the Cycles baseline needs a square, unsheared UV map on a planar receiver")
    return o, U, V, n


def texel_centres(receiver, size, k=1, rng=None):
    """World positions of k x k jittered samples in every texel: (size, size, k*k, 3), row 0 = v 0."""
    o, U, V, _ = _uv_frame(receiver)
    rng = rng or np.random.default_rng(7)
    j = (np.arange(k) + 0.5) / k
    ju, jv = np.meshgrid(j, j)
    su = (np.arange(size)[None, :, None] + ju.reshape(1, 1, -1)) / size
    sv = (np.arange(size)[:, None, None] + jv.reshape(1, 1, -1)) / size
    su = su + (rng.random((size, size, k * k)) - 0.5) / (k * size)
    sv = sv + (rng.random((size, size, k * k)) - 0.5) / (k * size)
    return o + su[..., None] * U + sv[..., None] * V


def direct_irradiance(scene, size, radius=0.0, angle=0.0, k=4, light_samples=16, shadow=True, seed=7):
    """Texel-averaged direct irradiance [W/m^2] on the floor that the glass does not block.

    Point light (radius r: points on the disk of radius r facing each floor point, which is what a
    small uniform sphere shows) or sun (directions in its cone of full angle ``angle``). With
    ``shadow=False`` the glass is ignored: the closed form I cos(theta) / d^2 or S cos(theta),
    averaged over k x k samples per texel.
    """
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    rng = np.random.default_rng(seed)
    L = scene.light
    _, _, _, n = _uv_frame(scene.receiver)
    p = texel_centres(scene.receiver, size, k, rng).reshape(-1, 3)
    origin = np.concatenate([g.vertices for g in scene.glasses]).mean(axis=0)
    if L.kind == "SUN":
        to_l = np.broadcast_to(-L.direction, p.shape)
        e0 = np.clip(to_l @ n, 0, None) * L.strength
    else:
        dl = L.position - p
        d2 = np.einsum("ij,ij->i", dl, dl)
        to_l = dl / np.sqrt(d2)[:, None]
        e0 = L.intensity * L.spot_factor(-to_l) * np.clip(to_l @ n, 0, None) / d2
    if not shadow:
        return e0.reshape(size, size, k * k).mean(axis=2)
    es = rtcore_scene.EmbreeScene()
    TriangleMesh(
        es,
        np.concatenate([g.vertices for g in scene.glasses]).astype(np.float64) - origin,
        np.concatenate(
            [
                g.faces + off
                for g, off in zip(
                    scene.glasses, np.cumsum([0] + [len(g.vertices) for g in scene.glasses])[:-1], strict=True
                )
            ]
        ).astype(np.int32),
    )
    vis = np.zeros(p.shape[0])
    m = int(round(np.sqrt(light_samples)))
    for a in range(m):
        for b in range(m):
            ua = (a + rng.random(p.shape[0])) / m
            ub = (b + rng.random(p.shape[0])) / m
            r, ph = np.sqrt(ua), 2 * np.pi * ub
            # a frame perpendicular to the direction to the light
            w = to_l
            helper = np.where(np.abs(w[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
            e1 = np.cross(w, helper)
            e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
            e2 = np.cross(w, e1)
            off = (r * np.cos(ph))[:, None] * e1 + (r * np.sin(ph))[:, None] * e2
            if L.kind == "SUN":
                dirs = w + np.tan(0.5 * angle) * off
                dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
                tfar = np.full(p.shape[0], 1e4)
            else:
                q = L.position + radius * off
                dirs = q - p
                tfar = np.linalg.norm(dirs, axis=1)
                dirs /= tfar[:, None]
            o = (p - origin).astype(np.float32)
            hit = es.run(o, dirs.astype(np.float32), dists=tfar.astype(np.float32), output=0)
            vis += np.asarray(hit) < 0
    vis /= m * m
    return (e0 * vis).reshape(size, size, k * k).mean(axis=2)


class CyclesScene:
    """A Blender scene of ``scene`` for Cycles; :meth:`render` gives pi L (W/m^2) and seconds."""

    def __init__(self, scene, size, radius=0.02, sun_angle=SUN_ANGLE, glass=True, name="caustic_bench"):
        import bpy

        self.scene = scene
        self.size = int(size)
        self.radius = float(radius)
        self.sun_angle = float(sun_angle)
        self.tmp = tempfile.mkdtemp(prefix="cycles_bench_")
        self.bscene = sc = bpy.data.scenes.new(name)
        self._objects = []
        self._data = []
        sc.render.engine = "CYCLES"
        cy = sc.cycles
        cy.device = "CPU"
        cy.use_adaptive_sampling = False
        cy.use_denoising = False
        cy.pixel_filter_type = "BOX"
        cy.filter_width = 1.0
        cy.max_bounces = 8
        cy.diffuse_bounces = 1
        cy.glossy_bounces = 0
        cy.transmission_bounces = 8
        cy.volume_bounces = 0
        cy.transparent_max_bounces = 8
        cy.sample_clamp_direct = 0.0
        cy.sample_clamp_indirect = 0.0
        cy.caustics_refractive = True
        cy.caustics_reflective = True
        cy.blur_glossy = 0.0
        sc.render.threads_mode = "AUTO"
        sc.render.resolution_x = sc.render.resolution_y = self.size
        sc.render.resolution_percentage = 100
        sc.render.use_compositing = False
        sc.render.use_sequencer = False
        sc.render.dither_intensity = 0.0
        sc.render.film_transparent = False
        sc.view_settings.view_transform = "Standard"
        sc.view_settings.look = "None"
        sc.view_settings.exposure = 0.0
        sc.view_settings.gamma = 1.0
        im = sc.render.image_settings
        im.file_format = "OPEN_EXR"
        im.color_depth = "32"
        im.color_mode = "RGB"
        world = bpy.data.worlds.new(name + "_world")
        world.color = (0.0, 0.0, 0.0)
        world.use_nodes = True
        bg = world.node_tree.nodes.get("Background")
        if bg is not None:
            bg.inputs["Strength"].default_value = 0.0
        sc.world = world
        self._data.append(world)
        self._build_floor()
        self.glass_objects = []
        if glass:
            for k, g in enumerate(scene.glasses):
                self.glass_objects.append(self._build_glass(g, k))
        self._build_light()
        self._build_camera()

    # building ---------------------------------------------------------------------------------
    def _link(self, obj):
        self.bscene.collection.objects.link(obj)
        self._objects.append(obj)
        return obj

    def _mesh(self, name, V, F, normals=None):
        import bpy

        me = bpy.data.meshes.new(name)
        me.from_pydata(np.asarray(V, float).tolist(), [], np.asarray(F, int).tolist())
        me.update()
        if normals is not None:
            me.polygons.foreach_set("use_smooth", np.ones(len(me.polygons), bool))
            me.normals_split_custom_set_from_vertices(np.asarray(normals, float).tolist())
        self._data.append(me)
        return me

    def _build_floor(self):
        import bpy

        rec = self.scene.receiver
        me = self._mesh("bench_floor", rec.vertices, rec.faces)
        mat = bpy.data.materials.new("bench_floor_white")
        mat.use_nodes = True
        nt = mat.node_tree
        nt.nodes.clear()
        out = nt.nodes.new("ShaderNodeOutputMaterial")
        dif = nt.nodes.new("ShaderNodeBsdfDiffuse")
        dif.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
        dif.inputs["Roughness"].default_value = 0.0
        nt.links.new(dif.outputs["BSDF"], out.inputs["Surface"])
        me.materials.append(mat)
        self._data.append(mat)
        self.floor = self._link(bpy.data.objects.new("bench_floor", me))

    def _build_glass(self, g, k):
        import bpy

        me = self._mesh(f"bench_glass_{k}", g.vertices, g.faces, g.normals)
        mat = bpy.data.materials.new(f"bench_glass_{k}")
        mat.use_nodes = True
        nt = mat.node_tree
        nt.nodes.clear()
        out = nt.nodes.new("ShaderNodeOutputMaterial")
        ref = nt.nodes.new("ShaderNodeBsdfRefraction")
        ref.inputs["IOR"].default_value = float(g.ior[1])
        ref.inputs["Roughness"].default_value = 0.0
        fres = nt.nodes.new("ShaderNodeFresnel")
        fres.inputs["IOR"].default_value = float(g.ior[1])
        inv = nt.nodes.new("ShaderNodeMath")
        inv.operation = "SUBTRACT"
        inv.inputs[0].default_value = 1.0
        nt.links.new(fres.outputs["Fac"], inv.inputs[1])
        nt.links.new(inv.outputs["Value"], ref.inputs["Color"])
        nt.links.new(ref.outputs["BSDF"], out.inputs["Surface"])
        me.materials.append(mat)
        self._data.append(mat)
        obj = self._link(bpy.data.objects.new(f"bench_glass_{k}", me))
        obj.visible_camera = False
        return obj

    def _build_light(self):
        import bpy
        from mathutils import Vector

        L = self.scene.light
        if L.kind in ("SPOT", "AREA") or L.has_extent:
            # the light as it is, with its own size (lights with extent, spots, area lights)
            from .light_units import blender_light

            obj = blender_light(L, "bench_light")
            obj.visible_camera = False
            self._data.append(obj.data)
            self.light_data = obj.data
            self.light = self._link(obj)
            return
        if L.kind == "SUN":
            ld = bpy.data.lights.new("bench_sun", "SUN")
            ld.energy = float(L.strength)
            ld.angle = self.sun_angle
        else:
            if L.kind != "POINT":
                raise ValueError("the Cycles baseline handles point and sun lights")
            ld = bpy.data.lights.new("bench_point", "POINT")
            ld.energy = float(L.power)
            ld.shadow_soft_size = self.radius
            if hasattr(ld, "use_soft_falloff"):
                ld.use_soft_falloff = False
        self._data.append(ld)
        obj = bpy.data.objects.new("bench_light", ld)
        obj.location = Vector(L.position.tolist())
        obj.rotation_euler = Vector((-L.direction).tolist()).to_track_quat("Z", "Y").to_euler()
        obj.visible_camera = False
        self.light_data = ld
        self.light = self._link(obj)

    def _build_camera(self):
        import bpy
        from mathutils import Matrix

        o, U, V, n = _uv_frame(self.scene.receiver)
        cam = bpy.data.cameras.new("bench_cam")
        cam.type = "ORTHO"
        cam.ortho_scale = float(np.linalg.norm(U))
        cam.clip_start = 0.01
        cam.clip_end = 1000.0
        cam.sensor_fit = "AUTO"
        self._data.append(cam)
        obj = bpy.data.objects.new("bench_cam", cam)
        centre = o + 0.5 * U + 0.5 * V + 10.0 * n
        R = np.stack([U / np.linalg.norm(U), V / np.linalg.norm(V), n], axis=1)
        M = np.eye(4)
        M[:3, :3] = R
        M[:3, 3] = centre
        obj.matrix_world = Matrix(M.tolist())
        self._link(obj)
        self.bscene.camera = obj

    # rendering --------------------------------------------------------------------------------
    def set_mnee(self, on: bool):
        self.light_data.cycles.is_caustics_light = bool(on)
        for g in self.glass_objects:
            g.cycles.is_caustics_caster = bool(on)
        self.floor.cycles.is_caustics_receiver = bool(on)

    def set_glass_rotation(self, angle):
        """Turn every glass about the vertical axis through its bounding-box centre (z = 0)."""
        from mathutils import Matrix

        for obj, g in zip(self.glass_objects, self.scene.glasses, strict=True):
            c = 0.5 * (g.vertices.min(axis=0) + g.vertices.max(axis=0))
            T = Matrix.Translation((c[0], c[1], 0.0))
            obj.matrix_world = T @ Matrix.Rotation(float(angle), 4, "Z") @ T.inverted()

    def render(self, samples, mode="mnee", seed=0):
        """pi L of the floor (size, size) float64, row 0 = v = 0, and the render's seconds."""
        import bpy

        from ..blender.imageio import read_exr

        self.set_mnee(mode == "mnee")
        cy = self.bscene.cycles
        cy.samples = int(samples)
        cy.seed = int(seed)
        path = os.path.join(self.tmp, f"r_{mode}_{samples}_{seed}.exr")
        self.bscene.render.filepath = path
        t0 = time.perf_counter()
        bpy.ops.render.render(write_still=True, scene=self.bscene.name)
        dt = time.perf_counter() - t0
        img = read_exr(path)
        os.remove(path)
        return np.pi * np.asarray(img["G"], np.float64), dt

    def close(self):
        import shutil

        import bpy

        for obj in self._objects:
            bpy.data.objects.remove(obj, do_unlink=True)
        bpy.data.scenes.remove(self.bscene)
        for d in self._data:
            try:
                coll = {
                    "Mesh": bpy.data.meshes,
                    "Material": bpy.data.materials,
                    "World": bpy.data.worlds,
                    "Camera": bpy.data.cameras,
                }.get(type(d).__name__)
                if coll is None:
                    coll = bpy.data.lights
                coll.remove(d)
            except Exception:
                pass
        shutil.rmtree(self.tmp, ignore_errors=True)


def unit_check(scene, size=32, samples=16, radius=0.02, sun_angle=SUN_ANGLE):
    """Cycles' pi L of the bare floor (no glass) against the closed-form irradiance.

    Returns ``(ratio, rel_l1, seconds)``: ratio = sum(pi L) / sum(closed form); 1 means the units
    match by the physics (E = pi L for an albedo-1 Lambertian floor).
    """
    cyc = CyclesScene(scene, size, radius=radius, sun_angle=sun_angle, glass=False, name="caustic_units")
    try:
        img, dt = cyc.render(samples, mode="pt")
    finally:
        cyc.close()
    truth = direct_irradiance(scene, size, shadow=False, k=8)
    return float(img.sum() / truth.sum()), float(np.abs(img - truth).sum() / truth.sum()), dt

"""The README's claim on the Emission strength, against Cycles itself.

"Its strength is rho/pi: Blender renders a diffuse surface of albedo rho under E W/m^2 with radiance
rho E / pi (checked against a Cycles render under a point and a sun light)". Here: the sample's floor
with a diffuse Principled BSDF (Base Color rho, no specular layer) is rendered by Cycles twice
through an orthographic camera looking straight down: (A) lit by a sun of strength S or a point
light of power P, no caustic; (B) no light at all, with the add-on's caustic nodes fed an image
that holds the light's irradiance on each texel (the closed form, texel-averaged) — what a bake
of that light would give. The two renders must agree texel by texel.
"""

import sys
import types

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import caustic_addon  # noqa: E402
from caustic_addon.blender import imageio, samples  # noqa: E402
from caustic_addon.core.scene import BakeResult  # noqa: E402
from caustic_addon.ui import caustic_operators  # noqa: E402

SIZE = 16
RHO = 0.6


class _Op:
    def __init__(self, **props):
        self.reports = []
        self.__dict__.update(props)

    def report(self, kind, message):
        self.reports.append((set(kind), message))


def _render(tmp_path, name, samples_=16):
    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    cy = sc.cycles
    cy.device = "CPU"
    cy.samples = samples_
    cy.use_adaptive_sampling = False
    cy.use_denoising = False
    cy.pixel_filter_type = "BOX"
    cy.filter_width = 1.0
    cy.max_bounces = 0  # direct light and emission only: the floor sees nothing else
    cy.sample_clamp_direct = 0.0
    cy.sample_clamp_indirect = 0.0
    sc.render.resolution_x = sc.render.resolution_y = SIZE
    sc.render.resolution_percentage = 100
    sc.render.use_compositing = False
    sc.render.dither_intensity = 0.0
    sc.view_settings.view_transform = "Standard"
    sc.view_settings.look = "None"
    sc.view_settings.exposure = 0.0
    sc.view_settings.gamma = 1.0
    im = sc.render.image_settings
    im.file_format = "OPEN_EXR"
    im.color_depth = "32"
    im.color_mode = "RGB"
    sc.world = bpy.data.worlds.new("black")
    sc.world.use_nodes = True
    sc.world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.0
    path = str(tmp_path / f"{name}.exr")
    sc.render.filepath = path
    bpy.ops.render.render(write_still=True)
    img = imageio.stack(imageio.read_exr(path), "RGB")
    return img[::-1]  # an EXR's first row is the top: rows from v = 0 like the bake


@pytest.fixture
def floor_scene(monkeypatch):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    caustic_addon.register()
    objs = samples.build_caustics_scene(bpy.context.scene)
    floor = objs["receiver"]
    bsdf = next(n for n in floor.active_material.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Base Color"].default_value = (RHO, RHO, RHO, 1.0)
    bsdf.inputs["Specular IOR Level"].default_value = 0.0  # a diffuse floor: no specular layer
    objs["glass"].hide_render = True
    objs["light"].hide_render = True
    # an orthographic camera straight down over the floor's UV square (the floor is centred at 0)
    size = samples.CAUSTICS_SPHERE["floor_size"]
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    cam.data.type = "ORTHO"
    cam.data.ortho_scale = size
    cam.location = (0.0, 0.0, 5.0)
    bpy.context.scene.collection.objects.link(cam)
    bpy.context.scene.camera = cam
    yield objs, size
    caustic_addon.unregister()


def _texel_centres(size):
    c = (np.arange(SIZE) + 0.5) / SIZE * size - size / 2
    X, Y = np.meshgrid(c, c)
    return X, Y


def _bake_constant(monkeypatch, image):
    def fake(scene, settings, backend="auto"):
        n = settings.size
        assert n == SIZE
        return BakeResult(image.astype(np.float32), 1.0, 1.0, 0.0, rays=settings.rays, size=n, backend="fake")

    module = types.ModuleType("caustic_addon.bake")
    module.bake_caustics = fake
    monkeypatch.setitem(sys.modules, "caustic_addon.bake", module)
    op = _Op(rays=8, size=SIZE)
    assert caustic_operators.CAUSTIC_OT_bake_caustics.execute(op, bpy.context) == {"FINISHED"}, op.reports


@pytest.mark.parametrize("kind", ["SUN", "POINT"])
def test_emission_rho_over_pi_renders_as_cycles_renders_the_light(floor_scene, monkeypatch, tmp_path, kind):
    objs, size = floor_scene
    floor = objs["receiver"]
    X, Y = _texel_centres(size)
    if kind == "SUN":
        S = 2.0
        light = bpy.data.lights.new("sun", "SUN")
        light.energy = S
        light.angle = 0.0
        E = np.full((SIZE, SIZE), S)
        obj = bpy.data.objects.new("sun", light)
    else:
        P, h = 300.0, 2.0
        light = bpy.data.lights.new("point", "POINT")
        light.energy = P
        light.shadow_soft_size = 0.0
        if hasattr(light, "use_soft_falloff"):
            light.use_soft_falloff = False
        obj = bpy.data.objects.new("point", light)
        obj.location = (0.0, 0.0, h)
        # texel-averaged I cos / d^2 (8 x 8 samples per texel)
        k, acc = 8, np.zeros((SIZE, SIZE))
        t = size / SIZE
        for a in (np.arange(k) + 0.5) / k - 0.5:
            for b in (np.arange(k) + 0.5) / k - 0.5:
                d2 = (X + a * t) ** 2 + (Y + b * t) ** 2 + h * h
                acc += P / (4 * np.pi) * h / d2**1.5
        E = acc / k**2
    bpy.context.scene.collection.objects.link(obj)
    lit = _render(tmp_path, "lit", samples_=64)
    obj.hide_render = True
    bpy.context.scene.caustic.receiver = floor
    bpy.context.scene.caustic.caustic_margin = 0
    _bake_constant(monkeypatch, np.repeat(E[..., None], 3, axis=2))
    baked = _render(tmp_path, "baked", samples_=64)
    want = RHO * E / np.pi
    # the material shows the texture with linear interpolation (clamped at the border): a pixel
    # over a texel averages the bilinear interpolant, i.e. (1/8, 3/4, 1/8) of the texels in each axis
    pad = np.pad(E, 1, mode="edge")
    sm = 0.125 * pad[:-2] + 0.75 * pad[1:-1] + 0.125 * pad[2:]
    sm = 0.125 * sm[:, :-2] + 0.75 * sm[:, 1:-1] + 0.125 * sm[:, 2:]
    want_baked = RHO * sm / np.pi
    err_lit = np.abs(lit[..., 1] / want - 1).max()
    err_baked = np.abs(baked[..., 1] / want_baked - 1).max()
    ratio = baked[..., 1].sum() / lit[..., 1].sum()
    print(f"{kind}: baked/lit {ratio:.7f}; lit vs rho E/pi max {err_lit:.2e}, baked {err_baked:.2e}")
    # Cycles' own light renders rho E / pi (the units of DESIGN §2) and the baked Emission the
    # same. Measured: sun 7e-8 / 1.5e-7 (exact: one sun sample, a constant texture); point light
    # 2.7e-3 / 1.7e-3 per texel (Cycles' 64 anti-aliasing samples over a pixel whose irradiance
    # varies), 7.6e-6 over the image. Bounds: about 3x those.
    tol = 5e-7 if kind == "SUN" else 8e-3
    assert err_lit < tol and err_baked < tol
    assert abs(ratio - 1) < (1e-6 if kind == "SUN" else 3e-5)

"""Units identical to Cycles for every Blender light: a bare white floor, E = pi L.

Each case renders a 16 x 16 floor with Cycles (bpy's own, CPU) under one light and compares pi L
with the closed form of Cycles' emission model (:mod:`caustic_addon.bench.light_units`). Measured
with 4 x 1024 samples, bpy 5.0.1 and 4.2.23 giving the same digits (ratio +- its noise, texel L1):

    point                    0.99995 +- 0.00000   0.0001
    point-r0.3-sphere        0.99999 +- 0.00001   0.0002
    point-r0.3-soft          1.00000 +- 0.00002   0.0002
    spot-r0.2-blend          0.99978 +- 0.00029   0.0024
    spot-r0.2-soft           0.99983 +- 0.00021   0.0022
    sun-angle20              1.00000 +- 0.00000   0.0000
    area-square              1.00004 +- 0.00000   0.0002
    area-rectangle           1.00003 +- 0.00001   0.0002
    area-disk                1.00015 +- 0.00011   0.0011
    area-ellipse-spread60    1.00011 +- 0.00062   0.0055
    area-rectangle-spread30  0.99955 +- 0.00068   0.0036

Here 2 x 1024 samples: ratio 1 within 0.3 %, texel L1 below 1.2 % (noise).
"""

from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("bpy")
pytest.importorskip("_cycles")

from caustic_addon.bench import light_units as lu  # noqa: E402

SIZE = 16


def _render(light, spp=1024, seeds=2):
    return np.mean([lu.render_floor(light, SIZE, spp, seed=s)[0] for s in range(seeds)], axis=0)


@pytest.mark.parametrize("name", lu.CASES)
def test_cycles_units_of_every_light(name):
    light = lu.case(name)
    img = _render(light)
    truth = lu.texel_irradiance(light, 1.0, SIZE)
    ratio = img.sum() / truth.sum()
    l1 = np.abs(img - truth).sum() / truth.sum()
    assert abs(ratio - 1) < 0.003, (name, ratio)
    assert l1 < 0.012, (name, l1)


def test_the_units_check_tells_the_models_apart():
    """Soft falloff (a disk facing the point) and a sphere differ by more than the tolerance here,
    and so does an area light taken to emit pi P / 4: the check above can fail."""
    sph = lu.case("point-r0.3-sphere")
    a = lu.texel_irradiance(sph, 1.0, SIZE).sum()
    b = lu.texel_irradiance(replace(sph, soft_falloff=True), 1.0, SIZE).sum()
    assert abs(a / b - 1) > 0.03
    disk = lu.case("area-disk")
    img = _render(disk, spp=256, seeds=1)
    wrong = lu.texel_irradiance(replace(disk, power=disk.power * np.pi / 4), 1.0, SIZE)
    assert abs(img.sum() / wrong.sum() - 1) > 0.2


def _blender_light(kind, **props):
    import bpy

    data = bpy.data.lights.new(f"units_{kind}", kind)
    for k, v in props.items():
        if hasattr(data, k):
            setattr(data, k, v)
    return bpy.data.objects.new(f"units_{kind}", data)


def test_blender_lights_read_as_cycles_renders_them():
    """A Blender light object with what artists set (object scale on an area light, exposure,
    Normalize off, a temperature colour, soft falloff) read by extract.read_light: its closed form
    is what Cycles renders of the very same object."""
    import bpy
    from mathutils import Euler

    from caustic_addon.blender import extract

    objs = []
    area = _blender_light("AREA", shape="RECTANGLE", size=0.4, size_y=0.2, energy=50.0, spread=np.radians(90))
    area.location = (0.1, -0.1, 0.6)
    area.rotation_euler = Euler((0.3, 0.0, 0.5))
    area.scale = (1.5, 0.8, 1.0)
    objs.append(area)
    point = _blender_light("POINT", energy=80.0, shadow_soft_size=0.25, use_soft_falloff=True, exposure=0.5)
    point.location = (0.2, 0.1, 0.9)
    objs.append(point)
    sun = _blender_light("SUN", energy=2.0, angle=np.radians(15), use_temperature=True, temperature=4000.0)
    sun.rotation_euler = Euler((0.4, -0.2, 0.0))
    objs.append(sun)
    if bpy.app.version >= (4, 3, 0):
        off = _blender_light(
            "SPOT", energy=5.0, shadow_soft_size=0.1, normalize=False, spot_size=np.radians(70)
        )
        off.location = (0.0, 0.0, 1.0)
        objs.append(off)
    for obj in objs:
        bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.update()
    for obj in objs:
        light = extract.read_light(obj)
        img = _render_object(light, obj)
        truth = lu.texel_irradiance(light, 1.0, SIZE) * light.color[1]  # the render's green channel
        ratio = img.sum() / truth.sum()
        assert abs(ratio - 1) < 0.003, (obj.name, ratio)
        bpy.data.objects.remove(obj)


def _render_object(light, obj, spp=1024):
    return np.mean(
        [lu.render_floor(light, SIZE, spp, seed=s, blender_object=obj)[0][..., None] for s in range(2)],
        axis=0,
    )[..., 0]

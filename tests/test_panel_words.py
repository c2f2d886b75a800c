"""The Caustics panel read as an artist reads it (issue 15): what to select, what happens to the
material, what the numbers after a bake mean.

The panels' ``draw`` runs against a layout that records the labels (the sidebar cannot be drawn
headless); the result box comes from a real (small, numpy) bake of the glass-on-floor sample.
"""

import pytest

bpy = pytest.importorskip("bpy")

import caustic_addon  # noqa: E402
from caustic_addon.blender import caustic_bake, samples  # noqa: E402
from caustic_addon.ui import caustic_panels  # noqa: E402


class _Layout:
    """Records every label's text; every other layout call returns a layout that records too."""

    def __init__(self, texts):
        self.texts = texts

    def label(self, text="", **_kw):
        self.texts.append(text)

    def __getattr__(self, name):
        return lambda *a, **kw: _Layout(self.texts)

    def __setattr__(self, name, value):  # use_property_split = True and the like
        object.__setattr__(self, name, value)


def _draw(panel_cls):
    """The labels ``panel_cls.draw`` shows, joined (draw needs only ``self.layout``)."""
    texts = []
    panel_cls.draw(type("Panel", (), {"layout": _Layout(texts)})(), bpy.context)
    return " ".join(texts)


@pytest.fixture
def scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    caustic_addon.register()
    objs = samples.build_caustics_scene(bpy.context.scene)
    yield objs
    caustic_addon.unregister()


def test_an_empty_panel_says_what_to_select(scene):
    s = bpy.context.scene.caustic
    s.glass = s.receiver = s.light = None
    text = _draw(caustic_panels.CAUSTIC_PT_caustics)
    assert "Select the glass and the light, then the mesh the caustic falls on last." in text


def test_after_a_bake_the_panel_says_where_the_light_went_and_what_the_material_got(scene):
    s = bpy.context.scene.caustic
    s.caustic_backend = "numpy"
    assert bpy.ops.caustic.roles_from_selection() == {"FINISHED"}
    assert bpy.ops.caustic.bake_caustics(rays=64, size=32) == {"FINISHED"}
    lines = s.caustic_last_result.split("\n")
    assert lines[0].startswith("Image Floor_caustics: 32x32 texels, 64x64 rays"), lines
    assert lines[1].startswith("Took ") and lines[1].endswith("(CPU)"), lines
    into = next(x for x in lines if x.startswith("Light into the glass: "))
    got = next(x for x in lines if x.startswith("On 'Floor': received "))
    watts = float(into.split(": ")[1].split(" W")[0])
    share = float(got.split("(")[1].rstrip("%)"))
    assert watts > 0 and 50 < share <= 100  # a ball over a floor: most of its light lands
    assert "Material: the image glows on top of its surface" in lines
    text = _draw(caustic_panels.CAUSTIC_PT_caustics)
    assert "Select the glass" not in text  # the roles are set now: no hint
    assert "Light into the glass" in text
    out = _draw(caustic_panels.CAUSTIC_PT_caustics_output)
    assert f"Image: {caustic_bake.image_name('Floor')}" in out
    assert "Remove Bake" in out and "Emission" in out

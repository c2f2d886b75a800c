"""The ring sample's reflected light ends where the photon tracer says, within a texel.

Issue 15: baked as a new user bakes it (two rays per texel), the metal band's reflection region
had a saw-tooth border and straight-edged patches beside the cardioid. The cause was the bake's,
not the band's: a mirror event did not record which side of the band was hit, so a ray-grid
triangle whose corners reflected off the band's inside and outside had one path signature and
was deposited whole, a thin smear of light across the dark gap between the two reflections.
The side is now part of the path (``MIRROR`` / ``MIRROR_BACK``, numpy and GLSL alike).

The check: on the band's arrays (as ``sample_scenes.build_ring_scene``), every texel the bake
lights (above 5% of the median lit irradiance) lies within one texel of a texel the independent
photon trace does not leave dark (above 1%), and the other way round. The two thresholds keep the
reference's single stray photons (4% of the median here) and the bake's float dust (1e-13) out
of the border. Before the fix 5 texels of the smear lay outside (14 at a 3% threshold).
"""

import numpy as np
import pytest
from caustic_reference import Reference
from test_caustics_reference_transports import ring_scene

from caustic_addon.bake import bake_caustics
from caustic_addon.core.scene import BakeSettings

RAYS, SIZE, PHOTONS = 256, 128, 1024  # the command line's 2 rays per texel (512 into 256)
LIT, DARK = 0.05, 0.01  # of the median lit irradiance


def grow(mask, k=1):
    """``mask`` dilated by ``k`` texels (8-neighbourhood)."""
    out = mask.copy()
    for _ in range(k):
        g = out.copy()
        g[1:] |= out[:-1]
        g[:-1] |= out[1:]
        g[:, 1:] |= out[:, :-1]
        g[:, :-1] |= out[:, 1:]
        g[1:, 1:] |= out[:-1, :-1]
        g[:-1, :-1] |= out[1:, 1:]
        g[1:, :-1] |= out[:-1, 1:]
        g[:-1, 1:] |= out[1:, :-1]
        out = g
    return out


def outside(a, b, median):
    """Texels lit in ``a`` farther than one texel from any texel of ``b`` that is not dark."""
    return (a > LIT * median) & ~grow(b > DARK * median)


@pytest.fixture(scope="module")
def scene_and_reference():
    sc = ring_scene()
    img = Reference(sc, SIZE).run(PHOTONS, seed=1, channels=(1,)).images[0, ..., 1]
    return sc, img


@pytest.mark.parametrize("backend", ["numpy", "moderngl"])
def test_ring_reflection_border_is_where_the_photon_trace_puts_it(scene_and_reference, backend):
    sc, ref = scene_and_reference
    r = bake_caustics(sc, BakeSettings(rays=RAYS, size=SIZE), backend)
    bake = np.asarray(r.image)[..., 1]
    median = float(np.median(ref[ref > 0]))
    lit = (ref > LIT * median).sum()
    assert lit > 0.5 * SIZE * SIZE  # the cardioid, the fans and the disc inside: most of the table
    extra, missing = outside(bake, ref, median), outside(ref, bake, median)
    assert extra.sum() == 0, (backend, r.backend, np.argwhere(extra)[:10].tolist())
    assert missing.sum() == 0, (backend, r.backend, np.argwhere(missing)[:10].tolist())
    # and the light in it agrees: the flux to the reference's photon noise (2 x 1024^2: ~3%)
    assert abs(bake.sum() / ref.sum() - 1) < 0.01

"""More hard cases against the photon trace: IOR < 1 (a bubble) and grazing light.

Both spread the light over a large receiver, so the photons per texel are few: these compare
at 32^2 texels (256^2 rays, 2 x 1448^2 photons) to keep the reference's noise under a third of
the 1% target.
"""

import numpy as np
import pytest
from test_caustics_reference import TARGET, check_books, compare

from caustic_addon.core import caustic_scenes as cs
from caustic_addon.core.scene import CausticScene, Light


@pytest.mark.xfail(
    strict=True,
    reason="two-surface transport (issue 11, branch paths11): light meeting the bubble beyond its "
    "critical angle is totally reflected at entry; the bake drops it (books it as lost), the "
    "reference follows it and 1.1 W of 7 W lands on the floor (25% L1)",
)
def test_ior_below_one_a_bubble():
    sc = cs.sphere_scene("POINT", segments=96, rings=48, ior=0.75, half=2.0)
    r, err, noise, books = compare(sc, size=32, photons=1448)
    print(f"bubble: L1 {err:.4f}, reference noise {noise:.4f}")
    assert noise < TARGET / 3
    assert err < TARGET
    check_books(r, books)


def test_grazing_sun():
    glass = cs.sphere_scene("SUN", segments=96, rings=48, height=0.6).glasses
    a = np.radians(75)
    light = Light("SUN", direction=(0, np.sin(a), -np.cos(a)), strength=1.0)
    sc = CausticScene(glass, light, cs.plane_receiver(center=(0, 2.0, 0), half=(1.5, 3.0)))
    r, err, noise, books = compare(sc, size=32, photons=1448)
    print(f"grazing: L1 {err:.4f}, reference noise {noise:.4f}")
    assert noise < TARGET / 3
    assert err < TARGET
    check_books(r, books)

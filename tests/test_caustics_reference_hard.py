"""Hard cases against the photon trace: the receiver cutting the fold ring, TIR in a prism.

Same protocol as test_caustics_reference.py (256^2 rays; 64^2 texels and 2 x 1448^2 photons for
the fold, 32^2 texels and 2 x 1024^2 photons for the prism; the reference's noise is measured and
must stay under a third of the 1% target).
"""

import numpy as np
import pytest
from test_caustics_reference import TARGET, check_books, compare

from caustic_addon.core import caustic_scenes as cs
from caustic_addon.core.scene import CausticScene, Glass, Light


def test_receiver_cutting_the_fold_ring_before_the_focus():
    # the ball lens focuses ~0.98 m below its centre; the receiver at 0.85 m cuts the caustic's
    # fold ring, where per-ray intensities interpolated would overshoot (issue 4: 10.7% L1)
    sc = cs.sphere_scene("POINT", segments=96, rings=48, height=0.85)
    r, err, noise, books = compare(sc)
    print(f"fold: L1 {err:.4f}, reference noise {noise:.4f}")
    assert noise < TARGET / 3
    assert err < TARGET
    check_books(r, books)


@pytest.mark.xfail(
    strict=True,
    reason="two-surface transport (issue 11, branch paths11): the bake drops the light that total "
    "internal reflection keeps in the prism, the reference follows it to the floor (17% L1)",
)
def test_total_internal_reflection_in_a_prism_is_followed():
    v, f, n = cs.prism(length=1.2, side=0.5, center=(0, 0, 0.8))
    light = Light("SUN", direction=(0, 0.5, -1.0), strength=1.0)
    sc = CausticScene([Glass(v, f, n, ior=1.5)], light, cs.plane_receiver(half=(2.0, 2.0)))
    r, err, noise, books = compare(sc, size=32, photons=1024)
    print(f"prism: L1 {err:.4f}, reference noise {noise:.4f}")
    assert noise < TARGET / 3
    assert err < TARGET
    check_books(r, books)
    assert np.isfinite(r.image).all()

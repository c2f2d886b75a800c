"""The caustic bake against the independent photon trace (tests/caustic_reference.py).

Glass UV spheres of 96 x 48 faces over a plane, the reference tracing the same triangle mesh.
To fit a unit test on two cores the comparison runs at 256^2 rays into 64^2 texels with 2 x 1448^2
stratified photons for the ball lens focusing on the receiver, and into 32^2 texels with 2 x 1024^2
photons for the other scenes (the benchmark measures 512^2 rays into 256^2 texels against 67M
photons).
The reference's own noise is measured from its two independent halves and must stay below a
third of the 1% target, so an error near the target is the bake's, not the reference's.
"""

import pytest
from caustic_reference import Reference, rel_l1

from caustic_addon.bake import bake_caustics
from caustic_addon.core import caustic_scenes as cs
from caustic_addon.core.scene import BakeSettings

RAYS, SIZE, PHOTONS = 256, 64, 1448
TARGET = 0.01


def compare(scene, rays=RAYS, size=SIZE, photons=PHOTONS, channel=1):
    """The bake's image against the mean of two independent photon halves, and that mean's noise
    (L1(a - b) / 2 / L1(mean)); the reference's books are the halves' mean (a dict per book)."""
    ref = Reference(scene, size)
    pair, noise = ref.pair(photons, seed=1, channels=(channel,))
    r = bake_caustics(scene, BakeSettings(rays=rays, size=size))
    return r, rel_l1(r.image[..., channel], pair.images[0, ..., channel]), noise[channel], pair.books[channel]


def check_books(r, books):
    # landed on the texture: bake vs photons, within 1%
    assert abs(r.flux_received / books["received"] - 1) < 0.01
    # books: paths11 makes these count (emitted becomes the light's flux into the ray frustum;
    # today it is the flux of the ray triangles on the glass = the photons' flux that met glass)
    assert abs(r.flux_emitted / (books["emitted"] - books["missed_glass"]) - 1) < 0.01
    assert abs(r.flux_received + r.flux_dropped + r.flux_lost - r.flux_emitted) < 1e-9 * r.flux_emitted


@pytest.mark.parametrize(
    "kind",
    [
        "POINT",  # the default ball lens focuses (a cusp) on the receiver itself
        "SUN",
    ],
)
def test_glass_sphere_matches_the_exact_trace(kind):
    sc = cs.sphere_scene(kind, segments=96, rings=48, height=1.0 if kind == "POINT" else 0.9)
    r, err, noise, books = compare(sc) if kind == "POINT" else compare(sc, size=32, photons=1024)
    assert noise < TARGET / 3, noise
    print(f"{kind}: L1 {err:.4f}, reference noise {noise:.4f}")
    assert err < TARGET, (err, noise)
    check_books(r, books)

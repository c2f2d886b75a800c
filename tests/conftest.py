"""Suite-wide settings.

The photon reference (caustic_reference.py) is deterministic for a seed: its images are kept in
``build/reference-cache`` (keyed by the reference's source, numpy's and Embree's versions, the
scene and the arguments), so a rerun, or CI's second suite under bpy 4.2, does not trace the same
photons again. Only the tests set this; benchmarks time the reference and never read a cache.
``CAUSTIC_REFERENCE_CACHE=`` (empty) turns it off.
"""

import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
os.environ.setdefault("CAUSTIC_REFERENCE_CACHE", os.path.join(ROOT, "build", "reference-cache"))


@pytest.fixture
def broken_fresnel(monkeypatch):
    """The CPU optics' Fresnel transmission at 0.3x of the truth, reflection as it is (R + T != 1):
    energy is no longer conserved at an interface, which the flux books must show."""
    from caustic_addon.core import optics

    real = optics.fresnel_dielectric

    def broken(d, n, eta):
        R, T, tir = real(d, n, eta)
        return R, 0.3 * T, tir

    monkeypatch.setattr(optics, "fresnel_dielectric", broken)

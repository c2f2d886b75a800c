"""Suite-wide settings.

The photon reference (caustic_reference.py) is deterministic for a seed: its images are kept in
``build/reference-cache`` (keyed by the reference's source, numpy's and Embree's versions, the
scene and the arguments), so a rerun, or CI's second suite under bpy 4.2, does not trace the same
photons again. Only the tests set this; benchmarks time the reference and never read a cache.
``CAUSTIC_REFERENCE_CACHE=`` (empty) turns it off.
"""

import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
os.environ.setdefault("CAUSTIC_REFERENCE_CACHE", os.path.join(ROOT, "build", "reference-cache"))

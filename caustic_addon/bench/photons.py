"""Exact references and the photon-histogram baseline, both from the tests' photon tracer.

The tracer is ``tests/caustic_reference.py`` (the caustics tests' independent exact trace of
docs/TRANSPORT.md: its own light model, Embree scene, Snell, Fresnel and medium stack, every surface
and TIR followed, stratified jittered photons histogrammed into texels).
It is loaded from the repository's ``tests/`` folder rather than copied, so the report, the tests
and the caustics benchmark share one reference.

* :func:`exact_reference` traces two independent halves of ``m x m`` photons each; the reference
  image is their mean, and its noise is estimated from their difference:
  ``noise(mean) = L1(a - b) / 2 / L1(mean)`` (each half's noise is ``L1(a - b) / sqrt 2``, and
  the mean of two independent halves has ``1 / sqrt 2`` of that). The photon count grows until
  that is below the target (0.5 % by default) or a time budget runs out; the report states it.
* :class:`PhotonHistogram` is the baseline an artist's light tracer computes: ``m x m`` photons
  traced exactly and binned per texel; plain (independent random photons, the paper's photon
  mapping without a gather filter, ``stratified=False``) or stratified (one jittered photon per
  cell of an m x m grid over the light's cone: the stronger variant, noise ~ K^-3/4 per texel).
  Its seconds are the whole :meth:`Reference.image` call (light sampling, one Embree
  traversal per surface met, Snell/Fresnel, the histogram), after the Embree scene is built (as the bake's
  timings include its own build, this favours the baseline slightly).
"""

from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path

import numpy as np

__all__ = ["load_reference_module", "exact_reference", "PhotonHistogram", "rel_l1"]


def load_reference_module():
    """``tests/caustic_reference.py`` as a module (ImportError with the path if it is missing)."""
    name = "caustic_reference"
    if name in sys.modules:
        return sys.modules[name]
    path = Path(__file__).resolve().parents[2] / "tests" / "caustic_reference.py"
    if not path.exists():
        raise ImportError(f"the exact photon-trace reference {path} is missing")
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def rel_l1(a, b) -> float:
    """Relative L1 error ``sum |a - b| / sum |b|`` (b the reference)."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    return float(np.abs(a - b).sum() / max(np.abs(b).sum(), 1e-300))


def exact_reference(scene, size, m=1024, target=0.005, budget_s=120.0, max_m=16384, seed=1000, log=print):
    """Reference image (size, size) [W/m^2] of the green channel, its noise, photons and seconds.

    Starts at ``m`` photons per axis per half; while the noise is above ``target`` and the time
    spent is under ``budget_s``, it predicts the count that reaches the target from the noise's
    fall measured so far (N^-3/4 until two points exist), traces again with fresh seeds, and
    keeps the last (largest) pair.
    """
    cr = load_reference_module()
    ref = cr.Reference(scene, size, cache=False)
    t0 = time.perf_counter()
    hist = []
    while True:
        t1 = time.perf_counter()
        a, _ = ref.image(m, seed=seed)
        b, _ = ref.image(m, seed=seed + 1)
        seed += 2
        a, b = a[1], b[1]
        mean = 0.5 * (a + b)
        noise = float(np.abs(a - b).sum() / 2.0 / max(mean.sum(), 1e-300))
        hist.append((m * m, noise))
        last = time.perf_counter() - t1
        spent = time.perf_counter() - t0
        log(f"    reference: 2 x {m}^2 photons, noise {100 * noise:.2f}% L1 ({last:.0f} s)")
        if noise <= target or m >= max_m:
            break
        slope = -0.75
        if len(hist) >= 2:
            (n0, e0), (n1, e1) = hist[-2], hist[-1]
            if e1 < e0:
                slope = float(np.clip(np.log(e1 / e0) / np.log(n1 / n0), -1.0, -0.4))
        n_next = m * m * (noise / target) ** (1.0 / -slope) * 1.1
        m_next = int(min(max_m, 2.5 * m, np.sqrt(n_next)))
        if spent + last * (m_next / m) ** 2 > budget_s:
            log(f"    reference: stopping, 2 x {m_next}^2 photons would pass the {budget_s:.0f} s budget")
            break
        m = m_next
    return {
        "image": mean,
        "noise": noise,
        "photons": 2 * m * m,
        "m": m,
        "seconds": time.perf_counter() - t0,
        "target": target,
    }


class PhotonHistogram:
    """The photon-histogram baseline on ``scene`` at ``size`` x ``size`` texels."""

    def __init__(self, scene, size, stratified=False):
        self.ref = load_reference_module().Reference(scene, size, cache=False)
        self.stratified = bool(stratified)

    def run(self, m, seed=0):
        t0 = time.perf_counter()
        if self.stratified:
            imgs, _ = self.ref.image(m, seed=seed)
        else:
            imgs, _ = self.ref.image(m, seed=seed, stratified=False)
        return imgs[1], time.perf_counter() - t0

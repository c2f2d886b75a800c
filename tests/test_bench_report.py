"""The benchmark report: a smoke run of the generator (tiny mode), its interpolation, determinism."""

import re
from pathlib import Path

import numpy as np
import pytest

from caustic_addon.bake import bake_caustics
from caustic_addon.bench import report, scenes
from caustic_addon.core import caustic_scenes as cs
from caustic_addon.core.scene import BakeSettings


def test_still_scene_baked_twice_is_bitwise_identical():
    sc = cs.sphere_scene("POINT", segments=32, rings=16)
    a = bake_caustics(sc, BakeSettings(rays=48, size=32))
    b = bake_caustics(sc, BakeSettings(rays=48, size=32))
    assert a.image.any()
    assert np.array_equal(a.image, b.image)
    # a turned glass is a different image (the check above is not vacuous), turning back restores it
    c = bake_caustics(scenes.rotate_glass(sc, 0.3), BakeSettings(rays=48, size=32))
    assert not np.array_equal(a.image, c.image)
    d = bake_caustics(scenes.rotate_glass(scenes.rotate_glass(sc, 0.3), -0.3), BakeSettings(rays=48, size=32))
    assert np.abs(d.image - a.image).max() <= 1e-4 * a.image.max()


def test_curve_interpolation_is_log_log():
    curve = [(1.0, 0.1), (4.0, 0.025), (16.0, 0.00625)]  # error ~ 1 / t
    e, kind = report.error_at_time(curve, 2.0)
    assert kind == "=" and np.isclose(e, 0.05)
    assert report.error_at_time(curve, 0.5) == (None, "-")
    e, kind = report.error_at_time(curve, 32.0)  # past the end: the tail's power law
    assert kind == "~" and np.isclose(e, 0.003125)
    t, kind = report.time_to_error(curve, 0.05)
    assert kind == "=" and np.isclose(t, 2.0)
    assert report.time_to_error(curve, 0.2) == (1.0, "<=")
    t, kind = report.time_to_error(curve, 0.001)
    assert kind == "~" and np.isclose(t, 100.0)
    # a stalled curve (a biased estimator) is not extrapolated: a lower bound only
    flat = [(1.0, 0.5), (4.0, 0.48), (16.0, 0.47)]
    assert report.time_to_error(flat, 0.01) == (16.0, ">")
    assert report.error_at_time(flat, 100.0) == (None, "-")
    n = np.array([1e3, 1e4, 1e5, 1e6])
    assert np.isclose(report.loglog_slope(n, 3 * n**0.8), 0.8)


def test_subdivision_quadruples_faces_and_keeps_the_surface():
    V, F, _ = cs.uv_sphere(1.0, 16, 8)
    V2, F2 = scenes.subdivide(V, F)
    assert len(F2) == 4 * len(F)
    # closed mesh: V - E + F = 2 before and after
    e = np.unique(np.sort(np.concatenate([F2[:, [0, 1]], F2[:, [1, 2]], F2[:, [2, 0]]]), axis=1), axis=0)
    assert len(V2) - len(e) + len(F2) == 2
    # the new vertices are edge midpoints: inside the sphere, not on it
    r = np.linalg.norm(V2[len(V) :], axis=1)
    assert (r < 1).all() and (r > 0.9).all()


def test_cycles_units_match_by_the_physics():
    pytest.importorskip("bpy")
    from caustic_addon.bench import cycles_ref

    # README: "units matched by E = pi L, checked on the bare floor to 0.01%". Measured at 64
    # samples, 16^2 texels: ratio - 1 = -8.4e-6 (point, radius 0.02 m) and -1.2e-7 (sun), texel
    # L1 9.9e-5 and 4.7e-6 (Cycles' sampling of the pixel and the light; its seed is fixed)
    for name, l1_tol in (("sphere-point", 3e-4), ("sphere-sun30", 2e-5)):
        ratio, l1, _ = cycles_ref.unit_check(scenes.make_scene(name), size=16, samples=64)
        assert abs(ratio - 1) < 1e-4, (name, ratio)
        assert l1 < l1_tol, (name, l1)


def test_report_generator_tiny(tmp_path):
    pytest.importorskip("matplotlib")
    md = tmp_path / "benchmarks.md"
    assert report.main(["--tiny", "--out", str(md)]) == 0
    text = md.read_text()
    for section in (
        "## Machine and versions",
        "## Headlines",
        "## Caustics: error against time",
        "### sphere-point",
        "## Temporal coherence",
        "## Growth",
        "## Curvature",
    ):
        assert section in text, section
    for what in ("CPU", "memory", "numpy", "bpy", "Command: `python -m caustic_addon bench"):
        assert what in text, what
    # every method has rows with a time and an error
    for meth in ("ours (numpy)", "photon histogram", "Cycles MNEE", "Cycles path tracing"):
        assert re.search(rf"\| {re.escape(meth)} \| [^|]+ \| 1 \| [0-9.]+ m?s", text), meth
    assert "bitwise identical" in text and "NOT identical" not in text
    pngs = re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", text)
    assert len(pngs) >= 5
    for p in pngs:
        f = md.parent / p
        assert f.exists(), p
        assert 1000 < f.stat().st_size < 300_000, (p, f.stat().st_size)
    assert Path(md.parent / "benchmarks").is_dir()

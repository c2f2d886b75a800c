"""The bake's limits and fallbacks: a texture the machine cannot hold, the spread of corner shares."""

import numpy as np
import pytest

from caustic_addon.core import caustic_scenes as cs
from caustic_addon.core import caustics as C
from caustic_addon.core import transport as tp
from caustic_addon.core.scene import BakeSettings, SceneError


def test_a_texture_the_machine_cannot_hold_is_one_sentence_before_any_ray():
    calls = []

    def trace_rays(o, d, channel):
        calls.append(o.shape[0])
        raise AssertionError("traced")

    with pytest.raises(SceneError) as exc:
        C.bake_caustics(
            cs.sphere_scene(segments=16, rings=8), BakeSettings(rays=64, size=100_000), trace_rays=trace_rays
        )
    msg = str(exc.value)
    assert "100000 x 100000" in msg and "GiB" in msg and "smaller size" in msg
    assert "\n" not in msg and calls == []


def _landed(uv, keys):
    """Records of rays landed at ``uv`` (UV) on receiver 0, island 0, each on the path of its one
    event code in ``keys``."""
    rec = tp.PathRecord.empty(len(uv))
    rec.fate[:] = tp.LANDED
    rec.receiver[:] = 0
    rec.island[:] = 0
    rec.uv[:] = uv
    rec.weight[:] = 1.0
    rec.n_events[:] = 1
    rec.events[:, 0] = keys
    return rec


def _points(uv, keys):
    """A _Points of rays at (s, t) corners of one triangle, each landed at ``uv`` (texels / size)
    on its own path (``keys``: an event code per ray)."""
    rec = _landed(uv, keys)
    pts = np.array([[-0.5, -0.5], [0.5, -0.5], [-0.5, 0.5]])[: len(uv)]
    return C._Points(pts, rec, rec.key())


def _shares(
    mag, size=64, uv=((0.25, 0.25), (0.75, 0.25), (0.5, 0.75)), keys=(8, 16, 16), jac=None, islands=(0, 0, 0)
):
    from caustic_addon.core.scene import Light

    frame = C.LightFrame("ORTHOGRAPHIC", np.zeros(3), np.eye(3)[0], np.eye(3)[1], np.eye(3)[2], 1.0)
    light = Light("SUN", direction=(0, 0, -1.0), strength=1.0)
    acc = C._Acc(
        flux=np.zeros((1, size, size, 3)),
        books={k: np.zeros(3) for k in C.BOOK_LINES},
        approx=np.zeros(3),
        off_texture=np.zeros((1, 3)),
    )
    # paths landing apart (no cut, no whole deposit): a third of the flux per corner
    P = _points(np.array(uv) + 0.5 / size, list(keys))
    P.base.island[:] = islands
    C._corner_shares(acc, frame, light, size, np.ones(3), P, np.array([[0, 1, 2]]), "exact", mag, jac)
    return acc, light


def test_corner_shares_spread_over_the_landing_area_of_their_third():
    size = 64
    # the triangle's (s, t) area is 0.5: a third lands on mag x 0.5 / 3 texels^2
    mag = np.full(3, 6.0)  # 1 texel^2 per share at 1x: a square of SHARE_SCALE texels a side
    acc, light = _shares(mag, size)
    img = acc.flux[0, ..., 1]
    F = 0.5 * light.strength  # the sun's flux through the triangle's window (S x area)
    assert img.sum() == pytest.approx(F, rel=1e-12) and acc.approx[1] == pytest.approx(F, rel=1e-12)
    side = C.SHARE_SCALE * np.sqrt(6.0 * 0.5 / 3)
    for c in ([0.25, 0.25], [0.75, 0.25], [0.5, 0.75]):
        x, y = (np.array(c) * size).astype(int)
        block = img[y - 4 : y + 4, x - 4 : x + 4]
        assert block.sum() == pytest.approx(F / 3, rel=1e-9)
        # uniform over a square of ``side`` texels: its peak texel holds F/3 / side^2
        assert block.max() == pytest.approx(F / 3 / side**2, rel=1e-9)
    # unknown magnification: the one-texel tent (each share within 2 x 2 texels)
    acc, _ = _shares(None, size)
    assert (acc.flux[0, ..., 1] > 0).sum() <= 12 and acc.flux[0, ..., 1].sum() == pytest.approx(F, rel=1e-12)
    # and never wider than SHARE_TEXELS on a side
    acc, _ = _shares(np.full(3, 1e6), size)
    assert acc.flux[0, ..., 1].max() == pytest.approx(F / 3 / C.SHARE_TEXELS**2, rel=1e-9)


def test_where_three_paths_meet_shares_spread_over_their_landings_box():
    from caustic_addon.core.raster import splat_boxes

    size, mag = 64, np.full(3, 6.0)  # alone, a square of SHARE_SCALE texels a side (as above)
    F = 0.5 * 1.0
    # three paths landing far apart: boxes of SHARE_TEXELS a side, where two paths gave SHARE_SCALE
    acc, _ = _shares(mag, size, keys=(8, 16, 24))
    img = acc.flux[0, ..., 1]
    assert img.sum() == pytest.approx(F, rel=1e-12) and acc.approx[1] == pytest.approx(F, rel=1e-12)
    assert img.max() == pytest.approx(F / 3 / C.SHARE_TEXELS**2, rel=1e-9)
    # ... each holding its own landing, inside the box around all three: nothing outside it
    lo, hi = (np.array([0.25, 0.25]) + 0.5 / size) * size, (np.array([0.75, 0.75]) + 0.5 / size) * size
    yy, xx = np.mgrid[:size, :size] + 0.5
    assert img[(xx < lo[0] - 0.5) | (xx > hi[0] + 0.5) | (yy < lo[1] - 0.5) | (yy > hi[1] + 0.5)].max() == 0
    # landings 6 and 16 texels apart (over SPREAD_TEXELS): boxes 6 texels wide and SHARE_TEXELS
    # (8) high, each shifted inside the 6 x 16 box around the three to hold its own landing
    uv = np.array([[0.25, 0.25], [0.25 + 6 / size, 0.25], [0.25, 0.25 + 16 / size]])
    acc, _ = _shares(mag, size, uv=uv, keys=(8, 16, 24))
    o = (uv[0] + 0.5 / size) * size
    centres = o + np.array([[3.0, 4.0], [3.0, 4.0], [3.0, 12.0]])
    want, _ = splat_boxes(centres, np.tile([6.0, 8.0], (3, 1)), np.full((3, 3), F / 3), size, size)
    assert np.hypot(6, 16) > C.SPREAD_TEXELS and C.SHARE_TEXELS == 8
    assert np.allclose(acc.flux[0], want, rtol=0, atol=1e-12 * F)
    # two paths: squares centred on each landing, as before
    acc, _ = _shares(mag, size, uv=uv, keys=(8, 16, 16))
    assert not np.allclose(acc.flux[0], want, rtol=0, atol=1e-6 * F)
    side = C.SHARE_SCALE * np.sqrt(6.0 * 0.5 / 3)
    assert acc.flux[0, ..., 1].max() == pytest.approx(F / 3 / side**2, rel=1e-9)
    # three paths landing within SPREAD_TEXELS (4 and 3 texels apart): squares as for two
    near = np.array([[0.25, 0.25], [0.25 + 4 / size, 0.25], [0.25, 0.25 + 3 / size]])
    a3, _ = _shares(mag, size, uv=near, keys=(8, 16, 24))
    a2, _ = _shares(mag, size, uv=near, keys=(8, 16, 16))
    assert np.array_equal(a3.flux, a2.flux)


def test_corner_shares_land_as_their_third_through_their_own_paths_map():
    from caustic_addon.core.raster import splat_exact

    size, mag, F = 64, np.full(3, 6.0), 0.5
    uv = np.array([[0.25, 0.25], [0.75, 0.25], [0.5, 0.75]])
    jac = np.tile(np.diag([4.0, 6.0]), (3, 1, 1))  # texels per unit of (s, t), each corner's path
    acc, _ = _shares(mag, size, uv=uv, keys=(8, 16, 24), jac=jac)
    img = acc.flux[0, ..., 1]
    assert img.sum() == pytest.approx(F, rel=1e-12) and acc.approx[1] == pytest.approx(F, rel=1e-12)

    def thirds(uv):
        """Corner k's third (from it to its edges' midpoints and the centroid) mapped from its landing."""
        st = np.array([[-0.5, -0.5], [0.5, -0.5], [-0.5, 0.5]])
        want = np.zeros((size, size))
        for k in range(3):
            a, b, d = st[k], st[(k + 1) % 3], st[(k + 2) % 3]
            q = np.array([a, (a + b) / 2, (a + b + d) / 3, (a + d) / 2]) - a
            q = q @ jac[k].T + (uv[k] + 0.5 / size) * size
            want += splat_exact(np.stack([q[[0, 1, 2]], q[[0, 2, 3]]]), np.full(2, F / 6), size, size)
        return want

    assert np.allclose(img, thirds(uv), rtol=0, atol=1e-12)
    # landings within FALLBACK_TEXELS: the maps still (not the whole triangle between the landings)
    close = np.array([[0.25, 0.25], [0.25 + 1 / size, 0.25], [0.25, 0.25 + 1 / size]])
    assert np.hypot(1, 1) <= C.FALLBACK_TEXELS
    acc, _ = _shares(mag, size, uv=close, keys=(8, 16, 24), jac=jac)
    assert np.allclose(acc.flux[0, ..., 1], thirds(close), rtol=0, atol=1e-12)
    # a map that spreads far: the third at most SHARE_TEXELS across, about its landing
    acc, _ = _shares(mag, size, uv=uv, keys=(8, 16, 24), jac=np.tile(np.diag([1e3, 1e3]), (3, 1, 1)))
    corner0 = acc.flux[0, : size // 2 + 4, : size // 2 + 4, 1]
    rows, cols = np.nonzero(corner0 > 1e-12 * corner0.max())  # (the raster's prefix sums leave 1e-17s)
    assert np.ptp(cols) <= C.SHARE_TEXELS + 1 and np.ptp(rows) <= C.SHARE_TEXELS + 1
    # corners on two receiver islands (a receiver's edge, another receiver in front): no maps
    two, _ = _shares(mag, size, uv=uv, keys=(8, 16, 24), jac=jac, islands=(0, 0, 1))
    plain, _ = _shares(mag, size, uv=uv, keys=(8, 16, 24), islands=(0, 0, 1))
    assert np.array_equal(two.flux, plain.flux) and not np.allclose(two.flux, acc.flux)
    # a corner whose path has no map: the triangle's shares as without maps
    jac[1] = np.nan
    with_gap, _ = _shares(mag, size, uv=uv, keys=(8, 16, 24), jac=jac)
    without, _ = _shares(mag, size, uv=uv, keys=(8, 16, 24))
    assert np.array_equal(with_gap.flux, without.flux)


def test_landing_maps_are_the_single_path_triangles_affine_maps():
    # landing (texels) u = 2 s + 1 t, v = 3 t (plus a constant): the map [[2, 1], [0, 3]] per unit
    P = _points(np.array([[0.1, 0.1], [0.3, 0.1], [0.2, 0.4]]), [8, 8, 8])
    mag, sums = C._magnification(P, np.array([[0, 1, 2]]), 10)
    assert np.allclose(C._jacobians(sums), [[2.0, 1.0], [0.0, 3.0]])
    assert np.allclose(mag, 6.0)  # |det|


def test_magnification_is_landing_area_over_parameter_area():
    P = _points(np.array([[0.1, 0.1], [0.3, 0.1], [0.1, 0.4]]), [8, 8, 8])
    mag, _ = C._magnification(P, np.array([[0, 1, 2]]), 10)
    # landing triangle (texels): legs 2 and 3 -> area 3; (s, t) triangle: legs 1, 1 -> area 0.5
    assert np.allclose(mag, 6.0)


def test_plane_receivers_skipped_only_where_their_hit_could_not_be_nearest():
    rec = tp.prepare_receivers([cs.plane_receiver(half=(1.0, 1.0))])
    rng = np.random.default_rng(3)
    n = 4000
    p = rng.uniform(-1.5, 1.5, (n, 3)) + [0, 0, 1.0]
    d = rng.normal(size=(n, 3))
    d[: n // 4, 2] = 0.0  # some parallel to the plane
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    full = rec.tracer.intersect(p, d, offset=1e-7, smooth=False)
    tg = np.where(rng.random(n) < 0.5, rng.uniform(0, 3, n), np.inf)
    tg[:50] = np.where(full["hit"][:50], full["t"][:50], 1.0)  # ties with the receiver
    got = tp._receiver_hits(rec, p, d, tg, 1e-7, 1.0)
    skipped = ~got["hit"] & full["hit"]
    assert skipped.any()  # it does skip some
    # wherever the receiver could be nearest (up to the glass hit), the hits are the same
    near = full["hit"] & (full["t"] <= tg + 1e-6)
    assert not (skipped & near).any()
    for k in ("hit", "t", "prim", "b", "p", "ng"):
        assert np.array_equal(got[k][near | got["hit"]], full[k][near | got["hit"]]), k


def test_splat_boxes_is_the_exact_coverage_of_the_boxes():
    from caustic_addon.core.raster import inside_fraction, splat_boxes, splat_exact

    rng = np.random.default_rng(1)
    m = 300
    c, side, w = rng.uniform(-3, 35, (m, 2)), rng.uniform(0.1, 8, m), rng.uniform(0, 1, (m, 3))
    img, off = splat_boxes(c, np.stack([side, side], axis=1), w, 32, 30)
    h = 0.5 * side[:, None]
    q = np.stack([c + np.c_[-h, -h], c + np.c_[h, -h], c + np.c_[h, h], c + np.c_[-h, h]], 1)
    tri, ww = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]]), np.concatenate([w, w]) * 0.5
    assert np.abs(img - splat_exact(tri, ww, 32, 30)).max() < 1e-12
    assert np.allclose(off, (ww * (1 - inside_fraction(tri, 32, 30))[:, None]).sum(0), atol=1e-10)
    assert off.min() > 0 and np.allclose(img.sum(axis=(0, 1)) + off, w.sum(0))


def test_splat_boxes_of_zero_width_are_lines_with_their_whole_weight():
    from caustic_addon.core.raster import splat_boxes

    # a 5.3 x 0 box and a 0 x 4.5 box inside the grid, a 6 x 0 one half off its left edge
    c = np.array([[27.54, 15.46], [10.25, 8.0], [0.0, 3.5]])
    sides = np.array([[5.3, 0.0], [0.0, 4.5], [6.0, 0.0]])
    img, off = splat_boxes(c, sides, np.eye(3), 32, 30)
    assert np.allclose(img.sum(axis=(0, 1)), [1.0, 1.0, 0.5], rtol=0, atol=1e-12)
    assert np.allclose(off, [0.0, 0.0, 0.5], rtol=0, atol=1e-12)
    assert np.allclose(img[15, 25:30, 0], 1 / 5.3) and img[14, :, 0].max() == img[16, :, 0].max() == 0
    assert np.allclose(img[8:10, 10, 1], 1 / 4.5) and img[:, 9, 1].max() == 0
    # boxes a billionth of a texel thin across a texel edge (of a row, of a column): their whole
    # weight, split between the two by where the edge cuts them
    c = np.array([[12.3, 7.0 + 2.5e-10], [20.0 - 2.5e-10, 14.6]])
    sides = np.array([[5.0, 1e-9], [1e-9, 6.0]])
    img, off = splat_boxes(c, sides, np.eye(2), 32, 30)
    assert np.allclose(img.sum(axis=(0, 1)), 1.0, rtol=0, atol=1e-15) and np.abs(off).max() < 1e-15
    assert img[7, 12, 0] / img[6, 12, 0] == pytest.approx(3.0, rel=1e-5)
    assert img[14, 20, 1] / img[14, 19, 1] == pytest.approx(1 / 3.0, rel=1e-5)


def test_the_clip_reaches_the_mixed_leaves_that_carry_most_equal_ones_together():
    from caustic_addon.core.refine import _clip_reach

    carried = np.array([1.0, 8.0, 4.0, 4.0, 4.0, 2.0])
    assert list(_clip_reach(carried, 1)) == [False, True, False, False, False, False]
    # the count ends inside the group of the three equal leaves: all three are reached
    assert list(_clip_reach(carried, 2)) == [False, True, True, True, True, False]
    assert list(_clip_reach(carried, 4)) == [False, True, True, True, True, False]
    assert list(_clip_reach(carried, 5)) == [False, True, True, True, True, True]
    assert not _clip_reach(carried, 0).any() and _clip_reach(carried, 99).all()


def _striped_trace(stripes):
    """A trace of the light's (s, t) square whose rays land at (s, t) itself, on paths that change
    across ``stripes`` equal stripes in s (many: a scanned mesh's fragmented paths)."""

    def trace(s, t):
        uv = np.stack([0.5 + 0.4 * s, 0.5 + 0.4 * t], axis=1)
        return _landed(uv, np.floor((s + 1) * stripes / 2).astype(np.int64))

    return trace


def _area_flux(st):
    """Emitted flux of triangles in (s, t): their area times a density that differs everywhere
    (no two cells alike, so that the refinement's groups of equal priority are single cells)."""
    e1, e2 = st[:, 1] - st[:, 0], st[:, 2] - st[:, 0]
    c = st.mean(axis=1)
    return 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]) * (3 + c[:, 0] + 0.37 * c[:, 1])


def test_paths_too_fragmented_to_cut_leave_the_clip_nothing():
    """Where the clip could cut only a few of the mixed cells (their estimated cost over
    ``clip_afford`` times the budget: 40 stripes of paths), the refinement spends the clip's
    reserve itself."""
    from caustic_addon.core.refine import Lattice, RayStore, refine

    budget = 12000

    def traced(afford):
        store = RayStore(Lattice(16, 4, (0, 16, 0, 16)), _striped_trace(40))
        refine(store, 512, 1e-3, budget, _area_flux, clip_cost=30, clip_cap=0.3 * budget, clip_afford=afford)
        return store.traced

    kept, spent = traced(None), traced(0.5)
    assert spent > kept + 0.1 * budget, (kept, spent)  # measured 7500 and 9199


def test_a_ball_keeps_the_clip_its_silhouette_needs(monkeypatch):
    """The ball's mixed cells (its silhouette) cost the clip well under half the budget: the rule
    for fragmented paths never applies, the image is the one without it."""
    sc = cs.sphere_scene(segments=48, rings=24)
    st = BakeSettings(rays=128, size=64)
    with_rule = C.bake_caustics(sc, st).image
    monkeypatch.setattr(C, "CLIP_AFFORD", None)
    assert np.array_equal(C.bake_caustics(sc, st).image, with_rule)

"""The per-ray light transport (core/transport.py) against closed forms, ray by ray.

Each case is a single ray (or a few) whose path can be written down: slabs at normal incidence,
two media touching, a hollow shell, a slab that guides light by total internal reflection,
mirrors, the cap. Every ray's books close (landed weight + what each cause took = 1), and a
Fresnel transmittance broken on purpose breaks that.
"""

import numpy as np

from caustic_addon.core import caustic_scenes as cs
from caustic_addon.core import transport as tp
from caustic_addon.core.scene import Glass


def fresnel_t(n1, n2, cos_i=1.0):
    """Unpolarised Fresnel transmittance from n1 into n2, written from the textbook formulas."""
    s = n1 / n2 * np.sqrt(1 - cos_i**2)
    c = np.sqrt(1 - s * s)
    rs = ((n1 * cos_i - n2 * c) / (n1 * cos_i + n2 * c)) ** 2
    rp = ((n2 * cos_i - n1 * c) / (n2 * cos_i + n1 * c)) ** 2
    return 1 - 0.5 * (rs + rp)


def slab(z0, z1, half=1.0, **kw):
    v, f, n = cs.box([-half, -half, z0], [half, half, z1])
    return Glass(v, f, n, **kw)


def floor():
    return cs.plane_receiver(half=(5.0, 5.0))


def down(n=1, x=0.0, y=0.0, z=5.0):
    o = np.tile([x, y, z], (n, 1)).astype(float)
    d = np.tile([0.0, 0.0, -1.0], (n, 1))
    return o, d


def run(glasses, o, d, channel=1, cap=tp.DEFAULT_CAP, receivers=None):
    G = tp.prepare_glass(glasses)
    R = tp.prepare_receivers(receivers or [floor()])
    rec = tp.trace(G, R, o, d, channel, cap)
    closes = rec.weight + rec.books.sum(axis=1)
    assert np.allclose(closes, 1.0, atol=1e-12), closes
    return rec


def kinds(rec, i=0):
    return [int(c) % 8 for c in rec.events[i, : rec.n_events[i]]]


def test_slab_at_normal_incidence_transmits_t_squared_and_absorbs():
    n, ka, thick = 1.5, 3.0, 0.2
    rec = run([slab(1.0, 1.0 + thick, ior=n, absorption=ka)], *down())
    T = fresnel_t(1.0, n)
    assert rec.fate[0] == tp.LANDED
    assert kinds(rec) == [tp.ENTER, tp.LEAVE]
    assert np.allclose(rec.weight[0], T * T * np.exp(-ka * thick), rtol=1e-12)
    b = dict(zip(tp.BOOKS, rec.books[0], strict=True))
    assert np.allclose(b["fresnel"], (1 - T) + T * np.exp(-ka * thick) * (1 - T), rtol=1e-12)
    assert np.allclose(b["absorbed"], T * (1 - np.exp(-ka * thick)), rtol=1e-12)
    assert np.allclose(rec.uv[0], [0.5, 0.5]) and np.isclose(rec.t_r[0], 1.0)


def test_ior_one_passes_straight_with_no_loss():
    rec = run([slab(1.0, 1.2, ior=1.0)], *down())
    assert kinds(rec) == [tp.PASS, tp.PASS]
    assert np.allclose(rec.weight[0], 1.0) and np.allclose(rec.books[0], 0.0)


def test_colour_once_per_entry():
    rec = run([slab(1.0, 1.2, ior=1.0, color=(0.5, 0.8, 1.0))], *down())
    assert np.allclose(rec.weight[0], [0.5, 0.8, 1.0])
    assert np.allclose(rec.books[0, tp.BOOKS.index("colour")], [0.5, 0.2, 0.0])


def test_water_touching_glass_refracts_by_their_ratio_and_passes_the_inner_wall():
    # a glass slab z in [1, 1.4]; water from z = 0.6 up to 1.2, its top inside the glass wall
    glass = slab(1.0, 1.4, ior=1.5, name="glass")
    water = slab(0.6, 1.2, half=0.9, ior=1.33, name="water")
    rec = run([glass, water], *down(x=0.1))
    # glass top (air -> 1.5), water top inside the glass (1.5 -> 1.33), the glass's bottom
    # inside the water (leaving the glass, the water stays the medium: straight on), water's bottom
    assert kinds(rec) == [tp.ENTER, tp.ENTER, tp.PASS, tp.LEAVE]
    obj = tp.prepare_glass([glass, water]).object_of_patch[rec.events[0, :4] // 8]
    assert list(obj) == [0, 1, 0, 1]
    T = fresnel_t(1.0, 1.5) * fresnel_t(1.5, 1.33) * fresnel_t(1.33, 1.0)
    assert np.allclose(rec.weight[0], T, rtol=1e-12)


def test_water_absorbs_in_its_own_medium_only():
    glass = slab(1.0, 1.4, ior=1.5, absorption=1.0)
    water = slab(0.6, 1.2, half=0.9, ior=1.33, absorption=4.0)
    rec = run([glass, water], *down(x=0.1))
    # inside the glass alone from 1.4 to 1.2 (0.2 m), then the water is the top medium (0.6 m)
    T = fresnel_t(1.0, 1.5) * fresnel_t(1.5, 1.33) * fresnel_t(1.33, 1.0)
    assert np.allclose(rec.weight[0], T * np.exp(-1.0 * 0.2 - 4.0 * 0.6), rtol=1e-12)


def test_hollow_shell_four_surfaces():
    ro, ri = 0.5, 0.4
    vo, fo, no = cs.uv_sphere(ro, 64, 32, center=(0, 0, 1))
    vi, fi, ni = cs.uv_sphere(ri, 64, 32, center=(0, 0, 1))
    v = np.concatenate([vo, vi])
    f = np.concatenate([fo, fi[:, ::-1] + len(vo)])  # inner surface faces the cavity
    n = np.concatenate([no, -ni])
    rec = run([Glass(v, f, n, ior=1.5)], *down(x=1e-3, y=2e-3))
    assert kinds(rec) == [tp.ENTER, tp.LEAVE, tp.ENTER, tp.LEAVE]
    T = fresnel_t(1.0, 1.5)
    assert np.allclose(rec.weight[0], T**4, rtol=1e-4)  # near normal incidence
    assert np.allclose(rec.uv[0], [0.5, 0.5], atol=1e-3)


def test_two_spheres_stacked_both_refract():
    va, fa, na = cs.uv_sphere(0.3, 48, 24, center=(0, 0, 2.0))
    vb, fb, nb = cs.uv_sphere(0.3, 48, 24, center=(0, 0, 1.0))
    rec = run([Glass(va, fa, na, ior=1.5), Glass(vb, fb, nb, ior=1.6)], *down(x=0.05))
    assert kinds(rec) == [tp.ENTER, tp.LEAVE, tp.ENTER, tp.LEAVE]
    G = tp.prepare_glass([Glass(va, fa, na), Glass(vb, fb, nb)])
    assert list(G.object_of_patch[rec.events[0, :4] // 8]) == [0, 0, 1, 1]


def test_slab_guides_light_by_total_internal_reflection_to_its_far_edge():
    # a long thin slab along x; a ray enters its left end face at 50 degrees from the axis (in
    # the x-z plane): inside it runs at 30.7 degrees, meets the top and bottom faces at 59.3
    # degrees (beyond the critical 41.8), is reflected there each time, and leaves the far end
    L, h = 2.0, 0.1
    g = Glass(*cs.box([-L / 2, -0.5, 1.0 - h / 2], [L / 2, 0.5, 1.0 + h / 2]), ior=1.5)
    a = np.radians(50)
    d = np.array([[np.cos(a), 0.0, -np.sin(a)]])
    o = np.array([[-L / 2, 0.0, 1.0]]) - 0.5 * d
    wall = cs.plane_receiver(center=(L / 2 + 0.5, 0, 1.0), half=(2.0, 2.0), z_axis=(-1.0, 0, 0))
    rec = run([g], o, d, receivers=[wall])
    k = kinds(rec)
    assert rec.fate[0] == tp.LANDED
    assert k[0] == tp.ENTER and k[-1] == tp.LEAVE and set(k[1:-1]) == {tp.TIR} and len(k) > 5
    cos_in = np.cos(a)
    cos_t = np.sqrt(1 - (np.sin(a) / 1.5) ** 2)
    T = fresnel_t(1.0, 1.5, cos_in) * fresnel_t(1.5, 1.0, cos_t)
    assert np.allclose(rec.weight[0], T, rtol=1e-9)  # TIR takes nothing


def test_mirror_reflects_with_its_colour_and_cap_ends_a_trapped_path():
    v, f, n = cs.box([-1, -1, 1.0], [1, 1, 1.1])
    mirror = Glass(v, f, n, model="MIRROR", color=(0.9, 0.9, 0.9))
    o, d = down(z=0.5)
    d[:] = [0.0, 0.0, 1.0]  # up into the mirror's bottom face, back down to the floor
    rec = run([mirror], o, d)
    assert kinds(rec) == [tp.MIRROR] and rec.fate[0] == tp.LANDED
    assert np.allclose(rec.weight[0], 0.9)
    # two mirrors facing each other: the ray bounces until the cap
    m2 = Glass(*cs.box([-1, -1, -0.1], [1, 1, 0.0]), model="MIRROR")
    rec = run([mirror, m2], o, d, cap=5, receivers=[cs.plane_receiver(center=(0, 0, -3.0))])
    assert rec.fate[0] == tp.CAP and rec.n_events[0] == 5
    assert np.allclose(rec.books[0, tp.BOOKS.index("cap")], 0.9**3)


def test_fates_missed_glass_direct_and_missed_receiver():
    g = slab(1.0, 1.2, half=0.5)
    o = np.array([[3.0, 0, 5.0], [0, 0, 5.0], [0, 0, 5.0]])
    d = np.array([[0, 0, -1.0], [0, 0, 1.0], [0.0, 0.0, -1.0]])
    rec = run([g], o, d, receivers=[cs.plane_receiver(center=(3.0, 0, 0), half=(0.5, 0.5))])
    # 0: straight onto the floor (direct light); 1: up, nothing (missed glass); 2: through the
    # slab onto the floor's plane past its outline (the affine chart extends it)
    assert list(rec.fate) == [tp.DIRECT, tp.MISSED_GLASS, tp.LANDED]
    assert rec.uv[2, 0] < 0
    up = slab(1.0, 1.2, half=0.5)
    o2 = np.array([[0, 0, 0.5]])
    rec = run([up], o2, np.array([[0, 0, 1.0]]))  # away from the floor's plane
    assert rec.fate[0] == tp.MISSED_RECEIVER


def test_dispersion_picks_the_channel_ior_and_keys_are_paths():
    g = slab(1.0, 1.2, ior=(1.5, 1.6, 1.7))
    for ch, n in enumerate((1.5, 1.6, 1.7)):
        rec = run([g], *down(), channel=ch)
        assert np.allclose(rec.weight[0], fresnel_t(1.0, n) ** 2)
    rec = run([g], *down(3, x=0.1))
    k = rec.key()
    assert k[0] == k[1] == k[2]
    rec2 = run([g], np.array([[0.0, 0.0, 5.0], [2.0, 0.0, 5.0]]), np.array([[0, 0, -1.0]] * 2))
    assert rec2.key()[0] != rec2.key()[1]  # through the slab vs direct light


def test_a_broken_fresnel_transmission_breaks_each_rays_books(broken_fresnel):
    G = tp.prepare_glass([slab(1.0, 1.2)])
    R = tp.prepare_receivers([floor()])
    rec = tp.trace(G, R, *down())
    assert abs((rec.weight + rec.books.sum(axis=1))[0, 1] - 1) > 0.5


def _abcd(surfaces):
    """Paraxial ray-transfer matrix of (gap before, radius, n1, n2) surfaces, in order."""
    M = np.eye(2)
    for gap, R, n1, n2 in surfaces:
        M = np.array([[1.0, gap], [0.0, 1.0]]) @ M
        M = np.array([[1.0, 0.0], [-(n2 - n1) / (R * n2), n1 / n2]]) @ M
    return M


def _axis_crossing(rec):
    o, d = rec.exit_o, rec.exit_d
    return o[:, 2] + d[:, 2] * (-o[:, 0] / d[:, 0])


def _sun_rays(h):
    h = np.asarray(h, float)
    o = np.stack([h, np.zeros_like(h), np.full_like(h, 5.0)], 1)
    return o, np.tile([0.0, 0.0, -1.0], (h.size, 1))


def test_hollow_shell_focuses_where_the_thick_lens_formula_says():
    # parallel light down the axis of a glass shell (outer 0.5 m, inner 0.4 m, n = 1.5, centre
    # at z = 1): four spherical surfaces; the paraxial focus from the ray-transfer matrices
    n, R1, R2, zc = 1.5, 0.5, 0.4, 1.0
    vo, fo, no = cs.uv_sphere(R1, 256, 128, center=(0, 0, zc))
    vi, fi, ni = cs.uv_sphere(R2, 256, 128, center=(0, 0, zc))
    g = Glass(
        np.concatenate([vo, vi]), np.concatenate([fo, fi[:, ::-1] + len(vo)]), np.concatenate([no, -ni])
    )
    M = _abcd([(0, R1, 1, n), (R1 - R2, R2, n, 1), (2 * R2, -R2, 1, n), (R1 - R2, -R1, n, 1)])
    z_focus = (zc - R1) + M[0, 0] / M[1, 0]  # -A/C past the last surface, going down
    h = np.array([0.004, 0.006, 0.008])
    rec = run([g], *_sun_rays(h))
    assert all(kinds(rec, i) == [tp.ENTER, tp.LEAVE, tp.ENTER, tp.LEAVE] for i in range(3))
    z = _axis_crossing(rec)
    # spherical aberration moves the crossing by O(h^2): extrapolate to h = 0 from three heights
    z0 = np.polyval(np.polyfit(h**2, z, 1), 0.0)
    assert abs(z0 - z_focus) < 1e-3 * abs(M[0, 0] / M[1, 0]), (z0, z_focus)
    # the thin shell diverges light a little (a virtual crossing 3.5 m up); a transport that
    # stopped after two surfaces (a solid ball of the outer radius) would focus 0.25 m below it
    solid = _abcd([(0, R1, 1, n), (2 * R1, -R1, n, 1)])
    assert M[0, 0] / M[1, 0] > 3.0 and abs(M[0, 0] / M[1, 0] - solid[0, 0] / solid[1, 0]) > 3.0


def test_two_balls_stacked_focus_where_the_matrices_say():
    n, R, top, bot = 1.5, 0.3, 1.8, 1.2
    va, fa, na = cs.uv_sphere(R, 256, 128, center=(0, 0, top))
    vb, fb, nb = cs.uv_sphere(R, 256, 128, center=(0, 0, bot))
    gap = (top - R) - (bot + R)
    M = _abcd([(0, R, 1, n), (2 * R, -R, n, 1), (gap, R, 1, n), (2 * R, -R, n, 1)])
    z_focus = (bot - R) + M[0, 0] / M[1, 0]
    h = np.array([0.002, 0.003, 0.004])
    rec = run([Glass(va, fa, na, ior=n), Glass(vb, fb, nb, ior=n)], *_sun_rays(h))
    z = _axis_crossing(rec)
    z0 = np.polyval(np.polyfit(h**2, z, 1), 0.0)
    assert abs(z0 - z_focus) < 1e-3 * abs(M[0, 0] / M[1, 0]), (z0, z_focus)
    # the upper ball focuses 0.15 m below its bottom, inside the lower ball, and the pair's
    # crossing is inside the lower ball (0.525 m up from its bottom): not the upper ball's alone
    one = _abcd([(0, R, 1, n), (2 * R, -R, n, 1)])
    assert abs(-one[0, 0] / one[1, 0] - 0.15) < 1e-9 and abs(M[0, 0] / M[1, 0] - 0.525) < 1e-9

"""The caustic bake on the CPU (numpy + Embree, no bpy, no GL): every surface, exact deposit.

Pipeline (DESIGN §3, docs/TRANSPORT.md), one pass per colour channel with dispersion, one otherwise:

1. :func:`fit_light_frame`: a perspective frustum from a point or spot light that just encloses
   the glass's bounding sphere, an orthographic box for a sun. A light inside that sphere is a
   :class:`SceneError`.
2. Rays: an adaptive quadtree over the frame (:mod:`caustic_addon.core.refine`), starting from
   a coarse grid and refined best first where the corners of a cell took different paths, or
   where its landing map is not linear to within ``settings.tolerance`` texels, down to
   ``settings.depth`` levels; ``settings.rays``^2 is the budget of rays traced (refinement and
   the boundary clip together). The frame is cut into tiles of rays (each refined and deposited
   on its own, the budget shared by what a coarse pre-pass saw), so memory is the texture plus
   one tile whatever the budget.
3. Each ray follows docs/TRANSPORT.md (:func:`caustic_addon.core.transport.trace`): every glass
   object and receiver at each step, the medium stack, Snell and Fresnel, TIR followed,
   mirrors, absorption, up to ``settings.cap`` glass events. It returns one
   :class:`~caustic_addon.core.transport.PathRecord` per ray.
4. Deposit: each leaf of the quadtree is fanned into triangles (its centre to every ray on its
   boundary: no cracks). A triangle whose three corners have the same path signature (fate,
   objects, smoothing patches, event kinds, receiver, UV island) is deposited whole: its exact
   flux (I x the solid angle of its spherical triangle, x the spot factor averaged over its
   corners; or S x its area for a sun) times its corners' mean landed weight, uniformly over its
   landing triangle in the receiver's UV map, with exact texel coverage
   (:func:`caustic_addon.core.raster.splat_exact`). A triangle with two paths among its corners
   is cut along the boundary (bisection on the crossing edges), each piece deposited with its own
   path; one with three paths (rare after refinement) gives each corner a third of its flux,
   deposited at the corner's landing (``extra['flux_approx']`` says how much). Each texel is
   divided by its world-space area.
5. Several receivers (``CausticScene.receivers``): one pass of rays for all; each ray triangle is
   deposited into the image of the receiver its corners landed on (the receiver is part of the
   path signature, so a triangle whose corners landed on different receivers is cut along the
   boundary like any other), and each receiver's texels are divided by its own texel areas (on an
   affine receiver's outline, by the texel's area less what other receivers on its plane cover).
   ``BakeResult.images`` has one image per receiver, ``extra['receivers']`` their books
   (received, off_texture, off_outline per receiver; the totals are in ``extra['books']``).

Flux books (W per channel, ``extra['books']``), each summed where it happens: ``emitted`` from
the light model (I x the frustum's solid angle, the spot cone integrated numerically, or S x the
sun's window); ``received`` from the image (irradiance x texel world area); per cause, from the
rays' own books (:data:`caustic_addon.core.transport.BOOKS`: missed glass, direct light, missed
receiver, cap, grazing, Fresnel reflection, absorption, colour) times the flux of the triangles
they span; ``off_texture`` (landed outside the texture's UV square: the landing triangles clipped
against it) and ``off_outline`` (landed on texels, or parts of texels, where the receiver is not).
``extra['imbalance']`` is emitted minus the sum of all the others, relative to emitted: rounding
for point lights and suns, the corner-averaged spot factor's quadrature error for a spot.

``BakeResult``: ``flux_emitted`` is what reached the glass (emitted less missed glass and direct
light), ``flux_received`` the image's, ``flux_dropped`` missed receiver + cap + grazing + off
texture + off outline, ``flux_lost`` Fresnel + absorption + colour (means of the three channels).
"""

from __future__ import annotations

import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from . import rayspace
from . import transport as tp
from .raster import (
    _bincount_into,
    along,
    inside_fraction,
    splat_boxes,
    splat_exact,
    splat_points,
    splat_supersampled,
)
from .refine import (
    Lattice,
    RayStore,
    _groups_by_size,
    _mix_records,
    clip_mixed,
    compact,
    leaf_fans,
    refine,
)
from .scene import BakeResult, BakeSettings, CausticScene, SceneError
from .tracing import MeshTracer, _row_norm, bounds

# the two-interface model of today's GPU passes (they and their tests import it from here)
from .two_surface import (  # noqa: F401
    LOST_INSIDE,
    MISS_GLASS,
    MISS_RECEIVER,
    MODEL_CODES,
    OK,
    TIR,
    TIR_IN,
    _emitted,
    _Glass,
    _grid,
    _grid_triangles,
    _prepare_glass,
    _prepare_receiver,
    _Receiver,
    _Tracer,
    trace_paths,
)

__all__ = [
    "LightFrame",
    "fit_light_frame",
    "glass_bounds",
    "bake_caustics",
    "texel_world_area",
    "emitted_flux",
    "per_ray_irradiance",
    "MODEL_CODES",
    "BOOK_LINES",
]

#: the bake's flux books, in the order printed
BOOK_LINES = ("emitted", "received", *tp.BOOKS, "off_texture", "off_outline")
DROPPED = ("missed_receiver", "cap", "grazing", "off_texture", "off_outline")
LOST = ("fresnel", "absorbed", "colour")

#: level-0 grid = rays / this per axis; most of the budget goes to refinement
COARSE = 4
#: rounds of cutting triangles with two paths and splitting those with three (then a third
#: of the flux of what is left per corner)
ROUNDS = 4
#: share of a tile's ray budget the refinement leaves to cutting the triangles where paths
#: meet (what the refinement does not spend goes there too); the cut takes the triangles that
#: carry most first, and gives the rest a third of their flux per corner
CLIP_SHARE = 0.3
#: ... estimated at this many rays per cell whose rays disagree (measured: about 50 on a glass
#: ball's silhouette, where thin bands of grazing paths lie between the main ones)
CLIP_RESERVE = 30
#: ... and none once that estimate exceeds this many times the budget: where paths are that
#: fragmented (a scanned mesh, a thin wall's many grazing bands) the cut reaches only a few of
#: the mixed cells, and splitting them is worth more. The estimate ends near 0.2-0.3 of the
#: budget on a ball (its silhouette) or a receiver's edge, 3-5 on the wine glass, the glass of
#: water and the bunny. Measured (L1 to the photon trace, 256^2 / 512^2 rays, 128^2 texels):
#: the bunny 10.86% / 5.65% -> 9.12% / 4.40%, the wine glass 1.87% / 0.83% -> 1.51% / 0.71%, the
#: glass of water 0.82% / 0.46% -> 1.00% / 0.29%, the ball unchanged (see README)
CLIP_AFFORD = 0.5
#: where paths still meet after the cut and a corner's path has no landing map (see
#: :func:`_corner_shares`): landings within this many texels on one receiver island are deposited
#: as one triangle (its corners' mean weight), farther apart a third of the flux per corner; both
#: count in extra['flux_approx']
FALLBACK_TEXELS = 2.0
#: a corner share is spread over a square of at most this many texels on a side
SHARE_TEXELS = 8.0
#: ... and of this many times the side of the square of the share's own landing area (a share
#: stands for a third of a triangle whose pieces land somewhere between its corners' paths;
#: measured on the bunny at 256^2 / 512^2 rays: 15.2% / 7.2% L1 with one-texel tents, 13.9% /
#: 6.9% at 1x, 12.9% / 6.7% at 3x, 12.6% at 6x)
SHARE_SCALE = 3.0
#: where three paths or more meet in a triangle and its corners landed more than this many
#: texels apart on a receiver island, their shares are spread over the box around those landings
#: (see :func:`_corner_shares`)
SPREAD_TEXELS = 16.0
#: a light sample's footprint (shifted copies of its caustic): a landed triangle under this many
#: texels on a side is deposited whole at each copy's centroid (its place known to a twentieth of
#: a texel) ...
SMALL_TEXELS = 0.1
#: ... and one over this many texels and BIG_SPAN times the shifts' span on a side is deposited
#: once, where it lands: shifts much smaller than a triangle move only its outline, which the
#: light samples' own spacing blurs. Measured on the ball at 64^2 texels (L1 to the photon trace /
#: to 12 x 12 samples for a sun, where the caustic is smooth; every triangle shifted exactly:
#: 0.81% / 0.15%): 0.81% / 0.23% with these, 0.85% / 0.42% with a half-texel SMALL_TEXELS (its
#: deposit took 2 s less of the area light's 9-12 s), against no footprint 2.67% / 0.16%
BIG_TEXELS = 1.0
BIG_SPAN = 2.0
#: bisections of an edge that crosses a boundary between paths (a bracket of 1/256 of the edge)
CLIP_ITERS = 8
#: a boundary's bisection stops once its bracket lands within this many texels on each side
CLIP_TEXELS = 0.1
#: fewest bisections of a crossing edge (a bracket of 1/8 of the edge)
MIN_ITERS = 3
#: at most this share of the emitted flux goes to corner shares because it is too little to cut
APPROX = 1e-5
#: the frame's window is this much (relative) wider than the glass's bounding sphere, so that the
#: rays on its border miss a glass whose vertices lie on that sphere by more than float32 rounding
_MARGIN = 1e-6
#: glass queries per ray of the budget, about (3.4 on the growth bench's sphere and bunny at
#: 256^2 rays: the refinement's rays and a few segments each); the tracer's build hint
GLASS_QUERIES = 4
#: at most this many rays per tile (memory: about tp.BYTES_PER_RAY each, plus the trace's work)
TILE_RAYS = 1 << 18


def glass_bounds(glasses):
    """Centre (bounding-box centre) and radius (farthest vertex) of all glass vertices."""
    v = []
    for g in glasses:
        used = np.zeros(g.vertices.shape[0], bool)
        used[g.faces.reshape(-1)] = True  # (not np.unique: no sort of every face's corners)
        v.append(g.vertices if used.all() else g.vertices[used])
    v = v[0] if len(v) == 1 else np.concatenate(v)
    lo, hi = bounds(v)
    c = 0.5 * (lo + hi)
    r = float(_row_norm(v - c).max())
    return c, r


def _basis(w):
    f = rayspace.frame_from_direction(np.asarray(w, dtype=np.float64))
    return f[0], f[1], f[2]


@dataclass
class LightFrame:
    """Where the ray grid lives. Grid parameters (s, t) in [-1, 1]^2.

    PERSPECTIVE: rays from ``origin`` (the light) through ``w + half (s x + t y)``.
    ORTHOGRAPHIC: rays along ``w`` from ``origin + half (s x + t y)``.
    """

    kind: str
    origin: np.ndarray
    x: np.ndarray
    y: np.ndarray
    w: np.ndarray
    half: float

    def rays(self, s, t):
        s = np.asarray(s, dtype=np.float64)[..., None]
        t = np.asarray(t, dtype=np.float64)[..., None]
        if self.kind == "PERSPECTIVE":
            d = self.w + self.half * (s * self.x + t * self.y)
            d = d / np.linalg.norm(d, axis=-1, keepdims=True)
            o = np.broadcast_to(self.origin, d.shape).copy()
        else:
            o = self.origin + self.half * (s * self.x + t * self.y)
            d = np.broadcast_to(self.w, o.shape).copy()
        return o, d


def fit_light_frame(light, glasses, tracer: MeshTracer | None = None) -> LightFrame:
    """The frame that just encloses the glass's bounding sphere (DESIGN §3.1)."""
    c, r = glass_bounds(glasses)
    if light.kind == "SUN":
        x, y, w = _basis(light.direction)
        return LightFrame("ORTHOGRAPHIC", c - w * (2.0 * r), x, y, w, r * (1 + _MARGIN))
    to_c = c - light.position
    dist = float(np.linalg.norm(to_c))
    if dist <= r * (1 + 1e-9):
        inside = tracer is not None and _inside_mesh(tracer, light.position)
        names = ", ".join(f"'{g.name}'" for g in glasses)
        if inside:
            # name the glass whose box holds the light (of several objects, not all of them)
            boxed = [
                g
                for g in glasses
                if (g.vertices.min(axis=0) <= light.position).all()
                and (light.position <= g.vertices.max(axis=0)).all()
            ]
            names = ", ".join(f"'{g.name}'" for g in (boxed or glasses))
            raise SceneError(f"Light '{light.name}' is inside the glass {names}; move it outside the glass.")
        raise SceneError(
            f"Light '{light.name}' is within the bounding sphere of the glass {names} "
            f"({dist:.4g} m from its centre, radius {r:.4g} m); move it farther than {r:.4g} m away."
        )
    x, y, w = _basis(to_c / dist)
    sin_a = r / dist
    half = sin_a / np.sqrt(max(1 - sin_a * sin_a, 1e-300)) * (1 + _MARGIN)
    return LightFrame("PERSPECTIVE", light.position.copy(), x, y, w, float(half))


def _inside_mesh(tracer, p):
    """Parity of crossings along three directions (majority), for a closed mesh."""
    votes = 0
    for d in ([0.577, 0.577, 0.578], [-0.3, 0.8, -0.52], [0.1, -0.2, 0.97]):
        d = np.asarray(d) / np.linalg.norm(d)
        o = np.asarray(p, dtype=np.float64)[None]
        n_hit = 0
        for _ in range(1000):
            h = tracer.intersect(o, d[None])
            if not h["hit"][0]:
                break
            n_hit += 1
            o = h["p"] + d[None] * (1e-6 * tracer.scale)
        votes += n_hit % 2
    return votes >= 2


def texel_world_area(receiver, size: int) -> np.ndarray:
    """World-space area [m^2] of the receiver inside each texel of its UV map, (size, size)."""
    p = receiver.vertices[receiver.faces]
    wa = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    return splat_exact(receiver.uv * size, wa, size, size)


# ---------------------------------------------------------------------------------------------
# flux from the light model


def _rect_solid_angle(frame, s0, t0, s1, t1):
    """Exact solid angle of the frame's rectangles [s0, s1] x [t0, t1] (perspective)."""

    def F(s, t):
        x, y = frame.half * s, frame.half * t
        return np.arctan(x * y / np.sqrt(1 + x * x + y * y))

    return F(s1, t1) - F(s0, t1) - F(s1, t0) + F(s0, t0)


def emitted_flux(frame: LightFrame, light, cells: int = 1024) -> np.ndarray:
    """Flux (3,) [W] the light sends into the frame's window, from the light model alone.

    Point: I x the frustum's solid angle (exact); spot: I x the integral of Blender's spot
    factor over the frustum (exact solid angle per cell of a ``cells``^2 grid, the factor at the
    cell's centre), and so for a patch of an area light (its cosine and spread profile); sun: S x
    the window's area.
    """
    if frame.kind == "ORTHOGRAPHIC":
        return (2 * frame.half) ** 2 * light.strength * light.color
    if light.kind != "SPOT" and not light.area_patch:
        return float(_rect_solid_angle(frame, -1.0, -1.0, 1.0, 1.0)) * light.intensity * light.color
    if light.area_patch and light.spread >= np.pi * (1 - 1e-7):
        cos_w = _projected_solid_angle(frame, light.direction)
        if cos_w is not None:  # a plain cosine (4 cos: :meth:`Light.spot_factor`), exactly
            return 4.0 * cos_w * light.intensity * light.color
    return _integrated_flux(frame, light, cells)


def _projected_solid_angle(frame, n):
    """The integral of n . w over the frame's window (a spherical quadrilateral: its edges are
    great circles), exactly (Lambert: half the sum over its edges of the angle they span times
    n . their unit normal), where the whole window lies in front of n; else None."""
    _, v = frame.rays(np.array([-1.0, 1.0, 1.0, -1.0]), np.array([-1.0, -1.0, 1.0, 1.0]))
    if not (v @ n > 0).all():
        return None
    tot = 0.0
    for i in range(4):
        a, b = v[i], v[(i + 1) % 4]
        x = np.cross(a, b)
        s = float(np.linalg.norm(x))
        tot += np.arctan2(s, float(a @ b)) * float(n @ x) / s
    return abs(0.5 * tot)


def _integrated_flux(frame, light, cells):
    """:func:`emitted_flux` by quadrature: the spot factor at the centre of each of ``cells``^2
    cells times the cell's exact solid angle."""
    e = np.linspace(-1.0, 1.0, cells + 1)
    c = 0.5 * (e[1:] + e[:-1])
    tot = 0.0
    for r in range(cells):
        om = _rect_solid_angle(frame, e[:-1], e[r], e[1:], e[r + 1])
        _, d = frame.rays(c, np.full(cells, c[r]))
        tot += float((om * light.spot_factor(d)).sum())
    return tot * light.intensity * light.color


def _tri_flux(frame, light, st):
    """Emitted flux (q,) of triangles in the frame's parameter square, ``st`` (q, 3, 2): I x the
    solid angle of the spherical triangle (a straight edge in (s, t) is a great circle, so such
    triangles tile the frustum exactly) x the spot factor averaged over its corners; for a sun
    S x its area."""
    o, d = frame.rays(st[..., 0], st[..., 1])
    if frame.kind == "PERSPECTIVE":
        a, b, c = d[:, 0], d[:, 1], d[:, 2]
        num = np.abs(np.einsum("ij,ij->i", a, np.cross(b, c)))
        den = 1 + np.einsum("ij,ij->i", a, b) + np.einsum("ij,ij->i", b, c) + np.einsum("ij,ij->i", c, a)
        omega = 2 * np.arctan2(num, den)
        return omega * light.intensity * light.spot_factor(d).mean(axis=1)
    a, b, c = o[:, 0], o[:, 1], o[:, 2]
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1) * light.strength


def _fan_flux(frame, light, total):
    """Emitted flux of triangles relative to ``total`` (the frame's): the refinement's
    priorities then do not depend on the scene's scale or the light's power."""

    def flux(st):
        return _tri_flux(frame, light, st) / total

    return flux


# ---------------------------------------------------------------------------------------------
# memory


def _mem_available() -> float:
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable"):
                    return int(line.split()[1]) * 1024.0
    except OSError:
        pass
    return float("inf")


#: bytes per texel the bake holds at its peak (flux image, texel areas, the deposit's prefix sums)
BYTES_PER_TEXEL = 200


def _bake_bytes(size: int, receivers: int, tile_rays: int = TILE_RAYS) -> float:
    """Bytes a bake holds at its peak: its images and one tile of ``tile_rays`` rays' records."""
    return float(size) * size * BYTES_PER_TEXEL * receivers + tile_rays * 3 * tp.BYTES_PER_RAY


def _check_memory(size: int, receivers: int = 1) -> None:
    need = _bake_bytes(size, receivers)
    avail = _mem_available()
    if need > 0.8 * avail:
        raise SceneError(
            f"A {size} x {size} caustic texture needs about {need / 2**30:.1f} GiB of memory, more than "
            f"the {avail / 2**30:.1f} GiB free on this machine; bake a smaller size."
        )


# ---------------------------------------------------------------------------------------------
# the bake


def _tiles(n0: int, budget: int):
    k = int(np.ceil(np.sqrt(max(1.0, budget / TILE_RAYS))))
    k = min(k, n0)
    cuts = np.linspace(0, n0, k + 1).round().astype(int)
    return [(cuts[a], cuts[a + 1], cuts[b], cuts[b + 1]) for b in range(k) for a in range(k)]


def _tile_budgets(tiles, n0, depth, budget, trace_st, size, tol, flux_fn):
    """Share the ray budget among tiles by what a coarse pre-pass sees in each (rays traced by
    the pre-pass are part of the budget)."""
    if len(tiles) == 1:
        return [budget], 0
    from .refine import coarse_demand

    m = min(n0, 64)
    ci, cj, dem, traced = coarse_demand(m, trace_st, size, tol, flux_fn)
    base = np.array([2 * (t[1] - t[0]) * (t[3] - t[2]) for t in tiles], float)
    want = np.zeros(len(tiles))
    for k, (a0, a1, b0, b1) in enumerate(tiles):
        x = (ci + 0.5) / m * n0
        y = (cj + 0.5) / m * n0
        inside = (x >= a0) & (x < a1) & (y >= b0) & (y < b1)
        want[k] = dem[inside].sum()
    extra = max(0.0, budget - traced - base.sum())
    share = want / want.sum() if want.sum() > 0 else base / base.sum()
    return list((base + extra * share).astype(np.int64)), traced


@dataclass
class _Acc:
    """What one pass adds up: the flux image per receiver (k, size, size, 3), the books (and
    what landed off each receiver's texture), counters."""

    flux: np.ndarray
    books: dict
    approx: np.ndarray
    off_texture: np.ndarray  #: (k, 3)
    triangles: int = 0
    leaves: int = 0
    rays: int = 0
    #: per receiver: a light sample's footprint as (m, 2) texel shifts of every landed triangle
    #: (each with 1/m of its flux), or None (see :func:`_footprint_texels`)
    shifts: list | None = None


def _book_rows(acc, P, rows, flux):
    """Books: ``flux`` (m, 3) carried by the rays ``rows`` (m,), times each ray's books."""
    u, inv = np.unique(rows, return_inverse=True)
    fr = np.stack([np.bincount(inv, weights=flux[:, c], minlength=u.size) for c in range(3)], 1)
    tot = np.einsum("uc,ubc->bc", fr, P.field("books", u))
    for k, name in enumerate(tp.BOOKS):
        acc.books[name] += tot[k]


def _deposit(acc: _Acc, frame, light, size, mask, P, tris, coverage):
    """Deposit triangles ``tris`` (q, 3) of ``P``'s rows whose corners took one path: their
    flux from their corners' (s, t), landed (if they landed) uniformly over their corners'
    landing triangle times the corners' mean weight; the rest into the corners' books."""
    if tris.shape[0] == 0:
        return
    F = _tri_flux(frame, light, P.pts[tris])[:, None] * (light.color * mask)[None]
    _book_rows(acc, P, tris.reshape(-1), np.repeat(F / 3.0, 3, axis=0))
    landed = P.field("fate", tris[:, 0]) == tp.LANDED
    if not landed.any():
        return
    t = tris[landed]
    w = F[landed] * along(np.add, P.field("weight", t.reshape(-1)).reshape(-1, 3, 3), mean=True)
    uv = P.field("uv", t.reshape(-1)).reshape(-1, 3, 2) * size
    # one path at the three corners (or compact on one island): one receiver, corner 0's
    _splat(acc, uv, w, size, coverage, P.field("receiver", t[:, 0]))
    acc.triangles += int(landed.sum())


def _splat(acc, uv, w, size, coverage, receiver, chunk=200_000):
    """Landing triangles ``uv`` (q, 3, 2) in texels carrying ``w`` (q, 3) into the flux image of
    their ``receiver`` (q,)."""
    for k in np.unique(receiver):
        on = receiver == k
        uk, wk = uv[on], w[on]
        shifts = acc.shifts[k] if acc.shifts else None
        if shifts is not None:
            # a light sample's footprint: its caustic at every shift, 1/m of the flux each; a
            # triangle under SMALL_TEXELS on a side lands whole in its shifted centroid's texel
            ext = (along(np.maximum, uk) - along(np.minimum, uk)).max(axis=1)
            big = ext >= max(BIG_TEXELS, BIG_SPAN * float(np.ptp(shifts, axis=0).max()))
            if big.any():
                _splat_once(acc, k, uk[big], wk[big], size, coverage, chunk)
                uk, wk, ext = uk[~big], wk[~big], ext[~big]
            m = shifts.shape[0]
            wk = wk / m
            step = max(1, chunk // m)  # copies of at most ``chunk`` triangles at once
            for a in range(0, uk.shape[0], step):
                sl = slice(a, a + step)
                _splat_copies(acc, k, uk[sl], wk[sl], ext[sl], shifts, size, coverage)
        else:
            _splat_once(acc, k, uk, wk, size, coverage, chunk)


def _splat_copies(acc, k, uk, wk, ext, shifts, size, coverage):
    """Triangles ``uk`` (q, 3, 2) each with ``wk`` (q, 3) at every one of the ``shifts`` (m, 2)
    into receiver ``k``'s flux image: one under ``SMALL_TEXELS`` on a side (``ext``) whole in
    its shifted centroid's texel, the others as the axis-aligned box with the triangle's centroid
    and its spread along x and y (second moments: a uniform triangle's variance is (S2 - P) / 18
    per axis, S2 its corners' squares' sum and P their pairwise products', a uniform box's of side
    W is W^2 / 12), with exact coverage of the box. On the ball's soft lights the boxes are 0.08 %
    L1 from the shifted triangles' exact coverage, where the samples are ~1 % from the truth, for
    a fraction of its cost (the exact raster's fixed cost per triangle, times m)."""
    m = shifts.shape[0]
    small = ext < SMALL_TEXELS
    if coverage == "exact":
        a, b, e = uk[:, 0], uk[:, 1], uk[:, 2]
        c = (a + b + e) / 3.0
        var = (a * a + b * b + e * e - a * b - b * e - e * a) / 18.0
        wh = np.where(small[:, None], 0.0, np.sqrt(12.0 * np.maximum(var, 0.0)))
    else:  # the supersampled raster's own coverage for the larger ones, shifted
        sh = (uk[~small][None] + shifts[:, None, None]).reshape(-1, 3, 2)
        _splat_once(acc, k, sh, np.tile(wk[~small], (m, 1)), size, coverage, sh.shape[0] + 1)
        uk, wk, small = uk[small], wk[small], small[small]
        c = uk.mean(axis=1)
        wh = np.zeros_like(c)
    if c.shape[0] == 0:
        return
    cs = (c[None] + shifts[:, None]).reshape(-1, 2)
    ws = np.tile(wk, (m, 1))
    pt = np.tile(small, m)
    if pt.any():  # whole in the texel of the shifted centroid
        q = np.floor(cs[pt]).astype(np.int64)
        ok = (q >= 0).all(axis=1) & (q < size).all(axis=1)
        off = ws[pt][~ok].sum(axis=0)
        acc.books["off_texture"] += off
        acc.off_texture[k] += off
        _bincount_into(acc.flux[k].reshape(-1, 3), q[ok, 1] * size + q[ok, 0], ws[pt][ok])
    if not pt.all():
        img, off = splat_boxes(cs[~pt], np.tile(wh, (m, 1))[~pt], ws[~pt], size, size)
        acc.flux[k] += img
        acc.books["off_texture"] += off
        acc.off_texture[k] += off


def _splat_once(acc, k, uk, wk, size, coverage, chunk):
    for a in range(0, uk.shape[0], chunk):
        p, ww = uk[a : a + chunk], wk[a : a + chunk]
        off = (ww * (1 - inside_fraction(p, size, size))[:, None]).sum(axis=0)
        acc.books["off_texture"] += off
        acc.off_texture[k] += off
        if coverage == "exact":
            acc.flux[k] += splat_exact(p, ww, size, size)
        else:
            acc.flux[k] += splat_supersampled(p, ww, size, size, coverage)


def _footprint_texels(light, affine, size):
    """Per receiver: ``light.footprint`` (world shifts of a light sample's caustic, across the
    direction from the light to the glass's centre, the local origin) as (m, 2) texel shifts on
    that receiver's plane (projected along that direction); None without a footprint, on a
    receiver without an affine chart, or one seen edge-on."""
    fp = light.footprint
    if fp is None or fp.shape[0] < 2:
        return None
    if light.kind == "SUN":
        w = light.direction
    else:
        w = -light.position / max(float(np.linalg.norm(light.position)), 1e-300)
    out = []
    for chart in affine:
        if chart is None or abs(float(w @ chart[1])) < 1e-3:
            out.append(None)
            continue
        _, n, A = chart
        on_plane = fp - np.outer((fp @ n) / float(w @ n), w)
        out.append(on_plane @ A[:3] * size)
    return out if any(x is not None for x in out) else None


def _magnification(P, tris, size, sums=None):
    """Per row of ``P``: texel area landed per unit of (s, t) area, from the single-path landed
    triangles ``tris`` around it (their summed landing area over their summed parameter area);
    NaN where none. ``sums`` (those of earlier calls) are added to; returns ``(mag, sums)``, and
    :func:`_jacobians` gives the rows' landing maps from the same sums."""
    n = P.pts.shape[0]
    num, den, jac = (np.zeros(0), np.zeros(0), np.zeros((0, 2, 2))) if sums is None else sums
    num = np.concatenate([num, np.zeros(n - num.size)])
    den = np.concatenate([den, np.zeros(n - den.size)])
    jac = np.concatenate([jac, np.zeros((n - jac.shape[0], 2, 2))])
    t = tris[P.field("fate", tris[:, 0]) == tp.LANDED] if tris.size else tris
    if t.size:
        uv = P.field("uv", t.reshape(-1)).reshape(-1, 3, 2) * size
        st = P.pts[t]
        la = np.abs(_area2(uv))
        pa = np.abs(_area2(st))
        rows = t.reshape(-1)
        num += np.bincount(rows, weights=np.repeat(la, 3), minlength=n)
        den += np.bincount(rows, weights=np.repeat(pa, 3), minlength=n)
        # each triangle's affine landing map d(uv)/d(s, t), weighted by its (s, t) area
        du = np.stack([uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]], axis=2)
        ds = np.stack([st[:, 1] - st[:, 0], st[:, 2] - st[:, 0]], axis=2)
        det = ds[:, 0, 0] * ds[:, 1, 1] - ds[:, 0, 1] * ds[:, 1, 0]
        ok = det != 0
        inv = np.zeros_like(ds)
        d = np.where(ok, det, 1.0)
        inv[:, 0, 0], inv[:, 1, 1] = ds[:, 1, 1] / d, ds[:, 0, 0] / d
        inv[:, 0, 1], inv[:, 1, 0] = -ds[:, 0, 1] / d, -ds[:, 1, 0] / d
        jt = np.einsum("kab,kbc->kac", du, inv) * np.where(ok, pa, 0.0)[:, None, None]
        for a in range(2):
            for b in range(2):
                jac[:, a, b] += np.bincount(rows, weights=np.repeat(jt[:, a, b], 3), minlength=n)
    mag = np.full(n, np.nan)
    ok = den > 0
    mag[ok] = num[ok] / den[ok]
    return mag, (num, den, jac)


def _jacobians(sums):
    """Per row: the landing map d(uv)/d(s, t) in texels (2, 2) of the single-path triangles
    around it (their mean, weighted by (s, t) area; NaN where none), from
    :func:`_magnification`'s ``sums``."""
    _, den, jac = sums
    out = np.full(jac.shape, np.nan)
    ok = den > 0
    out[ok] = jac[ok] / den[ok, None, None]
    return out


def _affine_shares(acc, size, coverage, P, tris, flux, jac):
    """Corner shares where every landed corner's path has a landing map (``jac``, per row): each corner
    stands for its third of the triangle (the quadrilateral from it to its edges' midpoints and
    the centroid), landed through its own path's map from its own landing, at most
    ``SHARE_TEXELS`` across (scaled about its landing). ``flux`` (k, 3) per triangle third."""
    rows = tris.reshape(-1)
    ok = P.field("fate", rows) == tp.LANDED
    if not ok.any():
        return
    st = P.pts[tris]
    quads = []
    for c in range(3):
        a, b, d = st[:, c], st[:, (c + 1) % 3], st[:, (c + 2) % 3]
        q = np.stack([a, 0.5 * (a + b), (a + b + d) / 3.0, 0.5 * (a + d)], axis=1)
        quads.append(q - a[:, None])
    off = np.stack(quads, axis=1).reshape(-1, 4, 2)[ok]  # per corner, (s, t) from the corner
    r = rows[ok]
    land = P.field("uv", r) * size
    q = np.einsum("kab,kqb->kqa", jac[r], off)
    ext = (q.max(axis=1) - q.min(axis=1)).max(axis=1)
    q *= np.minimum(1.0, SHARE_TEXELS / np.maximum(ext, 1e-300))[:, None, None]
    q += land[:, None]
    w = np.repeat(flux, 3, axis=0)[ok] * P.field("weight", r)
    rk = P.field("receiver", r)
    tri = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])  # the quadrilateral's halves
    _splat(acc, tri, np.concatenate([w, w]) * 0.5, size, coverage, np.concatenate([rk, rk]))
    acc.approx += w.sum(axis=0)


def _area2(p):
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    return 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])


def _place(receiver, island):
    """One integer per (receiver, receiver island) pair: where a ray landed, for equality tests."""
    return receiver.astype(np.int64) * (1 << 32) + island


def _per_row(a, rows):
    """``a[rows]`` for per-row values ``a`` (n, ...) that do not cover rows added after them: NaN
    for rows ``>= n``."""
    rows = np.asarray(rows)
    out = a[np.minimum(rows, a.shape[0] - 1)]
    beyond = (rows >= a.shape[0]).reshape(rows.shape + (1,) * (a.ndim - 1))
    return np.where(beyond, np.nan, out)


def _landed_box(uv, landed, receiver, island):
    """(lo, hi), each (k, 3, 2): for each corner of each triangle (its landing ``uv`` in texels,
    whether it ``landed``, on which ``receiver`` and ``island``; each (k, 3, ...)), the box around
    the corners that landed on its receiver island (empty, lo > hi, where the corner did not land)."""
    place = _place(receiver, island)
    lo = np.full(uv.shape, np.inf)
    hi = np.full(uv.shape, -np.inf)
    for c in range(3):
        on = ((place == place[:, c : c + 1]) & landed & landed[:, c : c + 1])[..., None]
        lo[:, c] = np.where(on, uv, np.inf).min(axis=1)
        hi[:, c] = np.where(on, uv, -np.inf).max(axis=1)
    return lo, hi


def _corner_shares(acc, frame, light, size, mask, P, tris, coverage, mag=None, jac=None):
    """Triangles where several paths meet and that are left: a third of the flux per corner,
    landed or into that corner's books (``extra['flux_approx']`` counts what was landed). Where
    every landed corner has a landing map (``jac``, per row: :func:`_jacobians`) and all landed
    on one receiver island, each share lands as its third of the triangle through its own path's
    map (:func:`_affine_shares`). Of the rest, a triangle whose corners all landed on one island
    within ``FALLBACK_TEXELS`` is deposited whole; else a landed share is spread over a
    square centred on the corner's landing, of the area a third of the triangle would land on at
    the magnification of the single-path triangles around that corner (``mag``, per row; at most
    ``SHARE_TEXELS`` on a side), or, where three paths or more meet in the triangle and its
    corners landed over ``SPREAD_TEXELS`` apart, over the box around those that landed on its
    receiver island (each side at most ``SHARE_TEXELS``); where that is under a texel or
    unknown, a one-texel tent (:func:`splat_points`)."""
    if tris.shape[0] == 0:
        return
    uv = P.field("uv", tris) * size
    landed = P.field("fate", tris) == tp.LANDED
    isl, rcv = P.field("island", tris), P.field("receiver", tris)
    F = _tri_flux(frame, light, P.pts[tris])[:, None] * (light.color * mask)[None] / 3.0
    if jac is not None:
        # the corners' own landing maps, where each landed corner has one ...
        affine = (np.isfinite(_per_row(jac[:, 0, 0], tris)) | ~landed).all(axis=1)
        # ... on one receiver island: where the paths part at a receiver's edge or another
        # receiver in front (the studio's backdrop over its table), a path's map does not go on
        # past the boundary, and the light of its third could land where none can reach
        place = _place(rcv, isl)
        first = place[np.arange(tris.shape[0]), np.argmax(landed, axis=1)]
        affine &= ((place == first[:, None]) | ~landed).all(axis=1)
        if affine.any():
            _book_rows(acc, P, tris[affine].reshape(-1), np.repeat(F[affine], 3, axis=0))
            _affine_shares(acc, size, coverage, P, tris[affine], F[affine], jac)
            tris, uv, landed, isl, rcv, F = (x[~affine] for x in (tris, uv, landed, isl, rcv, F))
            if tris.shape[0] == 0:
                return
    near = landed.all(axis=1) & (isl == isl[:, :1]).all(axis=1) & (rcv == rcv[:, :1]).all(axis=1)
    near &= np.linalg.norm(along(np.maximum, uv) - along(np.minimum, uv), axis=1) <= FALLBACK_TEXELS
    if near.any():
        before = acc.flux.sum(axis=(0, 1, 2)) + acc.books["off_texture"]
        _deposit(acc, frame, light, size, mask, P, tris[near], coverage)
        acc.approx += acc.flux.sum(axis=(0, 1, 2)) + acc.books["off_texture"] - before
        tris, uv, landed, isl, rcv, F = (x[~near] for x in (tris, uv, landed, isl, rcv, F))
        if tris.shape[0] == 0:
            return
    _book_rows(acc, P, tris.reshape(-1), np.repeat(F, 3, axis=0))
    rows = tris.reshape(-1)
    Fr = np.repeat(F, 3, axis=0)
    ok = P.field("fate", rows) == tp.LANDED
    if ok.any():
        w = Fr[ok] * P.field("weight", rows[ok])
        c = P.field("uv", rows[ok]) * size
        rk = P.field("receiver", rows[ok])
        side = np.zeros(c.shape[0])
        if mag is not None:
            mt = _per_row(mag, tris)
            with np.errstate(invalid="ignore"):
                # a corner without single-path triangles around it: its triangle's other corners'
                mt = np.where(
                    np.isnan(mt),
                    np.nanmean(np.where(np.isnan(mt).all(1, keepdims=True), 0, mt), 1, keepdims=True),
                    mt,
                )
            m = mt.reshape(-1)[ok]
            a = np.repeat(np.abs(_area2(P.pts[tris])) / 3.0, 3)[ok]
            with np.errstate(invalid="ignore"):
                side = np.nan_to_num(SHARE_SCALE * np.sqrt(m * a), nan=0.0)
            side = np.minimum(side, SHARE_TEXELS)
        sides = np.stack([side, side], axis=1)
        if mag is not None:
            # where three paths or more meet in the triangle and its corners landed far apart, a
            # share stands for light that lands anywhere between their landings: spread over the
            # box around those on its receiver island (at most SHARE_TEXELS a side, shifted to
            # hold its own landing). Measured against the photon references (128^2 texels; the
            # bunny 2 x 6400^2 photons, the others 2 x 4096^2) at 256^2 / 512^2 rays: the bunny
            # 12.31% / 6.30% -> 10.86% / 5.65% L1, the glass of water 0.80% / 0.46% -> 0.82% /
            # 0.46%, the wine glass 1.89% / 0.83% -> 1.87% / 0.83%, the ball 0.32% / 0.15% both;
            # with no SPREAD_TEXELS the bunny 10.84% / 5.63%, the water 0.83% / 0.46%, the wine
            # glass 1.93% / 0.84%; for two paths too the water 1.56% / 1.02%, the bunny no better
            lo, hi = (x.reshape(-1, 2)[ok] for x in _landed_box(uv, landed, rcv, isl))
            span = np.minimum(hi - lo, SHARE_TEXELS)
            wide = np.repeat(_n_keys(P.key[tris]) >= 3, 3)[ok]
            wide &= (np.linalg.norm(hi - lo, axis=1) > SPREAD_TEXELS) & (np.linalg.norm(span, axis=1) > side)
            if wide.any():
                sides[wide] = span[wide]
                c[wide] = np.clip(c[wide], lo[wide] + 0.5 * span[wide], hi[wide] - 0.5 * span[wide])
        sq = sides.max(axis=1) > 1.0
        for k in np.unique(rk):  # each corner into the receiver it landed on
            pt = (rk == k) & ~sq
            if pt.any():
                img, off = splat_points(c[pt], w[pt], size, size)
                acc.flux[k] += img
                acc.books["off_texture"] += off
                acc.off_texture[k] += off
            box = (rk == k) & sq
            if box.any() and coverage == "exact":
                img, off = splat_boxes(c[box], sides[box], w[box], size, size)
                acc.flux[k] += img
                acc.books["off_texture"] += off
                acc.off_texture[k] += off
            elif box.any():
                hx, hy = 0.5 * sides[box, :1], 0.5 * sides[box, 1:]
                cc = c[box]
                q = np.stack(
                    [cc + np.c_[-hx, -hy], cc + np.c_[hx, -hy], cc + np.c_[hx, hy], cc + np.c_[-hx, hy]], 1
                )
                quads = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
                ww = np.concatenate([w[box], w[box]]) * 0.5
                _splat(acc, quads, ww, size, coverage, np.full(quads.shape[0], k))
        acc.approx += w.sum(axis=0)


def _whole(P, tris, size):
    """Triangles to deposit as they are: one path at all three corners, or landings within
    ``refine.COMPACT`` texels on one receiver island (:func:`caustic_addon.core.refine.compact`)."""
    tk = P.key[tris]
    one = (tk[:, 0] == tk[:, 1]) & (tk[:, 1] == tk[:, 2])
    f = P.field("fate", tris)
    near = compact(f, P.field("receiver", tris), P.field("island", tris), P.field("uv", tris) * size)
    return one | near


def _least_in_groups(f, slack):
    """Mask of the smallest ``f`` (whole groups) whose sum stays within ``slack``."""
    out = np.zeros(f.size, bool)
    if f.size == 0:
        return out
    order, ends = _groups_by_size(f, descending=False)
    csum = np.cumsum(f[order])
    ok = ends[csum[ends - 1] <= slack]
    if ok.size:
        out[order[: ok[-1]]] = True
    return out


def _most_in_groups(f, count):
    """Mask of the largest ``f`` (whole groups), at most ``count`` of them."""
    out = np.zeros(f.size, bool)
    if f.size == 0 or count <= 0:
        return out
    order, ends = _groups_by_size(f, descending=True)
    ok = ends[ends <= count]
    if ok.size:
        out[order[: ok[-1]]] = True
    return out


def _n_keys(k):
    return 1 + (k[:, 0] != k[:, 1]) + ((k[:, 2] != k[:, 0]) & (k[:, 2] != k[:, 1]))


class _Points:
    """The rays of a tile's deposit: (s, t), keys and records; the lattice's first (the store's
    records, not copied), then what the clip and the subdivision add."""

    def __init__(self, pts, rec, key):
        self.pts, self.key = pts, key
        self.base = rec
        self.n0 = pts.shape[0]
        self.extra = []

    def add(self, pts, rec):
        rows = self.pts.shape[0] + np.arange(pts.shape[0])
        self.pts = np.concatenate([self.pts, pts])
        self.key = np.concatenate([self.key, rec.key()])
        self.extra.append(rec)
        return rows

    def take(self, rows) -> tp.PathRecord:
        rows = np.asarray(rows).reshape(-1)
        self._flat()
        if not self.extra:
            return self.base.take(rows)
        ex = rows >= self.n0
        return _mix_records(self.base, np.where(ex, 0, rows), self.extra[0], rows - self.n0, ex)

    def field(self, name, rows) -> np.ndarray:
        """One field of the records of ``rows`` (gathered, not the whole records)."""
        rows = np.asarray(rows)
        base = getattr(self.base, name)
        self._flat()
        if not self.extra:
            return base[rows]
        ex = rows >= self.n0
        out = base[np.where(ex, 0, rows)]
        if ex.any():
            out[ex] = getattr(self.extra[0], name)[rows[ex] - self.n0]
        return out

    def _flat(self):
        if len(self.extra) > 1:
            self.extra = [tp.PathRecord.concat(self.extra)]


def _bake_tile(acc, store, frame, light, size, mask, tol, budget, coverage, flux_fn, clip_iters):
    lev, ci, cj = refine(
        store,
        size,
        tol,
        budget,
        flux_fn,
        clip_cost=CLIP_RESERVE,
        clip_cap=CLIP_SHARE * budget,
        clip_afford=CLIP_AFFORD,
    )
    acc.leaves += lev.size
    todo = leaf_fans(store, lev, ci, cj)
    i, j = store.lat.ij(store.ids)
    P = _Points(np.stack(store.lat.param(i, j), axis=1), store.rec, store.key)

    mag = [None, None, None]  # per row: magnification, the sums behind it, landing maps

    def deposit(tris, shares=False):
        if shares:
            _corner_shares(acc, frame, light, size, mask, P, tris, coverage, mag[0], mag[2])
        else:
            _deposit(acc, frame, light, size, mask, P, tris, coverage)

    total = max(float(acc.books["emitted"].mean()), 1e-300)
    slack = APPROX / ROUNDS  # of the emitted flux (relative: the same at any scale or power)
    for round_ in range(ROUNDS):
        whole = _whole(P, todo, size)
        deposit(todo[whole])  # one path (landed: deposited; else its books), or compact
        mag[0], mag[1] = _magnification(P, todo[whole], size, mag[1])
        mag[2] = _jacobians(mag[1])
        mixed = todo[~whole]
        # the mixed triangles that carry least, up to ``slack`` W in all, are not worth rays: a
        # third of their flux per corner (to the image or to the books)
        f = _tri_flux(frame, light, P.pts[mixed]) / total
        cheap = _least_in_groups(f, slack)
        deposit(mixed[cheap], shares=True)
        mixed = mixed[~cheap]
        f = f[~cheap]
        n_cls = _n_keys(P.key[mixed])
        two, three = mixed[n_cls == 2], mixed[n_cls == 3]
        f2 = f[n_cls == 2]
        nxt = []
        if two.size:
            # what the budget allows, at least MIN_ITERS bisections per crossing edge (about two
            # edges per triangle); the triangles that carry least go to corner shares first
            left = max(0, budget - store.traced)
            min_it = MIN_ITERS
            if left // (2 * MIN_ITERS) < two.shape[0]:
                keep = _most_in_groups(f2, left // (2 * MIN_ITERS))
                if not keep.any():
                    # the largest group does not fit at MIN_ITERS bisections: cut it more coarsely
                    # (one bisection is far nearer than a third of the flux per corner)
                    min_it = 1
                    keep = _most_in_groups(f2, left // 2)
                deposit(two[~keep], shares=True)
                two = two[keep]
        if two.size:
            new_pts, new_rec, pieces = clip_mixed(
                P.key,
                P,
                P.pts,
                two,
                store.trace_params,
                clip_iters if round_ == 0 else max(min_it, clip_iters - 2),
                max_rays=budget - store.traced,
                min_iters=min_it,
                texels=size,
                stop=CLIP_TEXELS,
            )
            P.add(new_pts, new_rec)
            nxt.append(pieces)
        if three.size:
            if budget - store.traced < 3 * three.shape[0]:
                deposit(three, shares=True)
            else:
                # three paths meet: split into four at the edges' midpoints and look again
                e = np.concatenate([three[:, [0, 1]], three[:, [1, 2]], three[:, [2, 0]]])
                pair, inv = np.unique(np.sort(e, axis=1), axis=0, return_inverse=True)
                mid = 0.5 * (P.pts[pair[:, 0]] + P.pts[pair[:, 1]])
                rows = P.add(mid, store.trace_params(mid[:, 0], mid[:, 1]))
                m01, m12, m20 = np.split(rows[inv.reshape(-1)], 3)
                a, b, c = three[:, 0], three[:, 1], three[:, 2]
                nxt.append(
                    np.concatenate(
                        [
                            np.stack([a, m01, m20], 1),
                            np.stack([m01, b, m12], 1),
                            np.stack([m20, m12, c], 1),
                            np.stack([m01, m12, m20], 1),
                        ]
                    )
                )
        todo = np.concatenate(nxt) if nxt else np.zeros((0, 3), np.int64)
        if todo.size == 0:
            break
    if todo.size:
        whole = _whole(P, todo, size)
        deposit(todo[whole])
        deposit(todo[~whole], shares=True)
    acc.rays += store.traced


def _covered_by_others(receiver, chart, others, size):
    """World area [m^2] in each of ``receiver``'s texels that other receivers on its plane
    cover (mapped through its affine ``chart``): no ray lands there on the extended plane."""
    p0, n, A = chart
    scale = float(np.ptp(receiver.vertices, axis=0).max()) or 1.0
    out = np.zeros((size, size))
    for o in others:
        pl = o.plane()
        if pl is None or abs(abs(float(pl[1] @ n)) - 1) > 1e-9 or abs(float((pl[0] - p0) @ n)) > 1e-9 * scale:
            continue
        p = o.vertices[o.faces]
        wa = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
        uv = np.concatenate([p - p0, np.ones(p.shape[:2] + (1,))], axis=2) @ A
        out += splat_exact(uv * size, wa, size, size)
    return out


def _resolve(flux, receiver, chart, size, others=()):
    """One receiver's image [W/m^2] from the flux landed in its texels: (image, texel world
    area, flux landed off its outline (3,)). ``others``: the bake's other receivers."""
    area = texel_world_area(receiver, size)
    typical = area[area > 0].mean() if (area > 0).any() else 1.0
    on = area > 1e-9 * typical
    if chart is not None:
        # the affine chart extends the plane past the receiver's outline, so a texel on the
        # outline holds the flux over its whole world area (less what other receivers on the
        # plane cover: rays land on those first): divide by that; the part of it beyond the
        # outline did not land on the receiver
        j = chart[2][:3].T  # d(uv)/d(world), (2, 3)
        full = 1.0 / (np.sqrt(max(np.linalg.det(j @ j.T), 1e-300)) * size * size)
        if others:
            full = np.maximum(full - _covered_by_others(receiver, chart, others, size), area)
        full = np.where(on, np.broadcast_to(full, area.shape), 1.0)
        image = np.where(on[..., None], flux / full[..., None], 0.0)
        off = (flux * (1 - np.where(on, area / full, 0.0))[..., None]).sum(axis=(0, 1))
    else:
        image = np.where(on[..., None], flux / np.where(on, area, 1)[..., None], 0.0)
        off = (flux * ~on[..., None]).sum(axis=(0, 1))
    return image, area, off


_SHARED: dict | None = None  #: within :func:`shared_preparation`: glass and receivers prepared
_SHARED_LOCK = threading.Lock()  #: one preparation where bakes run together (:func:`bake_together`)


@contextmanager
def shared_preparation():
    """Within it, bakes of the same glass and receiver objects (one light's samples: the glass's
    local frame is the same for each) build their tracers once."""
    global _SHARED
    outer = _SHARED
    _SHARED = {}
    try:
        yield
    finally:
        _SHARED = outer


def _prepared(scene, local, queries=None):
    """The glass and receiver sets of ``local`` (``scene`` localized), shared as above (then the
    glass's tracer is not told ``queries``, the glass rays of one bake: several will use it)."""
    if _SHARED is None:
        return tp.prepare_glass(local.glasses, queries), tp.prepare_receivers(local.all_receivers)
    key = (tuple(map(id, scene.glasses)), tuple(map(id, scene.all_receivers)))
    with _SHARED_LOCK:
        if key not in _SHARED:  # the objects kept with it: their ids stay theirs
            out = tp.prepare_glass(local.glasses), tp.prepare_receivers(local.all_receivers)
            _SHARED[key] = ((scene.glasses, scene.all_receivers), out)
        return _SHARED[key][1]


# ---------------------------------------------------------------------------------------------
# several bakes at once (one light's samples): their traces batched

_THREAD = threading.local()  #: in a worker of :func:`bake_together`: ``.batch``, its _TraceBatch
#: bakes run together hold at most this much memory (their images and ray stores)
TOGETHER_BYTES = 512 * 2**20


class _TraceBatch:
    """The trace calls of bakes run in several threads, made as one: a call waits until every
    worker still running waits in one too (or has left); the last to arrive traces them all
    (grouped by glass, receivers, channel and cap; in chunks of at most ``TILE_RAYS``) and hands
    each caller its rays' records. A ray's record does not depend on the rays traced with it, so
    each bake's records, and so its image, are those it would get on its own.

    Why: a light sample's bake bisects its path boundaries a few hundred rays at a time, where a
    trace call's fixed cost (its numpy passes, Embree's calls) is many times the rays' own."""

    def __init__(self, workers: int):
        self._cv = threading.Condition()
        self._live = workers
        self._pending = []

    def trace(self, glass, receivers, o, d, channel, cap):
        job = {"args": (glass, receivers, channel, cap), "o": o, "d": d}
        with self._cv:
            self._pending.append(job)
            self._run_if_all_wait()
            while "rec" not in job and "error" not in job:
                self._cv.wait()
        if "error" in job:
            raise job["error"]
        return job["rec"]

    def leave(self):
        with self._cv:
            self._live -= 1
            self._run_if_all_wait()

    def _run_if_all_wait(self):
        if not self._pending or len(self._pending) < self._live:
            return
        jobs, self._pending = self._pending, []
        groups = {}
        for j in jobs:
            glass, receivers, channel, cap = j["args"]
            groups.setdefault((id(glass), id(receivers), channel, cap), []).append(j)
        for group in groups.values():
            glass, receivers, channel, cap = group[0]["args"]
            try:
                o = np.concatenate([j["o"] for j in group])
                d = np.concatenate([j["d"] for j in group])
                recs = [
                    tp.trace(glass, receivers, o[a : a + TILE_RAYS], d[a : a + TILE_RAYS], channel, cap)
                    for a in range(0, max(o.shape[0], 1), TILE_RAYS)
                ]
                rec = recs[0] if len(recs) == 1 else tp.PathRecord.concat(recs)
                a = 0
                for j in group:
                    n = j["o"].shape[0]
                    j["rec"] = rec if len(group) == 1 else rec.take(slice(a, a + n))
                    a += n
            except BaseException as e:  # every caller of the batch gets it
                for j in group:
                    j["error"] = e
        self._cv.notify_all()


def together_workers(count: int, size: int, receivers: int, rays: int) -> int:
    """How many of ``count`` bakes (``size``^2 texels on ``receivers`` receivers, ``rays``^2
    rays each) :func:`bake_together` runs at once: as many as ``TOGETHER_BYTES`` holds (each its
    image and its ray store), at least one."""
    each = _bake_bytes(size, receivers, min(rays * rays, TILE_RAYS))
    cap = min(TOGETHER_BYTES, 0.25 * _mem_available())
    return int(max(1, min(count, cap // each)))


def bake_together(jobs, workers: int) -> list:
    """Run ``jobs`` (callables, each making numpy bakes: :func:`bake_caustics` without its own
    ``trace_rays``) ``workers`` at a time, each in a thread of its own, their traces batched
    (:class:`_TraceBatch`); their results, in order. The first error any job raised is raised."""
    jobs = list(jobs)
    workers = max(1, min(int(workers), len(jobs)))
    if workers == 1:
        return [job() for job in jobs]
    batch = _TraceBatch(workers)
    results = [None] * len(jobs)
    errors = []
    queue = iter(range(len(jobs)))
    take = threading.Lock()

    def work():
        _THREAD.batch = batch
        try:
            while not errors:
                with take:
                    k = next(queue, None)
                if k is None:
                    break
                try:
                    results[k] = jobs[k]()
                except BaseException as e:
                    errors.append(e)
        finally:
            _THREAD.batch = None
            batch.leave()

    threads = [threading.Thread(target=work, name=f"caustic-bake-{i}", daemon=True) for i in range(workers)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        raise errors[0]
    return results


def bake_caustics(
    scene: CausticScene, settings: BakeSettings, coverage: str = "exact", trace_rays=None
) -> BakeResult:
    """The CPU bake. See the module docstring.

    ``coverage``: ``'exact'`` (each triangle's exact texel overlap) or ``'supersample'`` (GPU
    style: density at ``settings.supersample``^2 points per texel, for measuring that choice).
    ``trace_rays(o, d, channel) -> PathRecord`` replaces the CPU tracer (the same refinement and
    deposit then run on another tracer's records).
    """
    t0 = time.perf_counter()
    if not scene.glasses:
        raise SceneError("No glass to bake.")
    n = int(settings.rays)
    size = int(settings.size)
    if n < 2 or size < 1:
        raise SceneError(f"Need at least 2x2 rays and 1x1 texels (got rays={n}, size={size}).")
    if coverage not in ("exact", "supersample"):
        raise ValueError(f"unknown coverage {coverage!r}")
    _check_memory(size, len(scene.all_receivers))
    cap = int(settings.cap)
    tol = float(settings.tolerance)
    depth = int(settings.depth)
    clip_iters = CLIP_ITERS
    sc = scene.localized()
    timings = {}
    receivers = sc.all_receivers
    dispersive = settings.dispersion and any(g.dispersive for g in sc.glasses)
    G, R = _prepared(scene, sc, GLASS_QUERIES * n * n * (3 if dispersive else 1))
    frame = fit_light_frame(sc.light, sc.glasses, G.tracer)
    light = sc.light
    timings["prepare"] = time.perf_counter() - t0
    t_trace = [0.0]
    batch = getattr(_THREAD, "batch", None)
    if trace_rays is None and batch is not None:

        def trace_rays(o, d, channel):
            return batch.trace(G, R, o, d, channel, cap)

    elif trace_rays is None:

        def trace_rays(o, d, channel):
            return tp.trace(G, R, o, d, channel, cap)

    passes = [(0, [0]), (1, [1]), (2, [2])] if dispersive else [(1, [0, 1, 2])]
    books = {name: np.zeros(3) for name in BOOK_LINES}
    books["emitted"] = emitted_flux(frame, light)
    nrec = len(receivers)
    acc = _Acc(
        flux=np.zeros((nrec, size, size, 3)),
        books=books,
        approx=np.zeros(3),
        off_texture=np.zeros((nrec, 3)),
        shifts=_footprint_texels(light, R.affine, size),
    )
    n0 = max(2, n // COARSE)
    budget = n * n
    tiles = _tiles(n0, budget)
    flux_fn = _fan_flux(frame, light, max(float(books["emitted"].mean()), 1e-300))
    cov = "exact" if coverage == "exact" else max(1, int(settings.supersample))
    t2 = time.perf_counter()
    for ior_ch, chans in passes:
        mask = np.zeros(3)
        mask[chans] = 1

        def trace_st(s, t, ior_ch=ior_ch):
            tt = time.perf_counter()
            o, d = frame.rays(s, t)
            rec = trace_rays(o, d, ior_ch)
            t_trace[0] += time.perf_counter() - tt
            return rec

        budgets, pre = _tile_budgets(tiles, n0, depth, budget, trace_st, size, tol, flux_fn)
        acc.rays += pre
        for tile, b in zip(tiles, budgets, strict=True):
            store = RayStore(Lattice(n0, depth, tile), trace_st)
            _bake_tile(acc, store, frame, light, size, mask, tol, int(b), cov, flux_fn, clip_iters)
    timings["trace"] = t_trace[0]
    timings["refine_and_deposit"] = time.perf_counter() - t2 - t_trace[0]

    images, areas, per_rec = [], [], []
    for k, rec in enumerate(receivers):
        others = receivers[:k] + receivers[k + 1 :]
        image, area, off_outline = _resolve(acc.flux[k], rec, R.affine[k], size, others)
        books["off_outline"] += off_outline
        received = (image * area[..., None]).sum(axis=(0, 1))
        books["received"] += received
        images.append(image.astype(np.float32))
        areas.append(area)
        per_rec.append(
            {
                "name": rec.name,
                "received": received,
                "off_texture": acc.off_texture[k],
                "off_outline": off_outline,
            }
        )
    image, area = images[0], areas[0]
    others = sum(books[k] for k in BOOK_LINES if k != "emitted")
    em = books["emitted"]
    imbalance = np.where(em > 0, (em - others) / np.where(em > 0, em, 1), 0.0)
    reached = em - books["missed_glass"] - books["direct"]
    dropped = sum(books[k] for k in DROPPED)
    lost = sum(books[k] for k in LOST)
    return BakeResult(
        image=image,
        images=images if nrec > 1 else [],
        flux_emitted=float(reached.mean()),
        flux_received=float(books["received"].mean()),
        flux_dropped=float(dropped.mean()),
        seconds=time.perf_counter() - t0,
        rays=n,
        size=size,
        backend="numpy",
        flux_lost=float(lost.mean()),
        extra={
            "books": books,
            "imbalance": imbalance,
            "flux_rgb": {"emitted": reached, "received": books["received"], "dropped": dropped, "lost": lost},
            "flux_frustum": float(em.mean()),
            "flux_approx": acc.approx,
            "rays_traced": acc.rays,
            "rays_budget": budget * len(passes),
            "leaves": acc.leaves,
            "triangles": acc.triangles,
            "tiles": len(tiles),
            "texel_area": area,
            "texel_areas": areas,
            "receivers": per_rec,
            "timings": timings,
            "light_frame": frame,
            "origin": sc.origin,
            "coverage": coverage,
            "cap": cap,
        },
    )


# ---------------------------------------------------------------------------------------------
# the paper's per-ray irradiance (eqs. 8-10), on a uniform grid


def per_ray_irradiance(scene: CausticScene, n: int, epsilon: float = 1e-6, channel: int = 1, cap=None):
    """Eq. 8-10 irradiance [W/m^2] per ray of a uniform ``n x n`` grid over the light frame.

    For each ray, its four neighbour triplets in a 2PP frame perpendicular to its exit ray give
    A, B, C (eq. 7), the triplet's area at the receiver depth warped by the receiver's normal
    (eq. 8) and E / (|area| + eps); the four are averaged (eq. 10). Only triplets whose three rays
    landed count. Returns ``(E (n, n), frame, origin)``.
    """
    sc = scene.localized()
    G = tp.prepare_glass(sc.glasses)
    R = tp.prepare_receivers([sc.receiver])
    frame = fit_light_frame(sc.light, sc.glasses, G.tracer)
    s, t = _grid(frame, n)
    o, d = frame.rays(s, t)
    rec = tp.trace(G, R, o, d, channel, tp.DEFAULT_CAP if cap is None else cap)
    N = n
    S = rec.exit_o
    D = rec.exit_d
    okr = rec.fate == tp.LANDED
    tr = rec.weight[:, channel]
    frame_r = rayspace.frame_from_direction(D)
    acc = np.zeros(N * N)
    cnt = np.zeros(N * N)
    ids = np.arange(N * N).reshape(N, N)
    nb = [((0, 1), (1, 0)), ((1, 0), (0, -1)), ((0, -1), (-1, 0)), ((-1, 0), (0, 1))]
    for (a0, a1), (b0, b1) in nb:
        js = slice(max(0, -a0, -b0), N - max(0, a0, b0))
        is_ = slice(max(0, -a1, -b1), N - max(0, a1, b1))
        c = ids[js, is_]
        jj, ii = np.unravel_index(c.reshape(-1), (N, N))
        r0 = c.reshape(-1)
        r1 = (jj + a0) * N + (ii + a1)
        r2 = (jj + b0) * N + (ii + b1)
        valid = okr[r0] & okr[r1] & okr[r2]
        oo = np.stack([S[r] for r in (r0, r1, r2)], 1)
        dd = np.stack([D[r] for r in (r0, r1, r2)], 1)
        A, B, C = rayspace.triplet_coefficients_from_rays(oo, dd, frame=frame_r[r0], frame_origin=S[r0])
        lam = rec.t_r[r0]
        with np.errstate(invalid="ignore"):
            area = 0.5 * np.abs(rayspace.area_at_depth(A, B, C, np.where(valid, lam, 0)))
            cosr = np.abs(np.sum(D[r0] * rec.n_r[r0], axis=1))
            area_r = area / np.maximum(cosr, 1e-300)
        E = _emitted(frame, sc.light, o, d, np.stack([r0, r1, r2], 1))[:, channel]
        E = E * (tr[r0] + tr[r1] + tr[r2]) / 3
        eps = epsilon * 0.5 * np.abs(C) / np.maximum(cosr, 1e-300)
        with np.errstate(divide="ignore", invalid="ignore"):
            val = E / (area_r + eps)
        valid &= np.isfinite(val)
        acc[r0[valid]] += val[valid]
        cnt[r0[valid]] += 1
    return np.where(cnt > 0, acc / np.maximum(cnt, 1), 0.0).reshape(N, N), frame, sc.origin

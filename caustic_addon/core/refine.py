"""The adaptive ray grid of the bake: a quadtree over the light frame, refined where it matters.

The light frame's parameter square (s, t) in [-1, 1]^2 is cut into ``n0 x n0`` level-0 cells;
a cell of level l has side 2^(depth + 1 - l) units of the finest lattice (``n0 2^(depth + 1)``
units per axis), so every cell down to ``depth`` has a lattice point at its centre. Rays are
traced at lattice points only (four corners and the centre of a cell), once each, through a
``trace_fn(s, t) -> PathRecord``; so the same driver runs on any tracer that fills the record.

A cell is split (best first, while the ray budget lasts, down to ``depth``):

* where its five rays disagree on the path signature and at least one of them landed
  (the signature boundary: silhouettes, rims, TIR onsets, smoothing-patch edges), or
* where its rays took one path and landed, but the landing of its centre is off the mean of its
  corners' landings (what a bilinear map would give there) by more than ``tol`` texels.

The priority is the cell's emitted flux (times its mean landed weight) times how bad it is, so
the rays go where the caustic has detail and nothing is spent where no ray lands (cells whose
five rays all missed the glass or were lost are never split; their flux only enters the books).

The leaves become triangles for the deposit: a fan from each leaf's centre to its boundary,
which includes every lattice ray on the leaf's edges (the corners of finer neighbours), so the
triangles tile the parameter square exactly (no cracks, no overlaps inside a tile).
:func:`clip_mixed` then cuts fan triangles whose corners took different paths along the
boundary between them (bisection on the crossing edges with full traces), so that every piece
deposited has three corners on one path.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from . import transport as tp
from .raster import along

__all__ = ["Lattice", "RayStore", "refine", "leaf_fans", "clip_mixed", "coarse_demand", "COMPACT", "compact"]

#: texels within which the landings of rays on different paths count as one landing (see
#: :func:`compact`)
COMPACT = 0.5
#: how bad a cell is where its rays took two paths and the clip is expected to cut it (three or
#: more paths, or two beyond the mixed leaves that the clip's share of the budget reaches: 1,
#: they become corner shares); its split priority is this times its landed flux. Measured
#: against the photon references: 0.3 for every two-path cell takes the bunny at 256^2 / 512^2
#: rays from 12.6% / 6.3% L1 to 11.8% / 6.0%, but the studio's table and backdrop at 256^2 rays,
#: 32^2 texels, from 0.25% / 0.79% to 0.37% / 1.02%; 0.1 within the clip's reach and 1 beyond
#: it gives the bunny 12.3% / 6.3% and the studio 0.16% / 0.64%
MIXED2 = 0.1


def compact(fate, receiver, island, uv_texels):
    """Triangles (or cells) whose corners all landed on one receiver island within ``COMPACT``
    texels of each other: ``fate`` etc. are (m, k) per corner. Such a triangle is deposited whole
    even where its corners took different paths: its flux lands within that distance of where a
    cut along the boundary would put it."""
    landed = (fate == tp.LANDED).all(axis=1)
    same = (receiver == receiver[:, :1]).all(axis=1) & (island == island[:, :1]).all(axis=1)
    ext = along(np.maximum, uv_texels) - along(np.minimum, uv_texels)
    return landed & same & (np.linalg.norm(ext, axis=1) <= COMPACT)


@dataclass(frozen=True)
class Lattice:
    """The finest lattice of a quadtree with ``n0`` level-0 cells per axis and ``depth`` levels."""

    n0: int
    depth: int
    #: level-0 cell ranges of the tile being refined: [ci0, ci1) x [cj0, cj1)
    tile: tuple = (0, 0, 0, 0)

    @property
    def units(self) -> int:
        return self.n0 * 2 ** (self.depth + 1)

    def side(self, level) -> np.ndarray:
        return 2 ** (self.depth + 1 - np.asarray(level, np.int64))

    def ids(self, i, j) -> np.ndarray:
        return np.asarray(j, np.int64) * (self.units + 1) + np.asarray(i, np.int64)

    def ij(self, ids):
        j, i = np.divmod(np.asarray(ids, np.int64), self.units + 1)
        return i, j

    def param(self, i, j):
        u = float(self.units)
        return -1.0 + 2.0 * np.asarray(i, np.float64) / u, -1.0 + 2.0 * np.asarray(j, np.float64) / u


class RayStore:
    """Traced rays of one tile: lattice rays by id (sorted), plus the clip's off-lattice rays."""

    def __init__(self, lattice: Lattice, trace_fn):
        self.lat = lattice
        self.trace_fn = trace_fn
        self.ids = np.zeros(0, np.int64)
        self.rec: tp.PathRecord | None = None
        self.key = np.zeros(0, np.uint64)
        self.traced = 0  #: every ray traced (lattice and off-lattice)

    def __len__(self):
        return int(self.ids.size)

    def ensure(self, ids) -> None:
        ids = np.unique(np.asarray(ids, np.int64))
        if self.ids.size:
            pos = np.minimum(np.searchsorted(self.ids, ids), self.ids.size - 1)
            ids = ids[self.ids[pos] != ids]
        if ids.size == 0:
            return
        i, j = self.lat.ij(ids)
        s, t = self.lat.param(i, j)
        rec = self.trace_fn(s, t)
        self.traced += ids.size
        n_old = self.ids.size
        all_ids = np.concatenate([self.ids, ids])
        order = np.argsort(all_ids, kind="stable")
        self.ids = all_ids[order]
        if self.rec is None:
            self.rec = rec.take(order)
        else:  # the old and the new rays each put in their sorted place (one copy)
            where = np.empty(order.size, np.int64)
            where[order] = np.arange(order.size)
            self.rec = tp.PathRecord.interleave(self.rec, where[:n_old], rec, where[n_old:])
        self.key = np.concatenate([self.key, rec.key()])[order]  # the new rays' keys only

    def rows(self, ids) -> np.ndarray:
        """Rows of lattice rays ``ids`` (they must have been traced)."""
        return np.searchsorted(self.ids, ids)

    def has(self, ids) -> np.ndarray:
        if self.ids.size == 0:
            return np.zeros(np.shape(ids), bool)
        pos = np.minimum(np.searchsorted(self.ids, ids), self.ids.size - 1)
        return self.ids[pos] == ids

    def trace_params(self, s, t) -> tp.PathRecord:
        rec = self.trace_fn(s, t)
        self.traced += len(rec)
        return rec


def _cell_points(lat: Lattice, lev, ci, cj):
    """Lattice ids (m, 5) of cells' corners (00, 10, 11, 01, counter-clockwise) and centre."""
    h = lat.side(lev)
    i0, j0 = ci * h, cj * h
    hh = h // 2
    return np.stack(
        [
            lat.ids(i0, j0),
            lat.ids(i0 + h, j0),
            lat.ids(i0 + h, j0 + h),
            lat.ids(i0, j0 + h),
            lat.ids(i0 + hh, j0 + hh),
        ],
        axis=1,
    )


def _priority(store: RayStore, lat, lev, ci, cj, size, tol, flux_fn):
    """Split priority of cells (0: leave it), and whether they are mixed (rays disagree): 0 no,
    2 two paths among their rays, 3 three or more.

    ``flux_fn(st (q, 3, 2)) -> (q,)`` is the emitted flux of triangles in (s, t).
    """
    pts = _cell_points(lat, lev, ci, cj)
    rows = store.rows(pts)
    rec = store.rec
    key = store.key[rows]
    landed = rec.fate[rows] == tp.LANDED
    any_landed = landed.any(axis=1)
    same = (key == key[:, :1]).all(axis=1)
    uv = rec.uv[rows] * size
    # only what lands on the texture (or a texel from it) is worth rays; the rest is books
    on_tex = landed & (uv >= -1).all(axis=2) & (uv <= size + 1).all(axis=2)
    m = pts.shape[0]
    i, j = lat.ij(pts)
    st = np.stack(lat.param(i, j), axis=-1)  # (m, 5, 2)
    # the cell's four fan triangles (centre, corner k, corner k + 1)
    fan = np.stack([np.full(4, 4), np.arange(4), (np.arange(4) + 1) % 4], axis=1)  # (4, 3)
    Ft = flux_fn(st[:, fan].reshape(-1, 3, 2)).reshape(m, 4)
    wl = np.where(landed, along(np.add, rec.weight[rows], 2, mean=True), 0.0)  # (m, 5)
    carried = Ft * along(np.add, wl[:, fan], 2, mean=True)  # landed flux of each fan triangle
    wt = np.where(on_tex, wl, 0.0)
    q = uv[:, fan]  # (m, 4, 3, 2)
    e1, e2 = q[:, :, 1] - q[:, :, 0], q[:, :, 2] - q[:, :, 0]
    area = 0.5 * np.abs(e1[..., 0] * e2[..., 1] - e1[..., 1] * e2[..., 0])
    F = Ft.sum(axis=1)
    lw = along(np.add, wt, mean=True)  # landed weight on the texture
    lo = along(np.minimum, np.where(landed[..., None], uv, np.inf))
    hi = along(np.maximum, np.where(landed[..., None], uv, -np.inf))
    foot = np.where(any_landed, np.linalg.norm(np.maximum(hi - lo, 0), axis=1), 0.0)
    # rays that took different paths but all land within COMPACT texels on one receiver island
    # (a scanned mesh's bumps change the path, not where it lands) are treated as one path
    isl = rec.island[rows]
    rcv = rec.receiver[rows]
    compact = landed.all(axis=1) & (isl == isl[:, :1]).all(axis=1) & (rcv == rcv[:, :1]).all(axis=1)
    compact &= foot <= COMPACT
    mixed = any_landed & ~same & ~compact
    # the share of the cell's flux that one uniform, linear landing puts in the wrong texels:
    # its fan triangles' densities (landed flux over landing area) differ where the emission,
    # the transmission or the landing map vary across it (a quarter of the spread, once the
    # footprint covers texels), and the centre lands ``err`` texels off its corners' mean
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = carried / area
        spread = (rho.max(axis=1) - rho.min(axis=1)) / (carried.sum(axis=1) / area.sum(axis=1))
    spread = np.where(np.isfinite(spread), spread, 1.0)
    err = np.linalg.norm(uv[:, 4] - uv[:, :4].mean(axis=1), axis=1)
    smooth = np.maximum(0.25 * spread * np.clip(foot / 2, 0, 1), 2.0 * err / np.maximum(foot, 1.0))
    # a cell on a boundary between paths is cut along it (straight within a fan triangle); where
    # three or more paths meet the deposit falls back to corner shares
    n_keys = 1 + (np.sort(key, axis=1)[:, 1:] != np.sort(key, axis=1)[:, :-1]).sum(axis=1)
    bad_mixed = np.where(n_keys >= 3, 1.0, MIXED2)
    bad = np.where(mixed, bad_mixed, np.where(any_landed, smooth, 0.0))
    prio = np.where((mixed | (bad > tol)) & (lw > 0), F * lw * bad, 0.0)
    return prio, np.where(mixed, np.where(n_keys >= 3, 3, 2), 0).astype(np.int8)


def _groups_by_size(x, descending):
    """Order of ``x`` by its value quantised to steps of 2^(1/4) and the end of each group of
    equal steps: cells or triangles that a symmetry makes equal stay together, so rounding cannot
    pick a different few of them."""
    q = np.floor(4 * np.log2(np.maximum(x, 1e-300))).astype(np.int64)
    order = np.argsort(-q if descending else q, kind="stable")
    qs = q[order]
    ends = np.r_[np.nonzero(qs[1:] != qs[:-1])[0] + 1, qs.size]
    return order, ends


def _clip_reach(carried, count):
    """Mask of the mixed leaves the clip is expected to cut: the ``count`` that carry most, the
    group of equal (quantised) flux that the count ends in included whole."""
    out = np.zeros(carried.size, bool)
    if carried.size == 0 or count <= 0:
        return out
    order, ends = _groups_by_size(carried, descending=True)
    starts = np.r_[0, ends[:-1]]
    out[order[: ends[starts < count][-1]]] = True
    return out


def _pick(idx, prio, left):
    """The cells to split in this round: whole groups of equal priority (quantised to steps of
    2^(1/4)), best first, about half the candidates and what the budget ``left`` allows. Cells
    that a symmetry makes equal are split together or not at all, so that rounding (a scene far
    from the origin, a scale) cannot pick a different few of them."""
    k = min(idx.size, max(1, left // 6), max(256, idx.size // 2))
    q = np.floor(4 * np.log2(prio[idx])).astype(np.int64)
    order = np.argsort(-q, kind="stable")
    qs = q[order]
    ends = np.r_[np.nonzero(qs[1:] != qs[:-1])[0] + 1, qs.size]  # end of each group
    fit = ends[ends <= k]
    if fit.size == 0:
        return idx[order[: ends[0]]] if ends[0] <= left // 6 else idx[:0]
    return idx[order[: fit[-1]]]


def refine(
    store: RayStore,
    size: int,
    tol: float,
    budget: int,
    flux_fn,
    clip_cost: int = 16,
    clip_cap=None,
    clip_afford=None,
):
    """Refine the quadtree of ``store``'s tile within ``budget`` rays (the clip's estimate of
    ``clip_cost`` rays per mixed leaf included, at most ``clip_cap`` in all). Once the mixed
    leaves would cost the clip more than ``clip_afford`` times the budget, the paths are too
    fragmented for cuts to pay: the clip is left nothing (what the refinement does not spend)
    and every mixed leaf is split as eagerly as one with three paths. Returns the leaves
    ``(level, ci, cj)``."""
    lat = store.lat
    ci0, ci1, cj0, cj1 = lat.tile
    cj, ci = np.meshgrid(np.arange(cj0, cj1), np.arange(ci0, ci1), indexing="ij")
    ci, cj = ci.reshape(-1).astype(np.int64), cj.reshape(-1).astype(np.int64)
    lev = np.zeros(ci.size, np.int64)
    store.ensure(_cell_points(lat, lev, ci, cj))
    prio, mixed = _priority(store, lat, lev, ci, cj, size, tol, flux_fn)
    done_l, done_i, done_j = [], [], []
    while True:
        can = (prio > 0) & (lev < lat.depth)
        n_mixed = int((mixed > 0).sum())
        reserve = clip_cost * n_mixed
        if clip_afford is not None and reserve > clip_afford * budget:
            clip_cap = 0
        if clip_cap is not None:
            reserve = min(reserve, int(clip_cap))
        left = budget - store.traced - reserve
        store.mixed_leaves = n_mixed
        if not can.any() or left < 8:
            break
        eff = prio
        if clip_cap is not None and n_mixed:
            # the clip cuts the mixed leaves that carry most, as many as its cap pays for; a
            # two-path leaf beyond those becomes corner shares, as bad as three paths
            mx = np.nonzero(mixed > 0)[0]
            carried = np.where(mixed[mx] == 2, prio[mx] / MIXED2, prio[mx])
            beyond = mx[~_clip_reach(carried, int(clip_cap) // max(int(clip_cost), 1)) & (mixed[mx] == 2)]
            if beyond.size:
                eff = prio.copy()
                eff[beyond] = prio[beyond] / MIXED2
        idx = _pick(np.nonzero(can)[0], eff, left)
        if idx.size == 0:
            break
        split = np.zeros(lev.size, bool)
        split[idx] = True
        # children
        L = np.repeat(lev[split] + 1, 4)
        I = (2 * ci[split])[:, None] + np.array([0, 1, 0, 1])[None]
        J = (2 * cj[split])[:, None] + np.array([0, 0, 1, 1])[None]
        I, J = I.reshape(-1), J.reshape(-1)
        store.ensure(_cell_points(lat, L, I, J))
        p2, m2 = _priority(store, lat, L, I, J, size, tol, flux_fn)
        lev = np.concatenate([lev[~split], L])
        ci = np.concatenate([ci[~split], I])
        cj = np.concatenate([cj[~split], J])
        prio = np.concatenate([prio[~split], p2])
        mixed = np.concatenate([mixed[~split], m2])
    done_l.append(lev)
    done_i.append(ci)
    done_j.append(cj)
    return np.concatenate(done_l), np.concatenate(done_i), np.concatenate(done_j)


def coarse_demand(m: int, trace_st, size: int, tol: float, flux_fn):
    """A coarse look at the whole frame (``m x m`` cells, five rays each) for sharing a budget
    among tiles: per cell 1 where a ray landed, 3 more where it would be split. Returns
    ``(ci, cj, demand, rays traced)``."""
    lat = Lattice(m, 0, (0, m, 0, m))
    store = RayStore(lat, trace_st)
    cj, ci = np.meshgrid(np.arange(m), np.arange(m), indexing="ij")
    ci, cj = ci.reshape(-1).astype(np.int64), cj.reshape(-1).astype(np.int64)
    lev = np.zeros(ci.size, np.int64)
    pts = _cell_points(lat, lev, ci, cj)
    store.ensure(pts)
    prio, _ = _priority(store, lat, lev, ci, cj, size, tol, flux_fn)
    landed = (store.rec.fate[store.rows(pts)] == tp.LANDED).any(axis=1)
    return ci, cj, landed + 3.0 * (prio > 0), store.traced


def leaf_fans(store: RayStore, lev, ci, cj):
    """Triangles (k, 3) of store rows: each leaf's centre fanned to every traced lattice ray on
    its boundary, counter-clockwise in (s, t)."""
    lat = store.lat
    out = []
    for level in np.unique(lev):
        sel = lev == level
        h = int(lat.side(level))
        i0, j0 = ci[sel] * h, cj[sel] * h
        m = i0.size
        k = np.arange(h)
        # boundary walk: bottom (left to right), right (up), top (right to left), left (down)
        bi = np.concatenate([k, np.full(h, h), h - k, np.zeros(h, np.int64)])
        bj = np.concatenate([np.zeros(h, np.int64), k, np.full(h, h), h - k])
        ids = lat.ids(i0[:, None] + bi[None], j0[:, None] + bj[None])  # (m, 4h)
        have = store.has(ids)
        centre = store.rows(lat.ids(i0 + h // 2, j0 + h // 2))
        leaf, pos = np.nonzero(have)  # row-major: in walk order within each leaf
        rows = store.rows(ids[leaf, pos])
        nxt = np.arange(rows.size) + 1
        last = np.r_[leaf[1:] != leaf[:-1], True]
        first = np.r_[True, leaf[1:] != leaf[:-1]]
        start = np.nonzero(first)[0]
        grp = np.cumsum(first) - 1
        nxt[last] = start[grp[last]]
        del m
        out.append(np.stack([centre[leaf], rows, rows[nxt]], axis=1))
    return np.concatenate(out) if out else np.zeros((0, 3), np.int64)


def _mix_records(rec_a: tp.PathRecord, rows_a, rec_b: tp.PathRecord, rows_b, from_b) -> tp.PathRecord:
    """Records row by row: ``rec_b[rows_b]`` where ``from_b``, else ``rec_a[rows_a]``."""
    out = rec_a.take(np.where(from_b, 0, rows_a))
    if from_b.any():
        sub = rec_b.take(rows_b[from_b])
        for f in fields(tp.PathRecord):
            getattr(out, f.name)[from_b] = getattr(sub, f.name)
    return out


def clip_mixed(
    key_of, rec_of, pts, tris, trace_params, iters: int = 10, max_rays=None, min_iters=4, texels=1, stop=0.0
):
    """Cut triangles whose corners took two different paths along the boundary between them.

    ``pts`` (P, 2): the (s, t) of every ray, ``key_of`` (P,) their path keys, ``rec_of`` their
    records; ``tris`` (k, 3) rows with exactly two distinct keys among their corners.
    ``trace_params(s, t) -> PathRecord``. Each crossing edge is bisected up to ``iters`` times
    (fewer, down to ``min_iters``, where that would trace more than ``max_rays``) for the
    boundary between its lower row's path and any other; an edge stops early once its bracket
    maps to less than ``stop`` texels (``texels`` per unit of UV) on each side that lands. The
    bracket's midpoint becomes two new points, one with the record of the bracket's ray on each
    side: a piece's flux comes from its (s, t) corners, so the pieces tile the triangle exactly,
    and its landing from the records of rays on its side.

    Returns ``(new_pts (2E, 2), new_rec (2E), pieces (3k, 3))``: new row ``P + e`` is edge e's
    point on its lower row's side, ``P + E + e`` on the other side. A piece may still have two
    paths among its corners where a third path lay inside the bracket; the caller looks again.
    """
    k = key_of[tris]
    odd = np.where(k[:, 0] == k[:, 1], 2, np.where(k[:, 0] == k[:, 2], 1, 0))
    r = np.arange(tris.shape[0])
    a = tris[r, odd]
    b = tris[r, (odd + 1) % 3]
    c = tris[r, (odd + 2) % 3]
    e = np.concatenate([np.stack([a, b], 1), np.stack([a, c], 1)])
    pairs, inv = np.unique(np.sort(e, axis=1), axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    pa, pb = pairs[:, 0], pairs[:, 1]
    E = pa.size
    ka = key_of[pa]
    if max_rays is not None:
        iters = int(min(iters, max(min_iters, max_rays // max(E, 1))))
    lo = np.zeros(E)
    hi = np.ones(E)
    lo_row = np.full(E, -1)  # into the bisection's records; -1: the edge's own end
    hi_row = np.full(E, -1)
    recs = []
    n_rec = 0
    # landings (texels) of the edges' ends and of the bracket's rays, for stopping early
    uv_a = rec_of.field("uv", pa) * texels
    uv_b = rec_of.field("uv", pb) * texels
    land_a = rec_of.field("fate", pa) == tp.LANDED
    land_b = rec_of.field("fate", pb) == tp.LANDED
    uv_lo, uv_hi = uv_a.copy(), uv_b.copy()
    act = np.arange(E)
    for _ in range(iters):
        if act.size == 0:
            break
        mid = 0.5 * (lo[act] + hi[act])
        q = pts[pa[act]] + mid[:, None] * (pts[pb[act]] - pts[pa[act]])
        rec = trace_params(q[:, 0], q[:, 1])
        recs.append(rec)
        rows = n_rec + np.arange(act.size)
        n_rec += act.size
        on_a = rec.key() == ka[act]
        lo[act] = np.where(on_a, mid, lo[act])
        hi[act] = np.where(on_a, hi[act], mid)
        lo_row[act] = np.where(on_a, rows, lo_row[act])
        hi_row[act] = np.where(on_a, hi_row[act], rows)
        uv_lo[act] = np.where(on_a[:, None], rec.uv * texels, uv_lo[act])
        uv_hi[act] = np.where(on_a[:, None], uv_hi[act], rec.uv * texels)
        # where the boundary lies is known well enough once the bracket maps to less than
        # ``stop`` texels on each side that lands (its landing's slope from the edge's end)
        gap = hi[act] - lo[act]
        with np.errstate(divide="ignore", invalid="ignore"):
            ea = np.linalg.norm(uv_lo[act] - uv_a[act], axis=1) / lo[act] * gap
            eb = np.linalg.norm(uv_hi[act] - uv_b[act], axis=1) / (1 - hi[act]) * gap
        ea = np.where(land_a[act], np.where(lo[act] > 0, ea, np.inf), 0.0)
        eb = np.where(land_b[act], np.where(hi[act] < 1, eb, np.inf), 0.0)
        act = act[np.maximum(ea, eb) > stop]
    bis = tp.PathRecord.concat(recs) if recs else tp.PathRecord.empty(0)
    rec_lo = _mix_records(rec_of, pa, bis, lo_row, lo_row >= 0)
    rec_hi = _mix_records(rec_of, pb, bis, hi_row, hi_row >= 0)
    mid = 0.5 * (lo + hi)
    q = pts[pa] + mid[:, None] * (pts[pb] - pts[pa])
    new_pts = np.concatenate([q, q])
    new_rec = tp.PathRecord.concat([rec_lo, rec_hi])
    P = pts.shape[0]
    n = tris.shape[0]
    ab, ac = inv[:n], inv[n:]
    # the new point of edge ``ed`` on the side of its end ``end``
    a_ab = np.where(pa[ab] == a, P + ab, P + E + ab)
    a_ac = np.where(pa[ac] == a, P + ac, P + E + ac)
    b_ab = np.where(pa[ab] == a, P + E + ab, P + ab)
    c_ac = np.where(pa[ac] == a, P + E + ac, P + ac)
    pieces = np.concatenate(
        [np.stack([a, a_ab, a_ac], 1), np.stack([b_ab, b, c], 1), np.stack([b_ab, c, c_ac], 1)]
    )
    return new_pts, new_rec, pieces

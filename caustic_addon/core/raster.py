"""Deposit triangles' flux into a texel grid: exact area coverage, or GPU-style supersampling.

Coordinates are texel units: x = u * width, y = v * height; texel (row, col) covers
[col, col + 1] x [row, row + 1]. Each triangle carries a weight (flux, any number of channels)
spread uniformly over its area, whatever its winding (folds flip triangles; nothing is culled).

:func:`splat_exact` computes every triangle's exact overlap with every texel, with the signed
area accumulation used by font rasterisers (font-rs, stb_truetype): each edge is cut at every
texel row and column it crosses; a piece inside texel (r, c) with vertical extent dy adds
dy * (c + 1 - x_mid) to that texel and dy to every texel right of it in the row (a prefix sum
does the latter). The sum over a closed triangle is its exact coverage of each texel. Weight
that lands outside the grid is lost (the caller counts it from the returned total).

:func:`splat_supersampled` is what a GPU rasteriser with s x s samples per texel and additive
blending computes: each triangle's density times the sample's area at every sample point it
covers. Triangles that cover no sample deposit nothing there, so it does not conserve flux
exactly; it is here to measure that against :func:`splat_exact`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["splat_exact", "splat_supersampled", "signed_area"]


def signed_area(p) -> np.ndarray:
    """Signed area of triangles (m, 3, 2), counter-clockwise positive."""
    e1 = p[:, 1] - p[:, 0]
    e2 = p[:, 2] - p[:, 0]
    return 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])


def _bincount_into(out_flat, idx, w):
    """out_flat (n, k) += bincount of weights w (p, k) at idx (p,)."""
    n = out_flat.shape[0]
    for ch in range(out_flat.shape[1]):
        out_flat[:, ch] += np.bincount(idx, weights=w[:, ch], minlength=n)[:n]


def splat_exact(p, weight, width: int, height: int, degenerate_rtol: float = 1e-10) -> np.ndarray:
    """Exact-coverage deposit of triangles ``p`` (m, 3, 2) with ``weight`` (m,) or (m, k).

    Returns (height, width, k) float64 of the weight that fell in each texel. A triangle whose
    area is below ``degenerate_rtol`` times its squared bounding-box size (a fold seen edge-on)
    deposits its whole weight at its centroid's texel instead: its density is not representable,
    its flux is.
    """
    p = np.asarray(p, dtype=np.float64)
    w = np.asarray(weight, dtype=np.float64)
    squeeze = w.ndim == 1
    if squeeze:
        w = w[:, None]
    k = w.shape[1]
    out = np.zeros((height * (width + 1), k))  # increments, prefix-summed along rows
    direct_img = np.zeros((height * width, k))  # whole-triangle deposits
    m = p.shape[0]
    if m == 0:
        img = out.reshape(height, width + 1, k)[:, :width]
        return img[..., 0] if squeeze else img
    lo = p.min(axis=1)
    hi = p.max(axis=1)
    area = signed_area(p)
    ext = np.maximum(hi[:, 0] - lo[:, 0], hi[:, 1] - lo[:, 1])
    flo = np.floor(lo)
    fhi = np.floor(hi)
    inside_grid = (lo[:, 0] >= 0) & (lo[:, 1] >= 0) & (hi[:, 0] < width) & (hi[:, 1] < height)
    one = inside_grid & (flo[:, 0] == fhi[:, 0]) & (flo[:, 1] == fhi[:, 1])
    degen = ~one & ~(np.abs(area) > degenerate_rtol * ext * ext)
    # whole weight into one texel: triangles inside one texel, and degenerate ones at the centroid
    direct = one | degen
    if direct.any():
        c = p[direct].mean(axis=1)
        col = np.floor(c[:, 0]).astype(np.int64)
        row = np.floor(c[:, 1]).astype(np.int64)
        ok = (col >= 0) & (col < width) & (row >= 0) & (row < height)
        _bincount_into(direct_img, (row * width + col)[ok], w[direct][ok])
    rest = ~direct
    if rest.any():
        pr = p[rest]
        rho = w[rest] / area[rest][:, None]
        # edges p0->p1, p1->p2, p2->p0
        a = pr.reshape(-1, 2)
        b = np.roll(pr, -1, axis=1).reshape(-1, 2)
        rho_e = np.repeat(rho, 3, axis=0)
        keep = a[:, 1] != b[:, 1]
        a, b, rho_e = a[keep], b[keep], rho_e[keep]
        _edges_into(out, a, b, rho_e, width, height)
    img = -np.cumsum(out.reshape(height, width + 1, k), axis=1)[:, :width]
    img = img + direct_img.reshape(height, width, k)
    return img[..., 0] if squeeze else img


def _split(e, ta, tb, c0, dc, limit):
    """Cut parameter intervals [ta, tb] of edges ``e`` where c0[e] + t dc[e] crosses an integer
    in [0, limit]. Returns the pieces (e, ta, tb) in order along each edge (no sorting needed:
    the crossings are generated in increasing t)."""
    ca = c0[e] + ta * dc[e]
    cb = c0[e] + tb * dc[e]
    lo = np.maximum(np.ceil(np.minimum(ca, cb)), 0)
    hi = np.minimum(np.floor(np.maximum(ca, cb)), limit)
    n = np.where(dc[e] != 0, np.maximum(hi - lo + 1, 0), 0).astype(np.int64)
    m = n + 1  # pieces per interval
    off = np.cumsum(m) - m
    tot = int(m.sum())
    owner = np.repeat(np.arange(e.size), m)
    j = np.arange(tot) - off[owner]  # piece index within its interval
    # breakpoint j (1..n) of interval i: the j-th crossing in increasing t
    inc = dc[e] > 0

    def crossing(i, jj):
        k = np.where(inc[i], lo[i] + (jj - 1), hi[i] - (jj - 1))
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (k - c0[e[i]]) / dc[e[i]]
        return np.clip(t, ta[i], tb[i])

    start = np.where(j == 0, ta[owner], crossing(owner, j))
    end = np.where(j == n[owner], tb[owner], crossing(owner, j + 1))
    return e[owner], start, end


def _edges_into(out, a, b, rho, width, height):
    """Accumulate the edge pieces of (a -> b) with density rho into the increment buffer."""
    n = a.shape[0]
    x0, y0 = a[:, 0], a[:, 1]
    dx = b[:, 0] - x0
    dy = b[:, 1] - y0
    e = np.arange(n)
    e, ta, tb = _split(e, np.zeros(n), np.ones(n), x0, dx, width)
    e, ta, tb = _split(e, ta, tb, y0, dy, height)
    tm = 0.5 * (ta + tb)
    ym = y0[e] + tm * dy[e]
    row = np.floor(ym).astype(np.int64)
    okr = (row >= 0) & (row < height) & (tb > ta)
    e, ta, tb, tm, row = e[okr], ta[okr], tb[okr], tm[okr], row[okr]
    xm = x0[e] + tm * dx[e]
    pdy = (tb - ta) * dy[e]
    xm = np.clip(xm, 0, width)
    col = np.minimum(np.floor(xm), width - 1).astype(np.int64)
    right = xm >= width  # right of the grid: touches nothing
    frac = xm - col
    base = row * (width + 1) + col
    r = np.where(right, 0.0, pdy)[:, None] * rho[e]
    _bincount_into(out, base, r * (1 - frac)[:, None])
    _bincount_into(out, base + 1, r * frac[:, None])


def _edge_fn(u, v, pt):
    return (v[:, 0] - u[:, 0]) * (pt[:, 1] - u[:, 1]) - (v[:, 1] - u[:, 1]) * (pt[:, 0] - u[:, 0])


def splat_supersampled(p, weight, width: int, height: int, samples: int = 4) -> np.ndarray:
    """GPU-style deposit: density times sample area at each of samples x samples points per texel.

    Sample points sit at (col + (i + 0.5) / s, row + (j + 0.5) / s). A sample on an edge belongs
    to the triangle by a top-left-like rule (>= on every edge function for either winding), which
    may count it twice for two triangles sharing that edge; at measure zero that does not matter
    for a benchmark. Returns (height, width, k) float64.
    """
    p = np.asarray(p, dtype=np.float64)
    w = np.asarray(weight, dtype=np.float64)
    squeeze = w.ndim == 1
    if squeeze:
        w = w[:, None]
    k = w.shape[1]
    s = int(samples)
    sw, sh = width * s, height * s
    acc = np.zeros((sh * sw, k))
    area = signed_area(p)
    ok = np.abs(area) > 0
    p, w, area = p[ok], w[ok], area[ok]
    q = p * s - 0.5  # sample (i, j) at integer coordinates in q
    lo = np.maximum(np.ceil(q.min(axis=1)), 0).astype(np.int64)
    hi = np.minimum(np.floor(q.max(axis=1)), [sw - 1, sh - 1]).astype(np.int64)
    nx = np.maximum(hi[:, 0] - lo[:, 0] + 1, 0)
    ny = np.maximum(hi[:, 1] - lo[:, 1] + 1, 0)
    cnt = nx * ny
    rho = w / np.abs(area)[:, None] / (s * s)
    csum = np.cumsum(cnt)
    chunk = 4_000_000
    first = 0
    while first < p.shape[0]:
        base = csum[first] - cnt[first]
        last = max(int(np.searchsorted(csum, base + chunk, side="right")), first + 1)
        sel = np.arange(first, last)
        c = cnt[sel]
        t = np.repeat(sel, c)
        j = np.arange(t.size) - np.repeat(csum[sel] - c - base, c)
        ix = lo[t, 0] + j % np.maximum(nx[t], 1)
        iy = lo[t, 1] + j // np.maximum(nx[t], 1)
        pts = np.stack([ix, iy], axis=1).astype(np.float64)
        qa, qb, qc = q[t, 0], q[t, 1], q[t, 2]
        e0, e1, e2 = _edge_fn(qa, qb, pts), _edge_fn(qb, qc, pts), _edge_fn(qc, qa, pts)
        inside = ((e0 >= 0) & (e1 >= 0) & (e2 >= 0)) | ((e0 <= 0) & (e1 <= 0) & (e2 <= 0))
        _bincount_into(acc, (iy * sw + ix)[inside], rho[t[inside]])
        first = last
    img = acc.reshape(height, s, width, s, k).sum(axis=(1, 3))
    return img[..., 0] if squeeze else img

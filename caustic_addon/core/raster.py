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

__all__ = [
    "splat_exact",
    "splat_supersampled",
    "splat_points",
    "signed_area",
    "inside_fraction",
    "along",
]


def along(op, a, axis: int = 1, mean: bool = False) -> np.ndarray:
    """``a`` reduced along a short ``axis`` (a triangle's corners) by the binary ufunc ``op``
    (``np.minimum``, ``np.maximum``, ``np.add``), one slice after another: the numbers of
    ``a.min(axis)`` / ``a.max(axis)`` / ``a.sum(axis)`` (``mean``: ``a.mean(axis)``), which numpy
    reduces several times slower over a short middle axis."""
    a = np.asarray(a)
    n = a.shape[axis]
    sl = [slice(None)] * a.ndim

    def part(k):
        sl[axis] = k
        return a[tuple(sl)]

    out = part(0)
    for k in range(1, n):
        out = op(out, part(k))
    if mean:
        out = out / n
    return out if n > 1 else out.copy()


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
    lo = along(np.minimum, p)
    hi = along(np.maximum, p)
    area = signed_area(p)
    flo = np.floor(lo)
    fhi = np.floor(hi)
    inside_grid = (lo[:, 0] >= 0) & (lo[:, 1] >= 0) & (hi[:, 0] < width) & (hi[:, 1] < height)
    one = inside_grid & (flo[:, 0] == fhi[:, 0]) & (flo[:, 1] == fhi[:, 1])
    degen = ~one & _is_degenerate(p, degenerate_rtol)
    # whole weight into one texel: triangles inside one texel, and degenerate ones at the centroid
    direct = one | degen
    if direct.any():
        c = along(np.add, p[direct], mean=True)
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


def _is_degenerate(p, degenerate_rtol):
    lo, hi = along(np.minimum, p), along(np.maximum, p)
    ext = np.maximum(hi[:, 0] - lo[:, 0], hi[:, 1] - lo[:, 1])
    return ~(np.abs(signed_area(p)) > degenerate_rtol * ext * ext)


def inside_fraction(p, width: int, height: int, degenerate_rtol: float = 1e-10) -> np.ndarray:
    """Fraction of each triangle's area (m, 3, 2) inside the grid [0, width] x [0, height].

    Computed by clipping (Sutherland-Hodgman against the four sides), independently of the
    deposit, with :func:`splat_exact`'s rule for degenerate triangles (all or nothing, by the
    centroid's texel). So ``weight x (1 - inside_fraction)`` is what a deposit puts off the grid.
    """
    p = np.asarray(p, dtype=np.float64)
    m = p.shape[0]
    out = np.ones(m)
    if m == 0:
        return out
    lo, hi = along(np.minimum, p), along(np.maximum, p)
    inside = (lo[:, 0] >= 0) & (lo[:, 1] >= 0) & (hi[:, 0] <= width) & (hi[:, 1] <= height)
    degen = _is_degenerate(p, degenerate_rtol)
    c = along(np.add, p, mean=True)
    cin = (c[:, 0] >= 0) & (c[:, 0] < width) & (c[:, 1] >= 0) & (c[:, 1] < height)
    out[degen] = cin[degen]
    todo = np.nonzero(~inside & ~degen)[0]
    if todo.size == 0:
        return out
    poly = np.full((todo.size, 7, 2), np.nan)
    poly[:, :3] = p[todo]
    cnt = np.full(todo.size, 3)
    for axis, bound, keep_below in ((0, 0.0, False), (0, width, True), (1, 0.0, False), (1, height, True)):
        new = np.full_like(poly, np.nan)
        ncnt = np.zeros_like(cnt)
        rows = np.arange(todo.size)
        for k in range(poly.shape[1]):
            valid = k < cnt
            a = poly[:, k]
            b = poly[rows, np.where(k + 1 < cnt, k + 1, 0)]
            ia = a[:, axis] <= bound if keep_below else a[:, axis] >= bound
            ib = b[:, axis] <= bound if keep_below else b[:, axis] >= bound
            put = valid & ia
            new[rows[put], ncnt[put]] = a[put]
            ncnt += put
            cross = valid & (ia != ib)
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (bound - a[:, axis]) / (b[:, axis] - a[:, axis])
                q = a + t[:, None] * (b - a)
            new[rows[cross], ncnt[cross]] = q[cross]
            ncnt += cross
        poly = np.concatenate([new, np.full((todo.size, 1, 2), np.nan)], axis=1)
        cnt = ncnt
    x, y = poly[..., 0], poly[..., 1]
    k = np.arange(poly.shape[1])
    nxt = np.where(k[None] + 1 < cnt[:, None], k[None] + 1, 0)
    xn = np.take_along_axis(x, nxt, axis=1)
    yn = np.take_along_axis(y, nxt, axis=1)
    term = np.where(k[None] < cnt[:, None], x * yn - xn * y, 0.0)
    clipped = 0.5 * np.abs(np.nansum(term, axis=1))
    out[todo] = clipped / np.abs(signed_area(p[todo]))
    return np.clip(out, 0.0, 1.0)


def splat_points(p, weight, width: int, height: int):
    """Deposit point weights ``weight`` (m, k) at ``p`` (m, 2) bilinearly among the four texels
    whose centres surround each point (a tent of one texel: continuous in the position, so a
    point on a texel edge does not jump between texels on rounding). Returns ``(image (height,
    width, k), off (k,))``: what fell on texels outside the grid."""
    p = np.asarray(p, dtype=np.float64)
    w = np.asarray(weight, dtype=np.float64).reshape(p.shape[0], -1)
    k = w.shape[1]
    img = np.zeros((height * width, k))
    off = np.zeros(k)
    x = p[:, 0] - 0.5
    y = p[:, 1] - 0.5
    c0 = np.floor(x).astype(np.int64)
    r0 = np.floor(y).astype(np.int64)
    fx = x - c0
    fy = y - r0
    for dc, dr, f in (
        (0, 0, (1 - fx) * (1 - fy)),
        (1, 0, fx * (1 - fy)),
        (0, 1, (1 - fx) * fy),
        (1, 1, fx * fy),
    ):
        c, r = c0 + dc, r0 + dr
        ok = (c >= 0) & (c < width) & (r >= 0) & (r < height)
        ww = w * f[:, None]
        _bincount_into(img, (r * width + c)[ok], ww[ok])
        off += ww[~ok].sum(axis=0)
    return img.reshape(height, width, k), off


def splat_boxes(c, sides, weight, width: int, height: int):
    """Deposit ``weight`` (m, k) uniformly over axis-aligned rectangles centred at ``c`` (m, 2)
    with sides ``sides`` (m, 2) (x, y) in texels, with exact texel coverage (separable: the
    overlap along x times the overlap along y; a side of 0 is a line, or a point). Boxes over two
    texels on a side go row by row (:func:`_boxes_by_rows`). Returns ``(image (height, width,
    k), off (k,))``: what fell outside the grid."""
    c = np.asarray(c, np.float64)
    sides = np.asarray(sides, np.float64)
    w = np.asarray(weight, np.float64).reshape(c.shape[0], -1)
    k = w.shape[1]
    img = np.zeros((height * width, k))
    off = w.sum(axis=0)
    big = sides.max(axis=1) if sides.size else np.zeros(0)
    wide = big > 2.0
    if wide.any():
        off -= _boxes_by_rows(img, c[wide], sides[wide], w[wide], width, height)
    sel = ~wide  # the small boxes: a window of 3 x 3 texels each
    if sel.any():
        K = 3
        sd = np.maximum(sides[sel], 1e-12)  # (a point: its texel, as the limit of a small box)
        lo = c[sel] - 0.5 * sd
        hi = c[sel] + 0.5 * sd
        base = np.floor(lo).astype(np.int64)  # (q, 2)
        j = base[:, None, :] + np.arange(K)[None, :, None]  # (q, K, 2) texel index per axis
        ov = np.clip(np.minimum(hi[:, None], j + 1) - np.maximum(lo[:, None], j), 0.0, None)
        ov /= sd[:, None, :]
        ok = (j >= 0) & (j < np.array([width, height]))
        ov = np.where(ok, ov, 0.0)
        f = ov[:, None, :, 0] * ov[:, :, None, 1]  # (q, Ky, Kx)
        idx = j[:, :, None, 1] * width + j[:, None, :, 0]
        keep = f > 0
        q = np.nonzero(keep)
        ww = w[sel][q[0]] * f[keep][:, None]
        _bincount_into(img, idx[keep], ww)
        off -= ww.sum(axis=0)
    return img.reshape(height, width, k), off


def _boxes_by_rows(img, c, sides, w, width, height):
    """Add boxes wider than a few texels to ``img`` (height * width, k); returns what landed on
    the grid (k,). Each box row by row: its exact overlap with each row it covers, times its
    coverage along the row as four steps (where it enters and fills its first texel, where it
    leaves its last) summed along the row, so a box costs four entries per row, not one per
    texel (the sum leaves rounding, ~1e-16 of the row's total, right of a box)."""
    k = w.shape[1]
    sd = sides
    lo, hi = c - 0.5 * sd, c + 0.5 * sd
    Ky = int(np.ceil(sd[:, 1].max())) + 1
    y0 = np.floor(lo[:, 1]).astype(np.int64)
    rows = y0[:, None] + np.arange(Ky)[None]  # (q, Ky)
    with np.errstate(divide="ignore", invalid="ignore"):
        fy = np.clip(np.minimum(hi[:, None, 1], rows + 1) - np.maximum(lo[:, None, 1], rows), 0.0, None)
        fy = np.where(sd[:, None, 1] > 0, fy / sd[:, None, 1], 0.0)
    # within one row: all of it; across two: the second row holds the rest (exact for a thin box)
    y1 = np.floor(hi[:, 1]).astype(np.int64)
    one = y1 == y0
    fy[one] = (np.arange(Ky) == 0).astype(np.float64)
    two_y = y1 == y0 + 1
    if two_y.any():
        fy[two_y, 1] = 1.0 - fy[two_y, 0]
    fy = np.where((rows >= 0) & (rows < height), fy, 0.0)
    # along x: the coverage of texel i is the sum of these steps at columns up to i
    x0 = np.floor(lo[:, 0]).astype(np.int64)
    x1 = np.floor(hi[:, 0]).astype(np.int64)
    sx = np.maximum(sd[:, 0], 1e-300)
    first = np.where(x1 > x0, (x0 + 1 - lo[:, 0]) / sx, 1.0)
    # two texels: the second holds the rest (exactly, however thin the box); more: the inner
    # texels 1 / side each (a side over a texel, so no step is large)
    two = x1 == x0 + 1
    lastc = np.where(two, 1.0 - first, np.where(x1 > x0, (hi[:, 0] - x1) / sx, 1.0))
    inner = np.where(x1 > x0 + 1, 1.0 / sx, first)
    steps = np.stack([first, inner - first, lastc - inner, -lastc], axis=1)  # (q, 4)
    cols = np.stack([x0, x0 + 1, x1, x1 + 1], axis=1)
    cols = np.where(x1[:, None] > x0[:, None], cols, np.stack([x0, x0 + 1, x0 + 1, x0 + 1], axis=1))
    cols = np.clip(cols, -1, width) + 1  # a step left of the grid counts from its first column
    W2 = width + 2
    f = fy[:, :, None] * steps[:, None, :]  # (q, Ky, 4)
    idx = (np.clip(rows, 0, height - 1) * W2)[:, :, None] + cols[:, None, :]
    keep = fy[:, :, None] > 0
    keep = np.broadcast_to(keep, f.shape)
    q = np.nonzero(keep)
    buf = np.zeros((height * W2, k))
    _bincount_into(buf, idx[keep], w[q[0]] * f[keep][:, None])
    grid = np.cumsum(buf.reshape(height, W2, k), axis=1)[:, 1 : width + 1].reshape(height * width, k)
    img += grid
    return grid.sum(axis=0)  # what landed on the grid (the rest is off it), as the image holds it


def _split(e, ta, tb, c0, dc, limit):
    """Cut parameter intervals [ta, tb] of edges ``e`` where c0[e] + t dc[e] crosses an integer
    in [0, limit]. Returns the pieces (e, ta, tb) in order along each edge (no sorting needed:
    the crossings are generated in increasing t)."""
    c0e, dce = c0[e], dc[e]
    ca = c0e + ta * dce
    cb = c0e + tb * dce
    lo = np.maximum(np.ceil(np.minimum(ca, cb)), 0)
    hi = np.minimum(np.floor(np.maximum(ca, cb)), limit)
    n = np.where(dce != 0, np.maximum(hi - lo + 1, 0), 0).astype(np.int64)
    m = n + 1  # pieces per interval
    off = np.cumsum(m) - m
    tot = int(m.sum())
    owner = np.repeat(np.arange(e.size), m)
    j = np.arange(tot) - off[owner]  # piece index within its interval
    # breakpoint j (1..n) of interval i: the j-th crossing in increasing t, the integer
    # lo + (j - 1) going up or hi - (j - 1) going down (exact integers either way)
    inc = dce > 0
    k = np.where(inc, lo - 1, hi + 1)[owner] + np.where(inc, 1.0, -1.0)[owner] * j
    ta_o, tb_o = ta[owner], tb[owner]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (k - c0e[owner]) / dce[owner]
    t = np.minimum(np.maximum(t, ta_o), tb_o)  # np.clip's numbers
    # a piece starts at its interval's start or at its crossing, and ends where the next starts
    start = np.where(j == 0, ta_o, t)
    end = np.empty_like(start)
    end[:-1] = start[1:]
    last = j == n[owner]
    end[last] = tb_o[last]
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

"""Refinement of the ray grid where neighbouring rays took different paths (tracer-agnostic).

A ray-grid triangle is deposited whole only where its three corners took the same path (equal
path signatures). Elsewhere it is subdivided: the midpoints of its edges (in the light frame's
(s, t), where a segment is a great circle of directions, so the four children tile the parent
exactly and carry exactly its flux) are traced as new rays, and each child is kept, or refined
again, by the same test, level by level down to ``depth`` levels or until the extra rays reach
``budget``. What is still mixed then is deposited as three splats, a third of its flux at each
corner's landing point with that corner's weight (a photon-like estimate where paths are chaotic,
e.g. light trapped by TIR in a bunny's ear); its books follow each corner's fate. Nothing is
dropped.

``trace(s, t)`` returns a record dict of per-ray arrays (at least ``key`` and ``fate``); every
level traces all its new rays in one call (one GPU pass).
"""

from __future__ import annotations

import numpy as np

__all__ = ["refine", "Refined", "DEPTH", "BUDGET"]

DEPTH = 4  #: subdivision levels below the ray grid
BUDGET = 0.5  #: extra rays at most, as a fraction of the grid's rays


class Refined:
    """The result: rays (s, t) and their record, the refined triangles that took one path
    (``whole``), the leaves still mixed (``mixed``) and the triangles (grid or refined) whose
    corners all met no glass but differ in key (``missed``: direct light beside missed light),
    as index triples into the rays; the grid triangles not refined are the caller's."""

    def __init__(self, s, t, record, whole, mixed, missed, levels, traced):
        self.s, self.t, self.record = s, t, record
        self.whole, self.mixed, self.missed = whole, mixed, missed
        self.levels, self.traced = levels, traced


def _uniform(key, tris):
    k = key[tris]
    return (k[:, 0] == k[:, 1]) & (k[:, 1] == k[:, 2])


def refine(trace, s, t, record, tris, missed, depth: int = DEPTH, budget: int | None = None) -> Refined:
    """Refine the triangles ``tris`` (index triples into rays ``s``, ``t`` with ``record``) whose
    corners' keys differ; ``missed`` are the fate codes of rays that met no glass (triangles all
    of whose corners have one are left alone). ``budget``: the most new rays (default: unlimited)."""
    s = np.asarray(s, float)
    t = np.asarray(t, float)
    rec = {k: np.asarray(v) for k, v in record.items()}
    tris = np.asarray(tris, np.int64).reshape(-1, 3)
    all_missed = np.isin(rec["fate"][tris], missed).all(axis=1)
    mixed0 = ~_uniform(rec["key"], tris)
    cur = tris[mixed0 & ~all_missed]
    whole = [np.zeros((0, 3), np.int64)]
    gone = [tris[mixed0 & all_missed]]
    traced = 0
    level = 0
    edge_mid = {}  # edge code -> ray index (midpoints shared by neighbouring triangles)
    while cur.shape[0] and level < depth:
        # the three edge midpoints of every current triangle
        a, b, c = cur[:, 0], cur[:, 1], cur[:, 2]
        edges = np.stack([np.stack([a, b], 1), np.stack([b, c], 1), np.stack([c, a], 1)], 1).reshape(-1, 2)
        lo, hi = edges.min(axis=1), edges.max(axis=1)
        code = lo * np.int64(1 << 31) + hi
        uniq, inv = np.unique(code, return_inverse=True)
        known = (
            np.array([edge_mid.get(int(x), -1) for x in uniq], np.int64)
            if edge_mid
            else np.full(uniq.size, -1)
        )
        new = known < 0
        n_new = int(new.sum())
        if budget is not None and traced + n_new > budget:
            break
        ulo, uhi = uniq // np.int64(1 << 31), uniq % np.int64(1 << 31)
        ms = 0.5 * (s[ulo[new]] + s[uhi[new]])
        mt = 0.5 * (t[ulo[new]] + t[uhi[new]])
        r = trace(ms, mt)
        base = s.size
        idx = known.copy()
        idx[new] = base + np.arange(n_new)
        for x, i in zip(uniq[new].tolist(), idx[new].tolist(), strict=True):
            edge_mid[x] = i
        s = np.concatenate([s, ms])
        t = np.concatenate([t, mt])
        rec = {k: np.concatenate([v, np.asarray(r[k])[:n_new]]) for k, v in rec.items()}
        traced += n_new
        m = idx[inv].reshape(-1, 3)  # midpoints of edges ab, bc, ca
        mab, mbc, mca = m[:, 0], m[:, 1], m[:, 2]
        kids = np.concatenate(
            [
                np.stack([a, mab, mca], 1),
                np.stack([mab, b, mbc], 1),
                np.stack([mca, mbc, c], 1),
                np.stack([mab, mbc, mca], 1),
            ]
        )
        uni = _uniform(rec["key"], kids)
        off = np.isin(rec["fate"][kids], missed).all(axis=1)
        whole.append(kids[uni])
        gone.append(kids[~uni & off])
        cur = kids[~uni & ~off]
        level += 1
    return Refined(s, t, rec, np.concatenate(whole), cur, np.concatenate(gone), level, traced)

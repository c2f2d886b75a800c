"""TRANSPORT.md in numpy and float64 (Embree's candidate hit, recomputed exactly), for the GPU tests.

Written from TRANSPORT.md, not from the GLSL: the same record as caustic_addon.gpu.passes.paths
(fate, events, path signature with the same FNV-1a hash, landing UV, weight, Fresnel and
absorbed books, exit ray), so the GPU path search can be compared ray by ray. Planar receivers
with an affine UV map only (what the GPU passes take).
"""

from __future__ import annotations

import numpy as np

from caustic_addon.core import caustics as cc
from caustic_addon.core import optics
from caustic_addon.core.tracing import MeshTracer
from caustic_addon.gpu.passes.paths import CAP, EVENT_CAP, LANDED, MISSED_GLASS, MISSED_RECEIVER, merged_glass

MEDIA = 8
EV_ENTER, EV_LEAVE, EV_TIR, EV_PASS, EV_MIRROR = 1, 2, 3, 4, 5
M32 = np.uint64(0xFFFFFFFF)


def _mix(h, v):
    return ((h ^ np.asarray(v, np.uint64)) * np.uint64(16777619)) & M32


def trace(scene, o, d, channel=1, cap=EVENT_CAP):
    """Trace rays (o, d) (float64, localised scene) through ``scene``; returns the record dict."""
    v, f, nrm, gof, patch = merged_glass(scene.glasses)
    tr = MeshTracer(v, f, nrm)
    rc = cc._prepare_receiver(scene.receiver)
    p0, rn = rc.plane
    ior = np.array([g.ior[channel] for g in scene.glasses])
    ka = np.array([g.absorption for g in scene.glasses])
    col = np.array([g.color for g in scene.glasses])
    model = np.array([cc.MODEL_CODES[g.model] for g in scene.glasses])
    n = o.shape[0]
    o = np.array(o, float)
    d = np.array(d, float)
    fate = np.full(n, MISSED_GLASS)
    events = np.zeros(n, np.int64)
    key = np.full(n, 2166136261, np.uint64)
    uv = np.zeros((n, 2))
    w = np.ones((n, 3))
    fres = np.zeros((n, 3))
    absb = np.zeros((n, 3))
    S, D, t_rec = o.copy(), d.copy(), np.zeros(n)
    media = np.full((n, MEDIA), -1)
    depth = np.zeros(n, np.int64)
    exclude = np.full(n, -1)
    alive = np.ones(n, bool)
    first = True

    def ior_of(gid):
        return np.where(gid >= 0, ior[np.maximum(gid, 0)], 1.0)

    while alive.any():
        i = np.nonzero(alive)[0]
        if first:
            h = tr.intersect(o[i], d[i])
        else:
            h = tr.intersect(o[i], d[i], offset=1e-7, exclude=exclude[i])
        first = False
        den = d[i] @ rn
        with np.errstate(divide="ignore", invalid="ignore"):
            t_r = ((p0 - o[i]) @ rn) / den
        rec = np.isfinite(t_r) & (t_r > 0) & (~h["hit"] | (t_r < h["t"]))
        seg = np.where(rec, t_r, h["t"])
        inside = (depth[i] > 0) & (rec | h["hit"])
        top = media[i, np.maximum(depth[i] - 1, 0)]
        att = np.where(
            inside[:, None], np.exp(-ka[np.maximum(top, 0)] * np.where(inside, seg, 0)[:, None]), 1.0
        )
        absb[i] += w[i] * (1 - att)
        w[i] *= att
        # receiver
        ri = i[rec]
        direct = ri[events[ri] == 0]
        fate[direct] = MISSED_GLASS
        w[direct] = 0
        key[direct] = _mix(key[direct], 0xFFFFFFFF)
        land = ri[events[ri] > 0]
        pr = o[land] + t_r[rec][events[ri] > 0, None] * d[land]
        u = np.concatenate([pr - p0, np.ones((land.size, 1))], axis=1) @ rc.affine
        S[land], D[land], t_rec[land] = o[land], d[land], t_r[rec][events[ri] > 0]
        ok = (np.abs(u) < 1e6).all(axis=1)
        fate[land] = np.where(ok, LANDED, MISSED_RECEIVER)
        uv[land[ok]] = u[ok]
        key[land] = _mix(key[land], fate[land].astype(np.uint64) + np.uint64(0xFFFFFF00))
        alive[ri] = False
        # missed everything
        miss = ~rec & ~h["hit"]
        mi = i[miss]
        fate[mi] = np.where(events[mi] > 0, MISSED_RECEIVER, MISSED_GLASS)
        w[mi[events[mi] == 0]] = 0
        S[mi], D[mi] = o[mi], d[mi]
        key[mi] = _mix(key[mi], fate[mi].astype(np.uint64) + np.uint64(0xFFFFFF00))
        alive[mi] = False
        # glass events
        gsel = ~rec & h["hit"]
        gi = i[gsel]
        capped = events[gi] >= cap
        ci = gi[capped]
        fate[ci] = CAP
        S[ci], D[ci] = o[ci], d[ci]
        key[ci] = _mix(key[ci], np.uint64(CAP) + np.uint64(0xFFFFFF00))
        alive[ci] = False
        sel = np.nonzero(gsel)[0][~capped]
        gi = i[sel]
        if gi.size == 0:
            continue
        events[gi] += 1
        prim = h["prim"][sel]
        ng, ns = h["ng"][sel], h["ns"][sel]
        dd = d[gi]
        agree = np.sign(np.sum(dd * ns, 1)) == np.sign(np.sum(dd * ng, 1))
        nn = np.where(agree[:, None], ns, ng)
        g = gof[prim]
        pid = patch[prim].astype(np.uint64) * np.uint64(8)
        o[gi] = h["p"][sel]
        exclude[gi] = prim
        mir = model[g] == 2
        mi = gi[mir]
        d[mi] = optics.reflect(dd[mir], nn[mir])
        absb[mi] += w[mi] * (1 - col[g[mir]])
        w[mi] *= col[g[mir]]
        key[mi] = _mix(key[mi], pid[mir] + np.uint64(EV_MIRROR))
        rest = ~mir
        for j, gg, nj, gj, pj in zip(gi[rest], g[rest], nn[rest], ng[rest], pid[rest], strict=True):
            dj = d[j]
            entering = dj @ gj < 0
            stack = [x for x in media[j, : depth[j]]]
            n1 = ior_of(np.array(stack[-1] if stack else -1))
            new = list(stack)
            if entering:
                if len(new) < MEDIA:
                    new.append(gg)
            else:
                if gg in stack:
                    at = len(stack) - 1 - stack[::-1].index(gg)
                    del new[at]
                else:
                    n1 = ior[gg]
            n2 = ior_of(np.array(new[-1] if new else -1))
            ev = EV_ENTER if entering else EV_LEAVE
            if n1 == n2:
                ev = EV_PASS
            else:
                eta = n1 / n2
                t_dir, tir = optics.refract(dj[None], nj[None], eta)
                if tir[0]:
                    d[j] = t_dir[0]
                    key[j] = _mix(key[j], pj + np.uint64(EV_TIR))
                    continue
                _, T, _ = optics.fresnel_dielectric(dj[None], nj[None], eta)
                fres[j] += w[j] * (1 - T[0])
                w[j] *= T[0]
                d[j] = t_dir[0]
            if entering:
                absb[j] += w[j] * (1 - col[gg])
                w[j] *= col[gg]
            media[j] = -1
            media[j, : len(new)] = new
            depth[j] = len(new)
            key[j] = _mix(key[j], pj + np.uint64(ev))
    return {
        "uv": uv,
        "fate": fate,
        "events": events,
        "weight": w,
        "key": key.astype(np.int64),
        "fresnel": fres,
        "absorbed": absb,
        "S": S,
        "D": D,
        "t_r": t_rec,
    }

"""An independent reference for the caustic bake: an exact photon trace, histogrammed.

Written apart from ``caustic_addon.core`` (it reads only the scene dataclasses): its own light
sampling, its own Embree scene, its own Snell and Fresnel, its own receiver
lookup. It traces the same triangle mesh the bake sees, shaded as Cycles shades it: flat
triangles, the smooth normal interpolated barycentrically from the vertex normals and
normalised (the geometric normal where the smooth one is on the other side of the ray). The
light transport is the bake's model: in through one interface, out through the next (TIR there
ends the photon), straight to the receiver; Fresnel transmittance at both interfaces,
Beer-Lambert inside.

Photons are stratified (one jittered sample per cell of an M x M grid over the light's cone of
directions, equal solid angle per cell, or over a disk for a sun), so a texel's count
fluctuates only through the cells that straddle its preimage's boundary: the noise falls like
K^-3/4 with K photons per texel instead of K^-1/2. :func:`reference_noise` measures it by
tracing two independent jitters.
"""

from __future__ import annotations

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh


class _Mesh:
    def __init__(self, v, f, n=None):
        self.v = np.asarray(v, np.float64)
        self.f = np.asarray(f, np.int64)
        self.scene = rtcore_scene.EmbreeScene()
        self.mesh = TriangleMesh(self.scene, self.v.astype(np.float32), self.f.astype(np.int32))
        p = self.v[self.f]
        g = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        self.ng = g / np.linalg.norm(g, axis=1, keepdims=True)
        self.n = n

    def hit(self, o, d):
        r = self.scene.run(o.astype(np.float32), d.astype(np.float32), output=1)
        prim = r["primID"].astype(np.int64)
        ok = prim >= 0
        u = r["u"].astype(np.float64)
        w = r["v"].astype(np.float64)
        t = r["tfar"].astype(np.float64)
        return ok, prim, u, w, t

    def shade(self, prim, u, w):
        fv = self.f[prim]
        b = np.stack([1 - u - w, u, w], axis=1)
        ns = np.einsum("ik,ikj->ij", b, self.n[fv])
        return ns / np.sqrt(np.einsum("ij,ij->i", ns, ns))[:, None], self.ng[prim]


def _snell(d, n, n1, n2):
    """Refract d at a surface with normal n (either side). Returns (t, tir, T).

    Fresnel from the amplitude coefficients written with the indices themselves:
    rs = (n1 ci - n2 ct) / (n1 ci + n2 ct), rp = (n2 ci - n1 ct) / (n2 ci + n1 ct).
    """
    c = np.einsum("ij,ij->i", d, n)
    nn = n * np.where(c > 0, -1.0, 1.0)[:, None]
    ci = np.abs(c)
    k = n1 / n2
    sin2_t = k * k * (1 - ci * ci)
    tir = sin2_t >= 1
    ct = np.sqrt(np.clip(1 - sin2_t, 0, 1))
    t = k[:, None] * (d + ci[:, None] * nn) - ct[:, None] * nn
    t /= np.sqrt(np.einsum("ij,ij->i", t, t))[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        rs = (n1 * ci - n2 * ct) / (n1 * ci + n2 * ct)
        rp = (n2 * ci - n1 * ct) / (n2 * ci + n1 * ct)
    r = 0.5 * (rs * rs + rp * rp)
    r = np.where(tir | ~np.isfinite(r), 1.0, np.clip(r, 0, 1))
    return t, tir, 1 - r


def _pick(d, ns, ng):
    same = np.sign(np.sum(d * ns, axis=1)) == np.sign(np.sum(d * ng, axis=1))
    return np.where(same[:, None], ns, ng)


class Reference:
    """Photon-trace reference for a scene; ``image(photons_per_axis)`` is (size, size, 3)."""

    def __init__(self, scene, size, channel_ior=None):
        self.sc = scene
        self.size = size
        g_v, g_f, g_n, g_id = [], [], [], []
        off = 0
        for k, g in enumerate(scene.glasses):
            g_v.append(g.vertices)
            g_f.append(g.faces + off)
            g_n.append(g.normals)
            g_id.append(np.full(len(g.faces), k))
            off += len(g.vertices)
        self.origin = np.concatenate(g_v).mean(axis=0)
        self.glass = _Mesh(np.concatenate(g_v) - self.origin, np.concatenate(g_f), np.concatenate(g_n))
        self.gid = np.concatenate(g_id)
        rec = scene.receiver
        self.rec = _Mesh(rec.vertices - self.origin, rec.faces)
        self.rec_uv = rec.uv
        p = rec.vertices[rec.faces]
        world = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
        q = rec.uv
        uva = 0.5 * np.abs(
            (q[:, 1, 0] - q[:, 0, 0]) * (q[:, 2, 1] - q[:, 0, 1])
            - (q[:, 1, 1] - q[:, 0, 1]) * (q[:, 2, 0] - q[:, 0, 0])
        )
        dens = world / uva
        # texel world area for the tests' receivers: one affine chart covering the UV square
        assert np.allclose(dens, dens[0], rtol=1e-9), "reference assumes one affine UV chart"
        self.texel_area = dens[0] / size**2
        v = self.glass.v
        self.c = v.mean(axis=0)
        self.r = np.sqrt(((v - self.c) ** 2).sum(axis=1).max()) * 1.001
        self.ior = np.array([g.ior for g in scene.glasses])
        self.ka = np.array([g.absorption for g in scene.glasses])

    # photons ----------------------------------------------------------------------------------
    def _photons(self, m, rng, chunk, stratified=True):
        L = self.sc.light
        jj, ii = np.divmod(np.arange(m * m), m)
        for s in range(0, m * m, chunk):
            i = ii[s : s + chunk]
            j = jj[s : s + chunk]
            if stratified:
                a = (i + rng.random(i.size)) / m
                b = (j + rng.random(j.size)) / m
            else:  # plain photon mapping: independent uniform samples
                a = rng.random(i.size)
                b = rng.random(j.size)
            if L.kind == "SUN":
                w = L.direction
                e1 = np.cross(w, [1.0, 0, 0] if abs(w[0]) < 0.9 else [0, 1.0, 0])
                e1 /= np.linalg.norm(e1)
                e2 = np.cross(w, e1)
                rr = self.r * np.sqrt(a)
                ph = 2 * np.pi * b
                o = (
                    self.c
                    - 3 * self.r * w
                    + rr[:, None] * np.cos(ph)[:, None] * e1
                    + rr[:, None] * np.sin(ph)[:, None] * e2
                )
                d = np.broadcast_to(w, o.shape).copy()
                flux = np.full(i.size, L.strength * np.pi * self.r**2 / (m * m))
            else:
                lp = L.position - self.origin
                axis = self.c - lp
                dist = np.linalg.norm(axis)
                axis /= dist
                assert dist > self.r
                cmin = np.sqrt(1 - (self.r / dist) ** 2)
                e1 = np.cross(axis, [1.0, 0, 0] if abs(axis[0]) < 0.9 else [0, 1.0, 0])
                e1 /= np.linalg.norm(e1)
                e2 = np.cross(axis, e1)
                ct = 1 - a * (1 - cmin)
                st = np.sqrt(1 - ct * ct)
                ph = 2 * np.pi * b
                d = ct[:, None] * axis + (st * np.cos(ph))[:, None] * e1 + (st * np.sin(ph))[:, None] * e2
                o = np.broadcast_to(lp, d.shape).copy()
                omega = 2 * np.pi * (1 - cmin)
                flux = L.intensity * L.spot_factor(d) * omega / (m * m)
            yield o, d, flux

    def trace(self, o, d, channel):
        """Per photon: landed (bool), uv (n, 2), transmission (n,), and a fate code."""
        n = o.shape[0]
        fate = np.zeros(n, np.int8)  # 0 landed, 1 missed glass, 2 TIR, 3 missed receiver
        tr = np.zeros(n)
        ok, prim, u, w, t = self.glass.hit(o, d)
        fate[~ok] = 1
        i = np.nonzero(ok)[0]
        p = o[i] + t[i, None] * d[i]
        ns, ng = self.glass.shade(prim[i], u[i], w[i])
        nrm = _pick(d[i], ns, ng)
        ior = self.ior[self.gid[prim[i]], channel]
        inside = np.sum(d[i] * ng, axis=1) > 0
        n1 = np.where(inside, ior, 1.0)
        n2 = np.where(inside, 1.0, ior)
        t1, tir1, T1 = _snell(d[i], nrm, n1, n2)
        fate[i[tir1]] = 2
        k = ~tir1
        i, p, t1, T1, ior = i[k], p[k], t1[k], T1[k], ior[k]
        gi = self.gid[prim[i]]
        # start inside: a refracted ray running almost along the surface (IOR < 1 near TIR)
        # would otherwise start outside after float32 rounding and miss the far side
        inward = np.where((np.sum(d[i] * ng[k], axis=1) < 0)[:, None], -ng[k], ng[k])
        o2 = p + t1 * (1e-6 * self.r) + inward * (1e-6 * self.r)
        ok2, prim2, u2, w2, tt2 = self.glass.hit(o2, t1)
        # photons grazing an edge of the silhouette leave at once: straight on
        path = np.where(ok2, tt2 + 1e-6 * self.r, 0.0)
        ns2, ng2 = self.glass.shade(np.where(ok2, prim2, 0), u2, w2)
        nrm2 = _pick(t1, ns2, ng2)
        t2, tir2, T2 = _snell(t1, nrm2, ior, np.ones_like(ior))
        t2 = np.where(ok2[:, None], t2, d[i])
        T2 = np.where(ok2, T2, 1.0)
        tir2 &= ok2
        p2 = np.where(ok2[:, None], o2 + tt2[:, None] * t1, p)
        fate[i[tir2]] = 2
        k = ~tir2
        i, p2, t2 = i[k], p2[k], t2[k]
        tr_i = (T1 * T2 * np.exp(-self.ka[gi, channel] * path))[k]
        ok3, prim3, u3, w3, _ = self.rec.hit(p2 + t2 * (1e-9 * self.r), t2)
        fate[i[~ok3]] = 3
        i, tr_i = i[ok3], tr_i[ok3]
        q = self.rec_uv[prim3[ok3]]
        b0 = 1 - u3[ok3] - w3[ok3]
        uv = b0[:, None] * q[:, 0] + u3[ok3][:, None] * q[:, 1] + w3[ok3][:, None] * q[:, 2]
        tr[i] = tr_i
        return i, uv, tr, fate

    def image(self, photons_per_axis, seed=0, chunk=1 << 21, channels=(1,), stratified=True):
        """Texel-averaged irradiance (size, size) per channel, and the flux books.

        ``stratified=False`` is the plain photon histogram (the benchmark's baseline)."""
        rng = np.random.default_rng(seed)
        s = self.size
        imgs = {}
        books = {}
        for ch in channels:
            acc = np.zeros(s * s)
            book = np.zeros(5)  # emitted toward glass, landed, tir, missed receiver, fresnel/abs
            for o, d, flux in self._photons(photons_per_axis, rng, chunk, stratified):
                i, uv, tr, fate = self.trace(o, d, ch)
                col = np.floor(uv[:, 0] * s).astype(np.int64)
                row = np.floor(uv[:, 1] * s).astype(np.int64)
                inb = (col >= 0) & (col < s) & (row >= 0) & (row < s)
                acc += np.bincount((row * s + col)[inb], weights=(flux[i] * tr[i])[inb], minlength=s * s)
                on = fate != 1
                book[0] += flux[on].sum()
                book[1] += (flux[i] * tr[i])[inb].sum()
                book[2] += flux[fate == 2].sum()
                book[3] += flux[fate == 3].sum() + (flux[i] * tr[i])[~inb].sum()
            imgs[ch] = acc.reshape(s, s) / self.texel_area
            books[ch] = book
        return imgs, books


def rel_l1(a, b):
    return float(np.abs(np.asarray(a, float) - b).sum() / np.abs(b).sum())


def reference_noise(ref, m, channel=1):
    """Relative L1 of one reference image's noise, from two independent jitters: L1(a - b)/sqrt 2
    measured against their mean (for independent noise, |a - b| ~ sqrt 2 |noise|)."""
    a, _ = ref.image(m, seed=1, channels=(channel,))
    b, _ = ref.image(m, seed=2, channels=(channel,))
    a, b = a[channel], b[channel]
    return float(np.abs(a - b).sum() / np.sqrt(2) / (0.5 * (a + b)).sum()), 0.5 * (a + b)

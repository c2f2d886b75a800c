"""The caustic bake on a GPU host (issue 12): the GPU path search under the CPU bake's refinement.

For any glass and any receivers (any shape, several at once: exact hits on the receivers' own
BVH, the UV at the hit; :func:`supported` says what is left to numpy; :class:`GridPasses` still
takes one planar receiver with an affine UV map):

* :func:`bake_caustics_gpu` (``driver='core'``, the default): the CPU bake
  (:func:`caustic_addon.core.caustics.bake_caustics`: adaptive ray grid, refinement where corners'
  paths differ, exact deposit, flux books) with the GPU path search as its tracer
  (:class:`GPUTracer`: every batch of rays it asks for is one pass of ``glsl/transport.glsl`` on the
  glass's BVH, returned as the CPU tracer's :class:`~caustic_addon.core.transport.PathRecord`). The
  image is the numpy bake's up to float32 paths.
* :class:`CausticPasses`: the same, kept across runs for the live preview (the glass and the
  receiver are uploaded only when they change; the image lands in a float texture kept for the
  viewport).
* :class:`GridPasses` (``driver='passes'``): everything on the GPU but the bookkeeping: the path
  search over the whole ``rays x rays`` grid in one pass per IOR channel, subdivision where
  corners' paths differ (:mod:`.refine`: one pass per level, splats where still mixed, nothing
  dropped), the exact-coverage deposit (:mod:`.deposit`) and the resolve (:mod:`.resolve`). Its
  flux books (``extra['books']``) come from the read-back record, per cause: ``emitted`` (the ray
  grid's exact flux), ``landed``, every cause of :data:`caustic_addon.core.transport.BOOKS`,
  ``off_texture``, ``off_outline``, and ``splats`` (the part of ``landed`` given a third per
  corner); the BakeResult's fields have the numpy bake's meaning.

Where the CPU bake takes no tracer (before issue 11's bake), ``'passes'`` is the default and
:class:`CausticPasses` is a :class:`GridPasses`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ...core import caustics as cc
from ...core import transport as tp
from ...core.scene import BakeResult, BakeSettings, CausticScene, SceneError
from ..host import Host, ShaderSpec
from .deposit import Deposit, grid_emitted
from .paths import PathSearch, to_path_record
from .refine import BUDGET, DEPTH, refine
from .resolve import Resolve, texel_scale

__all__ = ["CausticPasses", "GridPasses", "GPUTracer", "bake_caustics_gpu", "supported", "DEPTH"]


def supported(scene: CausticScene) -> str | None:
    """None when the GPU bake (the path search under the CPU bake's refinement and deposit)
    handles ``scene``, else why not (one phrase). Receivers of any shape, several at once; of
    the planar ones with an affine UV map (whose plane extends past the outline for a path's last
    segment) all must lie on one plane, as the GPU path search has one such plane."""
    charts = [tp._affine_chart(r) for r in scene.all_receivers]
    first = next((c for c in charts if c is not None), None)
    for c in charts:
        if c is None or c is first:
            continue
        scale = max(float(np.ptp(r.vertices, axis=0).max()) for r in scene.all_receivers) or 1.0
        if (
            abs(abs(float(c[1] @ first[1])) - 1) > 1e-9
            or abs(float((c[0] - first[0]) @ first[1])) > 1e-9 * scale
        ):
            return "flat receivers with affine UV maps on more than one plane"
    return None


def grid_supported(scene: CausticScene) -> str | None:
    """None when :class:`GridPasses` (the all-GPU deposit) handle ``scene``: one planar receiver
    with an affine UV map, else why not."""
    if len(scene.all_receivers) > 1:
        return "several receivers"
    rc = cc._prepare_receiver(scene.receiver)
    if rc.affine is None:
        return "receiver is not a plane with an affine UV map"
    return None


def _plan(scene: CausticScene, dispersion: bool):
    """(IOR channel, colour mask) per ray pass: three with dispersion, one otherwise."""
    if dispersion and any(g.dispersive for g in scene.glasses):
        return [(0, (1.0, 0.0, 0.0)), (1, (0.0, 1.0, 0.0)), (2, (0.0, 0.0, 1.0))]
    return [(1, (1.0, 1.0, 1.0))]


@dataclass
class Geometry:
    """What the passes derived from a localised scene (float64, before upload)."""

    frame: cc.LightFrame
    radius: float
    texel_area: np.ndarray
    scale: np.ndarray
    plane: tuple
    affine: np.ndarray


#: the bake's books, as the CPU bake's (core.caustics.BOOK_LINES): what the light sends into the
#: ray grid, then what partitions it: received, each cause of core.transport.BOOKS, landed off
#: the texture, landed off the receiver's outline. extra['books'] also has "landed" (received +
#: off texture + off outline) and, for GridPasses, "splats" (the part of "landed" given a third
#: per corner)
BOOKS = ("emitted", "received", *tp.BOOKS, "off_texture", "off_outline")
_RUN_BOOKS = ("emitted", "landed", *tp.BOOKS, "splats")
#: rays that met no glass
OFF_GLASS = (tp.MISSED_GLASS, tp.DIRECT)
#: the BakeResult's dropped and lost flux (as the numpy bake's)
DROPPED = ("missed_receiver", "cap", "grazing", "off_texture", "off_outline")
LOST = ("fresnel", "absorbed", "colour")


COPY = ShaderSpec(
    name="caustic_copy",
    vertex_source="void main() { gl_Position = vec4(pos, 0.0, 1.0); }\n",
    fragment_source="void main() { out_color = texelFetch(tex_in, ivec2(gl_FragCoord.xy), 0); }\n",
    vertex_in=(("vec2", "pos"),),
    fragment_out=("out_color",),
    samplers=("tex_in",),
    libraries=(),
)


def _grid_and_texture(rays, size) -> tuple[int, int]:
    """(rays, size) as ints, or one sentence where they cannot make a bake."""
    n, size_ = int(rays), int(size)
    if n < 2 or size_ < 1:
        raise SceneError(f"Need at least 2x2 rays and 1x1 texels (got rays={rays}, size={size}).")
    return n, size_


class CausticPasses:
    """The bake of the live preview, kept across runs: the GPU path search (:class:`GPUTracer`)
    under the CPU bake's refinement and deposit, for one (rays, size); the image lands in a float
    texture per receiver kept for the viewport to draw (``image_textures``; ``image_texture`` is
    the first receiver's, the same object every run).

    ``set_scene(scene)`` uploads a localised scene (only what changed: a light drag uploads
    neither the glass's BVH nor the receiver); ``run(passes)`` bakes (``passes``: (IOR channel,
    colour mask) per ray pass, three with dispersion); ``image()`` reads the image back.
    """

    def __init__(self, host: Host, rays: int, size: int):
        self.host = host
        self.n, self.size = _grid_and_texture(rays, size)
        self.tracer: GPUTracer | None = None
        self.t_imgs = [host.texture(self.size, self.size)]  # one per receiver, the first kept
        self.fb_imgs = [host.framebuffer(self.t_imgs)]
        self.p_copy = host.shared_program(COPY)
        self.q_copy = host.fullscreen_mesh(self.p_copy)
        self.scene = None
        self.geometry = None
        self.emitted = None
        self.result = None
        self.timings = {}

    @property
    def paths(self) -> PathSearch:
        return self.tracer.paths

    def release(self):
        if self.tracer is not None:
            self.tracer.release()
        self.host.release(self.q_copy, *self.fb_imgs, *self.t_imgs)

    def set_scene(self, sc: CausticScene, emitted=None):
        """Upload a localised scene (``emitted`` is accepted for old callers: the bake computes
        the light's fluxes itself)."""
        why = supported(sc)
        if why is not None:
            raise SceneError(f"The GPU passes cannot bake this scene ({why}).")
        t0 = time.perf_counter()
        if self.tracer is None:
            self.tracer = GPUTracer(self.host, sc)
        else:
            self.tracer.paths.set_glass(sc.glasses)
            self.tracer.paths.set_receivers(sc.all_receivers)
        self.scene = sc
        self.geometry = True
        self.timings["upload"] = time.perf_counter() - t0

    def run(self, passes=((1, (1.0, 1.0, 1.0)),)):
        t0 = time.perf_counter()
        st = BakeSettings(rays=self.n, size=self.size, dispersion=len(passes) > 1)
        self.result = cc.bake_caustics(self.scene, st, trace_rays=self.tracer)
        h = self.host
        images = self._images()
        while len(self.t_imgs) < len(images):
            self.t_imgs.append(h.texture(self.size, self.size))
            self.fb_imgs.append(h.framebuffer([self.t_imgs[-1]]))
        for fb, img in zip(self.fb_imgs, images, strict=False):
            up = h.texture(self.size, self.size, img)
            try:
                h.draw(fb, self.p_copy, self.q_copy, textures={"tex_in": up})
            finally:
                h.release(up)
        self.timings["passes"] = time.perf_counter() - t0

    def _images(self) -> list:
        return self.result.images or [self.result.image]

    @property
    def image_texture(self):
        """The first receiver's image (the same texture object every run)."""
        return self.t_imgs[0]

    @property
    def image_textures(self) -> list:
        """One texture per receiver of the last run (``scene.all_receivers``' order)."""
        return self.t_imgs[: len(self._images())] if self.result else self.t_imgs[:1]

    def image(self, k: int = 0) -> np.ndarray:
        return self.host.read(self.fb_imgs[k])[..., :3]


class GridPasses:
    """The all-GPU pipeline for one (rays, size), kept across runs: the path search over the whole
    grid, subdivision where corners' paths differ (:mod:`.refine`), the GPU deposit and resolve.

    ``set_scene(scene)`` uploads a localised scene (only what changed); ``run()`` draws every pass;
    ``image()`` and ``per_ray()`` read back. ``release()`` frees all. Measured against the CPU
    bake's refinement on GPU records (:class:`CausticPasses`) on llvmpipe: about the same time,
    a larger error at equal rays (the ball at 64^2 rays 7.6% L1 against the numpy bake, where that
    is 0.0005%; the bunny at 128^2 42% against 3.3%), because a mixed leaf is splatted where the
    CPU bake cuts it along the boundary. It is here for a real GPU, where the CPU refinement may
    become what a bake waits for (``bench gpu`` times both).
    """

    def __init__(self, host: Host, rays: int, size: int):
        self.host = host
        self.n, self.size = _grid_and_texture(rays, size)
        self.paths = PathSearch(host)
        self.deposit = Deposit(host, self.size)
        self.resolve = Resolve(host, self.size)
        self.geometry: Geometry | None = None
        self.light = None
        self.emitted = None
        self.scene = None
        self.records = []  #: per ray pass of the last run: (record, refinement, mask)
        self.refine = True
        self.depth = DEPTH  #: refinement levels below the ray grid
        self.budget = BUDGET  #: refinement rays at most, as a fraction of the grid's
        self.timings = {}

    def release(self):
        self.paths.release()
        self.deposit.release()
        self.resolve.release()

    def set_scene(self, sc: CausticScene, emitted: np.ndarray | None = None):
        """Upload a localised scene. ``emitted``: :func:`grid_emitted` when already known."""
        why = grid_supported(sc)
        if why is not None:
            raise SceneError(f"The GPU passes cannot bake this scene ({why}).")
        t0 = time.perf_counter()
        self.paths.set_glass(sc.glasses)
        t1 = time.perf_counter()
        c, r = cc.glass_bounds(sc.glasses)
        try:
            frame = cc.fit_light_frame(sc.light, sc.glasses)
        except SceneError:
            frame = cc.fit_light_frame(sc.light, sc.glasses, _tracer(sc))  # says whether it is inside
        self.paths.set_frame(frame, r, self.n)
        rc = cc._prepare_receiver(sc.receiver)
        self.paths.set_receiver(sc.receiver, rc.plane, rc.affine)
        old = self.geometry
        if old is None or not _same_receiver(self.scene, sc):
            scale, area = texel_scale(sc.receiver, rc.affine, self.size)
            self.resolve.set_scale(scale)
        else:
            scale, area = old.scale, old.texel_area
        self.geometry = Geometry(frame, r, area, scale, rc.plane, rc.affine)
        if emitted is None:
            emitted = grid_emitted(frame, sc.light, self.n)
        self.emitted = emitted
        self.deposit.set_emitted(emitted)
        self.light = sc.light
        self.scene = sc
        self.timings.update(upload_glass=t1 - t0, upload_rest=time.perf_counter() - t1)

    # the passes ----------------------------------------------------------------------------
    def run(self, passes=((1, (1.0, 1.0, 1.0)),)):
        """Every pass; ``passes``: (IOR channel, colour mask) per ray pass (three with dispersion)."""
        t0 = time.perf_counter()
        self.deposit.clear()
        self.records = []
        col = np.asarray(self.light.color, float)
        for ch, mask in passes:
            m = np.asarray(mask, float)
            texs, fb = self.paths.trace_grid(self.n, ch)
            self.deposit.grid(texs, self.n, col * m)
            rec = self.paths.record(fb)
            extra = self._refine(rec, ch, col * m) if self.refine else None
            self.records.append((rec, extra, m))
        self.resolve.run(self.deposit.t_flux)
        self.timings["passes"] = time.perf_counter() - t0

    def _refine(self, rec, channel, light_rgb):
        """Subdivide the grid triangles whose corners' paths differ (:func:`.refine.refine`);
        deposit the children that landed on one path, and splats for the leaves still mixed."""
        n = self.n
        s0, t0 = cc._grid(self.geometry.frame, n)

        def trace(s, t):
            return self.paths.trace_st(s, t, channel)

        ref = refine(
            trace, s0, t0, rec, cc._grid_triangles(n), OFF_GLASS, self.depth, int(self.budget * n * n)
        )
        o, d = self.geometry.frame.rays(ref.s, ref.t)
        r = ref.record
        land = (r["fate"][ref.whole] == tp.LANDED).all(axis=1)
        wt = ref.whole[land]
        em = _tri_flux(self.geometry.frame, self.light, o, d, wt)
        self.deposit.triangles(r["uv"][wt], em[:, None] * r["weight"][wt].mean(axis=1) * light_rgb)
        # leaves still mixed: a third of the flux at each corner that landed, with its weight
        mx = ref.mixed
        em = _tri_flux(self.geometry.frame, self.light, o, d, mx)
        corner = mx.reshape(-1)
        ok = r["fate"][corner] == tp.LANDED
        uv = np.repeat(r["uv"][corner[ok]][:, None], 3, axis=1)
        flux = np.repeat(em / 3.0, 3)[ok][:, None] * r["weight"][corner[ok]] * light_rgb
        self.deposit.triangles(uv, flux)
        return ref

    @property
    def image_texture(self):
        return self.resolve.t_img

    def image(self) -> np.ndarray:
        return self.resolve.read()

    def per_ray(self) -> dict:
        """The last ray pass's grid record (n*n rows, ray index j*n + i)."""
        return self.records[-1][0]

    def books(self) -> dict:
        """Flux books of the last run per cause (W, per channel); see the module docstring."""
        n = self.n
        tris = cc._grid_triangles(n)
        em_grid = np.concatenate([self.emitted[0].reshape(-1), self.emitted[1].reshape(-1)])
        col = np.asarray(self.light.color, float)
        b = {k: np.zeros(3) for k in _RUN_BOOKS}
        for rec, ref, mask in self.records:
            lc = col * mask
            b["emitted"] += em_grid.sum() * lc
            k = rec["key"][tris]
            same = (k[:, 0] == k[:, 1]) & (k[:, 1] == k[:, 2])
            _tri_books(b, rec, tris[same], em_grid[same], lc)
            if ref is None:
                _tri_books(b, rec, tris[~same], em_grid[~same], lc, corners=True)
                continue
            o, d = self.geometry.frame.rays(ref.s, ref.t)
            for part, corners in ((ref.whole, False), (ref.mixed, True), (ref.missed, True)):
                em = _tri_flux(self.geometry.frame, self.light, o, d, part)
                _tri_books(b, ref.record, part, em, lc, corners)
            em = _tri_flux(self.geometry.frame, self.light, o, d, ref.mixed)
            w = ref.record["weight"][ref.mixed.reshape(-1)] * np.repeat(em / 3, 3)[:, None]
            b["splats"] += w.sum(axis=0) * lc
        return b


def _tracer(sc):
    from ...core.tracing import MeshTracer
    from .paths import merged_glass

    v, f, n, _, _ = merged_glass(sc.glasses)
    return MeshTracer(v, f, n)


def _same_receiver(a, b) -> bool:
    if a is None:
        return False
    ra, rb = a.receiver, b.receiver
    return (
        ra.vertices.shape == rb.vertices.shape
        and np.array_equal(ra.vertices, rb.vertices)
        and np.array_equal(ra.faces, rb.faces)
        and np.array_equal(ra.uv, rb.uv)
    )


def _tri_flux(frame, light, o, d, tris) -> np.ndarray:
    """Exact flux (W, before the light's colour) the light sends into each ray triangle."""
    if tris.shape[0] == 0:
        return np.zeros(0)
    em = cc._emitted(frame, light, o, d, tris)
    return em.sum(axis=1) / max(float(np.asarray(light.color, float).sum()), 1e-300)


def _tri_books(b, rec, tris, em, lc, corners: bool = False):
    """Add the books of triangles ``tris`` carrying ``em`` W (before the light's colour ``lc``):
    their corners' mean where the corners took one path (so one fate), else a third per corner
    (the splats)."""
    if tris.shape[0] == 0:
        return
    if corners:
        rows = tris.reshape(-1)
        e = np.repeat(em / 3.0, 3)[:, None] * lc[None]
        w, bk = rec["weight"][rows], rec["books"][rows]
    else:
        e = em[:, None] * lc[None]
        w, bk = rec["weight"][tris].mean(axis=1), rec["books"][tris].mean(axis=1)
    b["landed"] += (w * e).sum(axis=0)
    for k, name in enumerate(tp.BOOKS):
        b[name] += (bk[:, k] * e).sum(axis=0)


class GPUTracer:
    """The path search as the CPU bake's tracer: ``tracer(o, d, channel) -> PathRecord`` for
    :func:`caustic_addon.core.caustics.bake_caustics` (``trace_rays``), so that the same refinement
    and deposit run on GPU records. ``sc`` is the localised scene the bake traces in."""

    def __init__(self, host: Host, sc: CausticScene, cap: int = tp.DEFAULT_CAP):
        self.paths = PathSearch(host)
        self.paths.cap = int(cap)
        self.paths.set_glass(sc.glasses)
        c, r = cc.glass_bounds(sc.glasses)
        self.paths.set_receivers(sc.all_receivers)
        # rays come as (o, d): the frame only fills the uniforms
        self.paths.set_frame(cc.LightFrame("ORTHOGRAPHIC", c, np.eye(3)[0], np.eye(3)[1], np.eye(3)[2], r), r)
        self.rays = 0  #: rays traced
        self.max_events = 0  #: the most glass events on a path traced

    def __call__(self, o, d, channel: int = 1) -> tp.PathRecord:
        self.rays += len(o)
        flat = self.paths.trace_rays(o, d, channel)
        if len(o):
            self.max_events = max(self.max_events, int(flat["n_events"].max()))
        return to_path_record(flat, self.paths)

    def release(self):
        self.paths.release()


def bake_caustics_gpu(
    scene: CausticScene, settings: BakeSettings | None, host: Host, driver: str | None = None
) -> BakeResult:
    """The caustic bake on ``host``. The scene must be one the GPU passes take (:func:`supported`);
    :func:`caustic_addon.bake.bake_caustics` decides that.

    ``driver``: ``'core'`` runs the CPU bake's refinement and deposit
    (:func:`caustic_addon.core.caustics.bake_caustics`) on the GPU path search's records
    (:class:`GPUTracer`): the numpy bake's image but for float32 paths; ``'passes'`` runs
    :class:`GridPasses` (the path search over the whole grid, subdivision, the GPU deposit).
    Default: ``'core'``."""
    settings = settings or BakeSettings()
    driver = driver or "core"
    if driver == "passes":
        why = grid_supported(scene)
        if why is not None:
            raise SceneError(f"The GPU passes cannot bake this scene ({why}).")
        return _bake_grid(scene, settings, host)
    if driver != "core":
        raise ValueError(f"unknown driver {driver!r}: 'core' or 'passes'")
    if not scene.glasses:
        raise SceneError("No glass to bake.")
    why = supported(scene)
    if why is not None:
        raise SceneError(f"The GPU passes cannot bake this scene ({why}).")
    t0 = time.perf_counter()
    tracer = GPUTracer(host, scene.localized(), getattr(settings, "cap", tp.DEFAULT_CAP))
    try:
        t1 = time.perf_counter()
        r = cc.bake_caustics(scene, settings, trace_rays=tracer)
    finally:
        tracer.release()
    r.backend = host.name
    r.seconds = time.perf_counter() - t0
    tm = r.extra.setdefault("timings", {})
    tm["upload"] = t1 - t0
    tm["gpu"] = tracer.paths.seconds
    r.extra["search"] = "bvh"
    r.extra["driver"] = "core"
    r.extra["max_events"] = tracer.max_events
    return r


def _bake_grid(scene: CausticScene, settings: BakeSettings, host: Host) -> BakeResult:
    """The bake by :class:`GridPasses` (see :func:`bake_caustics_gpu`)."""
    t0 = time.perf_counter()
    if not scene.glasses:
        raise SceneError("No glass to bake.")
    sc = scene.localized()
    passes = GridPasses(host, settings.rays, settings.size)
    try:
        passes.set_scene(sc)
        t1 = time.perf_counter()
        passes.run(_plan(sc, settings.dispersion))
        tg = time.perf_counter()
        image = passes.image()
        in_texture = passes.deposit.read().astype(np.float64).sum(axis=(0, 1))
        t2 = time.perf_counter()
        b = passes.books()
        g = passes.geometry
        records = passes.records
        # the GPU's share: the path search's passes, the deposits and the resolve with the reads
        gpu = passes.paths.seconds + passes.deposit.seconds + (t2 - tg)
        timings = dict(passes.timings, prepare=t1 - t0, passes_and_read=t2 - t1, gpu=gpu)
    finally:
        passes.release()
    on = g.scale > 0
    received = (image.astype(np.float64) * (g.texel_area * on)[..., None]).sum(axis=(0, 1))
    books = dict(
        b, received=received, off_texture=b["landed"] - in_texture, off_outline=in_texture - received
    )
    reached = books["emitted"] - books["missed_glass"] - books["direct"]
    lost = sum(books[k] for k in LOST)
    dropped = sum(books[k] for k in DROPPED)
    others = received + lost + dropped + books["missed_glass"] + books["direct"]
    last = records[-1]
    ref = last[1]
    n_parts = 0 if ref is None else int(ref.whole.shape[0] + ref.mixed.shape[0])
    return BakeResult(
        image=np.ascontiguousarray(image, dtype=np.float32),
        flux_emitted=float(reached.mean()),
        flux_received=float(received.mean()),
        flux_dropped=float(dropped.mean()),
        seconds=time.perf_counter() - t0,
        rays=passes.n,
        size=passes.size,
        backend=host.name,
        flux_lost=float(lost.mean()),
        extra={
            "flux_rgb": {"emitted": reached, "received": received, "dropped": dropped, "lost": lost},
            "books": books,
            "imbalance": float(np.abs(books["emitted"] - others).max() / max(books["emitted"].max(), 1e-300)),
            "triangles": 2 * (passes.n - 1) ** 2 + n_parts,
            "split_triangles": n_parts,
            "splat_triangles": 0 if ref is None else int(ref.mixed.shape[0]),
            "refined_rays": 0 if ref is None else int(ref.traced),
            "dropped_triangles": 0,
            "texel_area": g.texel_area,
            "timings": timings,
            "light_frame": g.frame,
            "origin": sc.origin,
            "coverage": "exact",
            "search": "bvh",
            "driver": "passes",
            "per_ray": last[0],
            "max_events": int(last[0]["n_events"].max()),
            "splat_share": float(books["splats"].mean() / max(books["landed"].mean(), 1e-300)),
        },
    )

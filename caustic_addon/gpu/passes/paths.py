"""The path search on a GPU host: every ray from the light followed through the glass to the receiver.

One full-screen pass per ray batch (``glsl/transport.glsl``: the light transport of
docs/TRANSPORT.md, the twin of :func:`caustic_addon.core.transport.trace`, every surface met found
exactly by traversing the glass's BVH, ``glsl/bvh.glsl`` / :mod:`caustic_addon.gpu.bvh`). Rays
are the light frame's ``rays x rays`` grid (pixel (i, j) is grid ray (s_i, t_j), as
:func:`caustic_addon.core.caustics._grid`), or any frame parameters (s, t), or any rays (o, d),
given in textures.

A pass writes six float32 RGBA targets (Blender's framebuffers take no more), the per-ray record:

====  =====================================  ========================================
slot  xyz                                    w
====  =====================================  ========================================
0     landing u, v; fate + 8 (receiver       glass events
      face + 1)
1     weight R, G, B (landed or carried)     low 16 bits of the path hash
2     Fresnel book R, G, B                   high 16 bits of the path hash
3     absorbed book R, G, B (or exit origin) event codes 0 (or 0, 1)
4     colour book R, G, B (or exit dir.)     event codes 1 (or 2, 3)
5     event codes 2..5 (or 4..11)
====  =====================================  ========================================

With ``exit_rays=True`` slots 3 and 4 hold the exit ray (the last glass event's point and the
direction leaving it) instead of the absorbed and colour books (per-ray irradiance needs the
former, the bake the latter).

:meth:`PathSearch.record` reads it back as flat arrays and :func:`to_path_record` turns those
into the CPU tracer's :class:`~caustic_addon.core.transport.PathRecord` (fates, event codes, books
per cause, weights), so the CPU bake's refinement and deposit can run on GPU records. Event codes
are exact for paths of up to 12 events when the glass has fewer than 512 smoothing patches (two
codes per float), else up to 6; a longer path's next two event columns hold the GPU's 32-bit
path hash instead, so that :meth:`PathRecord.key` still tells paths apart.

:class:`PathSearch` keeps the glass (BVH, faces, materials), the light frame and the receivers
(their own BVH, after the glass's in the same textures: any shape, several at once, exact hits
with the UV at the hit; an affine planar receiver also extends past its outline for a path's
last segment, as the CPU tracer's) on the GPU between passes; only what changed is uploaded
again (a light drag re-uploads nothing but the frame's uniforms).
"""

from __future__ import annotations

import hashlib
import time

import numpy as np

from ...core import caustics as cc
from ...core import transport as tp
from ...core.scene import SceneError
from ..bvh import FACE_ROW, NODE_ROW, GlassTextures, pack_glass
from ..host import Host, ShaderSpec

__all__ = ["TRACE", "PathSearch", "merged_glass", "record_from_slots", "to_path_record", "EVENT_CAP"]

EVENT_CAP = tp.DEFAULT_CAP  #: glass events a path may have (docs/TRANSPORT.md, point 4)
#: each segment starts at least this far (relative to the glass's size) off the surface it leaves
#: (and 8 float32 ulps of the hit point's coordinates: transport.glsl tp_offset)
START_OFFSET = 1e-7
#: a receiver hit this close behind a glass hit wins (a glass standing on the receiver), relative
#: to the glass's size: core/transport.py's CONTACT (1e-9) is below float32's resolution
CONTACT = 1e-6

FRAME_UNIFORMS = (
    ("vec4", "frame_o"),
    ("vec4", "frame_x"),
    ("vec4", "frame_y"),
    ("vec4", "frame_w"),
    ("vec4", "frame_p"),  # half, kind (0 perspective, 1 orthographic), rays, glass radius
)

FRAME_GLSL = """
/* ray (origin, direction) of frame parameters (s, t) in [-1, 1]^2, in float32 */
void frame_ray(vec2 st, out vec3 o, out vec3 d)
{
  vec3 off = frame_p.x * (st.x * frame_x.xyz + st.y * frame_y.xyz);
  if (frame_p.y > 0.5) {
    o = frame_o.xyz + off;
    d = frame_w.xyz;
  } else {
    o = frame_o.xyz;
    d = normalize(frame_w.xyz + off);
  }
}

/* frame parameters of grid ray (i, j) of an n x n grid */
vec2 grid_st(ivec2 c, float n)
{
  return vec2(-1.0 + 2.0 * float(c.x) / (n - 1.0), -1.0 + 2.0 * float(c.y) / (n - 1.0));
}
"""

TRACE = ShaderSpec(
    name="caustic_trace",
    vertex_source="void main() { gl_Position = vec4(pos, 0.0, 1.0); }\n",
    fragment_source=FRAME_GLSL
    + """
void main()
{
  ivec2 c = ivec2(gl_FragCoord.xy);
  vec3 o, d;
  bool valid = true;
  if (u_ray_mode == 0) {
    frame_ray(grid_st(c, frame_p.z), o, d);
  } else {
    vec4 q = texelFetch(tex_ray_a, c, 0);
    valid = q.w > 0.0;
    if (u_ray_mode == 1) {
      frame_ray(q.xy, o, d);
    } else {
      o = q.xyz;
      d = normalize(texelFetch(tex_ray_b, c, 0).xyz);
    }
  }
  if (!valid) {
    out_hit = vec4(0.0, 0.0, float(TP_MISSED_GLASS), 0.0);
    out_w = vec4(0.0);
    out_fr = vec4(0.0);
    out_ab = vec4(0.0);
    out_co = vec4(0.0);
    out_ev = vec4(0.0);
    return;
  }
  TPResult r = tp_trace(o, d, u_channel, u_offset, u_contact, u_cap, u_pack2 != 0, u_rroot,
                        u_plane != 0, rec_p0.xyz, rec_n.xyz, rec_a);
  out_hit = vec4(r.uv, float(r.fate) + 8.0 * float(r.rface + 1), float(r.events));
  out_w = vec4(r.weight, float(r.key & 65535u));
  out_fr = vec4(r.fresnel, float(r.key >> 16));
  out_ab = vec4(u_exit != 0 ? r.exit_o : r.absorbed, r.ev[0]);
  out_co = vec4(u_exit != 0 ? r.exit_d : r.colour, r.ev[1]);
  out_ev = vec4(r.ev[2], r.ev[3], r.ev[4], r.ev[5]);
}
""",
    vertex_in=(("vec2", "pos"),),
    fragment_out=("out_hit", "out_w", "out_fr", "out_ab", "out_co", "out_ev"),
    uniforms=FRAME_UNIFORMS
    + (
        ("mat4", "rec_a"),
        ("vec4", "rec_p0"),
        ("vec4", "rec_n"),
        ("int", "u_rroot"),
        ("int", "u_plane"),
        ("int", "u_channel"),
        ("int", "u_cap"),
        ("int", "u_ray_mode"),
        ("int", "u_pack2"),
        ("int", "u_exit"),
        ("float", "u_offset"),
        ("float", "u_contact"),
    ),
    samplers=("tex_faces", "tex_nodes", "tex_mat", "tex_ray_a", "tex_ray_b"),
    libraries=("optics", "bvh", "transport"),
    defines=(("FACE_ROW", str(FACE_ROW)), ("NODE_ROW", str(NODE_ROW))),
)

N_SLOTS = len(TRACE.fragment_out)


def v4(a, w=0.0):
    return np.array([*np.asarray(a, float)[:3], w])


merged_glass = tp.merged_glass


def materials(glasses) -> np.ndarray:
    """(3, n_glass, 4) float32: IOR R, G, B and model; Ka; colour (see transport.glsl)."""
    mat = np.zeros((3, len(glasses), 4))
    for k, g in enumerate(glasses):
        mat[0, k, :3] = g.ior
        mat[0, k, 3] = tp.MODEL_CODES[g.model]
        mat[1, k, :3] = g.absorption
        mat[2, k, :3] = g.color
    return mat.astype(np.float32)


def _glass_key(glasses) -> str:
    h = hashlib.sha1()
    for g in glasses:
        for a in (g.vertices, g.faces, g.normals if g.normals is not None else np.zeros(0)):
            h.update(np.ascontiguousarray(a).tobytes())
            h.update(str(a.shape).encode())
    return h.hexdigest()


class PathSearch:
    """GPU resources of the path search: the glass, the frame, the receiver; ray batches traced on
    demand. ``release()`` frees everything."""

    def __init__(self, host: Host):
        self.host = host
        self._made = []
        self.p_trace = host.shared_program(TRACE)
        self.q_trace = self._keep(host.fullscreen_mesh(self.p_trace))
        self.t_dummy = self._keep(host.texture(1, 1))
        self._glass_objs = []
        self._receiver_objs = []
        self.glass_key = None
        self.receiver_key = None
        self.glass: GlassTextures | None = None
        self.t_faces = self.t_nodes = self.t_mat = None
        self.receivers: tp.ReceiverSet | None = None
        self._rec_tex = None  #: the receivers' (faces, nodes) texel arrays before the offsets
        self.plane_k = -1  #: the receiver whose plane extends past its outline (-1: none)
        self.rroot = -1
        self.frame_uniforms = None
        self.frame = None
        self.receiver_uniforms = None
        self.scale = 1.0
        self.pack2 = True
        self._targets = {}  # (width, height) -> (textures, framebuffer)
        self.cap = EVENT_CAP
        self.uploads = {"glass": 0, "receiver": 0}  #: how often each was uploaded (the preview's test)
        self.seconds = 0.0  #: wall time in this object's passes (upload, draw, read-back), summed

    def _keep(self, obj):
        self._made.append(obj)
        return obj

    def release(self):
        self.host.release(*reversed(self._glass_objs), *reversed(self._receiver_objs))
        for texs, fb in self._targets.values():
            self.host.release(fb, *texs)
        self.host.release(*reversed(self._made))
        self._glass_objs, self._receiver_objs, self._made, self._targets = [], [], [], {}

    # scene ---------------------------------------------------------------------------------
    def set_glass(self, glasses) -> bool:
        """Upload the glass (localised); True when the meshes changed (the BVH is built only
        then). Materials are uploaded again every time (a few texels)."""
        key = _glass_key(glasses)
        h = self.host
        changed = key != self.glass_key
        if changed:
            h.release(*reversed(self._glass_objs))
            self._glass_objs = []
            self.t_mat = self.t_faces = self.t_nodes = None
            v, f, n, gof, patch = merged_glass(glasses)
            self.glass = pack_glass(v, f, n, gof, patch)
            self.scale = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0))) or 1.0
            self.pack2 = int(patch.max()) * 8 + 4 + 1 < 4096
            self.glass_key = key
            self.uploads["glass"] += 1
            self._upload_trees()
        mat = materials(glasses)
        if self.t_mat is not None:
            h.release(self.t_mat)
            self._glass_objs.remove(self.t_mat)
        self.t_mat = h.texture(mat.shape[1], mat.shape[0], mat)
        self._glass_objs.append(self.t_mat)
        return changed

    def set_frame(self, frame: cc.LightFrame, radius: float, n: int = 2):
        self.frame = frame
        self.frame_uniforms = {
            "frame_o": v4(frame.origin),
            "frame_x": v4(frame.x),
            "frame_y": v4(frame.y),
            "frame_w": v4(frame.w),
            "frame_p": np.array([frame.half, 1.0 if frame.kind == "ORTHOGRAPHIC" else 0.0, n, radius]),
        }

    def _upload_trees(self):
        """The glass's tree and faces, then the receivers' (their node and face indices moved past
        the glass's), in one pair of textures."""
        h = self.host
        h.release(*[t for t in (self.t_faces, self.t_nodes) if t is not None])
        for t in (self.t_faces, self.t_nodes):
            if t in self._glass_objs:
                self._glass_objs.remove(t)
        gt = self.glass
        faces, nodes = gt.faces, gt.nodes
        self.rroot = -1
        if self._rec_tex is not None:
            rf, rn = self._rec_tex
            face_off = gt.faces.shape[0] * FACE_ROW
            node_off = gt.nodes.shape[0] * NODE_ROW
            rn = rn.reshape(-1, 4, 4).copy()
            for c in range(2):
                ref, cnt = rn[:, 2 * c, 3], rn[:, 2 * c + 1, 3]
                inner = (cnt == 0) & (ref >= 0)
                leaf = cnt > 0
                ref[inner] += node_off
                ref[leaf] += face_off
            if node_off + rn.shape[0] >= 1 << 24 or face_off + rf.shape[0] * FACE_ROW >= 1 << 24:
                raise SceneError("The glass and the receivers have too many faces for the GPU passes (2^24).")
            faces = np.concatenate([faces, rf])
            nodes = np.concatenate([nodes, rn.reshape(-1, 4 * NODE_ROW, 4).astype(np.float32)])
            self.rroot = node_off
        self.t_faces = h.texture(faces.shape[1], faces.shape[0], faces)
        self.t_nodes = h.texture(nodes.shape[1], nodes.shape[0], nodes)
        self._glass_objs += [self.t_faces, self.t_nodes]

    def set_receivers(self, receivers) -> bool:
        """Upload the receivers (localised, any shape, several at once: :class:`~caustic_addon.core.
        transport.ReceiverSet` numbering). The first planar one with an affine UV chart extends past
        its outline for a path's last segment (as the CPU tracer); another affine one must lie on
        its plane. True when they changed (the receivers' BVH is built only then)."""
        receivers = list(receivers)
        key = hashlib.sha1(
            b"".join(
                np.ascontiguousarray(a).tobytes() for r in receivers for a in (r.vertices, r.faces, r.uv)
            )
        ).hexdigest()
        changed = key != self.receiver_key
        if changed:
            R = tp.prepare_receivers(receivers)
            v = np.concatenate([r.vertices for r in receivers])
            offs = np.cumsum([0] + [r.vertices.shape[0] for r in receivers])[:-1]
            f = np.concatenate([r.faces + o for r, o in zip(receivers, offs, strict=True)])
            if f.shape[0] >= 1 << 21:
                raise SceneError(f"The receivers have {f.shape[0]} faces; the GPU passes take at most 2^21.")
            packed = pack_glass(v, f, np.zeros_like(v), R.receiver_of_face, R.island)
            o = packed.order
            ft = packed.faces.reshape(-1, 6, 4).copy()
            m = f.shape[0]
            ft[:m, 3:, :] = 0.0
            ft[:m, 3:, :2] = R.uv[o]
            self._rec_tex = (ft.reshape(packed.faces.shape).astype(np.float32), packed.nodes)
            self.receivers = R
            self.receiver_triangles = v[f]
            self.receiver_key = key
            self.uploads["receiver"] += 1
            if self.glass is not None:
                self._upload_trees()
        R = self.receivers
        ks = [k for k, a in enumerate(R.affine) if a is not None]
        self.plane_k = ks[0] if ks else -1
        A = np.zeros((4, 4))
        p0 = nn = np.zeros(3)
        if ks:
            p0, nn, chart = R.affine[ks[0]]
            A[0], A[1] = chart[:, 0], chart[:, 1]
        self.receiver_uniforms = {"rec_a": A, "rec_p0": v4(p0), "rec_n": v4(nn), "u_plane": int(bool(ks))}
        self.receiver_plane = (np.asarray(p0, float), np.asarray(nn, float))
        return changed

    def set_receiver(self, receiver, plane=None, affine=None) -> bool:
        """One receiver (``plane`` and ``affine`` are accepted for old callers: the chart is
        found again)."""
        return self.set_receivers([receiver])

    # passes --------------------------------------------------------------------------------
    def targets(self, width: int, height: int):
        key = (int(width), int(height))
        if key not in self._targets:
            h = self.host
            texs = [h.texture(width, height) for _ in range(N_SLOTS)]
            self._targets[key] = (texs, h.framebuffer(texs))
        return self._targets[key]

    def _uniforms(self, channel, mode, n, exit_rays=False):
        u = dict(self.frame_uniforms, **self.receiver_uniforms)
        u["u_rroot"] = int(self.rroot)
        u["frame_p"] = u["frame_p"].copy()
        u["frame_p"][2] = n
        u.update(
            u_channel=int(channel),
            u_cap=int(self.cap),
            u_ray_mode=int(mode),
            u_pack2=int(self.pack2),
            u_exit=int(bool(exit_rays)),
            u_offset=START_OFFSET * self.scale,
            u_contact=CONTACT * self.scale,
        )
        return u

    def _tex(self, a=None, b=None):
        return {
            "tex_faces": self.t_faces,
            "tex_nodes": self.t_nodes,
            "tex_mat": self.t_mat,
            "tex_ray_a": a or self.t_dummy,
            "tex_ray_b": b or self.t_dummy,
        }

    def trace_grid(self, n: int, channel: int = 1):
        """Trace the n x n grid into the (n, n) targets (kept on the GPU: ``targets(n, n)``)."""
        texs, fb = self.targets(n, n)
        self.host.draw(
            fb, self.p_trace, self.q_trace, uniforms=self._uniforms(channel, 0, n), textures=self._tex()
        )
        return texs, fb

    def _trace_batch(self, a, b, mode, channel, exit_rays=False, width=512) -> dict:
        t0 = time.perf_counter()
        try:
            return self._trace_batch_timed(a, b, mode, channel, exit_rays, width)
        finally:
            self.seconds += time.perf_counter() - t0

    def _trace_batch_timed(self, a, b, mode, channel, exit_rays, width) -> dict:
        m = a.shape[0]
        if m == 0:
            return record_from_slots([np.zeros((0, 4), np.float32)] * N_SLOTS, exit_rays)
        # rays in tiles of 4 x 4 texels, in the order given (neighbouring rays share a tile: the
        # shader's lanes then follow similar paths)
        w = max(4, min(width, -(-m // 4) * 4))
        w = -(-w // 4) * 4
        per_row = w // 4
        tiles = -(-m // 16)
        rows = -(-tiles // per_row) * 4
        k = np.arange(m)
        tile, within = k // 16, k % 16
        x = (tile % per_row) * 4 + within % 4
        y = (tile // per_row) * 4 + within // 4
        h = self.host
        ta = np.zeros((rows, w, 4), np.float32)
        ta[y, x, : a.shape[1]] = a
        ta[y, x, 3] = 1.0
        tex_a = h.texture(w, rows, ta)
        tex_b = None
        if b is not None:
            tb = np.zeros((rows, w, 4), np.float32)
            tb[y, x, :3] = b
            tex_b = h.texture(w, rows, tb)
        try:
            _, fb = self.targets(w, rows)
            h.draw(
                fb,
                self.p_trace,
                self.q_trace,
                uniforms=self._uniforms(channel, mode, 2, exit_rays),
                textures=self._tex(tex_a, tex_b),
            )
            slots = [self.host.read(fb, s)[y, x] for s in range(N_SLOTS)]
            return record_from_slots(slots, exit_rays)
        finally:
            h.release(tex_a, *([tex_b] if tex_b is not None else []))

    def trace_st(self, s, t, channel: int = 1, exit_rays: bool = False) -> dict:
        """Trace rays of frame parameters (s, t); returns their record (see :func:`record_from_slots`)."""
        st = np.stack([np.asarray(s, float).reshape(-1), np.asarray(t, float).reshape(-1)], 1)
        return self._trace_batch(st, None, 1, channel, exit_rays)

    def trace_rays(self, o, d, channel: int = 1, exit_rays: bool = False) -> dict:
        """Trace rays (o, d) (localised scene coordinates)."""
        o = np.asarray(o, float).reshape(-1, 3)
        return self._trace_batch(o, np.asarray(d, float).reshape(-1, 3), 2, channel, exit_rays)

    def record(self, fb) -> dict:
        """Read a grid pass's record back (ray index j * n + i)."""
        t0 = time.perf_counter()
        slots = [self.host.read(fb, k).reshape(-1, 4) for k in range(N_SLOTS)]
        self.seconds += time.perf_counter() - t0
        return record_from_slots(slots)


def _decode_events(ev, n_events, pack2, cap, key32):
    """(n, cap) int32 event codes from the record's event floats (see the module docstring)."""
    n = ev.shape[0]
    out = np.full((n, cap), -1, np.int32)
    e = np.rint(ev).astype(np.int64)  # (n, 6)
    if pack2:
        codes = np.stack([e % 4096, e // 4096], axis=2).reshape(n, -1) - 1  # (n, 12)
    else:
        codes = e - 1
    k = min(cap, codes.shape[1])
    out[:, :k] = codes[:, :k]
    out[np.arange(cap)[None, :] >= n_events[:, None]] = -1
    # longer paths: the next two columns hold the GPU's path hash (key() still tells them apart)
    long_ = n_events > codes.shape[1]
    if long_.any() and cap > codes.shape[1] + 1:
        out[long_, codes.shape[1]] = (key32[long_] & 0xFFFFFF).astype(np.int32)
        out[long_, codes.shape[1] + 1] = (key32[long_] >> 24).astype(np.int32)
    return out


def record_from_slots(slots, exit_rays: bool = False) -> dict:
    """The six read-back slots as flat per-ray arrays: ``key`` (the GPU's 32-bit path hash),
    ``fate``, ``n_events``, ``uv``, ``weight`` (landed; 0 elsewhere), ``books`` (n, len(BOOKS), 3)
    as :data:`caustic_addon.core.transport.BOOKS` (``exit_o`` and ``exit_d`` instead of the
    absorbed and colour books with ``exit_rays``), ``events`` (n, 6) the raw event floats.
    :func:`to_path_record` makes the CPU tracer's record of it."""
    hit, w, fr, ab, co, evx = slots
    n = hit.shape[0]
    code = np.rint(hit[:, 2]).astype(np.int64)
    fate = code % 8
    key32 = np.rint(w[:, 3]).astype(np.int64) + (np.rint(fr[:, 3]).astype(np.int64) << 16)
    carried = w[:, :3].astype(np.float64)
    landed = fate == tp.LANDED
    books = np.zeros((n, len(tp.BOOKS), 3))
    for f_code, name in (
        (tp.MISSED_GLASS, "missed_glass"),
        (tp.DIRECT, "direct"),
        (tp.MISSED_RECEIVER, "missed_receiver"),
        (tp.CAP, "cap"),
        (tp.GRAZING, "grazing"),
    ):
        m = fate == f_code
        books[m, _B[name]] = carried[m]
    books[:, _B["fresnel"]] = fr[:, :3]
    out = {
        "key": key32,
        "fate": fate,
        "rface": np.where(fate == tp.LANDED, code // 8 - 1, -1),
        "n_events": np.rint(hit[:, 3]).astype(np.int64),
        "uv": np.where(landed[:, None], hit[:, :2], 0.0).astype(np.float64),
        "weight": np.where(landed[:, None], carried, 0.0),
        "books": books,
        "events": np.concatenate([np.stack([ab[:, 3], co[:, 3]], 1), evx], 1),
    }
    if exit_rays:
        out["exit_o"] = ab[:, :3].astype(np.float64)
        out["exit_d"] = co[:, :3].astype(np.float64)
    else:
        books[:, _B["absorbed"]] = ab[:, :3]
        books[:, _B["colour"]] = co[:, :3]
    return out


_B = {name: k for k, name in enumerate(tp.BOOKS)}


def to_path_record(flat: dict, search: PathSearch) -> tp.PathRecord:
    """The CPU tracer's :class:`~caustic_addon.core.transport.PathRecord` of a flat GPU record
    (exit rays, ``t_r`` and ``n_r`` only when it was traced with ``exit_rays``; else the absorbed
    and colour books)."""
    n = flat["fate"].shape[0]
    cap = search.cap
    rec = tp.PathRecord.empty(n, cap)
    rec.fate[:] = flat["fate"]
    rec.n_events[:] = flat["n_events"]
    rec.events[:] = _decode_events(flat["events"], flat["n_events"], search.pack2, cap, flat["key"])
    landed = flat["fate"] == tp.LANDED
    R = search.receivers
    rface = flat.get("rface", np.full(n, -1))
    on_face = landed & (rface >= 0)
    on_plane = landed & (rface < 0)
    rec.receiver[on_face] = R.receiver_of_face[rface[on_face]]
    rec.island[on_face] = R.island[rface[on_face]]
    rec.uv[:] = flat["uv"]
    if on_plane.any():  # the extended plane past an affine receiver's outline
        k0 = search.plane_k
        ks = [k for k, a in enumerate(R.affine) if a is not None]
        kk = np.full(int(on_plane.sum()), k0)
        if len(ks) > 1:
            # receivers on one plane: the one whose box is nearest the landing (the CPU tracer's
            # rule), its UV from the landing point (found from the plane's UV and the plane)
            p0, nn, A = R.affine[k0]
            uv = rec.uv[on_plane]
            m = np.vstack([A[:3].T, nn[None]])
            rhs = np.concatenate([uv - A[3], np.zeros((uv.shape[0], 1))], axis=1)
            q = p0 + np.linalg.solve(m, rhs.T).T
            kk = R.nearest_box(q, ks)
            for k in np.unique(kk):
                if k != k0:
                    sel = kk == k
                    pk, _, Ak = R.affine[k]
                    uv[sel] = np.concatenate([q[sel] - pk, np.ones((int(sel.sum()), 1))], 1) @ Ak
            rec.uv[on_plane] = uv
        rec.receiver[on_plane] = kk
        first_face = {k: np.nonzero(R.receiver_of_face == k)[0][0] for k in np.unique(kk)}
        rec.island[on_plane] = [R.island[first_face[k]] for k in kk]
    rec.weight[:] = flat["weight"]
    rec.books[:] = flat["books"]
    if "exit_o" not in flat:
        return rec
    rec.exit_o[:] = flat["exit_o"]
    rec.exit_d[:] = flat["exit_d"]
    if on_plane.any():
        p0, nn = search.receiver_plane
        o, d = rec.exit_o[on_plane], rec.exit_d[on_plane]
        with np.errstate(divide="ignore", invalid="ignore"):
            rec.t_r[on_plane] = ((p0 - o) @ nn) / (d @ nn)
        rec.n_r[on_plane] = nn
    if on_face.any():  # the face's plane (geometric normal, unit)
        tri = search.receiver_triangles[rface[on_face]]
        ng = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        ng /= np.linalg.norm(ng, axis=1, keepdims=True).clip(1e-300)
        o, d = rec.exit_o[on_face], rec.exit_d[on_face]
        with np.errstate(divide="ignore", invalid="ignore"):
            rec.t_r[on_face] = np.einsum("ij,ij->i", tri[:, 0] - o, ng) / np.einsum("ij,ij->i", d, ng)
        rec.n_r[on_face] = ng
    return rec

"""The path search on a GPU host: every ray from the light followed through the glass to the receiver.

One full-screen pass per ray batch (``glsl/transport.glsl``, the light transport of
TRANSPORT.md: every surface met, found exactly by traversing the glass's BVH (``glsl/bvh.glsl``,
:mod:`caustic_addon.gpu.bvh`); the medium stack, TIR followed, mirrors, sheets, Beer-Lambert per
segment, colour per entry, the event cap). Rays are the light frame's: the ``rays x rays`` grid
(pixel (i, j) is grid ray (s_i, t_j), as :func:`caustic_addon.core.caustics._grid`), or any
(s, t) given in a texture (the refinement's new rays).

The result of a pass is the per-ray record, six float32 RGBA targets:

====  =====================================  ========================================
slot  xyz                                    w
====  =====================================  ========================================
0     landing u, v; fate                     glass events
1     weight R, G, B (landed or carried)     low 16 bits of the path signature
2     Fresnel losses R, G, B                 high 16 bits of the path signature
3     absorbed R, G, B                       BVH nodes visited
4     exit ray's start S                     distance to the receiver along it
5     exit ray's direction D                 0
====  =====================================  ========================================

:class:`PathSearch` keeps the glass (BVH, faces, materials), the light frame and the receiver on
the GPU between passes; only what changed is uploaded again (a light drag re-uploads nothing but
the frame's uniforms).
"""

from __future__ import annotations

import hashlib

import numpy as np

from ...core import caustics as cc
from ...core.scene import SceneError
from ...core.tracing import face_components, vertex_normals
from ..bvh import FACE_ROW, NODE_ROW, GlassTextures, pack_glass
from ..host import Host, ShaderSpec

__all__ = [
    "TRACE",
    "PathSearch",
    "FATES",
    "LANDED",
    "MISSED_GLASS",
    "MISSED_RECEIVER",
    "CAP",
    "EVENT_CAP",
    "merged_glass",
]

LANDED, MISSED_GLASS, MISSED_RECEIVER, CAP = 0, 1, 4, 6
FATES = {LANDED: "landed", MISSED_GLASS: "missed glass", MISSED_RECEIVER: "missed receiver", CAP: "cap"}
EVENT_CAP = 16  #: glass events a path may have (TRANSPORT.md, point 4)
#: each segment starts at least this far (relative to the glass's size) off the surface it leaves
#: (and 8 float32 ulps of the hit point's coordinates: transport.glsl tp_offset)
START_OFFSET = 1e-7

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
  vec2 st;
  if (u_ray_mode == 0) {
    st = grid_st(c, frame_p.z);
  } else {
    vec4 q = texelFetch(tex_st, c, 0);
    if (q.z <= 0.0) {
      out_hit = vec4(0.0, 0.0, float(TP_MISSED_GLASS), 0.0);
      out_w = vec4(0.0);
      out_fr = vec4(0.0);
      out_ab = vec4(0.0);
      out_s = vec4(0.0);
      out_d = vec4(0.0);
      return;
    }
    st = q.xy;
  }
  vec3 o, d;
  frame_ray(st, o, d);
  TPResult r = tp_trace(o, d, u_channel, u_offset, u_cap, rec_p0.xyz, rec_n.xyz, rec_a);
  out_hit = vec4(r.uv, float(r.fate), float(r.events));
  out_w = vec4(r.weight, float(r.key & 65535u));
  out_fr = vec4(r.fresnel, float(r.key >> 16));
  out_ab = vec4(r.absorbed, float(r.visits));
  out_s = vec4(r.S, r.t_r);
  out_d = vec4(r.D, 0.0);
}
""",
    vertex_in=(("vec2", "pos"),),
    fragment_out=("out_hit", "out_w", "out_fr", "out_ab", "out_s", "out_d"),
    uniforms=FRAME_UNIFORMS
    + (
        ("mat4", "rec_a"),
        ("vec4", "rec_p0"),
        ("vec4", "rec_n"),
        ("int", "u_channel"),
        ("int", "u_cap"),
        ("int", "u_ray_mode"),
        ("float", "u_offset"),
    ),
    samplers=("tex_faces", "tex_nodes", "tex_mat", "tex_st"),
    libraries=("optics", "bvh", "transport"),
    defines=(("FACE_ROW", str(FACE_ROW)), ("NODE_ROW", str(NODE_ROW))),
)

#: names of the record's slots, for :meth:`PathSearch.record`
SLOTS = ("hit", "w", "fresnel", "absorbed", "exit_s", "exit_d")


def v4(a, w=0.0):
    return np.array([*np.asarray(a, float)[:3], w])


def merged_glass(glasses):
    """Every glass of a (localised) scene as one mesh: vertices, faces, unit vertex normals, the
    glass index of each face and its smooth patch (faces connected through shared vertices)."""
    vs, fs, ns, gof = [], [], [], []
    off = 0
    for k, g in enumerate(glasses):
        vs.append(g.vertices)
        fs.append(g.faces + off)
        if g.normals is not None and g.normals.shape == g.vertices.shape:
            ns.append(g.normals / np.linalg.norm(g.normals, axis=1, keepdims=True).clip(1e-300))
        else:
            ns.append(vertex_normals(g.vertices, g.faces))
        gof.append(np.full(g.faces.shape[0], k))
        off += g.vertices.shape[0]
    f = np.concatenate(fs)
    return np.concatenate(vs), f, np.concatenate(ns), np.concatenate(gof), face_components(f)


def materials(glasses) -> np.ndarray:
    """(3, n_glass, 4) float32: IOR R, G, B and model; Ka; colour (see transport.glsl)."""
    mat = np.zeros((3, len(glasses), 4))
    for k, g in enumerate(glasses):
        mat[0, k, :3] = g.ior
        mat[0, k, 3] = cc.MODEL_CODES[g.model]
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
        self.glass_key = None
        self.glass: GlassTextures | None = None
        self.t_faces = self.t_nodes = self.t_mat = None
        self.frame_uniforms = None
        self.frame = None
        self.receiver_uniforms = None
        self.scale = 1.0
        self._targets = {}  # (width, height) -> (textures, framebuffer)
        self.cap = EVENT_CAP

    def _keep(self, obj):
        self._made.append(obj)
        return obj

    def release(self):
        self.host.release(*reversed(self._glass_objs))
        for texs, fb in self._targets.values():
            self.host.release(fb, *texs)
        self.host.release(*reversed(self._made))
        self._glass_objs, self._made, self._targets = [], [], {}

    # scene ---------------------------------------------------------------------------------
    def set_glass(self, glasses) -> bool:
        """Upload the glass (localised); True when it changed. Materials are re-uploaded always
        (cheap); the BVH only when the meshes changed."""
        key = _glass_key(glasses)
        h = self.host
        if key != self.glass_key:
            h.release(*reversed(self._glass_objs))
            self._glass_objs = []
            self.t_mat = None
            v, f, n, gof, patch = merged_glass(glasses)
            self.glass = pack_glass(v, f, n, gof, patch)
            self.scale = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0))) or 1.0
            gt = self.glass
            self.t_faces = h.texture(gt.faces.shape[1], gt.faces.shape[0], gt.faces)
            self.t_nodes = h.texture(gt.nodes.shape[1], gt.nodes.shape[0], gt.nodes)
            self._glass_objs += [self.t_faces, self.t_nodes]
            self.glass_key = key
            changed = True
        else:
            changed = False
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

    def set_receiver(self, plane, affine):
        """A planar receiver: ``plane`` = (point, unit normal), ``affine`` (4, 2): uv = [p, 1] @ A."""
        if affine is None:
            raise SceneError("the GPU path search needs a planar receiver with an affine UV map")
        p0, nn = plane
        A = np.zeros((4, 4))
        A[0] = affine[:, 0]
        A[1] = affine[:, 1]
        self.receiver_uniforms = {"rec_a": A, "rec_p0": v4(p0), "rec_n": v4(nn)}
        self.receiver_plane = (np.asarray(p0, float), np.asarray(nn, float))

    # passes --------------------------------------------------------------------------------
    def targets(self, width: int, height: int):
        key = (int(width), int(height))
        if key not in self._targets:
            h = self.host
            texs = [h.texture(width, height) for _ in SLOTS]
            self._targets[key] = (texs, h.framebuffer(texs))
        return self._targets[key]

    def _uniforms(self, channel, mode, n):
        u = dict(self.frame_uniforms, **self.receiver_uniforms)
        u["frame_p"] = u["frame_p"].copy()
        u["frame_p"][2] = n
        u.update(
            u_channel=int(channel),
            u_cap=int(self.cap),
            u_ray_mode=int(mode),
            u_offset=START_OFFSET * self.scale,
        )
        return u

    def _tex(self, st=None):
        return {"tex_faces": self.t_faces, "tex_nodes": self.t_nodes, "tex_mat": self.t_mat, "tex_st": st}

    def trace_grid(self, n: int, channel: int = 1):
        """Trace the n x n grid into the (n, n) targets (kept on the GPU: ``targets(n, n)``)."""
        texs, fb = self.targets(n, n)
        self.host.draw(
            fb,
            self.p_trace,
            self.q_trace,
            uniforms=self._uniforms(channel, 0, n),
            textures=self._tex(self.t_dummy),
        )
        return texs, fb

    def trace_st(self, s, t, channel: int = 1, width: int = 512) -> dict:
        """Trace rays of frame parameters (s, t); returns their record (see :meth:`record`)."""
        s = np.asarray(s, float).reshape(-1)
        t = np.asarray(t, float).reshape(-1)
        m = s.size
        if m == 0:
            return self._empty()
        w = max(1, min(width, m))
        rows = -(-m // w)
        q = np.zeros((rows * w, 4), np.float32)
        q[:m, 0], q[:m, 1], q[:m, 2] = s, t, 1.0
        h = self.host
        tst = h.texture(w, rows, q.reshape(rows, w, 4))
        try:
            _, fb = self.targets(w, rows)
            h.draw(
                fb,
                self.p_trace,
                self.q_trace,
                uniforms=self._uniforms(channel, 1, 2),
                textures=self._tex(tst),
            )
            return self.record(fb, m)
        finally:
            h.release(tst)

    def _empty(self):
        return record_from_slots([np.zeros((0, 4), np.float32)] * len(SLOTS))

    def record(self, fb, count: int | None = None) -> dict:
        """Read a pass's record back: a dict of per-ray arrays (the first ``count`` texels)."""
        slots = [self.host.read(fb, k).reshape(-1, 4) for k in range(len(SLOTS))]
        if count is not None:
            slots = [a[:count] for a in slots]
        return record_from_slots(slots)


def record_from_slots(slots) -> dict:
    hit, w, fr, ab, es, ed = slots
    return {
        "uv": hit[:, :2].astype(np.float64),
        "fate": hit[:, 2].astype(np.int64),
        "events": hit[:, 3].astype(np.int64),
        "weight": w[:, :3].astype(np.float64),
        "key": w[:, 3].astype(np.int64) + (fr[:, 3].astype(np.int64) << 16),
        "fresnel": fr[:, :3].astype(np.float64),
        "absorbed": ab[:, :3].astype(np.float64),
        "visits": ab[:, 3].astype(np.int64),
        "S": es[:, :3].astype(np.float64),
        "t_r": es[:, 3].astype(np.float64),
        "D": ed[:, :3].astype(np.float64),
    }

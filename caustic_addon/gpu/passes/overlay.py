"""Image-space mean curvature (paper section 6.1, DESIGN.md section 4): the viewport overlay.

1. **Raster** every mesh with a depth test at the view's resolution: per pixel the position
   (float32, relative to that mesh's own local origin, so a mesh far from the world origin keeps
   its precision; ``gl_Position`` comes from ``P V T(origin)`` formed in float64), the mesh's id,
   the interpolated and normalised vertex normal, and the pixel's world footprint on the surface
   (``max(|dFdx p|, |dFdy p|)``: the world step to the next pixel along the surface). Closed,
   consistently wound meshes (:func:`hidden_side`) are drawn without their hidden side when the
   near plane clips none of their bounding box: the same image for half the triangle set-up.
2. **Curvature of a pixel** (``curvature_at`` in GLSL): the four normal-ray triplets (p, right,
   up), (p, up, left), (p, left, down), (p, down, right), from the neighbours that are continuous
   with it on the surface: same mesh, 3D step within ``max_step`` footprints, normals within
   ``acos(min_cos)``. Background, other meshes, depth jumps at silhouettes and occlusion edges
   fail that test, so no triplet straddles a discontinuity. A, B, C (``rs_triplet_coefficients_
   from_rays``) and H = B / 2C (``rs_curvature_from_coefficients``, eq. 13: no roots) of each
   valid triplet are averaged; the pixel is valid when at least ``min_triplets`` (default all
   four) are: so with the default a pixel next to a silhouette or occlusion edge is masked, not
   estimated one-sidedly.
3. **Range**: fixed, or automatic: the ``percentile`` (default 95) of |H| over the valid pixels
   of a strided sample (at most ``sample`` x ``sample`` pixels, default 128, spread over the
   screen rectangle the meshes' bounding boxes project to, so a small object is sampled densely):
   a small pass evaluates ``curvature_at`` at those pixels only, it is read back (at most
   128 x 128 x 16 bytes) and numpy takes the percentile. So the range is this frame's.
4. **Curvature and colour**, one pass over that screen rectangle: H / range through a diverging
   map (ColorBrewer RdBu: blue < 0, white 0, red > 0, sRGB values, clamped at +-1) with alpha
   ``opacity`` on valid pixels, 0 elsewhere (straight alpha, for ``src * a + dst * (1 - a)``
   blending over the view); with ``keep_h`` also (H, valid, triplets, mesh id + 1) in a second
   target.

H is signed by the mesh's normals (H > 0 on a sphere whose normals point out), whichever side
the camera sees. :class:`MeanCurvatureOverlay` keeps programs, targets and uploaded meshes
between frames (the viewport's per-frame path); :func:`render_mean_curvature` is the one-shot
pure function returning numpy images. Images follow the host convention: row 0 is the bottom.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..host import Host, ShaderSpec, Texture

__all__ = [
    "OverlayMesh",
    "OverlayResult",
    "MeanCurvatureOverlay",
    "render_mean_curvature",
    "diverging_colormap",
    "DIVERGING_COLORS",
]

#: ColorBrewer RdBu (9 classes), reversed: index 0 is -1 (blue), 4 is 0 (white), 8 is +1 (red).
DIVERGING_COLORS = (
    np.array(
        [
            [0x21, 0x66, 0xAC],
            [0x43, 0x93, 0xC3],
            [0x92, 0xC5, 0xDE],
            [0xD1, 0xE5, 0xF0],
            [0xF7, 0xF7, 0xF7],
            [0xFD, 0xDB, 0xC7],
            [0xF4, 0xA5, 0x82],
            [0xD6, 0x60, 0x4D],
            [0xB2, 0x18, 0x2B],
        ],
        dtype=np.float64,
    )
    / 255.0
)


def diverging_colormap(t) -> np.ndarray:
    """numpy mirror of the shader's map: ``t`` (any shape) in [-1, 1] (clamped) to RGB (..., 3)."""
    x = (np.clip(np.asarray(t, np.float64), -1.0, 1.0) + 1.0) * 4.0
    i = np.minimum(np.floor(x).astype(int), 7)
    f = (x - i)[..., None]
    return DIVERGING_COLORS[i] * (1 - f) + DIVERGING_COLORS[i + 1] * f


def _glsl_colors() -> str:
    return ", ".join(f"vec3({r:.9g}, {g:.9g}, {b:.9g})" for r, g, b in DIVERGING_COLORS)


RASTER = ShaderSpec(
    name="caustic_overlay_raster",
    vertex_source="""
void main()
{
  v_pos = position;
  v_nrm = normal;
  gl_Position = mvp * vec4(position, 1.0);
}
""",
    fragment_source="""
void main()
{
  float fx = length(dFdx(v_pos));
  float fy = length(dFdy(v_pos));
  float nn = dot(v_nrm, v_nrm);
  out_pos = vec4(v_pos, mesh_id);
  /* a cancelled normal (zero length) matches no neighbour: the pixel gets no triplet */
  out_nrm = vec4((nn > 1e-30) ? v_nrm * inversesqrt(nn) : vec3(0.0), max(fx, fy));
}
""",
    vertex_in=(("vec3", "position"), ("vec3", "normal")),
    varyings=(("smooth", "vec3", "v_pos"), ("smooth", "vec3", "v_nrm")),
    fragment_out=("out_pos", "out_nrm"),
    uniforms=(("mat4", "mvp"), ("float", "mesh_id")),
    libraries=(),
)

_CURVATURE_GLSL = """
bool fetch(ivec2 q, ivec2 size, vec4 a0, vec4 b0, out vec3 p, out vec3 n)
{
  p = vec3(0.0);
  n = vec3(0.0);
  if (q.x < 0 || q.y < 0 || q.x >= size.x || q.y >= size.y) {
    return false;
  }
  vec4 a = texelFetch(tex_pos, q, 0);
  if (a.w != a0.w) {
    return false; /* background or another mesh */
  }
  vec4 b = texelFetch(tex_nrm, q, 0);
  p = a.xyz;
  n = b.xyz;
  float reach = max_step * max(b0.w, b.w);
  vec3 d = p - a0.xyz;
  return dot(d, d) <= reach * reach && dot(n, b0.xyz) >= min_cos;
}

/* vec4(H, valid, triplets, mesh id + 1) of pixel c: the mean of the valid triplets' H. */
vec4 curvature_at(ivec2 c)
{
  ivec2 size = textureSize(tex_pos, 0);
  vec4 a = texelFetch(tex_pos, c, 0);
  if (a.w <= 0.0) {
    return vec4(0.0);
  }
  vec4 b = texelFetch(tex_nrm, c, 0);
  vec3 p0 = a.xyz, n0 = b.xyz;
  vec3 p[4];
  vec3 n[4];
  bool ok[4];
  ok[0] = fetch(c + ivec2(1, 0), size, a, b, p[0], n[0]);
  ok[1] = fetch(c + ivec2(0, 1), size, a, b, p[1], n[1]);
  ok[2] = fetch(c + ivec2(-1, 0), size, a, b, p[2], n[2]);
  ok[3] = fetch(c + ivec2(0, -1), size, a, b, p[3], n[3]);
  float h = 0.0, m = 0.0;
  for (int i = 0; i < 4; i++) {
    int j = (i + 1) % 4;
    if (ok[i] && ok[j]) {
      vec3 abc = rs_triplet_coefficients_from_rays(p0, p[i], p[j], n0, n[i], n[j]);
      vec3 hk = rs_curvature_from_coefficients(abc);
      if (hk.z > 0.0) {
        h += hk.x;
        m += 1.0;
      }
    }
  }
  return (m >= min_triplets) ? vec4(h / m, 1.0, m, a.w) : vec4(0.0, 0.0, m, a.w);
}

vec3 diverging(float t)
{
  vec3 c[9] = vec3[9](COLORS);
  float x = (clamp(t, -1.0, 1.0) + 1.0) * 4.0;
  int i = min(int(floor(x)), 7);
  return mix(c[i], c[i + 1], x - float(i));
}
""".replace("COLORS", _glsl_colors())

# the main pass covers only the screen rectangle of the meshes: a [0, 1]^2 quad mapped to it
_RECT_VERTEX = "void main() { gl_Position = vec4(mix(ndc_rect.xy, ndc_rect.zw, pos), 0.0, 1.0); }\n"
_CURVATURE_UNIFORMS = (
    ("vec4", "ndc_rect"),
    ("float", "max_step"),
    ("float", "min_cos"),
    ("float", "min_triplets"),
)


def _curvature_spec(name: str, with_h: bool) -> ShaderSpec:
    body = (
        """
void main()
{
  vec4 v = curvature_at(ivec2(gl_FragCoord.xy));
  out_color = (v.y > 0.0) ? vec4(diverging(v.x * inv_range), opacity) : vec4(0.0);
"""
        + ("  out_curv = v;\n" if with_h else "")
        + "}\n"
    )
    return ShaderSpec(
        name=name,
        vertex_source=_RECT_VERTEX,
        fragment_source=_CURVATURE_GLSL + body,
        vertex_in=(("vec2", "pos"),),
        fragment_out=("out_color", "out_curv") if with_h else ("out_color",),
        uniforms=_CURVATURE_UNIFORMS + (("float", "inv_range"), ("float", "opacity")),
        samplers=("tex_pos", "tex_nrm"),
    )


#: Curvature and colour in one pass: the RGBA overlay, and H in a second target.
CURVATURE = _curvature_spec("caustic_overlay_curvature", with_h=True)
#: The same writing the overlay alone (the viewport's path).
CURVATURE_RGBA = _curvature_spec("caustic_overlay_curvature_rgba", with_h=False)

#: H at a strided grid of pixels (for the automatic range), computed by the same function.
SAMPLE = ShaderSpec(
    name="caustic_overlay_sample",
    vertex_source="void main() { gl_Position = vec4(pos, 0.0, 1.0); }\n",
    fragment_source=_CURVATURE_GLSL
    + """
void main()
{
  out_sample = curvature_at(ivec2(rect.xy + floor(gl_FragCoord.xy) * rect.zw + 0.5 * rect.zw));
}
""",
    vertex_in=(("vec2", "pos"),),
    fragment_out=("out_sample",),
    uniforms=(("vec4", "rect"), ("float", "max_step"), ("float", "min_cos"), ("float", "min_triplets")),
    samplers=("tex_pos", "tex_nrm"),
)


@dataclass
class OverlayMesh:
    """A mesh uploaded for the raster pass (positions relative to ``origin``, float32)."""

    native: object  #: the host's Mesh
    origin: np.ndarray  #: (3,) float64 world point the positions are stored relative to
    bounds: np.ndarray  #: (2, 3) float64 world bounding box
    faces: int
    #: 'back' or 'front': the side a camera outside never sees (closed, consistently wound
    #: meshes, outward or inward); None for open meshes, which are drawn two-sided
    hidden_side: str | None = None


def hidden_side(vertices, faces) -> str | None:
    """Which faces a camera outside a closed mesh never sees: 'back' for outward winding,
    'front' for inward, None when the mesh is not closed.

    Closed here means every edge is used as often in one direction as in the other (the oriented
    faces form a cycle with no boundary: watertight and consistently wound, non-manifold edges
    allowed, as in scanned meshes like the dragon). A ray from outside then first meets the
    surface from its outer side, so culling the other side changes nothing in the image and saves
    half the triangle set-up, which is what llvmpipe spends its time on.
    """
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    d = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    lo, hi = d.min(1), d.max(1)
    if np.any(lo == hi):
        return None
    key = lo * (int(hi.max()) + 1) + hi
    _, inv = np.unique(key, return_inverse=True)
    if np.any(np.bincount(inv, weights=np.where(d[:, 0] < d[:, 1], 1.0, -1.0)) != 0):
        return None
    v = np.asarray(vertices, dtype=np.float64)
    c = v.mean(0)
    p0, p1, p2 = v[f[:, 0]] - c, v[f[:, 1]] - c, v[f[:, 2]] - c
    vol = np.einsum("ij,ij->", p0, np.cross(p1, p2))
    if vol == 0:
        return None
    return "back" if vol > 0 else "front"


@dataclass
class OverlayResult:
    """One frame of :func:`render_mean_curvature`; (height, width) images, row 0 at the bottom."""

    H: np.ndarray  #: float32 mean curvature, 0 where not valid
    valid: np.ndarray  #: bool, the pixel has at least ``min_triplets`` continuous triplets
    triplets: np.ndarray  #: int8, valid triplets per pixel (0 to 4)
    mesh: np.ndarray  #: int32, index of the mesh seen in the pixel, -1 for background
    position: np.ndarray  #: (h, w, 3) float64 world position (0 for background)
    normal: np.ndarray  #: (h, w, 3) float32 interpolated unit normal
    local: np.ndarray  #: (h, w, 3) float32 position relative to its mesh's origin (as the GPU saw it)
    footprint: np.ndarray  #: float32 world length of one pixel step on the surface
    rgba: np.ndarray  #: (h, w, 4) float32 colour-mapped overlay, straight alpha
    range: float  #: |H| mapped to the ends of the colour map
    auto_range: bool


def _mat4(m) -> np.ndarray:
    a = np.asarray(m, dtype=np.float64)
    if a.shape != (4, 4):
        raise ValueError(f"a 4x4 matrix is needed, got shape {a.shape}")
    return a


def _box_corners(bounds) -> np.ndarray:
    """The 8 corners of a (2, 3) box as homogeneous points (8, 4)."""
    lo, hi = bounds
    xs, ys, zs = np.meshgrid(*zip(lo, hi, strict=True), indexing="ij")
    return np.stack([xs.ravel(), ys.ravel(), zs.ravel(), np.ones(8)], axis=1)


class _Targets:
    """The per-size targets of a frame and the rectangle last written into them."""

    def __init__(self, host: Host, width: int, height: int, keep_h: bool):
        self.t_pos, self.t_nrm, self.t_rgba = (host.texture(width, height) for _ in range(3))
        self.fb_geo = host.framebuffer([self.t_pos, self.t_nrm], depth=True)
        outs = [self.t_rgba]
        self.t_curv = None
        if keep_h:
            self.t_curv = host.texture(width, height)
            outs.append(self.t_curv)
        self.fb_out = host.framebuffer(outs)
        self.objects = [self.fb_geo, self.fb_out, self.t_pos, self.t_nrm, *outs]
        self.last_rect: tuple[int, int, int, int] | None = None


class MeanCurvatureOverlay:
    """Programs, targets and uploaded meshes of the overlay, reused from frame to frame.

    ``max_step``: a neighbour is continuous when its 3D distance is at most this many pixel
    footprints (the larger of the two pixels'); ``min_cos``: and the cosine between the normals is
    at least this (0.5: 60 degrees); ``min_triplets``: triplets a pixel needs to be valid (4: any
    discontinuity next to the pixel masks it; 1: one-sided estimates up to the edges).
    ``percentile`` and ``sample`` set the automatic range; ``opacity`` the overlay's alpha (it may
    be changed between frames).
    ``keep_h``: also write H, the mask and the triplet count into ``t_curv`` and clear whole
    targets each frame (for :meth:`read`); without it (the viewport's path) only the RGBA overlay
    is written and clears cover only the screen rectangle the meshes can reach. ``cull``: skip the
    hidden side of closed meshes (:func:`hidden_side`) when no part of them is clipped by the near
    plane; the image is the same, the raster about twice as fast.
    """

    MAX_SIZES = 3

    def __init__(
        self,
        host: Host,
        max_step: float = 2.0,
        min_cos: float = 0.5,
        min_triplets: int = 4,
        percentile: float = 95.0,
        sample: int = 128,
        opacity: float = 0.85,
        keep_h: bool = True,
        cull: bool = True,
    ):
        if not 1 <= int(min_triplets) <= 4:
            raise ValueError("min_triplets is 1 to 4")
        if not 0.0 <= percentile <= 100.0 or int(sample) < 1:
            raise ValueError("percentile is 0 to 100 and sample at least 1")
        self.host = host
        self.max_step = float(max_step)
        self.min_cos = float(min_cos)
        self.min_triplets = int(min_triplets)
        self.percentile = float(percentile)
        self.sample = int(sample)
        self.opacity = float(opacity)
        self.keep_h = bool(keep_h)
        self.cull = bool(cull)
        self._programs = [host.program(s) for s in (RASTER, CURVATURE if keep_h else CURVATURE_RGBA, SAMPLE)]
        self.p_raster, self.p_curv, self.p_sample = self._programs
        unit = np.array([[0, 0], [1, 0], [1, 1], [0, 0], [1, 1], [0, 1]], np.float32)
        self._quads = [host.mesh(self.p_curv, {"pos": unit}), host.fullscreen_mesh(self.p_sample)]
        self.q_curv, self.q_sample = self._quads
        self._sets: OrderedDict[tuple[int, int], _Targets] = OrderedDict()
        self._current: _Targets | None = None
        self._sample_target = None
        self._meshes: list[OverlayMesh] = []
        self._frame_meshes: list[OverlayMesh] = []
        self._frame_auto = True
        self.last_range: float | None = None
        self.last_rect: tuple[int, int, int, int] | None = None

    # meshes ------------------------------------------------------------------------------
    def upload(self, vertices, normals, faces, origin=None) -> OverlayMesh:
        """Upload one triangle mesh: world ``vertices`` (n, 3), vertex ``normals`` (n, 3) and
        ``faces`` (m, 3). ``origin`` (default: the bounding-box centre) is where float32 positions
        are measured from."""
        v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
        nrm = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
        f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        if len(nrm) != len(v):
            raise ValueError(f"{len(nrm)} normals for {len(v)} vertices")
        if len(f) == 0 or len(v) == 0:
            raise ValueError("the mesh has no faces")
        if f.min() < 0 or f.max() >= len(v):
            raise ValueError("face indices out of range")
        if not (np.isfinite(v).all() and np.isfinite(nrm).all()):
            raise ValueError("the mesh has non-finite positions or normals")
        lo, hi = v.min(0), v.max(0)
        o = 0.5 * (lo + hi) if origin is None else np.asarray(origin, np.float64).reshape(3)
        native = self.host.mesh(
            self.p_raster,
            {"position": (v - o).astype(np.float32), "normal": nrm.astype(np.float32)},
            indices=f,
        )
        side = hidden_side(v, f) if self.cull else None
        om = OverlayMesh(native, o, np.stack([lo, hi]), len(f), side)
        self._meshes.append(om)
        return om

    def free(self, mesh: OverlayMesh):
        """Release one uploaded mesh."""
        if mesh in self._meshes:
            self._meshes.remove(mesh)
            self.host.release(mesh.native)

    # targets -----------------------------------------------------------------------------
    def _ensure_size(self, width: int, height: int):
        """Make the target set of this size current (kept for up to ``MAX_SIZES`` sizes, so that
        several viewports of different sizes do not re-allocate every frame)."""
        key = (width, height)
        ts = self._sets.pop(key, None)
        if ts is None:
            while len(self._sets) >= self.MAX_SIZES:
                _, old = self._sets.popitem(last=False)
                self.host.release(*old.objects)
            ts = _Targets(self.host, width, height, self.keep_h)
        self._sets[key] = ts  # most recently used last
        self._current = ts
        self.t_pos, self.t_nrm, self.t_rgba, self.t_curv = ts.t_pos, ts.t_nrm, ts.t_rgba, ts.t_curv
        self.fb_geo, self.fb_out = ts.fb_geo, ts.fb_out

    def _release_targets(self):
        for ts in self._sets.values():
            self.host.release(*ts.objects)
        self._sets.clear()
        self._current = None
        if self._sample_target is not None:
            self.host.release(*self._sample_target)
        self._sample_target = None

    # one frame ---------------------------------------------------------------------------
    def render(
        self,
        meshes: Sequence[OverlayMesh],
        view_matrix,
        projection_matrix,
        width: int,
        height: int,
        h_range: float | None = None,
    ) -> Texture:
        """Render one frame; returns the RGBA overlay texture (also ``self.t_rgba``; with
        ``keep_h`` H, the mask, the triplet count and the mesh id + 1 are in ``self.t_curv``).
        ``h_range``: None for the automatic range, else the fixed |H| of the colour map's ends.
        The range used is ``self.last_range``."""
        width, height = int(width), int(height)
        if width < 2 or height < 2:
            raise ValueError("the overlay needs at least 2x2 pixels")
        if h_range is not None:
            h_range = float(h_range)
            if not (h_range > 0 and np.isfinite(h_range)):
                raise ValueError(f"a fixed range must be a positive number, not {h_range!r}")
        pv = _mat4(projection_matrix) @ _mat4(view_matrix)
        mirrored = np.linalg.det(pv) > 0  # a standard GL camera has det < 0 (eye looks down -z)
        self._ensure_size(width, height)
        h = self.host
        rect = self._screen_rect(meshes, pv, width, height)
        prev, self._current.last_rect = self._current.last_rect, rect
        self.last_rect = rect
        if self.keep_h:
            h.clear(self.fb_geo)
        elif rect is not None:
            # nothing outside rect is drawn or read this frame
            h.clear(self.fb_geo, rect=(rect[0], rect[1], rect[2] - rect[0], rect[3] - rect[1]))
        for i, m in enumerate(meshes):
            t = np.eye(4)
            t[:3, 3] = m.origin
            h.draw(
                self.fb_geo,
                self.p_raster,
                m.native,
                uniforms={"mvp": pv @ t, "mesh_id": float(i + 1)},
                depth_test=True,
                cull=self._cull_mode(m, pv, mirrored),
            )
        rng = self._auto_range(rect) if h_range is None else h_range
        self.last_range = rng
        self._frame_meshes, self._frame_auto = list(meshes), h_range is None
        if self.keep_h or prev is None or rect is None:
            h.clear(self.fb_out)
        else:  # what the last frame wrote and this one will not overwrite
            u = (min(prev[0], rect[0]), min(prev[1], rect[1]), max(prev[2], rect[2]), max(prev[3], rect[3]))
            h.clear(self.fb_out, rect=(u[0], u[1], u[2] - u[0], u[3] - u[1]))
        if rect is not None:
            x0, y0, x1, y1 = rect
            ndc = (2 * x0 / width - 1, 2 * y0 / height - 1, 2 * x1 / width - 1, 2 * y1 / height - 1)
            h.draw(
                self.fb_out,
                self.p_curv,
                self.q_curv,
                uniforms={
                    "ndc_rect": ndc,
                    **self._params(),
                    "inv_range": 1.0 / rng,
                    "opacity": self.opacity,
                },
                textures={"tex_pos": self.t_pos, "tex_nrm": self.t_nrm},
            )
        return self.t_rgba

    def _cull_mode(self, m: OverlayMesh, pv, mirrored: bool) -> str:
        """The mesh's hidden side, when the near plane clips none of its bounding box."""
        if m.hidden_side is None:
            return "none"
        c = _box_corners(m.bounds) @ pv.T
        if np.any(c[:, 3] <= 0) or np.any(c[:, 2] < -c[:, 3]):
            return "none"
        if mirrored:
            return "front" if m.hidden_side == "back" else "back"
        return m.hidden_side

    def _params(self):
        return {"max_step": self.max_step, "min_cos": self.min_cos, "min_triplets": float(self.min_triplets)}

    def _screen_rect(self, meshes, pv, width, height):
        """Pixel rectangle (x0, y0, x1, y1) the meshes' bounding boxes project to, clipped to the
        view (the whole view when a box reaches behind the camera); None when none is in view."""
        if not meshes:
            return None
        corners = []
        for m in meshes:
            lo, hi = m.bounds
            c = np.array(
                [[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
            )
            corners.append(c @ pv.T)
        c = np.concatenate(corners)
        if np.any(c[:, 3] <= 0.0):
            return 0, 0, width, height
        ndc = c[:, :2] / c[:, 3:4]
        x0, y0 = np.floor((ndc.min(0) * 0.5 + 0.5) * (width, height)).astype(int) - 1
        x1, y1 = np.ceil((ndc.max(0) * 0.5 + 0.5) * (width, height)).astype(int) + 1
        x0, x1 = max(0, x0), min(width, x1)
        y0, y1 = max(0, y0), min(height, y1)
        if x1 <= x0 or y1 <= y0:
            return None
        return int(x0), int(y0), int(x1), int(y1)

    def _auto_range(self, rect) -> float:
        """The ``percentile`` of |H| over the valid pixels of a strided sample of ``rect``."""
        fallback = self.last_range or 1.0
        if rect is None:
            return fallback
        x0, y0, x1, y1 = rect
        sw, sh = min(self.sample, x1 - x0), min(self.sample, y1 - y0)
        h = self.host
        if self._sample_target is None or self._sample_target[1].size != (sw, sh):
            if self._sample_target is not None:
                h.release(*self._sample_target)
            t = h.texture(sw, sh)
            self._sample_target = (h.framebuffer([t]), t)
        fb = self._sample_target[0]
        h.draw(
            fb,
            self.p_sample,
            self.q_sample,
            uniforms={"rect": (x0, y0, (x1 - x0) / sw, (y1 - y0) / sh), **self._params()},
            textures={"tex_pos": self.t_pos, "tex_nrm": self.t_nrm},
        )
        s = h.read(fb)
        vals = np.abs(s[..., 0][s[..., 1] > 0])
        if vals.size == 0:
            return fallback
        r = float(np.percentile(vals, self.percentile))
        if not r > 0:
            r = float(vals.max()) if vals.max() > 0 else fallback
        return r

    def read(self) -> OverlayResult:
        """Read back the last frame as numpy images (needs ``keep_h``)."""
        if not self.keep_h:
            raise RuntimeError("this overlay was made with keep_h=False: only the RGBA target exists")
        h = self.host
        rgba = h.read(self.fb_out, 0)
        c = h.read(self.fb_out, 1)
        pos = h.read(self.fb_geo, 0)
        nrm = h.read(self.fb_geo, 1)
        mesh = np.rint(pos[..., 3]).astype(np.int32) - 1
        world = np.zeros(pos.shape[:2] + (3,), np.float64)
        for i, m in enumerate(self._frame_meshes):
            sel = mesh == i
            world[sel] = pos[..., :3][sel].astype(np.float64) + m.origin
        return OverlayResult(
            H=np.ascontiguousarray(c[..., 0]),
            valid=c[..., 1] > 0,
            triplets=c[..., 2].astype(np.int8),
            mesh=mesh,
            position=world,
            normal=np.ascontiguousarray(nrm[..., :3]),
            local=np.ascontiguousarray(pos[..., :3]),
            footprint=np.ascontiguousarray(nrm[..., 3]),
            rgba=rgba,
            range=float(self.last_range),
            auto_range=self._frame_auto,
        )

    def close(self):
        """Release everything this overlay made (its host stays)."""
        self._release_targets()
        for m in list(self._meshes):
            self.free(m)
        self.host.release(*self._quads, *self._programs)
        self._quads, self._programs = [], []


def render_mean_curvature(
    host: Host,
    meshes,
    view_matrix,
    projection_matrix,
    width: int,
    height: int,
    h_range: float | None = None,
    **options,
) -> OverlayResult:
    """Mean curvature per pixel of ``meshes`` seen through the given camera, and its overlay.

    ``meshes``: a list of ``(vertices, normals, faces)``: world vertex positions (n, 3) (float64
    is kept until the local origin is subtracted), vertex normals (n, 3), triangles (m, 3).
    ``view_matrix`` (world to eye) and ``projection_matrix`` (eye to clip) as 4x4 matrices acting
    on column vectors (mathutils' ``region_3d.view_matrix`` and ``window_matrix``). ``h_range``:
    None for the automatic range (the 95th percentile of |H|), or a fixed positive |H| for the
    ends of the colour map. ``options`` go to :class:`MeanCurvatureOverlay`.
    """
    ov = MeanCurvatureOverlay(host, **options)
    try:
        up = [ov.upload(v, n, f) for v, n, f in meshes]
        ov.render(up, view_matrix, projection_matrix, width, height, h_range=h_range)
        return ov.read()
    finally:
        ov.close()

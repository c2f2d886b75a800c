"""The deposit on a GPU host: each ray triangle's exact flux, spread uniformly over its landing area,
with exact texel coverage (``glsl/coverage.glsl``: the fragment clips the triangle to its texel,
as :func:`caustic_addon.core.raster.splat_exact` does), added in float32 into a ``size x size``
flux target (W per texel).

Two programs write the same target:

* :data:`DEPOSIT_GRID` draws the ``2 (n - 1)^2`` triangles of the ray grid straight from the path
  search's record textures: a triangle is deposited where its three corners landed with the same
  path signature (the same surfaces, patches, TIR events), with the flux the light sends into it
  (uploaded once per light: :func:`grid_emitted`) times its corners' mean weight.
* :data:`DEPOSIT_LIST` draws a list of triangles given by their corners' UVs and flux (the parts of
  the triangles the refinement split where their corners' paths differ).

Six vertices per triangle (its bounding box in whole texels, two triangles), no culling,
additive float blending.
"""

from __future__ import annotations

import time

import numpy as np

from ...core import caustics as cc
from ..host import Host, ShaderSpec

__all__ = ["DEPOSIT_GRID", "DEPOSIT_LIST", "Deposit", "grid_emitted"]

_FRAGMENT = """
void main()
{
  vec2 texel = floor(gl_FragCoord.xy);
  out_flux = vec4(v_w.xyz * cov_share(v_tri, v_tri2, v_w.w, texel), 0.0);
}
"""

_VARYINGS = (("flat", "vec4", "v_tri"), ("flat", "vec4", "v_tri2"), ("flat", "vec4", "v_w"))

DEPOSIT_GRID = ShaderSpec(
    name="caustic_deposit_grid",
    vertex_source="""
void main()
{
  int id = int(vid + 0.5);
  int tri = id / 6;
  int k = id - 6 * tri;
  int cells = n_rays - 1;
  int per = cells * cells;
  int h = tri >= per ? 1 : 0;
  int cell = tri - h * per;
  int j = cell / cells;
  int i = cell - j * cells;
  ivec2 c0 = ivec2(i, j);
  ivec2 c1 = h == 0 ? ivec2(i + 1, j) : ivec2(i + 1, j + 1);
  ivec2 c2 = h == 0 ? ivec2(i + 1, j + 1) : ivec2(i, j + 1);
  vec4 a0 = texelFetch(tex_hit, c0, 0), a1 = texelFetch(tex_hit, c1, 0), a2 = texelFetch(tex_hit, c2, 0);
  vec4 w0 = texelFetch(tex_w, c0, 0), w1 = texelFetch(tex_w, c1, 0), w2 = texelFetch(tex_w, c2, 0);
  float k0 = texelFetch(tex_key, c0, 0).w, k1 = texelFetch(tex_key, c1, 0).w;
  float k2 = texelFetch(tex_key, c2, 0).w;
  // landed (fate 0; z = fate + 8 (receiver face + 1)) at all three corners
  bool ok = mod(a0.z, 8.0) == 0.0 && mod(a1.z, 8.0) == 0.0 && mod(a2.z, 8.0) == 0.0
            && w0.w == w1.w && w1.w == w2.w && k0 == k1 && k1 == k2;
  v_w = vec4(0.0);
  v_tri = vec4(0.0);
  v_tri2 = vec4(0.0);
  gl_Position = vec4(-2.0, -2.0, 0.0, 1.0);
  if (!ok) {
    return;
  }
  vec4 pos, tri_a, tri_b;
  float mode;
  if (!cov_quad(a0.xy * u_size, a1.xy * u_size, a2.xy * u_size, k, u_size, pos, tri_a, tri_b, mode)) {
    return;
  }
  vec4 em = texelFetch(tex_em, c0, 0);
  float flux = h == 0 ? em.x : em.y;
  vec3 tr = (w0.xyz + w1.xyz + w2.xyz) / 3.0;
  v_w = vec4(flux * tr * light.xyz, mode);
  v_tri = tri_a;
  v_tri2 = tri_b;
  gl_Position = pos;
}
""",
    fragment_source=_FRAGMENT,
    vertex_in=(("float", "vid"),),
    varyings=_VARYINGS,
    fragment_out=("out_flux",),
    uniforms=(("int", "n_rays"), ("vec4", "light"), ("float", "u_size")),
    samplers=("tex_hit", "tex_w", "tex_key", "tex_em"),
    libraries=("coverage",),
)

DEPOSIT_LIST = ShaderSpec(
    name="caustic_deposit_list",
    vertex_source="""
void main()
{
  int k = int(corner + 0.5);
  vec4 pos, tri_a, tri_b;
  float mode;
  v_w = vec4(0.0);
  v_tri = vec4(0.0);
  v_tri2 = vec4(0.0);
  gl_Position = vec4(-2.0, -2.0, 0.0, 1.0);
  if (!cov_quad(uv01.xy * u_size, uv01.zw * u_size, uv2.xy * u_size, k, u_size, pos, tri_a, tri_b, mode)) {
    return;
  }
  v_w = vec4(flux.xyz, mode);
  v_tri = tri_a;
  v_tri2 = tri_b;
  gl_Position = pos;
}
""",
    fragment_source=_FRAGMENT,
    vertex_in=(("vec4", "uv01"), ("vec2", "uv2"), ("vec3", "flux"), ("float", "corner")),
    varyings=_VARYINGS,
    fragment_out=("out_flux",),
    uniforms=(("float", "u_size"),),
    samplers=(),
    libraries=("coverage",),
)


def grid_emitted(frame: cc.LightFrame, light, n: int) -> np.ndarray:
    """Exact flux (W, before the light's colour) of each ray-grid triangle, as the CPU bake:
    (2, n-1, n-1) for the (v00, v10, v11) and (v00, v11, v01) halves of each cell."""
    s, t = cc._grid(frame, n)
    o, d = frame.rays(s, t)
    tris = cc._grid_triangles(n)
    em = cc._emitted(frame, light, o, d, tris)
    # _emitted multiplies by the light's colour: divide it out again (the mean over channels)
    col = np.asarray(light.color, float)
    mono = em.sum(axis=1) / max(col.sum(), 1e-300)
    return mono.reshape(2, n - 1, n - 1)


class Deposit:
    """The flux target (``size x size``) and the two deposit programs."""

    def __init__(self, host: Host, size: int):
        self.host = host
        self.size = int(size)
        self._made = []
        mk = self._made.append
        self.t_flux = host.texture(self.size, self.size)
        self.fb = host.framebuffer([self.t_flux])
        self.p_grid = host.shared_program(DEPOSIT_GRID)
        self.p_list = host.shared_program(DEPOSIT_LIST)
        for o in (self.t_flux, self.fb):
            mk(o)
        self._grid_mesh = {}  # n -> mesh of 6 (n - 1)^2 vertex ids
        self.seconds = 0.0  #: wall time in the deposit draws, summed
        self.t_em = None
        self.em_n = None

    def release(self):
        h = self.host
        h.release(*self._grid_mesh.values())
        if self.t_em is not None:
            h.release(self.t_em)
        h.release(*reversed(self._made))
        self._made, self._grid_mesh, self.t_em = [], {}, None

    def set_emitted(self, emitted: np.ndarray):
        """Upload :func:`grid_emitted` (2, n-1, n-1)."""
        n1 = emitted.shape[1]
        em = np.zeros((n1, n1, 4), np.float32)
        em[..., 0] = emitted[0]
        em[..., 1] = emitted[1]
        if self.t_em is not None:
            self.host.release(self.t_em)
        self.t_em = self.host.texture(n1, n1, em)
        self.em_n = n1 + 1

    def clear(self):
        self.host.clear(self.fb)

    def grid(self, record_textures, n: int, light_rgb):
        """Deposit the grid triangles from the path search's record textures (slots 0, 1, 2)."""
        if self.em_n != n:
            raise ValueError(f"emitted fluxes are for {self.em_n}^2 rays, not {n}^2")
        t0 = time.perf_counter()
        h = self.host
        if n not in self._grid_mesh:
            vid = np.arange(12 * (n - 1) ** 2, dtype=np.float32).reshape(-1, 1)
            self._grid_mesh[n] = h.mesh(self.p_grid, {"vid": vid})
        h.draw(
            self.fb,
            self.p_grid,
            self._grid_mesh[n],
            uniforms={
                "n_rays": n,
                "light": np.array([*np.asarray(light_rgb, float)[:3], 0.0]),
                "u_size": self.size,
            },
            textures={
                "tex_hit": record_textures[0],
                "tex_w": record_textures[1],
                "tex_key": record_textures[2],
                "tex_em": self.t_em,
            },
            blend="additive",
        )
        self.seconds += time.perf_counter() - t0

    def triangles(self, uv, flux):
        """Deposit triangles of corner UVs ``uv`` (m, 3, 2) carrying ``flux`` (m, 3) W."""
        m = uv.shape[0]
        if m == 0:
            return
        t0 = time.perf_counter()
        uv = np.asarray(uv, np.float32)
        rep = lambda a: np.repeat(a, 6, axis=0)  # noqa: E731
        attrs = {
            "uv01": rep(uv[:, :2].reshape(m, 4)),
            "uv2": rep(uv[:, 2]),
            "flux": rep(np.asarray(flux, np.float32)),
            "corner": np.tile(np.arange(6, dtype=np.float32), m).reshape(-1, 1),
        }
        h = self.host
        mesh = h.mesh(self.p_list, attrs)
        try:
            h.draw(self.fb, self.p_list, mesh, uniforms={"u_size": self.size}, textures={}, blend="additive")
        finally:
            h.release(mesh)
            self.seconds += time.perf_counter() - t0

    def read(self) -> np.ndarray:
        return self.host.read(self.fb)[..., :3]

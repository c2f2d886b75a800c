"""The resolve on a GPU host: the flux target (W per texel) divided by each texel's world area,
giving the caustic image (W/m^2) in a float texture the preview draws and the bake reads back.

For a planar receiver with an affine UV map the chart extends the plane past the receiver's
outline, so a texel on the outline holds the flux over its whole world area: the divisor is that
full area (the same for every texel), and texels with no receiver under them are set to 0, as in
the numpy bake (:func:`caustic_addon.core.caustics.bake_caustics`).
"""

from __future__ import annotations

import numpy as np

from ...core import caustics as cc
from ..host import Host, ShaderSpec

__all__ = ["RESOLVE", "Resolve", "texel_scale"]

RESOLVE = ShaderSpec(
    name="caustic_resolve",
    vertex_source="void main() { gl_Position = vec4(pos, 0.0, 1.0); }\n",
    fragment_source="""
void main()
{
  ivec2 c = ivec2(gl_FragCoord.xy);
  out_color = vec4(texelFetch(tex_flux, c, 0).xyz * texelFetch(tex_scale, c, 0).x, 1.0);
}
""",
    vertex_in=(("vec2", "pos"),),
    fragment_out=("out_color",),
    samplers=("tex_flux", "tex_scale"),
    libraries=(),
)


def texel_scale(receiver, affine, size: int):
    """``(scale (size, size), texel world area (size, size))``: 1 / the divisor per texel, 0 where
    no receiver lies under the texel."""
    area = cc.texel_world_area(receiver, size)
    typical = area[area > 0].mean() if (area > 0).any() else 1.0
    on = area > 1e-9 * typical
    j = affine[:3].T  # d(uv)/d(world), (2, 3)
    full = 1.0 / (np.sqrt(max(np.linalg.det(j @ j.T), 1e-300)) * size * size)
    return np.where(on, 1.0 / full, 0.0), area


class Resolve:
    def __init__(self, host: Host, size: int):
        self.host = host
        self.size = int(size)
        self.t_img = host.texture(self.size, self.size)
        self.fb = host.framebuffer([self.t_img])
        self.p = host.shared_program(RESOLVE)
        self.q = host.fullscreen_mesh(self.p)
        self.t_scale = None

    def set_scale(self, scale: np.ndarray):
        if self.t_scale is not None:
            self.host.release(self.t_scale)
        self.t_scale = self.host.texture(self.size, self.size, np.asarray(scale, np.float32)[..., None])

    def run(self, t_flux):
        self.host.draw(self.fb, self.p, self.q, textures={"tex_flux": t_flux, "tex_scale": self.t_scale})

    def read(self) -> np.ndarray:
        return self.host.read(self.fb)[..., :3]

    def release(self):
        objs = [self.q, self.fb, self.t_img] + ([self.t_scale] if self.t_scale is not None else [])
        self.host.release(*objs)

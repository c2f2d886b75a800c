"""UV-space curvature bake (DESIGN.md section 4): H, K and coverage per texel of a UV layout.

1. Rasterise the mesh into its UV layout (gl_Position from UV): per texel the world position
   (float32, relative to a local origin, so a mesh 10 km from the world origin keeps its
   precision), the interpolated and normalised normal, and the texel's world footprint (the
   largest stretch of the face's UV->world map, times one texel).
2. A full-screen pass forms the four normal-ray triplets (p, right, up), (p, up, left),
   (p, left, down), (p, down, right) around each texel from the neighbours that are covered and
   continuous with it on the surface (3D step within twice the footprint, normals within 60
   degrees: texels of another island that happen to touch in UV are not neighbours), computes
   A, B, C (rs_triplet_coefficients_from_rays) and H, K (eq. 13) for each and averages the valid
   ones. At seams and island borders the one-sided triplets that exist are used.
3. Dilation by ``margin`` pixels: each step gives every empty texel the mean of its filled
   4-neighbours.

Input is plain numpy (no bpy); output numpy with row 0 at v = 0 (an EXR writer flips it so that
row 0 of the file is the top, v = 1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..host import Host, ShaderSpec

RASTER = ShaderSpec(
    name="caustic_uv_raster",
    vertex_source="""
void main()
{
  v_pos = position;
  v_nrm = normal;
  v_foot = footprint;
  gl_Position = vec4(uv * 2.0 - 1.0, 0.0, 1.0);
}
""",
    fragment_source="""
void main()
{
  out_pos = vec4(v_pos, 1.0);
  out_nrm = vec4(normalize(v_nrm), v_foot);
}
""",
    vertex_in=(("vec2", "uv"), ("vec3", "position"), ("vec3", "normal"), ("float", "footprint")),
    varyings=(("smooth", "vec3", "v_pos"), ("smooth", "vec3", "v_nrm"), ("flat", "float", "v_foot")),
    fragment_out=("out_pos", "out_nrm"),
    libraries=(),
)

CURVATURE = ShaderSpec(
    name="caustic_uv_curvature",
    vertex_source="void main() { gl_Position = vec4(pos, 0.0, 1.0); }\n",
    fragment_source="""
bool fetch(ivec2 q, ivec2 size, vec3 p0, vec3 n0, float f0, out vec3 p, out vec3 n)
{
  if (q.x < 0 || q.y < 0 || q.x >= size.x || q.y >= size.y) {
    return false;
  }
  vec4 a = texelFetch(tex_pos, q, 0);
  vec4 b = texelFetch(tex_nrm, q, 0);
  p = a.xyz;
  n = b.xyz;
  if (a.w <= 0.0) {
    return false;
  }
  float reach = max_step * max(f0, b.w);
  vec3 d = p - p0;
  return dot(d, d) <= reach * reach && dot(n, n0) >= min_cos;
}

void main()
{
  ivec2 c = ivec2(gl_FragCoord.xy);
  ivec2 size = textureSize(tex_pos, 0);
  vec4 a = texelFetch(tex_pos, c, 0);
  vec4 b = texelFetch(tex_nrm, c, 0);
  out_curv = vec4(0.0);
  if (a.w <= 0.0) {
    return;
  }
  vec3 p0 = a.xyz, n0 = b.xyz;
  vec3 p[4];
  vec3 n[4];
  bool ok[4];
  ok[0] = fetch(c + ivec2(1, 0), size, p0, n0, b.w, p[0], n[0]);
  ok[1] = fetch(c + ivec2(0, 1), size, p0, n0, b.w, p[1], n[1]);
  ok[2] = fetch(c + ivec2(-1, 0), size, p0, n0, b.w, p[2], n[2]);
  ok[3] = fetch(c + ivec2(0, -1), size, p0, n0, b.w, p[3], n[3]);
  float h = 0.0, k = 0.0, m = 0.0;
  for (int i = 0; i < 4; i++) {
    int j = (i + 1) % 4;
    if (ok[i] && ok[j]) {
      vec3 abc = rs_triplet_coefficients_from_rays(p0, p[i], p[j], n0, n[i], n[j]);
      vec3 hk = rs_curvature_from_coefficients(abc);
      if (hk.z > 0.0) {
        h += hk.x;
        k += hk.y;
        m += 1.0;
      }
    }
  }
  if (m > 0.0) {
    out_curv = vec4(h / m, k / m, 1.0, m);
  }
}
""",
    vertex_in=(("vec2", "pos"),),
    fragment_out=("out_curv",),
    uniforms=(("float", "max_step"), ("float", "min_cos")),
    samplers=("tex_pos", "tex_nrm"),
)

DILATE = ShaderSpec(
    name="caustic_uv_dilate",
    vertex_source="void main() { gl_Position = vec4(pos, 0.0, 1.0); }\n",
    fragment_source="""
void main()
{
  ivec2 c = ivec2(gl_FragCoord.xy);
  ivec2 size = textureSize(tex_src, 0);
  vec4 v = texelFetch(tex_src, c, 0);
  if (v.z > 0.0) {
    out_color = v;
    return;
  }
  vec2 sum = vec2(0.0);
  float m = 0.0;
  ivec2 d[4] = ivec2[4](ivec2(1, 0), ivec2(-1, 0), ivec2(0, 1), ivec2(0, -1));
  for (int i = 0; i < 4; i++) {
    ivec2 q = c + d[i];
    if (q.x >= 0 && q.y >= 0 && q.x < size.x && q.y < size.y) {
      vec4 w = texelFetch(tex_src, q, 0);
      if (w.z > 0.0) {
        sum += w.xy;
        m += 1.0;
      }
    }
  }
  out_color = (m > 0.0) ? vec4(sum / m, 0.5, 0.0) : vec4(0.0);
}
""",
    vertex_in=(("vec2", "pos"),),
    fragment_out=("out_color",),
    samplers=("tex_src",),
    libraries=(),
)


@dataclass
class UVCurvature:
    """Result of :func:`bake_uv_curvature`: (height, width) float32 arrays, row 0 at v = 0."""

    H: np.ndarray
    K: np.ndarray
    coverage: np.ndarray  #: 1 where the texel has its own curvature, 0 elsewhere (margin included)
    filled: np.ndarray  #: True where H/K hold a value (coverage or the dilated margin)
    triplets: np.ndarray  #: number of triplets averaged per texel (0 to 4)


def corner_arrays(vertices, normals, uv, faces):
    """Per-corner arrays (3m, ...) of a triangle mesh; ``uv`` per vertex (n, 2) or corner (m, 3, 2)."""
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    v = np.asarray(vertices, dtype=np.float64)
    nrm = np.asarray(normals, dtype=np.float64)
    uv = np.asarray(uv, dtype=np.float64)
    if uv.ndim == 3:
        if uv.shape != (len(faces), 3, 2):
            raise ValueError(f"corner UVs of shape {uv.shape} for {len(faces)} faces")
        cuv = uv
    elif uv.shape == (len(v), 2):
        cuv = uv[faces]
    else:
        raise ValueError(f"UVs of shape {uv.shape}: give (n_vertices, 2) or (n_faces, 3, 2)")
    return v[faces], nrm[faces], cuv


def face_footprint(cpos, cuv, width, height):
    """World length of one texel step on each face: the largest singular value of d(world)/d(texel)."""
    e1 = cpos[:, 1] - cpos[:, 0]
    e2 = cpos[:, 2] - cpos[:, 0]
    t1 = (cuv[:, 1] - cuv[:, 0]) * (width, height)
    t2 = (cuv[:, 2] - cuv[:, 0]) * (width, height)
    det = t1[:, 0] * t2[:, 1] - t1[:, 1] * t2[:, 0]
    ok = np.abs(det) > 1e-12
    det = np.where(ok, det, 1.0)
    # J = [e1 e2] @ inv([t1 t2]); columns dP/dx, dP/dy in texels
    jx = (e1 * t2[:, 1:2] - e2 * t1[:, 1:2]) / det[:, None]
    jy = (-e1 * t2[:, 0:1] + e2 * t1[:, 0:1]) / det[:, None]
    a = np.einsum("ij,ij->i", jx, jx)
    b = np.einsum("ij,ij->i", jx, jy)
    c = np.einsum("ij,ij->i", jy, jy)
    smax = np.sqrt(0.5 * (a + c + np.sqrt((a - c) ** 2 + 4 * b * b)))
    return np.where(ok, smax, 0.0)


def bake_uv_curvature(
    host: Host,
    vertices,
    normals,
    uv,
    faces,
    size=1024,
    margin: int = 16,
    origin=None,
    max_step: float = 2.0,
    min_cos: float = 0.5,
) -> UVCurvature:
    """Bake H and K of a triangle mesh into its UV layout on ``host``.

    ``vertices`` (n, 3) world positions, ``normals`` (n, 3) vertex normals (smooth shading),
    ``uv`` (n, 2) per vertex or (m, 3, 2) per face corner (Blender's loops: needed wherever a
    vertex sits on a seam), ``faces`` (m, 3). ``size``: an int (square) or (width, height).
    ``origin``: the local origin positions are stored relative to (default: bounding-box centre).
    """
    width, height = (size, size) if np.isscalar(size) else (int(size[0]), int(size[1]))
    if width < 2 or height < 2:
        raise ValueError("the bake needs at least 2x2 texels")
    cpos, cnrm, cuv = corner_arrays(vertices, normals, uv, faces)
    if cpos.size == 0:
        raise ValueError("the mesh has no faces")
    if not (np.isfinite(cpos).all() and np.isfinite(cnrm).all() and np.isfinite(cuv).all()):
        raise ValueError("the mesh has non-finite positions, normals or UVs")
    if origin is None:
        origin = 0.5 * (cpos.reshape(-1, 3).min(0) + cpos.reshape(-1, 3).max(0))
    foot = face_footprint(cpos, cuv, width, height)
    m = len(cpos)
    attrs = {
        "uv": cuv.reshape(-1, 2).astype(np.float32),
        "position": (cpos - np.asarray(origin, np.float64)).reshape(-1, 3).astype(np.float32),
        "normal": cnrm.reshape(-1, 3).astype(np.float32),
        "footprint": np.repeat(foot, 3).astype(np.float32).reshape(3 * m, 1),
    }
    made = []
    try:
        t_pos = host.texture(width, height)
        t_nrm = host.texture(width, height)
        t_a = host.texture(width, height)
        t_b = host.texture(width, height)
        fb_geo = host.framebuffer([t_pos, t_nrm])
        fb_a = host.framebuffer([t_a])
        fb_b = host.framebuffer([t_b])
        made += [t_pos, t_nrm, t_a, t_b, fb_geo, fb_a, fb_b]
        p_raster = host.program(RASTER)
        p_curv = host.program(CURVATURE)
        p_dil = host.program(DILATE)
        made += [p_raster, p_curv, p_dil]
        mesh = host.mesh(p_raster, attrs)
        quad_c = host.fullscreen_mesh(p_curv)
        quad_d = host.fullscreen_mesh(p_dil)
        made += [mesh, quad_c, quad_d]

        host.clear(fb_geo)
        host.draw(fb_geo, p_raster, mesh)
        host.clear(fb_a)
        host.draw(
            fb_a,
            p_curv,
            quad_c,
            uniforms={"max_step": max_step, "min_cos": min_cos},
            textures={"tex_pos": t_pos, "tex_nrm": t_nrm},
        )
        own = host.read(fb_a)
        src, dst = (t_a, fb_a), (t_b, fb_b)
        for _ in range(int(margin)):
            host.draw(dst[1], p_dil, quad_d, textures={"tex_src": src[0]})
            src, dst = dst, src
        out = host.read(src[1]) if margin else own
    finally:
        host.release(*reversed(made))
    return UVCurvature(
        H=np.ascontiguousarray(out[..., 0]),
        K=np.ascontiguousarray(out[..., 1]),
        coverage=(own[..., 2] > 0).astype(np.float32),
        filled=out[..., 2] > 0,
        triplets=own[..., 3].astype(np.int8),
    )

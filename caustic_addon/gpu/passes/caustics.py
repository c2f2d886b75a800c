"""The caustic bake on a GPU host (DESIGN §3, issue 4): light-view maps, one pass per ray, a
flux-conserving deposit into the receiver's UV space.

For a planar receiver with an affine UV map (the common case) and SOLID / SHEET / MIRROR glass:

1. **Light-view maps.** The glass is rasterised from the light with the bake's own
   :class:`~caustic_addon.core.caustics.LightFrame` (perspective for point and spot, orthographic
   for a sun) into ``rays x rays`` float32 targets whose pixel centres are exactly the rays of the
   CPU bake's grid: pixel (i, j) is ray (s_i, t_j), s_i = -1 + 2 i / (rays - 1). Front map: the
   nearest surface (any facing: a sheet may face away); back map: the nearest surface facing away
   from the light (the ray depth map of Davis and Wyman). Each texel holds the world position
   (relative to the local origin), the smooth normal and the face id.
2. **One full-screen pass per ray.** The ray is rebuilt from the frame; the front map's face is
   intersected exactly (Moller-Trumbore, smooth normal interpolated barycentrically as Cycles
   does), Snell + Fresnel in (``glsl/optics.glsl``). The second interface is the depth-map search:
   estimate a distance along the refracted ray, project that point into the light view, read the
   back map there, correct the estimate (``search='plane'``, default: to the plane of the back
   map's face under the point, then the exact hit on that face or on a face of the 3 x 3 texels
   around it; ``search='classic'``: Davis and Wyman's d <- |P_back - P_entry| with the back map's
   interpolated normal). Snell + Fresnel out with TIR marked (status, never NaN), Beer-Lambert
   along the inside path, the analytic receiver-plane hit -> UV, carried flux fraction, status.
3. **Deposit.** The ray-grid triangles (two per cell, in the CPU bake's order) are drawn with
   gl_Position from their corners' hit UVs into a ``supersample x size`` texture with additive
   float blending and no culling; a vertex shader reads the per-ray results, drops triangles
   whose corners differ in status or entry / exit patch, and gives each kept triangle its own flux
   (the CPU bake's exact per-triangle flux, uploaded once) over its |landing area|. A resolve pass
   sums each texel's k x k samples and divides by the texel's world area.

**Concave glass.** A depth-complexity pass (every glass face drawn from the light adding 1 per
fragment, max-reduced on the GPU) counts the surfaces a grid ray crosses. Above 2 the single back
map cannot hold every exit, so the glass is depth-peeled from the light into up to ``MAX_LAYERS``
layers (position, face id; each layer the nearest surface behind the previous one) and the ray
pass (``search='layers'``) marches the refracted ray through them: inside while an odd number of
layers lie in front of the point, bisect each inside -> outside step, take the nearest leaving
exact hit among every layer's faces in the 3 x 3 texels around it (or walk the mesh to it); a
bracket with no exit near it is passed over. ``backend='auto'`` still bakes such glass with numpy
(``LAYERS_TRUSTED``; an explicit GPU backend warns in ``extra['warning']``).

The flux books come from the small per-ray read-back (numpy) and count, none closing the others
(TRANSPORT.md): emitted from the light model, missed glass and dropped triangles by their corners,
Fresnel and absorption with the CPU's own optics along each kept ray's read-back path, received
from the image (see :func:`_books`); their balance checks the passes' transport and deposit.
Silhouette triangles are dropped (the CPU bake clips them by bisection; see ``extra``).
Other receivers fall back to the numpy bake with a note in ``BakeResult.extra['note']``.

:class:`CausticPasses` keeps every GPU resource between runs (the live preview re-runs it).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ...core import caustics as cc
from ...core import optics
from ...core.raster import splat_exact
from ...core.scene import BakeResult, BakeSettings, CausticScene, SceneError
from ...core.tracing import face_components, vertex_normals
from ..host import Host, ShaderSpec

__all__ = ["CausticPasses", "bake_caustics_gpu", "supported", "RASTER", "RAYS", "DEPOSIT", "RESOLVE"]

FACE_ROW = 2048  #: faces per row of the face texture (6 texels each)
POINT_BELOW = 0.25  #: measured: 0.25 best at the point focus, 0 best for the sun (see tests)

_FRAME_UNIFORMS = (
    ("vec4", "frame_o"),
    ("vec4", "frame_x"),
    ("vec4", "frame_y"),
    ("vec4", "frame_w"),
    ("vec4", "frame_p"),  # half, kind (0 perspective, 1 orthographic), rays, 0
)

_FRAME_GLSL = """
vec3 ray_dir(vec3 p)
{
  return frame_p.y > 0.5 ? frame_w.xyz : normalize(p - frame_o.xyz);
}

/* ray (origin, direction) of grid ray (i, j), in float32 */
void grid_ray(ivec2 c, out vec3 o, out vec3 d)
{
  float n1 = frame_p.z - 1.0;
  float s = -1.0 + 2.0 * float(c.x) / n1;
  float t = -1.0 + 2.0 * float(c.y) / n1;
  vec3 off = frame_p.x * (s * frame_x.xyz + t * frame_y.xyz);
  if (frame_p.y > 0.5) {
    o = frame_o.xyz + off;
    d = frame_w.xyz;
  } else {
    o = frame_o.xyz;
    d = normalize(frame_w.xyz + off);
  }
}

float light_depth(vec3 p)
{
  return frame_p.y > 0.5 ? dot(p - frame_o.xyz, frame_w.xyz) : length(p - frame_o.xyz);
}

/* grid coordinates (s, t) of a point */
vec2 grid_st(vec3 p)
{
  vec3 q = p - frame_o.xyz;
  vec2 st = vec2(dot(q, frame_x.xyz), dot(q, frame_y.xyz));
  if (frame_p.y < 0.5) {
    st /= max(dot(q, frame_w.xyz), 1e-30);
  }
  return st / frame_p.x;
}
"""

RASTER = ShaderSpec(
    name="caustic_light_raster",
    vertex_source=_FRAME_GLSL
    + """
void main()
{
  v_pos = position;
  v_nrm = normal;
  v_fn = fnormal;
  v_face = face;
  vec3 q = position - frame_o.xyz;
  float zc = dot(q, frame_w.xyz);
  vec2 xy = vec2(dot(q, frame_x.xyz), dot(q, frame_y.xyz)) / frame_p.x * ((frame_p.z - 1.0) / frame_p.z);
  if (frame_p.y > 0.5) {
    gl_Position = vec4(xy, (zc - depth_range.x) * depth_range.y, 1.0);
  } else {
    gl_Position = vec4(xy, zc * depth_range.x + depth_range.y, zc);
  }
}
""",
    fragment_source=_FRAME_GLSL
    + """
void main()
{
  if (want_back == 2) {
    // depth complexity: every fragment adds 1 (additive blending, no depth test)
    out_pos = vec4(1.0);
    out_nrm = vec4(0.0);
    return;
  }
  bool facing_light = dot(ray_dir(v_pos), v_fn) < 0.0;
  if (want_back == 1 && facing_light) {
    discard;
  }
  if (want_back == 3) {
    // depth peeling: only what lies behind the previous layer (any facing)
    vec4 pv = texelFetch(tex_prev, ivec2(gl_FragCoord.xy), 0);
    if (pv.w <= 0.0 || light_depth(v_pos) <= light_depth(pv.xyz) + peel_eps) {
      discard;
    }
  }
  out_pos = vec4(v_pos, v_face + 1.0);
  out_nrm = vec4(normalize(v_nrm), 0.0);
}
""",
    vertex_in=(("vec3", "position"), ("vec3", "normal"), ("vec3", "fnormal"), ("float", "face")),
    varyings=(
        ("smooth", "vec3", "v_pos"),
        ("smooth", "vec3", "v_nrm"),
        ("flat", "vec3", "v_fn"),
        ("flat", "float", "v_face"),
    ),
    fragment_out=("out_pos", "out_nrm"),
    uniforms=_FRAME_UNIFORMS + (("vec4", "depth_range"), ("int", "want_back"), ("float", "peel_eps")),
    samplers=("tex_prev",),
    libraries=(),
)

RAYS = ShaderSpec(
    name="caustic_rays",
    vertex_source="void main() { gl_Position = vec4(pos, 0.0, 1.0); }\n",
    fragment_source=_FRAME_GLSL
    + """
const float OK = 0.0, MISS_GLASS = 1.0, TIR = 2.0, LOST_INSIDE = 3.0, MISS_RECEIVER = 4.0, TIR_IN = 5.0;

vec4 face_texel(int f, int k)
{
  int r = f / face_row;
  return texelFetch(tex_faces, ivec2((f - r * face_row) * 6 + k, r), 0);
}

/* the plane of face f: t along (o, d), geometric normal; false when parallel */
bool face_plane(int f, vec3 o, vec3 d, out float t, out vec3 ng)
{
  vec3 a = face_texel(f, 0).xyz, b = face_texel(f, 1).xyz, c = face_texel(f, 2).xyz;
  ng = normalize(cross(b - a, c - a));
  float den = dot(d, ng);
  t = dot(a - o, ng) / den;
  return abs(den) > 0.0 && !(isinf(t) || isnan(t));
}

/* Moller-Trumbore on face f (unbounded): t, barycentrics, normals, patch, glass */
bool face_hit(int f, vec3 o, vec3 d, out float t, out vec3 bary, out vec3 ng, out vec3 ns,
              out float patch_id, out int glass)
{
  vec4 a = face_texel(f, 0), b = face_texel(f, 1), c = face_texel(f, 2);
  vec3 e1 = b.xyz - a.xyz, e2 = c.xyz - a.xyz;
  ng = normalize(cross(e1, e2));
  glass = int(a.w);
  patch_id = b.w;
  vec3 pv = cross(d, e2);
  float det = dot(e1, pv);
  vec3 tv = o - a.xyz;
  float u = dot(tv, pv) / det;
  vec3 qv = cross(tv, e1);
  float v = dot(d, qv) / det;
  t = dot(e2, qv) / det;
  bary = vec3(1.0 - u - v, u, v);
  ns = bary.x * face_texel(f, 3).xyz + bary.y * face_texel(f, 4).xyz + bary.z * face_texel(f, 5).xyz;
  ns = normalize(ns);
  return abs(det) > 0.0 && !(isinf(t) || isnan(t));
}

vec3 orient_normal(vec3 d, vec3 ns, vec3 ng)
{
  return sign(dot(d, ns)) == sign(dot(d, ng)) ? ns : ng;
}

ivec2 grid_pixel(vec3 p)
{
  vec2 q = (grid_st(p) + 1.0) * 0.5 * (frame_p.z - 1.0);
  return ivec2(floor(q + 0.5));
}

bool in_grid(ivec2 q)
{
  int n = int(frame_p.z);
  return q.x >= 0 && q.y >= 0 && q.x < n && q.y < n;
}

/* depth of p from the light minus the back map's depth where p projects (>= 0: behind it) */
float back_gap(vec3 p)
{
  ivec2 q = grid_pixel(p);
  if (!in_grid(q)) {
    return 1.0;
  }
  vec4 b = texelFetch(tex_back, q, 0);
  if (b.w <= 0.0) {
    return 1.0;
  }
  return light_depth(p) - light_depth(b.xyz);
}

/* texel q of peeled layer k (0: the front map), nearest first */
vec4 layer_texel(int k, ivec2 q)
{
  if (k == 0) {
    return texelFetch(tex_front, q, 0);
  } else if (k == 1) {
    return texelFetch(tex_l1, q, 0);
  } else if (k == 2) {
    return texelFetch(tex_l2, q, 0);
  } else if (k == 3) {
    return texelFetch(tex_l3, q, 0);
  } else if (k == 4) {
    return texelFetch(tex_l4, q, 0);
  } else if (k == 5) {
    return texelFetch(tex_l5, q, 0);
  } else if (k == 6) {
    return texelFetch(tex_l6, q, 0);
  }
  return texelFetch(tex_l7, q, 0);
}

/* p is inside the glass: an odd number of layers lie between the light and p, where p projects */
bool inside_layers(vec3 p)
{
  ivec2 q = grid_pixel(p);
  if (!in_grid(q)) {
    return false;
  }
  float z = light_depth(p);
  int cnt = 0;
  for (int k = 0; k < n_layers; k++) {
    vec4 l = layer_texel(k, q);
    if (l.w <= 0.0 || light_depth(l.xyz) >= z) {
      break;
    }
    cnt++;
  }
  return (cnt - 2 * (cnt / 2)) == 1;
}

void main()
{
  ivec2 c = ivec2(gl_FragCoord.xy);
  vec3 o, d;
  grid_ray(c, o, d);
  out_hit = vec4(0.0, 0.0, MISS_GLASS, 0.0);
  out_carry = vec4(0.0);
  out_exit = vec4(0.0);
  out_dir = vec4(0.0);
  vec4 fr = texelFetch(tex_front, c, 0);
  if (fr.w <= 0.0) {
    return;
  }
  int f1 = int(fr.w) - 1;
  float t1, patch_in;
  vec3 b1, ng1, ns1;
  int g;
  if (!face_hit(f1, o, d, t1, b1, ng1, ns1, patch_in, g)) {
    t1 = dot(fr.xyz - o, d);
    ns1 = normalize(texelFetch(tex_front_nrm, c, 0).xyz);
    ng1 = ns1;
  }
  vec3 P1 = o + t1 * d;
  vec4 m0 = texelFetch(tex_mat, ivec2(g, 0), 0);  // ior rgb, model
  vec3 ka = texelFetch(tex_mat, ivec2(g, 1), 0).xyz;
  vec3 color = texelFetch(tex_mat, ivec2(g, 2), 0).xyz;
  float ior = m0[channel];
  int model = int(m0.w + 0.5);
  vec3 n1 = orient_normal(d, ns1, ng1);
  bool entering = dot(d, ng1) < 0.0;
  float eta1 = entering ? 1.0 / ior : ior;
  bool tir1;
  vec3 tdir = op_refract(d, n1, eta1, tir1);
  float T1 = op_fresnel_dielectric(d, n1, eta1).y;
  float status = OK;
  vec3 S = P1, D = d, trans = vec3(0.0), carried = vec3(0.0);
  float patch_out = patch_in;
  float path = 0.0, iters = 0.0;
  if (model == 2) {
    D = op_reflect(d, n1);
    trans = color;
  } else if (model == 1) {
    D = tdir;
    trans = T1 * color;
    if (tir1) {
      status = TIR_IN;
    }
  } else if (tir1) {
    status = TIR_IN;
  } else {
    // second interface: the ray-depth-map search on the back map
    ivec2 q = c;
    vec4 bk = texelFetch(tex_back, q, 0);
    bool found = bk.w > 0.0;
    float dist = 0.0;
    int fb = -1;
    // the exit the march and layers searches find, refined by the shared tail below
    float best = -1e30;
    int walk_f = 0;
    vec3 walk_b = vec3(0.0);
    float t2 = 0.0;
    vec3 ng2 = vec3(0.0, 0.0, 1.0), ns2 = ng2;
    if (found && search_mode == 1) {
      dist = length(bk.xyz - P1);
      for (int k = 0; k < max_iter; k++) {
        iters += 1.0;
        ivec2 q2 = grid_pixel(P1 + dist * tdir);
        if (!in_grid(q2)) {
          break;
        }
        vec4 b2 = texelFetch(tex_back, q2, 0);
        if (b2.w <= 0.0) {
          break;
        }
        bk = b2;
        q = q2;
        dist = length(bk.xyz - P1);
      }
      S = P1 + dist * tdir;
      vec3 nb = normalize(texelFetch(tex_back_nrm, q, 0).xyz);
      fb = int(bk.w) - 1;
      vec3 d0, d1, d2;
      float p0;
      int g2;
      float tt;
      face_hit(fb, P1, tdir, tt, d0, d1, d2, patch_out, g2);
      vec3 n2 = orient_normal(tdir, nb, nb);
      bool leaving = true;
      float eta2 = ior;
      bool tir2;
      D = op_refract(tdir, n2, eta2, tir2);
      float T2 = op_fresnel_dielectric(tdir, n2, eta2).y;
      path = dist;
      vec3 absorb = op_beer_lambert(ka, path);
      trans = T1 * T2 * absorb * color;
      if (tir2) {
        status = TIR;
        carried = T1 * absorb * color;
      }
    } else if (found && search_mode == 0) {
      // march along the refracted ray in the light's view until it passes behind the back map
      // (estimate), then regula falsi on that bracket (correct), then the face under the point
      float lo = 0.0, hi = -1.0;
      float f_lo = back_gap(P1);
      float f_hi = 0.0;
      float dmax = 2.1 * frame_p.w;
      for (int k = 1; k <= n_steps; k++) {
        iters += 1.0;
        float dk = dmax * float(k) / float(n_steps);
        float fk = back_gap(P1 + dk * tdir);
        if (fk >= 0.0) {
          hi = dk;
          f_hi = fk;
          break;
        }
        lo = dk;
        f_lo = fk;
      }
      found = hi > 0.0;
      for (int k = 0; k < max_iter && found; k++) {
        iters += 1.0;
        float w = clamp(f_lo / (f_lo - f_hi), 0.1, 0.9);
        float dm = lo + w * (hi - lo);
        float fm = back_gap(P1 + dm * tdir);
        if (fm >= 0.0) {
          hi = dm;
          f_hi = fm;
        } else {
          lo = dm;
          f_lo = fm;
        }
      }
      dist = 0.5 * (lo + hi);
      q = grid_pixel(P1 + hi * tdir);
      if (!in_grid(q) || texelFetch(tex_back, q, 0).w <= 0.0) {
        q = grid_pixel(P1 + lo * tdir);
      }
      float tt;
      vec3 ngb = vec3(0.0, 0.0, 1.0);
      // exact hit on the face under the point, or on a face of the texels around it
      t2 = dist;
      ng2 = ngb;
      ns2 = ngb;
      for (int dy = -1; dy <= 1; dy++) {
        for (int dx = -1; dx <= 1; dx++) {
          ivec2 q3 = q + ivec2(dx, dy);
          if (!in_grid(q3)) {
            continue;
          }
          vec4 b3 = texelFetch(tex_back, q3, 0);
          if (b3.w <= 0.0) {
            continue;
          }
          float tt3, pp;
          vec3 bb, gg, ss;
          int g3;
          if (face_hit(int(b3.w) - 1, P1, tdir, tt3, bb, gg, ss, pp, g3) && tt3 > 0.0) {
            float inside = min(bb.x, min(bb.y, bb.z));
            if (inside > best) {
              best = inside;
              walk_f = int(b3.w) - 1;
              walk_b = bb;
              t2 = tt3;
              ng2 = gg;
              ns2 = ss;
              patch_out = pp;
            }
          }
        }
      }
    } else if (search_mode == 2) {
      // depth-peeled layers: march along the refracted ray until it is outside the glass (an
      // even number of layers in front of it), bisect that bracket, then the exact first hit
      // among every layer's faces in the 3 x 3 texels around the bracket's two ends
      float dmax = 2.1 * frame_p.w;
      float t_min = 1e-5 * frame_p.w;
      float best_t = 1e30;
      float prev_d = 0.0;
      bool prev_in = true;
      // every inside -> outside step is a bracket; a bracket with no true exit near it (the
      // parity at a texel centre is wrong near an inner layer's silhouette) is passed over
      for (int k = 1; k <= n_steps && !(best >= 0.0); k++) {
        iters += 1.0;
        float dk = dmax * float(k) / float(n_steps);
        bool in_k = inside_layers(P1 + dk * tdir);
        if (prev_in && !in_k) {
          float lo = prev_d, hi = dk;
          for (int b = 0; b < max_iter; b++) {
            iters += 1.0;
            float dm = 0.5 * (lo + hi);
            if (inside_layers(P1 + dm * tdir)) {
              lo = dm;
            } else {
              hi = dm;
            }
          }
          for (int e = 0; e < 2; e++) {
            ivec2 q = grid_pixel(P1 + (e == 0 ? hi : lo) * tdir);
            for (int dy = -1; dy <= 1; dy++) {
              for (int dx = -1; dx <= 1; dx++) {
                ivec2 q3 = q + ivec2(dx, dy);
                if (!in_grid(q3)) {
                  continue;
                }
                for (int kl = 0; kl < n_layers; kl++) {
                  vec4 l3 = layer_texel(kl, q3);
                  if (l3.w <= 0.0) {
                    break;
                  }
                  int fc = int(l3.w) - 1;
                  float tt3, pp;
                  vec3 bb, gg, ss;
                  int g3;
                  if (fc == f1 || !face_hit(fc, P1, tdir, tt3, bb, gg, ss, pp, g3) || !(tt3 > t_min)) {
                    continue;
                  }
                  float inside = min(bb.x, min(bb.y, bb.z));
                  // a true exit (inside its triangle, leaving: outward normals of a closed
                  // mesh): the nearest one; else the most nearly inside
                  bool exit_hit = inside >= 0.0 && dot(tdir, gg) > 0.0;
                  bool take = exit_hit ? (best < 0.0 || tt3 < best_t)
                                       : (best < 0.0 && inside < 0.0 && inside > best);
                  if (take) {
                    best = exit_hit ? max(inside, 0.0) : inside;
                    best_t = tt3;
                    walk_f = fc;
                    walk_b = bb;
                    t2 = tt3;
                    ng2 = gg;
                    ns2 = ss;
                    patch_out = pp;
                  }
                }
              }
            }
          }
          // no true exit at a texel centre: walk the mesh from the most nearly inside face
          // (faces smaller than a texel); a walk that ends inside a leaving face is the exit
          vec3 wb = walk_b;
          int wf = walk_f;
          float wbest = best;
          for (int w = 0; w < 16 && wbest > -1e29 && wbest < 0.0; w++) {
            iters += 1.0;
            int e = wb.x <= wb.y && wb.x <= wb.z ? 0 : (wb.y <= wb.z ? 1 : 2);
            int nb = int(face_texel(wf, 3 + e).w) - 1;
            float tt3, pp;
            vec3 bb, gg, ss;
            int g3;
            if (nb < 0 || !face_hit(nb, P1, tdir, tt3, bb, gg, ss, pp, g3) || !(tt3 > t_min)) {
              break;
            }
            wf = nb;
            wb = bb;
            wbest = min(bb.x, min(bb.y, bb.z));
            if (wbest >= 0.0 && dot(tdir, gg) > 0.0) {
              best = wbest;
              best_t = tt3;
              walk_f = nb;
              walk_b = bb;
              t2 = tt3;
              ng2 = gg;
              ns2 = ss;
              patch_out = pp;
            }
          }
        }
        prev_in = in_k;
        prev_d = dk;
      }
    }
    if (search_mode != 1) {
      // march and layers: walk to thin faces, then refract out at the exit found
      found = best > -1e29;
      // a face too thin to cover a texel centre (a pole's fan) is reached by walking across the
      // edge the hit lies beyond, over the mesh's adjacency
      for (int k = 0; k < 16 && found && best < 0.0; k++) {
        iters += 1.0;
        int e = walk_b.x <= walk_b.y && walk_b.x <= walk_b.z ? 0 : (walk_b.y <= walk_b.z ? 1 : 2);
        int nb = int(face_texel(walk_f, 3 + e).w) - 1;
        if (nb < 0) {
          break;
        }
        float tt3, pp;
        vec3 bb, gg, ss;
        int g3;
        if (!face_hit(nb, P1, tdir, tt3, bb, gg, ss, pp, g3) || !(tt3 > 0.0)) {
          break;
        }
        walk_f = nb;
        walk_b = bb;
        best = min(bb.x, min(bb.y, bb.z));
        t2 = tt3;
        ng2 = gg;
        ns2 = ss;
        patch_out = pp;
      }
      if (found) {
        S = P1 + t2 * tdir;
        path = t2;
        vec3 n2 = orient_normal(tdir, ns2, ng2);
        bool leaving = dot(tdir, ng2) > 0.0;
        float eta2 = leaving ? ior : 1.0 / ior;
        bool tir2;
        D = op_refract(tdir, n2, eta2, tir2);
        float T2 = op_fresnel_dielectric(tdir, n2, eta2).y;
        vec3 absorb = op_beer_lambert(ka, path);
        trans = T1 * T2 * absorb * color;
        if (tir2) {
          status = TIR;
          carried = T1 * absorb * color;
        }
      }
    }
    if (!found) {
      status = LOST_INSIDE;
      carried = T1 * color;
    }
  }
  vec2 uv = vec2(0.0);
  if (status == OK) {
    float den = dot(D, rec_n.xyz);
    float tr = dot(rec_p0.xyz - S, rec_n.xyz) / den;
    if (!(tr > 0.0) || isinf(tr) || isnan(tr)) {
      status = MISS_RECEIVER;
      carried = trans;
    } else {
      vec3 pr = S + tr * D;
      uv = (rec_a * vec4(pr - rec_p0.xyz, 1.0)).xy;
      if (!(abs(uv.x) < 1e6 && abs(uv.y) < 1e6)) {
        status = MISS_RECEIVER;
        carried = trans;
        uv = vec2(0.0);
      } else {
        if (model == 1 && entering) {
          trans *= op_beer_lambert(ka, tr);
        }
        carried = trans;
      }
    }
  }
  out_hit = vec4(uv, status, patch_in + 1.0);
  out_carry = vec4(carried, iters);
  out_exit = vec4(S, patch_out + 1.0);
  out_dir = vec4(D, path);
}
""",
    vertex_in=(("vec2", "pos"),),
    fragment_out=("out_hit", "out_carry", "out_exit", "out_dir"),
    uniforms=_FRAME_UNIFORMS
    + (
        ("mat4", "rec_a"),
        ("vec4", "rec_p0"),
        ("vec4", "rec_n"),
        ("int", "channel"),
        ("int", "face_row"),
        ("int", "max_iter"),
        ("int", "n_steps"),
        ("int", "search_mode"),
        ("int", "n_layers"),
    ),
    samplers=("tex_front", "tex_front_nrm", "tex_back", "tex_back_nrm", "tex_faces", "tex_mat")
    + tuple(f"tex_l{k}" for k in range(1, 8)),
    libraries=("optics",),
)

DEPOSIT = ShaderSpec(
    name="caustic_deposit",
    vertex_source="""
void main()
{
  int id = int(vid + 0.5);
  int tri = id / 3;
  int k = id - 3 * tri;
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
  float p0 = texelFetch(tex_exit, c0, 0).w, p1 = texelFetch(tex_exit, c1, 0).w;
  float p2 = texelFetch(tex_exit, c2, 0).w;
  bool ok = a0.z == 0.0 && a1.z == 0.0 && a2.z == 0.0 && a0.w == a1.w && a1.w == a2.w
            && p0 == p1 && p1 == p2;
  vec2 e1 = a1.xy - a0.xy, e2 = a2.xy - a0.xy;
  float area = 0.5 * abs(e1.x * e2.y - e1.y * e2.x);
  v_w = vec4(0.0);
  if (!ok || !(area > 0.0)) {
    gl_Position = vec4(-2.0, -2.0, 0.0, 1.0);
    return;
  }
  vec4 em = texelFetch(tex_em, c0, 0);
  float flux = h == 0 ? em.x : em.y;
  vec3 tr = (texelFetch(tex_carry, c0, 0).xyz + texelFetch(tex_carry, c1, 0).xyz
             + texelFetch(tex_carry, c2, 0).xyz) / 3.0;
  float ks = sqrt(samples_per_uv);
  vec2 uv = k == 0 ? a0.xy : (k == 1 ? a1.xy : a2.xy);
  if (area * samples_per_uv < point_below) {
    // smaller than a sample: all its flux on the sample nearest its centroid (a tiny triangle
    // around that sample centre covers it and no other), so no triangle falls between samples
    vec2 cs = floor((a0.xy + a1.xy + a2.xy) / 3.0 * ks) + 0.5;
    vec2 off = k == 0 ? vec2(-0.4, -0.4) : (k == 1 ? vec2(0.8, -0.4) : vec2(-0.4, 0.8));
    uv = (cs + off) / ks;
    v_w = vec4(flux * tr * light.xyz, 1.0);
  } else {
    v_w = vec4(flux * tr * light.xyz / (area * samples_per_uv), 1.0);
  }
  gl_Position = vec4(uv * 2.0 - 1.0, 0.0, 1.0);
}
""",
    fragment_source="void main() { out_flux = v_w; }\n",
    vertex_in=(("float", "vid"),),
    varyings=(("flat", "vec4", "v_w"),),
    fragment_out=("out_flux",),
    uniforms=(("int", "n_rays"), ("vec4", "light"), ("float", "samples_per_uv"), ("float", "point_below")),
    samplers=("tex_hit", "tex_carry", "tex_exit", "tex_em"),
    libraries=(),
)

RESOLVE = ShaderSpec(
    name="caustic_resolve",
    vertex_source="void main() { gl_Position = vec4(pos, 0.0, 1.0); }\n",
    fragment_source="""
void main()
{
  ivec2 c = ivec2(gl_FragCoord.xy);
  vec4 acc = vec4(0.0);
  for (int b = 0; b < k_ss; b++) {
    for (int a = 0; a < k_ss; a++) {
      acc += texelFetch(tex_dep, c * k_ss + ivec2(a, b), 0);
    }
  }
  out_color = vec4(acc.xyz * texelFetch(tex_scale, c, 0).x, acc.w);
}
""",
    vertex_in=(("vec2", "pos"),),
    fragment_out=("out_color",),
    uniforms=(("int", "k_ss"),),
    samplers=("tex_dep", "tex_scale"),
    libraries=(),
)


REDUCE_BLOCK = 8  #: the depth-complexity reduction takes the max over 8 x 8 pixels
COUNT_MIN = 256  #: the depth complexity is counted on at least 256^2 pixels
LAYER_STEPS = 48  #: march steps along the refracted ray through the layers (then 12 bisections)
MAX_LAYERS = 8  #: depth-peeled layers of the glass from the light the ray pass can march through
#: whether a concave glass baked with the layered search is trusted: where it is, a glass of up to
#: MAX_LAYERS layers is baked on the GPU under backend='auto'. Not yet: the per-ray exits agree with
#: embree (tests), but the dropped boundary triangles leave 10-38% L1 against numpy (bumpy sphere,
#: bunny; the sphere: 0.5-1%), so 'auto' bakes such glass with numpy
LAYERS_TRUSTED = False

REDUCE_MAX = ShaderSpec(
    name="caustic_reduce_max",
    vertex_source="void main() { gl_Position = vec4(pos, 0.0, 1.0); }\n",
    fragment_source="""
void main()
{
  ivec2 c = ivec2(gl_FragCoord.xy);
  ivec2 sz = textureSize(tex_in, 0);
  float m = 0.0;
  for (int b = 0; b < block; b++) {
    for (int a = 0; a < block; a++) {
      ivec2 q = c * block + ivec2(a, b);
      if (q.x < sz.x && q.y < sz.y) {
        m = max(m, texelFetch(tex_in, q, 0).x);
      }
    }
  }
  out_max = vec4(m, 0.0, 0.0, 1.0);
}
""",
    vertex_in=(("vec2", "pos"),),
    fragment_out=("out_max",),
    uniforms=(("int", "block"),),
    samplers=("tex_in",),
    libraries=(),
)


def supported(scene: CausticScene) -> str | None:
    """None when the GPU passes handle ``scene`` (already localised), else why not."""
    try:
        rc = cc._prepare_receiver(scene.receiver)
    except SceneError:
        raise
    if rc.affine is None:
        return "receiver is not a plane with an affine UV map"
    return None


def _v4(a, w=0.0):
    return np.array([*np.asarray(a, float)[:3], w])


@dataclass
class _Geometry:
    """What the passes need from a localised scene, in float64 before it is uploaded."""

    frame: cc.LightFrame
    corners: dict  #: attributes of the glass's corner mesh
    faces_tex: np.ndarray
    mat_tex: np.ndarray
    rec_a: np.ndarray
    rec_p0: np.ndarray
    rec_n: np.ndarray
    depth_range: np.ndarray
    n_faces: int
    scale_tex: np.ndarray = field(default=None)
    texel_area: np.ndarray = field(default=None)
    full_area: float = 1.0
    patch_glass: np.ndarray = field(default=None)  #: glass index of each smoothing patch (books)
    radius: float = 1.0


def _geometry(sc: CausticScene, size: int) -> _Geometry:
    vs, fs, ns, gof = [], [], [], []
    off = 0
    for k, g in enumerate(sc.glasses):
        vs.append(g.vertices)
        fs.append(g.faces + off)
        if g.normals is not None and g.normals.shape == g.vertices.shape:
            ns.append(g.normals / np.linalg.norm(g.normals, axis=1, keepdims=True).clip(1e-300))
        else:
            ns.append(vertex_normals(g.vertices, g.faces))
        gof.append(np.full(g.faces.shape[0], k))
        off += g.vertices.shape[0]
    v, f, n = np.concatenate(vs), np.concatenate(fs), np.concatenate(ns)
    gof = np.concatenate(gof)
    patch = face_components(f)
    try:
        frame = cc.fit_light_frame(sc.light, sc.glasses)
    except SceneError:
        from ...core.tracing import MeshTracer

        frame = cc.fit_light_frame(sc.light, sc.glasses, MeshTracer(v, f, n))
    p = v[f]  # (m, 3, 3)
    fn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    fn = fn / np.linalg.norm(fn, axis=1, keepdims=True).clip(1e-300)
    m = f.shape[0]
    corners = {
        "position": p.reshape(-1, 3).astype(np.float32),
        "normal": n[f].reshape(-1, 3).astype(np.float32),
        "fnormal": np.repeat(fn, 3, axis=0).astype(np.float32),
        "face": np.repeat(np.arange(m, dtype=np.float64), 3).reshape(-1, 1).astype(np.float32),
    }
    rows = (m + FACE_ROW - 1) // FACE_ROW
    width = 6 * min(m, FACE_ROW)
    ft = np.zeros((rows * min(m, FACE_ROW), 6, 4))
    ft[:m, :3, :3] = p
    ft[:m, 0, 3] = gof
    ft[:m, 1, 3] = patch
    ft[:m, 3:, :3] = n[f]
    ft[:m, 3:, 3] = face_neighbours(f) + 1
    faces_tex = ft.reshape(rows, width, 4).astype(np.float32)
    mat = np.zeros((3, len(sc.glasses), 4))
    for k, g in enumerate(sc.glasses):
        mat[0, k, :3] = g.ior
        mat[0, k, 3] = cc.MODEL_CODES[g.model]
        mat[1, k, :3] = g.absorption
        mat[2, k, :3] = g.color
    rc = cc._prepare_receiver(sc.receiver)
    p0, nn = rc.plane
    A = np.zeros((4, 4))
    A[0] = rc.affine[:, 0]
    A[1] = rc.affine[:, 1]
    c, r = cc.glass_bounds(sc.glasses)
    if frame.kind == "ORTHOGRAPHIC":
        zc = float((c - frame.origin) @ frame.w)
        depth_range = np.array([zc, 1.0 / (1.05 * r), 0, 0])
    else:
        dist = float(np.linalg.norm(c - frame.origin))
        near = max(dist - 1.05 * r, 1e-4 * dist)
        far = dist + 1.05 * r
        depth_range = np.array([(far + near) / (far - near), -2 * far * near / (far - near), 0, 0])
    area = cc.texel_world_area(sc.receiver, size)
    typical = area[area > 0].mean() if (area > 0).any() else 1.0
    on = area > 1e-9 * typical
    j = rc.affine[:3].T
    full = 1.0 / (np.sqrt(max(np.linalg.det(j @ j.T), 1e-300)) * size * size)
    return _Geometry(
        frame=frame,
        corners=corners,
        faces_tex=faces_tex,
        mat_tex=mat.astype(np.float32),
        rec_a=A,
        rec_p0=_v4(p0),
        rec_n=_v4(nn),
        depth_range=depth_range,
        n_faces=m,
        scale_tex=np.where(on, 1.0 / full, 0.0).astype(np.float32),
        texel_area=area,
        full_area=full,
        patch_glass=np.bincount(patch, weights=gof, minlength=patch.max() + 1).astype(np.int64)
        // np.maximum(np.bincount(patch, minlength=patch.max() + 1), 1),
        radius=r,
    )


def face_neighbours(faces) -> np.ndarray:
    """(m, 3): the face across the edge opposite each corner, -1 on a border (or a non-manifold edge)."""
    f = np.asarray(faces, dtype=np.int64)
    m = f.shape[0]
    out = np.full((m, 3), -1, dtype=np.int64)
    a = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    b = np.concatenate([f[:, 2], f[:, 0], f[:, 1]])
    key = np.minimum(a, b) * (f.max() + 1) + np.maximum(a, b)
    owner = np.tile(np.arange(m), 3)
    corner = np.repeat(np.arange(3), m)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    pair = np.nonzero(ks[1:] == ks[:-1])[0]
    single = np.ones(pair.size, bool)
    single[1:] = pair[1:] != pair[:-1] + 1
    single &= np.append(pair[1:] != pair[:-1] + 1, True)  # exactly two faces share the edge
    p, q = order[pair[single]], order[pair[single] + 1]
    out[owner[p], corner[p]] = owner[q]
    out[owner[q], corner[q]] = owner[p]
    return out


def grid_emitted(frame: cc.LightFrame, light, n: int) -> np.ndarray:
    """Exact flux (W, before the light's colour) of each ray-grid triangle, as the CPU bake: (2, n-1, n-1)
    for the (v00, v10, v11) and (v00, v11, v01) halves of each cell."""
    s, t = cc._grid(frame, n)
    o, d = frame.rays(s, t)
    tris = cc._grid_triangles(n)
    em = cc._emitted(frame, light, o, d, tris)
    # _emitted multiplies by the light's colour: divide it out again per channel (the mean)
    col = np.asarray(light.color, float)
    mono = em.sum(axis=1) / max(col.sum(), 1e-300)
    return mono.reshape(2, n - 1, n - 1)


class CausticPasses:
    """GPU resources of the caustic passes for one (rays, size, supersample), kept across runs.

    ``set_scene(scene)`` uploads a localised scene (glass, light frame, receiver); ``run()`` draws
    every pass (no read-back); ``image()``, ``per_ray()`` read back. ``release()`` frees all.
    """

    def __init__(self, host: Host, rays: int, size: int, supersample: int = 4):
        self.host = host
        self.n = int(rays)
        self.size = int(size)
        self.k = max(1, int(supersample))
        #: triangles below this many samples' area deposit on one sample (see DEPOSIT)
        self.point_below = POINT_BELOW
        if self.n < 2 or self.size < 1:
            raise SceneError(f"Need at least 2x2 rays and 1x1 texels (got rays={rays}, size={size}).")
        h, n = host, self.n
        self._made = []
        mk = self._keep
        self.t_front = mk(h.texture(n, n))
        self.t_front_n = mk(h.texture(n, n))
        self.t_back = mk(h.texture(n, n))
        self.t_back_n = mk(h.texture(n, n))
        self.fb_front = mk(h.framebuffer([self.t_front, self.t_front_n], depth=True))
        self.fb_back = mk(h.framebuffer([self.t_back, self.t_back_n], depth=True))
        self.t_rays = [mk(h.texture(n, n)) for _ in range(4)]
        self.fb_rays = mk(h.framebuffer(self.t_rays))
        ks = self.k * self.size
        self.t_dep = mk(h.texture(ks, ks))
        self.fb_dep = mk(h.framebuffer([self.t_dep]))
        self.t_img = mk(h.texture(self.size, self.size))
        self.fb_img = mk(h.framebuffer([self.t_img]))
        # depth complexity of the glass from the light (crossings per grid ray), reduced by max
        self.t_dummy = mk(h.texture(1, 1))
        # at no fewer than COUNT_MIN^2 pixels, so that a coarse ray grid does not step over a bump
        nc = max(n, COUNT_MIN)
        self.t_count = mk(h.texture(nc, nc))
        self.t_scratch = mk(h.texture(nc, nc))
        self.fb_count = mk(h.framebuffer([self.t_count, self.t_scratch]))
        nr = (nc + REDUCE_BLOCK - 1) // REDUCE_BLOCK
        self.t_red = mk(h.texture(nr, nr))
        self.fb_red = mk(h.framebuffer([self.t_red]))
        self.p_red = mk(h.program(REDUCE_MAX))
        self.q_red = mk(h.fullscreen_mesh(self.p_red))
        #: most surfaces a grid ray crosses (set by set_scene; > 2: a ray can cross the glass
        #: more than twice, and the single back map cannot hold every exit)
        self.depth_complexity = 0
        #: depth-peeled layers drawn by run_light_maps (0: front and back maps only)
        self.n_layers = 0
        self.t_layers = []  # layers 1.. (layer 0 is the front map)
        self.fb_layers = []
        self.t_peel_n = None
        self.p_raster = mk(h.program(RASTER))
        self.p_rays = mk(h.program(RAYS))
        self.p_dep = mk(h.program(DEPOSIT))
        self.p_res = mk(h.program(RESOLVE))
        self.q_rays = mk(h.fullscreen_mesh(self.p_rays))
        self.q_res = mk(h.fullscreen_mesh(self.p_res))
        vid = np.arange(6 * (n - 1) ** 2, dtype=np.float32).reshape(-1, 1)
        self.m_dep = mk(h.mesh(self.p_dep, {"vid": vid}))
        self._scene_objs = []
        self.geometry = None
        self.t_em = None

    def _keep(self, obj):
        self._made.append(obj)
        return obj

    def _scene_keep(self, obj):
        self._scene_objs.append(obj)
        return obj

    def release(self):
        self.host.release(*reversed(self._scene_objs))
        self.host.release(*reversed(self._made))
        self._scene_objs, self._made = [], []

    def set_scene(self, sc: CausticScene, emitted: np.ndarray | None = None):
        """Upload a localised scene. ``emitted``: :func:`grid_emitted` when already known."""
        h = self.host
        h.release(*reversed(self._scene_objs))
        self._scene_objs = []
        g = _geometry(sc, self.size)
        self.geometry = g
        self.light = sc.light
        if emitted is None:
            emitted = grid_emitted(g.frame, sc.light, self.n)
        self.emitted = emitted
        em = np.zeros((self.n - 1, self.n - 1, 4), np.float32)
        em[..., 0] = emitted[0]
        em[..., 1] = emitted[1]
        keep = self._scene_keep
        self.t_em = keep(h.texture(self.n - 1, self.n - 1, em))
        self.t_faces = keep(h.texture(g.faces_tex.shape[1], g.faces_tex.shape[0], g.faces_tex))
        self.t_mat = keep(h.texture(g.mat_tex.shape[1], 3, g.mat_tex))
        self.t_scale = keep(h.texture(self.size, self.size, g.scale_tex[..., None]))
        self.m_glass = keep(h.mesh(self.p_raster, g.corners))
        fr = g.frame
        self.frame_uniforms = {
            "frame_o": _v4(fr.origin),
            "frame_x": _v4(fr.x),
            "frame_y": _v4(fr.y),
            "frame_w": _v4(fr.w),
            "frame_p": np.array([fr.half, 1.0 if fr.kind == "ORTHOGRAPHIC" else 0.0, self.n, g.radius]),
        }
        self.measure_depth_complexity()
        dc = self.depth_complexity
        # (+2: the count is sampled on another grid than the layers and may miss a thin fold)
        self.n_layers = min(dc + 2, MAX_LAYERS) if dc > 2 else 0

    def _raster_uniforms(self, mode: int) -> dict:
        g = self.geometry
        return dict(self.frame_uniforms, depth_range=g.depth_range, want_back=mode, peel_eps=1e-5 * g.radius)

    def run_light_maps(self):
        h = self.host
        for fb, back in ((self.fb_front, 0), (self.fb_back, 1)):
            h.clear(fb, depth=1.0)
            u = self._raster_uniforms(back)
            h.draw(
                fb,
                self.p_raster,
                self.m_glass,
                uniforms=u,
                textures={"tex_prev": self.t_dummy},
                depth_test=True,
            )
        # depth peeling: layer k is the nearest surface (any facing) behind layer k - 1
        self._make_layers(self.n_layers)
        prev = self.t_front
        for k in range(1, self.n_layers):
            fb = self.fb_layers[k - 1]
            h.clear(fb, depth=1.0)
            h.draw(
                fb,
                self.p_raster,
                self.m_glass,
                uniforms=self._raster_uniforms(3),
                textures={"tex_prev": prev},
                depth_test=True,
            )
            prev = self.t_layers[k - 1]

    def _make_layers(self, count: int):
        h, n = self.host, self.n
        if count > 1 and self.t_peel_n is None:
            self.t_peel_n = self._keep(h.texture(n, n))
        while len(self.t_layers) < count - 1:
            t = self._keep(h.texture(n, n))
            self.t_layers.append(t)
            self.fb_layers.append(self._keep(h.framebuffer([t, self.t_peel_n], depth=True)))

    def layers(self) -> np.ndarray:
        """(n_layers, n, n, 4) read-back of the peeled layers (position, face id + 1)."""
        out = [self.host.read(self.fb_front)]
        out += [self.host.read(fb) for fb in self.fb_layers[: max(self.n_layers - 1, 0)]]
        return np.stack(out)

    def measure_depth_complexity(self) -> int:
        """Draw every glass face from the light adding 1 per fragment into a ``max(rays, 256)^2`` target
        (no depth test, no culling), reduce by max over 8 x 8 blocks on the GPU and read that
        small image back: the most surfaces any grid ray crosses."""
        h = self.host
        h.clear(self.fb_count)
        h.draw(
            self.fb_count,
            self.p_raster,
            self.m_glass,
            uniforms=self._raster_uniforms(2),
            textures={"tex_prev": self.t_dummy},
            blend="additive",
        )
        h.clear(self.fb_red)
        h.draw(
            self.fb_red,
            self.p_red,
            self.q_red,
            uniforms={"block": REDUCE_BLOCK},
            textures={"tex_in": self.t_count},
        )
        self.depth_complexity = int(round(float(h.read(self.fb_red)[..., 0].max())))
        return self.depth_complexity

    def search_for(self, search: str = "auto") -> str:
        """'auto': 'layers' where the glass has more than two layers from the light, else 'march'."""
        if search == "auto":
            return "layers" if self.n_layers > 2 else "march"
        if search == "layers" and self.n_layers < 2:
            raise ValueError("search='layers' needs the peeled layers of a glass with depth complexity > 2")
        return search

    def run_rays(self, channel: int = 1, search: str = "auto", max_iter: int = 12, n_steps: int = 24):
        g = self.geometry
        search = self.search_for(search)
        if search == "layers":
            n_steps = LAYER_STEPS
        u = dict(
            self.frame_uniforms,
            rec_a=g.rec_a,
            rec_p0=g.rec_p0,
            rec_n=g.rec_n,
            channel=int(channel),
            face_row=FACE_ROW,
            max_iter=int(max_iter),
            n_steps=int(n_steps),
            search_mode={"march": 0, "classic": 1, "layers": 2}[search],
            n_layers=self.n_layers if search == "layers" else 0,
        )
        tex = {
            "tex_front": self.t_front,
            "tex_front_nrm": self.t_front_n,
            "tex_back": self.t_back,
            "tex_back_nrm": self.t_back_n,
            "tex_faces": self.t_faces,
            "tex_mat": self.t_mat,
        }
        for k in range(1, 8):
            tex[f"tex_l{k}"] = self.t_layers[k - 1] if k < self.n_layers else self.t_dummy
        self.host.clear(self.fb_rays)
        self.host.draw(self.fb_rays, self.p_rays, self.q_rays, uniforms=u, textures=tex)

    def run_deposit(self, mask=(1.0, 1.0, 1.0), clear: bool = True):
        h = self.host
        if clear:
            h.clear(self.fb_dep)
        col = np.asarray(self.light.color, float) * np.asarray(mask, float)
        h.draw(
            self.fb_dep,
            self.p_dep,
            self.m_dep,
            uniforms={
                "n_rays": self.n,
                "light": _v4(col),
                "samples_per_uv": float(self.k * self.size) ** 2,
                "point_below": self.point_below,
            },
            textures={
                "tex_hit": self.t_rays[0],
                "tex_carry": self.t_rays[1],
                "tex_exit": self.t_rays[2],
                "tex_em": self.t_em,
            },
            blend="additive",
        )

    def run_resolve(self):
        self.host.clear(self.fb_img)
        self.host.draw(
            self.fb_img,
            self.p_res,
            self.q_res,
            uniforms={"k_ss": self.k},
            textures={"tex_dep": self.t_dep, "tex_scale": self.t_scale},
        )

    def run(self, passes=((1, (1.0, 1.0, 1.0)),), search: str = "auto"):
        """All passes; ``passes``: (IOR channel, colour mask) per ray pass (three with dispersion)."""
        self.run_light_maps()
        for k, (ch, mask) in enumerate(passes):
            self.run_rays(ch, search=search)
            self.run_deposit(mask, clear=k == 0)
        self.run_resolve()

    @property
    def image_texture(self):
        return self.t_img

    def image(self) -> np.ndarray:
        return self.host.read(self.fb_img)[..., :3]

    def per_ray(self) -> dict:
        """The last ray pass's per-ray results (n*n rows, ray index j*n + i)."""
        n = self.n
        hit, carry, ext, dr = (self.host.read(self.fb_rays, s).reshape(n * n, 4) for s in range(4))
        return {
            "uv": hit[:, :2],
            "status": hit[:, 2].astype(np.int8),
            "patch_in": hit[:, 3].astype(np.int64) - 1,
            "carried": carry[:, :3],
            "iterations": carry[:, 3],
            "S": ext[:, :3],
            "patch_out": ext[:, 3].astype(np.int64) - 1,
            "D": dr[:, :3],
            "path": dr[:, 3],
        }


BOOKS = (
    "emitted",
    "received",
    "off_image",
    "missed_glass",
    "missed_receiver",
    "unresolved",
    "grazing",
    "fresnel",
    "absorbed",
)


def _frustum_flux(frame: cc.LightFrame, light, em_mono) -> float:
    """The light's flux into the ray grid's frustum (W, before colour), from the light model:
    I x the solid angle of the grid's rectangle (4 atan(h^2 / sqrt(1 + 2 h^2)) at unit distance)
    for a point light, S x the window's area for a sun; a spot's cone and blend are summed over
    the grid triangles (their exact solid angles x the corners' mean spot factor)."""
    h = frame.half
    if frame.kind == "ORTHOGRAPHIC":
        return float(light.strength) * (2.0 * h) ** 2
    if light.kind == "SPOT":
        return float(np.sum(em_mono))
    return light.intensity * 4.0 * np.arctan(h * h / np.sqrt(1.0 + 2.0 * h * h))


def _ray_weights(pr, o, d, sc: CausticScene, geom, channel: int):
    """Per resolved ray (status OK), what reaches the receiver per unit flux and what Fresnel and
    absorption took on the way, with the CPU's own optics on the path read back from the GPU:
    the entry point is where the grid ray meets the sphere of radius ``path`` about the exit
    point S (the nearer root), the inside direction runs from there to S, the normals follow
    from Snell (n ~ n1 d - n2 t). Rays with no inside path to reconstruct are flagged."""
    n = o.shape[0]
    w = np.zeros((n, 3))
    fres = np.zeros((n, 3))
    absb = np.zeros((n, 3))
    ok = pr["status"] == cc.OK
    recon = np.zeros(n, bool)
    gid = geom.patch_glass[np.clip(pr["patch_in"], 0, geom.patch_glass.size - 1)]
    models = np.array([cc.MODEL_CODES[g.model] for g in sc.glasses])[gid]
    ior = np.array([g.ior[channel] for g in sc.glasses])[gid]
    ka = np.array([g.absorption for g in sc.glasses])[gid]
    col = np.array([g.color for g in sc.glasses])[gid]
    S = pr["S"].astype(np.float64)
    D = pr["D"].astype(np.float64)
    D /= np.maximum(np.linalg.norm(D, axis=1, keepdims=True), 1e-300)
    L = pr["path"].astype(np.float64)
    fr = lambda c, eta: optics.fresnel_cos(c, eta)[0]  # noqa: E731  reflectance R

    def unit(v):
        return v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-300)

    mir = ok & (models == 2)
    w[mir] = col[mir]
    absb[mir] = 1 - col[mir]
    recon |= mir
    # SOLID: in, through, out
    q = S - o
    b = np.sum(q * d, axis=1)
    disc = b * b - np.sum(q * q, axis=1) + L * L
    sol = ok & (models == 0) & (L > 1e-7 * geom.radius) & (disc >= 0)
    if sol.any():
        t1 = b[sol] - np.sqrt(disc[sol])
        tin = unit(S[sol] - (o[sol] + t1[:, None] * d[sol]))
        nn = ior[sol]
        c1 = np.abs(np.sum(d[sol] * unit(d[sol] - nn[:, None] * tin), axis=1))
        c2 = np.abs(np.sum(tin * unit(nn[:, None] * tin - D[sol]), axis=1))
        r1, r2 = fr(c1, 1.0 / nn)[:, None], fr(c2, nn)[:, None]
        a = np.exp(-ka[sol] * L[sol, None])
        inside = (1 - r1) * col[sol]
        w[sol] = inside * a * (1 - r2)
        fres[sol] = r1 + inside * a * r2
        absb[sol] = (1 - r1) * (1 - col[sol]) + inside * (1 - a)
        recon[sol] = True
    # SHEET: one surface; entered from the side its faces' normals face (a water surface seen
    # from above), then absorbing down to the receiver
    sh = ok & (models == 1)
    if sh.any():
        mean_n = {}
        for k in np.unique(gid[sh]):
            p = sc.glasses[k].vertices[sc.glasses[k].faces]
            mean_n[k] = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]).sum(axis=0)
        enter = np.array([d[i] @ mean_n[gid[i]] < 0 for i in np.nonzero(sh)[0]])
        na = np.where(enter, 1.0, ior[sh])
        nb = np.where(enter, ior[sh], 1.0)
        c1 = np.abs(np.sum(d[sh] * unit(na[:, None] * d[sh] - nb[:, None] * D[sh]), axis=1))
        r1 = fr(c1, na / nb)[:, None]
        p0, nr = geom.rec_p0[:3], geom.rec_n[:3]
        tr = ((p0 - S[sh]) @ nr) / (D[sh] @ nr)
        a = np.where(enter[:, None], np.exp(-ka[sh] * tr[:, None]), 1.0)
        c = np.where(enter[:, None], col[sh], 1.0)
        w[sh] = (1 - r1) * c * a
        fres[sh] = np.broadcast_to(r1, w[sh].shape)
        absb[sh] = (1 - r1) * (1 - c) + (1 - r1) * c * (1 - a)
        recon[sh] = True
    return w, fres, absb, ok & ~recon


def _books(per_rays: list, emitted, sc: CausticScene, geom, plan, image):
    """Flux books (W, per channel), each counted where it happens, none derived from the others
    (TRANSPORT.md): ``emitted`` from the light model (:func:`_frustum_flux`); ``missed_glass``
    the grid triangles' parts whose corners miss the glass; ``missed_receiver`` and
    ``unresolved`` the triangles on the glass the passes drop (corners that miss the receiver;
    corners on different paths, TIR, lost inside); ``fresnel`` and ``absorbed`` what the CPU's
    own optics take along the kept triangles' read-back paths (:func:`_ray_weights`); ``grazing``
    the losses of kept triangles with a corner whose path cannot be reconstructed (taken from the
    GPU's carried flux); ``off_image`` the kept flux outside the unit UV square (exact clipping);
    ``received`` from the image (texel irradiance x texel area). emitted - the rest is then a
    check of the GPU's transport and deposit, not an identity."""
    n = int(round(np.sqrt(per_rays[0]["status"].size)))
    tris = cc._grid_triangles(n)
    s, t = cc._grid(geom.frame, n)
    o, d = geom.frame.rays(s, t)
    em_mono = np.concatenate([emitted[0].reshape(-1), emitted[1].reshape(-1)])
    lc = np.asarray(sc.light.color, float)
    books = {k: np.zeros(3) for k in BOOKS}
    books["emitted"] = _frustum_flux(geom.frame, sc.light, em_mono) * lc
    books["received"] = (image.astype(np.float64) * geom.texel_area[..., None]).sum(axis=(0, 1))
    n_dropped = 0
    for pr, (ch, mask) in zip(per_rays, plan, strict=True):
        st = pr["status"][tris]
        on = st != cc.MISS_GLASS
        share = on.sum(axis=1) / 3.0
        em = em_mono[:, None] * (lc * np.asarray(mask))[None]
        books["missed_glass"] += (em * (1 - share)[:, None]).sum(axis=0)
        eg = em * share[:, None]
        on_glass = on.any(axis=1)
        valid = (st == cc.OK).all(axis=1)
        for key in ("patch_in", "patch_out"):
            v = pr[key][tris]
            valid &= (v[:, 0] == v[:, 1]) & (v[:, 1] == v[:, 2])
        dropped = on_glass & ~valid
        miss_r = dropped & ((st == cc.MISS_RECEIVER) | ~on).all(axis=1)
        books["missed_receiver"] += eg[miss_r].sum(axis=0)
        books["unresolved"] += eg[dropped & ~miss_r].sum(axis=0)
        n_dropped = max(n_dropped, int((dropped & (pr["carried"][tris].sum(axis=(1, 2)) > 0)).sum()))
        w, fres, absb, graze = _ray_weights(pr, o, d, sc, geom, ch)
        kept = valid
        g = kept & graze[tris].any(axis=1)
        k = kept & ~g
        books["fresnel"] += (eg[k] * fres[tris[k]].mean(axis=1)).sum(axis=0)
        books["absorbed"] += (eg[k] * absb[tris[k]].mean(axis=1)).sum(axis=0)
        carried = pr["carried"].astype(np.float64)
        landed = np.zeros_like(eg)
        landed[k] = eg[k] * w[tris[k]].mean(axis=1)
        landed[g] = eg[g] * carried[tris[g]].mean(axis=1)
        books["grazing"] += (eg[g] * (1 - carried[tris[g]].mean(axis=1))).sum(axis=0)
        # what of the kept flux falls outside the texture (UV outside the unit square)
        uv = pr["uv"].astype(np.float64)[tris]
        out = kept & ((uv < 0) | (uv > 1)).any(axis=(1, 2))
        if out.any():
            inside = splat_exact(uv[out], landed[out], 1, 1).reshape(-1, 3).sum(axis=0)
            books["off_image"] += landed[out].sum(axis=0) - inside
    return books, n_dropped


def multi_crossing_note(depth: int, search: str = "march") -> str:
    """What a bake says when a grid ray crosses the glass more than twice and the GPU passes
    cannot follow every exit."""
    if search == "layers":
        how = (
            f"the GPU passes follow the refracted rays through {min(depth + 2, MAX_LAYERS)} "
            "depth-peeled layers but drop the ray triangles that straddle a total-internal-"
            "reflection, patch or silhouette boundary (the numpy bake clips them), and such a "
            "glass has many: measured 19% L1 on the Stanford bunny and 15% on a bumpy sphere at "
            "256^2 rays"
        )
    else:
        how = (
            "the GPU passes' single back map misses exits through other layers (38% L1 on the "
            "Stanford bunny at 256^2 rays)"
        )
    return (
        f"the glass is concave from the light (a ray crosses up to {depth} surfaces): {how}; "
        "bake with backend 'numpy' (exact) or 'auto'"
    )


def bake_caustics_gpu(
    scene: CausticScene,
    settings: BakeSettings | None,
    host: Host,
    search: str = "auto",
    fallback: bool = False,
) -> BakeResult:
    """The caustic bake on ``host`` (see the module docstring); numpy for unsupported scenes.

    ``fallback``: bake a scene the GPU passes cannot bake exactly (a glass whose light-view depth
    complexity is above 2) with numpy, with a note; without it the GPU image is returned with
    ``extra['note']`` and ``extra['warning']`` saying it may be wrong (``backend='auto'`` falls
    back, an explicit GPU backend warns)."""
    settings = settings or BakeSettings()
    t0 = time.perf_counter()
    if not scene.glasses:
        raise SceneError("No glass to bake.")
    sc = scene.localized()
    why = supported(sc)
    if why is not None:
        r = cc.bake_caustics(scene, settings)
        r.backend = "numpy"
        r.extra["note"] = f"GPU passes skipped ({why}); baked with numpy instead"
        return r
    timings = {}
    passes = CausticPasses(host, settings.rays, settings.size, settings.supersample)
    warning = None
    try:
        passes.set_scene(sc)
        depth = passes.depth_complexity
        search = passes.search_for(search)
        exact = depth <= 2 or (search == "layers" and depth <= MAX_LAYERS and LAYERS_TRUSTED)
        if not exact:
            if fallback:
                passes.release()
                r = cc.bake_caustics(scene, settings)
                r.backend = "numpy"
                r.extra["depth_complexity"] = depth
                r.extra["note"] = (
                    f"GPU passes skipped (the glass is concave from the light: a ray crosses up to "
                    f"{depth} surfaces, more than the GPU passes follow); baked with numpy instead"
                )
                return r
            warning = multi_crossing_note(depth, search)
        timings["prepare"] = time.perf_counter() - t0
        dispersive = settings.dispersion and any(g.dispersive for g in sc.glasses)
        plan = (
            [(0, (1.0, 0, 0)), (1, (0, 1.0, 0)), (2, (0, 0, 1.0))] if dispersive else [(1, (1.0, 1.0, 1.0))]
        )
        tt = time.perf_counter()
        per_rays = []
        passes.run_light_maps()
        for k, (ch, mask) in enumerate(plan):
            passes.run_rays(ch, search=search)
            passes.run_deposit(mask, clear=k == 0)
            if len(plan) > 1:
                per_rays.append(passes.per_ray())
        passes.run_resolve()
        image = passes.image()
        timings["passes_and_read"] = time.perf_counter() - tt
        if len(plan) == 1:
            per_rays.append(passes.per_ray())
        g = passes.geometry
        emitted = passes.emitted
    finally:
        passes.release()
    books, n_dropped = _books(per_rays, emitted, sc, g, plan, image)
    got = books["received"]
    dropped = books["missed_receiver"] + books["unresolved"] + books["off_image"]
    lost = books["fresnel"] + books["absorbed"] + books["grazing"]
    # flux_emitted is the flux toward the glass, as the numpy bake reports it today: the light
    # model's flux into the frustum less what missed the glass (both counted); the frustum's own
    # is books["emitted"]. received + dropped + lost = flux_emitted then holds only as far as
    # the passes conserve flux (measured: to 0.15% at the default 4x4 coverage samples).
    toward = books["emitted"] - books["missed_glass"]
    last = per_rays[-1]
    return BakeResult(
        image=np.ascontiguousarray(image, dtype=np.float32),
        flux_emitted=float(toward.mean()),
        flux_received=float(got.mean()),
        flux_dropped=float(dropped.mean()),
        seconds=time.perf_counter() - t0,
        rays=passes.n,
        size=passes.size,
        backend=host.name,
        flux_lost=float(lost.mean()),
        extra={
            "flux_rgb": {"emitted": toward, "received": got, "dropped": dropped, "lost": lost},
            "books": books,
            "triangles": 2 * (passes.n - 1) ** 2,
            "dropped_triangles": n_dropped,
            "texel_area": g.texel_area,
            "timings": timings,
            "light_frame": g.frame,
            "origin": sc.origin,
            "coverage": f"supersample {passes.k}x{passes.k}",
            "search": search,
            "per_ray": last,
            "note": "silhouette triangles dropped (not clipped as in the numpy bake)"
            + (f"; WARNING: {warning}" if warning else ""),
            "depth_complexity": depth,
            "layers": passes.n_layers if search == "layers" else 0,
            **({"warning": warning} if warning else {}),
        },
    )

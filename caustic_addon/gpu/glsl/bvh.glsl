/* Closest hit of a ray with the glass: a BVH (caustic_addon/gpu/bvh.py) traversed in the shader.
 *
 * Needs (declared by the program): samplers tex_faces (6 texels per face, FACE_ROW faces a row:
 * p0 + glass id, p1 + patch id, p2 + original face id, n0, n1, n2) and tex_nodes (4 texels per
 * node, NODE_ROW nodes a row: both children's boxes, see bvh.py), defines FACE_ROW, NODE_ROW.
 *
 * Triangles: Moller-Trumbore with the barycentric test widened by BVH_BARY_EPS (1e-5: measured,
 * 1e-6 let a sun ray through an edge of a UV sphere's thin pole triangles slip through), so that a ray
 * through an edge shared by two triangles hits at least one of them (float32 rounding would
 * otherwise let it slip through a closed mesh); the nearest t wins. Names start with bvh_.
 */

#define BVH_STACK 40
#define BVH_BARY_EPS 1e-5
#define BVH_MAX_VISITS 8192

vec4 bvh_face_texel(int f, int k)
{
  int r = f / FACE_ROW;
  return texelFetch(tex_faces, ivec2((f - r * FACE_ROW) * 6 + k, r), 0);
}

vec4 bvh_node_texel(int n, int k)
{
  int r = n / NODE_ROW;
  return texelFetch(tex_nodes, ivec2((n - r * NODE_ROW) * 4 + k, r), 0);
}

/* entry distance of the ray into box [lo, hi] clipped to [0, tmax], or 1e30 if it misses */
float bvh_box(vec3 lo, vec3 hi, vec3 o, vec3 inv_d, float tmax)
{
  vec3 t0 = (lo - o) * inv_d;
  vec3 t1 = (hi - o) * inv_d;
  vec3 tn = min(t0, t1);
  vec3 tf = max(t0, t1);
  float a = max(max(tn.x, tn.y), max(tn.z, 0.0));
  float b = min(min(tf.x, tf.y), min(tf.z, tmax));
  return a <= b ? a : 1e30;
}

/* ray o + t d against face f: t (unbounded) and barycentrics (w0, u, v); false when parallel */
bool bvh_triangle(int f, vec3 o, vec3 d, out float t, out vec3 bary)
{
  vec3 a = bvh_face_texel(f, 0).xyz;
  vec3 e1 = bvh_face_texel(f, 1).xyz - a;
  vec3 e2 = bvh_face_texel(f, 2).xyz - a;
  vec3 pv = cross(d, e2);
  float det = dot(e1, pv);
  vec3 tv = o - a;
  vec3 qv = cross(tv, e1);
  float inv = 1.0 / det;
  float u = dot(tv, pv) * inv;
  float v = dot(d, qv) * inv;
  t = dot(e2, qv) * inv;
  bary = vec3(1.0 - u - v, u, v);
  return det != 0.0 && !(isinf(t) || isnan(t));
}

/* nearest face hit by o + t d with t_lo < t < t_hi, not face ``exclude``: true and (t, face,
 * barycentrics) when there is one. ``visits`` counts the nodes read (for the benchmark).
 * ``root``: the tree's root node (the textures may hold a second tree after the glass's: the
 * receivers', its nodes and faces indexed absolutely). */
bool bvh_closest_from(int root, vec3 o, vec3 d, float t_lo, float t_hi, int exclude, out float t_hit, out int f_hit, out vec3 b_hit, inout int visits)
{
  vec3 inv_d;
  inv_d.x = abs(d.x) > 1e-30 ? 1.0 / d.x : (d.x < 0.0 ? -1e30 : 1e30);
  inv_d.y = abs(d.y) > 1e-30 ? 1.0 / d.y : (d.y < 0.0 ? -1e30 : 1e30);
  inv_d.z = abs(d.z) > 1e-30 ? 1.0 / d.z : (d.z < 0.0 ? -1e30 : 1e30);
  int stack_n[BVH_STACK];
  float stack_t[BVH_STACK];
  int sp = 0;
  int node = root;
  t_hit = t_hi;
  f_hit = -1;
  b_hit = vec3(0.0);
  for (int it = 0; it < BVH_MAX_VISITS; it++) {
    visits++;
    vec4 a0 = bvh_node_texel(node, 0), a1 = bvh_node_texel(node, 1);
    vec4 c0 = bvh_node_texel(node, 2), c1 = bvh_node_texel(node, 3);
    // an empty child (ref -1, count 0: the second child of a one-leaf tree's root) is never
    // entered (its inverted box would pass the slab test: min/max swap its bounds)
    float ta = (a0.w < 0.0 && a1.w <= 0.0) ? 1e30 : bvh_box(a0.xyz, a1.xyz, o, inv_d, t_hit);
    float tc = (c0.w < 0.0 && c1.w <= 0.0) ? 1e30 : bvh_box(c0.xyz, c1.xyz, o, inv_d, t_hit);
    // leaves: test their faces now
    for (int side = 0; side < 2; side++) {
      vec4 lo = side == 0 ? a0 : c0;
      vec4 hi = side == 0 ? a1 : c1;
      float tb = side == 0 ? ta : tc;
      if (hi.w > 0.0 && tb < 1e29) {
        int first = int(lo.w);
        int cnt = int(hi.w);
        for (int k = 0; k < cnt; k++) {
          int f = first + k;
          float t;
          vec3 b;
          if (f != exclude && bvh_triangle(f, o, d, t, b) && t > t_lo && t < t_hit
              && min(b.x, min(b.y, b.z)) >= -BVH_BARY_EPS) {
            t_hit = t;
            f_hit = f;
            b_hit = b;
          }
        }
        if (side == 0) {
          ta = 1e30;
        } else {
          tc = 1e30;
        }
      }
    }
    bool ha = ta < 1e29 && ta <= t_hit;
    bool hc = tc < 1e29 && tc <= t_hit;
    if (ha && hc) {
      bool a_first = ta <= tc;
      stack_n[sp] = int(a_first ? c0.w : a0.w);
      stack_t[sp] = a_first ? tc : ta;
      sp = min(sp + 1, BVH_STACK - 1);
      node = int(a_first ? a0.w : c0.w);
    } else if (ha) {
      node = int(a0.w);
    } else if (hc) {
      node = int(c0.w);
    } else {
      // pop the nearest pending node still in front of the best hit
      bool found = false;
      while (sp > 0 && !found) {
        sp--;
        if (stack_t[sp] <= t_hit) {
          node = stack_n[sp];
          found = true;
        }
      }
      if (!found) {
        break;
      }
    }
  }
  if (f_hit >= 0) {
    // clamp the barycentrics into the triangle (the widened test may accept a hair outside)
    vec3 b = max(b_hit, vec3(0.0));
    b_hit = b / (b.x + b.y + b.z);
  }
  return f_hit >= 0;
}

/* the tree whose root is node 0 (the glass) */
bool bvh_closest(vec3 o, vec3 d, float t_lo, float t_hi, int exclude, out float t_hit, out int f_hit, out vec3 b_hit, inout int visits)
{
  return bvh_closest_from(0, o, d, t_lo, t_hi, exclude, t_hit, f_hit, b_hit, visits);
}

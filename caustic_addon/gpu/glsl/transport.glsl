/* The light transport of docs/TRANSPORT.md for one ray, in GLSL: the twin of caustic_addon/core/
 * transport.py (trace), with the same fates, event codes and books. Every surface a ray meets,
 * a medium stack, TIR followed, mirrors, sheets, Beer-Lambert per segment, colour per entry, the
 * event cap; receivers of any shape, several at once (exact hits on their own BVH).
 *
 * Needs bvh.glsl and optics.glsl, and (declared by the program) samplers tex_mat (per glass
 * object g: texel (g, 0) = IOR R, G, B and model (0 SOLID, 1 SHEET, 2 MIRROR), (g, 1) = Ka,
 * (g, 2) = colour). The receivers are a second tree in the BVH textures, root ``rroot`` (-1:
 * none); a receiver face's texels are p0 + receiver index, p1 + UV island, p2 + its face index in
 * the receiver set, then the UVs of its three corners (xy). A planar receiver with an affine UV
 * chart extends past its outline for a path's last segment that meets nothing else (as in
 * core/transport.py): the plane through plane_p with normal plane_n, UV = (plane_uv * vec4(p -
 * plane_p, 1)).xy, when ``use_plane``. Names start with tp_.
 *
 * Events are coded patch * 8 + kind as in core/transport.py and stored in TP_EV_FLOATS = 6
 * floats: two per float ((c0 + 1) + 4096 (c1 + 1)) when ``pack2`` (every code below 4095), else
 * one (Blender's framebuffers take six targets: the record has no room for more).
 * The path signature is also folded into a 32-bit FNV-1a hash (events, then the fate) that the
 * GPU deposit compares (a collision between neighbouring different paths: 2^-32).
 */

#define TP_MEDIA 8
#define TP_EV_FLOATS 6

/* fates, event kinds: caustic_addon/core/transport.py */
#define TP_LANDED 0
#define TP_MISSED_GLASS 1
#define TP_DIRECT 2
#define TP_MISSED_RECEIVER 3
#define TP_CAP 4
#define TP_GRAZING 5
#define TP_ENTER 0
#define TP_LEAVE 1
#define TP_PASS 2
#define TP_TIR 3
#define TP_MIRROR 4
#define TP_MIRROR_BACK 5

struct TPResult {
  int fate;
  int events;
  uint key;
  float ev[TP_EV_FLOATS];
  vec2 uv;        /* landing UV (fate LANDED) */
  int rface;      /* the receiver face landed on (-1: on the extended plane, or not landed) */
  vec3 weight;    /* what lands (LANDED), else what was still travelling where the path ended */
  vec3 fresnel;   /* reflected shares lost on the way */
  vec3 absorbed;  /* Beer-Lambert */
  vec3 colour;    /* the colour of glass entered and of mirrors */
  vec3 exit_o;    /* the last glass event's point (the ray's origin before any) */
  vec3 exit_d;    /* the direction leaving it */
  int visits;     /* BVH nodes read (cost) */
};

uint tp_mix(uint h, uint v)
{
  return (h ^ v) * 16777619u;
}

float tp_ior(int g, int ch)
{
  if (g < 0) {
    return 1.0;
  }
  vec4 m = texelFetch(tex_mat, ivec2(g, 0), 0);
  return ch == 0 ? m.x : (ch == 1 ? m.y : m.z);
}

/* the next segment's start: the hit point moved off the surface, to the side the ray leaves to,
 * by TP_ULPS float32 ulps of its largest coordinate and at least ``floor_off`` (rounding of the
 * hit point must not put it on the wrong side, where a grazing ray would meet the same surface
 * again) */
#define TP_ULPS 8.0
vec3 tp_offset(vec3 p, vec3 ng, vec3 d, float floor_off)
{
  float m = max(max(abs(p.x), abs(p.y)), abs(p.z));
  float off = max(TP_ULPS * 1.1920929e-7 * m, floor_off);
  return p + (dot(d, ng) > 0.0 ? off : -off) * ng;
}

void tp_event(inout TPResult r, int code, bool pack2)
{
  int k = r.events - 1;  // already counted
  if (pack2) {
    int j = k / 2;
    if (j < TP_EV_FLOATS) {
      r.ev[j] += float(code + 1) * ((k - 2 * j) == 0 ? 1.0 : 4096.0);
    }
  } else if (k < TP_EV_FLOATS) {
    r.ev[k] = float(code + 1);
  }
  r.key = tp_mix(r.key, uint(code));
}

void tp_end(inout TPResult r, int fate)
{
  r.fate = fate;
  r.key = tp_mix(r.key, uint(fate) + 0xFFFFFF00u);
}

/* Trace ray (o, d) for IOR channel ``ch``: ``off`` the least start offset after each event,
 * ``contact`` how far behind a glass hit a receiver hit still wins (a glass standing on it),
 * ``max_events`` the cap; the receivers' tree at ``rroot``, the extended plane where
 * ``use_plane`` (see above). (Parameter names differ from every uniform's: Blender's host defines
 * uniforms as macros.) */
TPResult tp_trace(vec3 o, vec3 d, int ch, float off, float contact, int max_events, bool pack2, int rroot, bool use_plane, vec3 plane_p, vec3 plane_n, mat4 plane_uv)
{
  TPResult r;
  r.fate = TP_MISSED_GLASS;
  r.events = 0;
  r.key = 2166136261u;
  for (int k = 0; k < TP_EV_FLOATS; k++) {
    r.ev[k] = 0.0;
  }
  r.uv = vec2(0.0);
  r.rface = -1;
  r.weight = vec3(1.0);
  r.fresnel = vec3(0.0);
  r.absorbed = vec3(0.0);
  r.colour = vec3(0.0);
  r.exit_o = o;
  r.exit_d = d;
  r.visits = 0;
  int media[TP_MEDIA];
  for (int k = 0; k < TP_MEDIA; k++) {
    media[k] = -1;
  }
  int depth = 0;
  int exclude = -1;
  float t_start = 0.0;
  for (int step = 0; step <= max_events + 1; step++) {
    float t;
    int f;
    vec3 b;
    bool hit = bvh_closest(o, d, t_start, 1e30, exclude, t, f, b, r.visits);
    // the receivers: the nearest face up to a hair behind the glass hit (a glass standing on one)
    float t_r = 0.0;
    int f_r = -1;
    vec3 b_r = vec3(0.0);
    bool rec = rroot >= 0
               && bvh_closest_from(rroot, o, d, step == 0 ? 0.0 : t_start, hit ? t + contact : 1e30, -1, t_r, f_r, b_r, r.visits);
    int top = depth > 0 ? media[depth - 1] : -1;
    int top_model = top >= 0 ? int(texelFetch(tex_mat, ivec2(top, 0), 0).w + 0.5) : 3;
    // nothing hit: a path's last segment may still land on the plane past the receiver's outline
    float t_p = 0.0;
    vec2 uv_p = vec2(0.0);
    bool extended = false;
    if (!hit && !rec && use_plane && r.events > 0 && top_model != 0) {
      t_p = dot(plane_p - o, plane_n) / dot(d, plane_n);
      extended = t_p > 0.0 && !(isinf(t_p) || isnan(t_p));
      if (extended) {
        uv_p = (plane_uv * vec4(o + t_p * d - plane_p, 1.0)).xy;
        extended = abs(uv_p.x) < 1e6 && abs(uv_p.y) < 1e6;
      }
    }
    if (rec) {
      t_p = t_r;
      uv_p = b_r.x * bvh_face_texel(f_r, 3).xy + b_r.y * bvh_face_texel(f_r, 4).xy + b_r.z * bvh_face_texel(f_r, 5).xy;
    }
    bool lands = rec || extended;
    // Beer-Lambert over the segment in the current medium
    // (the book from Ka and the length, the weight through optics.glsl: each where it happens,
    // so that the books of a bake add up only when both are right)
    if (top >= 0 && (lands || hit)) {
      vec3 ka = texelFetch(tex_mat, ivec2(top, 1), 0).xyz;
      float len = lands ? t_p : t;
      r.absorbed += r.weight * (1.0 - exp(-ka * len));
      r.weight *= op_beer_lambert(ka, len);
    }
    if (lands) {
      if (r.events == 0) {
        tp_end(r, TP_DIRECT);
        return r;
      }
      r.uv = uv_p;
      if (rec) {
        r.rface = int(bvh_face_texel(f_r, 2).w + 0.5);
        int k = int(bvh_face_texel(f_r, 0).w + 0.5);
        if (k > 0) {
          r.key = tp_mix(r.key, uint(k) + 0xFFFF0000u);  // the receiver (the first: as before)
        }
      }
      tp_end(r, TP_LANDED);
      return r;
    }
    if (!hit) {
      tp_end(r, r.events == 0 ? TP_MISSED_GLASS : (top_model == 0 ? TP_GRAZING : TP_MISSED_RECEIVER));
      return r;
    }
    if (r.events >= max_events) {
      tp_end(r, TP_CAP);
      return r;
    }
    r.events++;
    // the surface event at face f
    vec4 a0 = bvh_face_texel(f, 0), a1 = bvh_face_texel(f, 1), a2 = bvh_face_texel(f, 2);
    int g = int(a0.w);
    int patch_id = int(a1.w);
    vec3 ng = normalize(cross(a1.xyz - a0.xyz, a2.xyz - a0.xyz));
    vec3 ns = b.x * bvh_face_texel(f, 3).xyz + b.y * bvh_face_texel(f, 4).xyz + b.z * bvh_face_texel(f, 5).xyz;
    float ln = length(ns);
    ns = ln > 0.0 ? ns / ln : ng;
    vec3 n = sign(dot(d, ns)) == sign(dot(d, ng)) ? ns : ng;
    vec4 m0 = texelFetch(tex_mat, ivec2(g, 0), 0);
    vec3 color = texelFetch(tex_mat, ivec2(g, 2), 0).xyz;
    int model = int(m0.w + 0.5);
    // the hit point from the face's corners (o + t d rounds like o: far from a distant light)
    vec3 p = b.x * a0.xyz + b.y * a1.xyz + b.z * a2.xyz;
    exclude = f;
    t_start = off;
    int kind;
    if (model == 2) {
      // which side was hit is part of the path: a band lit inside and out sends light two ways
      kind = dot(d, ng) > 0.0 ? TP_MIRROR_BACK : TP_MIRROR;
      d = op_reflect(d, n);
      r.colour += r.weight * (1.0 - color);
      r.weight *= color;
    } else {
      bool entering = dot(d, ng) < 0.0;
      float n1 = tp_ior(top, ch);
      // the stack after this surface
      int new_media[TP_MEDIA];
      for (int k = 0; k < TP_MEDIA; k++) {
        new_media[k] = media[k];
      }
      int new_depth = depth;
      if (entering) {
        if (new_depth < TP_MEDIA) {
          new_media[new_depth] = g;
          new_depth++;
        }
      } else {
        int at = -1;
        for (int k = 0; k < TP_MEDIA; k++) {
          if (k < depth && media[k] == g) {
            at = k;  // the most recent entry of g
          }
        }
        if (at < 0) {
          n1 = tp_ior(g, ch);  // leaving what the stack does not hold: from g into the current medium
        } else {
          for (int k = 0; k < TP_MEDIA - 1; k++) {
            if (k >= at) {
              new_media[k] = new_media[k + 1];
            }
          }
          new_media[TP_MEDIA - 1] = -1;
          new_depth--;
        }
      }
      float n2 = tp_ior(new_depth > 0 ? new_media[new_depth - 1] : -1, ch);
      kind = entering ? TP_ENTER : TP_LEAVE;
      bool tir = false;
      if (n1 == n2) {
        kind = TP_PASS;
      } else {
        float eta = n1 / n2;
        vec3 dt = op_refract(d, n, eta, tir);
        if (tir) {
          kind = TP_TIR;  // reflected (dt holds the reflection); the stack is unchanged
        } else {
          vec2 RT = op_fresnel_dielectric(d, n, eta);
          r.fresnel += r.weight * RT.x;  // the reflected share R is lost; T travels on
          r.weight *= RT.y;
        }
        d = dt;
      }
      if (!tir) {
        if (entering) {
          r.colour += r.weight * (1.0 - color);
          r.weight *= color;
        }
        for (int k = 0; k < TP_MEDIA; k++) {
          media[k] = new_media[k];
        }
        depth = new_depth;
      }
    }
    tp_event(r, patch_id * 8 + kind, pack2);
    r.exit_o = p;
    r.exit_d = d;
    o = tp_offset(p, ng, d, off);
  }
  tp_end(r, TP_CAP);
  return r;
}

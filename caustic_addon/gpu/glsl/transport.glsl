/* The light transport of TRANSPORT.md for one ray, in GLSL: every surface it meets, a medium
 * stack, TIR followed, mirrors, sheets, Beer-Lambert per segment, colour per entry, a cap.
 *
 * Needs bvh.glsl and optics.glsl, and (declared by the program) sampler tex_mat (per glass
 * object g: texel (g, 0) = IOR R, G, B and model (0 SOLID, 1 SHEET, 2 MIRROR), (g, 1) = Ka,
 * (g, 2) = colour), and the receiver plane as arguments. Names start with tp_.
 *
 * The path signature is a 32-bit FNV-1a hash of (smooth patch, event) per glass event, then the
 * fate: neighbouring rays with equal keys took the same sequence of surfaces, patches and TIR
 * events (a collision between two different neighbouring paths has probability 2^-32).
 */

#define TP_MEDIA 8

/* fates (caustic_addon.gpu.transport: the same numbers) */
#define TP_LANDED 0
#define TP_MISSED_GLASS 1
#define TP_MISSED_RECEIVER 4
#define TP_CAP 6

/* events in the signature */
#define TP_EV_ENTER 1u
#define TP_EV_LEAVE 2u
#define TP_EV_TIR 3u
#define TP_EV_PASS 4u
#define TP_EV_MIRROR 5u

struct TPResult {
  int fate;
  int events;
  uint key;
  vec2 uv;        /* landing UV (fate LANDED) */
  vec3 weight;    /* what lands (LANDED), else what was still travelling where the path ended */
  vec3 fresnel;   /* reflected shares lost on the way */
  vec3 absorbed;  /* absorbed on the way (Beer-Lambert, and the colour of glass entered or mirrors) */
  vec3 S;         /* start of the last segment (the last glass event's point) */
  vec3 D;         /* its direction */
  float t_r;      /* distance along it to the receiver (LANDED) */
  int visits;     /* BVH nodes read (cost) */
};

uint tp_mix(uint h, uint v)
{
  return (h ^ v) * 16777619u;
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

float tp_ior(int g, int channel)
{
  if (g < 0) {
    return 1.0;
  }
  vec4 m = texelFetch(tex_mat, ivec2(g, 0), 0);
  return channel == 0 ? m.x : (channel == 1 ? m.y : m.z);
}

/* Trace ray (o, d) for IOR channel ``ch``: ``off`` is the least start offset after each event,
 * ``max_events`` the most glass events a path may have (the cap); the receiver is the plane
 * through plane_p with normal plane_n, UV = (plane_uv * vec4(p - plane_p, 1)).xy. (Parameter
 * names differ from every uniform's: Blender's host defines uniforms as macros.) */
TPResult tp_trace(vec3 o, vec3 d, int ch, float off, int max_events, vec3 plane_p, vec3 plane_n, mat4 plane_uv)
{
  TPResult r;
  r.fate = TP_MISSED_GLASS;
  r.events = 0;
  r.key = 2166136261u;
  r.uv = vec2(0.0);
  r.weight = vec3(1.0);
  r.fresnel = vec3(0.0);
  r.absorbed = vec3(0.0);
  r.S = o;
  r.D = d;
  r.t_r = 0.0;
  r.visits = 0;
  int media[TP_MEDIA];
  for (int k = 0; k < TP_MEDIA; k++) {
    media[k] = -1;
  }
  int depth = 0;
  int exclude = -1;
  float t_start = 0.0;
  for (int step = 0; step <= max_events; step++) {
    float t;
    int f;
    vec3 b;
    bool hit = bvh_closest(o, d, t_start, 1e30, exclude, t, f, b, r.visits);
    float den = dot(d, plane_n);
    float t_r = dot(plane_p - o, plane_n) / den;
    bool rec = t_r > 0.0 && !(isinf(t_r) || isnan(t_r)) && (!hit || t_r < t);
    // Beer-Lambert over the segment in the current medium
    float seg = rec ? t_r : t;
    if (depth > 0 && (rec || hit)) {
      vec3 att = op_beer_lambert(texelFetch(tex_mat, ivec2(media[depth - 1], 1), 0).xyz, seg);
      r.absorbed += r.weight * (1.0 - att);
      r.weight *= att;
    }
    if (rec) {
      if (r.events == 0) {
        r.fate = TP_MISSED_GLASS;  // direct light: not part of the caustic
        r.weight = vec3(0.0);
        r.key = tp_mix(r.key, 0xFFFFFFFFu);
        return r;
      }
      vec3 p = o + t_r * d;
      vec2 uv = (plane_uv * vec4(p - plane_p, 1.0)).xy;
      r.S = o;
      r.D = d;
      r.t_r = t_r;
      if (abs(uv.x) < 1e6 && abs(uv.y) < 1e6) {
        r.fate = TP_LANDED;
        r.uv = uv;
      } else {
        r.fate = TP_MISSED_RECEIVER;
      }
      r.key = tp_mix(r.key, uint(r.fate) + 0xFFFFFF00u);
      return r;
    }
    if (!hit) {
      r.fate = r.events > 0 ? TP_MISSED_RECEIVER : TP_MISSED_GLASS;
      if (r.events == 0) {
        r.weight = vec3(0.0);
      }
      r.S = o;
      r.D = d;
      r.key = tp_mix(r.key, uint(r.fate) + 0xFFFFFF00u);
      return r;
    }
    if (r.events >= max_events) {
      r.fate = TP_CAP;
      r.S = o;
      r.D = d;
      r.key = tp_mix(r.key, uint(TP_CAP) + 0xFFFFFF00u);
      return r;
    }
    r.events++;
    // the surface event at face f
    vec4 a0 = bvh_face_texel(f, 0), a1 = bvh_face_texel(f, 1), a2 = bvh_face_texel(f, 2);
    int g = int(a0.w);
    uint patch_id = uint(a1.w);
    vec3 ng = normalize(cross(a1.xyz - a0.xyz, a2.xyz - a0.xyz));
    vec3 ns = b.x * bvh_face_texel(f, 3).xyz + b.y * bvh_face_texel(f, 4).xyz + b.z * bvh_face_texel(f, 5).xyz;
    float ln = length(ns);
    ns = ln > 0.0 ? ns / ln : ng;
    vec3 n = sign(dot(d, ns)) == sign(dot(d, ng)) ? ns : ng;
    vec4 m0 = texelFetch(tex_mat, ivec2(g, 0), 0);
    vec3 color = texelFetch(tex_mat, ivec2(g, 2), 0).xyz;
    int model = int(m0.w + 0.5);
    // the hit point from the face's corners (o + t d rounds like o: far from a distant light)
    o = b.x * a0.xyz + b.y * a1.xyz + b.z * a2.xyz;
    exclude = f;
    t_start = off;
    if (model == 2) {
      d = op_reflect(d, n);
      o = tp_offset(o, ng, d, off);
      r.absorbed += r.weight * (1.0 - color);
      r.weight *= color;
      r.key = tp_mix(r.key, patch_id * 8u + TP_EV_MIRROR);
      continue;
    }
    bool entering = dot(d, ng) < 0.0;
    int top = depth > 0 ? media[depth - 1] : -1;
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
    uint ev = entering ? TP_EV_ENTER : TP_EV_LEAVE;
    if (n1 == n2) {
      ev = TP_EV_PASS;
    } else {
      float eta = n1 / n2;
      bool tir;
      vec3 dt = op_refract(d, n, eta, tir);
      if (tir) {
        d = dt;  // the reflection
        o = tp_offset(o, ng, d, off);
        r.key = tp_mix(r.key, patch_id * 8u + TP_EV_TIR);
        continue;  // the stack is unchanged
      }
      float T = op_fresnel_dielectric(d, n, eta).y;
      r.fresnel += r.weight * (1.0 - T);
      r.weight *= T;
      d = dt;
    }
    o = tp_offset(o, ng, d, off);
    if (entering) {
      r.absorbed += r.weight * (1.0 - color);
      r.weight *= color;
    }
    for (int k = 0; k < TP_MEDIA; k++) {
      media[k] = new_media[k];
    }
    depth = new_depth;
    r.key = tp_mix(r.key, patch_id * 8u + ev);
  }
  r.fate = TP_CAP;
  r.S = o;
  r.D = d;
  r.key = tp_mix(r.key, uint(TP_CAP) + 0xFFFFFF00u);
  return r;
}

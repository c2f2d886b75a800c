/* Ray space of the paper in GLSL: the same functions, in the same order of operations, with the
 * same case codes as caustic_addon/core/rayspace.py (the numpy reference every result is tested
 * against, tests/test_gpu_glsl.py).
 *
 * Plain GLSL 330 functions: no #version, no in/out/uniform declarations, so that both hosts (the
 * Blender gpu module and moderngl) prepend this file to their own stage sources. Names start
 * with rs_ / RS_ so they do not collide with a host's own library.
 *
 * Conventions: a 2PP frame is given by its three rows (x, y, z), each a unit world vector, so
 * that frame coordinates of a world vector p are (dot(x, p), dot(y, p), dot(z, p)); a ray is
 * vec4(sigma, tau, u, v); coefficients are vec3(A, B, C).
 */

/* RootKind codes of caustic_addon.core.rayspace.RootKind. */
const int RS_TWO_ROOTS = 0;
const int RS_DOUBLE_ROOT = 1;
const int RS_PARABOLIC = 2;
const int RS_FLAT = 3;
const int RS_COMPLEX = 4;
const int RS_DEGENERATE = 5;

float rs_inf() { return uintBitsToFloat(0x7F800000u); }
float rs_nan() { return uintBitsToFloat(0x7FC00000u); }
bool rs_isfinite(float x) { return !(isinf(x) || isnan(x)); }

/* default_tolerance(float32): 64 ulps of 1. */
float rs_default_tolerance() { return 64.0 * 1.1920928955078125e-07; }

/* Duff et al. 2017 branch-free orthonormal basis with z = d / |d|; zero d gives the +z frame. */
void rs_frame_from_direction(vec3 d, out vec3 fx, out vec3 fy, out vec3 fz)
{
  float n = sqrt(d.x * d.x + d.y * d.y + d.z * d.z);
  vec3 z = (n > 0.0) ? d / n : vec3(0.0, 0.0, 1.0);
  float sgn = (z.z >= 0.0) ? 1.0 : -1.0;
  float a = -1.0 / (sgn + z.z);
  float b = z.x * z.y * a;
  fx = vec3(1.0 + sgn * z.x * z.x * a, sgn * b, -sgn * z.x);
  fy = vec3(b, sgn + z.y * z.y * a, -z.y);
  fz = z;
}

/* The frame as a matrix R with R * p = frame coordinates of p (rows x, y, z). */
mat3 rs_frame_matrix(vec3 d)
{
  vec3 fx, fy, fz;
  rs_frame_from_direction(d, fx, fy, fz);
  return transpose(mat3(fx, fy, fz));
}

/* World point p in the frame (fx, fy, fz) placed at origin. */
vec3 rs_to_frame(vec3 fx, vec3 fy, vec3 fz, vec3 origin, vec3 p)
{
  vec3 q = p - origin;
  return vec3(dot(fx, q), dot(fy, q), dot(fz, q));
}

/* Ray coordinates [sigma, tau, u, v] of the ray (ro, rd) in the frame; a ray parallel to the uv
 * plane gives inf/nan entries, as in numpy. */
vec4 rs_ray_coordinates(vec3 fx, vec3 fy, vec3 fz, vec3 origin, vec3 ro, vec3 rd)
{
  vec3 p = rs_to_frame(fx, fy, fz, origin, ro);
  vec3 q = vec3(dot(fx, rd), dot(fy, rd), dot(fz, rd));
  float sigma = q.x / q.z;
  float tau = q.y / q.z;
  return vec4(sigma, tau, p.x - p.z * sigma, p.y - p.z * tau);
}

/* A, B, C of eq. 7: doubled signed area of the triangle (r0, r1, r2) on z = lambda. */
vec3 rs_triplet_coefficients(vec4 r0, vec4 r1, vec4 r2)
{
  vec4 dx = r1 - r0;
  vec4 dy = r2 - r0;
  float a = dx.x * dy.y - dy.x * dx.y;
  float b = dx.x * dy.w - dy.x * dx.w - dx.y * dy.z + dy.y * dx.z;
  float c = dx.z * dy.w - dy.z * dx.w;
  return vec3(a, b, c);
}

/* A, B, C of three world rays in the frame perpendicular to the normalised sum of their
 * directions, placed at the centroid of their origins. */
vec3 rs_triplet_coefficients_from_rays(vec3 o0, vec3 o1, vec3 o2, vec3 d0, vec3 d1, vec3 d2)
{
  const float tiny = 1.1754943508222875e-38;
  vec3 n0 = d0 / max(sqrt(dot(d0, d0)), tiny);
  vec3 n1 = d1 / max(sqrt(dot(d1, d1)), tiny);
  vec3 n2 = d2 / max(sqrt(dot(d2, d2)), tiny);
  vec3 fx, fy, fz;
  rs_frame_from_direction(n0 + n1 + n2, fx, fy, fz);
  vec3 origin = (o0 + o1 + o2) / 3.0;
  return rs_triplet_coefficients(rs_ray_coordinates(fx, fy, fz, origin, o0, d0),
                                 rs_ray_coordinates(fx, fy, fz, origin, o1, d1),
                                 rs_ray_coordinates(fx, fy, fz, origin, o2, d2));
}

float rs_area_at_depth(vec3 abc, float lam) { return (abc.x * lam + abc.y) * lam + abc.z; }

/* The case of one triplet (rayspace._kinds): scale free with L = sqrt(|C|). */
int rs_root_kind(vec3 abc, float delta, float tol)
{
  float a = abc.x, b = abc.y, c = abc.z;
  float absc = abs(c);
  bool finite = rs_isfinite(a) && rs_isfinite(b) && rs_isfinite(c);
  if (!(absc > 0.0) || !finite) {
    return RS_DEGENERATE;
  }
  float alpha = abs(a);
  float beta = abs(b) / sqrt(absc);
  if (beta <= tol && alpha <= tol * tol) {
    return RS_FLAT;
  }
  if (alpha <= tol * beta) {
    return RS_PARABOLIC;
  }
  if (abs(delta) <= tol * (b * b + abs(4.0 * a * c))) {
    return RS_DOUBLE_ROOT;
  }
  if (delta < 0.0) {
    return RS_COMPLEX;
  }
  return RS_TWO_ROOTS;
}

/* q = -(B + sign(B) sqrt(Delta)) / 2 of the stable quadratic, Delta taken as 0 at a double
 * root. */
float rs_stable_q(vec3 abc, float delta, int kind)
{
  float d = (kind == RS_DOUBLE_ROOT) ? 0.0 : delta;
  float sgn = (abc.y >= 0.0) ? 1.0 : -1.0;
  return -0.5 * (abc.y + sgn * sqrt(max(d, 0.0)));
}

/* Caustic depths (lam1 <= lam2) and the case, as core.rayspace.stable_roots:
 * PARABOLIC (-C/B, +inf), FLAT (+inf, +inf), COMPLEX (real part twice), DEGENERATE (nan, nan). */
vec2 rs_stable_roots(vec3 abc, float tol, out int kind)
{
  float a = abc.x, b = abc.y, c = abc.z;
  float delta = b * b - 4.0 * a * c;
  kind = rs_root_kind(abc, delta, tol);
  if (kind == RS_DEGENERATE) {
    return vec2(rs_nan());
  }
  if (kind == RS_FLAT) {
    return vec2(rs_inf());
  }
  if (kind == RS_PARABOLIC) {
    return vec2(-c / b, rs_inf());
  }
  if (kind == RS_COMPLEX) {
    return vec2(-b / (2.0 * a));
  }
  float q = rs_stable_q(abc, delta, kind);
  float l1 = q / a;
  float l2 = c / q;
  return vec2(min(l1, l2), max(l1, l2));
}

/* Mean and Gaussian curvature of normal-ray triplets (eq. 13): vec3(H, K, valid); H = K = 0
 * where C is zero or a coefficient is not finite (valid = 0). */
vec3 rs_curvature_from_coefficients(vec3 abc)
{
  float a = abc.x, b = abc.y, c = abc.z;
  bool valid = rs_isfinite(a) && rs_isfinite(b) && rs_isfinite(c) && (c != 0.0);
  if (!valid) {
    return vec3(0.0);
  }
  return vec3(b / (2.0 * c), a / c, 1.0);
}

/* Principal curvatures k1 <= k2 (eq. 11) without the roots' infinities, and the case, as
 * core.rayspace.principal_curvatures. */
vec2 rs_principal_curvatures(vec3 abc, float tol, out int kind)
{
  float a = abc.x, b = abc.y, c = abc.z;
  float delta = b * b - 4.0 * a * c;
  kind = rs_root_kind(abc, delta, tol);
  if (kind == RS_DEGENERATE || kind == RS_FLAT) {
    return vec2(0.0);
  }
  if (kind == RS_COMPLEX) {
    float h = b / (2.0 * c);
    return vec2(h);
  }
  float q = rs_stable_q(abc, delta, kind);
  float ka = (q != 0.0) ? -a / q : 0.0;
  float kb = -q / c;
  if (kind == RS_PARABOLIC) {
    ka = 0.0;
  }
  return vec2(min(ka, kb), max(ka, kb));
}

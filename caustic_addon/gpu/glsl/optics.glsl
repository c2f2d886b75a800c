/* Geometric optics of a dielectric interface in GLSL: caustic_addon/core/optics.py, the same
 * formulas in the same order of operations (tests/test_gpu_caustics.py compares them).
 *
 * Conventions: d is the unit travel direction of the incoming ray, n a unit normal (either
 * side: it is flipped to face the ray), eta = n1 / n2. Nothing returns NaN: total internal
 * reflection (TIR) is a flag and the direction returned there is the mirror reflection.
 * Names start with op_ so they do not collide with a host's own library.
 */

/* d - 2 (d . n) n */
vec3 op_reflect(vec3 d, vec3 n)
{
  return d - 2.0 * dot(d, n) * n;
}

/* Snell in vector form: t = eta d + (eta cos_i - cos_t) n; TIR where 1 - eta^2 sin^2 < 0. */
vec3 op_refract(vec3 d, vec3 n, float eta, out bool tir)
{
  float cos_i = -dot(d, n);
  if (cos_i < 0.0) {
    n = -n;
  }
  cos_i = abs(cos_i);
  float k = (1.0 - eta * eta) + eta * eta * (cos_i * cos_i);
  tir = k < 0.0;
  float cos_t = sqrt(max(k, 0.0));
  vec3 t = eta * d + (eta * cos_i - cos_t) * n;
  vec3 r = d + 2.0 * cos_i * n;
  vec3 o = tir ? r : t;
  return o / length(o);
}

/* Unpolarised Fresnel reflectance from |cos_i|: vec2(R, T) with T = 1 - R (R = 1 under TIR). */
vec2 op_fresnel_cos(float cos_i, float eta)
{
  cos_i = min(abs(cos_i), 1.0);
  float cos2_t = (1.0 - eta * eta) + eta * eta * (cos_i * cos_i);
  if (cos2_t <= 0.0) {
    return vec2(1.0, 0.0);
  }
  float cos_t = sqrt(max(cos2_t, 0.0));
  float den_s = eta * cos_i + cos_t;
  float den_p = eta * cos_t + cos_i;
  float rs = den_s > 0.0 ? (eta * cos_i - cos_t) / den_s : 1.0;
  float rp = den_p > 0.0 ? (eta * cos_t - cos_i) / den_p : 1.0;
  float r = min(0.5 * (rs * rs + rp * rp), 1.0);
  return vec2(r, 1.0 - r);
}

vec2 op_fresnel_dielectric(vec3 d, vec3 n, float eta)
{
  return op_fresnel_cos(dot(d, n), eta);
}

/* exp(-Ka d) per channel */
vec3 op_beer_lambert(vec3 ka, float dist)
{
  return exp(-ka * dist);
}

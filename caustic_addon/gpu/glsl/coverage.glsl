/* Exact coverage of a texel by a triangle: the deposit of caustic_addon/core/raster.py's
 * splat_exact, one texel per fragment. Names start with cov_.
 *
 * A ray triangle carries its flux uniformly over its landing area (either winding: folds flip
 * triangles). The vertex stage draws the triangle's bounding box rounded out to whole texels (six
 * vertices, two triangles), so that every texel it touches gets one fragment; the fragment clips
 * the triangle to its texel square (Sutherland-Hodgman) and deposits flux x overlap / area. As in
 * splat_exact, a triangle inside one texel, or degenerate, puts all its flux in one texel (its
 * centroid's). Degenerate is an area below COV_DEGENERATE = 1e-6 of the squared extent (splat_exact
 * says 1e-10, below what float32 corners resolve: a sliver's float32 area is rounding noise).
 */

#define COV_DEGENERATE 1e-6

/* vertex k (0..5) of the deposit quad of triangle (p0, p1, p2) in texel units on a size^2 grid;
 * returns false when the triangle deposits nothing (outside the grid). Sets the flat data the
 * fragment needs: tri = (p0 - org, p1 - org), tri2 = (p2 - org, org), mode = 0 clip, 1 whole. */
bool cov_quad(vec2 p0, vec2 p1, vec2 p2, int k, float size, out vec4 pos, out vec4 tri, out vec4 tri2, out float mode)
{
  vec2 lo = min(p0, min(p1, p2));
  vec2 hi = max(p0, max(p1, p2));
  vec2 e1 = (p1 - lo) - (p0 - lo), e2 = (p2 - lo) - (p0 - lo);
  float area = 0.5 * (e1.x * e2.y - e1.y * e2.x);
  float ext = max(hi.x - lo.x, hi.y - lo.y);
  vec2 flo = floor(lo), fhi = floor(hi);
  bool inside_grid = lo.x >= 0.0 && lo.y >= 0.0 && hi.x < size && hi.y < size;
  bool one = inside_grid && flo == fhi;
  bool degen = !one && !(abs(area) > COV_DEGENERATE * ext * ext);
  vec2 a, b;
  if (one || degen) {
    vec2 c = floor((p0 + p1 + p2) / 3.0);
    a = c;
    b = c + 1.0;
    mode = 1.0;
  } else {
    a = max(flo, vec2(0.0));
    b = min(fhi + 1.0, vec2(size));
    mode = 0.0;
  }
  tri = vec4(p0 - a, p1 - a);
  tri2 = vec4(p2 - a, a);
  pos = vec4(0.0, 0.0, 0.0, 1.0);
  if (!(b.x > a.x && b.y > a.y) || !(a.x >= 0.0 && a.y >= 0.0 && b.x <= size && b.y <= size)) {
    pos = vec4(-2.0, -2.0, 0.0, 1.0);
    return false;
  }
  vec2 q = k == 0 ? a : (k == 1 ? vec2(b.x, a.y) : (k == 2 ? b : (k == 3 ? a : (k == 4 ? b : vec2(a.x, b.y)))));
  pos.xy = q / size * 2.0 - 1.0;
  return true;
}

/* area of the triangle (q0, q1, q2) inside the square [x0, x0 + 1] x [y0, y0 + 1] */
float cov_clip_area(vec2 q0, vec2 q1, vec2 q2, vec2 sq)
{
  vec2 poly[10];
  vec2 tmp[10];
  poly[0] = q0 - sq;
  poly[1] = q1 - sq;
  poly[2] = q2 - sq;
  int n = 3;
  for (int side = 0; side < 4; side++) {
    int axis = side / 2;
    float s = (side == 0 || side == 2) ? 1.0 : -1.0;  // keep s * x >= s * edge
    float edge = (side == 0 || side == 2) ? 0.0 : 1.0;
    int m = 0;
    for (int i = 0; i < 10; i++) {
      if (i >= n) {
        break;
      }
      vec2 p = poly[i];
      vec2 q = poly[i + 1 < n ? i + 1 : 0];
      float dp = s * ((axis == 0 ? p.x : p.y) - edge);
      float dq = s * ((axis == 0 ? q.x : q.y) - edge);
      if (dp >= 0.0) {
        tmp[m] = p;
        m++;
      }
      if ((dp >= 0.0) != (dq >= 0.0)) {
        tmp[m] = p + (q - p) * (dp / (dp - dq));
        m++;
      }
    }
    n = m;
    for (int i = 0; i < 10; i++) {
      poly[i] = tmp[i];
    }
    if (n == 0) {
      return 0.0;
    }
  }
  float a = 0.0;
  for (int i = 0; i < 10; i++) {
    if (i >= n) {
      break;
    }
    vec2 p = poly[i];
    vec2 q = poly[i + 1 < n ? i + 1 : 0];
    a += p.x * q.y - p.y * q.x;
  }
  return 0.5 * abs(a);
}

/* the fragment's share of the triangle's flux at texel ``texel`` (integer coordinates) */
float cov_share(vec4 tri, vec4 tri2, float mode, vec2 texel)
{
  if (mode > 0.5) {
    return 1.0;
  }
  vec2 p0 = tri.xy, p1 = tri.zw, p2 = tri2.xy;
  vec2 e1 = p1 - p0, e2 = p2 - p0;
  float area = 0.5 * abs(e1.x * e2.y - e1.y * e2.x);
  return cov_clip_area(p0, p1, p2, texel - tri2.zw) / area;
}

/* Polygons for the footprint splat (gpu_shaders/footprint_*.glsl; CPU twin: core/footprints.py).
 * A polygon is up to MAXV vec2 corners; clip_poly keeps the part where dot(nrm, v - a) + k >= 0
 * (Sutherland-Hodgman; the crossing divides by a difference of strictly opposite signs). */
int clip_poly(inout vec2 poly[MAXV], int n, vec2 a, vec2 nrm, float k)
{
  vec2 kept[MAXV];
  int m = 0;
  for (int i = 0; i < n; i++) {
    vec2 s = poly[i];
    vec2 e = poly[(i + 1) % n];
    float vs = dot(nrm, s - a) + k;
    float ve = dot(nrm, e - a) + k;
    if (vs >= 0.0 && m < MAXV) kept[m++] = s;
    if ((vs >= 0.0) != (ve >= 0.0) && m < MAXV) kept[m++] = s + (vs / (vs - ve)) * (e - s);
  }
  for (int i = 0; i < m; i++) poly[i] = kept[i];
  return m;
}

/* Signed area (counter-clockwise > 0), corners taken relative to the first. */
float poly_area(vec2 poly[MAXV], int n)
{
  float a = 0.0;
  for (int i = 1; i + 1 < n; i++) a += cross2(poly[i] - poly[0], poly[i + 1] - poly[0]);
  return 0.5 * a;
}

/* Keep the inner side of the triangle's three edges (orient: sign of its texel area). */
int clip_to_triangle(inout vec2 poly[MAXV], int n, vec2 c0, vec2 c1, vec2 c2, float orient)
{
  n = clip_poly(poly, n, c0, orient * vec2(c0.y - c1.y, c1.x - c0.x), 0.0);
  n = clip_poly(poly, n, c1, orient * vec2(c1.y - c2.y, c2.x - c1.x), 0.0);
  return clip_poly(poly, n, c2, orient * vec2(c2.y - c0.y, c0.x - c2.x), 0.0);
}

/* Area centroid of a polygon (its corners' mean where its area is 0). */
vec2 poly_centroid(vec2 poly[MAXV], int n)
{
  vec2 m = vec2(0.0), mean = vec2(0.0);
  float a = 0.0;
  for (int i = 1; i + 1 < n; i++) {
    float c = cross2(poly[i] - poly[0], poly[i + 1] - poly[0]);
    a += c;
    m += c * (poly[i] + poly[i + 1] - 2.0 * poly[0]);
  }
  for (int i = 0; i < n; i++) mean += poly[i];
  return a != 0.0 ? poly[0] + m / (3.0 * a) : mean / float(max(n, 1));
}

/* PHYSICS.md's smooth-shading weight at texel point x of the triangle (texel corners c0..c2,
 * corner normals n0..n2): max(0, normalize(sum b_i n_i) . toward) / facet, toward = -d (unit),
 * facet = n_f . toward > 0 (core/footprints.py smooth_shading_weight). */
float smooth_weight(vec2 x, vec2 c0, vec2 c1, vec2 c2, vec3 n0, vec3 n1, vec3 n2, vec3 toward, float facet)
{
  vec2 e1 = c1 - c0, e2 = c2 - c0, r = x - c0;
  float det = cross2(e1, e2);
  if (det == 0.0 || !(facet > 0.0)) return 1.0;
  float b1 = cross2(r, e2) / det, b2 = cross2(e1, r) / det;
  vec3 ns = (1.0 - b1 - b2) * n0 + b1 * n1 + b2 * n2;
  float len = length(ns);
  float cs = len > 1e-12 ? dot(ns, toward) / len : facet;
  return max(cs, 0.0) / facet;
}

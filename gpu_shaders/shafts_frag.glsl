/* Light shafts (core/medium.py, shaft_radiance): the radiance one beam single-scatters towards
 * the camera along the pixel's view ray. Drawn on the back faces of the beam's convex proxy
 * (shafts_vert.glsl), with no depth test: each pixel whose ray crosses the proxy is shaded
 * once per beam. The ray x(s) = o + s v (o the eye; for an orthographic camera, view_dir.xyz is
 * its direction (else 0) and o the fragment's point moved onto the eye's plane) ends at the receiver the
 * G-buffer holds (s_max), else at FAR; it starts at the near clipping plane (as a camera ray
 * does in Cycles; nearer beams are clipped away anyway), s still counted from the eye.
 * REACH (underwater shadows): corner i's light is blocked below z_first_i (its ray's first hit
 * on any object; a point in the water lies on none), so H is times sum_i w_i [z >= z_first_i - bias]
 * (bias = eye.w) and the ray is also cut where it crosses those heights (one share per piece). Uniforms packed into 128 bytes: eye.w = the REACH bias (m), view_dir.w = anisotropy g,
 * scatter = (sigma_s * light colour, surface_z), extinction = (sigma_t, list offset).
 * The pieces of [0, s_max] inside the beam are exact for its linear cross-section: the three
 * edge functions along the ray are quadratics in s, their roots (with the beam's top plane and
 * its drawn span z_lo..z_hi) cut the ray into pieces wholly inside or outside (midpoint test).
 * Each inside piece is integrated with GAUSS_NODES-point (2 or 4) Gauss-Legendre on the exact integrand
 *   sigma_s p(cos) E_perp exp(-sigma_t (L_b + s_w)),  E_perp = H / |d_z|, L_b = (z_surf - z) / |d_z|,
 * s_w = max(0, s - entry) the ray's path below the water's mean plane z = surface_z.
 * Output: RGB radiance (W m^-2 sr^-1, times the light colour), added. */

#define FAR 1.0e30
#define PI 3.14159265358979

float hg(float c, float g)
{
  float denom = max(1.0 + g * g - 2.0 * g * clamp(c, -1.0, 1.0), 1e-12);
  return (1.0 - g * g) / (4.0 * PI * denom * sqrt(denom));
}

/* The real roots of c0 + c1 s + c2 s^2 (stable form; c2 = 0: the linear root in r2); FAR+ none. */
void roots(float c0, float c1, float c2, out float r1, out float r2)
{
  r1 = 2.0 * FAR;
  r2 = 2.0 * FAR;
  float disc = c1 * c1 - 4.0 * c2 * c0;
  if (disc < 0.0) return;
  float q = -0.5 * (c1 + (c1 >= 0.0 ? sqrt(disc) : -sqrt(disc)));
  if (c2 != 0.0) r1 = q / c2;
  if (q != 0.0) r2 = c0 / q;
}

vec3 edges_at(vec2 a0, vec2 a1, vec2 a2, vec2 b0, vec2 b1, vec2 b2, float s)
{
  vec2 r0 = a0 + s * b0, r1 = a1 + s * b1, r2 = a2 + s * b2;
  return vec3(cross2(r1, r2), cross2(r2, r0), cross2(r0, r1));
}

void main()
{
  ivec2 px = ivec2(gl_FragCoord.xy);
  bool ortho = dot(view_dir.xyz, view_dir.xyz) > 0.5;
  vec3 v = ortho ? view_dir.xyz : normalize(v_pos - eye.xyz);
  vec3 o = ortho ? v_pos - v * dot(v_pos - eye.xyz, v) : eye.xyz;
  float anisotropy = view_dir.w, surface_z = scatter.w;
  vec4 p = texelFetch(gbuf_pos, px, 0);
  float s_max = (p.w > 0.5) ? dot(p.xyz - o, v) : FAR;

  Beam b = beam_from_texels(v_t0, v_t1, v_t2, v_t3, v_t4);
#ifdef REACH
  beam_reach_from_texels(b, v_t4, v_t5, v_t6);
  vec3 blocked = b.z_first - vec3(eye.w);
#endif
  /* z_lo <= z <= z_hi, and below the plane of the water triangle */
  float lo = 0.0, hi = s_max;
  if (v.z != 0.0) {
    float c_lo = (v_span.x - o.z) / v.z, c_hi = (v_span.y - o.z) / v.z;
    lo = max(lo, min(c_lo, c_hi));
    hi = min(hi, max(c_lo, c_hi));
  } else if (o.z < v_span.x || o.z > v_span.y) {
    discard;
  }
  vec3 p0 = vec3(b.o0 + b.pz.x * b.s0, b.pz.x);
  vec3 p1 = vec3(b.o1 + b.pz.y * b.s1, b.pz.y);
  vec3 p2 = vec3(b.o2 + b.pz.z * b.s2, b.pz.z);
  vec3 n = cross(p1 - p0, p2 - p0);
  n *= (n.z < 0.0) ? -1.0 : 1.0;
  float alpha = dot(n, o - p0), beta = dot(n, v);
  if (beta > 0.0) hi = min(hi, -alpha / beta);
  else if (beta < 0.0) lo = max(lo, -alpha / beta);
  else if (alpha > 0.0) discard;
  /* in front of the near plane: (row 2 + row 3 of VP) . (x, 1) >= 0 */
  vec4 near_plane = vec4(VP[0][2] + VP[0][3], VP[1][2] + VP[1][3], VP[2][2] + VP[2][3], VP[3][2] + VP[3][3]);
  float a_near = dot(near_plane, vec4(o, 1.0)), b_near = dot(near_plane.xyz, v);
  if (b_near > 0.0) lo = max(lo, -a_near / b_near);
  else if (b_near < 0.0) hi = min(hi, -a_near / b_near);
  else if (a_near < 0.0) discard;
  if (!(hi > lo)) discard;
#ifdef COUNT_ONLY  /* benchmarks: the cost of the fragments and their interval alone */
  out_acc = vec4(1.0);
  return;
#endif

  vec2 a0 = b.o0 + b.s0 * o.z - o.xy, a1 = b.o1 + b.s1 * o.z - o.xy, a2 = b.o2 + b.s2 * o.z - o.xy;
  vec2 b0 = b.s0 * v.z - v.xy, b1 = b.s1 * v.z - v.xy, b2 = b.s2 * v.z - v.xy;
#ifdef REACH
#  define CUTS 11
#else
#  define CUTS 8
#endif
  float t[CUTS];
  t[0] = lo;
  roots(cross2(a1, a2), cross2(a1, b2) + cross2(b1, a2), cross2(b1, b2), t[1], t[2]);
  roots(cross2(a2, a0), cross2(a2, b0) + cross2(b2, a0), cross2(b2, b0), t[3], t[4]);
  roots(cross2(a0, a1), cross2(a0, b1) + cross2(b0, a1), cross2(b0, b1), t[5], t[6]);
#ifdef REACH
  for (int i = 0; i < 3; i++) t[7 + i] = (v.z != 0.0) ? (blocked[i] - o.z) / v.z : lo;
#endif
  t[CUTS - 1] = hi;
  for (int k = 1; k < CUTS - 1; k++) t[k] = (t[k] > lo && t[k] < hi) ? t[k] : lo;
  /* t[0] = lo and t[CUTS-1] = hi bound the rest: sort t[1 .. CUTS-2] with an optimal sorting
   * network (constant indices; 12 or 25 compare-exchanges, checked on every 0-1 input) */
#define CE(i, j) { float lo_ = min(t[i], t[j]); t[j] = max(t[i], t[j]); t[i] = lo_; }
#ifdef REACH
  CE(1, 4) CE(2, 8) CE(3, 6) CE(5, 9) CE(1, 8) CE(3, 5) CE(4, 9) CE(6, 7) CE(1, 3) CE(2, 4) CE(5, 6) CE(8, 9) CE(2, 5) CE(4, 7) CE(6, 8) CE(1, 2) CE(3, 5) CE(4, 6) CE(7, 9) CE(3, 4) CE(5, 6) CE(7, 8) CE(2, 3) CE(4, 5) CE(6, 7)
#else
  CE(1, 6) CE(2, 4) CE(3, 5) CE(2, 3) CE(4, 5) CE(1, 4) CE(3, 6) CE(1, 2) CE(3, 4) CE(5, 6) CE(2, 3) CE(4, 5)
#endif
#undef CE

#if GAUSS_NODES == 2
  const float xg[2] = float[2](-0.5773502691896257, 0.5773502691896257);
  const float wg[2] = float[2](1.0, 1.0);
#else
  const float xg[4] = float[4](-0.8611363115940526, -0.3399810435848563, 0.3399810435848563, 0.8611363115940526);
  const float wg[4] = float[4](0.3478548451374538, 0.6521451548625461, 0.6521451548625461, 0.3478548451374538);
#endif
  vec3 u0 = normalize(vec3(b.s0, 1.0)), u1 = normalize(vec3(b.s1, 1.0)), u2 = normalize(vec3(b.s2, 1.0));  /* -d_i */
  float entry = (o.z <= surface_z) ? 0.0 : ((v.z < 0.0) ? (o.z - surface_z) / -v.z : FAR);
  vec3 sum = vec3(0.0);
  for (int k = 0; k < CUTS - 1; k++) {
    if (!(t[k + 1] > t[k])) continue;
    float mid = 0.5 * (t[k] + t[k + 1]), half_len = 0.5 * (t[k + 1] - t[k]);
    vec3 e = edges_at(a0, a1, a2, b0, b1, b2, mid);
    if (!(all(greaterThan(e, vec3(0.0))) || all(lessThan(e, vec3(0.0))))) continue;
    for (int j = 0; j < GAUSS_NODES; j++) {
      float s = mid + half_len * xg[j];
      vec3 ej = edges_at(a0, a1, a2, b0, b1, b2, s);
      float area2 = ej.x + ej.y + ej.z;
      if (area2 == 0.0) continue;
      vec3 w = ej / area2;
      float z = o.z + s * v.z;
      float h = b.power / max(0.5 * abs(area2), b.area_floor);
#ifdef REACH
      h *= dot(w, vec3(greaterThanEqual(vec3(z), blocked)));
#endif
      vec3 u = normalize(w.x * u0 + w.y * u1 + w.z * u2);
      float dz = max(u.z, 1e-6);
      float path = max(dot(w, b.pz) - z, 0.0) / dz + max(s - entry, 0.0);
      float phase = hg(dot(u, v), anisotropy);  /* cos = d.(-v) = (-d).v */
      sum += (wg[j] * half_len * h / dz * phase) * scatter.xyz * exp(-extinction.xyz * path);
    }
  }
  out_acc = vec4(sum, 0.0);
}

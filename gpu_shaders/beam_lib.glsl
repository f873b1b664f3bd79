/* Beam data and the exact per-beam test, shared by the beam passes.
 * Needs: sampler2D beams (RGBA32F, BEAM_TEXELS texels per beam, BEAM_TEX_WIDTH wide).
 * Water-local coordinates (m). Per beam, with q_i(z) = o_i + z * s_i the cross-section
 * corners at height z and d_i = -(s_i, 1) / |(s_i, 1)| the refracted directions:
 *   t0 = (o0.xy, o1.xy)   t1 = (o2.xy, s0.xy)   t2 = (s1.xy, s2.xy)
 *   t3 = (p0.z, p1.z, p2.z, a_floor)       a_floor: least cross-section area, m^2
 *   t4 = (power W, edge flags, z_top, z_bot)   flags bit k: edge k runs from lower to higher vertex id
 */
void fetch_beam(int b, out vec4 t0, out vec4 t1, out vec4 t2, out vec4 t3, out vec4 t4)
{
  int i = b * BEAM_TEXELS;
  ivec2 c = ivec2(i % BEAM_TEX_WIDTH, i / BEAM_TEX_WIDTH);
  t0 = texelFetch(beams, c, 0);
  t1 = texelFetch(beams, c + ivec2(1, 0), 0);
  t2 = texelFetch(beams, c + ivec2(2, 0), 0);
  t3 = texelFetch(beams, c + ivec2(3, 0), 0);
  t4 = texelFetch(beams, c + ivec2(4, 0), 0);
}

float cross2(vec2 a, vec2 b) { return a.x * b.y - a.y * b.x; }

/* Edge function of edge (a, b), evaluated from its lower-id end so that a shared edge
 * gives exactly opposite values in both beams; 'on' tells a tie (point on the edge). */
float edge_fn(vec2 ra, vec2 rb, bool forward, out bool on, out float sgn)
{
  float c = forward ? cross2(ra, rb) : cross2(rb, ra);
  on = (c == 0.0);
  sgn = forward ? 1.0 : -1.0;
  return sgn * c;
}

/* Adds the beam to the light-vector sum of receiver point x:
 *   acc += (H (-d)/|d.z| , H),  H = power / max(|a(z)|, a_floor)   (per unit light colour).
 * Returns false when x is not inside the beam or above its water triangle. */
bool beam_accum(vec4 t0, vec4 t1, vec4 t2, vec4 t3, vec4 t4, vec3 x, inout vec4 acc)
{
  float z = x.z;
  if (z > t4.z || z < t4.w) return false;   /* outside the beam's clamped height span */
  vec2 r0 = t0.xy + z * t1.zw - x.xy;       /* q_i(z) - x */
  vec2 r1 = t0.zw + z * t2.xy - x.xy;
  vec2 r2 = t1.xy + z * t2.zw - x.xy;
  int flags = int(t4.y + 0.5);
  bool on0, on1, on2;
  float g0, g1, g2;
  float w0 = edge_fn(r1, r2, (flags & 1) != 0, on0, g0);
  float w1 = edge_fn(r2, r0, (flags & 2) != 0, on1, g1);
  float w2 = edge_fn(r0, r1, (flags & 4) != 0, on2, g2);
  float area2 = w0 + w1 + w2;
  if (area2 == 0.0) return false;
  float o = sign(area2);
  bool inside = (o * w0 > 0.0 || (on0 && o * g0 > 0.0))
             && (o * w1 > 0.0 || (on1 && o * g1 > 0.0))
             && (o * w2 > 0.0 || (on2 && o * g2 > 0.0));
  if (!inside) return false;
  vec3 b = vec3(w0, w1, w2) / area2;
  if (z > dot(b, t3.xyz)) return false;     /* above the water triangle */
  vec3 d = normalize(b.x * normalize(vec3(t1.zw, 1.0)) + b.y * normalize(vec3(t2.xy, 1.0))
                     + b.z * normalize(vec3(t2.zw, 1.0)));   /* this is -d */
  float h = t4.x / max(0.5 * abs(area2), t3.w);
  acc += vec4(d * (h / max(abs(d.z), 1e-6)), h);
  return true;
}

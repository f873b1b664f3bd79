/* One instance per (beam, receiver triangle) pair, drawn as a quad over the texels its
 * footprint may cover (UV space). The footprint is built here (core/footprints.py):
 * clip the beam's barycentric triangle to the rays meeting the plane's front
 * (n.(s, 1) >= MIN_FACING) below the water (n.p >= c), map the corners along their rays
 * (o + z s, z) to the plane at z* = (c - n.(o, 0)) / n.(s, 1), then to texels.
 * Beam texels: beam_lib.glsl. Triangle texels (TRI_TEXELS each, TRI_TEX_WIDTH wide):
 *   r0 = (n, c)   r1 = (row 0 of plane->texel, x0)   r2 = (row 1, y0)
 *   r3 = (corner 0, corner 1) texels   r4 = (corner 2, orient, n2.z)
 *   r5 = (n0, n1.x)   r6 = (n1.yz, n2.xy)   (corner shading normals)
 * Pair texels (LIST_WIDTH wide): (beam, triangle) as r + INT_BASE g each; the beam's g also
 * holds INT_BASE * code, code = k + 16 (n - 1): sub-beam k of the n x n split of its beta
 * triangle (core/footprints.py sub_triangles; n = 1: the whole beam).
 * Smooth-shaded triangles (corner normals differ): the fragments weigh each piece by the
 * smooth-shading weight at its centroid (footprint_lib.glsl smooth_weight), with the light's
 * direction toward = normalize(s, 1) at the kept beta polygon's centroid.
 * REACH (underwater shadows on receiver 'receiver'): the kept flux times the pair's uniform lit
 * share, core/footprints.py lit_factor: w_k = sum_i b_i(beta_k) [z_k >= h_i - reach_bias] at the
 * kept polygon's corners (z_k where their rays meet the plane), averaged over its fan triangles
 * by area; exactly 1 where nothing is blocked.
 * ABSORB (an absorbing medium, issue 23): each kept corner's refracted path in the water,
 * L = (z_top(beta) - z)·|(s(beta), 1)| (z_top the corners' water heights interpolated, as the point
 * kernel's surface height), is fitted by an affine L(x) = g.x + c0 over the footprint's corners in
 * texel coordinates (least squares: exact where L is affine, e.g. parallel rays; a line's fit for
 * a collapsed segment, the mean for a point): v_abs = (g, c0, 0). */
void fetch_triangle(int r, out vec4 r0, out vec4 r1, out vec4 r2, out vec4 r3, out vec4 r4, out vec4 r5,
                    out vec4 r6)
{
  int i = r * TRI_TEXELS;
  ivec2 c = ivec2(i % TRI_TEX_WIDTH, i / TRI_TEX_WIDTH);
  r0 = texelFetch(tris, c, 0);
  r1 = texelFetch(tris, c + ivec2(1, 0), 0);
  r2 = texelFetch(tris, c + ivec2(2, 0), 0);
  r3 = texelFetch(tris, c + ivec2(3, 0), 0);
  r4 = texelFetch(tris, c + ivec2(4, 0), 0);
  r5 = texelFetch(tris, c + ivec2(5, 0), 0);
  r6 = texelFetch(tris, c + ivec2(6, 0), 0);
}

/* Corners of sub-triangle k of the n x n split of the beta triangle, in sub_triangles' order. */
void sub_triangle(int n, int k, inout vec2 beta[MAXV])
{
  int m = 0;
  float h = 1.0 / float(n);
  for (int i = 0; i < MAX_SPLIT; i++) {
    for (int j = 0; j < MAX_SPLIT; j++) {
      if (i >= n || j >= n - i) continue;
      if (m == k) {
        beta[0] = vec2(i, j) * h; beta[1] = vec2(i + 1, j) * h; beta[2] = vec2(i, j + 1) * h;
      }
      m++;
      if (j < n - i - 1) {
        if (m == k) {
          beta[0] = vec2(i + 1, j) * h; beta[1] = vec2(i + 1, j + 1) * h; beta[2] = vec2(i, j + 1) * h;
        }
        m++;
      }
    }
  }
}

bool half_open_inside(vec2 x, vec2 a, vec2 b, float orient)
{
  bool forward = a.x < b.x || (a.x == b.x && a.y < b.y);
  vec2 u = forward ? a : b;
  vec2 v = forward ? b : a;
  float side = forward ? orient : -orient;
  float value = cross2(v - u, x - u);
  return side * value > 0.0 || (value == 0.0 && side > 0.0);
}

void emit_nothing()
{
  gl_Position = vec4(2.0, 2.0, 0.0, 1.0);  /* all four corners on one point off screen */
  v_fp0 = vec4(0.0); v_fp1 = vec4(0.0); v_fp2 = vec4(0.0); v_tri0 = vec4(0.0); v_tri1 = vec4(0.0);
  v_seg0 = vec4(0.0); v_seg1 = vec4(0.0);
  v_n0 = vec4(0.0); v_n1 = vec4(0.0); v_n2 = vec4(0.0); v_dir = vec4(0.0); v_abs = vec4(0.0);
}

/* v_abs of the footprint corners fp (texel coordinates) and their paths len: the least-squares
 * affine L(x) = g.x + c0; along u only when the corners are collinear (collapsed: segment, point). */
vec4 path_fit(vec2 fp[MAXV], float len[MAXV], int nb, bool collinear, vec2 u)
{
  vec2 m = vec2(0.0);
  float lm = 0.0;
  for (int i = 0; i < nb; i++) { m += fp[i]; lm += len[i]; }
  m /= float(nb);
  lm /= float(nb);
  mat2 a = mat2(0.0);
  vec2 r = vec2(0.0);
  float tt = 0.0, tl = 0.0;
  for (int i = 0; i < nb; i++) {
    vec2 d = fp[i] - m;
    a += outerProduct(d, d);
    r += d * (len[i] - lm);
    float t = dot(d, u);
    tt += t * t;
    tl += t * (len[i] - lm);
  }
  vec2 g = vec2(0.0);
  float det = determinant(a);
  if (!collinear && abs(det) > 1e-12 * max(a[0][0] * a[1][1], 1e-30)) g = inverse(a) * r;
  else if (tt > 0.0) g = u * (tl / tt);
  return vec4(g, lm - dot(g, m), 0.0);
}

void main()
{
  int p = gl_InstanceID;
  vec4 pr = texelFetch(pairs, ivec2(p % LIST_WIDTH, p / LIST_WIDTH), 0);
  int hi_b = int(pr.y);
  int code = hi_b / INT_BASE;
  int b = int(pr.x) + INT_BASE * (hi_b - code * INT_BASE);
  int r = int(pr.z) + INT_BASE * int(pr.w);
  vec4 t0, t1, t2, t3, t4, r0, r1, r2, r3, r4, r5, r6;
  fetch_beam_texels(b, t0, t1, t2, t3, t4);
  fetch_triangle(r, r0, r1, r2, r3, r4, r5, r6);
  vec2 o0 = t0.xy, o1 = t0.zw, o2 = t1.xy, s0 = t1.zw, s1 = t2.xy, s2 = t2.zw;
  vec3 n = r0.xyz;
  float c = r0.w;
  vec3 rise = vec3(dot(n.xy, s0), dot(n.xy, s1), dot(n.xy, s2)) + n.z;
  vec3 above = vec3(dot(n, vec3(o0 + t3.x * s0, t3.x)), dot(n, vec3(o1 + t3.y * s1, t3.y)),
                    dot(n, vec3(o2 + t3.z * s2, t3.z))) - c;

  vec2 beta[MAXV];
  beta[0] = vec2(0.0, 0.0); beta[1] = vec2(1.0, 0.0); beta[2] = vec2(0.0, 1.0);
  if (code > 0) sub_triangle(code / 16 + 1, code - 16 * (code / 16), beta);
  int nb = clip_poly(beta, 3, vec2(0.0), vec2(rise.y - rise.x, rise.z - rise.x), rise.x - MIN_FACING);
  nb = clip_poly(beta, nb, vec2(0.0), vec2(above.y - above.x, above.z - above.x), above.x);
  float power = t4.x * 2.0 * poly_area(beta, nb);  /* the kept share of the beam's flux */
  if (nb < 3 || !(power > 0.0)) { emit_nothing(); return; }
  vec3 n0 = r5.xyz, n1 = vec3(r5.w, r6.xy), n2 = vec3(r6.zw, r4.w);
  bool is_smooth = any(notEqual(n0, n1)) || any(notEqual(n0, n2));
  vec3 toward = vec3(0.0, 0.0, 1.0);
  float facet = 1.0;
  if (is_smooth) {
    vec2 w = poly_centroid(beta, nb);
    toward = normalize(vec3(s0 + w.x * (s1 - s0) + w.y * (s2 - s0), 1.0));
    facet = dot(n, toward);
  }
#ifdef REACH
  vec4 t5, t6;
  fetch_reach_texels(b, t5, t6);
  Beam bb = beam_from_texels(t0, t1, t2, t3, t4);
  beam_reach_from_texels(bb, t4, t5, t6);
  vec3 blocked = mix(bb.z_first, bb.z_second, equal(bb.first, vec3(receiver))) - vec3(reach_bias);
  float wk[MAXV];
  bool all_lit = true;
#endif

  vec2 fp[MAXV];
  float len[MAXV];
  vec2 lo = vec2(1e30), hi = vec2(-1e30), centre = vec2(0.0);
  for (int i = 0; i < nb; i++) {
    vec2 w = beta[i];
    vec2 oo = o0 + w.x * (o1 - o0) + w.y * (o2 - o0);
    vec2 ss = s0 + w.x * (s1 - s0) + w.y * (s2 - s0);
    float z = (c - dot(n.xy, oo)) / max(rise.x + w.x * (rise.y - rise.x) + w.y * (rise.z - rise.x), MIN_FACING);
    vec3 x = vec3(oo + z * ss, z);
    fp[i] = vec2(dot(r1.xyz, x) + r1.w, dot(r2.xyz, x) + r2.w);
    len[i] = max(dot(vec3(1.0 - w.x - w.y, w.x, w.y), t3.xyz) - z, 0.0) * length(vec3(ss, 1.0));
    lo = min(lo, fp[i]); hi = max(hi, fp[i]);
    centre += fp[i];
#ifdef REACH
    bvec3 lit = greaterThanEqual(vec3(z), blocked);
    all_lit = all_lit && all(lit);
    wk[i] = dot(vec3(1.0 - w.x - w.y, w.x, w.y), vec3(lit));
#endif
  }
  centre /= float(nb);
#ifdef REACH
  if (!all_lit) {
    float mean = 0.0, total = 0.0, plain = wk[0];
    for (int k = 1; k + 1 < nb; k++) {
      float a = cross2(beta[k] - beta[0], beta[k + 1] - beta[0]);
      mean += a * (wk[0] + wk[k] + wk[k + 1]);
      total += a;
      plain += wk[k];
    }
    plain = (plain + wk[nb - 1]) / float(nb);
    power *= clamp(total > 0.0 ? mean / (3.0 * total) : plain, 0.0, 1.0);
    if (!(power > 0.0)) { emit_nothing(); return; }
  }
#endif
  float area = poly_area(fp, nb);
  float extent = max(hi.x - lo.x, hi.y - lo.y);
  /* Collapsed (to a point, or onto a segment): smaller, or narrower, than a few float32 ulps of
   * its coordinates' magnitude (rounding, not shape). */
  float ulps = ROUNDING * max(max(max(abs(lo.x), abs(lo.y)), max(abs(hi.x), abs(hi.y))), 1.0);
  vec2 c0 = r3.xy, c1 = r3.zw, c2 = r4.xy;
  float orient = r4.z;
  float kind, weight;
  vec4 seg0 = vec4(0.0), seg1 = vec4(0.0), seg2 = vec4(0.0), range = vec4(0.0);
  if (extent <= ulps) {
    /* A point: its flux goes to the texel holding it if the triangle holds it, half-open as
     * on the CPU (each edge evaluated from its lexicographically first corner: a point on an
     * edge shared by two triangles counts once). */
    if (!half_open_inside(centre, c0, c1, orient) || !half_open_inside(centre, c1, c2, orient)
        || !half_open_inside(centre, c2, c0, orient)) { emit_nothing(); return; }
    lo = floor(centre);
    hi = lo + 1.0;
    kind = 2.0;
    v_abs = vec4(0.0, 0.0, path_fit(fp, len, nb, true, vec2(0.0)).z, 0.0);
    weight = is_smooth ? power * smooth_weight(centre, c0, c1, c2, n0, n1, n2, toward, facet) : power;
  }
  else if (abs(area) <= ulps * extent) {
    /* Collapsed onto a segment: each fan triangle (0, k, k+1) is a collinear triple carrying its
     * share of the beta polygon, spread as a tent between its outer corners peaking at the middle
     * one (as on the CPU). The line runs from corner ia along u; [range.x, range.y] is its part
     * inside the triangle (Liang-Barsky). */
    float reach = -1.0;
    int ia = 0, ib = 0;
    for (int a = 0; a < nb; a++) {
      for (int bb = a + 1; bb < nb; bb++) {
        float l = length(fp[bb] - fp[a]);
        if (l > reach) { reach = l; ia = a; ib = bb; }
      }
    }
    vec2 origin = fp[ia];
    vec2 u = (fp[ib] - origin) / reach;
    v_abs = path_fit(fp, len, nb, true, u);
    float t[MAXV];
    for (int i = 0; i < nb; i++) t[i] = dot(fp[i] - origin, u);
    vec4 tents[3];
    float total = 0.0;
    for (int k = 0; k < 3; k++) {
      tents[k] = vec4(0.0);
      if (k + 2 < nb) {
        float a = t[0], m = t[k + 1], e = t[k + 2];
        float l = min(a, min(m, e)), h = max(a, max(m, e));
        tents[k] = vec4(l, a + m + e - l - h, h, abs(cross2(beta[k + 1] - beta[0], beta[k + 2] - beta[0])));
        total += tents[k].w;
      }
    }
    for (int k = 0; k < 3; k++) tents[k].w /= max(total, 1e-30);
    float t0 = 0.0, t1 = reach;
    vec2 cs[3] = vec2[3](c0, c1, c2);
    for (int k = 0; k < 3; k++) {
      vec2 edge = cs[(k + 1) % 3] - cs[k];
      float at0 = orient * cross2(edge, origin - cs[k]);
      float slope = orient * cross2(edge, u);
      if (slope > 0.0) t0 = max(t0, -at0 / slope);
      else if (slope < 0.0) t1 = min(t1, -at0 / slope);
      else if (at0 < 0.0) t1 = -1.0;
    }
    if (!(t1 > t0)) { emit_nothing(); return; }
    vec2 pa = origin + t0 * u, pb = origin + t1 * u;
    lo = floor(min(pa, pb));
    hi = max(ceil(max(pa, pb)), lo + 1.0);
    kind = 3.0;
    weight = power;
    seg0 = tents[0]; seg1 = tents[1]; seg2 = tents[2];
    range = vec4(origin, u);
    fp[0] = vec2(t0, t1);
  }
  else {
    v_abs = path_fit(fp, len, nb, false, vec2(0.0));
    vec2 cut[MAXV];
    for (int i = 0; i < nb; i++) cut[i] = fp[i];
    int nc = clip_to_triangle(cut, nb, c0, c1, c2, orient);
    float clipped = poly_area(cut, nc);
    float ratio = clipped / area;
    if (nc < 3 || !(ratio > 0.0)) { emit_nothing(); return; }
    weight = ratio > 1.0 ? power / clipped : power / area;  /* never more than the beam carries */
    lo = vec2(1e30); hi = vec2(-1e30);
    for (int i = 0; i < nc; i++) { lo = min(lo, cut[i]); hi = max(hi, cut[i]); }
    lo = floor(lo);
    hi = ceil(hi);
    kind = 1.0;
  }
  lo = clamp(lo, vec2(0.0), size);
  hi = clamp(hi, vec2(0.0), size);
  if (!(hi.x > lo.x && hi.y > lo.y)) { emit_nothing(); return; }
  vec2 q = mix(lo, hi, corner);
  gl_Position = vec4(2.0 * q / size - 1.0, 0.0, 1.0);
  if (kind == 3.0) {  /* segment: (origin, u), tents, [t0, t1] */
    v_fp0 = range;
    v_fp1 = seg0;
    v_fp2 = vec4(fp[0], weight, kind);
    v_seg0 = seg1;
    v_seg1 = seg2;
  }
  else {
    for (int i = nb; i < 5; i++) fp[i] = fp[nb - 1];  /* pad to five corners */
    v_fp0 = vec4(fp[0], fp[1]);
    v_fp1 = vec4(fp[2], fp[3]);
    v_fp2 = vec4(fp[4], weight, kind);
    v_seg0 = vec4(0.0);
    v_seg1 = vec4(0.0);
  }
  v_tri0 = vec4(c0, c1);
  v_tri1 = vec4(c2, orient, 0.0);
  v_n0 = vec4(n0, n1.x);
  v_n1 = vec4(n1.yz, n2.xy);
  v_n2 = vec4(n2.z, (is_smooth && kind != 2.0) ? 1.0 : 0.0, facet, 0.0);
  v_dir = vec4(toward, 0.0);
}

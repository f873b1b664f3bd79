/* Exact share of one texel, blended additively: weight x |footprint ∩ triangle ∩ texel square|
 * (texel-local coordinates keep float32 digits); a point's whole flux; or a segment's tents'
 * mass between where it enters and leaves the square. */
float tent_cdf(float t, vec4 tent)
{
  if (t <= tent.x) return 0.0;
  if (t >= tent.z) return 1.0;
  float width = tent.z - tent.x;
  if (t < tent.y) return clamp((t - tent.x) * (t - tent.x) / (width * (tent.y - tent.x)), 0.0, 1.0);
  return clamp(1.0 - (tent.z - t) * (tent.z - t) / (width * (tent.z - tent.y)), 0.0, 1.0);
}

/* The smooth-shading weight at texel point x (1 on flat-shaded triangles: v_n2.y = 0). */
float weight_at(vec2 x)
{
  if (v_n2.y < 0.5) return 1.0;
  return smooth_weight(x, v_tri0.xy, v_tri0.zw, v_tri1.xy, v_n0.xyz, vec3(v_n0.w, v_n1.xy), vec3(v_n1.zw, v_n2.x),
                       v_dir.xyz, v_n2.z);
}

/* The flux of a piece at texel point x: through an absorbing medium (ABSORB) per channel times
 * exp(-sigma_t L(x)), L the pair's affine path fit (v_abs); else in the first channel alone. */
vec4 deposit(float flux, vec2 x)
{
#ifdef ABSORB
  float len = max(dot(v_abs.xy, x) + v_abs.z, 0.0);
  return vec4(flux * exp(-extinction.xyz * len), 0.0);
#else
  return vec4(flux, 0.0, 0.0, 0.0);
#endif
}

void main()
{
  vec2 org = floor(gl_FragCoord.xy);
  if (v_fp2.w > 2.5) {
    vec2 o = v_fp0.xy - org, u = v_fp0.zw;
    float t0 = v_fp2.x, t1 = v_fp2.y;
    for (int axis = 0; axis < 2; axis++) {
      if (u[axis] != 0.0) {
        float ta = -o[axis] / u[axis], tb = (1.0 - o[axis]) / u[axis];
        t0 = max(t0, min(ta, tb));
        t1 = min(t1, max(ta, tb));
      }
      else if (o[axis] < 0.0 || o[axis] > 1.0) discard;
    }
    if (!(t1 > t0)) discard;
    float mass = v_fp1.w * (tent_cdf(t1, v_fp1) - tent_cdf(t0, v_fp1))
               + v_seg0.w * (tent_cdf(t1, v_seg0) - tent_cdf(t0, v_seg0))
               + v_seg1.w * (tent_cdf(t1, v_seg1) - tent_cdf(t0, v_seg1));
    vec2 middle = v_fp0.xy + 0.5 * (t0 + t1) * u;  /* the piece's middle */
    if (v_n2.y > 0.5) mass *= weight_at(middle);
    out_flux = deposit(v_fp2.z * mass, middle);
    return;
  }
  if (v_fp2.w > 1.5) {
    out_flux = deposit(v_fp2.z, vec2(0.0));  /* a point: v_abs holds its path alone */
    return;
  }
  vec2 poly[MAXV];
  poly[0] = v_fp0.xy - org; poly[1] = v_fp0.zw - org; poly[2] = v_fp1.xy - org;
  poly[3] = v_fp1.zw - org; poly[4] = v_fp2.xy - org;
  int n = clip_to_triangle(poly, 5, v_tri0.xy - org, v_tri0.zw - org, v_tri1.xy - org, v_tri1.z);
  n = clip_poly(poly, n, vec2(0.0), vec2(1.0, 0.0), 0.0);
  n = clip_poly(poly, n, vec2(1.0, 0.0), vec2(-1.0, 0.0), 0.0);
  n = clip_poly(poly, n, vec2(0.0), vec2(0.0, 1.0), 0.0);
  n = clip_poly(poly, n, vec2(0.0, 1.0), vec2(0.0, -1.0), 0.0);
  float area = poly_area(poly, n);
  if (area == 0.0) discard;
  vec2 mid = poly_centroid(poly, n) + org;
  if (v_n2.y > 0.5) area *= weight_at(mid);  /* at the piece's centroid */
  out_flux = deposit(v_fp2.z * area, mid);
}

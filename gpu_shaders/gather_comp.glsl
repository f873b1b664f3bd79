/* UV-space bakes: one invocation per texel sample; loops over the beams binned into the
 * sample's cell (CSR lists, integers as exact floats: value = r + INT_BASE g).
 * REACH: every sample of the dispatch lies on receiver 'receiver' (underwater shadows).
 * MEDIUM: water absorbs along each beam (core/medium.py): the beam's (V, H) is added per channel
 * times exp(-extinction * L), L = (z_surface - z) / |d_z| its refracted ray's path in the water,
 * into out_acc (R), out_acc_g (G), out_acc_b (B). */
int fetch_int(sampler2D t, int i)
{
  vec2 v = texelFetch(t, ivec2(i % LIST_WIDTH, i / LIST_WIDTH), 0).rg;
  return int(v.r) + INT_BASE * int(v.g);
}

#ifdef MEDIUM
/* The path length (m) from the beam's water triangle down to x, along the refracted direction
 * interpolated at x's barycentrics in the cross-section at x.z (x inside the beam). */
float beam_path_length(Beam b, vec3 x)
{
  vec2 r0 = b.o0 + x.z * b.s0 - x.xy;
  vec2 r1 = b.o1 + x.z * b.s1 - x.xy;
  vec2 r2 = b.o2 + x.z * b.s2 - x.xy;
  vec3 e = vec3(cross2(r1, r2), cross2(r2, r0), cross2(r0, r1));
  float area2 = e.x + e.y + e.z;
  if (area2 == 0.0) return 0.0;
  vec3 w = e / area2;
  vec3 u = normalize(w.x * normalize(vec3(b.s0, 1.0)) + w.y * normalize(vec3(b.s1, 1.0))
                     + w.z * normalize(vec3(b.s2, 1.0)));   /* -d, u.z = |d_z| */
  return max(dot(w, b.pz) - x.z, 0.0) / max(u.z, 1e-6);
}
#endif

void main()
{
  int i = int(gl_GlobalInvocationID.x) + int(gl_GlobalInvocationID.y) * LIST_WIDTH;
  if (i >= sample_count) return;
  ivec2 px = ivec2(i % LIST_WIDTH, i / LIST_WIDTH);
  vec3 x = texelFetch(sample_pos, px, 0).xyz;
  int cell = fetch_int(sample_cell, i);
  vec4 acc = vec4(0.0);
#ifdef MEDIUM
  vec4 acc_g = vec4(0.0), acc_b = vec4(0.0);
#endif
  for (int k = fetch_int(cell_start, cell); k < fetch_int(cell_start, cell + 1); k++) {
#ifdef REACH
    Beam b = fetch_beam(fetch_int(cell_beams, k));
#else
    Beam b = fetch_core_beam(fetch_int(cell_beams, k));
#endif
#ifdef MEDIUM
    vec4 one = vec4(0.0);
#  ifdef REACH
    bool hit = beam_accum(b, -1.0e30, b.z_top, x, receiver, reach_bias, one);
#  else
    bool hit = beam_accum(b, -1.0e30, b.z_top, x, -1.0, 0.0, one);
#  endif
    if (hit) {
      vec3 t = exp(-extinction * beam_path_length(b, x));
      acc += one * t.r;
      acc_g += one * t.g;
      acc_b += one * t.b;
    }
#else
#  ifdef REACH
    beam_accum(b, -1.0e30, b.z_top, x, receiver, reach_bias, acc);
#  else
    beam_accum(b, -1.0e30, b.z_top, x, -1.0, 0.0, acc);
#  endif
#endif
  }
  imageStore(out_acc, px, acc);
#ifdef MEDIUM
  imageStore(out_acc_g, px, acc_g);
  imageStore(out_acc_b, px, acc_b);
#endif
}

/* The beam proxy of beam_proxy_vert.glsl (the same convex hexahedron over the draw list's span,
 * padded by SHAFT_PAD m), also passing the water-space position v_pos, from which the fragment
 * shader makes its view ray. REACH: also the beam's underwater-shadow texels (v_t5, v_t6). */
void main()
{
  int item = gl_InstanceID + int(extinction.w + 0.5);  /* w: the draw call's list offset */
  vec4 entry = texelFetch(draw_list, ivec2(item % LIST_WIDTH, item / LIST_WIDTH), 0);
  vec4 t0, t1, t2, t3, t4;
  fetch_beam_texels(int(entry.x + 0.5), t0, t1, t2, t3, t4);
  Beam b = beam_from_texels(t0, t1, t2, t3, t4);
  float z = (corner.z > 0.5) ? entry.z : entry.y;
  vec2 q0 = b.o0 + z * b.s0, q1 = b.o1 + z * b.s1, q2 = b.o2 + z * b.s2;
  vec2 lo = min(min(q0, q1), q2) - vec2(SHAFT_PAD);
  vec2 hi = max(max(q0, q1), q2) + vec2(SHAFT_PAD);
  v_pos = vec3(mix(lo, hi, corner.xy), z);
  gl_Position = VP * vec4(v_pos, 1.0);
  v_t0 = t0; v_t1 = t1; v_t2 = t2; v_t3 = t3; v_t4 = t4;
#ifdef REACH
  vec4 t5, t6;
  fetch_reach_texels(int(entry.x + 0.5), t5, t6);
  v_t5 = t5; v_t6 = t6;
#endif
  v_span = entry.yz;
}

/* One instance per beam, drawn as the 8 corners of a convex hexahedron whose horizontal
 * sections are the xy bounding boxes of the beam's cross-section, interpolated between
 * z_bot and z_top. q_i(z) is linear in z, so the beam lies inside it (conservative). */
void main()
{
  int b = gl_InstanceID;   /* one draw call per beam texture, starting at instance 0 */
  vec4 t0, t1, t2, t3, t4;
  fetch_beam(b, t0, t1, t2, t3, t4);
  float z = (corner.z > 0.5) ? t4.z : t4.w;
  vec2 q0 = t0.xy + z * t1.zw, q1 = t0.zw + z * t2.xy, q2 = t1.xy + z * t2.zw;
  vec2 lo = min(min(q0, q1), q2) - vec2(pad);
  vec2 hi = max(max(q0, q1), q2) + vec2(pad);
  gl_Position = VP * vec4(vec3(mix(lo, hi, corner.xy), z), 1.0);
  v_t0 = t0; v_t1 = t1; v_t2 = t2; v_t3 = t3; v_t4 = t4;  /* flat: fetched once per vertex, not per fragment */
}

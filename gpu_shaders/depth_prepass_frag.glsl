/* Writes each G-buffer point's window depth, nudged towards the eye by a relative 'bias',
 * so the beam pass can test GREATER_EQUAL: a back face in front of the receiver point means
 * the view ray left the convex proxy before reaching the point (the point is outside). */
void main()
{
  ivec2 px = ivec2(gl_FragCoord.xy);
  vec4 p = texelFetch(gbuf_pos, px, 0);
  if (p.w < 0.5) { gl_FragDepth = 1.0; return; }
  vec3 q = p.xyz + (eye - p.xyz) * bias;
  vec4 c = VP * vec4(q, 1.0);
  gl_FragDepth = clamp(c.z / c.w * 0.5 + 0.5, 0.0, 1.0);
  out_color = vec4(0.0);
}

/* Resolves the accumulated light vectors into irradiance E (W/m^2) and, for the shaded pass,
 * the paper's lighting model as radiance: albedo (K_a + E) / pi (W m^-2 sr^-1).
 * VECTOR: E = max(0, N.V) c;  else (intensity): E = (sum H) max(0, N.(-d_flat)) / |d_flat.z| c. */
void main()
{
  ivec2 px = ivec2(gl_FragCoord.xy);
  vec4 n = texelFetch(gbuf_nrm, px, 0);
  vec4 acc = texelFetch(accum, px, 0);
#ifdef VECTOR
  float e = max(0.0, dot(n.xyz, acc.xyz));
#else
  float e = acc.w * max(0.0, dot(n.xyz, flat_to_light)) / max(abs(flat_to_light.z), 1e-6);
#endif
  vec3 irradiance = e * colour * n.w;
#ifdef SHADED
  out_color = vec4(texelFetch(gbuf_albedo, px, 0).rgb * (ambient * n.w + irradiance) / 3.14159265358979, 1.0);
#else
  out_color = vec4(irradiance, 1.0);
#endif
}

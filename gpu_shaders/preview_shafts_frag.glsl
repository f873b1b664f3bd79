/* Adds the preview's light shafts (RGB radiance, W·m⁻²·sr⁻¹, drawn at `scale` × the target's
 * pixels per axis) times `strength` into the bound target: bilinear between the shaft texels
 * (exact where scale = 1: each pixel centre is a texel centre), alpha left as it is. */
void main()
{
  ivec2 size = textureSize(shafts, 0);
  vec2 p = gl_FragCoord.xy * scale - 0.5;
  vec2 base = floor(p);
  vec2 f = p - base;
  ivec2 i0 = clamp(ivec2(base), ivec2(0), size - 1);
  ivec2 i1 = clamp(ivec2(base) + 1, ivec2(0), size - 1);
  vec3 c00 = texelFetch(shafts, ivec2(i0.x, i0.y), 0).rgb;
  vec3 c10 = texelFetch(shafts, ivec2(i1.x, i0.y), 0).rgb;
  vec3 c01 = texelFetch(shafts, ivec2(i0.x, i1.y), 0).rgb;
  vec3 c11 = texelFetch(shafts, ivec2(i1.x, i1.y), 0).rgb;
  vec3 c = mix(mix(c00, c10, f.x), mix(c01, c11, f.x), f.y);
  out_color = vec4(strength * c, 0.0);
}

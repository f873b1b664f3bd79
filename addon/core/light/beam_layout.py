"""The one definition of how a beam is laid out for the GPU (numpy only).

A beam takes ``BEAM_TEXELS`` RGBA32F texels, in water space, where float32 keeps
sub-millimetre precision. ``FIELDS`` says which channels hold what; ``pack_beams`` fills
texture data from it and ``glsl_source`` writes the matching GLSL ``struct Beam`` and its
unpacking from the same table, so the packer and the shaders cannot disagree. The CPU
kernel reads the same quantities from the ``BeamSet`` itself (q_i(z) = o_i + z·s_i,
``edge_flags``, ``area_floor``) and the underwater shadows from ``shadows.RefractedReach``.

The first ``CORE_TEXELS`` texels hold what every beam pass needs; the ``REACH_FIELDS`` (the
underwater shadows) follow and are read only by the shaders built for a frame that has them.
"""

import numpy as np

BEAM_TEXELS = 7
CORE_TEXELS = 5  # texels 0..4: the beam itself (texel 4's last channel starts the reach)
BEAM_TEX_WIDTH = 4095  # 7 × 585: a beam never straddles two texture rows
FLT_MAX = float(np.finfo(np.float32).max)
NO_OBJECT = -1.0  # ``first`` of a corner whose ray meets no underwater object

# name, GLSL type, texel, first channel (a field may run on into the next texel). q_i(z) =
# o_i + z·s_i (m); pz: the water triangle's corner heights (m); area_floor: least cross-section
# area a sample divides by (m²); power: flux per unit light colour (W); flags: bit k set when
# edge k runs from the lower to the higher vertex id (stored as an exact float); z_top: the
# beam's highest corner (m). Underwater shadows, per corner i (``shadows.RefractedReach``):
# first: the object its ray meets first (an exact float, −1: none); z_first: that hit's height;
# z_second: the height of its first hit on any other object (m, −FLT_MAX: none).
FIELDS = (
    ("o0", "vec2", 0, 0), ("o1", "vec2", 0, 2),
    ("o2", "vec2", 1, 0), ("s0", "vec2", 1, 2),
    ("s1", "vec2", 2, 0), ("s2", "vec2", 2, 2),
    ("pz", "vec3", 3, 0), ("area_floor", "float", 3, 3),
    ("power", "float", 4, 0), ("flags", "int", 4, 1), ("z_top", "float", 4, 2),
    ("first", "vec3", 4, 3), ("z_first", "vec3", 5, 2), ("z_second", "vec3", 6, 1),
)
REACH_FIELDS = ("first", "z_first", "z_second")
_WIDTH = {"float": 1, "int": 1, "vec2": 2, "vec3": 3}
_SWIZZLE = "xyzw"
_NEVER = {"first": f"vec3({NO_OBJECT:.1f})", "z_first": f"vec3({-FLT_MAX:.8e})", "z_second": f"vec3({-FLT_MAX:.8e})"}


def _field_values(beams, reach):
    """Each field's values (M, width) for ``beams``, float64; ``reach`` aligned with them or None."""
    offset, slope = beams.offset, beams.slope
    top = beams.top
    values = {f"o{i}": offset[:, i] for i in range(3)}
    values.update({f"s{i}": slope[:, i] for i in range(3)})
    values["pz"] = top[:, :, 2]
    values["area_floor"] = beams.area_floor()
    values["power"] = beams.power
    values["flags"] = beams.edge_flags()
    values["z_top"] = top[:, :, 2].max(axis=1)
    if reach is None:  # never blocked
        values["first"] = np.full((len(beams), 3), NO_OBJECT)
        values["z_first"] = values["z_second"] = np.full((len(beams), 3), -FLT_MAX)
    else:
        values["first"] = np.asarray(reach.first, dtype=np.float64)
        for name in ("z_first", "z_second"):  # −inf (no hit) → −FLT_MAX, finite in float32
            values[name] = np.clip(np.nan_to_num(np.asarray(getattr(reach, name), dtype=np.float64), nan=-FLT_MAX),
                                   -FLT_MAX, FLT_MAX)
    return values


def pack_beams(beams, reach=None):
    """(rows, BEAM_TEX_WIDTH, 4) float32 texture data for ``beams`` (unused channels 0).

    reach: the beams' ``shadows.RefractedReach`` (rows aligned with ``beams``), or None: the
    reach fields then say that no corner is ever blocked."""
    flat = np.zeros((len(beams), BEAM_TEXELS * 4), dtype=np.float64)
    values = _field_values(beams, reach)
    for name, kind, texel, channel in FIELDS:
        width = _WIDTH[kind]
        start = 4 * texel + channel
        flat[:, start:start + width] = np.asarray(values[name], dtype=np.float64).reshape(len(beams), width)
    return texture_rows(flat.reshape(-1, 4).astype(np.float32), BEAM_TEX_WIDTH)


def texture_rows(data, width):
    """(rows, width, 4) float32: ``data`` (N, 4) laid out row by row, the last row zero-padded."""
    rows = max(1, -(-len(data) // width))
    out = np.zeros((rows * width, 4), dtype=np.float32)
    out[: len(data)] = data
    return out.reshape(rows, width, 4)


def glsl_defines():
    """Constants the shaders need, as (name, value) strings."""
    return (("BEAM_TEXELS", str(BEAM_TEXELS)), ("BEAM_TEX_WIDTH", str(BEAM_TEX_WIDTH)))


def _value(kind, texel, channel):
    """GLSL expression of a field read from texels t0, t1, …"""
    width = _WIDTH[kind]
    if channel + width <= 4:
        value = f"t{texel}.{_SWIZZLE[channel:channel + width]}"
    else:  # runs on into the next texel: built component by component
        flat = [4 * texel + channel + k for k in range(width)]
        value = f"{kind}(" + ", ".join(f"t{f // 4}.{_SWIZZLE[f % 4]}" for f in flat) + ")"
    return f"int({value} + 0.5)" if kind == "int" else value


def _texels_of(names):
    """Sorted texel indices the fields ``names`` occupy."""
    used = set()
    for name, kind, texel, channel in FIELDS:
        if name in names:
            used.update(range(texel, (4 * texel + channel + _WIDTH[kind] - 1) // 4 + 1))
    return sorted(used)


def glsl_source():
    """GLSL generated from ``FIELDS`` (reading the sampler named ``beams``):

    ``struct Beam``; ``beam_from_texels(t0 … t4)`` (the core fields; the reach fields say
    "never blocked"); ``beam_reach_from_texels(inout b, t4, t5, t6)`` (the reach fields);
    ``fetch_beam_texels(index, out t0 … t4)`` and ``fetch_reach_texels(index, out t5, out t6)``;
    ``fetch_core_beam(index)`` (texels 0 … 4 only: never blocked) and ``fetch_beam(index)``
    (every field)."""
    core = [f for f in FIELDS if f[0] not in REACH_FIELDS]
    reach = [f for f in FIELDS if f[0] in REACH_FIELDS]
    core_texels, reach_texels = range(CORE_TEXELS), _texels_of(REACH_FIELDS)
    extra = [t for t in reach_texels if t >= CORE_TEXELS]
    members = "\n".join(f"  {kind} {name};" for name, kind, _, _ in FIELDS)

    def params(texels, out=""):
        return ", ".join(f"{out}vec4 t{k}" for k in texels)

    def args(texels):
        return ", ".join(f"t{k}" for k in texels)

    def fetches(texels):
        return "\n".join(f"  t{k} = texelFetch(beams, c + ivec2({k}, 0), 0);" for k in texels)

    unpack_core = "\n".join(f"  b.{name} = {_value(kind, texel, channel)};" for name, kind, texel, channel in core)
    never = "\n".join(f"  b.{name} = {_NEVER[name]};" for name, *_ in reach)
    unpack_reach = "\n".join(f"  b.{name} = {_value(kind, texel, channel)};" for name, kind, texel, channel in reach)
    head = "  int i = index * BEAM_TEXELS;\n  ivec2 c = ivec2(i % BEAM_TEX_WIDTH, i / BEAM_TEX_WIDTH);\n"
    every = range(BEAM_TEXELS)
    return (f"struct Beam {{\n{members}\n}};\n\n"
            f"Beam beam_from_texels({params(core_texels)})\n{{\n  Beam b;\n{unpack_core}\n{never}\n  return b;\n}}\n\n"
            f"void beam_reach_from_texels(inout Beam b, {params(reach_texels)})\n{{\n{unpack_reach}\n}}\n\n"
            f"void fetch_beam_texels(int index, {params(core_texels, 'out ')})\n"
            f"{{\n{head}{fetches(core_texels)}\n}}\n\n"
            f"void fetch_reach_texels(int index, {params(extra, 'out ')})\n{{\n{head}{fetches(extra)}\n}}\n\n"
            f"Beam fetch_core_beam(int index)\n{{\n  vec4 {args(core_texels)};\n"
            f"  fetch_beam_texels(index, {args(core_texels)});\n  return beam_from_texels({args(core_texels)});\n}}\n\n"
            f"Beam fetch_beam(int index)\n{{\n  vec4 {args(every)};\n  fetch_beam_texels(index, {args(core_texels)});\n"
            f"  fetch_reach_texels(index, {args(extra)});\n  Beam b = beam_from_texels({args(core_texels)});\n"
            f"  beam_reach_from_texels(b, {args(reach_texels)});\n  return b;\n}}\n")

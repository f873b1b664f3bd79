"""GPU twin of ``core.footprints.integrate_texels``: the footprint splat pass.

The CPU finds the candidate (beam, receiver triangle) pairs and each receiver's planes and
patch areas (``core.footprints``); the GPU builds every pair's footprint in a vertex shader
(one instanced quad per pair over the texels it may cover, in UV space) and a fragment
shader adds weight × |footprint ∩ triangle ∩ texel| exactly, with additive float32 blending
(``gpu_shaders/footprint_*.glsl``). Same model and result as the CPU to float32 rounding;
a footprint counts as collapsed (to a point, or onto a segment) when it is smaller, or
narrower, than ``ROUNDING`` × its coordinates' magnitude (a few float32 ulps) instead of the
CPU's relative area test. Underwater shadows: where the frame state has them (``state.reach``)
and the receiver is given, the beam textures' reach fields and a ``receiver`` uniform give each
pair the CPU's ``lit_factor``. Smooth-shaded triangles: each fragment's piece (footprint ∩
triangle ∩ texel) is weighted by the smooth-shading weight at its centroid, as the CPU's
``_deposit_weighted``; sub-beams on tilted planes: the CPU's ``split_counts`` expand each pair
into its sub-beams' instances (the beam index's high part carries the sub-beam). The CPU's
further centroid weights (``integrate_texels(weights=…)``) have no GPU twin, but one: an
absorbing medium (``medium``, issue 23), where each piece's flux is times exp(−σ_t·L) per channel
at the piece's centroid, L the pair's affine fit of its kept corners' refracted paths in texel
coordinates (``footprint_vert.glsl`` ABSORB; exact where L is affine over the footprint, as on
flat water; the CPU instead takes L at each clipped footprint's centroid, docs/medium.md).
"""

from dataclasses import replace

import numpy as np

from ..core.light.beam_layout import glsl_defines, glsl_source, texture_rows
from ..core.occlusion.shadows import reach_bias
from ..core.receivers.footprints import (
    MAX_SPLIT,
    MIN_FACING,
    SPLIT_TOLERANCE,
    candidate_pairs,
    receiver_planes,
    split_counts,
    texel_means,
)
from . import resources, shaders
from .frame_gpu import frame_gpu
from .packing import INT_BASE, LIST_WIDTH
from .passes import shared
from .status import require_gpu

TRI_TEXELS = 7
TRI_TEX_WIDTH = 4095  # 7 × 585: a triangle never straddles two rows
MAXV = 16  # corners of a polygon in the shaders
ROUNDING = 8.0 * 2.0**-23  # float32: footprints narrower than this × |texel coordinates| are points
MAX_TRIANGLES = 1 << 23
MAX_PAIRS = LIST_WIDTH * 4096  # instances per draw


def integrate_texels_gpu(beams, uv, positions, normals, width, height, pair_budget=1_000_000, state=None,
                         receiver=None, tolerance=SPLIT_TOLERANCE, smooth=True, medium=None):
    """``core.footprints.integrate_texels`` with the per-pair work and the texel coverage on the GPU
    (``TexelIntegral``, per unit light colour). ``state``: the ``FrameState`` these beams are (all)
    of, whose beam textures are reused; default: a state made for them. ``receiver``: the index of
    the receiver these triangles are in ``state.receivers``, for the state's underwater shadows
    (the CPU's ``blocked_below = state.reach.corner_heights(all, receiver)``); None: none.
    ``tolerance``, ``smooth``: as the CPU's (sub-beams; the smooth-shading weight). ``medium``: a
    ``core.water.medium.Medium`` absorbing along the beams (None or clear: none); then the result
    is a ``medium.AbsorbedTexels`` (irradiance per channel, (H·W, 3)), as the CPU's
    ``integrate_texels_absorbed``, in one pass for all three channels."""
    from ..core.frame_state import FrameState

    require_gpu()
    width, height = int(width), int(height)
    if state is None:
        state = FrameState.for_beams(beams)
    planes = receiver_planes(uv, positions, normals, width, height)
    if not smooth:  # every triangle flat: its first corner's normal at all three
        planes = replace(planes, corner_normals=np.repeat(planes.corner_normals[:, :1], 3, axis=1),
                         smooth=np.zeros(len(planes), dtype=bool))
    shadow = None
    if receiver is not None and state.reach is not None:
        shadow = (float(receiver), reach_bias(positions))
    splat = shared("footprints", FootprintSplat)
    extinction = None if medium is None or medium.clear else np.asarray(medium.extinction, dtype=np.float64)
    flux, pairs = splat.run(frame_gpu(state).beam_chunks(), beams, planes, width, height, pair_budget, shadow,
                            tolerance, extinction)
    if extinction is None:
        return texel_means(planes, flux, width, height, pairs)
    from ..core.water.medium import AbsorbedTexels

    channels = [texel_means(planes, flux[:, c], width, height, pairs) for c in range(3)]
    return AbsorbedTexels(np.stack([r.irradiance for r in channels], axis=1), channels[0].patch_area,
                          np.array([r.flux for r in channels]), pairs)


def pack_triangles(planes):
    """(rows, TRI_TEX_WIDTH, 4) float32 data of ``core.footprints.ReceiverPlanes`` (layout in
    ``gpu_shaders/footprint_vert.glsl``)."""
    count = len(planes)
    texels = np.zeros((count, TRI_TEXELS, 4))
    texels[:, 0, :3], texels[:, 0, 3] = planes.normal, planes.offset
    texels[:, 1, :3], texels[:, 1, 3] = planes.to_texel[:, 0], planes.texel_origin[:, 0]
    texels[:, 2, :3], texels[:, 2, 3] = planes.to_texel[:, 1], planes.texel_origin[:, 1]
    texels[:, 3] = planes.texel_corners[:, :2].reshape(count, 4)
    texels[:, 4, :2], texels[:, 4, 2] = planes.texel_corners[:, 2], np.sign(planes.texel_area)
    # flat-shaded triangles get three equal normals, so the shader's test (any corner differs)
    # is the CPU's ``smooth`` flag
    normals = np.where(planes.smooth[:, None, None], planes.corner_normals, planes.corner_normals[:, :1])
    normals = normals.reshape(count, 9)
    texels[:, 4, 3], texels[:, 5], texels[:, 6] = normals[:, 8], normals[:, :4], normals[:, 4:8]
    return texture_rows(texels.reshape(-1, 4).astype(np.float32), TRI_TEX_WIDTH)


def pack_pairs(beam_idx, tri_idx, code=None):
    """(rows, LIST_WIDTH, 4) float32: (beam, triangle) per texel, each as r + INT_BASE·g; the beam's
    g plus INT_BASE·code (code = k + 16·(n − 1): sub-beam k of n × n, 0 for whole beams)."""
    high = beam_idx // INT_BASE if code is None else beam_idx // INT_BASE + INT_BASE * code
    data = np.stack([beam_idx % INT_BASE, high, tri_idx % INT_BASE, tri_idx // INT_BASE], axis=1)
    return texture_rows(data.astype(np.float32), LIST_WIDTH)


class FootprintSplat:
    """The pass: its shader (built on first use through ``shaders``), its quad batch and its
    float32 flux targets keyed by size, reused across calls; ``free()`` releases them."""

    def __init__(self):
        self._quad = None
        self.targets = resources.SizedTargets(self._make_targets)

    @staticmethod
    def _make_targets(width, height):
        texture = resources.empty_texture(width, height)
        return texture, resources.framebuffer((texture,))

    @staticmethod
    def program(reach=False, absorb=False):
        """The splat's shader; ``reach``: with the underwater shadows (``receiver``, ``reach_bias``);
        ``absorb``: through an absorbing medium (``extinction``: σ_t per channel, 1/m)."""
        def make():
            import gpu

            defines = (*glsl_defines(), ("LIST_WIDTH", str(LIST_WIDTH)), ("INT_BASE", str(INT_BASE)),
                       ("TRI_TEXELS", str(TRI_TEXELS)), ("TRI_TEX_WIDTH", str(TRI_TEX_WIDTH)), ("MAXV", str(MAXV)),
                       ("MIN_FACING", f"{MIN_FACING:.9e}"), ("ROUNDING", f"{ROUNDING:.9e}"),
                       ("MAX_SPLIT", str(MAX_SPLIT)))
            spec = shaders._Spec("footprint splat", defines + ((("REACH", "1"),) if reach else ())
                                 + ((("ABSORB", "1"),) if absorb else ()))
            iface = gpu.types.GPUStageInterfaceInfo(f"cv_footprint_iface_{int(reach)}{int(absorb)}")
            for name in ("v_fp0", "v_fp1", "v_fp2", "v_tri0", "v_tri1", "v_seg0", "v_seg1", "v_n0", "v_n1", "v_n2",
                         "v_dir", "v_abs"):
                iface.flat("VEC4", name)
            spec.info.vertex_in(0, "VEC2", "corner")
            spec.info.vertex_out(iface)
            spec.push("VEC2", "size")
            if reach:
                spec.push("FLOAT", "receiver")
                spec.push("FLOAT", "reach_bias")
            if absorb:
                spec.push("VEC4", "extinction")
            for slot, name in enumerate(("beams", "tris", "pairs")):
                spec.sampler(slot, "FLOAT_2D", name)
            spec.info.fragment_out(0, "VEC4", "out_flux")
            lib = glsl_source() + shaders.glsl("beam_lib") + shaders.glsl("footprint_lib")
            spec.info.vertex_source(lib + shaders.glsl("footprint_vert"))
            spec.info.fragment_source(lib + shaders.glsl("footprint_frag"))
            return spec
        return shaders._cached(("footprint_splat", reach, absorb), make)

    def quad(self):
        if self._quad is None:
            self._quad = resources.batch((("corner", 2, [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]),), 4,
                                         indices=[(0, 1, 2), (0, 2, 3)])
        return self._quad

    def free(self):
        self._quad = None
        self.targets.free()

    def run(self, chunks, beams, planes, width, height, pair_budget, shadow=None, tolerance=SPLIT_TOLERANCE,
            extinction=None):
        """Flux per texel (H·W,) W of ``beams`` on the triangles of ``planes``, and the pairs drawn;
        ``extinction``: (3,) σ_t 1/m of an absorbing medium, then the flux is (H·W, 3) per channel;
        ``chunks``: the beams' textures as ``FrameGPU.beam_chunks`` gives them; ``shadow``:
        (receiver id, bias m) for the underwater shadows in them, or None; ``tolerance``: the
        CPU's sub-beams on tilted planes (0: none)."""
        import gpu

        texture, framebuffer = self.targets(width, height)
        program = self.program(shadow is not None, extinction is not None)
        pairs = 0
        with resources.saved_state(), framebuffer.bind():
            framebuffer.clear(color=(0.0, 0.0, 0.0, 0.0))
            gpu.state.depth_test_set("NONE")
            gpu.state.face_culling_set("NONE")
            gpu.state.blend_set("ADDITIVE_PREMULT")  # ONE, ONE: float32 sums
            program.bind()
            program.set("size", (float(width), float(height)))
            if shadow is not None:
                program.set("receiver", float(shadow[0]))
                program.set("reach_bias", float(shadow[1]))
            if extinction is not None:
                program.set("extinction", (*(float(v) for v in extinction), 0.0))
            for start, stop, beam_tex in chunks:
                part = beams if (start, stop) == (0, len(beams)) else beams.subset(slice(start, stop))
                program.set("beams", beam_tex)
                for t0 in range(0, len(planes), MAX_TRIANGLES):
                    rows = np.arange(t0, min(t0 + MAX_TRIANGLES, len(planes)))
                    chunk = planes if len(rows) == len(planes) else _planes_subset(planes, rows)
                    tri_tex = resources.texture(pack_triangles(chunk))  # held until drawn: a sampler does not
                    program.set("tris", tri_tex)
                    for beam_idx, tri_idx in candidate_pairs(part, planes.positions[rows], min(pair_budget, MAX_PAIRS)):
                        for instances in _sub_beam_instances(part, chunk, beam_idx, tri_idx, tolerance, MAX_PAIRS):
                            pair_tex = resources.texture(pack_pairs(*instances))
                            program.set("pairs", pair_tex)
                            self.quad().draw_instanced(program.shader, instance_count=len(instances[0]))
                        pairs += len(beam_idx)
        flux = resources.read_texture(texture, height, width)
        if extinction is not None:
            return flux[..., :3].astype(np.float64).reshape(-1, 3), pairs
        return flux[..., 0].astype(np.float64).ravel(), pairs


def _sub_beam_instances(beams, planes, beam_idx, tri_idx, tolerance, limit):
    """(beam, triangle, code) instance arrays, at most ``limit`` each, of pairs split into their
    ``split_counts`` sub-beams (code 0: the whole beam)."""
    counts = split_counts(beams, planes, beam_idx, tri_idx, tolerance) if tolerance else None
    if counts is None or np.all(counts == 1):
        yield beam_idx, tri_idx, None
        return
    per = counts * counts
    owner = np.repeat(np.arange(len(beam_idx)), per)
    k = np.arange(len(owner)) - np.repeat(np.cumsum(per) - per, per)
    code = np.where(counts[owner] > 1, k + 16 * (counts[owner] - 1), 0)
    for first in range(0, len(owner), limit):
        rows = owner[first:first + limit]
        yield beam_idx[rows], tri_idx[rows], code[first:first + limit]


def _planes_subset(planes, rows):
    from dataclasses import fields, replace

    return replace(planes, **{f.name: getattr(planes, f.name)[rows] for f in fields(planes)})


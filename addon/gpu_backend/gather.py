"""GPU light sums at arbitrary receiver points (UV-space bakes): a compute-shader gather over
the candidate beams that ``core.candidates.bin_points`` lists per cell, reading the frame
state's beam textures (uploaded once per frame by ``frame_gpu``). Where the state has underwater
shadows (``state.reach``) and the points' receiver is given, each dispatch sets it as the
``receiver`` uniform and the shader weights each beam by its lit share (as the CPU kernel's
``blocked_below``). With a non-clear ``core.medium.Medium`` the shader is built with ``MEDIUM``:
each beam's (V, H) is weighted per channel by exp(−σ_t·L) and written to three targets, so the
sums are per channel as the CPU kernel's (V (P, 3, 3), Σ H (P, 3))."""

import numpy as np

from ..core.occlusion import shadows
from ..core.receivers.candidates import beams_reaching_rows, bin_points
from ..core.receivers.cpu_irradiance import resolve_irradiance
from . import resources, shaders
from .frame_gpu import frame_gpu
from .packing import LIST_WIDTH, pack_ints, pack_points, unpack_rows

MAX_POINTS = 1 << 24  # samples per dispatch (their textures stay under 16384 rows)
MAX_LIST = LIST_WIDTH * 16000  # candidate-list entries per dispatch


class GatherPass:
    """Light sums of a frame state's beams at sample points (compute shader)."""

    def light_sums(self, state, positions, rows=None, receiver=None, medium=None):
        """Same result as ``cpu_irradiance.light_sums`` (V (P, 3), Σ H (P,)), float32 on the GPU.

        rows: the state's beams that may reach the points (e.g. culled by its hierarchy to
        their box); default: the flat box test. receiver: the points' receiver (its index in
        ``state.receivers``; one for all, or one per point), for the state's underwater
        shadows: the CPU's ``blocked_below = state.reach.corner_heights(rows, receiver)`` with
        the bias of ``shadows.reach_bias`` of that receiver's points; None, or a state without ``reach``: no
        underwater shadows. Work is split into dispatches whose textures fit the GPU's limits:
        one receiver at a time, points in chunks of ``MAX_POINTS``, one beam texture at a time
        (sums add up), halving a dispatch whose candidate list would outgrow ``MAX_LIST``.
        medium: a ``core.medium.Medium`` absorbing along the beams; non-clear, the sums are per
        channel (V (P, 3, 3), Σ H (P, 3)) as ``cpu_irradiance.light_sums``'s with a medium.
        """
        positions = np.asarray(positions, dtype=np.float64)
        medium = None if medium is None or medium.clear else medium
        if medium is None:
            vectors, density = np.zeros((len(positions), 3)), np.zeros(len(positions))
        else:
            vectors, density = np.zeros((len(positions), 3, 3)), np.zeros((len(positions), 3))
        if not len(positions) or not len(state.beams):
            return vectors, density
        if rows is None:
            rows = beams_reaching_rows(state.beams, positions)
        rows = np.asarray(rows, dtype=np.int64)
        groups = [(None, np.arange(len(positions)))]
        if receiver is not None and state.reach is not None:
            ids = np.broadcast_to(np.asarray(receiver, dtype=np.int64), (len(positions),))
            groups = [(int(k), np.flatnonzero(ids == k)) for k in np.unique(ids)]  # a handful of receivers
        for rid, members in groups:
            bias = shadows.reach_bias(positions[members])
            for p0 in range(0, len(members), MAX_POINTS):
                points = members[p0:p0 + MAX_POINTS]
                for start, stop, texture in frame_gpu(state).beam_chunks():
                    mine = rows[(rows >= start) & (rows < stop)]
                    if not len(mine):
                        continue
                    for v, h, index in self._dispatch(state.beams, mine, start, texture, positions[points],
                                                      shadow=None if rid is None else (rid, bias),
                                                      medium=medium):
                        vectors[points[index]] += v  # a dispatch's points are distinct
                        density[points[index]] += h
        return vectors, density

    def _dispatch(self, beams, rows, start, texture, positions, index=None, shadow=None, medium=None):
        """Yield (V, ΣH, index) for ``positions[index]`` against beams ``rows`` (in a texture whose
        first beam is ``start``), from one dispatch or two halves; ``shadow``: (receiver, bias)
        for the underwater shadows, or None; ``medium``: a non-clear ``Medium`` (per-channel sums)."""
        import gpu

        index = np.arange(len(positions)) if index is None else index
        if len(index) == 0:
            return
        bins = bin_points(beams.subset(rows), positions[index], prefiltered=True)
        if len(bins.cell_beams) > MAX_LIST and len(index) > 1:
            half = len(index) // 2
            yield from self._dispatch(beams, rows, start, texture, positions, index[:half], shadow, medium)
            yield from self._dispatch(beams, rows, start, texture, positions, index[half:], shadow, medium)
            return
        if len(bins.cell_beams) == 0:
            return
        count = len(index)
        samples = pack_points(positions[index])
        height = samples.shape[0]
        inputs = {"sample_pos": resources.texture(samples),
                  "sample_cell": resources.texture(pack_ints(bins.point_cell)),
                  "cell_start": resources.texture(pack_ints(bins.cell_start)),
                  "cell_beams": resources.texture(pack_ints(rows[bins.cell_beams] - start))}
        out = resources.empty_texture(LIST_WIDTH, height)
        extra = [] if medium is None else [resources.empty_texture(LIST_WIDTH, height) for _ in range(2)]
        program = shaders.gather(shadow is not None) if medium is None else gather_medium(shadow is not None)
        program.bind()
        program.set("sample_count", count)
        if medium is not None:
            program.set("extinction", tuple(float(v) for v in medium.extinction))
            program.set("out_acc_g", extra[0])
            program.set("out_acc_b", extra[1])
        if shadow is not None:
            program.set("receiver", float(shadow[0]))
            program.set("reach_bias", float(shadow[1]))
        program.set("beams", texture)
        for name, tex in inputs.items():
            program.set(name, tex)
        program.set("out_acc", out)
        gpu.compute.dispatch(program.shader, LIST_WIDTH // 64, height, 1)
        acc = unpack_rows(resources.read_texture(out, height, LIST_WIDTH), count).astype(np.float64)
        if medium is None:
            yield acc[:, :3], acc[:, 3], index
            return
        accs = [acc] + [unpack_rows(resources.read_texture(t, height, LIST_WIDTH), count).astype(np.float64)
                        for t in extra]
        per_channel = np.stack(accs, axis=1)  # (n, 3 channels, 4)
        yield per_channel[:, :, :3], per_channel[:, :, 3], index


def gather_medium(reach=False):
    """The UV gather built with ``MEDIUM`` (``gpu_shaders/gather_comp.glsl``): per-channel sums
    weighted by exp(−extinction·L) into ``out_acc`` (R), ``out_acc_g``, ``out_acc_b``."""
    def make():
        spec = shaders._beam_spec("UV gather (medium)", reach)
        spec.info.define("MEDIUM", "1")
        spec.push("INT", "sample_count")
        spec.push("VEC3", "extinction")
        if reach:
            spec.push("FLOAT", "receiver")
        for slot, name in enumerate(("beams", "sample_pos", "sample_cell", "cell_start", "cell_beams")):
            spec.sampler(slot, "FLOAT_2D", name)
        for slot, name in enumerate(("out_acc", "out_acc_g", "out_acc_b")):
            spec.image(slot, "RGBA32F", "FLOAT_2D", name, {"WRITE"})
        spec.info.local_group_size(64, 1)
        spec.info.compute_source(shaders._beam_source("gather_comp"))
        return spec
    return shaders._cached(("gather_medium", reach), make)


def light_sums_gpu(beams, positions, medium=None):
    """``GatherPass.light_sums`` for a bare ``BeamSet`` (tests, benchmarks)."""
    from ..core.frame_state import FrameState

    return GatherPass().light_sums(FrameState.for_beams(beams), positions, medium=medium)


def irradiance_at_points_gpu(beams, positions, normals, mode="vector", medium=None):
    """The GPU twin of ``cpu_irradiance.irradiance_at_points``: RGB irradiance (P, 3), W/m²."""
    vectors, density = light_sums_gpu(beams, positions, medium)
    return resolve_irradiance(beams, vectors, density, normals, mode)

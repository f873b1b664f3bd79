"""GPU light sums at arbitrary receiver points (UV-space bakes): a compute-shader gather
over the candidate beams that ``core.cpu_irradiance.bin_points`` lists per cell."""

import numpy as np

from ..core.cpu_irradiance import bin_points, resolve_irradiance
from . import resources
from .packing import LIST_WIDTH, pack_beams, pack_ints, pack_points, unpack_rows


MAX_POINTS = 1 << 24  # samples per dispatch (their textures stay under 16384 rows)
MAX_BEAMS = 1 << 23  # beams per dispatch (BEAM_TEXELS × 8 M texels < 4095 × 16384)
MAX_LIST = LIST_WIDTH * 16000  # candidate-list entries per dispatch


def light_sums_gpu(beams, positions):
    """Same result as ``cpu_irradiance.light_sums`` (V (P, 3), Σ H (P,)), float32 on the GPU.

    Work is split into dispatches whose textures fit the GPU's limits: points in chunks of
    ``MAX_POINTS``, beams in chunks of ``MAX_BEAMS`` (sums add up across chunks), halving a
    chunk whose candidate list would outgrow ``MAX_LIST``.
    """
    positions = np.asarray(positions, dtype=np.float64)
    vectors, density = np.zeros((len(positions), 3)), np.zeros(len(positions))
    for p0 in range(0, len(positions), MAX_POINTS):
        points = slice(p0, min(p0 + MAX_POINTS, len(positions)))
        for b0 in range(0, len(beams), MAX_BEAMS):
            part = beams.subset(slice(b0, min(b0 + MAX_BEAMS, len(beams))))
            for v, h, rows in _dispatch(part, positions[points]):
                vectors[points][rows] += v
                density[points][rows] += h
    return vectors, density


def _dispatch(beams, positions, rows=None):
    """Yield (V, ΣH, rows) for ``positions[rows]`` from one gather dispatch (or two halves)."""
    import gpu

    rows = np.arange(len(positions)) if rows is None else rows
    if len(rows) == 0 or len(beams) == 0:
        return
    bins = bin_points(beams, positions[rows])
    if len(bins.cell_beams) > MAX_LIST and len(rows) > 1:
        half = len(rows) // 2
        yield from _dispatch(beams, positions, rows[:half])
        yield from _dispatch(beams, positions, rows[half:])
        return
    if len(bins.beams) == 0 or len(bins.cell_beams) == 0:
        return
    count = len(rows)
    samples = pack_points(positions[rows])
    height = samples.shape[0]
    keep = [resources.texture(pack_beams(bins.beams)), resources.texture(samples),
            resources.texture(pack_ints(bins.point_cell)), resources.texture(pack_ints(bins.cell_start)),
            resources.texture(pack_ints(bins.cell_beams))]
    out = gpu.types.GPUTexture((LIST_WIDTH, height), format="RGBA32F")
    shader = resources.gather_shader()
    shader.bind()
    shader.uniform_int("sample_count", count)
    for name, tex in zip(("beams", "sample_pos", "sample_cell", "cell_start", "cell_beams"), keep):
        shader.uniform_sampler(name, tex)
    shader.image("out_acc", out)
    gpu.compute.dispatch(shader, LIST_WIDTH // 64, height, 1)
    acc = unpack_rows(resources.read_texture(out, height, LIST_WIDTH), count).astype(np.float64)
    yield acc[:, :3], acc[:, 3], rows


def irradiance_at_points_gpu(beams, positions, normals, mode="vector"):
    """The GPU twin of ``cpu_irradiance.irradiance_at_points``: RGB irradiance (P, 3), W/m²."""
    vectors, density = light_sums_gpu(beams, positions)
    return resolve_irradiance(beams, vectors, density, normals, mode)

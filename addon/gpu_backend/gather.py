"""GPU light sums at arbitrary receiver points (UV-space bakes): a compute-shader gather
over the candidate beams that ``core.cpu_irradiance.bin_points`` lists per cell."""

import numpy as np

from ..core.cpu_irradiance import bin_points, resolve_irradiance
from . import resources
from .packing import LIST_WIDTH, pack_beams, pack_ints, pack_points, unpack_rows


def light_sums_gpu(beams, positions):
    """Same result as ``cpu_irradiance.light_sums`` (V (P, 3), Σ H (P,)), float32 on the GPU."""
    import gpu

    positions = np.asarray(positions, dtype=np.float64)
    count = len(positions)
    if count == 0 or len(beams) == 0:
        return np.zeros((count, 3)), np.zeros(count)
    bins = bin_points(beams, positions)
    if len(bins.beams) == 0 or len(bins.cell_beams) == 0:
        return np.zeros((count, 3)), np.zeros(count)
    samples = pack_points(positions)
    rows = samples.shape[0]
    keep = [resources.texture(pack_beams(bins.beams)), resources.texture(samples),
            resources.texture(pack_ints(bins.point_cell)), resources.texture(pack_ints(bins.cell_start)),
            resources.texture(pack_ints(bins.cell_beams))]
    out = gpu.types.GPUTexture((LIST_WIDTH, rows), format="RGBA32F")
    shader = resources.gather_shader()
    shader.bind()
    shader.uniform_int("sample_count", count)
    for name, tex in zip(("beams", "sample_pos", "sample_cell", "cell_start", "cell_beams"), keep):
        shader.uniform_sampler(name, tex)
    shader.image("out_acc", out)
    gpu.compute.dispatch(shader, LIST_WIDTH // 64, rows, 1)
    acc = unpack_rows(resources.read_texture(out, rows, LIST_WIDTH), count).astype(np.float64)
    return acc[:, :3], acc[:, 3]


def irradiance_at_points_gpu(beams, positions, normals, mode="vector"):
    """The GPU twin of ``cpu_irradiance.irradiance_at_points``: RGB irradiance (P, 3), W/m²."""
    vectors, density = light_sums_gpu(beams, positions)
    return resolve_irradiance(beams, vectors, density, normals, mode)

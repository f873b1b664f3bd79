"""Water as a medium on the GPU (needs Blender ≥ 5.2's gpu): the UV gather's absorption against
the analytic exp(−σ·L) under flat water and against the CPU point kernel under waves; the shafts
pass against the CPU single-scattering integral (``core.medium.shaft_radiance``)."""

import math

import numpy as np
import pytest

from addon.core.cpu_irradiance import irradiance_at_points
from addon.core.medium import check_medium
from helpers import IOR, field_beams, rel_l1, sun, sun_to_light
from reference.height_fields import WaveField

pytestmark = pytest.mark.gpu

EXTENT = (-2.0, 2.0, -2.0, 2.0)
SIGMA = np.array([0.45, 0.07, 0.02])


@pytest.fixture(scope="module")
def gather():
    from addon.gpu_backend import gather, require_gpu

    require_gpu()
    return gather


def test_gpu_gather_absorption_on_flat_water(gather):
    """Floor 1.5 m under flat water, sun 40°: each channel within 0.5% of the clear value times
    exp(−σ·depth/cos θ_t) (analytic), in both modes."""
    beams = field_beams(WaveField.flat(), EXTENT, 21, sun(sun_to_light(40.0), 2.0, (1.0, 0.5, 0.25)))
    g = np.linspace(-0.4, 0.4, 17)
    x, y = np.meshgrid(g, g)
    points = np.stack([x.ravel(), y.ravel(), np.full(x.size, -1.5)], axis=1)
    normals = np.tile([0, 0, 1.0], (len(points), 1))
    cos_t = math.sqrt(1.0 - (math.sin(math.radians(40.0)) / IOR) ** 2)
    for mode in ("vector", "intensity"):
        clear = gather.irradiance_at_points_gpu(beams, points, normals, mode)
        absorbed = gather.irradiance_at_points_gpu(beams, points, normals, mode, medium=check_medium(SIGMA))
        expected = clear * np.exp(-SIGMA * 1.5 / cos_t)[None, :]
        assert np.all(clear > 0)
        assert np.max(np.abs(absorbed / expected - 1.0)) < 5e-3


def test_gpu_gather_absorption_matches_cpu_under_waves(gather):
    """Waves, tilted receivers, coloured medium: GPU per-channel irradiance against the CPU kernel,
    rel-L1 ≤ 1% per channel (float32 against float64)."""
    field = WaveField([0.02, 0.015], [9.0, -4.0], [3.0, 9.0], [0.3, 1.1])
    beams = field_beams(field, EXTENT, 50, sun(sun_to_light(25.0, 30.0)))
    rng = np.random.default_rng(3)
    points = np.column_stack([rng.uniform(-0.6, 0.6, (2000, 2)), rng.uniform(-1.5, -0.3, 2000)])
    normals = rng.normal(size=(2000, 3)) + [0, 0, 2.0]
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    medium = check_medium(SIGMA, (0.05, 0.05, 0.05))
    gpu = gather.irradiance_at_points_gpu(beams, points, normals, "vector", medium=medium)
    cpu = irradiance_at_points(beams, points, normals, "vector", medium=medium)
    for c in range(3):
        assert rel_l1(gpu[:, c], cpu[:, c]) <= 1e-2
    assert np.all(np.isfinite(gpu))

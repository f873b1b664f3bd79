"""Absorption in the GPU footprint splat (``integrate_texels_gpu(medium=…)``, issue 23): flat water
against the analytic exp(−σ·L); waves, a floor and a tilted wall against the absorbed point kernel
averaged over each texel (an independent reference) and beside the CPU exact path; `bake --backend
gpu --absorption` through the CLI within 0.5% of exp(−σ·L)."""

import math

import numpy as np
import pytest
from fuzz.contract import read_exr
from test_bake_cli import scenes  # noqa: F401
from test_footprints import floor, quad_receiver
from test_medium_exact import _texel_points
from test_optics import fresnel_angles

from addon.core.receivers.cpu_irradiance import irradiance_at_points
from addon.core.receivers.footprints import integrate_texels
from addon.core.water.medium import check_medium, integrate_texels_absorbed
from conftest import run_blender
from helpers import IOR, field_beams, rel_l1, sun, sun_to_light
from reference.height_fields import WaveField

pytestmark = pytest.mark.gpu

EXTENT = (-2.0, 2.0, -2.0, 2.0)
SIGMA = np.array([0.45, 0.07, 0.02])


@pytest.fixture(scope="module")
def splat():
    from addon.gpu_backend import footprints_gpu, require_gpu

    require_gpu()
    return footprints_gpu.integrate_texels_gpu


def test_gpu_exact_absorbs_exp_minus_sigma_l_on_flat_water(splat):
    """Floor 1.5 m under flat water, sun 40°: every covered texel per channel within 0.5% of the
    GPU's clear texel times exp(−σ·1.5/cos θ_t) (parallel rays: L is the same over a footprint,
    so only float32 rounding remains; asserted ≤ 1e-5), and the clear channel is today's splat."""
    beams = field_beams(WaveField.flat(), EXTENT, 21, sun(sun_to_light(40.0)))
    receiver = floor(-0.5, 0.5, -0.5, 0.5, -1.5)
    clear = splat(beams, *receiver, 16, 16)
    absorbed = splat(beams, *receiver, 16, 16, medium=check_medium(SIGMA))
    cos_t = math.sqrt(1.0 - (math.sin(math.radians(40.0)) / IOR) ** 2)
    lit = clear.irradiance > 0
    assert lit.all() and absorbed.irradiance.shape == (256, 3)
    expected = clear.irradiance[lit, None] * np.exp(-SIGMA * 1.5 / cos_t)[None, :]
    assert np.max(np.abs(absorbed.irradiance[lit] / expected - 1.0)) < 1e-5
    assert np.array_equal(splat(beams, *receiver, 16, 16, medium=check_medium(0.0)).irradiance, clear.irradiance)


def test_gpu_exact_absorption_matches_the_point_kernel_under_waves(splat):
    """Waves, a floor and a 61° slope, coloured medium: per texel the GPU's absorbed share against the
    absorbed point kernel's share over 6×6 points per texel, rel-L1 ≤ 0.1% per channel (measured
    ≤ 2.1e-4, red on the slope; the CPU exact path's 5.1e-4), and beside the CPU exact path's texels
    within 0.2% rel-L1 (measured ≤ 4.3e-4: the CPU weighs each clipped footprint by L at its
    centroid, the GPU each piece by the footprint's affine L)."""
    field = WaveField([0.02, 0.015], [9.0, -4.0], [3.0, 9.0], [0.3, 1.1])
    beams = field_beams(field, EXTENT, 60, sun(sun_to_light(25.0, 30.0)))
    medium = check_medium(SIGMA, 0.05)
    tilt = np.array([0.0, -1.1, 0.6]) / math.hypot(1.1, 0.6)
    wall = quad_receiver([[-0.5, -0.5, -1.4], [0.5, -0.5, -1.4], [0.5, 0.1, -0.3], [-0.5, 0.1, -0.3]],
                         [[0, 0], [1, 0], [1, 1], [0, 1]], tilt)
    res, sub = 12, 6
    for receiver in (floor(-0.5, 0.5, -0.5, 0.5, -1.2), wall):
        gpu = splat(beams, *receiver, res, res, medium=medium).irradiance
        gpu_clear = splat(beams, *receiver, res, res).irradiance
        cpu = integrate_texels_absorbed(beams, *receiver, res, res, medium).irradiance
        clear = integrate_texels(beams, *receiver, res, res).irradiance
        points, normals = _texel_points(receiver, res, sub)
        sampled = irradiance_at_points(beams, points, normals, medium=medium).reshape(res, sub, res, sub, 3)
        sampled_clear = irradiance_at_points(beams, points, normals).reshape(res, sub, res, sub, 3)
        share = sampled.sum(axis=(1, 3)).reshape(-1, 3) / np.maximum(sampled_clear.sum(axis=(1, 3)).reshape(-1, 3),
                                                                   1e-300)
        lit = clear > 0.01 * clear.max()
        assert lit.sum() > 50 and np.all(np.isfinite(gpu))
        for c in range(3):
            assert rel_l1(gpu[lit, c], gpu_clear[lit] * share[lit, c]) <= 1e-3
            assert rel_l1(gpu[lit, c], cpu[lit, c]) <= 2e-3


def test_cli_bake_gpu_exact_absorption(scenes, tmp_path):  # noqa: F811
    """`bake --backend gpu --integration exact --absorption 0.45,0.07,0.02` on tests/scenes' flat
    water (sun 2 W/m² 30°, colour (1, 0.9, 0.8), floor 1 m down): every floor texel per channel
    within 0.5% of the clear closed form × exp(−σ·1 m/cos θₜ), the GPU splat doing it (no CPU
    fallback: the bake's backend is recorded as gpu)."""
    import json

    t, theta_t = fresnel_angles(math.radians(30.0), IOR)
    expected = 2.0 * math.cos(math.radians(30.0)) * t * np.array([1.0, 0.9, 0.8]) * np.exp(-SIGMA / math.cos(theta_t))
    result = run_blender("--command", "caustic_volumes", "bake", scenes / "flat.blend", "--frames", "1", "--out",
                         tmp_path, "--resolution", "8", "--backend", "gpu", "--integration", "exact",
                         "--absorption", "0.45,0.07,0.02", timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    assert np.allclose(read_exr(tmp_path / "Floor" / "0001.exr"), expected, rtol=5e-3)
    assert "gpu" in json.dumps(json.loads((tmp_path / "bake.json").read_text()).get("backend", ""))

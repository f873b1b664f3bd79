"""Absorption in the exact texel integration (``medium.integrate_texels_absorbed``, the centroid
weight of ``footprints.integrate_texels``): flat water against the analytic exp(−σ·L), waves and a
tilted wall against the absorbed point kernel averaged over each texel."""

import math

import numpy as np
from test_footprints import floor, quad_receiver

from addon.core.receivers.cpu_irradiance import irradiance_at_points
from addon.core.receivers.footprints import integrate_texels
from addon.core.water.medium import check_medium, integrate_texels_absorbed
from helpers import IOR, field_beams, rel_l1, sun, sun_to_light
from reference.height_fields import WaveField

EXTENT = (-2.0, 2.0, -2.0, 2.0)
SIGMA = np.array([0.45, 0.07, 0.02])


def test_exact_integration_absorbs_exp_minus_sigma_l_on_flat_water():
    """Floor 1.5 m under flat water, sun 40°: every covered texel per channel within 0.5% of the
    clear texel times exp(−σ·1.5/cos θ_t) (analytic; in fact to rounding), and a grey medium
    takes one integration."""
    beams = field_beams(WaveField.flat(), EXTENT, 21, sun(sun_to_light(40.0)))
    receiver = floor(-0.5, 0.5, -0.5, 0.5, -1.5)
    clear = integrate_texels(beams, *receiver, 16, 16)
    absorbed = integrate_texels_absorbed(beams, *receiver, 16, 16, check_medium(SIGMA))
    cos_t = math.sqrt(1.0 - (math.sin(math.radians(40.0)) / IOR) ** 2)
    lit = clear.irradiance > 0
    assert lit.all()
    expected = clear.irradiance[lit, None] * np.exp(-SIGMA * 1.5 / cos_t)[None, :]
    assert np.max(np.abs(absorbed.irradiance[lit] / expected - 1.0)) < 5e-3
    assert np.max(np.abs(absorbed.irradiance[lit] / expected - 1.0)) < 1e-9
    grey = integrate_texels_absorbed(beams, *receiver, 16, 16, check_medium(0.3))
    assert grey.pairs == clear.pairs and np.allclose(grey.irradiance[:, 0], grey.irradiance[:, 2])


def test_exact_integration_absorption_matches_the_point_kernel_under_waves():
    """Waves, a floor and a tilted wall, coloured medium: per texel, the exact bake's absorbed share
    (absorbed / clear texel) against the absorbed point kernel's share over 6×6 points per texel,
    rel-L1 ≤ 0.5% per channel (the centroid value of L: second order; measured ≤ 3e-4)."""
    field = WaveField([0.02, 0.015], [9.0, -4.0], [3.0, 9.0], [0.3, 1.1])
    beams = field_beams(field, EXTENT, 60, sun(sun_to_light(25.0, 30.0)))
    medium = check_medium(SIGMA, 0.05)
    tilt = np.array([0.0, -1.1, 0.6]) / math.hypot(1.1, 0.6)  # the slope's upward normal, lit from +y
    wall = quad_receiver([[-0.5, -0.5, -1.4], [0.5, -0.5, -1.4], [0.5, 0.1, -0.3], [-0.5, 0.1, -0.3]],
                         [[0, 0], [1, 0], [1, 1], [0, 1]], tilt)
    res, sub = 12, 6
    for receiver in (floor(-0.5, 0.5, -0.5, 0.5, -1.2), wall):
        absorbed = integrate_texels_absorbed(beams, *receiver, res, res, medium).irradiance
        clear = integrate_texels(beams, *receiver, res, res).irradiance
        points, normals = _texel_points(receiver, res, sub)
        sampled = irradiance_at_points(beams, points, normals, medium=medium).reshape(res, sub, res, sub, 3)
        sampled_clear = irradiance_at_points(beams, points, normals).reshape(res, sub, res, sub, 3)
        total = np.maximum(sampled_clear.sum(axis=(1, 3)).reshape(-1, 3), 1e-300)
        share = sampled.sum(axis=(1, 3)).reshape(-1, 3) / total
        lit = clear > 0.01 * clear.max()
        assert lit.sum() > 50
        for c in range(3):
            assert rel_l1(absorbed[lit, c], clear[lit] * share[lit, c]) <= 5e-3


def _texel_points(receiver, res, sub):
    """Points (res·sub)² on a two-triangle quad receiver at the UV grid's sub-texel centres,
    ordered (v texel, v sub, u texel, u sub), and its normals."""
    _, pos, nrm = receiver
    corners = np.array([pos[0][0], pos[0][1], pos[0][2], pos[1][2]])  # uv (0,0), (1,0), (1,1), (0,1)
    f = (np.arange(res * sub) + 0.5) / (res * sub)
    vv, uu = np.meshgrid(f, f, indexing="ij")
    u, v = uu.ravel()[:, None], vv.ravel()[:, None]
    p = (1 - u) * (1 - v) * corners[0] + u * (1 - v) * corners[1] + u * v * corners[2] + (1 - u) * v * corners[3]
    return p, np.broadcast_to(nrm[0][0], p.shape)

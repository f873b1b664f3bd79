"""Water as a medium: the checks, Blender's volume nodes, and absorption along the beams in the
CPU point kernel against the analytic exp(−σ·L) under flat water (PHYSICS.md, "Water as a medium")."""

import math

import numpy as np
import pytest

from addon.core.errors import CausticInputError
from addon.core.receivers.cpu_irradiance import irradiance_at_points
from addon.core.water.medium import (
    CLEAR,
    PURE_WATER_ABSORPTION,
    check_medium,
    henyey_greenstein,
    medium_from_material,
    medium_warnings,
    unlit_by_medium,
)
from helpers import IOR, field_beams, sun, sun_to_light
from reference.height_fields import WaveField

EXTENT = (-2.0, 2.0, -2.0, 2.0)
SIGMA = np.array([0.45, 0.07, 0.02])  # pure water, 1/m


def flat_floor(tilt, depth, n=21, colour=(1.0, 0.5, 0.25)):
    beams = field_beams(WaveField.flat(), EXTENT, n, sun(sun_to_light(tilt), 2.0, colour))
    g = np.linspace(-0.4, 0.4, 17)
    x, y = np.meshgrid(g, g)
    points = np.stack([x.ravel(), y.ravel(), np.full(x.size, -depth)], axis=1)
    return beams, points


@pytest.mark.parametrize("tilt", [0.0, 40.0])
@pytest.mark.parametrize("mode", ["vector", "intensity"])
def test_absorption_on_flat_water_is_exp_minus_sigma_l(tilt, mode):
    """A floor 1.5 m down: each channel is the clear-water value times exp(−σ·L),
    L = depth/cos θ_t (Snell), within 0.5% (analytic; the kernel is exact here)."""
    depth = 1.5
    beams, points = flat_floor(tilt, depth)
    normals = np.tile([0, 0, 1.0], (len(points), 1))
    clear = irradiance_at_points(beams, points, normals, mode=mode)
    medium = check_medium(SIGMA)
    absorbed = irradiance_at_points(beams, points, normals, mode=mode, medium=medium)
    cos_t = math.sqrt(1.0 - (math.sin(math.radians(tilt)) / IOR) ** 2)
    expected = clear * np.exp(-SIGMA * depth / cos_t)[None, :]
    assert np.all(clear > 0)
    assert np.max(np.abs(absorbed / expected - 1.0)) < 5e-3
    assert np.max(np.abs(absorbed / expected - 1.0)) < 1e-9  # in fact exact
    # red falls first: the caustic turns cyan with depth
    assert (absorbed[:, 0] / clear[:, 0]).max() < (absorbed[:, 2] / clear[:, 2]).min()


def test_scattering_leaves_the_beam_too():
    """σ_t = σ_a + σ_s attenuates the caustic (single scattering: scattered light leaves the beam)."""
    beams, points = flat_floor(0.0, 1.0)
    normals = np.tile([0, 0, 1.0], (len(points), 1))
    clear = irradiance_at_points(beams, points, normals)
    both = irradiance_at_points(beams, points, normals, medium=check_medium(0.1, 0.2))
    assert np.allclose(both, clear * math.exp(-0.3), rtol=1e-9)


def test_clear_medium_is_bit_for_bit_today():
    """A clear medium (defaults) gives exactly the bytes of no medium at all."""
    beams = field_beams(WaveField([0.02], [7.0], [3.0]), EXTENT, 31, sun(sun_to_light(20.0)))
    g = np.linspace(-0.5, 0.5, 23)
    x, y = np.meshgrid(g, g)
    points = np.stack([x.ravel(), y.ravel(), np.full(x.size, -0.8)], axis=1)
    normals = np.tile([0, 0.3, 0.95], (len(points), 1))
    a = irradiance_at_points(beams, points, normals)
    b = irradiance_at_points(beams, points, normals, medium=CLEAR)
    assert a.tobytes() == b.tobytes()


def test_waves_absorb_per_beam_path():
    """Under waves with a grey medium, absorption only dims: 0 < E_medium ≤ E_clear·exp(−σ·depth)
    (every path is at least as long as the depth below the lowest wave) and ≥ E_clear·exp(−σ·L_max)."""
    field = WaveField([0.03], [6.0], [2.0])
    beams = field_beams(field, EXTENT, 41, sun(sun_to_light(15.0)))
    g = np.linspace(-0.5, 0.5, 21)
    x, y = np.meshgrid(g, g)
    points = np.stack([x.ravel(), y.ravel(), np.full(x.size, -1.0)], axis=1)
    normals = np.tile([0, 0, 1.0], (len(points), 1))
    clear = irradiance_at_points(beams, points, normals)[:, 0]
    dim = irradiance_at_points(beams, points, normals, medium=check_medium(0.5))[:, 0]
    lit = clear > 0
    low = math.exp(-0.5 * (1.0 + 0.03) / 0.9)  # refracted rays are within ~25° of vertical here
    assert np.all(dim[lit] <= clear[lit] * math.exp(-0.5 * 0.97) * (1 + 1e-12))
    assert np.all(dim[lit] >= clear[lit] * low)


@pytest.mark.parametrize("kwargs, word", [
    ({"absorption": (-0.1, 0, 0)}, "absorption"),
    ({"absorption": (math.nan, 0, 0)}, "absorption"),
    ({"scattering": math.inf}, "scattering"),
    ({"absorption": (0.1, 0.2)}, "absorption"),
    ({"scattering": (0.1, 0.2, 0.3, 0.4)}, "scattering"),
    ({"absorption": "red"}, "absorption"),
    ({"anisotropy": 1.0}, "anisotropy"),
    ({"anisotropy": -1.5}, "anisotropy"),
    ({"anisotropy": math.nan}, "anisotropy"),
])
def test_bad_settings_are_refused_in_one_line(kwargs, word):
    with pytest.raises(CausticInputError) as error:
        check_medium(**kwargs)
    message = str(error.value)
    assert word in message and "\n" not in message


def test_defaults_are_clear_water():
    medium = check_medium()
    assert medium.clear and not medium.scatters and medium == CLEAR
    assert check_medium(PURE_WATER_ABSORPTION).absorption == PURE_WATER_ABSORPTION


def test_volume_nodes_as_cycles_defines_them():
    """Volume Absorption: σ_a = ρ·(1 − c); Principled Volume: σ_s = ρ·c, σ_a = ρ·(1 − c)·(1 − √a)
    (Cycles' svm_node_principled_volume)."""
    m = medium_from_material("ShaderNodeVolumeAbsorption", (0.2, 0.9, 1.0), 0.5)
    assert np.allclose(m.absorption, (0.4, 0.05, 0.0)) and not m.scatters
    p = medium_from_material("ShaderNodeVolumePrincipled", (0.5, 0.5, 0.5), 2.0, (0.0, 0.25, 1.0), 0.8)
    assert np.allclose(p.absorption, (1.0, 0.5, 0.0)) and np.allclose(p.scattering, 1.0) and p.anisotropy == 0.8
    with pytest.raises(CausticInputError, match="density"):
        medium_from_material("ShaderNodeVolumeAbsorption", (0.5, 0.5, 0.5), -1.0)
    with pytest.raises(CausticInputError, match="ShaderNodeEmission"):
        medium_from_material("ShaderNodeEmission", (0.5, 0.5, 0.5), 1.0)


def test_henyey_greenstein_is_normalised():
    """∫ p dω = 1 over the sphere for several g (midpoint rule in cos θ), and g = 0 is 1/4π."""
    mu = (np.arange(200_000) + 0.5) / 100_000 - 1.0
    for g in (-0.7, 0.0, 0.5, 0.85):
        assert abs(np.sum(henyey_greenstein(mu, g)) * 2 * math.pi * 1e-5 - 1.0) < 1e-4
    assert np.allclose(henyey_greenstein(mu[:5], 0.0), 1 / (4 * math.pi))


def test_a_dense_medium_warns_with_the_reason():
    """A receiver 3 m below water whose medium leaves < 1e-6 in every channel gets a warning
    naming it and the metres; clear water or a shallow receiver gets none."""
    dense = check_medium((6.0, 6.0, 6.0))
    warning = unlit_by_medium(dense, -0.05, "Floor", -3.0)
    assert warning.startswith("Floor:") and "2.95 m" in warning
    assert unlit_by_medium(CLEAR, -0.05, "Floor", -3.0) is None
    assert unlit_by_medium(dense, -0.05, "Floor", -1.0) is None
    assert unlit_by_medium(check_medium(PURE_WATER_ABSORPTION), -0.05, "Floor", -3.0) is None


def test_frame_warnings_name_the_dark_receivers():
    """``medium_warnings`` over a frame's receivers: only the deep one, under a dense medium."""
    from addon.core.scene_data import ReceiverMesh

    beams = field_beams(WaveField.flat(), EXTENT, 5, sun(sun_to_light(0.0)))

    def floor(name, z):
        corners = np.array([[[-1, -1, z], [1, -1, z], [0, 1, z]]], float)
        return ReceiverMesh(name, np.zeros((1, 3, 2)), corners, np.tile([0, 0, 1.0], (1, 3, 1)), np.ones(3))

    receivers = [floor("Shallow", -0.5), floor("Deep", -4.0)]
    warnings = medium_warnings(check_medium(5.0), beams, receivers)
    assert len(warnings) == 1 and warnings[0].startswith("Deep:")
    assert medium_warnings(CLEAR, beams, receivers) == []

"""The baked volume (issue 23, ``core.water.volume_grid``): the fluence in the water on a voxel grid.

References: flat water's analytic fluence E⊥·e^{−σ_t·depth/cos θ_t} (PHYSICS.md), and under waves
the point kernel's light vector V = Σ E⊥·(−d̂) (``cpu_irradiance.light_sums``, its own code): per
point |V| ≤ φ ≤ |V|/cos α, α the widest angle between the beams at the point and V (so φ = |V|
where they are parallel), and V_z = Σ H, the kernel's horizontal flux density."""

import math

import numpy as np
from test_footprints import floor

from addon.core.frame_state import FrameState
from addon.core.receivers.cpu_irradiance import light_sums
from addon.core.scene_data import ReceiverMesh
from addon.core.water.medium import check_medium
from addon.core.water.volume_grid import bake_volume, fluence_at_points, grid_layout
from helpers import IOR, field_beams, sun, sun_to_light
from reference.height_fields import WaveField

EXTENT = (-2.0, 2.0, -2.0, 2.0)
SIGMA = np.array([0.45, 0.07, 0.02])


def test_flat_water_fluence_is_analytic_per_voxel():
    """Sun 40°, strength 2, colour (1, 0.9, 0.8), coloured medium, floor 1.5 m down: every voxel
    centre of the baked grid (10 cm) whose column lies in the lit water, away from its edges,
    equals S·cos θᵢ·T/cos θₜ·colour·exp(−σ_t·depth/cos θₜ) to 1e-9 (and no voxel exceeds it)."""
    tilt = math.radians(40.0)
    beams = field_beams(WaveField.flat(), EXTENT, 24, sun(sun_to_light(40.0), 2.0, (1.0, 0.9, 0.8)))
    state = FrameState.from_arrays(beams, [ReceiverMesh("Floor", *floor(-1.0, 1.0, -1.0, 1.0, -1.5))])
    state.medium = medium = check_medium(SIGMA, 0.05)
    grid = bake_volume(state, 0.1)
    cos_t = math.sqrt(1.0 - (math.sin(tilt) / IOR) ** 2)
    rs = (math.cos(tilt) - IOR * cos_t) / (math.cos(tilt) + IOR * cos_t)
    rp = (cos_t - IOR * math.cos(tilt)) / (cos_t + IOR * math.cos(tilt))
    e_normal = 2.0 * math.cos(tilt) * (1 - 0.5 * (rs * rs + rp * rp)) / cos_t
    centres = grid.centres()
    depth = -centres[:, 2]
    shift = depth * math.sqrt(1.0 - cos_t ** 2) / cos_t  # the light moves toward −x with depth
    inner = ((np.abs(centres[:, 0] + shift) < 1.9) & (np.abs(centres[:, 1]) < 1.9) & (depth > 1e-3))
    assert inner.sum() > 1000 and grid.voxel == 0.1
    expected = (e_normal * np.array([1.0, 0.9, 0.8])[None, :]
                * np.exp(-np.outer(depth, medium.extinction) / cos_t))
    phi = grid.fluence.reshape(-1, 3)
    assert np.allclose(phi[inner], expected[inner], rtol=1e-9)
    assert np.all(phi <= expected * (1 + 1e-9) + 1e-12)
    assert np.all(phi[depth < -1e-6] == 0.0)  # above the water: none
    # σ_s·φ/4π, the emission the link wires up
    assert np.allclose(grid.scatter(medium).reshape(-1, 3)[inner], expected[inner] * 0.05 / (4 * math.pi))


def test_fluence_under_waves_against_the_point_kernels_light_vector():
    """Waves, sun 25°: at 2000 points between 0.05 and 3 m deep (past the first foci), clear and coloured media,
    |V| ≤ φ ≤ |V|/cos α per point and channel (α: the widest angle between the beams holding it
    and V, bounded here by the beams' own direction spread), with |V| < φ somewhere (crossing beams)
    and Σ φ·|d_z| ≥ V_z = Σ H."""
    field = WaveField([0.03, 0.02], [9.0, -4.0], [3.0, 9.0], [0.3, 1.1])
    beams = field_beams(field, EXTENT, 50, sun(sun_to_light(25.0, 30.0)))
    rng = np.random.default_rng(3)
    points = np.column_stack([rng.uniform(-1.5, 1.5, 2000), rng.uniform(-1.5, 1.5, 2000),
                              rng.uniform(-3.0, -0.05, 2000)])
    d = beams.directions.reshape(-1, 3)
    mean = d.mean(axis=0) / np.linalg.norm(d.mean(axis=0))
    spread = float(np.arccos(np.clip(d @ mean, -1, 1)).max())  # every beam direction within this of the mean
    cos_alpha = math.cos(2 * spread)
    for medium in (None, check_medium(SIGMA)):
        phi = fluence_at_points(beams, points, medium)
        vectors, density = light_sums(beams, points, medium=medium)
        if medium is None:
            vectors, density = vectors[:, None, :], density[:, None]
        norm = np.linalg.norm(vectors, axis=2)  # (P, channels)
        channels = norm.shape[1]
        assert np.all(norm <= phi[:, :channels] * (1 + 1e-9) + 1e-12)
        assert np.all(phi[:, :channels] * cos_alpha <= norm * (1 + 1e-9) + 1e-12)
        assert np.any(phi[:, :channels] > norm * (1 + 1e-6))
        assert np.allclose(vectors[:, :, 2], density, rtol=1e-9)
        assert (phi[:, 0] > 0).mean() > 0.9


def test_grid_layout_refuses_too_many_voxels_naming_the_setting():
    """A voxel too small for the lit water is refused with one line naming --volume-voxel and a size
    that fits; a bad size names the setting."""
    import pytest

    from addon.core.errors import CausticInputError

    origin, shape = grid_layout(np.zeros(3), np.array([1.0, 2.0, 0.5]), 0.1)
    assert tuple(shape) == (10, 20, 5) and np.allclose(origin, [0.05, 0.05, 0.05])
    with pytest.raises(CausticInputError, match=r"^volume voxel 0\.001 m makes .* use --volume-voxel") as error:
        grid_layout(np.zeros(3), np.array([10.0, 10.0, 2.0]), 0.001)
    assert "\n" not in str(error.value)
    with pytest.raises(CausticInputError, match="volume voxel must be a positive size"):
        grid_layout(np.zeros(3), np.ones(3), 0.0)

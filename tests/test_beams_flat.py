"""Beams under flat water against the analytic value S·cos θᵢ·T(θᵢ) (PHYSICS.md)."""

import numpy as np
import pytest
from test_optics import fresnel_angles

from addon.core.receivers.cpu_irradiance import irradiance_at_points
from helpers import IOR, field_beams, sun, sun_to_light
from reference.height_fields import WaveField

EXTENT = (-2.0, 2.0, -2.0, 2.0)


@pytest.mark.parametrize("tilt", [0.0, 30.0, 60.0])
@pytest.mark.parametrize("mode", ["vector", "intensity"])
def test_flat_water_floor_is_analytic(tilt, mode):
    """A floor 1 m down under flat water: every point gets S·cos θᵢ·T within 0.5% (it is exact
    up to rounding), in the RGB of the sun's colour."""
    strength, colour = 3.0, np.array([1.0, 0.5, 0.25])
    beams = field_beams(WaveField.flat(), EXTENT, 21, sun(sun_to_light(tilt), strength, colour))
    g = np.linspace(-0.4, 0.4, 57)
    x, y = np.meshgrid(g, g)
    points = np.stack([x.ravel(), y.ravel(), np.full(x.size, -1.0)], axis=1)
    e = irradiance_at_points(beams, points, np.tile([0, 0, 1.0], (len(points), 1)), mode=mode)
    t, _ = fresnel_angles(np.radians(tilt), IOR) if tilt else (1 - ((IOR - 1) / (IOR + 1)) ** 2, 0)
    expected = strength * np.cos(np.radians(tilt)) * t * colour
    assert np.allclose(e, expected[None, :], rtol=5e-3)
    assert np.max(np.abs(e / expected - 1)) < 1e-9  # in fact exact: the beams tile the plane


def test_flat_water_wall_vector_mode():
    """A wall facing the refracted light gets H·|d_x|/|d_z| (vector mode, exact cosine)."""
    to_light = sun_to_light(40.0)
    beams = field_beams(WaveField.flat(), EXTENT, 21, sun(to_light, 1.0))
    theta_t = np.arcsin(np.sin(np.radians(40.0)) / IOR)
    t, _ = fresnel_angles(np.radians(40.0), IOR)
    h = np.cos(np.radians(40.0)) * t
    z = np.linspace(-0.9, -0.1, 9)
    points = np.stack([np.full(9, -0.5), np.zeros(9), z], axis=1)  # light travels toward −x
    e = irradiance_at_points(beams, points, np.tile([1.0, 0, 0], (9, 1)))[:, 0]
    assert np.allclose(e, h * np.tan(theta_t), rtol=1e-9)


def test_points_above_the_water_get_nothing():
    """Receivers above the surface, or outside every beam, get exactly zero."""
    beams = field_beams(WaveField.flat(), EXTENT, 11, sun(sun_to_light(0.0)))
    points = np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 1e-6], [5.0, 5.0, -1.0]])
    e = irradiance_at_points(beams, points, np.tile([0, 0, 1.0], (3, 1)))
    assert np.all(e == 0.0)


def test_edges_shared_by_beams_count_once():
    """Sun overhead, IOR 1: beam edges are the grid lines; points exactly on them (and on
    vertices) are counted by exactly one beam, so the floor is uniform: no cracks, no doubles."""
    beams = field_beams(WaveField.flat(), EXTENT, 5, sun(sun_to_light(0.0)), ior=1.0)
    g = np.linspace(-2.0, 2.0, 9)[1:-1]  # grid lines of a 5×5 mesh, and midpoints
    x, y = np.meshgrid(g, g)
    points = np.stack([x.ravel(), y.ravel(), np.full(x.size, -0.5)], axis=1)
    e = irradiance_at_points(beams, points, np.tile([0, 0, 1.0], (len(points), 1)))[:, 0]
    assert np.allclose(e, 1.0, rtol=1e-12)


def test_point_light_under_flat_water():
    """A point lamp of power P at height h over flat water; a floor D below the surface.
    Straight under the lamp, rays at small angle θ land at R = θ·(h + D/η), so the
    irradiance there is I·T(0)/(h + D/η)², I = P/(4π) (paraxial optics, independent of
    the beams); the beams on a fine mesh agree within 0.5%."""
    from addon.core.light.lights import Light

    power, h, depth = 100.0, 1.0, 1.5
    lamp = Light("POINT", np.ones(3), power, position=np.array([0.0, 0.0, h]))
    beams = field_beams(WaveField.flat(), (-0.5, 0.5, -0.5, 0.5), 101, lamp)
    points = np.array([[0.0, 0.0, -depth], [0.001, 0.002, -depth]])
    e = irradiance_at_points(beams, points, np.tile([0, 0, 1.0], (2, 1)))[:, 0]
    t0 = 1 - ((IOR - 1) / (IOR + 1)) ** 2
    expected = power / (4 * np.pi) * t0 / (h + depth / IOR) ** 2
    assert np.allclose(e, expected, rtol=5e-3)


def test_spot_light_is_dark_outside_its_cone():
    """A spot pointing straight down with a 40° cone lights the floor under it like a point
    lamp of the same power, and nothing where the refracted cone cannot reach."""
    from addon.core.light.lights import Light

    spot = Light("SPOT", np.ones(3), 100.0, direction=np.array([0.0, 0.0, -1.0]),
                 position=np.array([0.0, 0.0, 1.0]), spot_size=np.radians(40.0), spot_blend=0.0)
    lamp = Light("POINT", np.ones(3), 100.0, position=np.array([0.0, 0.0, 1.0]))
    points = np.array([[0.0, 0.0, -1.5], [1.9, 0.0, -1.5]])
    normals = np.tile([0, 0, 1.0], (2, 1))
    e_spot = irradiance_at_points(field_beams(WaveField.flat(), EXTENT, 81, spot), points, normals)[:, 0]
    e_lamp = irradiance_at_points(field_beams(WaveField.flat(), EXTENT, 81, lamp), points, normals)[:, 0]
    assert e_spot[0] == pytest.approx(e_lamp[0], rel=1e-9)
    assert e_spot[1] == 0.0 and e_lamp[1] > 0.0

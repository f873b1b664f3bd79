"""Beam irradiance on wavy water against the independent photon tracer (tests/reference).

The photon tracer uses the analytic height field and its exact normals; the beams use
a triangle mesh sampled on it with Blender-style smooth normals, so their difference
is the mesh's discretisation error, which must shrink as the mesh is refined.
"""

import numpy as np
import pytest

from addon.core.receivers.cpu_irradiance import irradiance_at_points
from helpers import IOR, field_beams, plane_bin_average, rel_l1, sun, sun_to_light
from reference.height_fields import WaveField
from reference.photon_tracer import Plane, trace

# Three crossing waves, 2 cm high, 0.5–1.5 m long; their first foci lie ~2 m down.
FIELD = WaveField([0.02, 0.015, 0.01], [9.0, -4.0, 12.0], [3.0, 9.0, -6.0], [0.3, 1.1, 2.0])
EXTENT = (-1.0, 1.0, -1.0, 1.0)
TO_LIGHT = sun_to_light(25.0, 30.0)
FLOOR = Plane.horizontal(-0.7, -0.5, 0.5, -0.5, 0.5, 32, 32)  # well inside the lit footprint

# Stated bounds on rel-L1 against 10⁷ stratified photons (whose own noise is ≈ 0.2%).
BOUNDS = {100: 0.010, 200: 0.006, 400: 0.004}


@pytest.fixture(scope="module")
def photon_floor():
    result = trace(FIELD, EXTENT, TO_LIGHT, 1.0, IOR, [FLOOR], 10_000_000, seed=1)
    return result.irradiance[0]


@pytest.fixture(scope="module")
def errors(photon_floor):
    return {n: rel_l1(plane_bin_average(field_beams(FIELD, EXTENT, n, sun(TO_LIGHT)), FLOOR), photon_floor)
            for n in BOUNDS}


def test_wavy_floor_matches_photons_within_bounds(errors, photon_floor):
    """200² mesh within 0.6% rel-L1 of the photon reference (100²: 1%, 400²: 0.4%), on a
    floor whose irradiance ranges over ≥ 5× (the waves focus light visibly)."""
    assert photon_floor.max() / photon_floor.mean() > 5.0
    for n, bound in BOUNDS.items():
        assert errors[n] <= bound, (n, errors[n])


def test_error_shrinks_with_refinement(errors):
    """rel-L1(100²) > rel-L1(200²) > rel-L1(400²): the beams converge to the reference."""
    assert errors[100] > errors[200] > errors[400]
    assert errors[100] > 1.5 * errors[400]


def test_energy_conservation_on_a_large_floor():
    """∫E dA over a floor larger than the refracted footprint equals ΣΦ of the beams within
    0.5%, and ΣΦ equals the photon tracer's transmitted flux (an independent integral of
    S·T·max(0, l·n)/n_z over the water) within 0.5%; here past the first foci (1.5 m down)."""
    beams = field_beams(FIELD, EXTENT, 200, sun(TO_LIGHT))
    g = np.linspace(-2.0, 2.0, 1601)
    cell = g[1] - g[0]
    centres = 0.5 * (g[1:] + g[:-1])
    x, y = np.meshgrid(centres, centres)
    points = np.stack([x.ravel(), y.ravel(), np.full(x.size, -1.5)], axis=1)
    e = irradiance_at_points(beams, points, np.tile([0, 0, 1.0], (len(points), 1)))[:, 0]
    total = beams.total_flux[0]
    assert e.sum() * cell**2 == pytest.approx(total, rel=5e-3)
    launched = trace(FIELD, EXTENT, TO_LIGHT, 1.0, IOR, [], 1_000_000, seed=3).flux_launched
    assert total == pytest.approx(launched, rel=5e-3)
    assert np.all(np.isfinite(e)) and e.min() >= 0.0

"""Light shafts: the CPU single-scattering integral (``core.medium.shaft_radiance``) against the
analytic flat-water value of PHYSICS.md, its linearity in small σ_s, and the independent ray-marching
photon reference (``tests/reference/shaft_march.py``) under waves."""

import math

import numpy as np
import pytest

from addon.core.water.medium import CLEAR, check_medium, henyey_greenstein, shaft_radiance, view_transmittance
from helpers import IOR, field_beams, sun, sun_to_light
from reference.height_fields import WaveField
from reference.photon_tracer import fresnel_transmittance

WIDE = (-3.0, 3.0, -3.0, 3.0)
PURE = (0.45, 0.07, 0.02)


def horizontal_rays(direction, depth, count=11, length=3.0):
    """An orthographic camera's rays at depth ``depth`` (m) looking along ``direction`` (+x, −x or
    +y), each ``length`` m long to a wall, all inside the lit water of ``WIDE``."""
    v = np.asarray(direction, float)
    across = np.linspace(-1.0, 1.0, count) + 0.0123  # off the beams' edges (grid lines)
    start = -0.5 * length * v
    side = np.array([-v[1], v[0], 0.0])
    o = start[None, :] + across[:, None] * side[None, :] + [0.0, 0.0, -depth]
    return o, np.tile(v, (count, 1))


def analytic(medium, tilt, depth, length, direction, strength, colour):
    """PHYSICS.md: σ_s·p·E⊥₀·exp(−σ_t·h/cos θ_t)·(1 − exp(−σ_t·D))/σ_t (W·m⁻²·sr⁻¹)."""
    ti = math.radians(tilt)
    st = math.sin(ti) / IOR
    ct = math.sqrt(1.0 - st * st)
    t = float(np.squeeze(fresnel_transmittance(np.array([math.cos(ti)]), np.array([ct]), IOR)))
    e_perp = strength * math.cos(ti) * t / ct
    d = np.array([-st, 0.0, -ct])  # the sun stands toward +x
    p = henyey_greenstein(-d @ np.asarray(direction, float), medium.anisotropy)
    sigma_t = medium.extinction
    return (np.asarray(medium.scattering) * p * e_perp * np.exp(-sigma_t * depth / ct)
            * (1.0 - np.exp(-sigma_t * length)) / sigma_t * np.asarray(colour))


@pytest.mark.parametrize("direction", [(1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0)])
@pytest.mark.parametrize("g", [0.0, 0.8])
def test_flat_water_horizontal_camera_is_analytic(direction, g):
    """Horizontal orthographic camera 0.5 m down in flat water, a wall 3 m away, sun 30°, pure-water
    absorption, σ_s = (0.05, 0.1, 0.2): every ray within 3% of the analytic L (in fact ~1e-12)."""
    colour = (1.0, 0.8, 0.6)
    beams = field_beams(WaveField.flat(), WIDE, 31, sun(sun_to_light(30.0), 2.0, colour))
    medium = check_medium(PURE, (0.05, 0.1, 0.2), g)
    o, v = horizontal_rays(direction, 0.5)
    got = shaft_radiance(beams, o, v, np.full(len(o), 3.0), medium)
    expected = analytic(medium, 30.0, 0.5, 3.0, direction, 2.0, colour)
    assert np.max(np.abs(got / expected[None, :] - 1.0)) < 0.03
    assert np.max(np.abs(got / expected[None, :] - 1.0)) < 1e-9


def test_linear_in_small_scattering():
    """Doubling a small σ_s (1e-4 → 2e-4 /m, σ_a fixed) doubles the shafts within 0.1%."""
    beams = field_beams(WaveField([0.02], [7.0], [3.0]), WIDE, 31, sun(sun_to_light(20.0)))
    o, v = horizontal_rays((1.0, 0.0, 0.0), 0.6)
    one = shaft_radiance(beams, o, v, np.full(len(o), 3.0), check_medium(PURE, 1e-4))
    two = shaft_radiance(beams, o, v, np.full(len(o), 3.0), check_medium(PURE, 2e-4))
    assert np.all(one > 0)
    assert np.max(np.abs(two / one - 2.0)) < 2e-3


def test_no_scattering_no_shafts_and_rays_end_at_receivers():
    """σ_s = 0 gives exactly 0; a ray ending at s_max sees only the light before it (shorter wall:
    the analytic (1 − exp(−σ_t·D)) with the shorter D)."""
    beams = field_beams(WaveField.flat(), WIDE, 21, sun(sun_to_light(30.0)))
    o, v = horizontal_rays((1.0, 0.0, 0.0), 0.5)
    assert np.all(shaft_radiance(beams, o, v, np.full(len(o), 3.0), CLEAR) == 0.0)
    medium = check_medium(PURE, 0.1)
    short = shaft_radiance(beams, o, v, np.full(len(o), 1.2), medium)
    expected = analytic(medium, 30.0, 0.5, 1.2, (1.0, 0.0, 0.0), 1.0, (1, 1, 1))
    assert np.allclose(short, expected[None, :], rtol=1e-9)


def test_view_path_attenuation_from_above():
    """A camera above flat water looking down 45°: the view ray's own path in water counts from
    the surface; the receivers' transmittance is exp(−σ_t·(s_max − s_entry))."""
    medium = check_medium(PURE, 0.1)
    o = np.array([[0.0, 0.0, 1.0]])
    v = np.array([[math.sqrt(0.5), 0.0, -math.sqrt(0.5)]])
    t = view_transmittance(medium, o, v, np.array([3.0 * math.sqrt(2.0)]))
    assert np.allclose(t, np.exp(-medium.extinction * 2.0 * math.sqrt(2.0)))


def test_waves_against_the_ray_marching_reference():
    """Waves (the photon tests' field), sun 25°/30°, a camera under the water: 8 view rays 0.8 m
    long at 0.3–0.8 m depth, horizontal and 17° down, σ_a pure water, σ_s 0.1, g 0.5. The beam
    integral (120² mesh) against the independent ray-marching photon reference (300k photons,
    kernel 15 mm, step 8 mm): rel-L1 over rays ≤ 2% and every ray within 4% (measured 0.3% and
    1.2% with 12 rays; 0.2% and 0.5% with 10⁶ photons, 10 mm kernel, 4 mm steps)."""
    from test_beams_vs_photons import EXTENT, FIELD, TO_LIGHT

    from reference.shaft_march import march, photons

    rng = np.random.default_rng(0)
    count = 8
    angle = rng.uniform(0.0, 2.0 * np.pi, count)
    v_z = np.where(np.arange(count) % 3 == 0, -0.3, 0.0)
    v = np.column_stack([np.cos(angle) * np.sqrt(1 - v_z ** 2), np.sin(angle) * np.sqrt(1 - v_z ** 2), v_z])
    centre = np.column_stack([rng.uniform(-0.2, 0.2, (count, 2)), -rng.uniform(0.3, 0.8, count)])
    o, s_max = centre - 0.4 * v, np.full(count, 0.8)
    medium = check_medium(PURE, 0.1, 0.5)
    lines = photons(FIELD, EXTENT, TO_LIGHT, 1.0, IOR, 300_000, seed=2)
    reference = march(lines, o, v, s_max, medium.absorption, medium.scattering, medium.anisotropy, 0.015, 0.008)
    got = shaft_radiance(field_beams(FIELD, EXTENT, 120, sun(TO_LIGHT)), o, v, s_max, medium)
    assert np.all(reference > 0)
    assert np.abs(got - reference).sum() / np.abs(reference).sum() <= 0.02
    assert np.max(np.abs(got / reference - 1.0)) <= 0.04


def test_blocked_light_scatters_no_shafts():
    """Underwater shadows: every corner blocked below z = −0.45 m: a ray 0.5 m down sees no shaft, a
    ray 0.4 m down the whole analytic one; blocking heights of −inf give the unshadowed bytes, and
    a slanted ray blocked below −0.6 m sees less."""
    beams = field_beams(WaveField.flat(), WIDE, 21, sun(sun_to_light(30.0)))
    medium = check_medium(PURE, 0.1)
    heights = np.full((len(beams), 3), -0.45)
    for depth, share in ((0.5, 0.0), (0.4, 1.0)):
        o, v = horizontal_rays((1.0, 0.0, 0.0), depth)
        got = shaft_radiance(beams, o, v, np.full(len(o), 3.0), medium, blocked_below=heights)
        expected = share * analytic(medium, 30.0, depth, 3.0, (1.0, 0.0, 0.0), 1.0, (1, 1, 1))
        assert np.allclose(got, expected[None, :], rtol=1e-9, atol=0.0)
    o, v = horizontal_rays((0.6, 0.0, -0.8), 0.2)  # from 1 m above the water down to 1.4 m below it
    free = shaft_radiance(beams, o, v, np.full(len(o), 3.0), medium)
    never = shaft_radiance(beams, o, v, np.full(len(o), 3.0), medium, blocked_below=np.full((len(beams), 3), -np.inf))
    assert free.tobytes() == never.tobytes() and free.sum() > 0
    half = shaft_radiance(beams, o, v, np.full(len(o), 3.0), medium, blocked_below=np.full((len(beams), 3), -0.6))
    assert 0 < half.sum() < free.sum()


def test_awkward_rays_stay_finite():
    """Rays straight down, straight up, along beam edges, through a focus, from above the water, with
    s_max infinite or 0: every value finite and ≥ 0 (no NaN, no inf)."""
    focus = WaveField([0.08], [6.0], [0.0])  # strong waves: foci within a metre
    beams = field_beams(focus, (-1.0, 1.0, -1.0, 1.0), 21, sun(sun_to_light(0.0)), ior=1.333)
    rng = np.random.default_rng(5)
    v = rng.normal(size=(200, 3))
    v[:20] = [0.0, 0.0, -1.0]
    v[20:40] = [0.0, 0.0, 1.0]
    v[40:60] = [1.0, 0.0, 0.0]
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    o = np.column_stack([rng.uniform(-0.8, 0.8, (200, 2)), rng.uniform(-1.5, 0.5, 200)])
    o[40:60, 1] = 0.0  # along the grid line y = 0 (beam edges)
    s_max = rng.choice([np.inf, 0.0, 1.0, 3.0], size=200)
    got = shaft_radiance(beams, o, v, s_max, check_medium(PURE, 0.2, 0.9), z_bottom=-2.0)
    assert np.all(np.isfinite(got)) and np.all(got >= 0.0) and got.sum() > 0

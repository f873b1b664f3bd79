"""Snell and Fresnel of ``addon.core.light.optics`` against closed forms in angles."""

import numpy as np
import pytest

from addon.core.light.optics import refract_into_water


def fresnel_angles(theta_i, ior):
    """Unpolarised transmittance from the angle forms rₛ = −sin(θᵢ−θₜ)/sin(θᵢ+θₜ),
    rₚ = tan(θᵢ−θₜ)/tan(θᵢ+θₜ) (independent of the cosine forms under test)."""
    theta_t = np.arcsin(np.sin(theta_i) / ior)
    r_s = -np.sin(theta_i - theta_t) / np.sin(theta_i + theta_t)
    r_p = np.tan(theta_i - theta_t) / np.tan(theta_i + theta_t)
    return 1 - 0.5 * (r_s**2 + r_p**2), theta_t


@pytest.mark.parametrize("degrees", [5, 30, 45, 60, 80, 89])
def test_snell_and_fresnel_match_angle_forms(degrees):
    """Refracted angle obeys sin θᵢ = η sin θₜ and T matches the angle-form Fresnel to 1e-12."""
    theta = np.radians(degrees)
    to_light = np.array([[np.sin(theta), 0.0, np.cos(theta)]])
    d, cos_i, t = refract_into_water(to_light, np.array([[0.0, 0.0, 1.0]]), 1.333)
    expected_t, theta_t = fresnel_angles(theta, 1.333)
    assert cos_i[0] == pytest.approx(np.cos(theta), abs=1e-15)
    assert np.linalg.norm(d[0]) == pytest.approx(1.0, abs=1e-15)
    assert np.arctan2(-d[0, 0], -d[0, 2]) == pytest.approx(theta_t, abs=1e-12)  # light from +x goes to −x
    assert t[0] == pytest.approx(expected_t, abs=1e-12)


def test_normal_incidence_transmittance():
    """T(0) = 1 − ((η−1)/(η+1))² = 0.979627… for η = 1.333; the ray goes straight down."""
    d, _, t = refract_into_water(np.array([[0, 0, 1.0]]), np.array([[0, 0, 1.0]]), 1.333)
    assert t[0] == pytest.approx(1 - (0.333 / 2.333) ** 2, abs=1e-14)
    assert np.allclose(d[0], [0, 0, -1], atol=1e-15)


def test_ior_one_is_transparent():
    """η = 1: no bending, T = 1 at every angle below grazing."""
    theta = np.radians(np.array([0.0, 40.0, 85.0]))
    to_light = np.stack([np.sin(theta), np.zeros(3), np.cos(theta)], axis=1)
    d, _, t = refract_into_water(to_light, np.tile([0, 0, 1.0], (3, 1)), 1.0)
    assert np.allclose(d, -to_light, atol=1e-14)
    assert np.allclose(t, 1.0, atol=1e-14)


def test_grazing_and_back_lit_are_dark_and_finite():
    """θᵢ → 90° sends T → 0 smoothly; light from below the surface gives T = 0, no NaN."""
    degrees = np.array([85.0, 89.0, 89.9, 89.999, 90.0, 95.0, 180.0])
    theta = np.radians(degrees)
    to_light = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], axis=1)
    d, _, t = refract_into_water(to_light, np.tile([0, 0, 1.0], (len(theta), 1)), 1.333)
    assert np.all(np.isfinite(d)) and np.all(np.isfinite(t))
    assert np.all(np.diff(t[:5]) < 0) and t[3] < 1e-3
    assert t[4] < 1e-12 and np.all(t[5:] == 0.0)

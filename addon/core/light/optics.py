"""Refraction at the air–water interface: Snell's law and Fresnel transmittance.

All functions are vectorised over the leading axes; directions are unit vectors.
"""

from typing import NamedTuple

import numpy as np


class Refraction(NamedTuple):
    """Light refracted into the water: unit ``directions`` (..., 3) pointing into it,
    ``cos_incidence`` cos θᵢ in [0, 1] (...) and Fresnel ``transmittance`` T in [0, 1] (...)."""

    directions: np.ndarray
    cos_incidence: np.ndarray
    transmittance: np.ndarray


def refract_into_water(to_light, normals, ior):
    """Refract light arriving from ``to_light`` at surfaces with ``normals``.

    to_light: (..., 3) unit vectors pointing *to* the light (air side).
    normals:  (..., 3) unit surface normals on the air side.
    ior:      refractive index of the water (air is 1).
    Returns a ``Refraction`` (directions, cos_incidence, transmittance): refracted unit
    directions pointing into the water (..., 3), cos θᵢ clamped to [0, 1] (...),
    and the unpolarised Fresnel transmittance T ∈ [0, 1] (...). Vertices facing
    away from the light (cos θᵢ ≤ 0) get T = 0 and the grazing direction.
    """
    to_light = np.asarray(to_light, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    eta = 1.0 / float(ior)
    cos_i_raw = np.sum(to_light * normals, axis=-1)
    cos_i = np.clip(cos_i_raw, 0.0, 1.0)
    k = np.maximum(1.0 - eta * eta * (1.0 - cos_i * cos_i), 0.0)
    cos_t = np.sqrt(k)
    directions = -eta * to_light + (eta * cos_i - cos_t)[..., None] * normals
    length = np.linalg.norm(directions, axis=-1, keepdims=True)
    directions = directions / np.maximum(length, 1e-300)
    transmittance = fresnel_transmittance(cos_i, cos_t, ior)
    transmittance = np.where(cos_i_raw > 0.0, transmittance, 0.0)
    return Refraction(directions, cos_i, transmittance)


def fresnel_transmittance(cos_i, cos_t, ior):
    """Unpolarised Fresnel transmittance T = 1 − ½(rₛ² + rₚ²) from air into ``ior``.

    cos_i, cos_t: cosines of the incidence and transmission angles.
    Where both denominators vanish (grazing incidence) T = 0.
    """
    n1, n2 = 1.0, float(ior)
    s_den = n1 * cos_i + n2 * cos_t
    p_den = n1 * cos_t + n2 * cos_i
    ok = (s_den > 0.0) & (p_den > 0.0)
    r_s = np.where(ok, (n1 * cos_i - n2 * cos_t) / np.where(ok, s_den, 1.0), 1.0)
    r_p = np.where(ok, (n1 * cos_t - n2 * cos_i) / np.where(ok, p_den, 1.0), 1.0)
    return np.clip(1.0 - 0.5 * (r_s * r_s + r_p * r_p), 0.0, 1.0)

"""Water as a participating medium (numpy only): absorption along the beams and the light
shafts seen in it (PHYSICS.md, "Water as a medium").

Coefficients are per colour channel (R, G, B), in 1/m: absorption σ_a, scattering σ_s,
extinction σ_t = σ_a + σ_s; the Henyey–Greenstein anisotropy g lies in (−1, 1).

* **Caustics.** Light refracted at a surface point and arriving at a receiver point x after a
  path of length L = (z_surface − z)/|d_z| in the water (d the refracted direction interpolated
  at x's barycentrics in the beam, z_surface the water triangle's height there) is multiplied
  by exp(−σ_t·L) per channel: single scattering, so light scattered out of the beam is lost
  to it. The point kernels evaluate L at each point exactly.
* **Light shafts** (``shaft_radiance``): the radiance single-scattered towards the camera
  along a view ray x(s) = o + s·v̂, s ∈ [0, s_max] (s_max: the receiver or occluder the ray
  ends on), summed over the beams:

      L_v = Σ_beams ∫_{segment inside the beam} σ_s·p(cos θ)·E⊥(x)·exp(−σ_t·(L_b(x) + s_w(s))) ds

  with E⊥ = Φ/(|a(z)|·|d_z|) the beam's flux density normal to its direction, L_b the beam's
  path to x, s_w(s) the view ray's length in the water up to s, cos θ = d̂·(−v̂) and
  p = (1 − g²)/(4π(1 + g² − 2g·cos θ)^{3/2}) (1/sr). Units: W·m⁻²·sr⁻¹ per W/m² of light
  colour (the RGB result is already multiplied by the beams' colour).

  The segment inside a beam is exact for the beam's linear cross-section: along the ray each
  of the three edge functions of q₀q₁q₂(z) is a quadratic in s, so its roots (with the beam's
  top plane, its lowest drawn height and [0, s_max]) split the ray into pieces that are each
  wholly inside or outside. Approximations, each stated where it is made: the beam's top is the
  plane through its water triangle's corners (exact on flat water; the point kernel's top is
  z ≤ Σ bᵢ·pᵢ.z, which differs by second order in the triangle's size); the view ray's path in
  the water is measured from the water's mean plane z = ``surface_z`` (waves' amplitude times σ_t
  relative error); the integral over each inside piece is Gauss–Legendre of ``GAUSS_NODES``
  nodes on the exact integrand (exact for polynomials of degree 2·nodes − 1; on flat water,
  whose integrand is one exponential, the relative error is below (σ_t·Δs)⁸/10⁶ for a piece of
  length Δs). The flux density uses the point kernel's floor on |a(z)| (``beams.MAX_CONCENTRATION``).
"""

import math
from dataclasses import dataclass

import numpy as np

from .errors import CausticInputError

CHANNELS = 3
# Pure water's absorption, 1/m, at roughly 650, 550 and 450 nm (Pope & Fry 1997): red first.
PURE_WATER_ABSORPTION = (0.45, 0.07, 0.02)
# A receiver whose least path through the water leaves less than this share of the light in
# every channel is reported as unlit by the medium.
DARK = 1e-6
GAUSS_NODES = 4
MIN_DZ = 1e-6  # |d_z| floor (beams' rays are steeper than beams.MIN_DOWNWARD anyway)
FAR = 1e30  # s_max of a view ray that meets nothing (m)
MEDIUM_NODES = ("ShaderNodeVolumeAbsorption", "ShaderNodeVolumePrincipled")


@dataclass(frozen=True)
class Medium:
    """A homogeneous water medium: ``absorption`` σ_a and ``scattering`` σ_s, (3,) float64
    1/m per RGB channel, ``anisotropy`` g (Henyey–Greenstein, dimensionless, in (−1, 1)).
    Build it with ``check_medium`` (which refuses bad values)."""

    absorption: tuple = (0.0, 0.0, 0.0)
    scattering: tuple = (0.0, 0.0, 0.0)
    anisotropy: float = 0.0

    @property
    def extinction(self):
        """σ_t = σ_a + σ_s, (3,) 1/m."""
        return np.asarray(self.absorption, dtype=np.float64) + np.asarray(self.scattering, dtype=np.float64)

    @property
    def clear(self):
        """True when nothing is absorbed or scattered (today's results, bit for bit)."""
        return not np.any(self.extinction > 0.0)

    @property
    def scatters(self):
        return bool(np.any(np.asarray(self.scattering, dtype=np.float64) > 0.0))

    def transmittance(self, length):
        """exp(−σ_t·L) per channel, shape length.shape + (3,), for path lengths ``length`` (m, ≥ 0;
        negative lengths count as 0, so a point above the water is not brightened)."""
        length = np.maximum(np.asarray(length, dtype=np.float64), 0.0)
        return np.exp(-length[..., None] * self.extinction)


CLEAR = Medium()


def _channels(value, name, allow_zero=True):
    """(3,) float64 from a scalar or 3 values, refused with one line naming ``name``."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CausticInputError(f"medium: {name} must be numbers (1/m), got {value!r}") from None
    if array.ndim == 0:
        array = np.full(CHANNELS, float(array))
    if array.shape != (CHANNELS,):
        raise CausticInputError(f"medium: {name} needs {CHANNELS} values (R, G, B in 1/m), got {array.size}")
    if not np.all(np.isfinite(array)):
        raise CausticInputError(f"medium: {name} must be finite (1/m), got {array.tolist()}")
    if np.any(array < 0.0):
        raise CausticInputError(f"medium: {name} cannot be negative (1/m), got {array.tolist()}")
    return array


def check_medium(absorption=(0.0, 0.0, 0.0), scattering=(0.0, 0.0, 0.0), anisotropy=0.0):
    """The ``Medium`` of these settings, or ``CausticInputError`` with one line naming the
    setting: coefficients (1/m; a scalar, or R, G, B) negative, NaN, infinite or of the wrong
    length; an anisotropy g outside (−1, 1) or not finite."""
    a = _channels(absorption, "absorption")
    s = _channels(scattering, "scattering")
    try:
        g = float(anisotropy)
    except (TypeError, ValueError):
        raise CausticInputError(f"medium: anisotropy must be a number in (-1, 1), got {anisotropy!r}") from None
    if not (math.isfinite(g) and -1.0 < g < 1.0):
        raise CausticInputError(f"medium: anisotropy must lie strictly between -1 and 1, got {anisotropy!r}")
    return Medium(tuple(a.tolist()), tuple(s.tolist()), g)


def medium_from_material(node_type, colour, density, scattering=(0.0, 0.0, 0.0), anisotropy=0.0):
    """σ_a (3,) 1/m of a Blender volume node, as a ``Medium``: Volume Absorption
    (``ShaderNodeVolumeAbsorption``: Color c, Density ρ) and Principled Volume
    (``ShaderNodeVolumePrincipled``: Absorption Color c, Density ρ) both absorb
    σ_a = ρ·(1 − c) per channel (Cycles' convention; c is linear RGB, clamped to [0, 1]).
    ``scattering``/``anisotropy``: σ_s and g, passed through (for a Principled Volume, the
    lead reads Color·Density and Anisotropy). ``CausticInputError`` for another node type or
    a bad value (one line naming it)."""
    if node_type not in MEDIUM_NODES:
        raise CausticInputError(f"medium: a {node_type} node does not define water absorption "
                                f"(use {' or '.join(MEDIUM_NODES)})")
    c = np.clip(_channels(colour, "absorption colour"), 0.0, 1.0)
    try:
        rho = float(density)
    except (TypeError, ValueError):
        raise CausticInputError(f"medium: density must be a number (1/m), got {density!r}") from None
    if not (math.isfinite(rho) and rho >= 0.0):
        raise CausticInputError(f"medium: density must be finite and not negative (1/m), got {density!r}")
    return check_medium(rho * (1.0 - c), scattering, anisotropy)


def henyey_greenstein(cos_theta, g):
    """Henyey–Greenstein phase function p(cos θ) (1/sr), normalised over the sphere;
    cos θ = d̂_light·(−v̂) (1: the camera looks straight into the light)."""
    cos_theta = np.clip(np.asarray(cos_theta, dtype=np.float64), -1.0, 1.0)
    g = float(g)
    denom = np.maximum(1.0 + g * g - 2.0 * g * cos_theta, 1e-12)
    return (1.0 - g * g) / (4.0 * math.pi * denom * np.sqrt(denom))


def path_length(z_surface, z, d_z):
    """L = (z_surface − z)/|d_z| (m), the refracted ray's length in the water from its surface
    point at height z_surface down to height z; 0 above the surface; |d_z| floored at MIN_DZ."""
    drop = np.maximum(np.asarray(z_surface, dtype=np.float64) - np.asarray(z, dtype=np.float64), 0.0)
    return drop / np.maximum(np.abs(np.asarray(d_z, dtype=np.float64)), MIN_DZ)


def beam_transmittance(medium, bary, top_z, z, d_z):
    """(n, 3) exp(−σ_t·L) for pairs at barycentrics ``bary`` (n, 3) of beams with corner heights
    ``top_z`` (n, 3) m, point heights ``z`` (n,) m and interpolated refracted d_z (n,)."""
    surface = np.sum(bary * top_z, axis=1)
    return medium.transmittance(path_length(surface, z, d_z))


def unlit_by_medium(medium, water_z_min, receiver_name, receiver_z_max):
    """A warning when the medium leaves no light on a receiver (str), else None: its highest
    point lies at least L = water_z_min − receiver_z_max (m) below the water's lowest point,
    every path to it is at least L long (|d_z| ≤ 1), and exp(−σ_t·L) < DARK in every channel."""
    length = float(water_z_min) - float(receiver_z_max)
    if medium.clear or length <= 0.0:
        return None
    kept = medium.transmittance(np.array(length))
    if np.all(kept < DARK):
        sigma = ", ".join(f"{v:.3g}" for v in medium.extinction)
        return (f"{receiver_name}: the water's medium absorbs its light (σ_t = {sigma} /m over at least "
                f"{length:.3g} m of water leaves less than {DARK:g} of it in every channel)")
    return None

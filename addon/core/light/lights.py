"""Light sources in the model of PHYSICS.md, evaluated at points in water space.

Conversions from Blender (documented in the README):
- Sun: strength S is the irradiance in W/m² on a plane facing the sun; it shines
  along its local −Z, so the direction *to* the light is its local +Z.
- Point: power P (W) → radiant intensity I = P / (4π) W/sr (Cycles' convention);
  irradiance on a plane facing the lamp at distance r is I / r².
- Spot: the same intensity as a point light of equal power inside the cone
  (the cone narrows the solid angle, not the intensity), times Blender's
  spot blend (Cycles 4.x: a smoothstep in cos α over (1 − cos ½size)·blend); zero outside.
"""

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

SUN, POINT, SPOT = "SUN", "POINT", "SPOT"


class Incidence(NamedTuple):
    """Light arriving at points: unit vectors ``to_light`` (N, 3) and the scalar
    ``irradiance`` (N,) on a plane facing the light, W/m² (colour excluded)."""

    to_light: np.ndarray
    irradiance: np.ndarray


@dataclass(frozen=True)
class Light:
    """One light, positions/directions in water space.

    kind: ``SUN``, ``POINT`` or ``SPOT``.
    colour: (3,) linear RGB multiplier.
    strength: sun irradiance S in W/m², or lamp power P in W.
    direction: (3,) unit vector the light shines *along* (sun, spot axis).
    position: (3,) lamp position in m (point, spot).
    spot_size: full cone angle in radians; spot_blend in [0, 1].
    """

    kind: str
    colour: np.ndarray
    strength: float
    direction: np.ndarray = None
    position: np.ndarray = None
    spot_size: float = np.pi
    spot_blend: float = 0.0

    def incident(self, points):
        """Light arriving at ``points`` (N, 3).

        Returns an ``Incidence`` (to_light, irradiance): unit vectors to the light (N, 3)
        and the scalar irradiance on a plane facing the light (N,), W/m² (colour excluded).
        """
        points = np.asarray(points, dtype=np.float64)
        if self.kind == SUN:
            to_light = np.broadcast_to(-np.asarray(self.direction, float), points.shape)
            return Incidence(np.array(to_light), np.full(len(points), float(self.strength)))
        offset = np.asarray(self.position, float) - points
        dist2 = np.maximum(np.sum(offset * offset, axis=1), 1e-12)
        to_light = offset / np.sqrt(dist2)[:, None]
        irradiance = float(self.strength) / (4.0 * np.pi) / dist2
        if self.kind == SPOT:
            irradiance = irradiance * self._spot_falloff(-to_light)
        return Incidence(to_light, irradiance)

    def _spot_falloff(self, from_light):
        """Cycles 4.x spot cone (dimensionless): smoothstep(0, 1, (cos α − cos ½size) /
        ((1 − cos ½size)·blend)), a hard edge when blend = 0."""
        cos_angle = np.clip(from_light @ np.asarray(self.direction, float), -1.0, 1.0)
        cos_half = np.cos(0.5 * float(self.spot_size))
        width = (1.0 - cos_half) * float(self.spot_blend)
        if width <= 0.0:
            return (cos_angle > cos_half).astype(float)
        t = np.clip((cos_angle - cos_half) / width, 0.0, 1.0)
        return t * t * (3.0 - 2.0 * t)

    def to_space(self, space):
        """This light expressed in ``space`` (a ``WaterSpace``), from world coordinates."""
        direction = None if self.direction is None else space.vectors_to_local(self.direction)
        position = None if self.position is None else space.points_to_local(self.position)
        return Light(self.kind, self.colour, self.strength, direction, position,
                     self.spot_size, self.spot_blend)

"""Water space: the coordinate system local to the water, origin at its centre, +z along
its mean normal.

Everything downstream (beams, receivers, GPU buffers) lives in water space, so
float32 keeps sub-millimetre precision even for a lake far from the world origin.
"""

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class WaterSpace:
    """Rigid transform world ↔ water-local. ``rotation`` rows are the local axes in world."""

    origin: np.ndarray  # (3,) world position of the local origin, m
    rotation: np.ndarray  # (3, 3) orthonormal; local = rotation @ (world - origin)

    @classmethod
    def from_water(cls, world_vertices, world_area_vectors):
        """Water space centred on the water's bounding box, +z along its area-weighted normal.

        Horizontal water (mean normal ≈ world +z) keeps the world axes exactly, so
        local heights are world heights minus a constant.
        """
        lo, hi = world_vertices.min(axis=0), world_vertices.max(axis=0)
        origin = 0.5 * (lo + hi)
        up = world_area_vectors.sum(axis=0)
        norm = np.linalg.norm(up)
        up = np.array([0.0, 0.0, 1.0]) if norm <= 0.0 else up / norm
        if up[2] < 0.0:
            up = -up
        if up[2] > 1.0 - 1e-9:
            return cls(origin, np.eye(3))
        side = np.array([0.0, 1.0, 0.0]) if abs(up[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
        x_axis = np.cross(side, up)  # never parallel: |up·side| < 0.9
        x_axis /= np.linalg.norm(x_axis)
        y_axis = np.cross(up, x_axis)
        return cls(origin, np.stack([x_axis, y_axis, up]))

    def points_to_local(self, points):
        return (np.asarray(points, dtype=np.float64) - self.origin) @ self.rotation.T

    def vectors_to_local(self, vectors):
        return np.asarray(vectors, dtype=np.float64) @ self.rotation.T

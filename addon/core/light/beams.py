"""Caustic beams: one per water triangle, swept along the refracted directions.

A beam carries the flux Φ (W, RGB) that enters its water triangle; at height z
(water space) it crosses the plane z = const in the triangle q₀q₁q₂(z) with
qᵢ(z) = pᵢ + dᵢ·(z − pᵢ.z)/dᵢ.z, so its horizontal flux density there is
H(z) = Φ / |a(z)| (W/m²), a(z) the signed area of that cross-section.
"""

from dataclasses import dataclass, field

import numpy as np

from ..mesh import triangle_area_vectors
from .optics import refract_into_water

# Refracted directions shallower than this (|d.z|) cannot reach a deeper plane in
# any useful distance; their beams are dropped (89.4° from vertical).
MIN_DOWNWARD = 1e-2
# Edge k of a beam is the one opposite corner k, from corner a to corner b. A point exactly on
# an edge belongs to one of the two beams sharing it: each evaluates the edge from its lower
# vertex id (``edge_flags``), so both get exactly opposite values (no cracks, no doubles).
EDGES = ((1, 2), (2, 0), (0, 1))
# C: a beam's flux density is capped at C × its density at the water surface, which keeps
# point samples finite at a focus (|a(z)| → 0); see ``BeamSet.area_floor``.
MAX_CONCENTRATION = 1e4


@dataclass
class BeamSet:
    """Beams as arrays, in water space.

    top:        (M, 3, 3) triangle vertices pᵢ, m.
    directions: (M, 3, 3) unit refracted directions dᵢ (dᵢ.z < 0).
    power:      (M,) flux entering each triangle, W (for a white light of unit colour).
    colour:     (3,) the light's linear RGB colour; the RGB flux is power ⊗ colour.
    vertex_ids: (M, 3) water vertex indices (shared edges are recognised by them); a
        duplicate vertex (same position and normal as a lower-numbered one) gets that
        vertex's index, so an edge between duplicates is still shared exactly.
    flat_direction: (3,) refracted direction through flat water, for ``intensity`` mode.

    The linear form of a beam's corners, q_i(z) = offset_i + z·slope_i with
    slope_i = d_i.xy/d_i.z and offset_i = p_i.xy − slope_i·p_i.z ((M, 3, 2) each, m and
    m/m), is computed once on first use (``offset``, ``slope``) and shared by every kernel.
    """

    top: np.ndarray
    directions: np.ndarray
    power: np.ndarray
    colour: np.ndarray
    vertex_ids: np.ndarray
    flat_direction: np.ndarray
    _surface_area: np.ndarray = field(default=None, repr=False, compare=False)
    _linear: tuple = field(default=None, repr=False, compare=False)

    def __len__(self):
        return len(self.power)

    @property
    def total_flux(self):
        """Σ Φ over beams, RGB (3,) W."""
        return self.power.sum() * self.colour

    def _linear_form(self):
        if self._linear is None:
            slope = self.directions[:, :, :2] / self.directions[:, :, 2:3]
            self._linear = (self.top[:, :, :2] - slope * self.top[:, :, 2:3], slope)
        return self._linear

    @property
    def offset(self):
        """(M, 3, 2) o_i in q_i(z) = o_i + z·s_i, m."""
        return self._linear_form()[0]

    @property
    def slope(self):
        """(M, 3, 2) s_i = d_i.xy / d_i.z in q_i(z) = o_i + z·s_i (dimensionless)."""
        return self._linear_form()[1]

    def cross_section(self, z, rows=None):
        """Corners (n, 3, 2) of the cross-sections of beams ``rows`` (all if ``None``)
        at heights ``z`` (scalar or one per row), m."""
        offset, slope = self._linear_form()
        if rows is not None:
            offset, slope = offset[rows], slope[rows]
        z = np.broadcast_to(np.asarray(z, dtype=np.float64), (len(offset),))
        return offset + slope * z[:, None, None]

    def surface_area(self):
        """Area of each beam's water triangle projected on the slicing plane, (M,) m²."""
        if self._surface_area is None:
            p = self.top
            self._surface_area = 0.5 * np.abs(
                (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
                - (p[:, 2, 0] - p[:, 0, 0]) * (p[:, 1, 1] - p[:, 0, 1]))
        return self._surface_area

    def area_floor(self):
        """(M,) least cross-section area a point sample divides by, a₀/C (m²): H ≤ C·Φ/a₀."""
        return self.surface_area() / MAX_CONCENTRATION

    def edge_flags(self):
        """(M,) int: bit k set when edge k (``EDGES``) runs from the lower to the higher vertex id."""
        ids = self.vertex_ids
        return sum((ids[:, a] < ids[:, b]).astype(np.int64) << k for k, (a, b) in enumerate(EDGES))

    def subset(self, keep):
        linear = None if self._linear is None else (self._linear[0][keep], self._linear[1][keep])
        return BeamSet(self.top[keep], self.directions[keep], self.power[keep],
                       self.colour, self.vertex_ids[keep], self.flat_direction, _linear=linear)


def build_beams(vertices, triangles, normals, light, ior, light_weights=None):
    """Beams of a water mesh lit by ``light`` (``lights.Light``), all in water space.

    vertices (V, 3) m, triangles (T, 3) vertex indices, normals (V, 3) smooth unit
    normals, ior the water's refractive index. Triangle winding is made to face +z
    as a whole (a mesh with downward normals is flipped). Beams with no flux, a
    degenerate (zero-area) triangle or a refracted direction too shallow to go
    down (see ``MIN_DOWNWARD``) are dropped. Φ = mean over corners of
    (Eᵢ·Tᵢ·max(0, lᵢ·A)), A the triangle's area vector: S·T̄·max(0, l·A) for a sun.
    Light arriving from at or below the water's mean plane (lᵢ.z ≤ 0: a sun at or below
    the horizon or under the water) does not enter: steep wave faces could face it, but
    the water around them shadows them (no self-shadowing is modelled otherwise).
    light_weights: optional (V,) factor in [0, 1] on the light reaching each vertex (its
    visibility from the light past occluders; 0: shadowed), applied before the mean.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64)
    normals = np.asarray(normals, dtype=np.float64)
    area_vectors = triangle_area_vectors(vertices, triangles)
    if area_vectors[:, 2].sum() < 0.0:  # the mesh faces down: flip it as a whole
        triangles = triangles[:, ::-1]
        area_vectors = -area_vectors
    if np.sum(normals * np.array([0.0, 0.0, 1.0]), axis=1).mean() < 0.0:
        normals = -normals

    to_light, irradiance = light.incident(vertices)
    directions, _, transmittance = refract_into_water(to_light, normals, ior)
    irradiance = np.where(to_light[:, 2] > 0.0, irradiance, 0.0)
    if light_weights is not None:
        irradiance = irradiance * np.asarray(light_weights, dtype=np.float64)

    corner_flux = (irradiance * transmittance)[triangles] * np.maximum(
        0.0, np.einsum("tcj,tj->tc", to_light[triangles], area_vectors))
    power = corner_flux.mean(axis=1)

    beam_dirs = directions[triangles]
    area = np.linalg.norm(area_vectors, axis=1)
    keep = (power > 0.0) & (area > 0.0) & np.all(beam_dirs[:, :, 2] < -MIN_DOWNWARD, axis=1)

    ids = canonical_vertex_ids(vertices, normals)[triangles[keep]]
    return BeamSet(vertices[triangles[keep]], beam_dirs[keep], power[keep],
                   np.asarray(light.colour, dtype=np.float64), ids, flat_refraction(light, ior))


def flat_refraction(light, ior):
    """(3,) the refracted direction of ``light`` through flat water (normal +z) at the origin."""
    to_light, _ = light.incident(np.zeros((1, 3)))
    direction, _, _ = refract_into_water(to_light, np.array([[0.0, 0.0, 1.0]]), ior)
    return direction[0]


def canonical_vertex_ids(vertices, normals):
    """For each vertex, the lowest index of a vertex with the same position and normal (V,).

    Meshes with split edges (imported, or an Edge Split) hold duplicate vertices; beams
    recognise a shared edge by its vertex ids (the tie rule for points exactly on an
    edge), so duplicates must share one id or such points are counted twice. One sort of
    a 64-bit hash of the 6 coordinates (≈ 0.5 s for 4 M vertices); rows are compared exactly.
    """
    count = len(vertices)
    key = np.ascontiguousarray(np.concatenate([vertices, normals], axis=1) + 0.0)  # −0 → +0
    bits = key.view(np.uint64)
    h = np.zeros(count, dtype=np.uint64)
    with np.errstate(over="ignore"):
        for column in range(bits.shape[1]):
            h = (h ^ bits[:, column]) * np.uint64(0x100000001B3)
            h ^= h >> np.uint64(29)
    order = np.argsort(h)
    sorted_h = h[order]
    maybe = sorted_h[1:] == sorted_h[:-1]
    if not maybe.any():
        return np.arange(count, dtype=np.int64)
    sorted_key = key[order]
    same = maybe & np.all(sorted_key[1:] == sorted_key[:-1], axis=1)
    if (maybe & ~same).any():  # a hash collision between different rows: sort the rows themselves
        order = np.lexsort(key.T[::-1])
        sorted_key = key[order]
        same = np.all(sorted_key[1:] == sorted_key[:-1], axis=1)
    start = np.concatenate([[True], ~same])
    group = np.cumsum(start) - 1
    first = np.minimum.reduceat(order, np.flatnonzero(start))  # lowest index of each run
    ids = np.empty(count, dtype=np.int64)
    ids[order] = first[group]
    return ids

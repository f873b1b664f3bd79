"""The projector map: caustics for receivers without a UV map (numpy only).

One horizontal plane at the depth of those receivers, in water space, covering their extent as
the light sees it (their points sheared along the flat-water refraction direction d onto the
plane), is baked like any receiver (``PROJECTOR`` folder). A material then looks the map up at
each surface point x by the same projection, (u, v) = ((x.xy − (x.z − z_p)·d.xy/d.z) − origin) /
size, and scales it by max(0, N·(−d))/|d.z| (the flux through a surface of normal N).

The approximation: the map is exact at the plane's depth z_p; above or below it the receiver gets
the caustic pattern of depth z_p shifted along d (a real pattern sharpens or blurs with depth,
and each beam has its own direction). Good for receivers whose height range is small against
the distance to the focus; those with UVs get the exact bake.

The map covers only what the refracted light can reach: the receivers' sheared extent
intersected with the rectangle of the water's refracted vertex rays where they cross the plane
(a beam's cross-section lies inside the triangle of its corner rays' hits), grown by a margin for
the normals the bake may use instead (cubic fit, refinement). A receiver far wider than the water
above it (a sea floor under an ocean tile) thus gets its texels where the caustics are; the map
is zero outside it, as the light is.
"""

from dataclasses import dataclass

import numpy as np

from ..light.beams import MIN_DOWNWARD
from ..light.optics import refract_into_water
from ..scene_data import ReceiverMesh

PROJECTOR = "_projector"  # folder and receiver name of the map
PAD = 0.01  # the map's extent grown by this fraction each way
NORMAL_MARGIN = 0.035  # m of lit-region margin per m of depth under the water (tan 2°)


@dataclass(frozen=True)
class Projection:
    """The map's plane: height ``depth`` (m, water space), ``origin`` (2,) and ``size`` (2,) of its
    rectangle in sheared coordinates (m), ``shear`` (2,) = d.xy/d.z, ``direction`` (3,) d."""

    depth: float
    origin: np.ndarray
    size: np.ndarray
    shear: np.ndarray
    direction: np.ndarray

    def uv(self, points):
        """(n, 2) map coordinates of water-space points (n, 3)."""
        p = np.asarray(points, dtype=np.float64)
        sheared = p[:, :2] - (p[:, 2:3] - self.depth) * self.shear
        return (sheared - self.origin) / self.size

    def world_rows(self, space):
        """(2, 4) rows: u = row_u·(x, y, z, 1) for a world point, likewise v (``WaterSpace`` space)."""
        rows = np.zeros((2, 4))
        for k in range(2):
            a = np.zeros(3)
            a[k], a[2] = 1.0, -self.shear[k]
            a /= self.size[k]
            b = (self.depth * self.shear[k] - self.origin[k]) / self.size[k]
            world_a = a @ space.rotation  # local = R (world − o)
            rows[k, :3], rows[k, 3] = world_a, b - world_a @ space.origin
        return rows


def projector_receiver(projected, flat_direction, water=None, light=None, ior=None):
    """(``ReceiverMesh`` of the map's plane, ``Projection``) for receivers ``projected`` (meshes
    with ``vertices`` (V, 3) in water space) lit along ``flat_direction`` (3,).

    With ``water`` (a ``WaterMesh``), ``light`` (``lights.Light``) and ``ior``, the map is fitted
    to the part of the plane the light refracted at the water's vertices reaches (``lit_bounds``);
    without them it covers the receivers' whole sheared extent."""
    points = np.concatenate([np.asarray(m.vertices, dtype=np.float64).reshape(-1, 3) for m in projected])
    d = np.asarray(flat_direction, dtype=np.float64)
    shear = d[:2] / min(float(d[2]), -1e-6)
    depth = 0.5 * float(points[:, 2].min() + points[:, 2].max())
    sheared = points[:, :2] - (points[:, 2:3] - depth) * shear
    lo, hi = sheared.min(axis=0), sheared.max(axis=0)
    if water is not None and light is not None and ior is not None:
        lit = lit_bounds(water, light, ior, depth)
        if lit is not None:
            fitted_lo, fitted_hi = np.maximum(lo, lit[0]), np.minimum(hi, lit[1])
            if np.all(fitted_hi > fitted_lo):  # else no light reaches them: keep their extent
                lo, hi = fitted_lo, fitted_hi
    span = np.maximum(hi - lo, 1e-6)
    lo, size = lo - PAD * span, span * (1.0 + 2.0 * PAD)
    corners = np.array([[lo[0], lo[1]], [lo[0] + size[0], lo[1]], [lo[0] + size[0], lo[1] + size[1]],
                        [lo[0], lo[1] + size[1]]])
    positions = np.column_stack([corners, np.full(4, depth)])
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=np.float64)
    tris = np.array([[0, 1, 2], [0, 2, 3]])
    plane = ReceiverMesh(PROJECTOR, uv[tris], positions[tris], np.tile([0.0, 0.0, 1.0], (2, 3, 1)),
                         casts_shadows=False)
    return plane, Projection(depth, lo, size, shear, d)


def lit_bounds(water, light, ior, depth):
    """((2,) lo, (2,) hi) of the xy points where the light refracted at ``water``'s vertices (its
    ``normals``) crosses the plane z = ``depth``, grown by ``NORMAL_MARGIN`` per metre of depth;
    None when no light enters the water. Every beam's cross-section at that depth lies in the hull
    of its corners' hits, so the light on the plane lies inside these bounds."""
    vertices = np.asarray(water.vertices, dtype=np.float64).reshape(-1, 3)
    normals = np.asarray(water.normals, dtype=np.float64).reshape(-1, 3)
    if len(vertices) == 0:
        return None
    if np.mean(normals[:, 2]) < 0.0:  # a mesh facing down is flipped as a whole (build_beams)
        normals = -normals
    to_light, irradiance = light.incident(vertices)
    refraction = refract_into_water(to_light, normals, ior)
    d = refraction.directions
    lit = (irradiance > 0.0) & (refraction.transmittance > 0.0) & (to_light[:, 2] > 0.0) \
        & (d[:, 2] < -MIN_DOWNWARD) & (vertices[:, 2] > depth)
    if not np.any(lit):
        return None
    p, d = vertices[lit], d[lit]
    t = (depth - p[:, 2]) / d[:, 2]
    hits = p[:, :2] + t[:, None] * d[:, :2]
    margin = NORMAL_MARGIN * float(np.max(p[:, 2] - depth))
    return hits.min(axis=0) - margin, hits.max(axis=0) + margin

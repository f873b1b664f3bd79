"""The baked volume for renderers (issue 23): the beams' fluence in the water on a voxel grid.

Fluence φ (W/m², per channel) at a point x in the water is the flux density normal to each beam
summed over the beams whose cross-section holds x, each through the medium to x:

    φ(x) = Σ_b E⊥_b(x)·exp(−σ_t·L_b(x)),   E⊥ = H/|d_z| = Φ/(|a(z)|·|d_z|),

with the point kernel's own terms (``cpu_irradiance``: the exact inside test at x's height, the
flux density floored at foci, L = (z_surface − z)/|d_z| at x's barycentrics, the underwater
shadows' fade Σ bᵢ·[z ≥ hᵢ − bias]); the scalar twin of its light vector V = Σ E⊥·(−d̂), equal
to |V| where the beams at x are parallel (flat water). Single scattering of that light towards
any direction is σ_s·p·φ per metre; a volume shader knows no beam direction, so the grid's
emission is the isotropic σ_s·φ/(4π) (W·m⁻³·sr⁻¹: radiance per metre of view ray), exact for
g = 0 and an approximation otherwise (docs/medium.md).

The grid: voxel centres origin + (i, j, k + ½)·h in water space over the box of the beams' light
(their cross-sections from the water's top down to the frame's lowest receiver), x and y from
the box's low corner + h/2. ``index_to_world`` gives the 4×4 map of voxel indices to world
coordinates (OpenVDB's linear transform, voxel centres at integer indices).
"""

from dataclasses import dataclass

import numpy as np

from ..errors import CausticInputError
from ..occlusion.shadows import reach_bias
from ..receivers.candidates import PAIR_BUDGET, PointGrid
from ..receivers.cpu_irradiance import watertight_inside
from .medium import CHANNELS, beam_transmittance

DEFAULT_VOXEL = 0.1  # m
MAX_VOXELS = 1 << 24  # 16.8 M voxels a frame (× 3 channels × 2 grids × 4 bytes ≈ 400 MB at most)
MIN_DZ = 1e-6


@dataclass
class VolumeGrid:
    """``fluence`` (nx, ny, nz, 3) W/m² per channel (times the light's colour) at the voxel
    centres ``origin`` + (i, j, k)·``voxel`` (m, water space); ``space``: the frame's
    ``WaterSpace`` (None: water space is world space)."""

    origin: np.ndarray
    voxel: float
    fluence: np.ndarray
    space: object = None

    @property
    def shape(self):
        return self.fluence.shape[:3]

    def centres(self):
        """(nx·ny·nz, 3) voxel centres in water space, C order (i slowest)."""
        axes = [self.origin[a] + self.voxel * np.arange(n) for a, n in enumerate(self.shape)]
        grid = np.meshgrid(*axes, indexing="ij")
        return np.stack([g.ravel() for g in grid], axis=1)

    def index_to_world(self):
        """(4, 4) the map of voxel indices (i, j, k, 1) to world points (column vectors)."""
        rotation = np.eye(3) if self.space is None else np.asarray(self.space.rotation, dtype=np.float64).T
        shift = np.zeros(3) if self.space is None else np.asarray(self.space.origin, dtype=np.float64)
        matrix = np.eye(4)
        matrix[:3, :3] = rotation * self.voxel
        matrix[:3, 3] = rotation @ self.origin + shift
        return matrix

    def scatter(self, medium):
        """(nx, ny, nz, 3) σ_s·φ/(4π), W·m⁻³·sr⁻¹: the isotropic in-scattered radiance per metre."""
        return self.fluence * (np.asarray(medium.scattering, dtype=np.float64) / (4.0 * np.pi))


def light_box(beams, z_bottom):
    """(lo, hi) (3,) the box of the beams' light in water space: their cross-sections from the
    water's top down to ``z_bottom`` (m)."""
    top = float(beams.top[:, :, 2].max())
    q = np.concatenate([beams.cross_section(z_bottom), beams.top[:, :, :2]], axis=1).reshape(-1, 2)
    lo = np.array([*q.min(axis=0), min(z_bottom, top)])
    hi = np.array([*q.max(axis=0), top])
    return lo, hi


def grid_layout(lo, hi, voxel):
    """(origin (3,), shape (3,)) of voxels of size ``voxel`` covering [lo, hi]; ``CausticInputError``
    naming the setting when there would be more than ``MAX_VOXELS``."""
    voxel = float(voxel)
    if not (np.isfinite(voxel) and voxel > 0.0):
        raise CausticInputError(f"volume voxel must be a positive size in metres, got {voxel}")
    extent = np.maximum(np.asarray(hi, np.float64) - np.asarray(lo, np.float64), 0.0)
    shape = np.maximum(np.ceil(extent / voxel).astype(np.int64), 1)
    count = int(np.prod(shape))
    if count > MAX_VOXELS:
        need = float((np.prod(extent) / MAX_VOXELS) ** (1.0 / 3.0))
        raise CausticInputError(f"volume voxel {voxel:g} m makes {count:,} voxels over the lit water "
                                f"({extent[0]:.2f} × {extent[1]:.2f} × {extent[2]:.2f} m; at most {MAX_VOXELS:,}): "
                                f"use --volume-voxel {need * 1.01:.3g} or more")
    centre = 0.5 * (np.asarray(lo, np.float64) + np.asarray(hi, np.float64))
    origin = centre - 0.5 * voxel * (shape - 1)
    return origin, shape


def fluence_at_points(beams, points, medium=None, blocked_below=None, pair_budget=PAIR_BUDGET):
    """(P, 3) fluence φ (W/m²) per channel per unit light colour at ``points`` (P, 3) in water
    space (module docstring); ``medium``: a ``Medium`` (None or clear: none); ``blocked_below``:
    (M, 3) corner heights of the underwater shadows (``RefractedReach.corner_heights``), or None."""
    points = np.asarray(points, dtype=np.float64)
    out = np.zeros((len(points), CHANNELS))
    if not len(beams) or not len(points):
        return out
    medium = None if medium is None or medium.clear else medium
    blocked = None if blocked_below is None else np.asarray(blocked_below, dtype=np.float64).reshape(len(beams), 3)
    bias = reach_bias(points) if blocked is not None else 0.0
    grid = PointGrid(beams, points)
    floor = beams.area_floor()
    for chunk in grid.beam_chunks(pair_budget):
        beam_idx, point_idx = grid.candidate_pairs(chunk)
        if not len(beam_idx):
            continue
        x = points[point_idx]
        edge, area2, inside = watertight_inside(beams, x, beam_idx)
        keep = np.flatnonzero(inside)
        if not len(keep):
            continue
        bary = edge[keep] / area2[keep, None]
        rows, x, pidx = beam_idx[keep], x[keep], point_idx[keep]
        top = beams.top[rows]
        below = x[:, 2] <= np.sum(bary * top[:, :, 2], axis=1)
        bary, rows, x, pidx, top, keep = bary[below], rows[below], x[below], pidx[below], top[below], keep[below]
        d = np.einsum("nk,nkj->nj", bary, beams.directions[rows])
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
        dz = np.maximum(-d[:, 2], MIN_DZ)
        e_normal = beams.power[rows] / np.maximum(0.5 * np.abs(area2[keep]), floor[rows]) / dz
        if blocked is not None:
            lit = x[:, 2:3] >= blocked[rows] - bias
            e_normal = e_normal * np.where(lit.all(axis=1), 1.0, np.sum(bary * lit, axis=1))
        weighted = (e_normal[:, None] * np.ones(CHANNELS) if medium is None
                    else e_normal[:, None] * beam_transmittance(medium, bary, top[:, :, 2], x[:, 2], dz))
        for channel in range(CHANNELS):
            out[:, channel] += np.bincount(pidx, weights=weighted[:, channel], minlength=len(points))
    return out


def bake_volume(state, voxel=DEFAULT_VOXEL, medium=None):
    """The ``VolumeGrid`` of a ``FrameState``'s refracted beams (water space, down to its lowest
    receiver), with its medium (``medium``, default ``state.medium``) and underwater shadows
    (each corner's light ends at its first hit on any object, as the shafts')."""
    medium = getattr(state, "medium", None) if medium is None else medium
    beams = state.beams
    if not len(beams):
        lo = hi = np.zeros(3)
    else:
        lo, hi = light_box(beams, state.z_bottom)
    origin, shape = grid_layout(lo, hi, voxel)
    grid = VolumeGrid(origin, float(voxel), np.zeros((*shape, CHANNELS)), getattr(state.scene, "space", None))
    if len(beams):
        blocked = None if state.reach is None else state.reach.corner_heights(np.arange(len(beams)), -1)
        phi = fluence_at_points(beams, grid.centres(), medium, blocked)
        grid.fluence = (phi * np.asarray(beams.colour, dtype=np.float64)[None, :]).reshape(*shape, CHANNELS)
    return grid

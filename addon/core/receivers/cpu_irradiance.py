"""CPU backend: irradiance of a ``BeamSet`` at arbitrary receiver points, vectorised.

Every (beam, point) pair whose point may lie in the beam comes from the candidate search
(``candidates``: no Python loop over beams or points). Each pair gets the exact test of
PHYSICS.md:
the point's xy inside the cross-section q₀q₁q₂(z) at its own height, below the
water surface, and

    E = H(z) · max(0, N·(−d)) / |d.z|,   H(z) = Φ / max(|a(z)|, a₀/C),

d the refracted direction interpolated at the point's barycentrics, a₀ the area of
the beam's water triangle projected on the slicing plane. Point samples of Φ/|a|
are unbiased estimates of a pixel's mean irradiance, but where a beam collapses
through a focus |a| → 0; the cap C (``beams.MAX_CONCENTRATION``) bounds the flux density
at C times the beam's own density at the surface, so values stay finite. The
energy it withholds is measured by the tests (it is tiny for C = 10⁴).

Underwater shadows (``blocked_below``, from ``shadows.RefractedReach.corner_heights``): beam
corner i's light reaches a point at height z only if z ≥ hᵢ − bias (hᵢ where its refracted
ray first meets another underwater object), so a pair's H is multiplied by Σ bᵢ·[z ≥ hᵢ − bias]
at the point's barycentrics b: a partly blocked beam fades linearly across its cross-section.
bias = ``shadows.reach_bias(positions)`` (4·10⁻⁶ of the points' largest |coordinate|). Pairs
with no corner blocked keep H exactly (the weight is not formed), so heights of −inf
everywhere give bit for bit the unshadowed result.

Water as a medium (``medium``, a ``core.medium.Medium``): each pair's H is multiplied per channel
by exp(−σ_t·L), L = (z_surface − z)/|d_z| the refracted ray's path in the water, with z_surface =
Σ bᵢ·pᵢ.z and d the interpolated direction at the point (PHYSICS.md, "Water as a medium"). The
sums are then per channel: V (P, 3 channels, 3 axes) and Σ H (P, 3). A clear medium (or None)
takes the code path of before, bit for bit.
"""

import numpy as np

from ..light.beams import EDGES
from ..occlusion.shadows import reach_bias
from ..water.medium import beam_transmittance
from .candidates import PAIR_BUDGET, PointGrid, beams_reaching_rows

VECTOR, INTENSITY = "vector", "intensity"
MODES = (VECTOR, INTENSITY)


def irradiance_at_points(beams, positions, normals, mode=VECTOR, pair_budget=PAIR_BUDGET, prefiltered=False,
                         blocked_below=None, medium=None):
    """Irradiance (P, 3) RGB, W/m², at ``positions`` (P, 3) with unit ``normals`` (P, 3).

    mode: ``vector`` sums flux-scaled light vectors and takes max(0, N·V) (exact on
        walls); ``intensity`` sums H and applies the flat-water direction's cosine.
    pair_budget: candidate (beam, point) pairs processed at once (memory bound).
    blocked_below: (M, 3) heights (m) below which each beam corner's light is blocked for
        these points (``RefractedReach.corner_heights(rows, receiver)`` of the beams passed),
        or None (no underwater shadows); see the module docstring.
    medium: a ``core.medium.Medium`` absorbing along the beams (None or clear: none).
    """
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}; expected one of {MODES}")
    vectors, density = light_sums(beams, positions, pair_budget, prefiltered, blocked_below,
                                  want_vectors=mode == VECTOR, medium=medium)
    return resolve_irradiance(beams, vectors, density, normals, mode)


def light_sums(beams, positions, pair_budget=PAIR_BUDGET, prefiltered=False, blocked_below=None, want_vectors=True,
               medium=None):
    """Per point: V = Σ H·(−d)/|d.z| (P, 3) and Σ H (P,) over the beams containing it,
    per unit light colour (W/m²). ``prefiltered``: the beams were already culled to the
    points' box (e.g. by the frame's hierarchy), so the flat box test is skipped.
    ``blocked_below``: (M, 3) corner heights aligned with ``beams`` (see ``irradiance_at_points``);
    ``want_vectors`` False: V is left 0 (intensity mode needs only Σ H). ``medium``: a non-clear
    ``Medium`` makes the sums per channel, V (P, 3, 3) and Σ H (P, 3), each beam's H times its
    transmittance exp(−σ_t·L) to the point."""
    positions = np.asarray(positions, dtype=np.float64)
    count = len(positions)
    medium = None if medium is None or medium.clear else medium
    vectors = np.zeros((count, 3)) if medium is None else np.zeros((count, 3, 3))
    density = np.zeros(count) if medium is None else np.zeros((count, 3))
    blocked = None if blocked_below is None else np.asarray(blocked_below, dtype=np.float64).reshape(len(beams), 3)
    if len(beams) and count and not prefiltered:
        rows = beams_reaching_rows(beams, positions)
        if len(rows) != len(beams):
            beams = beams.subset(rows)
            blocked = None if blocked is None else blocked[rows]
    if len(beams) and count:
        shadow = None if blocked is None else (blocked, reach_bias(positions))
        grid = PointGrid(beams, positions)
        for chunk in grid.beam_chunks(pair_budget):
            beam_idx, point_idx = grid.candidate_pairs(chunk)
            _accumulate(beams, positions, beam_idx, point_idx, vectors if want_vectors else None, density, shadow,
                        medium)
    return vectors, density


def lit_share(barycentrics, z, heights, bias):
    """(n,) Σ bᵢ·[z ≥ hᵢ − bias] for pairs with barycentrics (n, 3), point heights z (n,) and
    corner heights (n, 3), m; exactly 1 where no corner is blocked."""
    lit = z[:, None] >= heights - bias
    return np.where(lit.all(axis=1), 1.0, np.sum(barycentrics * lit, axis=1))


def resolve_irradiance(beams, vectors, density, normals, mode):
    """RGB irradiance (P, 3) from the light sums, for either accumulation mode; per-channel sums
    (a medium: V (P, 3, 3), Σ H (P, 3)) give each channel from its own sum."""
    normals = np.asarray(normals, dtype=np.float64)
    colour = np.asarray(beams.colour, dtype=np.float64)
    if np.ndim(density) == 2:
        if mode == VECTOR:
            cosine = np.maximum(0.0, np.einsum("pj,pcj->pc", normals, vectors))
            return cosine * colour[None, :]
        flat = -beams.flat_direction
        flat_cos = np.maximum(0.0, normals @ flat) / max(abs(flat[2]), 1e-6)
        return density * flat_cos[:, None] * colour[None, :]
    if mode == VECTOR:
        cosine = np.maximum(0.0, np.sum(normals * vectors, axis=1))
        return cosine[:, None] * colour[None, :]
    flat = -beams.flat_direction
    flat_cos = np.maximum(0.0, normals @ flat) / max(abs(flat[2]), 1e-6)
    return (density * flat_cos)[:, None] * colour[None, :]


def watertight_inside(beams, x, beam_idx):
    """Which points ``x`` (n, 3) lie inside the cross-section of beam ``beam_idx`` (n,) at their
    depth: ``(edge, area2, inside)``, edge the three signed edge functions (m²), area2 twice the
    cross-section's signed area (m²). Each edge is evaluated from its lower
    vertex id, so a shared edge gives exactly opposite values in both neighbouring beams and a
    point on it belongs to exactly one (watertight: no gaps, no doubles)."""
    q = beams.cross_section(x[:, 2], rows=beam_idx)  # (n, 3, 2)
    ids = beams.vertex_ids[beam_idx]
    edge = np.empty((len(x), 3))
    ties = []
    for k, (a, b) in enumerate(EDGES):  # three edges, not a loop over data
        forward = ids[:, a] < ids[:, b]
        u = np.where(forward[:, None], q[:, a], q[:, b])
        v = np.where(forward[:, None], q[:, b], q[:, a])
        canonical = (v[:, 0] - u[:, 0]) * (x[:, 1] - u[:, 1]) - (v[:, 1] - u[:, 1]) * (x[:, 0] - u[:, 0])
        sign = np.where(forward, 1.0, -1.0)
        edge[:, k] = sign * canonical
        ties.append((canonical == 0.0, sign))
    area2 = edge.sum(axis=1)
    orient = np.sign(area2)
    inside = area2 != 0.0
    for k, (on_edge, sign) in enumerate(ties):
        inside &= (orient * edge[:, k] > 0.0) | (on_edge & (orient * sign > 0.0))
    return edge, area2, inside


def _accumulate(beams, positions, beam_idx, point_idx, light_vectors, density, shadow=None, medium=None):
    """Exact inside test and irradiance for candidate pairs; adds into the sums. ``shadow``:
    (blocked_below (M, 3), bias) or None; ``medium``: a non-clear ``Medium`` (per-channel sums)
    or None."""
    top = beams.top[beam_idx]  # (n, 3, 3)
    dirs = beams.directions[beam_idx]
    x = positions[point_idx]
    edge, area2, inside = watertight_inside(beams, x, beam_idx)
    if not inside.any():
        return
    keep = np.nonzero(inside)[0]
    bary = edge[keep] / area2[keep, None]
    top, dirs, x, pidx = top[keep], dirs[keep], x[keep], point_idx[keep]
    surface_z = np.sum(bary * top[:, :, 2], axis=1)
    below = x[:, 2] <= surface_z
    if not below.all():
        bary, top, dirs, x, pidx, keep = bary[below], top[below], dirs[below], x[below], pidx[below], keep[below]
    area = np.maximum(0.5 * np.abs(area2[keep]), beams.area_floor()[beam_idx[keep]])
    h = beams.power[beam_idx[keep]] / area
    if shadow is not None:
        h = h * lit_share(bary, x[:, 2], shadow[0][beam_idx[keep]], shadow[1])
    count = len(positions)
    if medium is not None:
        _accumulate_medium(medium, bary, top, dirs, x, pidx, h, count, light_vectors, density)
        return
    density += np.bincount(pidx, weights=h, minlength=count)
    if light_vectors is None:  # intensity mode: Σ H is all it needs
        return
    d = np.einsum("nk,nkj->nj", bary, dirs)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
    scale = h / np.maximum(-d[:, 2], 1e-6)
    for axis in range(3):
        light_vectors[:, axis] += np.bincount(pidx, weights=-d[:, axis] * scale, minlength=count)


def _accumulate_medium(medium, bary, top, dirs, x, pidx, h, count, light_vectors, density):
    """Per-channel sums for pairs already inside: H times exp(−σ_t·L) (``medium.beam_transmittance``)."""
    d = np.einsum("nk,nkj->nj", bary, dirs)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
    dz = np.maximum(-d[:, 2], 1e-6)
    weighted = h[:, None] * beam_transmittance(medium, bary, top[:, :, 2], x[:, 2], dz)  # (n, 3)
    for channel in range(3):
        density[:, channel] += np.bincount(pidx, weights=weighted[:, channel], minlength=count)
        if light_vectors is not None:
            scale = weighted[:, channel] / dz
            for axis in range(3):
                light_vectors[:, channel, axis] += np.bincount(pidx, weights=-d[:, axis] * scale, minlength=count)

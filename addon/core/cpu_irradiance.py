"""CPU backend: irradiance of a ``BeamSet`` at arbitrary receiver points, vectorised.

Every (beam, point) pair whose point may lie in the beam is found by binning, with
no Python loop over beams or points: points go into cells of a sheared grid (x and
y measured along the flat-water refraction direction, so oblique beams stay
compact) stacked in height slabs; each beam lists the cells its cross-sections
cover within each slab. Each candidate pair then gets the exact test of PHYSICS.md:
the point's xy inside the cross-section q₀q₁q₂(z) at its own height, below the
water surface, and

    E = H(z) · max(0, N·(−d)) / |d.z|,   H(z) = Φ / max(|a(z)|, a₀/C),

d the refracted direction interpolated at the point's barycentrics, a₀ the area of
the beam's water triangle projected on the slicing plane. Point samples of Φ/|a|
are unbiased estimates of a pixel's mean irradiance, but where a beam collapses
through a focus |a| → 0; the cap C (``MAX_CONCENTRATION``) bounds the flux density
at C times the beam's own density at the surface, so values stay finite. The
energy it withholds is measured by the tests (it is tiny for C = 10⁴).
"""

from dataclasses import dataclass

import numpy as np

from .ranges import chunks_by_weight, expand_boxes, expand_ranges

VECTOR, INTENSITY = "vector", "intensity"
MODES = (VECTOR, INTENSITY)

_EDGES = ((1, 2), (2, 0), (0, 1))  # edge opposite corner k: (a, b)
MAX_CONCENTRATION = 1e4  # C: a beam's flux density is capped at C × its density at the surface
FLOAT32_PAD = 1e-6  # relative widening of each beam's cells (≈ 8 float32 ulps)


def irradiance_at_points(beams, positions, normals, mode=VECTOR, pair_budget=2_000_000):
    """Irradiance (P, 3) RGB, W/m², at ``positions`` (P, 3) with unit ``normals`` (P, 3).

    mode: ``vector`` sums flux-scaled light vectors and takes max(0, N·V) (exact on
        walls); ``intensity`` sums H and applies the flat-water direction's cosine.
    pair_budget: candidate (beam, point) pairs processed at once (memory bound).
    """
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}; expected one of {MODES}")
    vectors, density = light_sums(beams, positions, pair_budget)
    return resolve_irradiance(beams, vectors, density, normals, mode)


def light_sums(beams, positions, pair_budget=2_000_000):
    """Per point: V = Σ H·(−d)/|d.z| (P, 3) and Σ H (P,) over the beams containing it,
    per unit light colour (W/m²)."""
    positions = np.asarray(positions, dtype=np.float64)
    count = len(positions)
    vectors = np.zeros((count, 3))
    density = np.zeros(count)
    if len(beams) and count:
        beams = _beams_reaching(beams, positions)
    if len(beams) and count:
        grid = _PointGrid(beams, positions)
        for chunk in grid.beam_chunks(pair_budget):
            beam_idx, point_idx = grid.candidate_pairs(chunk)
            _accumulate(beams, positions, beam_idx, point_idx, vectors, density)
    return vectors, density


def resolve_irradiance(beams, vectors, density, normals, mode):
    """RGB irradiance (P, 3) from the light sums, for either accumulation mode."""
    normals = np.asarray(normals, dtype=np.float64)
    colour = np.asarray(beams.colour, dtype=np.float64)
    if mode == VECTOR:
        cosine = np.maximum(0.0, np.sum(normals * vectors, axis=1))
        return cosine[:, None] * colour[None, :]
    flat = -beams.flat_direction
    flat_cos = np.maximum(0.0, normals @ flat) / max(abs(flat[2]), 1e-6)
    return (density * flat_cos)[:, None] * colour[None, :]


@dataclass
class PointBins:
    """Candidate beams per receiver point, as CSR lists (for the GPU gather).

    beams: the beams that reach the points' box (indices below refer to it).
    point_cell: (P,) the cell of each point; cell_start: (C + 1,); cell_beams: (nnz,)
    so the beams to test for point p are cell_beams[cell_start[c]:cell_start[c + 1]],
    c = point_cell[p]. The last cell is empty (points above every beam).
    """

    beams: object
    point_cell: np.ndarray
    cell_start: np.ndarray
    cell_beams: np.ndarray


def bin_points(beams, positions, pair_budget=2_000_000):
    """The candidate lists that ``light_sums`` tests, as ``PointBins``."""
    positions = np.asarray(positions, dtype=np.float64)
    beams = _beams_reaching(beams, positions) if len(beams) and len(positions) else beams
    if not (len(beams) and len(positions)):
        return PointBins(beams, np.zeros(len(positions), np.int64), np.zeros(2, np.int64), np.zeros(0, np.int64))
    grid = _PointGrid(beams, positions)
    occupied = np.unique(grid.sorted_keys[grid.first_usable:])
    point_keys = np.empty(len(positions), dtype=np.int64)
    point_keys[grid.order] = grid.sorted_keys
    point_cell = np.where(point_keys >= 0, np.searchsorted(occupied, point_keys), len(occupied))
    pair_cells, pair_beams = [], []
    step = grid.beam_step(pair_budget)
    for start in range(0, len(beams), step):
        beam, keys = grid.beam_cells(start, min(start + step, len(beams)))
        slot = np.searchsorted(occupied, keys)
        hit = (slot < len(occupied)) & (occupied[np.minimum(slot, len(occupied) - 1)] == keys)
        pair_cells.append(slot[hit])
        pair_beams.append(beam[hit])
    cells = np.concatenate(pair_cells)
    order = np.argsort(cells, kind="stable")
    counts = np.bincount(cells, minlength=len(occupied) + 1)
    cell_start = np.concatenate([[0], np.cumsum(counts)])
    return PointBins(beams, point_cell, cell_start, np.concatenate(pair_beams)[order])


def _beams_reaching(beams, positions):
    """The beams whose bounding box between the points' lowest and highest heights
    overlaps the points' bounding box (a cheap cull before binning)."""
    lo, hi = positions.min(axis=0), positions.max(axis=0)
    z_top = np.minimum(beams.top[:, :, 2].max(axis=1), hi[2])
    reach = z_top >= lo[2]
    corners = np.concatenate([beams.cross_section(lo[2]), beams.cross_section(z_top)], axis=1)
    pad = FLOAT32_PAD * max(float(np.abs(positions).max()), float(np.abs(beams.top).max()))  # float32 rounding of the GPU test
    reach &= np.all(corners.max(axis=1) >= lo[:2] - pad, axis=1) & np.all(corners.min(axis=1) <= hi[:2] + pad, axis=1)
    return beams if reach.all() else beams.subset(reach)


def _accumulate(beams, positions, beam_idx, point_idx, light_vectors, density):
    """Exact inside test and irradiance for candidate pairs; adds into the sums."""
    top = beams.top[beam_idx]  # (n, 3, 3)
    dirs = beams.directions[beam_idx]
    ids = beams.vertex_ids[beam_idx]
    x = positions[point_idx]
    q = beams.cross_section(x[:, 2], rows=beam_idx)  # (n, 3, 2)

    edge = np.empty((len(x), 3))
    inside = np.ones(len(x), dtype=bool)
    tie_ok = []
    for k, (a, b) in enumerate(_EDGES):  # three edges, not a loop over data
        # Evaluate each edge from its lower vertex id so a shared edge gives exactly
        # opposite values in both neighbouring beams (watertight: no gaps, no doubles).
        forward = ids[:, a] < ids[:, b]
        u = np.where(forward[:, None], q[:, a], q[:, b])
        v = np.where(forward[:, None], q[:, b], q[:, a])
        canonical = (v[:, 0] - u[:, 0]) * (x[:, 1] - u[:, 1]) - (v[:, 1] - u[:, 1]) * (x[:, 0] - u[:, 0])
        sign = np.where(forward, 1.0, -1.0)
        edge[:, k] = sign * canonical
        tie_ok.append((canonical == 0.0, sign))
    area2 = edge.sum(axis=1)  # twice the signed cross-section area
    orient = np.sign(area2)
    for k, (on_edge, sign) in enumerate(tie_ok):
        inside &= (orient * edge[:, k] > 0.0) | (on_edge & (orient * sign > 0.0))
    inside &= area2 != 0.0
    if not inside.any():
        return
    keep = np.nonzero(inside)[0]
    bary = edge[keep] / area2[keep, None]
    top, dirs, x, pidx = top[keep], dirs[keep], x[keep], point_idx[keep]
    surface_z = np.sum(bary * top[:, :, 2], axis=1)
    below = x[:, 2] <= surface_z
    if not below.all():
        bary, top, dirs, x, pidx, keep = bary[below], top[below], dirs[below], x[below], pidx[below], keep[below]
    d = np.einsum("nk,nkj->nj", bary, dirs)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
    area = np.maximum(0.5 * np.abs(area2[keep]), beams.surface_area()[beam_idx[keep]] / MAX_CONCENTRATION)
    h = beams.power[beam_idx[keep]] / area
    scale = h / np.maximum(-d[:, 2], 1e-6)
    count = len(positions)
    density += np.bincount(pidx, weights=h, minlength=count)
    for axis in range(3):
        light_vectors[:, axis] += np.bincount(pidx, weights=-d[:, axis] * scale, minlength=count)


class _PointGrid:
    """Receiver points binned in (height slab, sheared xy cell)."""

    def __init__(self, beams, positions):
        self.beams = beams
        flat = beams.flat_direction
        self.shear = flat[:2] / min(flat[2], -1e-6)  # xy drift per metre of height
        top_z = beams.top[:, :, 2].max()
        z = positions[:, 2]
        usable = z <= top_z
        self.z_lo = float(z[usable].min()) if usable.any() else top_z
        self.z_hi = float(min(z[usable].max(), top_z)) if usable.any() else top_z

        size = float(np.median(np.ptp(beams.top[:, :, :2], axis=1).max(axis=1)))
        tan = beams.directions[:, :, :2] / beams.directions[:, :, 2:3] - self.shear
        spread = float(np.median(np.ptp(tan, axis=1).max(axis=1) + np.abs(tan).max(axis=(1, 2))))
        depth = self.z_hi - self.z_lo
        uv = self._sheared(positions[:, :2], z)
        self.uv_lo = uv[usable].min(axis=0) if usable.any() else np.zeros(2)
        extent = (uv[usable].max(axis=0) - self.uv_lo) if usable.any() else np.zeros(2)
        self.cell = _best_cell_size(size, len(beams), int(usable.sum()), extent)
        self.slabs = int(np.clip(np.ceil(depth * spread / max(size, self.cell)), 1, 64))
        self.slab_height = max(depth / self.slabs, 1e-12)
        cells = np.maximum(np.ceil(extent / self.cell), 1).astype(np.int64)
        while cells.prod() * self.slabs > 1 << 26:  # keep cell ids and memory sane
            self.cell *= 2.0
            cells = np.maximum(np.ceil(extent / self.cell), 1).astype(np.int64)
        self.cells = cells
        # Beams list the cells their sections cover, widened by the float32 rounding of
        # the GPU's test (points and sections in float32): a point rounded across a cell
        # boundary must still find the beam that holds it there (else holes on grid lines).
        scale = max(float(np.abs(uv[usable]).max(initial=0.0)), float(np.abs(beams.top).max()), self.cell)
        self.pad = FLOAT32_PAD * scale
        cx, cy = self._cell_of(uv)
        slab = self._slab_of(z)
        keys = (slab * cells[1] + cy) * cells[0] + cx
        keys[~usable] = -1
        self.occupied_slabs = np.unique(slab[usable])
        order = np.argsort(keys, kind="stable")
        self.sorted_keys = keys[order]
        self.order = order
        self.first_usable = int(np.searchsorted(self.sorted_keys, 0))

    def _sheared(self, xy, z):
        return xy - z[:, None] * self.shear[None, :]

    def _cell_of(self, uv):
        c = np.floor((uv - self.uv_lo) / self.cell).astype(np.int64)
        return np.clip(c[:, 0], 0, self.cells[0] - 1), np.clip(c[:, 1], 0, self.cells[1] - 1)

    def _slab_of(self, z):
        s = np.floor((z - self.z_lo) / self.slab_height).astype(np.int64)
        return np.clip(s, 0, self.slabs - 1)

    def beam_cells(self, start, stop):
        """(beam index, cell key) for beams[start:stop] over every occupied slab they reach."""
        top = self.beams.top[start:stop]
        dirs = self.beams.directions[start:stop]
        slabs = self.occupied_slabs
        z0 = self.z_lo + slabs * self.slab_height  # (K,)
        beam_top = top[:, :, 2].max(axis=1)  # (n,)
        z1 = np.minimum(z0[None, :] + self.slab_height, beam_top[:, None])  # (n, K)
        corners = []
        for zz in (np.broadcast_to(z0[None, :], z1.shape), z1):
            t = (zz[:, :, None] - top[:, None, :, 2]) / dirs[:, None, :, 2]  # (n, K, 3)
            q = top[:, None, :, :2] + dirs[:, None, :, :2] * t[..., None]  # (n, K, 3, 2)
            corners.append(q - zz[:, :, None, None] * self.shear)
        corners = np.concatenate(corners, axis=2)  # (n, K, 6, 2) in sheared coordinates
        lo = np.floor((corners.min(axis=2) - self.pad - self.uv_lo) / self.cell).astype(np.int64)
        hi = np.floor((corners.max(axis=2) + self.pad - self.uv_lo) / self.cell).astype(np.int64)
        lo = np.maximum(lo, 0)
        hi = np.minimum(hi, self.cells - 1)
        hi[z1 < z0[None, :]] = -1  # slabs above the beam's top: nothing
        beam, slab = np.meshgrid(np.arange(start, stop), slabs, indexing="ij")
        lo, hi = lo.reshape(-1, 2), hi.reshape(-1, 2)
        owner, cx, cy = expand_boxes(lo[:, 0], lo[:, 1], hi[:, 0], hi[:, 1])
        keys = (slab.ravel()[owner] * self.cells[1] + cy) * self.cells[0] + cx
        return beam.ravel()[owner], keys

    def beam_step(self, pair_budget):
        """Beams per ``beam_cells`` call so that its (beam, cell) keys stay near ``pair_budget``."""
        return max(1, pair_budget // max(16 * len(self.occupied_slabs), 1))

    def beam_chunks(self, pair_budget):
        """Beam ranges whose candidate pairs fit ``pair_budget``, as (beam, cell) lists."""
        step = self.beam_step(pair_budget)
        for start in range(0, len(self.beams), step):
            stop = min(start + step, len(self.beams))
            beam, keys = self.beam_cells(start, stop)
            lo = np.searchsorted(self.sorted_keys, keys, side="left")
            hi = np.searchsorted(self.sorted_keys, keys, side="right")
            counts = hi - lo
            for a, b in chunks_by_weight(counts, pair_budget):
                yield beam[a:b], lo[a:b], counts[a:b]

    def candidate_pairs(self, chunk):
        beam, lo, counts = chunk
        owner, rank = expand_ranges(counts)
        return beam[owner], self.order[lo[owner] + rank]


def _best_cell_size(beam_size, beam_count, point_count, extent):
    """Cell edge (m) minimising the binning work: (beam, cell) keys plus candidate pairs.

    A beam of footprint ``beam_size`` covers ≈ (size/c + 1)² cells of edge c, each
    holding ≈ ρc² points (ρ points per m² of sheared area).
    """
    area = max(float(np.prod(np.maximum(extent, beam_size))), 1e-18)
    density = point_count / area
    sizes = max(beam_size, 1e-9) * np.array([0.25, 0.5, 1.0, 2.0, 4.0, 8.0])
    cost = beam_count * (beam_size / sizes + 1.0) ** 2 * (1.0 + 3.0 * density * sizes**2)
    return float(sizes[np.argmin(cost)])

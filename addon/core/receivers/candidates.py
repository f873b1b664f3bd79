"""Candidate search: which (beam, receiver point) pairs may interact, without a Python loop.

Two levels, one box test. First the beams that can reach the points' bounding box at all:
``beams_reaching`` uses the hierarchy's per-beam box test (``hierarchy.beams_meeting_box``,
the test ``BeamHierarchy.cull_and_clamp`` applies to the beams of undecided leaves), or the
rows the hierarchy culled for a whole frame. Then, within the box, ``PointGrid`` bins the
points in height slabs × cells of a grid sheared along the flat-water refraction direction
(so oblique beams stay compact); each beam lists the cells its cross-sections cover per slab,
and candidate pairs are expanded from those lists in chunks of bounded size.

The CPU kernel (``cpu_irradiance``) tests the pairs exactly; the GPU gather gets the same
lists as CSR arrays (``bin_points``).
"""

from dataclasses import dataclass

import numpy as np

from ..light.hierarchy import beams_meeting_box
from ..ranges import chunks_by_weight, expand_boxes, expand_ranges

FLOAT32_PAD = 1e-6  # relative widening of boxes and cells (≈ 8 float32 ulps) for the GPU's float32 tests


def points_box(positions):
    """(2, 3) bounding box (min, max) of points (P, 3), m."""
    positions = np.asarray(positions, dtype=np.float64)
    return np.stack([positions.min(axis=0), positions.max(axis=0)])


def float32_pad(beams, positions):
    """Widening (m) that absorbs float32 rounding of the GPU's tests at this scene's scale."""
    return FLOAT32_PAD * max(float(np.abs(positions).max(initial=0.0)), float(np.abs(beams.top).max(initial=0.0)))


def beams_reaching_rows(beams, positions):
    """Rows (K,) of the beams whose bounding box between the points' lowest and highest heights
    overlaps the points' bounding box (grown by ``float32_pad``): a cheap cull before binning."""
    return np.flatnonzero(beams_meeting_box(beams, points_box(positions), float32_pad(beams, positions)))


def beams_reaching(beams, positions):
    """``beams_reaching_rows`` as a beam subset (the beams themselves when all reach)."""
    rows = beams_reaching_rows(beams, positions)
    return beams if len(rows) == len(beams) else beams.subset(rows)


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


# Candidate (beam, point) pairs tested at once: ~50 MB of temporaries. Larger chunks gain no speed,
# and on machines where fresh memory is costly to map (these VMs: 1 s per GB) they lose several-fold.
PAIR_BUDGET = 250_000


def bin_points(beams, positions, pair_budget=PAIR_BUDGET, prefiltered=False):
    """The candidate lists that ``cpu_irradiance.light_sums`` tests, as ``PointBins``;
    ``prefiltered``: the beams were already culled to the points' box (no flat box test)."""
    positions = np.asarray(positions, dtype=np.float64)
    if len(beams) and len(positions) and not prefiltered:
        beams = beams_reaching(beams, positions)
    if not (len(beams) and len(positions)):
        return PointBins(beams, np.zeros(len(positions), np.int64), np.zeros(2, np.int64), np.zeros(0, np.int64))
    grid = PointGrid(beams, positions)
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



class PointGrid:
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
        tan = beams.slope - self.shear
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
        offset = self.beams.offset[start:stop, None]  # (n, 1, 3, 2)
        slope = self.beams.slope[start:stop, None]
        slabs = self.occupied_slabs
        z0 = self.z_lo + slabs * self.slab_height  # (K,)
        beam_top = self.beams.top[start:stop, :, 2].max(axis=1)  # (n,)
        z1 = np.minimum(z0[None, :] + self.slab_height, beam_top[:, None])  # (n, K)
        corners = []
        for zz in (np.broadcast_to(z0[None, :], z1.shape), z1):
            z = zz[:, :, None, None]
            corners.append(offset + slope * z - z * self.shear)  # (n, K, 3, 2) sheared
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

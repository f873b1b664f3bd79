"""Rasterise a receiver's UV layout: which surface point each texel centre shows.

Texel (i, j) of a W×H image has its centre at UV ((i+0.5)/W, (j+0.5)/H); row j = 0
is v = 0 (Blender stores image pixels bottom row first).
"""

from dataclasses import dataclass

import numpy as np

from ..ranges import chunks_by_weight, expand_boxes


@dataclass
class TexelSamples:
    """Surface samples behind the covered texels of one image.

    texel: (K,) flat pixel index j·W + i.
    positions: (K, 3) surface points, m; normals: (K, 3) unit shading normals.
    """

    texel: np.ndarray
    positions: np.ndarray
    normals: np.ndarray


def rasterize_uv(uv, positions, normals, width, height, budget=4_000_000, rows=None):
    """Sample the triangles ``uv`` (T, 3, 2) at every texel centre they cover.

    positions (T, 3, 3) and normals (T, 3, 3) are the corners' surface points and
    shading normals; both are interpolated barycentrically. A texel on an edge
    shared by two triangles takes the first. Triangles with no UV area are skipped.
    rows: (first, stop) to sample only image rows first ≤ j < stop (a band, so memory stays
    bounded for big images); texel indices stay those of the whole image.
    """
    uv = np.asarray(uv, dtype=np.float64)
    s = uv * np.array([width, height], dtype=np.float64) - 0.5  # texel-centre units
    area2 = ((s[:, 1, 0] - s[:, 0, 0]) * (s[:, 2, 1] - s[:, 0, 1])
             - (s[:, 2, 0] - s[:, 0, 0]) * (s[:, 1, 1] - s[:, 0, 1]))
    p = np.asarray(positions, dtype=np.float64)
    valid = np.abs(area2) > 1e-12
    lo = np.maximum(np.ceil(s.min(axis=1)), 0).astype(np.int64)
    hi = np.minimum(np.floor(s.max(axis=1)), [width - 1, height - 1]).astype(np.int64)
    if rows is not None:
        lo[:, 1] = np.maximum(lo[:, 1], rows[0])
        hi[:, 1] = np.minimum(hi[:, 1], rows[1] - 1)
    hi[~valid] = lo[~valid] - 1
    boxes = np.maximum(hi - lo + 1, 0).prod(axis=1)

    texels, pos_out, nrm_out = [], [], []
    for start, stop in chunks_by_weight(boxes, budget):
        owner, ix, iy = expand_boxes(lo[start:stop, 0], lo[start:stop, 1], hi[start:stop, 0], hi[start:stop, 1])
        tri = start + owner
        c = s[tri]
        px, py = ix.astype(np.float64), iy.astype(np.float64)
        bary = np.empty((len(tri), 3))
        for k in range(3):
            a, b = c[:, (k + 1) % 3], c[:, (k + 2) % 3]
            bary[:, k] = (b[:, 0] - a[:, 0]) * (py - a[:, 1]) - (b[:, 1] - a[:, 1]) * (px - a[:, 0])
        bary /= area2[tri, None]
        inside = np.all(bary >= -1e-9, axis=1)
        tri, bary = tri[inside], bary[inside]
        texels.append(iy[inside] * width + ix[inside])
        pos_out.append(np.einsum("nk,nkj->nj", bary, p[tri]))
        n = np.einsum("nk,nkj->nj", bary, np.asarray(normals, dtype=np.float64)[tri])
        nrm_out.append(n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300))
    if not texels:
        empty = np.zeros((0, 3))
        return TexelSamples(np.zeros(0, np.int64), empty, empty.copy())
    texel = np.concatenate(texels)
    texel, first = np.unique(texel, return_index=True)
    return TexelSamples(texel, np.concatenate(pos_out)[first], np.concatenate(nrm_out)[first])


def average_subsamples(texel, values, size, sub, rows=None):
    """Texel means (size², C) of values (K, C) sampled at ``texel`` of a (size·sub)² grid.

    Each texel averages its sub × sub samples that lie on the surface (so texels on a UV
    island's edge are not darkened); texels with none stay 0. rows: (first, stop) to return
    only image rows first ≤ j < stop ((stop − first)·size, C), from samples of those rows.
    """
    first, stop = (0, size) if rows is None else rows
    fine = size * sub
    row, col = np.divmod(np.asarray(texel, dtype=np.int64), fine)
    count = (stop - first) * size
    coarse = (row // sub - first) * size + col // sub
    counts = np.bincount(coarse, minlength=count).astype(np.float64)
    sums = np.zeros((count, values.shape[1]))
    for c in range(values.shape[1]):  # a few colour channels
        sums[:, c] = np.bincount(coarse, weights=values[:, c], minlength=count)
    return np.divide(sums, counts[:, None], out=np.zeros_like(sums), where=counts[:, None] > 0)

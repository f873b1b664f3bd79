"""Index, point and draw-list data laid out for GPU textures (numpy only; no ``gpu`` import).

Beams themselves are laid out by ``core.beam_layout``.
"""

import numpy as np

from ..core.light.beam_layout import texture_rows

LIST_WIDTH = 4096  # width of index, sample and draw-list textures
INT_BASE = 4096  # integers are stored as exact floats r + INT_BASE·g (RG32F)


def pack_ints(values):
    """(rows, LIST_WIDTH, 4) float32 holding non-negative integers < 2²⁴·4096 exactly."""
    v = np.asarray(values, dtype=np.int64).ravel()
    data = np.zeros((len(v), 4), dtype=np.float32)
    data[:, 0] = v % INT_BASE
    data[:, 1] = v // INT_BASE
    return texture_rows(data, LIST_WIDTH)


def pack_points(points):
    """(rows, LIST_WIDTH, 4) float32 with xyz of ``points`` (P, 3) and w = 1."""
    data = np.ones((len(points), 4), dtype=np.float32)
    data[:, :3] = points
    return texture_rows(data, LIST_WIDTH)


def pack_draw_list(rows, z_lo, z_hi):
    """(rows, LIST_WIDTH, 4) float32: per beam to draw, its row in its beam texture (an exact
    float, < 2²⁴) and the heights it is drawn over, (row, z_lo, z_hi, 0) in m."""
    data = np.zeros((len(rows), 4), dtype=np.float32)
    data[:, 0] = rows
    data[:, 1] = z_lo
    data[:, 2] = z_hi
    return texture_rows(data, LIST_WIDTH)


def unpack_rows(image, count):
    """The first ``count`` texels of a (rows, width, 4) image, as (count, 4)."""
    return np.asarray(image).reshape(-1, 4)[:count]

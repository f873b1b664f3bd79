"""Beam and index data laid out for GPU textures (numpy only; no ``gpu`` import).

A beam takes BEAM_TEXELS RGBA32F texels (see ``gpu_shaders/beam_lib.glsl``), in the
water's local frame, where float32 keeps sub-millimetre precision.
"""

import numpy as np

from ..core.cpu_irradiance import MAX_CONCENTRATION, _EDGES

BEAM_TEXELS = 5
BEAM_TEX_WIDTH = 4095  # 5 × 819: a beam never straddles two rows
LIST_WIDTH = 4096  # width of index and sample textures
INT_BASE = 4096  # integers are stored as exact floats r + INT_BASE·g (RG32F)


def pack_beams(beams, z_top=None, z_bot=None):
    """(rows, BEAM_TEX_WIDTH, 4) float32 texture data for ``beams``.

    z_top, z_bot: (M,) clamped height span each beam is drawn over (m); default the
    beam's top and a very deep floor (the screen pass always gives the receivers' lowest
    point: proxy volumes need a finite bottom). q_i(z) = o_i + z·s_i with s_i = d_i.xy/d_i.z.
    """
    m = len(beams)
    top, dirs = beams.top, beams.directions
    slope = dirs[:, :, :2] / dirs[:, :, 2:3]  # (M, 3, 2)
    offset = top[:, :, :2] - slope * top[:, :, 2:3]
    ids = beams.vertex_ids
    flags = sum((ids[:, a] < ids[:, b]).astype(np.int64) << k for k, (a, b) in enumerate(_EDGES))
    if z_top is None:
        z_top = top[:, :, 2].max(axis=1)
    if z_bot is None:
        z_bot = np.full(m, -1.0e30)
    texels = np.empty((m, BEAM_TEXELS, 4), dtype=np.float64)
    texels[:, 0] = np.concatenate([offset[:, 0], offset[:, 1]], axis=1)
    texels[:, 1] = np.concatenate([offset[:, 2], slope[:, 0]], axis=1)
    texels[:, 2] = np.concatenate([slope[:, 1], slope[:, 2]], axis=1)
    texels[:, 3, :3] = top[:, :, 2]
    texels[:, 3, 3] = beams.surface_area() / MAX_CONCENTRATION
    texels[:, 4] = np.stack([beams.power, flags, z_top, z_bot], axis=1)
    return _rows(texels.reshape(-1, 4).astype(np.float32), BEAM_TEX_WIDTH)


def pack_ints(values):
    """(rows, LIST_WIDTH, 4) float32 holding non-negative integers < 2²⁴·4096 exactly."""
    v = np.asarray(values, dtype=np.int64).ravel()
    data = np.zeros((len(v), 4), dtype=np.float32)
    data[:, 0] = v % INT_BASE
    data[:, 1] = v // INT_BASE
    return _rows(data, LIST_WIDTH)


def pack_points(points):
    """(rows, LIST_WIDTH, 4) float32 with xyz of ``points`` (P, 3) and w = 1."""
    data = np.ones((len(points), 4), dtype=np.float32)
    data[:, :3] = points
    return _rows(data, LIST_WIDTH)


def _rows(data, width):
    rows = max(1, -(-len(data) // width))
    out = np.zeros((rows * width, 4), dtype=np.float32)
    out[: len(data)] = data
    return out.reshape(rows, width, 4)


def unpack_rows(image, count):
    """The first ``count`` texels of a (rows, width, 4) image, as (count, 4)."""
    return np.asarray(image).reshape(-1, 4)[:count]

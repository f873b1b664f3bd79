"""The UV rasteriser against a hand-computed mapping, and texel-centre conventions."""

import numpy as np

from addon.core.receivers.uv_raster import rasterize_uv


def _quad(uv_lo, uv_hi, world_lo, world_hi):
    """Two triangles mapping the UV rectangle [uv_lo, uv_hi] linearly onto a z = −1 rectangle."""
    (u0, v0), (u1, v1) = uv_lo, uv_hi
    (x0, y0), (x1, y1) = world_lo, world_hi
    uv = np.array([[[u0, v0], [u1, v0], [u1, v1]], [[u0, v0], [u1, v1], [u0, v1]]])
    pos = np.array([[[x0, y0, -1], [x1, y0, -1], [x1, y1, -1]], [[x0, y0, -1], [x1, y1, -1], [x0, y1, -1]]], float)
    return uv, pos, np.tile([0, 0, 1.0], (2, 3, 1))


def test_full_square_maps_texel_centres_linearly():
    """Texel (i, j) of W×H shows the point at UV ((i+½)/W, (j+½)/H), each texel exactly once."""
    uv, pos, nrm = _quad((0, 0), (1, 1), (-2, -1), (2, 1))
    w, h = 16, 8
    s = rasterize_uv(uv, pos, nrm, w, h)
    assert np.array_equal(np.sort(s.texel), np.arange(w * h))
    i, j = s.texel % w, s.texel // w
    assert np.allclose(s.positions[:, 0], -2 + 4 * (i + 0.5) / w)
    assert np.allclose(s.positions[:, 1], -1 + 2 * (j + 0.5) / h)
    assert np.allclose(s.normals, [0, 0, 1])


def test_partial_island_covers_only_its_texels():
    """A UV island over [0.26, 0.74]² of a 10×10 image covers the texels whose centres
    (0.35 … 0.65) lie inside it: 3..6 in each axis."""
    uv, pos, nrm = _quad((0.26, 0.26), (0.74, 0.74), (0, 0), (1, 1))
    s = rasterize_uv(uv, pos, nrm, 10, 10)
    i, j = s.texel % 10, s.texel // 10
    assert set(i) == {3, 4, 5, 6} and set(j) == {3, 4, 5, 6} and len(s.texel) == 16


def test_zero_area_uv_triangles_are_skipped():
    uv = np.array([[[0.1, 0.1], [0.1, 0.1], [0.9, 0.9]]])
    pos = np.zeros((1, 3, 3))
    s = rasterize_uv(uv, pos, np.tile([0, 0, 1.0], (1, 3, 1)), 8, 8)
    assert len(s.texel) == 0


def test_subsample_average_ignores_samples_off_the_surface():
    """2×2 texels of a 4×4 sample grid: a texel averages only its covered samples."""
    from addon.core.receivers.uv_raster import average_subsamples

    texel = np.array([0, 1, 4, 5, 2, 15])  # texel (0,0): 4 samples; (1,0): one; (1,1): one
    values = np.array([[1.0], [2.0], [3.0], [6.0], [7.0], [9.0]])
    image = average_subsamples(texel, values, 2, 2)
    assert np.allclose(image[:, 0], [3.0, 7.0, 0.0, 9.0])

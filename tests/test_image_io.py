"""The EXR/PNG writers: read back by Blender's own image loaders; atomic writes."""

import os

import numpy as np
import pytest

from addon.core import image_io


@pytest.mark.blender
def test_exr_round_trips_bit_exact_through_blender(tmp_path):
    """float32 RGB written by ``write_exr`` loads in Blender with the same values, v = 0 first."""
    import bpy

    rng = np.random.default_rng(4)
    rgb = (rng.random((37, 53, 3)) * 1000).astype(np.float32)
    rgb[0, 0] = [1.0, 2.0, 3.0]  # bottom-left texel
    path = str(tmp_path / "t.exr")
    image_io.write_exr(path, rgb)
    image = bpy.data.images.load(path)
    try:
        assert tuple(image.size) == (53, 37)
        pixels = np.empty(53 * 37 * 4, np.float32)
        image.pixels.foreach_get(pixels)
        pixels = pixels.reshape(37, 53, 4)
        assert np.array_equal(pixels[:, :, :3], rgb)
        assert np.all(pixels[:, :, 3] == 1.0)
    finally:
        bpy.data.images.remove(image)


@pytest.mark.blender
def test_png_round_trips_through_blender(tmp_path):
    import bpy

    rgb = np.zeros((4, 6, 3), np.uint8)
    rgb[0, 0] = [255, 128, 0]
    path = str(tmp_path / "t.png")
    image_io.write_png(path, rgb)
    image = bpy.data.images.load(path)
    try:
        pixels = np.empty(6 * 4 * 4, np.float32)
        image.pixels.foreach_get(pixels)
        assert np.allclose(pixels.reshape(4, 6, 4)[:, :, :3] * 255, rgb, atol=1e-3)
    finally:
        bpy.data.images.remove(image)


def test_failed_write_leaves_old_file_and_no_temporary(tmp_path, monkeypatch):
    """A write that fails at the rename keeps the previous file intact and cleans up."""
    path = tmp_path / "0001.exr"
    path.write_bytes(b"previous")

    def broken_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError):
        image_io.write_exr(str(path), np.ones((2, 2, 3)))
    assert path.read_bytes() == b"previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["0001.exr"]

"""The EXR/PNG writers: read back by Blender's own image loaders; atomic writes."""

import os

import numpy as np
import pytest

from addon.core.io import image_io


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


def _load_pixels(path, colorspace=None):
    """RGB pixels (H, W, 3) float32 of an image file through Blender's own loader."""
    import bpy

    image = bpy.data.images.load(str(path))
    try:
        if colorspace:
            image.colorspace_settings.name = colorspace
        width, height = image.size
        pixels = np.empty(width * height * 4, np.float32)
        image.pixels.foreach_get(pixels)
        return pixels.reshape(height, width, 4)[:, :, :3]
    finally:
        bpy.data.images.remove(image)


@pytest.mark.blender
def test_half_exr_round_trips_through_blender(tmp_path):
    """``half=True`` writes HALF channels: Blender reads back exactly the float16 rounding of the
    input (bottom row first), and values beyond the half range come back as ±65504, never inf."""
    rng = np.random.default_rng(5)
    rgb = (rng.random((21, 34, 3)) * 300).astype(np.float32)
    rgb[0, 0] = [1.0, 2.0, 3.0]
    rgb[1, 2] = [1e6, -1e6, 65504.0]
    path = tmp_path / "h.exr"
    clipped = image_io.write_exr(str(path), rgb, half=True)
    assert clipped == 2
    raw = path.read_bytes()
    assert _exr_channel_types(raw) == {"B": 1, "G": 1, "R": 1}  # pixel type 1: HALF
    assert _exr_channel_types(_float_exr_bytes(tmp_path, rgb)) == {"B": 2, "G": 2, "R": 2}  # FLOAT
    pixels = _load_pixels(path)
    expected = np.clip(rgb, -image_io.HALF_MAX, image_io.HALF_MAX).astype(np.float16).astype(np.float32)
    assert np.array_equal(pixels, expected)
    assert np.array_equal(pixels[0, 0], [1.0, 2.0, 3.0])
    assert np.array_equal(pixels[1, 2], [65504.0, -65504.0, 65504.0])


def _exr_channel_types(raw):
    """{channel name: pixel type} from an EXR header's chlist attribute (OpenEXR file layout)."""
    import struct

    start = raw.index(b"channels\0chlist\0") + len(b"channels\0chlist\0")
    (size,) = struct.unpack_from("<i", raw, start)
    body, types = raw[start + 4:start + 4 + size], {}
    while body[:1] != b"\0":
        name, body = body.split(b"\0", 1)
        types[name.decode()] = struct.unpack_from("<i", body)[0]
        body = body[16:]  # pixel type, pLinear + 3 reserved, x and y sampling
    return types


def _float_exr_bytes(tmp_path, rgb):
    path = tmp_path / "f.exr"
    assert image_io.write_exr(str(path), rgb) == 0
    return path.read_bytes()


@pytest.mark.blender
def test_png16_round_trips_through_blender(tmp_path):
    """A 16-bit PNG holds the counts exactly: Blender (Non-Color) reads count/65535, bottom row first."""
    rng = np.random.default_rng(6)
    rgb16 = rng.integers(0, 65536, size=(9, 13, 3), dtype=np.uint16)
    rgb16[0, 0] = [65535, 1, 256]  # bytes that differ in their high and low halves
    path = tmp_path / "p.png"
    image_io.write_png16(str(path), rgb16)
    assert path.read_bytes()[24] == 16  # IHDR bit depth
    pixels = _load_pixels(path, colorspace="Non-Color")
    assert np.allclose(pixels * 65535.0, rgb16, atol=0.02)


def test_png16_counts_quantise_irradiance():
    """Counts × scale gives the values back to within scale/2; the peak uses the full range."""
    values = np.array([[[0.0, 1.5, 3.0], [2.0, 0.25, -1.0]]])
    counts, scale = image_io.png16_counts(values)
    assert scale == pytest.approx(3.0 / 65535)
    assert counts.dtype == np.uint16 and counts.max() == 65535
    assert np.all(np.abs(counts * scale - np.maximum(values, 0.0)) <= scale / 2 + 1e-15)
    zeros, unit = image_io.png16_counts(np.zeros((2, 2, 3)))
    assert unit == 1.0 and not zeros.any()
    with pytest.raises(ValueError):
        image_io.png16_counts(values, scale=0.0)


def test_import_leaves_umask_alone_and_writes_honour_it(tmp_path, monkeypatch):
    """Importing image_io never calls os.umask; the first write reads it, and files get 0o666 & ~umask."""
    import importlib

    calls = []
    real_umask = os.umask
    monkeypatch.setattr(os, "umask", lambda mask: calls.append(mask) or real_umask(mask))
    module = importlib.reload(image_io)
    assert calls == []
    monkeypatch.setattr(module, "_umask", None)  # teardown forgets the 0o027 read below
    previous = real_umask(0o027)
    try:
        module.write_text_atomic(str(tmp_path / "a.txt"), "x")
        module.write_text_atomic(str(tmp_path / "b.txt"), "y")
    finally:
        real_umask(previous)
    assert len(calls) == 2  # read once (set, then restored), not per write
    assert os.stat(tmp_path / "a.txt").st_mode & 0o777 == 0o640
    assert os.stat(tmp_path / "b.txt").st_mode & 0o777 == 0o640
    assert real_umask(previous) == previous  # the umask is as it was

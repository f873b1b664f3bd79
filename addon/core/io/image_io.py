"""Writing float EXR (32- or 16-bit float) and 8/16-bit PNG files with numpy and the standard library only.

Files are written to a temporary name beside the target and renamed into place,
so a crash never leaves a half-written image. Images are given bottom row first
(Blender's pixel order, v = 0 first); files store the top row first.
"""

import os
import struct
import tempfile
import threading
import zlib
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..threads import thread_budget

_EXR_MAGIC = 20000630
_EXR_HALF = 1
_EXR_FLOAT = 2
_EXR_ZIP = 3  # zlib, 16 scanlines per block
_ZIP_LINES = 16
# zlib levels (lossless at any level: the pixels read back are the same, only the file size
# differs). Measured on a 512² caustic bake (docs/performance.md): EXR blocks level 6 → 1 is
# 1.3× faster for +0.7% size; the 8-bit preview PNG level 6 → 3 is 3.5× faster for +7% size.
EXR_ZIP_LEVEL = 1
PNG_ZIP_LEVEL = 3
TEMP_PREFIX = ".tmp-"  # files being written; renamed into place when whole
HALF_MAX = float(np.finfo(np.float16).max)  # 65504, the largest finite half float
_umask = None  # the process umask, read on the first write (reading it means setting it)
# Threads that encode a file's parts (the EXR's ZIP blocks, the preview's tone-mapped bands):
# os.cpu_count() capped here; 1 = no pool, every file encoded and written on the caller's thread.
# zlib and numpy release the GIL, and every part is encoded alone and put in its place in order,
# so the file's bytes are the same for any thread count (tests/test_image_io.py).
MAX_THREADS = 2
_pool = None
_pool_lock = threading.Lock()


def thread_count():
    """Threads the writing uses: the thread budget (``core.threads``) capped at ``MAX_THREADS``."""
    return thread_budget(MAX_THREADS)


def worker_pool():
    """The process's pool of ``thread_count()`` encoding threads (made on first use), or None for
    one thread. Its tasks only compute (no file is opened in them): a task's error is raised where
    its result is taken, on the writing thread."""
    global _pool
    if thread_count() <= 1:
        return None
    with _pool_lock:
        if _pool is None:
            # one worker more than the threads: a task may wait on others (the preview's
            # compressor on its tone-mapped bands, submitted before it, so never a deadlock)
            _pool = ThreadPoolExecutor(max_workers=thread_count() + 1, thread_name_prefix="caustic-write")
        return _pool


def write_exr(path, rgb, half=False, pool=None):
    """Write ``rgb`` (H, W, 3) as a scanline OpenEXR of R, G, B (ZIP compressed): float32, or
    half floats when ``half`` (values beyond ±65504 are clipped to it, never made infinite).

    Streams one 16-line block at a time (cast, compress, write), so memory beyond ``rgb``
    stays a block's worth whatever the size; with a ``pool`` (``worker_pool()``) the blocks are
    encoded on its threads, a few ahead of the one written: the same bytes. Returns the number
    of samples clipped (always 0 for float32).
    """
    rgb = np.asarray(rgb)
    sample, kind = ("<f2", _EXR_HALF) if half else ("<f4", _EXR_FLOAT)
    height, width, _ = rgb.shape
    header = bytearray(struct.pack("<ii", _EXR_MAGIC, 2))
    channels = b"".join(name + b"\0" + struct.pack("<iB3xii", kind, 0, 1, 1) for name in (b"B", b"G", b"R"))
    window = struct.pack("<iiii", 0, 0, width - 1, height - 1)
    for name, kind, value in (
        (b"channels", b"chlist", channels + b"\0"),
        (b"compression", b"compression", bytes([_EXR_ZIP])),
        (b"dataWindow", b"box2i", window),
        (b"displayWindow", b"box2i", window),
        (b"lineOrder", b"lineOrder", b"\0"),
        (b"pixelAspectRatio", b"float", struct.pack("<f", 1.0)),
        (b"screenWindowCenter", b"v2f", struct.pack("<ff", 0.0, 0.0)),
        (b"screenWindowWidth", b"float", struct.pack("<f", 1.0)),
    ):
        header += name + b"\0" + kind + b"\0" + struct.pack("<i", len(value)) + value
    header += b"\0"
    starts = range(0, height, _ZIP_LINES)

    def block(y):  # one block per 16 lines (top row first), not per pixel: (bytes, samples clipped)
        lines = np.asarray(rgb[max(height - y - _ZIP_LINES, 0):height - y][::-1], dtype=np.float32)
        clipped = 0
        if half:
            clipped = int(np.count_nonzero(np.abs(lines) > HALF_MAX))
            lines = np.clip(lines, -HALF_MAX, HALF_MAX)
        planar = lines[:, :, ::-1].transpose(0, 2, 1)  # per line: all B, then all G, then all R
        raw = np.ascontiguousarray(planar, dtype=sample).tobytes()
        packed = zlib.compress(_exr_predict(raw), EXR_ZIP_LEVEL)
        return (packed if len(packed) < len(raw) else raw), clipped

    if pool is None:
        blocks = map(block, starts)  # streamed: one block in memory at a time
    else:  # encoded on the pool, a window of blocks ahead; written here in order
        blocks = _in_order(pool, block, starts, window=4 * thread_count())
    clipped = 0

    def write(handle):
        nonlocal clipped
        handle.write(bytes(header))
        offset = len(header) + 8 * len(starts)
        handle.write(bytes(8 * len(starts)))  # the offset table, filled in below
        offsets = []
        for y, (data, cut) in zip(starts, blocks):
            clipped += cut
            offsets.append(offset)
            handle.write(struct.pack("<ii", y, len(data)) + data)
            offset += 8 + len(data)
        handle.seek(len(header))
        handle.write(struct.pack(f"<{len(offsets)}Q", *offsets))

    try:
        _write_atomic(path, write)
    finally:
        if pool is not None:
            blocks.close()  # an error: cancel the blocks not started, wait for the running ones
    return clipped


def _in_order(pool, function, items, window):
    """``map(function, items)`` computed on ``pool``, at most ``window`` items ahead of the one
    taken; results in the items' order. Stopped early (an error), the tasks not started are
    cancelled and the running ones waited for, so nothing outlives the file being written."""
    items = iter(items)
    pending = []
    try:
        for item in items:
            pending.append(pool.submit(function, item))
            if len(pending) >= window:
                yield pending.pop(0).result()
        while pending:
            yield pending.pop(0).result()
    finally:
        for future in pending:
            future.cancel()
        for future in pending:
            if not future.cancelled():
                future.exception()  # wait; its error (if any) is not the one being raised


def _exr_predict(raw):
    """OpenEXR's ZIP pre-pass: split even/odd bytes, then byte-wise delta + 128."""
    data = np.frombuffer(raw, dtype=np.uint8)
    reordered = np.concatenate([data[0::2], data[1::2]])
    delta = reordered.astype(np.int16)
    delta[1:] = reordered[1:].astype(np.int16) - reordered[:-1].astype(np.int16) + 128
    return (delta & 0xFF).astype(np.uint8).tobytes()


def write_png(path, rgb8):
    """Write ``rgb8`` (H, W, 3) uint8, bottom row first, as an 8-bit RGB PNG."""
    _write_png_rgb(path, np.asarray(rgb8, dtype=np.uint8), 8)


def write_png16(path, rgb16):
    """Write ``rgb16`` (H, W, 3) uint16, bottom row first, as a 16-bit RGB PNG (no gamma: the
    counts are stored as given; see ``png16_counts`` for irradiance)."""
    _write_png_rgb(path, np.asarray(rgb16, dtype=np.uint16), 16)


def png16_counts(values, scale=None):
    """Quantise non-negative ``values`` (e.g. irradiance, W/m²) to 16-bit counts for ``write_png16``.

    ``scale`` (units per count) defaults to max(values)/65535 (1.0 for an all-zero image), so the
    brightest value uses the full range; values = counts × scale to within scale/2 (below zero → 0,
    above the range → 65535). Returns (counts (same shape, uint16), scale).
    """
    values = np.asarray(values, dtype=np.float64)
    if scale is None:
        peak = float(values.max(initial=0.0))
        scale = peak / 65535.0 if peak > 0.0 else 1.0
    if not (np.isfinite(scale) and scale > 0.0):
        raise ValueError(f"the 16-bit PNG scale must be a finite number > 0, got {scale}")
    counts = np.clip(np.rint(values / scale), 0, 65535).astype(np.uint16)
    return counts, float(scale)


def _write_png_rgb(path, rgb, depth):
    _write_atomic(path, encode_png(rgb, depth))


def encode_png(rgb, depth=8, band_rows=256):
    """The bytes of an RGB PNG of bit depth 8 (uint8) or 16 (uint16, stored big-endian), one
    zlib stream compressed a band of rows at a time (memory beyond ``rgb`` stays a band's
    worth). ``rgb``: (H, W, 3), bottom row first; an array, or anything with ``shape`` whose
    row slices ``rgb[a:b]`` are arrays (rows made on demand, e.g. on a pool)."""
    height, width, _ = rgb.shape

    def chunk(kind, payload):
        return struct.pack(">I", len(payload)) + kind + payload + struct.pack(">I", zlib.crc32(kind + payload))

    compressor = zlib.compressobj(PNG_ZIP_LEVEL)
    parts = []
    for stop in range(height, 0, -band_rows):  # top row first
        band = rgb[max(stop - band_rows, 0):stop][::-1]
        lines = np.ascontiguousarray(band, dtype=">u2" if depth == 16 else np.uint8).reshape(len(band), -1)
        rows = np.concatenate([np.zeros((len(band), 1), np.uint8), lines.view(np.uint8)], axis=1)  # filter 0
        parts.append(compressor.compress(rows.tobytes()))
    parts.append(compressor.flush())
    ihdr = struct.pack(">IIBBBBB", width, height, depth, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", b"".join(parts))
            + chunk(b"IEND", b""))


def _process_umask():
    """The process umask, read once on the first write, not at import: reading it means setting
    it, which another thread could observe, so the module never touches it just by being imported."""
    global _umask
    if _umask is None:
        _umask = os.umask(0o022)
        os.umask(_umask)
    return _umask


def _write_atomic(path, data):
    """Write ``data`` (bytes, or a function writing to an open binary file) to a temporary
    file beside ``path``, then rename it into place."""
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=TEMP_PREFIX, suffix=os.path.splitext(path)[1], dir=folder)
    try:
        with os.fdopen(fd, "wb") as handle:
            if callable(data):
                data(handle)
            else:
                handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())  # the data is on disk before the name points at it
        os.chmod(tmp, 0o666 & ~_process_umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_bytes_atomic(path, data):
    """Write ``data`` (bytes, e.g. from ``encode_png``) atomically (temporary name, then rename)."""
    _write_atomic(path, bytes(data))


def write_text_atomic(path, text):
    """Write a UTF-8 text file atomically (temporary name, then rename)."""
    _write_atomic(path, text.encode("utf-8"))

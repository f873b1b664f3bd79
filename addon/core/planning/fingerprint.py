"""Fingerprints of what a frame read: equal inputs give equal hex digests (SHA-256).

Arrays are hashed by dtype, shape and bytes (so float32 and float64 copies of the same
numbers differ, as they would give different results); dataclasses, dicts, lists, numbers
and strings are hashed structurally in a canonical order. Used to decide from the evaluated
data itself, never from keyframes, whether a frame must be redone (``bake --resume``) or can
reuse the previous frame's results.
"""

import dataclasses
import hashlib
import math

import numpy as np


def fingerprint(*parts):
    """Hex SHA-256 of ``parts`` (arrays, dataclasses, mappings, sequences, scalars, None)."""
    digest = hashlib.sha256()
    for part in parts:
        _feed(digest, part)
    return digest.hexdigest()


def _feed(digest, value):
    if value is None:
        digest.update(b"N")
    elif isinstance(value, np.ndarray):
        array = np.ascontiguousarray(value)
        digest.update(f"A{array.dtype.str}{array.shape}".encode())
        digest.update(array.tobytes())
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        digest.update(f"D{type(value).__name__}".encode())
        for item in dataclasses.fields(value):
            digest.update(item.name.encode())
            _feed(digest, getattr(value, item.name))
    elif isinstance(value, dict):
        digest.update(f"M{len(value)}".encode())
        for key in sorted(value, key=str):
            digest.update(str(key).encode())
            _feed(digest, value[key])
    elif isinstance(value, (list, tuple)):
        digest.update(f"L{len(value)}".encode())
        for item in value:
            _feed(digest, item)
    elif isinstance(value, bool | int | np.integer):
        digest.update(f"I{int(value)}".encode())
    elif isinstance(value, float | np.floating):
        digest.update(b"F" + (repr(float(value)) if math.isfinite(value) else str(value)).encode())
    elif isinstance(value, str):
        digest.update(b"S" + value.encode("utf-8") + b"\0")
    else:
        raise TypeError(f"cannot fingerprint a {type(value).__name__}")


def file_digest(path, block=1 << 20):
    """(size in bytes, hex SHA-256) of a file's contents."""
    digest = hashlib.sha256()
    size = 0
    with open(path, "rb") as handle:
        while chunk := handle.read(block):
            digest.update(chunk)
            size += len(chunk)
    return size, digest.hexdigest()

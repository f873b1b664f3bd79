"""What a bake leaves on disk besides its images, and how a later run reads it back.

Every finished frame gets a record, ``DIR/.caustic_volumes/frames/<frame>.json`` (written
atomically after the frame's images): the frame's fingerprint (a hash of the evaluated data
it read, the settings and the extension's version) and every file it wrote with its size and
SHA-256. ``bake.json`` is the merge of the records of the frames asked for, rewritten after
every frame (serial runs) or by the parent of parallel workers. A resumed run (``--resume``)
skips a frame only when its record's fingerprint matches and every file it lists is there,
whole and unchanged; anything else (no record, other inputs or settings, a truncated or
altered file) is baked again. Temporary files a killed process left behind are removed.
"""

import json
import os

from ..core.io.image_io import TEMP_PREFIX, write_text_atomic
from ..core.planning.fingerprint import file_digest

RECORD_DIR = os.path.join(".caustic_volumes", "frames")


def record_path(out_dir, frame):
    return os.path.join(out_dir, RECORD_DIR, f"{frame:+08d}.json")


def describe_files(out_dir, paths):
    """{path relative to out_dir: {"size", "sha256"}} of files just written."""
    described = {}
    for path in paths:
        size, digest = file_digest(path)
        described[os.path.relpath(path, out_dir)] = {"size": size, "sha256": digest}
    return described


def write_record(out_dir, record):
    """Write a finished frame's record (atomically)."""
    path = record_path(out_dir, record["frame"])
    os.makedirs(os.path.dirname(path), exist_ok=True)
    write_text_atomic(path, json.dumps(record, indent=1))


def read_record(out_dir, frame):
    """The frame's record, or ``None`` when there is none or it cannot be read."""
    try:
        with open(record_path(out_dir, frame), encoding="utf-8") as handle:
            record = json.load(handle)
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) and record.get("frame") == frame else None


def reusable(out_dir, record, fingerprint):
    """True when ``record`` was made from the same inputs and every file it lists is intact."""
    if record is None or record.get("fingerprint") != fingerprint:
        return False
    files = record.get("files")
    if not isinstance(files, dict) or not files:
        return False
    for relative, expected in files.items():
        path = os.path.join(out_dir, relative)
        try:
            if os.path.getsize(path) != expected.get("size"):
                return False
            if file_digest(path)[1] != expected.get("sha256"):
                return False
        except OSError:
            return False
    return True


def remove_stale_temporaries(out_dir, folders):
    """Delete temporary files (``image_io.TEMP_PREFIX``) left in ``out_dir`` and its ``folders``
    by a process that was killed while writing; returns how many were removed."""
    removed = 0
    for folder in {out_dir, *(os.path.join(out_dir, f) for f in folders),
                   os.path.join(out_dir, RECORD_DIR)}:
        try:
            names = os.listdir(folder)
        except OSError:
            continue
        for name in names:
            if name.startswith(TEMP_PREFIX):
                try:
                    os.unlink(os.path.join(folder, name))
                    removed += 1
                except OSError:
                    pass
    return removed

"""Frame specs: ``1-250``, ``7``, ``1,5,10-20``, ``-3--1`` and the frame tuples they stand for."""

import re

from .errors import CausticInputError

FRAME_LIMIT = 1_048_574  # Blender's MAXFRAME
_FRAME_RANGE = r"\s*(-?\d+)\s*(?:-\s*(-?\d+)\s*)?"


def check_frames(first, last):
    """Raise ``CausticInputError`` unless first ≤ last, both within Blender's frame range."""
    if first > last:
        raise CausticInputError(f"frame range {first}-{last} is empty: the first frame is after the last")
    if min(first, last) < -FRAME_LIMIT or max(first, last) > FRAME_LIMIT:
        raise CausticInputError(f"frames {first}-{last} are out of Blender's range ±{FRAME_LIMIT}")


def is_frame_spec(text):
    """True when ``text`` is written like a frame spec (whatever its numbers)."""
    return all(re.fullmatch(_FRAME_RANGE, part) for part in str(text).split(","))


def parse_frame_spec(text, step=1):
    """Frames of a spec like ``1-250``, ``7``, ``1,5,10-20`` or ``-3--1`` (negative frames), every
    ``step``-th of each range, in order without repeats. Raises ``CausticInputError``."""
    if not isinstance(step, int) or step < 1:
        raise CausticInputError(f"--step must be a whole number ≥ 1, got {step}")
    frames = []
    if not is_frame_spec(text):
        raise CausticInputError(f"frames must look like 1-250, 7 or 1,5,10-20, got {text!r}")
    for part in str(text).split(","):
        match = re.fullmatch(_FRAME_RANGE, part)
        first = int(match.group(1))
        last = int(match.group(2)) if match.group(2) is not None else first
        check_frames(first, last)
        frames.extend(range(first, last + 1, step))
    return tuple(dict.fromkeys(frames))


def frame_spec(frames):
    """The shortest spec (``1-5,9``) of a sequence of frames (the inverse of ``parse_frame_spec``)."""
    parts, run = [], []
    for frame in frames:
        if run and frame == run[-1] + 1:
            run.append(frame)
            continue
        if run:
            parts.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else f"{run[0]}")
        run = [frame]
    if run:
        parts.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else f"{run[0]}")
    return ",".join(parts)

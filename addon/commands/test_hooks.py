"""A stop at a known point, for process tests (Ctrl-C, kill) that must not race the bake.

``CAUSTIC_VOLUMES_TEST_PAUSE=WHERE:FRAME:MARKER`` makes a bake wait when it reaches ``WHERE``
(``after``: frame FRAME is whole, its record and bake.json written; ``inside``: frame FRAME has
written its first image, not yet its record) at frame FRAME: it writes the file MARKER, then
sleeps until a signal ends it (at most ``MAX_PAUSE`` seconds). Unset, nothing happens.
"""

import os
import time

VARIABLE = "CAUSTIC_VOLUMES_TEST_PAUSE"
MAX_PAUSE = 600.0  # s


def pause_at(where, frame):
    """Wait here when the test variable names ``where`` and ``frame`` (see the module docstring)."""
    spec = os.environ.get(VARIABLE)
    if not spec:
        return
    kind, at, marker = spec.split(":", 2)
    if kind != where or int(at) != frame:
        return
    with open(marker, "w", encoding="utf-8") as handle:
        handle.write(f"{where} {frame} {os.getpid()}\n")
    deadline = time.monotonic() + MAX_PAUSE
    while time.monotonic() < deadline:
        time.sleep(0.05)

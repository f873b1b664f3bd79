"""What a bake did: the ``BakeReport`` written as bake.json, and ``BakeInterrupted``, which carries it."""

import json
import os
from dataclasses import asdict, dataclass, field

from ..core.io.image_io import write_text_atomic

VERSION = "0.3.0"  # part of every frame's fingerprint: a new version redoes resumed frames


class BakeInterrupted(Exception):
    """The bake was interrupted (Ctrl-C) or cancelled; the report says what was done."""

    def __init__(self, report):
        super().__init__(f"interrupted at frame {report.failed[-1]['frame']}" if report.failed else "interrupted")
        self.report = report


@dataclass
class BakeReport:
    """What a bake did; written as bake.json.

    frames: the records of the frames baked (or reused by a resumed run), in frame order;
    failed: one entry per failed or interrupted frame: frame, error, the files it left;
    status: ``running``, ``complete``, ``failed`` (some frames failed), ``interrupted``,
    ``cancelled``; reused: frames a resumed run found complete and did not bake again; notes:
    choices made for the user (e.g. ``--backend auto``), not warnings; passes: per frame, in its
    record, what each optional stage did (normals, refinement, shadows) or why it did not run;
    uv_maps: {receiver: the UV map baked into} (its active UV map); projected: receivers without
    UVs lit through the projector map (``--projector``; each frame's record has its ``projector``).
    """

    scene: str
    settings: dict
    backend: str
    water: str = ""
    light: str = ""
    receivers: list = field(default_factory=list)
    frames: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    failed: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    uv_maps: dict = field(default_factory=dict)
    projected: list = field(default_factory=list)
    status: str = "running"
    reused: list = field(default_factory=list)
    gpu: str = ""
    version: str = VERSION


def write_report(path, report):
    """Write ``report`` as JSON at ``path`` (atomically)."""
    os.makedirs(os.path.dirname(path), exist_ok=True)
    write_text_atomic(path, json.dumps(asdict(report), indent=2))

"""The GPU data of one ``FrameState``: its beams as textures and its receivers as batches.

Uploaded once per frame state, on first draw, and kept with the state (``state.gpu``), so
every view and UV target drawn from the same frame shares them. The beam textures carry the
state's underwater shadows (``state.reach``) in the layout's reach fields ("never blocked"
where the state has none); receiver batches carry each vertex's receiver index (``rid``, its
place in ``state.receivers``: the object id of ``RefractedReach``).
"""

import numpy as np

from ..core.light.beam_layout import pack_beams
from . import resources

MAX_BEAMS = 1 << 23  # beams per texture (BEAM_TEXELS = 7 × 8 M texels < 4095 × 16384)


class FrameGPU:
    """Beam textures (chunks of ``MAX_BEAMS`` beams) and receiver batches of one frame state."""

    def __init__(self, state):
        self.state = state
        self._chunks = None
        self._batches = {}

    def beam_chunks(self):
        """[(first beam, last beam + 1, texture)] covering every beam of the state, in order."""
        if self._chunks is None:
            beams, reach = self.state.beams, getattr(self.state, "reach", None)
            self._chunks = []
            for start in range(0, len(beams), MAX_BEAMS):
                stop = min(start + MAX_BEAMS, len(beams))
                whole = (start, stop) == (0, len(beams))
                part = beams if whole else beams.subset(slice(start, stop))
                part_reach = reach if reach is None or whole else _reach_rows(reach, slice(start, stop))
                self._chunks.append((start, stop, resources.texture(pack_beams(part, part_reach))))
        return self._chunks

    def receiver_batch(self, index=None):
        """One triangle batch of every receiver (``index`` None) or of receiver ``index``."""
        key = "all" if index is None else index
        if key not in self._batches:
            receivers = self.state.receivers if index is None else [self.state.receivers[index]]
            ids = range(len(receivers)) if index is None else [index]
            self._batches[key] = receiver_batch(receivers, ids)
        return self._batches[key]


def frame_gpu(state):
    """The state's ``FrameGPU``, created on first use."""
    if state.gpu is None:
        state.gpu = FrameGPU(state)
    return state.gpu


def _reach_rows(reach, rows):
    from dataclasses import replace

    return replace(reach, z_first=reach.z_first[rows], first=reach.first[rows], z_second=reach.z_second[rows])


def receiver_batch(receivers, ids=None):
    """One triangle batch of ``core.scene_data.ReceiverMesh`` list: pos, nrm, uv, albedo and rid,
    each receiver's id (``ids``, default 0, 1, …) as an exact float per vertex."""
    ids = range(len(receivers)) if ids is None else ids
    pos = np.concatenate([r.positions.reshape(-1, 3) for r in receivers]).astype(np.float32)
    nrm = np.concatenate([r.normals.reshape(-1, 3) for r in receivers]).astype(np.float32)
    uv = np.concatenate([r.uv.reshape(-1, 2) for r in receivers]).astype(np.float32)
    albedo = np.concatenate([np.tile(r.albedo, (r.positions.size // 3, 1)) for r in receivers]).astype(np.float32)
    rid = np.concatenate([np.full(r.positions.size // 3, k) for r, k in zip(receivers, ids)]).astype(np.float32)
    return resources.batch((("pos", 3, pos), ("nrm", 3, nrm), ("uv", 2, uv), ("albedo", 3, albedo), ("rid", 1, rid)),
                           len(pos))

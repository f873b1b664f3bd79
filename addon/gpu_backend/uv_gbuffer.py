"""A receiver's G-buffer in its UV space, rasterised on the GPU (the bake's texel samples).

The rasteriser samples pixel centres, so texel (i, j) shows the surface point at UV
((i+0.5)/W, (j+0.5)/H), the same convention as ``core.uv_raster`` (the CPU path).
"""

import numpy as np

from ..core.receivers.uv_raster import TexelSamples
from . import resources, shaders


class UVGBufferPass:
    """Position and normal per texel of one receiver's UV layout; targets kept per size."""

    def __init__(self):
        self.targets = resources.SizedTargets(self._make_targets)

    @staticmethod
    def _make_targets(width, height):
        textures = [resources.empty_texture(width, height) for _ in range(3)]
        return textures, resources.framebuffer(textures)

    def samples(self, batch, width, height, rows=None):
        """``TexelSamples`` of the receiver drawn by ``batch`` at width × height texels; rows:
        (first, stop) to draw only image rows first ≤ j < stop (a band: memory stays bounded),
        texel indices staying those of the whole image."""
        import gpu

        first, stop = (0, height) if rows is None else rows
        band = np.eye(4)  # clip y of the whole layout → the band's target
        band[1, 1] = height / (stop - first)
        band[1, 3] = (height - first - stop) / (stop - first)
        program = shaders.gbuffer(True)
        (pos, nrm, _), framebuffer = self.targets(width, stop - first)
        with resources.saved_state(), framebuffer.bind():
            framebuffer.clear(color=(0.0, 0.0, 0.0, 0.0))
            gpu.state.depth_test_set("NONE")
            gpu.state.face_culling_set("NONE")
            gpu.state.blend_set("NONE")
            program.bind()
            program.set("VP", resources.matrix_arg(band))
            batch.draw(program.shader)
        positions = resources.read_texture(pos, stop - first, width).reshape(-1, 4)
        normals = resources.read_texture(nrm, stop - first, width).reshape(-1, 4)
        texel = np.nonzero(positions[:, 3] > 0.5)[0]
        return TexelSamples(texel + first * width, positions[texel, :3].astype(np.float64),
                            normals[texel, :3].astype(np.float64))

    def free(self):
        self.targets.free()


def texel_samples_gpu(receiver, width, height):
    """``TexelSamples`` of one ``ReceiverMesh`` at width × height texels, without a frame state."""
    from .frame_gpu import receiver_batch

    return UVGBufferPass().samples(receiver_batch([receiver]), width, height)

"""GPU passes of the viewport preview: the receivers drawn lit by their caustics, and the copy of
that image into the viewport (or an offscreen buffer).

``ReceiverImagePass`` draws, into its own targets at the view's size, the occluders (depth only)
and then the visible receivers with depth test, each fragment the radiance
albedo·(K_a + strength·E)/π (W·m⁻²·sr⁻¹), E the caustic irradiance (W/m²) read either from the
screen passes' image of this view (``ScreenCaustics``) or from the receiver's own UV-space
texture (``UVCaustics``, baked once per frame state at preview resolution, so that a moving
view costs only this pass). ``blit`` copies the result into the bound framebuffer: added to the
viewport's own shading, or written as it is offscreen.
"""

import time
from dataclasses import dataclass

import numpy as np

from ..gpu_backend import resources, shaders
from ..gpu_backend.frame_gpu import frame_gpu

DILATE_STEPS = 2  # texels of UV-island border filled from their neighbours (bilinear reads stay lit)


@dataclass
class ScreenCaustics:
    """The screen passes' irradiance image of a view (RGBA32F, E in W/m²), the G-buffer normal
    texture (w: a receiver is seen) and ``scale``: (image pixels / target pixels) per axis."""

    image: object
    coverage: object
    scale: tuple


class UVCaustics:
    """Each receiver's caustic irradiance in its UV space at ``resolution``² texels (one texture
    per receiver, RGB = E in W/m²), evaluated on the GPU for one frame state by the bake's own
    path, ``pipeline.draw_uv`` (point samples at the texel centres: the UV-space G-buffer, then
    the gather over the beams the state's hierarchy keeps for the samples' box, clamped to the
    hierarchy's depth, with the state's underwater shadows); UV-island borders dilated by
    ``DILATE_STEPS`` texels (coverage from the same UV G-buffer). ``timing``: seconds for the
    coverage raster, the evaluation (``draw_uv``) and the upload."""

    def __init__(self, state, resolution, mode="vector"):
        from .. import pipeline
        from ..gpu_backend import shared

        self.state = state
        self.resolution = int(resolution)
        self.mode = mode
        started = time.perf_counter()
        gpu_data = frame_gpu(state)
        coverage = []
        for i in range(len(state.receivers)):
            covered = np.zeros(self.resolution ** 2, dtype=bool)
            covered[shared("uv_gbuffer").samples(gpu_data.receiver_batch(i), self.resolution,
                                                 self.resolution).texel] = True
            coverage.append(covered.reshape(self.resolution, self.resolution))
        rastered = time.perf_counter()
        images = [pipeline.draw_uv(state, i, self.resolution, 1, mode, "gpu", "points").image
                  for i in range(len(state.receivers))]
        gathered = time.perf_counter()
        self.textures = []
        for image, covered in zip(images, coverage):
            image = dilate(image, covered, DILATE_STEPS)
            rgba = np.concatenate([image, np.ones(image.shape[:2] + (1,))], axis=2)
            self.textures.append(resources.texture(rgba))
        self.timing = {"UV raster": rastered - started, "UV gather": gathered - rastered,
                       "UV upload": time.perf_counter() - gathered}


def dilate(image, covered, steps):
    """``image`` (H, W, C) with each uncovered texel next to covered ones (4-neighbours) set to their
    mean, ``steps`` times over (so bilinear reads at a UV island's border do not fetch black)."""
    image, covered = image.copy(), covered.copy()
    for _ in range(steps):
        total = np.zeros_like(image)
        count = np.zeros(covered.shape)
        padded = np.pad(image * covered[..., None], ((1, 1), (1, 1), (0, 0)))
        mask = np.pad(covered.astype(np.float64), 1)
        for dy, dx in ((0, 1), (2, 1), (1, 0), (1, 2)):
            total += padded[dy:dy + image.shape[0], dx:dx + image.shape[1]]
            count += mask[dy:dy + image.shape[0], dx:dx + image.shape[1]]
        grow = ~covered & (count > 0)
        image[grow] = total[grow] / count[grow][:, None]
        covered |= grow
    return image


def occluder_corners(occluders):
    """(n, 3) float32 corners of every triangle of ``core.scene_data.OccluderMesh`` list (water space)."""
    corners = [o.vertices[o.triangles].reshape(-1, 3) for o in occluders if len(o.triangles)]
    return np.concatenate(corners).astype(np.float32) if corners else np.zeros((0, 3), np.float32)


def occluder_batch(occluders):
    """One triangle batch of ``core.scene_data.OccluderMesh`` list (water space), with the
    receivers' attribute layout (uv and albedo zero, rid −1: drawn into depth only); None when empty."""
    pos = occluder_corners(occluders)
    if not len(pos):
        return None
    zeros2, zeros3 = np.zeros((len(pos), 2), np.float32), np.zeros((len(pos), 3), np.float32)
    return resources.batch((("pos", 3, pos), ("nrm", 3, zeros3), ("uv", 2, zeros2), ("albedo", 3, zeros3),
                            ("rid", 1, np.full(len(pos), -1.0, np.float32))), len(pos))


class ReceiverImagePass:
    """The receivers lit by caustics at a view's size (RGBA32F radiance, alpha: a receiver is seen;
    its own depth buffer), targets kept per size (one viewport: the last two sizes)."""

    def __init__(self):
        self.targets = resources.SizedTargets(self._make_targets, keep=2)

    @staticmethod
    def _make_targets(width, height):
        colour = resources.empty_texture(width, height)
        depth = resources.empty_texture(width, height, "DEPTH_COMPONENT32F")  # kept: a framebuffer holds no reference
        return colour, resources.framebuffer((colour,), depth), depth

    def run(self, view_proj, receivers, occluders, caustics, strength, ambient, width, height):
        """Draw and return the colour texture. receivers: [(batch, UV texture or None)] in order;
        occluders: a batch or None; caustics: ``ScreenCaustics`` or ``UVCaustics``."""
        import gpu

        uv_cache = isinstance(caustics, UVCaustics)
        program = shaders.preview_receiver(uv_cache)
        colour, fb, _ = self.targets(width, height)
        vp = resources.matrix_arg(view_proj)
        with resources.saved_state(), fb.bind():
            resources.begin_depth_pass(fb)
            program.bind()
            program.set("VP", vp)
            program.set("strength", float(strength))
            program.set("ambient", float(ambient))
            if uv_cache:
                program.set("scale", (1.0, 1.0))
                if receivers:  # the occluders' pass needs a texture bound too
                    program.set("caustic", receivers[0][1])
            else:
                program.set("scale", tuple(float(s) for s in caustics.scale))
                program.set("caustic", caustics.image)
                program.set("coverage", caustics.coverage)
            if occluders is not None and receivers:
                gpu.state.color_mask_set(False, False, False, False)
                occluders.draw(program.shader)
                gpu.state.color_mask_set(True, True, True, True)
            for batch, texture in receivers:
                if uv_cache:
                    program.set("caustic", texture)
                batch.draw(program.shader)
        return colour

    def free(self):
        self.targets.free()


def blit(image, additive):
    """Copy ``image`` into the bound framebuffer pixel for pixel: added to what is there with its
    alpha left as it is (``additive``, the viewport), or written as it is (offscreen)."""
    import gpu

    program = shaders.preview_blit()
    with resources.saved_state():
        gpu.state.depth_test_set("NONE")
        gpu.state.depth_mask_set(False)
        gpu.state.face_culling_set("NONE")
        gpu.state.blend_set("ADDITIVE_PREMULT" if additive else "NONE")
        program.bind()
        program.set("alpha_scale", 0.0 if additive else 1.0)
        program.set("overlay", image)
        resources.fullscreen_batch().draw(program.shader)


def preview_shafts_program():
    """Adds the light shafts' texture (``gpu_backend.shafts.ShaftPass``) times a strength into the
    bound target, bilinear from the shafts' size (``scale``: shaft pixels per target pixel)."""
    def make():
        return shaders._fullscreen_spec("preview shafts", "preview_shafts_frag",
                                        (("VEC2", "scale"), ("FLOAT", "strength")), ("shafts",))
    return shaders._cached(("preview_shafts",), make)


def blit_shafts(texture, scale, strength):
    """Add ``strength`` × the shafts ``texture`` (RGB radiance, W·m⁻²·sr⁻¹, ``scale`` = its pixels
    per target pixel, per axis) into the bound framebuffer, alpha left as it is (the viewport's and
    the offscreen image alike: the shafts lie over the receivers and the empty water)."""
    import gpu

    program = preview_shafts_program()
    with resources.saved_state():
        gpu.state.depth_test_set("NONE")
        gpu.state.depth_mask_set(False)
        gpu.state.face_culling_set("NONE")
        gpu.state.blend_set("ADDITIVE_PREMULT")
        program.bind()
        program.set("scale", tuple(float(s) for s in scale))
        program.set("strength", float(strength))
        program.set("shafts", texture)
        resources.fullscreen_batch().draw(program.shader)

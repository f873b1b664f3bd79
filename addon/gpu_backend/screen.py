"""Screen-space caustics for a view (camera or viewport matrices), the paper's §3.2.

Passes, all in water space, each a small object owning its shader and its render targets
(kept per size and reused): (1) ``GBufferPass``: the receivers' position, shading normal,
albedo and depth; (2) ``BeamVolumePass``: a depth pre-pass writing each receiver point's
depth, then every beam of the view's draw list drawn as a convex proxy volume by instanced
drawing (one call per beam texture), back faces only with depth test GREATER_EQUAL (a back
face in front of the point means the point is outside), each covered pixel tested exactly
in the fragment shader, with additive float blending of (H·(−d)/|d.z|, H) (where the frame
state has underwater shadows, ``state.reach``, H times the lit share of the beam's corners for
the pixel's receiver, whose id the G-buffer keeps in the albedo target's w); (3)
``CompositePass``: ``vector`` or ``intensity`` irradiance and, for the shaded pass,
albedo·(K_a + E)/π.

``ScreenRenderer`` runs them for a ``FrameState`` (beams uploaded once per state by
``frame_gpu``) and a ``View``; per view it culls and clamps the beams with the state's
hierarchy and uploads only the draw list (row, z_lo, z_hi per beam), cached for the last
views, so redrawing an unchanged view creates no GPU object and runs no per-frame work.

Reflected light (``state.reflected``, a state in mirror space: ``core.light.reflection``) is drawn
by the same passes of a second renderer of its own targets, through the ``mirrored_view`` (the
same pixels: the mirror maps each receiver point onto its image and the view through it), with
that state's hierarchy culling its beams to the mirrored frustum, and added to the composite
(``add_reflected``): one image, transmitted + reflected.
"""

import time
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from ..core.light.hierarchy import frustum_planes
from ..core.occlusion import shadows
from . import resources, shaders
from .frame_gpu import MAX_BEAMS, frame_gpu
from .packing import pack_draw_list

CULLING = ("hierarchical", "flat", "none")
VIEW_CACHE = 4  # draw lists kept (views), per renderer
MIRROR = np.diag([1.0, 1.0, -1.0, 1.0])  # water space ↔ mirror space (z → −z), its own inverse


@dataclass(frozen=True)
class View:
    """A view of water space: ``view_proj`` 4×4 water space → clip (float64, OpenGL clip
    convention), ``eye`` (3,) the camera position in water space (m), size in pixels."""

    view_proj: np.ndarray
    eye: np.ndarray
    width: int
    height: int

    def key(self):
        return (np.asarray(self.view_proj, np.float64).tobytes(), np.asarray(self.eye, np.float64).tobytes(),
                self.width, self.height)


@dataclass
class ViewResult:
    """One rendered view: ``image`` (H, W, 3) float32, bottom row first (None without
    readback); ``covered`` (H, W) pixels showing a receiver; G-buffer ``positions``/``normals``
    (H, W, 3) when asked; ``texture``: the GPU image (RGBA32F); ``timing``: seconds per
    stage; ``drawn``: beams drawn after culling and clamping; ``cull_stats``."""

    image: np.ndarray = None
    covered: np.ndarray = None
    positions: np.ndarray = None
    normals: np.ndarray = None
    texture: object = None
    timing: dict = field(default_factory=dict)
    drawn: int = 0
    cull_stats: dict = field(default_factory=dict)
    reflected: object = None  # the reflected light's own ``ViewResult`` (already added to ``image``; its
    # ``texture`` is valid until the next render of that size), or None


def mirrored_view(view):
    """The ``View`` of mirror space that sees what ``view`` (water space) sees, pixel for pixel: the
    projection of a mirrored point p' = M·p through view_proj·M is view_proj·p (M = M⁻¹), and the eye
    is mirrored too. Its handedness is reversed (det(view_proj) changes sign)."""
    eye = np.asarray(view.eye, np.float64) * MIRROR.diagonal()[:3]
    return View(np.asarray(view.view_proj, np.float64) @ MIRROR, eye, view.width, view.height)


def reverses_handedness(view_proj):
    """True for a view that mirrors (det(view_proj) > 0; OpenGL perspective and orthographic
    projections of a rigid view have det < 0): its back faces wind the other way on screen."""
    return float(np.linalg.det(np.asarray(view_proj, np.float64))) > 0.0


@dataclass
class DrawList:
    """The beams a view draws: ``texture`` (row, z_lo, z_hi) per beam, grouped by beam
    texture; ``calls``: (chunk index, list offset, count) per instanced draw call."""

    texture: object
    calls: list
    drawn: int
    stats: dict


def cull_view(state, view_proj, culling="hierarchical"):
    """``CullResult`` of the beams a view needs and the spans they are drawn over (§3.3).

    culling: ``hierarchical`` (quadtree of parent beams), ``flat`` (the same tests per beam,
    the paper's reference) or ``none`` (every beam over the full depth, down to z_bottom).
    """
    from ..core.light.hierarchy import CullResult

    if culling not in CULLING:
        raise ValueError(f"culling must be one of {CULLING}, got {culling!r}")
    beams = state.beams
    if culling == "none" or not len(beams):
        rows = np.arange(len(beams))
        return CullResult(rows, np.full(len(beams), state.z_bottom), beams.top[:, :, 2].max(axis=1), {})
    return state.cull(frustum_planes(view_proj), hierarchical=culling == "hierarchical")


class GBufferPass:
    """Receivers' G-buffer: position (w: covered), unit normal, albedo and depth, per size."""

    def __init__(self):
        self.targets = resources.SizedTargets(self._make_targets)

    @staticmethod
    def _make_targets(width, height):
        textures = [resources.empty_texture(width, height) for _ in range(3)]
        depth = resources.empty_texture(width, height, "DEPTH_COMPONENT32F")
        return textures, depth, resources.framebuffer(textures, depth)

    def run(self, batch, view_proj, width, height):
        """Draw ``batch`` into the G-buffer; returns (pos, nrm, albedo) textures."""
        program = shaders.gbuffer(False)
        textures, _, fb = self.targets(width, height)
        with fb.bind():
            resources.begin_depth_pass(fb)
            program.bind()
            program.set("VP", resources.matrix_arg(view_proj))
            batch.draw(program.shader)
        return textures

    def free(self):
        self.targets.free()


class BeamVolumePass:
    """The beams of a draw list accumulated over the G-buffer's points (RGBA32F: V, ΣH)."""

    def __init__(self):
        self.targets = resources.SizedTargets(self._make_targets)

    @staticmethod
    def _make_targets(width, height):
        acc = resources.empty_texture(width, height)
        depth = resources.empty_texture(width, height, "DEPTH_COMPONENT32F")  # held: see resources.framebuffer
        return acc, resources.framebuffer((acc,), depth), depth

    def run(self, chunks, draw_list, gbuf_pos, view, gbuf_albedo=None, reach_bias=None):
        """Accumulate the draw list's beams; ``reach_bias`` (m): with the beam textures' underwater
        shadows, the receiver of each pixel read from ``gbuf_albedo``'s w (None: without)."""
        import gpu

        reach = reach_bias is not None
        prepass, proxy = shaders.depth_prepass(), shaders.beam_volumes(reach)
        acc, fb, _ = self.targets(view.width, view.height)
        vp = resources.matrix_arg(view.view_proj)
        with fb.bind():
            fb.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
            if draw_list.drawn:
                gpu.state.color_mask_set(False, False, False, False)
                gpu.state.depth_test_set("ALWAYS")
                gpu.state.depth_mask_set(True)
                prepass.bind()
                prepass.set("VP", vp)
                prepass.set("eye", tuple(float(v) for v in view.eye))
                prepass.set("bias", 1e-4)
                prepass.set("gbuf_pos", gbuf_pos)
                resources.fullscreen_batch().draw(prepass.shader)
                gpu.state.color_mask_set(True, True, True, True)
                gpu.state.depth_mask_set(False)
                gpu.state.depth_test_set("GREATER_EQUAL")
                gpu.state.blend_set("ADDITIVE_PREMULT")  # ONE, ONE on all four channels
                # back faces only: one fragment per beam and pixel (a mirrored view winds them the other way)
                gpu.state.face_culling_set("BACK" if reverses_handedness(view.view_proj) else "FRONT")
                proxy.bind()
                proxy.set("VP", vp)
                proxy.set("pad", 1e-4)
                proxy.set("gbuf_pos", gbuf_pos)
                proxy.set("draw_list", draw_list.texture)
                if reach:
                    proxy.set("gbuf_albedo", gbuf_albedo)
                    proxy.set("reach_bias", float(reach_bias))
                for chunk, offset, count in draw_list.calls:  # one draw call per beam texture
                    proxy.set("beams", chunks[chunk][2])
                    proxy.set("list_offset", int(offset))
                    resources.box_batch().draw_instanced(proxy.shader, instance_count=int(count))
                gpu.state.face_culling_set("NONE")
                gpu.state.blend_set("NONE")
                gpu.state.depth_test_set("NONE")
        return acc

    def free(self):
        self.targets.free()


class CompositePass:
    """Irradiance (or the shaded lighting model) from the accumulation and the G-buffer."""

    def __init__(self):
        self.targets = resources.SizedTargets(self._make_targets)

    @staticmethod
    def _make_targets(width, height):
        out = resources.empty_texture(width, height)
        return out, resources.framebuffer((out,))

    def run(self, acc, gbuffer, beams, mode, shaded, ambient, width, height):
        program = shaders.composite(mode == "vector", shaded)
        out, fb = self.targets(width, height)
        with fb.bind():
            fb.clear(color=(0.0, 0.0, 0.0, 0.0))
            program.bind()
            program.set("colour", tuple(float(c) for c in beams.colour))
            program.set("flat_to_light", tuple(float(c) for c in -beams.flat_direction))
            program.set("ambient", float(ambient))
            program.set("accum", acc)
            program.set("gbuf_nrm", gbuffer[1])
            program.set("gbuf_albedo", gbuffer[2])
            resources.fullscreen_batch().draw(program.shader)
        return out, fb

    def free(self):
        self.targets.free()


class ScreenRenderer:
    """The screen passes for frame states and views (see the module docstring)."""

    def __init__(self):
        self.gbuffer = GBufferPass()
        self.beam_volumes = BeamVolumePass()
        self.composite = CompositePass()
        self._draw_lists = OrderedDict()
        self._mirror = None  # the renderer of reflected states (targets of its own), made on first use

    def draw_list(self, state, view, culling="hierarchical"):
        """The view's ``DrawList`` (culled, clamped, uploaded), cached for the last views."""
        key = (id(state), view.key(), culling)
        cached = self._draw_lists.get(key)
        if cached is not None and cached[0] is state:
            self._draw_lists.move_to_end(key)
            return cached[1]
        draw_list = draw_list_of(cull_view(state, view.view_proj, culling))
        self._draw_lists[key] = (state, draw_list)
        while len(self._draw_lists) > VIEW_CACHE:
            self._draw_lists.popitem(last=False)
        return draw_list

    def render(self, state, view, mode="vector", shaded=False, ambient=0.0, culling="hierarchical",
               readback=True, keep_gbuffer=False, timed=False, reflected_mode=None):
        """Render the caustics of ``state`` seen through ``view``; returns a ``ViewResult``.

        readback: read the image (and the covered mask) back to numpy; keep_gbuffer: also the
        G-buffer's positions and normals; timed: synchronise and time every stage. Where the state
        has reflected light (``state.reflected``) it is added (``add_reflected``, in
        ``reflected_mode``, default ``mode``; the ambient term counted once).
        """
        timing = {}
        clock = [time.perf_counter()]

        def lap(stage, fb=None):
            if timed:
                if fb is not None:
                    with fb.bind():
                        fb.read_color(0, 0, 1, 1, 4, 0, "FLOAT")  # wait for the GPU
                now = time.perf_counter()
                timing[stage] = now - clock[0]
                clock[0] = now

        width, height = view.width, view.height
        # Every shader is built before any state changes, so a failed compile changes nothing.
        reach_bias = None if state.reach is None else shadows.reach_bias(state.receiver_boxes)
        shaders.gbuffer(False), shaders.depth_prepass(), shaders.beam_volumes(reach_bias is not None)
        shaders.composite(mode == "vector", shaded)
        draw_list = self.draw_list(state, view, culling)
        lap("cull+clamp")
        gpu_data = frame_gpu(state)
        chunks = gpu_data.beam_chunks()
        batch = gpu_data.receiver_batch()
        lap("beam upload")
        with resources.saved_state():
            gbuffer = self.gbuffer.run(batch, view.view_proj, width, height)
            lap("G-buffer", self.gbuffer.targets(width, height)[2])
            acc = self.beam_volumes.run(chunks, draw_list, gbuffer[0], view, gbuffer[2], reach_bias)
            lap("beam accumulation", self.beam_volumes.targets(width, height)[1])
            out, fb = self.composite.run(acc, gbuffer, state.beams, mode, shaded, ambient, width, height)
            lap("composite", fb)
            reflected = None
            if getattr(state, "reflected", None) is not None:
                reflected = self.add_reflected(state.reflected, view, reflected_mode or mode, shaded, culling, fb,
                                               timed)
                lap("reflected", fb)
        result = ViewResult(texture=out, timing=timing, drawn=draw_list.drawn, cull_stats=draw_list.stats,
                            reflected=reflected)
        if readback:
            result.image = resources.read_texture(out, height, width)[:, :, :3].copy()
            nrm = resources.read_texture(gbuffer[1], height, width)
            result.covered = nrm[:, :, 3] > 0.5
            if keep_gbuffer:
                result.positions = resources.read_texture(gbuffer[0], height, width)[:, :, :3].copy()
                result.normals = nrm[:, :, :3].copy()
            lap("readback")
        return result

    def add_reflected(self, reflected_state, view, mode, shaded, culling, framebuffer, timed=False):
        """Draw the light of ``reflected_state`` (mirror space) seen through ``view`` (water space)
        with this renderer's mirror renderer, through ``mirrored_view``, culled by that state's own
        hierarchy, and add it (irradiance, or albedo·E/π when ``shaded``: no ambient) into
        ``framebuffer`` (the composite of the same view and size). Returns its ``ViewResult``
        (texture, drawn, cull_stats, timing; no readback); when no reflected beam is left in the
        view's frustum nothing is drawn (``texture`` None, ``drawn`` 0)."""
        import gpu

        if self._mirror is None:
            self._mirror = ScreenRenderer()
        mirrored = mirrored_view(view)
        draw_list = self._mirror.draw_list(reflected_state, mirrored, culling)
        if not draw_list.drawn:
            return ViewResult(drawn=0, cull_stats=draw_list.stats)
        program = shaders.preview_blit()
        result = self._mirror.render(reflected_state, mirrored, mode, shaded, 0.0, culling, readback=False,
                                     timed=timed)
        with resources.saved_state(), framebuffer.bind():
            gpu.state.depth_test_set("NONE")
            gpu.state.depth_mask_set(False)
            gpu.state.face_culling_set("NONE")
            gpu.state.blend_set("ADDITIVE_PREMULT")  # ONE, ONE: RGB added, alpha (1) kept
            program.bind()
            program.set("alpha_scale", 0.0)
            program.set("overlay", result.texture)
            resources.fullscreen_batch().draw(program.shader)
        return result

    def free(self):
        self.gbuffer.free()
        self.beam_volumes.free()
        self.composite.free()
        self._draw_lists.clear()
        if self._mirror is not None:
            self._mirror.free()
            self._mirror = None


def render_view(beams, receivers, view_proj, eye, width, height, mode="vector", shaded=False, ambient=0.0,
                keep_gbuffer=False, timed=False, culling="hierarchical", hierarchy=None, renderer=None):
    """Render ``beams`` on ``receivers`` (``ReceiverMesh`` list) from arrays, without a scene:
    a ``FrameState`` is made for them (tests, benchmarks). ``renderer``: a ``ScreenRenderer``
    to reuse (default: a new one, so nothing is cached)."""
    from ..core.frame_state import FrameState

    started = time.perf_counter()
    state = FrameState.from_arrays(beams, receivers, hierarchy=hierarchy)
    prepared = time.perf_counter() - started
    result = (renderer or ScreenRenderer()).render(state, View(np.asarray(view_proj, np.float64),
                                                              np.asarray(eye, np.float64), width, height),
                                                   mode, shaded, ambient, culling, True, keep_gbuffer, timed)
    if timed:
        result.timing["cull+clamp"] = result.timing.get("cull+clamp", 0.0) + prepared
    return result


def draw_list_of(result):
    """The ``DrawList`` of a ``CullResult``: its beams' rows, grouped by beam texture (one instanced
    draw call each), with the heights each is drawn over, uploaded as one texture."""
    chunk = result.rows // MAX_BEAMS
    order = np.argsort(chunk, kind="stable")
    rows, chunk = result.rows[order], chunk[order]
    counts = np.bincount(chunk, minlength=1) if len(chunk) else np.zeros(1, np.int64)
    offsets = np.cumsum(counts) - counts
    calls = [(k, int(offsets[k]), int(counts[k])) for k in range(len(counts)) if counts[k]]
    texture = resources.texture(pack_draw_list(rows - chunk * MAX_BEAMS, result.z_lo[order], result.z_hi[order]))
    return DrawList(texture, calls, len(rows), result.stats)

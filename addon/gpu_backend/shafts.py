"""Light shafts in camera views on the GPU: the beams' light single-scattered towards the camera
by the water (``core.medium.shaft_radiance`` is the CPU reference; PHYSICS.md "Water as a medium").

As the paper draws its beams, each beam of the view's draw list (``shaft_draw_list``: culled to
the view's frustum by the frame's hierarchy, and spanning all the water down to the lowest
receiver, not only the receivers' boxes the screen pass clamps to) is drawn as its convex proxy
volume (``shafts_vert.glsl``: the screen pass's proxy, also passing its position), back faces
only and with no depth test, so every pixel whose view ray crosses the proxy is shaded once per
beam. ``shafts_frag.glsl`` finds the pieces of the ray inside the beam exactly (roots of its
three quadratic edge functions along the ray, its top plane, its drawn span and the near
clipping plane), ends the ray at the nearest receiver or occluder (``state.scene.occluders``;
both drawn by a ``screen.GBufferPass`` of its own, composed) or at a position texture given,
integrates the in-scatter over each piece with Gauss–Legendre and adds it into an RGBA32F
target: RGB radiance, W·m⁻²·sr⁻¹.

Underwater shadows (``state.reach``): each corner's light stops at its ray's first hit on any
object (``RefractedReach.z_first``), so the shafts fade across a beam behind an occluder as the
caustics do (the CPU's ``blocked_below = state.reach.corner_heights(rows, -1)``).

Not modelled here (stated in docs/medium.md): multiple scattering, and refraction of the view ray at the surface (as
the screen pass, view rays are straight in water space).
"""

import time
from dataclasses import dataclass, field

import numpy as np

from ..core.light import beam_layout
from ..core.light.hierarchy import frustum_planes
from ..core.occlusion import shadows
from ..core.water.medium import GAUSS_NODES
from . import resources, shaders
from .frame_gpu import frame_gpu, receiver_batch
from .screen import draw_list_of


def shafts_program(nodes=GAUSS_NODES, reach=False):
    """The shafts program: ``shafts_vert.glsl`` and ``shafts_frag.glsl`` (push constants in 128 bytes,
    the least every GPU offers: VP, eye (w: the underwater shadows' bias, m), view_dir (an
    orthographic camera's direction, else 0; w: g), scatter (σ_s·colour, w: the water's mean plane),
    extinction (σ_t, w: the draw call's first list entry)). ``reach``: with underwater shadows."""
    def make():
        import gpu

        spec = shaders._beam_spec("light shafts")  # REACH defined here: its bias rides in eye.w
        if reach:
            spec.info.define("REACH", "1")
        spec.info.define("SHAFT_PAD", "1e-4")
        spec.info.define("GAUSS_NODES", str(int(nodes)))
        iface = gpu.types.GPUStageInterfaceInfo(f"cv_shafts_iface_{int(reach)}")
        for k in range(beam_layout.BEAM_TEXELS if reach else beam_layout.CORE_TEXELS):
            iface.flat("VEC4", f"v_t{k}")
        iface.flat("VEC2", "v_span")
        iface.smooth("VEC3", "v_pos")
        spec.info.vertex_in(0, "VEC3", "corner")
        spec.info.vertex_out(iface)
        for kind, name in (("MAT4", "VP"), ("VEC4", "eye"), ("VEC4", "view_dir"), ("VEC4", "scatter"),
                           ("VEC4", "extinction")):
            spec.push(kind, name)
        spec.sampler(0, "FLOAT_2D", "beams")
        spec.sampler(1, "FLOAT_2D", "gbuf_pos")
        spec.sampler(2, "FLOAT_2D", "draw_list")
        spec.info.fragment_out(0, "VEC4", "out_acc")
        spec.info.vertex_source(shaders._beam_source("shafts_vert"))
        spec.info.fragment_source(shaders._beam_source("shafts_frag"))
        return spec
    if nodes not in (2, 4):
        raise ValueError(f"the shafts shader has 2 or 4 Gauss nodes, not {nodes!r}")
    return shaders._cached(("shafts", nodes, reach), make)


def is_orthographic(view_proj):
    """True when clip w does not depend on position (an orthographic projection)."""
    row = np.asarray(view_proj, dtype=np.float64)[3]
    return bool(np.allclose(row[:3], 0.0))


def view_direction(view_proj):
    """(3,) the unit viewing direction of an orthographic ``view_proj`` (water space)."""
    inv = np.linalg.inv(np.asarray(view_proj, dtype=np.float64))
    near, far = (inv @ [0.0, 0.0, z, 1.0] for z in (-1.0, 1.0))
    d = far[:3] / far[3] - near[:3] / near[3]
    return d / np.linalg.norm(d)


def near_distance(view_proj, origins, directions):
    """(R,) s where each view ray o + s·v̂ crosses the near clipping plane (from VP's rows 2 + 3),
    where the shader starts it (0 where it starts in front of it)."""
    m = np.asarray(view_proj, dtype=np.float64)
    plane = m[2] + m[3]
    a = np.asarray(origins, dtype=np.float64) @ plane[:3] + plane[3]
    b = np.asarray(directions, dtype=np.float64) @ plane[:3]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where((a < 0.0) & (b > 0.0), -a / np.where(b > 0.0, b, 1.0), 0.0)


def view_rays(view_proj, eye, width, height):
    """(H·W, 3) origins and unit directions of the pixel-centre view rays, bottom row first, as
    the shader makes them: from the eye (perspective) or, orthographic, from the plane through
    the eye across the view direction."""
    inv = np.linalg.inv(np.asarray(view_proj, dtype=np.float64))
    jj, ii = np.meshgrid(np.arange(height) + 0.5, np.arange(width) + 0.5, indexing="ij")
    ndc = np.stack([ii.ravel() / width * 2 - 1, jj.ravel() / height * 2 - 1], axis=1)

    def unproject(z):
        h = np.column_stack([ndc, np.full(len(ndc), z), np.ones(len(ndc))]) @ inv.T
        return h[:, :3] / h[:, 3:4]

    near, far = unproject(-1.0), unproject(1.0)
    eye = np.asarray(eye, np.float64)
    if is_orthographic(view_proj):
        v = view_direction(view_proj)
        directions = np.tile(v, (len(near), 1))
        return near - ((near - eye) @ v)[:, None] * v[None, :], directions
    directions = far - eye
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    return np.array(np.broadcast_to(eye, near.shape)), directions


def water_box(state):
    """(1, 2, 3) the box (min, max) of all the beams' light: their cross-sections from the top of
    the water down to ``state.z_bottom`` (m, water space)."""
    beams = state.beams
    top = float(beams.top[:, :, 2].max())
    q = np.concatenate([beams.cross_section(state.z_bottom), beams.top[:, :, :2]], axis=1)
    lo, hi = q.reshape(-1, 2).min(axis=0), q.reshape(-1, 2).max(axis=0)
    return np.array([[[lo[0], lo[1], state.z_bottom], [hi[0], hi[1], max(top, state.z_bottom)]]])


def shaft_draw_list(state, view, culling="hierarchical"):
    """The view's beams for the shafts (a ``screen.DrawList``): the frame's hierarchy culls them to
    the frustum (``culling`` hierarchical or flat; none: every beam) and clamps their spans to the
    frustum inside ``water_box``, so a beam is drawn wherever a view ray can scatter its light."""
    from ..core.light.hierarchy import CullResult
    from .screen import CULLING

    if culling not in CULLING:
        raise ValueError(f"culling must be one of {CULLING}, got {culling!r}")
    beams = state.beams
    if culling == "none" or not len(beams) or state.hierarchy is None:
        rows = np.arange(len(beams))
        result = CullResult(rows, np.full(len(beams), state.z_bottom), beams.top[:, :, 2].max(axis=1), {})
    else:
        result = state.cull(frustum_planes(view.view_proj), hierarchical=culling == "hierarchical",
                            boxes=water_box(state))
    return draw_list_of(result)


@dataclass
class ShaftResult:
    """``image`` (H, W, 3) float32 radiance W·m⁻²·sr⁻¹, bottom row first (None without readback);
    ``texture``: the RGBA32F target (RGB radiance); ``drawn``: beams drawn; ``timing``: seconds."""

    image: np.ndarray = None
    texture: object = None
    drawn: int = 0
    timing: dict = field(default_factory=dict)


class ShaftPass:
    """The light shafts of a frame state's beams in a view (see the module docstring)."""

    def __init__(self):
        self.targets = resources.SizedTargets(self._make_targets)
        self._draw_list = None
        self._ends = None  # (state, batch of its receivers and occluders)
        self.gbuffer = None  # a screen.GBufferPass of its own (the screen pass's targets stay as they are)

    @staticmethod
    def _make_targets(width, height):
        out = resources.empty_texture(width, height)
        return out, resources.framebuffer((out,))

    def draw_list(self, state, view, culling="hierarchical"):
        """``shaft_draw_list`` of the view, kept for the last (state, view, culling)."""
        key = (id(state), view.key(), culling)
        if self._draw_list is not None and self._draw_list[0] == key and self._draw_list[1] is state:
            return self._draw_list[2]
        draw_list = shaft_draw_list(state, view, culling)
        self._draw_list = (key, state, draw_list)
        return draw_list

    def ends_batch(self, state):
        """One triangle batch of the state's receivers and occluders (where view rays end), kept
        for the last state; occluders get id −1 and their face normals."""
        if self._ends is None or self._ends[0] is not state:
            from ..core.scene_data import ReceiverMesh

            ends = list(state.receivers)
            for occluder in getattr(state.scene, "occluders", None) or ():
                corners = np.asarray(occluder.vertices, np.float64)[np.asarray(occluder.triangles, np.int64)]
                if not len(corners):
                    continue
                normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
                normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
                ends.append(ReceiverMesh(occluder.name, np.zeros(corners.shape[:2] + (2,)), corners,
                                         np.repeat(normal[:, None], 3, axis=1), np.zeros(3)))
            ids = [*range(len(state.receivers)), *([-1] * (len(ends) - len(state.receivers)))]
            self._ends = (state, receiver_batch(ends, ids) if ends else None)
        return self._ends[1]

    def render(self, state, view, medium, surface_z=0.0, culling="hierarchical", gbuf_pos=None, readback=True,
               timed=False, nodes=GAUSS_NODES):
        """Shafts of ``state`` seen through ``view`` (``screen.View``) in ``medium``; returns a
        ``ShaftResult``. surface_z: the water's mean plane (m, water space), where view rays enter
        the water; gbuf_pos: a position texture of this view (w > 0.5: covered) where the rays end
        (default: the receivers and occluders drawn here, ``ends_batch``). The draw list
        (``shaft_draw_list``) is cached for the last view. nodes: Gauss–Legendre nodes per piece
        (2 or 4)."""
        width, height = view.width, view.height
        timing, clock = {}, [time.perf_counter()]

        def lap(stage, fb=None):
            if timed:
                if fb is not None:
                    with fb.bind():
                        fb.read_color(0, 0, 1, 1, 4, 0, "FLOAT")
                now = time.perf_counter()
                timing[stage] = now - clock[0]
                clock[0] = now

        program = shafts_program(nodes, state.reach is not None)
        out, fb = self.targets(width, height)
        draw_list = self.draw_list(state, view, culling) if medium.scatters else None
        lap("cull+clamp")
        with resources.saved_state():
            if gbuf_pos is None and draw_list is not None and draw_list.drawn:
                from .screen import GBufferPass

                self.gbuffer = self.gbuffer or GBufferPass()
                batch = self.ends_batch(state)
                if batch is None:
                    gbuf_pos = self.gbuffer.targets(width, height)[0][0]
                    with self.gbuffer.targets(width, height)[2].bind():
                        self.gbuffer.targets(width, height)[2].clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
                else:
                    gbuf_pos = self.gbuffer.run(batch, view.view_proj, width, height)[0]
                lap("ends", self.gbuffer.targets(width, height)[2])
            self._draw(program, fb, state, view, medium, surface_z, draw_list, gbuf_pos)
            lap("shafts", fb)
        result = ShaftResult(texture=out, drawn=0 if draw_list is None else draw_list.drawn, timing=timing)
        if readback:
            result.image = resources.read_texture(out, height, width)[:, :, :3].copy()
            lap("readback")
        return result

    @staticmethod
    def _draw(program, fb, state, view, medium, surface_z, draw_list, gbuf_pos):
        import gpu

        with fb.bind():
            fb.clear(color=(0.0, 0.0, 0.0, 0.0))
            if draw_list is None or not draw_list.drawn:
                return
            chunks = frame_gpu(state).beam_chunks()
            ortho = is_orthographic(view.view_proj)
            bias = 0.0 if state.reach is None else shadows.reach_bias(state.receiver_boxes)
            eye = (*(float(c) for c in view.eye), float(bias))
            forward = view_direction(view.view_proj) if ortho else np.zeros(3)
            scatter = np.asarray(medium.scattering, dtype=np.float64) * np.asarray(state.beams.colour, dtype=np.float64)
            gpu.state.depth_test_set("NONE")
            gpu.state.depth_mask_set(False)
            gpu.state.blend_set("ADDITIVE_PREMULT")
            gpu.state.face_culling_set("FRONT")  # back faces only: one fragment per beam and pixel
            program.bind()
            program.set("VP", resources.matrix_arg(view.view_proj))
            program.set("eye", eye)
            program.set("view_dir", (*(float(c) for c in forward), float(medium.anisotropy)))
            program.set("scatter", (*(float(c) for c in scatter), float(surface_z)))
            sigma_t = tuple(float(c) for c in medium.extinction)
            program.set("gbuf_pos", gbuf_pos)
            program.set("draw_list", draw_list.texture)
            for chunk, offset, count in draw_list.calls:
                program.set("beams", chunks[chunk][2])
                program.set("extinction", (*sigma_t, float(offset)))  # w: the list offset, an exact float
                resources.box_batch().draw_instanced(program.shader, instance_count=int(count))
            gpu.state.face_culling_set("NONE")
            gpu.state.blend_set("NONE")

    def free(self):
        self.targets.free()
        self._draw_list = None
        self._ends = None
        if self.gbuffer is not None:
            self.gbuffer.free()


def render_shafts(beams, receivers, view_proj, eye, width, height, medium, surface_z=0.0, culling="hierarchical",
                  timed=False, nodes=GAUSS_NODES, occluders=()):
    """Shafts of ``beams`` with ``receivers`` (``ReceiverMesh`` list) and ``occluders``
    (``OccluderMesh`` list), which end the view rays, from arrays, without a scene (tests,
    benchmarks): a ``FrameState`` is made for them. Returns the ``ShaftResult`` (image read back)."""
    from types import SimpleNamespace

    from ..core.frame_state import FrameState
    from .screen import View

    state = FrameState.from_arrays(beams, receivers, scene=SimpleNamespace(receivers=receivers,
                                                                          occluders=list(occluders)))
    view = View(np.asarray(view_proj, np.float64), np.asarray(eye, np.float64), width, height)
    return ShaftPass().render(state, view, medium, surface_z, culling, timed=timed, nodes=nodes)

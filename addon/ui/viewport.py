"""The artist's live preview: the receivers lit by their caustics in every 3D viewport.

What it shows: the paper's lighting model I = R·(K_a + ΣE) as radiance. In a viewport, Blender's
own shading of the receivers plays the part of R·K_a, and the preview adds strength·R·E/π
(W·m⁻²·sr⁻¹; R the receiver's albedo, E its caustic irradiance in W/m²) on top: drawn into the
viewport's overlay with ONE, ONE blending and alpha left alone, so Blender's overlay merge adds it
to its display of the scene. Offscreen (``draw_offscreen``: the snapshot, the tests) the preview
draws R·(K_a + strength·E)/π itself over black, which for strength 1 is ``render --pass shaded``.

Light shafts: where the water's material scatters (a Principled Volume) and the panel's Light Shafts
is on, the render's ``gpu_backend.shafts.ShaftPass`` draws the single-scattered radiance along
each view ray at the drawn scale, added times Shaft Strength over the receivers (and the empty
water) with alpha left alone (docs/medium.md); off, the preview is as before.

Visibility: receivers and occluders go into the preview's own depth buffer, so an occluder or
another receiver in front of a receiver hides its caustics; the water surface hides nothing (the
receivers are seen through it, without refraction), or a pool seen from above would show none.

Caches. Per frame state, keyed by the scene, its frame, the physics settings and a generation
that relevant depsgraph updates bump: the ``FrameState`` (beams, hierarchy, beam textures), the
occluders' batch and, once the view moves over an unchanged state, the receivers' caustics in
their UV space (``UVCaustics``). Per viewport: the last image of the receivers and its key (state,
view matrices, size, display settings), so a redraw with nothing changed only copies it.

Quality: a view or state that just changed is drawn fast (an unchanged state seen from a moving
view: the UV-space textures; a new state, in playback or scrubbing: the screen-space beams at
the preview scale); once nothing has changed for ``REST_SECONDS`` (and the timeline is not
playing) the exact screen-space beams are drawn at full resolution, and kept; ``PREFETCH_SECONDS``
later, if the view still rests, the UV-space textures of the state are made, so that an orbit is
fast from its first draw.

``PreviewRenderer`` draws (no handlers: the snapshot and the tests use it directly);
``controller`` (a ``PreviewController``) runs the live preview: its draw, frame-change,
depsgraph, undo/redo and load handlers all go through ``handlers`` and are removed together.
"""

import contextlib
import time
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from .. import pipeline
from ..blender.settings import MAX_TEXTURE_SIZE, scene_options_from_props, scene_settings_from_scene
from ..commands.render import water_space_view
from ..core.errors import CausticInputError
from ..gpu_backend.screen import View
from . import handlers

REST_SECONDS = 0.3  # s without changes before the full-resolution image is drawn
PREFETCH_SECONDS = 0.5  # s after the full image before the receiver textures for orbiting are made
UV_TEXELS_AT_FULL_SCALE = 512  # receiver texture size (texels a side) at preview scale 1
VIEW_ENTRIES = 8  # viewports (or offscreen targets) whose last image is kept

AUTO, FULL, INTERACTIVE = "auto", "full", "interactive"
PLAYBACK = {"normals": "mesh", "refine": 1, "refine_adaptive": False}  # the frame build while playing
CACHED, NOTHING = "cached", "nothing"
SCREEN, UV = "screen beams", "receiver textures"
SHADING_TYPES = ("SOLID", "MATERIAL")


@dataclass(frozen=True)
class PreviewOptions:
    """Display settings: ``strength`` multiplies the caustic term, ``mode`` (vector/intensity) how E
    is resolved, ``preview_scale`` the fraction of the viewport's pixels per side drawn while
    things move, ``shafts`` whether the light shafts are drawn."""

    strength: float = 1.0
    mode: str = "vector"
    preview_scale: float = 0.25
    shafts: bool = True  # the light shafts of a scattering water (``preview_shafts``; their strength is read per blit)

    @classmethod
    def from_scene(cls, scene):
        props = scene.caustic_volumes
        return cls(float(props.preview_strength), props.mode, float(props.preview_scale),
                   bool(props.preview_shafts))

    @property
    def uv_resolution(self):
        """Receiver texture size (texels a side) while the view moves."""
        return int(np.clip(round(UV_TEXELS_AT_FULL_SCALE * self.preview_scale), 16, 2048))


@dataclass
class DrawStats:
    """One preview draw: ``path`` (cached, screen beams, receiver textures, nothing), ``quality``
    (full or interactive), ``seconds`` in all, ``timing`` (stage → s), ``prepared`` (a new frame
    state was built), ``beams`` in the state and ``drawn`` by the screen pass, ``rest_pending``
    (a full-resolution redraw is due once the view rests), ``status``."""

    path: str
    quality: str = ""
    seconds: float = 0.0
    timing: dict = field(default_factory=dict)
    prepared: bool = False
    beams: int = 0
    drawn: int = 0
    rest_pending: bool = False
    status: str = ""


class _ViewEntry:
    """What one viewport (or offscreen target) keeps: its receiver image, the key it was drawn
    for, its quality and when its key last changed."""

    def __init__(self):
        from .preview_gpu import ReceiverImagePass

        self.image_pass = ReceiverImagePass()
        self.image = None
        self.shafts = None  # (texture, scale) of the light shafts drawn with ``image``, or None
        self.shaft_pass = None  # a gpu_backend.shafts.ShaftPass, made on first use
        self.key = None
        self.quality = None
        self.serial = None
        self.changed_at = 0.0

    def free(self):
        self.image_pass.free()
        if self.shaft_pass is not None:
            self.shaft_pass.free()
        self.shaft_pass = self.shafts = None


def world_view(view_matrix, projection_matrix, width, height):
    """A world-space ``View`` from a view matrix (world → eye) and a projection (eye → clip).

    Perspective: the eye is the view's position. Orthographic (projection[3][3] = 1): the eye is
    put one clip range behind the view's origin along its direction, so every visible point lies
    in front of it (the eye only orients the screen pass's depth nudge)."""
    view_matrix = np.asarray(view_matrix, dtype=np.float64)
    projection = np.asarray(projection_matrix, dtype=np.float64)
    to_world = np.linalg.inv(view_matrix)
    eye = to_world[:3, 3].copy()
    if abs(projection[3, 3]) > 0.5:  # orthographic
        clip_range = 2.0 / max(abs(projection[2, 2]), 1e-12)
        eye += to_world[:3, 2] / max(np.linalg.norm(to_world[:3, 2]), 1e-12) * clip_range
    return View(projection @ view_matrix, eye, int(width), int(height))


def region_view(region, region_data):
    """The world-space ``View`` of a 3D viewport region (its own view and projection matrices)."""
    return world_view(np.array(region_data.view_matrix), np.array(region_data.window_matrix),
                      region.width, region.height)


class PreviewRenderer:
    """Frame states, per-view images and the draw of the preview (see the module docstring)."""

    def __init__(self):
        self.generation = 0  # bumped by ``invalidate``: the next draw prepares a new frame state
        self.prepares = 0  # frame states prepared so far
        self.status = ""  # why nothing is drawn, or the frame's warnings
        self.last = None  # ``DrawStats`` of the last draw
        self.watched = frozenset()  # pointers of the role objects, their data and materials
        self.objects = frozenset()  # pointers of the scene's objects when the roles were resolved
        self.roles = None
        self._state = None
        self._state_key = None
        self._serial = 0  # counts frame states (keys of per-view images)
        self._occluders = None
        self._occluder_batch = None  # (corners, batch) of the last occluders drawn
        self._uv = None
        self._views = OrderedDict()

    @property
    def state(self):
        return self._state

    def invalidate(self):
        """Something the frame state depends on changed: prepare a new one on the next draw."""
        self.generation += 1

    def frame_state(self, scene, depsgraph, playing=False):
        """The ``FrameState`` of the scene's current frame, prepared when its key changed (else
        cached); None when the scene cannot make caustics (``status`` says why). While the
        timeline plays (``playing``) the frame is built fast: Blender's own water normals and no
        refinement (``PLAYBACK``); at rest with the panel's settings."""
        props = scene.caustic_volumes
        key = (scene.name, float(scene.frame_current_final), self.generation, bool(playing),
               tuple(v for k, v in scene_options_from_props(props).items() if k != "mode"),  # mode: drawing only
               props.light.name if props.light is not None else "", bool(props.preview_shafts))
        if key == self._state_key:
            return self._state
        previous = self._state
        self._set_state(None)
        self._state_key = key
        try:
            scene_setup = pipeline.setup(scene, scene_settings_from_scene(scene, **(PLAYBACK if playing else {})),
                                         views=True)
            self._watch(scene, scene_setup.roles)
            scene_setup = shafts_setup(scene_setup, bool(props.preview_shafts))
            state = pipeline.prepare(depsgraph, scene_setup, scene.frame_current, previous)
        except CausticInputError as error:
            self.status = str(error)
            return None
        except ReferenceError:  # an object went away between two reads: try again next draw
            self._state_key = None
            self.status = "the scene changed while it was read; retrying"
            return None
        self.prepares += 1
        self.roles = scene_setup.roles
        self._set_state(state)
        self.status = "; ".join(state.warnings)
        return state

    def _set_state(self, state):
        self._state = state
        self._serial += 1
        self._occluders = None
        self._uv = None

    def _watch(self, scene, roles):
        ids = []
        for obj in [roles.water, roles.light, *roles.receivers, *roles.occluders]:
            ids += [obj, obj.data] + [slot.material for slot in getattr(obj, "material_slots", ()) if slot.material]
        self.watched = frozenset(i.as_pointer() for i in ids if i is not None)
        self.objects = frozenset(o.as_pointer() for o in scene.objects)

    def relevant(self, scene, updates):
        """True when depsgraph ``updates`` touch what the frame state was made from: the water,
        light, receivers or occluders (geometry, transform, their data or materials), or objects
        were added to or removed from the scene. Selection and unrelated objects are not."""
        if frozenset(o.as_pointer() for o in scene.objects) != self.objects:
            return True
        import bpy

        for update in updates:
            item = getattr(update.id, "original", update.id)
            if item is None or item.as_pointer() not in self.watched:
                continue
            if not isinstance(item, bpy.types.Object) or update.is_updated_geometry or update.is_updated_transform:
                return True
        return False

    def draw(self, scene, depsgraph, view, target, quality=AUTO, additive=True, ambient=0.0, visible=None,
             playing=False, interactive=AUTO, timed=False):
        """Draw the preview of ``scene`` seen through ``view`` (world space) into the bound framebuffer.

        target: a hashable id of the viewport (or offscreen buffer) whose image is kept;
        quality: ``auto`` (fast while things change, full resolution at rest), ``full`` or
        ``interactive``; additive: add the caustic term to what is drawn (viewport) or write
        R·(K_a + strength·E)/π as it is (offscreen); ambient: K_a in W/m² (offscreen);
        visible: indices of the receivers to draw (None: all); playing: the timeline plays (no
        full-resolution redraw); interactive: ``auto``, ``uv`` or ``screen``, the fast path to use;
        timed: wait for the GPU after each stage. Returns ``DrawStats`` (also ``last``).
        """
        started = time.perf_counter()
        timing = {}
        prepares = self.prepares
        state = self.frame_state(scene, depsgraph, playing)
        _lap(timing, "prepare", started)
        if state is None or not state.receivers:
            self.last = DrawStats(NOTHING, seconds=time.perf_counter() - started, timing=timing,
                                  prepared=self.prepares != prepares, status=self.status or "no receivers")
            return self.last
        options = PreviewOptions.from_scene(scene)
        wview = water_space_view(state.scene.space, view)
        entry = self._entry(target)
        visible = tuple(range(len(state.receivers))) if visible is None else tuple(visible)
        key = (self._serial, wview.key(), options, float(ambient), visible)
        now = time.perf_counter()
        chosen = None  # None: the kept image serves
        if entry.key != key:
            entry.changed_at = now
            chosen = FULL if quality == FULL else INTERACTIVE
        elif entry.quality != FULL and (quality == FULL or (quality == AUTO and not playing
                                                             and now - entry.changed_at >= REST_SECONDS)):
            chosen = FULL
        path, drawn = CACHED, 0
        if chosen is not None:
            use_uv = chosen == INTERACTIVE and (interactive == "uv" or (
                interactive == AUTO and (entry.serial == self._serial or self._uv is not None)))
            if use_uv:
                caustics = self._uv_caustics(state, options, timing)
                path = UV
            else:
                scale = 1.0 if chosen == FULL else options.preview_scale
                caustics, drawn = self._screen(state, wview, scale, options.mode, timing, timed)
                path = SCREEN
            entry.image = self._receiver_image(state, entry, wview, caustics, visible, options, ambient, timing,
                                               timed)
            entry.shafts = self._shafts(state, entry, wview, 1.0 if chosen == FULL else options.preview_scale,
                                        options, timing, timed)
            entry.key, entry.quality, entry.serial = key, chosen, self._serial
        clock = time.perf_counter()
        from .preview_gpu import blit

        blit(entry.image, additive)
        if entry.shafts is not None:
            from .preview_gpu import blit_shafts

            blit_shafts(*entry.shafts, float(scene.caustic_volumes.shaft_strength))
        if timed:
            _sync()
        _lap(timing, "copy", clock)
        self.last = DrawStats(path, entry.quality, time.perf_counter() - started, timing,
                              self.prepares != prepares, len(state.beams), drawn,
                              entry.quality != FULL and quality == AUTO, self.status)
        return self.last

    def _entry(self, target):
        entry = self._views.get(target)
        if entry is None:
            entry = self._views[target] = _ViewEntry()
            while len(self._views) > VIEW_ENTRIES:
                self._views.popitem(last=False)[1].free()
        self._views.move_to_end(target)
        return entry

    @staticmethod
    def _screen(state, wview, scale, mode, timing, timed):
        """The screen passes' irradiance at ``scale`` × the view's size: (``ScreenCaustics``, drawn)."""
        from .. import gpu_backend
        from .preview_gpu import ScreenCaustics

        renderer = gpu_backend.shared("screen")
        width = int(np.clip(round(wview.width * scale), 1, MAX_TEXTURE_SIZE))
        height = int(np.clip(round(wview.height * scale), 1, MAX_TEXTURE_SIZE))
        result = renderer.render(state, View(wview.view_proj, wview.eye, width, height), mode, False, 0.0,
                                 readback=False, timed=timed)
        for stage, seconds in result.timing.items():
            timing[stage] = timing.get(stage, 0.0) + seconds
        coverage = renderer.gbuffer.targets(width, height)[0][1]
        return ScreenCaustics(result.texture, coverage, (width / wview.width, height / wview.height)), result.drawn

    @staticmethod
    def _shafts(state, entry, wview, scale, options, timing, timed):
        """The light shafts of a scattering water in this view at ``scale`` × its size, drawn by
        the render's own ``gpu_backend.shafts.ShaftPass`` (radiance, W·m⁻²·sr⁻¹, ending at the
        receivers and occluders): (texture, scale per axis), or None (shafts off, no scattering)."""
        medium = getattr(state, "medium", None)
        if not options.shafts or medium is None or not medium.scatters or not len(state.beams):
            return None
        from ..gpu_backend.shafts import ShaftPass

        clock = time.perf_counter()
        width = int(np.clip(round(wview.width * scale), 1, MAX_TEXTURE_SIZE))
        height = int(np.clip(round(wview.height * scale), 1, MAX_TEXTURE_SIZE))
        entry.shaft_pass = entry.shaft_pass or ShaftPass()
        result = entry.shaft_pass.render(state, View(wview.view_proj, shafts_eye(wview), width, height), medium,
                                         water_surface_z(state), readback=False, timed=timed)
        _lap(timing, "shafts", clock)
        return result.texture, (width / wview.width, height / wview.height)

    def uv_missing(self, scene):
        """True when the current frame state has no UV-space textures for the scene's settings."""
        if self._state is None:
            return False
        options = PreviewOptions.from_scene(scene)
        uv = self._uv
        return uv is None or uv.resolution != options.uv_resolution or uv.mode != options.mode

    def prefetch_uv(self, scene):
        """Make the current frame state's UV-space textures now (a view that starts moving over it
        then costs only the receivers' pass); returns their timing, or None when there is no state."""
        if self._state is None:
            return None
        timing = {}
        self._uv_caustics(self._state, PreviewOptions.from_scene(scene), timing)
        return timing

    def _uv_caustics(self, state, options, timing):
        from .preview_gpu import UVCaustics

        resolution = options.uv_resolution
        if self._uv is None or self._uv.resolution != resolution or self._uv.mode != options.mode:
            self._uv = UVCaustics(state, resolution, options.mode)
            timing.update(self._uv.timing)
        return self._uv

    def _receiver_image(self, state, entry, wview, caustics, visible, options, ambient, timing, timed):
        from ..gpu_backend.frame_gpu import frame_gpu
        from .preview_gpu import UVCaustics, occluder_batch, occluder_corners

        clock = time.perf_counter()
        if self._occluders is None:  # a new frame state: its occluders' batch, kept while they do not move
            corners = occluder_corners(state.scene.occluders)
            if self._occluder_batch is None or not np.array_equal(self._occluder_batch[0], corners):
                self._occluder_batch = (corners, occluder_batch(state.scene.occluders))
            self._occluders = (self._occluder_batch[1],)
        gpu_data = frame_gpu(state)
        uv = isinstance(caustics, UVCaustics)
        receivers = [(gpu_data.receiver_batch(i), caustics.textures[i] if uv else None) for i in visible]
        image = entry.image_pass.run(wview.view_proj, receivers, self._occluders[0], caustics, options.strength,
                                     ambient, wview.width, wview.height)
        if timed:
            _sync(entry.image_pass.targets(wview.width, wview.height)[1])
        _lap(timing, "receivers", clock)
        return image

    def free(self):
        """Drop every GPU object this renderer holds (frame state, images, batches)."""
        for entry in self._views.values():
            entry.free()
        self._views.clear()
        self._occluder_batch = None
        self._set_state(None)
        self._state_key = None


def water_surface_z(state):
    """The water's mean plane (m, water space), where the shafts' view rays enter the water (as
    ``render``'s)."""
    return float(np.mean(state.scene.water.vertices[:, 2]))


def shafts_eye(view):
    """The eye the shafts' view rays are counted from: the view's own for a perspective view; for
    an orthographic one, whose eye ``world_view`` puts a clip range behind the view, its point on
    the near clipping plane (where the rays start: the water between that made-up eye and the near
    plane would dim the shafts; a camera's eye is then 1 clip start, e.g. 1 cm, nearer the scene
    than ``render``'s)."""
    from ..gpu_backend.shafts import is_orthographic, near_distance, view_direction

    eye = np.asarray(view.eye, dtype=np.float64)
    if not is_orthographic(view.view_proj):
        return eye
    forward = view_direction(view.view_proj)
    return eye + float(near_distance(view.view_proj, eye[None], forward[None])[0]) * forward


def shafts_setup(scene_setup, shafts):
    """``scene_setup`` for a preview that draws light shafts (``shafts``) in a scattering water:
    its beams that reach no receiver are kept (they light the water) and the underwater shadows are
    cast wherever an object can shadow the water (not only a receiver), as for ``render``'s shaded
    and shafts passes; otherwise as it is (today's frame states)."""
    if not shafts or not scene_setup.medium.scatters:
        return scene_setup
    from dataclasses import replace

    force = tuple(sorted(set(scene_setup.settings.force) | {"unreached", "underwater"}))
    return replace(scene_setup, settings=replace(scene_setup.settings, force=force))


def _lap(timing, stage, since):
    timing[stage] = timing.get(stage, 0.0) + time.perf_counter() - since


def _sync(framebuffer=None):
    """Wait for the GPU (read one pixel back)."""
    import gpu

    framebuffer = framebuffer or gpu.state.active_framebuffer_get()
    framebuffer.read_color(0, 0, 1, 1, 4, 0, "FLOAT")


def draw_offscreen(offscreen, scene, depsgraph, view_matrix, projection_matrix, renderer, ambient=0.0,
                   quality=FULL, target="offscreen", timed=False, **options):
    """The preview's draw into ``offscreen`` (a ``GPUOffScreen``) from given matrices (world → view,
    view → clip), cleared first: R·(K_a + strength·E)/π on the receivers, 0 elsewhere. Returns the
    ``DrawStats``."""
    import gpu

    view = world_view(view_matrix, projection_matrix, offscreen.width, offscreen.height)
    with offscreen.bind():
        gpu.state.active_framebuffer_get().clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
        return renderer.draw(scene, depsgraph, view, target, quality=quality, additive=False, ambient=ambient,
                             timed=timed, **options)


def read_offscreen(offscreen):
    """(H, W, 4) float32 pixels of an RGBA32F ``GPUOffScreen``, bottom row first."""
    data = np.asarray(offscreen.texture_color.read(), dtype=np.float32)
    return data.reshape(offscreen.height, offscreen.width, 4)


def camera_matrices(camera, depsgraph, width, height):
    """(view matrix world → camera, projection) of ``camera`` at width × height pixels."""
    evaluated = camera.evaluated_get(depsgraph)
    projection = np.array(evaluated.calc_matrix_camera(depsgraph, x=width, y=height), dtype=np.float64)
    return np.linalg.inv(np.array(evaluated.matrix_world, dtype=np.float64)), projection


def snapshot(context, filepath, width=None, height=None, renderer=None):
    """Render the preview path offscreen from the scene camera (full resolution) into ``filepath``
    (EXR: R·(K_a + strength·E)/π, W·m⁻²·sr⁻¹, plus shaft strength × the light shafts of a
    scattering water when they are on). Returns (image (H, W, 3), ``DrawStats``)."""
    from ..blender.settings import RenderSettings, render_size
    from ..core.io.image_io import write_exr
    from ..gpu_backend import GPUUnavailable, require_gpu, resources

    try:
        require_gpu()
    except GPUUnavailable as error:
        raise CausticInputError(f"the preview needs the GPU: {error}") from None
    scene = context.scene
    if scene.camera is None:
        raise CausticInputError("the scene has no camera to take the snapshot from")
    size = RenderSettings(camera=scene.camera.name, frame=scene.frame_current, out=filepath, width=width,
                          height=height)
    width, height = render_size(size, scene)
    depsgraph = context.evaluated_depsgraph_get()
    view_matrix, projection = camera_matrices(scene.camera, depsgraph, width, height)
    own = renderer is None
    renderer = PreviewRenderer() if own else renderer
    offscreen = resources.offscreen(width, height)
    try:
        stats = draw_offscreen(offscreen, scene, depsgraph, view_matrix, projection, renderer,
                               ambient=float(scene.caustic_volumes.ambient), target=("snapshot", width, height))
        image = read_offscreen(offscreen)[:, :, :3].copy()
    finally:
        offscreen.free()
        if own:
            renderer.free()
    if stats.path == NOTHING:
        raise CausticInputError(f"nothing to draw: {stats.status}")
    if not np.all(np.isfinite(image)):  # a bug, never bad input
        raise FloatingPointError("non-finite pixels in the preview snapshot")
    write_exr(filepath, image)
    return image, stats


class PreviewController:
    """The live preview of one scene: its handlers (one registry), its renderer, and why it stopped."""

    def __init__(self):
        self.renderer = None
        self.scene_name = None
        self.reason = ""  # why the preview stopped (file load, unregister, …)
        self._entries = []

    @property
    def active(self):
        return self.renderer is not None

    def active_for(self, scene):
        return self.active and scene is not None and scene.name == self.scene_name

    def start(self, scene):
        """Start the preview of ``scene`` (creates no GPU object: the first draw does)."""
        if self.active:
            self.stop()
        before = set(handlers.added())
        self.renderer = PreviewRenderer()
        self.scene_name = scene.name
        self.reason = ""
        handlers.add_draw(_draw_viewport)
        handlers.add("frame_change_post", _on_frame_change)
        handlers.add("depsgraph_update_post", _on_depsgraph_update)
        handlers.add("undo_post", _on_undo_redo)
        handlers.add("redo_post", _on_undo_redo)
        handlers.add("load_pre", _on_load_pre)
        self._entries = [entry for entry in handlers.added() if entry not in before]
        tag_redraw()

    def stop(self, reason=""):
        """Remove every handler of the preview and free its GPU objects (and the backend's)."""
        from .. import gpu_backend

        handlers.remove_all(self._entries)
        handlers.remove(handlers.TIMER, _rest_tick)
        handlers.remove(handlers.TIMER, _prefetch_tick)
        self._entries = []
        if self.renderer is not None:
            self.renderer.free()
        self.renderer = None
        self.reason = reason
        gpu_backend.free()
        tag_redraw()

    def status(self):
        """One line for the panel: what the preview draws, or why it does not."""
        if not self.active:
            return self.reason
        last = self.renderer.last
        if self.renderer.status:
            return self.renderer.status
        if last is None:
            return "waiting for a viewport to draw"
        return ""


controller = PreviewController()


def tag_redraw():
    """Ask every 3D viewport of every window to redraw."""
    import bpy

    window_manager = getattr(bpy.context, "window_manager", None)
    for window in getattr(window_manager, "windows", ()):
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


def _visible_receivers(renderer, view_layer, space):
    """Indices of the state's receivers shown in this viewport (hidden objects, local view); None
    (all) when the roles' objects are gone (undo): the next frame state resolves them again."""
    roles = renderer.roles
    try:
        return None if roles is None else tuple(i for i, obj in enumerate(roles.receivers)
                                                 if obj.visible_get(view_layer=view_layer, viewport=space))
    except ReferenceError:
        renderer.invalidate()
        return None


@contextlib.contextmanager
def _viewport_kept():
    """Put the bound framebuffer's viewport and scissor back after the preview drew into its own."""
    import gpu

    viewport, scissor = gpu.state.viewport_get(), gpu.state.scissor_get()
    try:
        yield
    finally:
        gpu.state.viewport_set(*viewport)
        gpu.state.scissor_set(*scissor)


def _draw_viewport():
    import bpy

    renderer = controller.renderer
    context = bpy.context
    if renderer is None or not controller.active_for(context.scene):
        return
    space, region, region_data = context.space_data, context.region, context.region_data
    if region is None or region_data is None or space.shading.type not in SHADING_TYPES:
        return
    try:
        depsgraph = context.evaluated_depsgraph_get()
        playing = bool(context.screen is not None and context.screen.is_animation_playing)
        renderer.frame_state(context.scene, depsgraph, playing)
        visible = _visible_receivers(renderer, context.view_layer, space)
        with _viewport_kept():
            stats = renderer.draw(context.scene, depsgraph, region_view(region, region_data), region.as_pointer(),
                                  visible=visible, playing=playing)
    except ReferenceError:  # the roles' objects went away (undo, deletion): resolve them again
        renderer.invalidate()
        return
    except (RuntimeError, ValueError, FloatingPointError) as error:  # GPU failure or a bug: say why
        renderer.status = f"the preview could not draw: {error}"
        return
    if stats.rest_pending:
        handlers.add_timer(_rest_tick, REST_SECONDS)
    elif stats.quality == FULL and renderer.uv_missing(context.scene):
        handlers.add_timer(_prefetch_tick, PREFETCH_SECONDS)


def _rest_tick():
    tag_redraw()
    return None


def _prefetch_tick():
    """Once the exact image is shown and the view still rests, make the UV-space textures of the
    frame state, so that orbiting is fast from its first draw."""
    import bpy

    renderer = controller.renderer
    scene = bpy.context.scene
    window_manager = bpy.context.window_manager
    playing = any(w.screen is not None and w.screen.is_animation_playing for w in window_manager.windows)
    if renderer is None or playing or not controller.active_for(scene):
        return None
    try:
        renderer.prefetch_uv(scene)
    except (RuntimeError, ValueError, ReferenceError) as error:
        renderer.status = f"the preview could not make its receiver textures: {error}"
    return None


def _on_frame_change(scene, depsgraph=None):
    import bpy

    if controller.active_for(scene) and not bpy.app.is_job_running("RENDER"):
        tag_redraw()


def _on_depsgraph_update(scene, depsgraph):
    renderer = controller.renderer
    if renderer is None or not controller.active_for(scene):
        return
    try:
        if renderer.relevant(scene, depsgraph.updates):
            renderer.invalidate()
    except ReferenceError:
        renderer.invalidate()


def _on_undo_redo(*_args):
    if controller.renderer is not None:
        controller.renderer.invalidate()  # every ID was reloaded: resolve the roles again


def _on_load_pre(*_args):
    controller.stop("stopped: another file was loaded")


def register():
    pass


def unregister():
    controller.stop("stopped: the extension was disabled")

"""One pipeline for bake, render, the viewport preview and the report.

Once per command, ``setup`` resolves the settings in the scene (roles, IOR). Once per
animation frame, ``prepare`` reads the evaluated scene and builds everything that does not
depend on the view: the ``FrameState`` (scene data in water space, the beams with their
linear form stored once, the hierarchy of parent beams updated for them). Per view or UV
target, ``draw_uv`` (a receiver's texture) and ``draw_view`` (a camera or viewport) only
read the state, so they cannot drift apart and redrawing costs no per-frame work.
"""

import contextlib
import time
from dataclasses import dataclass, field, replace

import numpy as np

from .blender.scene import Roles, read_scene, resolve_roles, scene_ior
from .blender.settings import BAND_SAMPLES, check_scene_settings
from .core.frame_state import FrameOptions, build_frame_state
from .core.light.reflection import mirror_points, mirror_vectors, reflected_frame_state, reflections_plan
from .core.planning.diagnosis import check_beam_range, frame_warnings
from .core.receivers.candidates import float32_pad, points_box
from .core.receivers.cpu_irradiance import irradiance_at_points, resolve_irradiance
from .core.receivers.footprints import integrate_texels
from .core.receivers.projector import projector_receiver
from .core.receivers.uv_raster import TexelSamples, average_subsamples, rasterize_uv
from .core.water.medium import CLEAR, check_medium, integrate_texels_absorbed, medium_warnings


@dataclass
class SceneSetup:
    """What a command's settings resolve to in one scene: the roles and the water's IOR."""

    roles: Roles
    ior: float
    settings: object
    medium: object = CLEAR  # ``core.medium.Medium``: the settings', else the water material's, else clear
    views: bool = False  # camera views are drawn (render, preview): occluders are read for their depth too


def setup(scene, settings, views=False):
    """Resolve ``settings`` (a ``SceneSettings``) in ``scene``; raises ``CausticInputError``.
    views: the command draws camera views (render, the preview), whose depth the occluders hide.

    The water's IOR: ``settings.ior`` when given, else the water material's, else the panel's."""
    check_scene_settings(settings)
    roles = resolve_roles(scene, settings.water, settings.receivers, settings.light,
                          projector=getattr(settings, "projector", False))
    ior = settings.ior if settings.ior is not None else roles.ior if roles.ior is not None else scene_ior(scene)
    material = roles.medium or CLEAR
    medium = check_medium(material.absorption if settings.absorption is None else settings.absorption,
                          material.scattering if settings.scattering is None else settings.scattering,
                          material.anisotropy if settings.anisotropy is None else settings.anisotropy)
    return SceneSetup(roles, float(ior), settings, medium, views)


def read_frame(depsgraph, scene_setup):
    """The evaluated scene (``SceneData``) at the depsgraph's frame, before anything is built: the
    one reader of Blender data per frame, reading what the settings need and nothing else (the
    occluders' meshes when shadows are on or camera views hide things behind them; the projector
    map's plane, appended to the receivers, when receivers are projected). The light's strength is
    multiplied by ``light_scale``."""
    settings = scene_setup.settings
    data = read_scene(depsgraph, scene_setup.roles, scene_setup.ior, occluders=settings.shadows or scene_setup.views)
    if settings.light_scale != 1.0:
        data.light = replace(data.light, strength=data.light.strength * settings.light_scale)
    if data.projected:
        plane, data.projection = projector_receiver(data.projected, data.light_flat_direction(), water=data.water,
                                                    light=data.light, ior=data.ior)
        data.receivers.append(plane)
    return data


def prepare(depsgraph, scene_setup, frame, previous=None, data=None):
    """The ``FrameState`` of the depsgraph's current evaluation (animation frame ``frame``):
    ``core.frame_state.build_frame_state`` with the settings' ``FrameOptions``.

    previous: the state of the frame before, whose hierarchy is reused (and updated: do not
    draw ``previous`` again) while the water's topology stays the same; data: the frame's
    ``SceneData`` when already read (``read_frame``), else it is read from ``depsgraph``.
    """
    options = FrameOptions.from_settings(scene_setup.settings)
    if scene_setup.medium.scatters and getattr(scene_setup.settings, "render_pass", None) in ("shaded", "shafts"):
        options = replace(options, force=options.force | {"unreached", "underwater"})  # beams light the water
        # (not only receivers), and any underwater object shadows it
    if data is None:
        data = read_frame(depsgraph, scene_setup)
    state = build_frame_state(data, options, frame, previous)
    check_beam_range(state.beams, data.light_name, float(data.light.strength))
    state.warnings.extend(frame_warnings(data, state.beams, scene_setup.settings.reflections))
    if not scene_setup.medium.clear:
        state.medium = scene_setup.medium
        state.warnings.extend(medium_warnings(scene_setup.medium, state.beams, state.receivers))
    run, why = reflections_plan(data, scene_setup.settings.reflections)
    state.passes["reflections"] = why
    if run:
        state.reflected = reflected_frame_state(data, frame=frame, mesh=state.mesh, shadows=options.shadows,
                                                previous=getattr(previous, "reflected", None))
    return state


def reaches(state, index):
    """True when a beam of ``state`` (transmitted, or reflected) reaches receiver ``index``'s box."""
    states = (state,) if state.reflected is None else (state, state.reflected)
    return any(len(s.cull((), boxes=s.receiver_boxes[index:index + 1]).rows) for s in states)


@contextlib.contextmanager
def frame_restored(scene):
    """Put the scene's current frame back afterwards, whatever happened."""
    original = scene.frame_current
    try:
        yield
    finally:
        try:
            scene.frame_set(original)
        except ReferenceError:  # the scene itself went away (another file was loaded)
            pass


def prepare_frame(context, scene_setup, frame, previous=None):
    """Set the scene to ``frame`` and ``prepare`` it (use inside ``frame_restored``)."""
    context.scene.frame_set(frame)
    return prepare(context.evaluated_depsgraph_get(), scene_setup, frame, previous)


@dataclass
class UVImage:
    """One receiver's texture: ``image`` (size, size, 3) float64 RGB irradiance, W/m²
    (row 0 is v = 0); ``samples``: surface points evaluated (exact: texels covered); ``timing``: seconds spent
    rasterising the UV layout (``raster``) and evaluating irradiance (``irradiance``)."""

    image: np.ndarray
    samples: int
    timing: dict
    stats: dict = field(default_factory=dict)  # exact CPU integration: its pairs, bands and memory (``TexelIntegral``)


def draw_uv(state, index, resolution, samples=1, mode="vector", backend="cpu", integration="exact",
            band_samples=BAND_SAMPLES):
    """Bake receiver ``index`` of ``state`` into its UV space (``backend`` cpu or gpu).

    integration: ``exact``, each texel the mean irradiance over its patch of surface
    (``core.footprints``: a box filter, energy conserving; ``mode`` plays no part, the
    cosine is in the footprint's area), or ``points``, the mean of ``samples``² point samples
    of the irradiance on the surface (``mode`` vector or intensity). Candidate beams come from
    the state's hierarchy, culled to the receiver's box. Point samples are made in bands of
    rows of at most ``band_samples`` points each, so memory stays bounded (the image itself,
    24 bytes a texel, is the only thing that grows with the resolution). Where the state has
    underwater shadows (``state.reach``), both kernels weight each beam by the share of its
    corners' light that reaches the receiver (``blocked_below`` on the CPU, its id on the GPU).
    Where the state has reflected light (``state.reflected``: the same receivers, in mirror space)
    that reaches the receiver, its texture is added: one irradiance per texel, transmitted + reflected.
    """
    baked = _draw_uv_light(state, index, resolution, samples, mode, backend, integration, band_samples)
    if state.reflected is not None and reaches(state.reflected, index):
        mirrored = _draw_uv_light(state.reflected, index, resolution, samples, mode, backend, integration,
                                  band_samples)
        timing = {k: baked.timing[k] + mirrored.timing[k] for k in baked.timing}
        stats = {**baked.stats, **{f"reflected_{k}": v for k, v in mirrored.stats.items()}}
        baked = UVImage(baked.image + mirrored.image, max(baked.samples, mirrored.samples), timing, stats)
    return baked


def _draw_uv_light(state, index, resolution, samples, mode, backend, integration, band_samples):
    """``draw_uv`` of one state's own beams (transmitted, or a reflected state's mirrored ones), through
    the state's medium (``state.medium``: absorbing along the beams, per channel; None: clear)."""
    medium = state.medium
    if integration == "exact":
        return _draw_uv_exact(state, index, resolution, backend, medium)
    fine = resolution * samples
    band_rows = max(1, band_samples // (fine * samples))  # image rows per band
    image = np.zeros((resolution, resolution, 3))
    count, timing = 0, {"raster": 0.0, "irradiance": 0.0}
    for first in range(0, resolution, band_rows):
        stop = min(resolution, first + band_rows)
        started = time.perf_counter()
        points = _band_samples(state, index, fine, (first * samples, stop * samples), backend)
        rastered = time.perf_counter()
        values = _irradiance(state, index, points, mode, backend, medium)
        image[first:stop] = average_subsamples(points.texel, values, resolution, samples,
                                               rows=(first, stop)).reshape(stop - first, resolution, 3)
        count += len(points.texel)
        timing["raster"] += rastered - started
        timing["irradiance"] += time.perf_counter() - rastered
    return UVImage(image, count, timing)


def _band_samples(state, index, fine, rows, backend):
    """``TexelSamples`` of receiver ``index`` in fine rows ``rows`` (first, stop) of a fine² grid."""
    if backend == "gpu":
        from . import gpu_backend
        from .gpu_backend.frame_gpu import frame_gpu

        batch = frame_gpu(state).receiver_batch(index)
        return gpu_backend.shared("uv_gbuffer").samples(batch, fine, fine, rows=rows)
    receiver = state.receivers[index]
    return rasterize_uv(receiver.uv, receiver.positions, receiver.normals, fine, fine, rows=rows)


def _irradiance(state, index, points, mode, backend, medium=None):
    """RGB irradiance (K, 3), W/m², at the ``TexelSamples`` ``points`` (``medium``: absorbing along
    the beams, per channel)."""
    values = np.zeros((len(points.texel), 3))
    if len(points.texel) and len(state.beams):
        box = points_box(points.positions)
        box += np.array([[-1.0], [1.0]]) * float32_pad(state.beams, points.positions)
        box[0, 2] = max(box[0, 2], state.z_bottom)  # the hierarchy reaches down to there (the points do too)
        box[1, 2] = max(box[1, 2], box[0, 2])
        rows = np.sort(state.cull((), boxes=box[None]).rows)
        if backend == "gpu":
            from . import gpu_backend

            vectors, density = gpu_backend.shared("gather").light_sums(state, points.positions, rows, index,
                                                                       medium=medium)
            with np.errstate(over="ignore", invalid="ignore"):  # float32 overflow: bake_frame checks
                values = resolve_irradiance(state.beams, vectors, density, points.normals, mode)
        else:
            values = irradiance_at_points(state.beams.subset(rows), points.positions, points.normals, mode,
                                          prefiltered=True, blocked_below=_blocked_below(state, rows, index),
                                          medium=medium)
    return values


def _blocked_below(state, rows, index):
    """(len(rows), 3) heights below which beam ``rows``' corners are blocked on receiver ``index``
    (the state's underwater shadows), or None where the state has none."""
    return None if state.reach is None else state.reach.corner_heights(rows, index)


def _draw_uv_exact(state, index, resolution, backend, medium=None):
    receiver = state.receivers[index]
    started = time.perf_counter()
    if backend == "gpu":  # the footprint splat, absorbing per channel through the medium
        from .gpu_backend.footprints_gpu import integrate_texels_gpu

        result = integrate_texels_gpu(state.beams, receiver.uv, receiver.positions, receiver.normals,
                                      resolution, resolution, state=state, receiver=index, medium=medium)
    else:
        rows = np.sort(state.cull((), boxes=state.receiver_boxes[index:index + 1]).rows)
        beams = state.beams if len(rows) == len(state.beams) else state.beams.subset(rows)  # all: no copy
        arrays = (beams, receiver.uv, receiver.positions, receiver.normals, resolution, resolution)
        blocked = _blocked_below(state, rows, index)
        result = (integrate_texels(*arrays, blocked_below=blocked) if medium is None
                  else integrate_texels_absorbed(*arrays, medium, blocked_below=blocked))
    irradiance = result.irradiance if result.irradiance.ndim == 2 else result.irradiance[:, None]  # (N, 3): absorbed
    image = irradiance * np.asarray(state.beams.colour, dtype=np.float64)[None, :]
    texels = int(np.count_nonzero(result.patch_area))
    return UVImage(image.reshape(resolution, resolution, 3), texels,
                   {"raster": 0.0, "irradiance": time.perf_counter() - started}, dict(getattr(result, "stats", {})))


def draw_view(state, view, mode="vector", shaded=False, ambient=0.0, culling="hierarchical", **options):
    """Render ``state`` seen through ``view`` (``gpu_backend.screen.View``) with the shared
    ``ScreenRenderer``; options as ``ScreenRenderer.render``: the transmitted light and, where the
    state has it (``state.reflected``), the reflected light added, each culled by its own hierarchy
    to the view's frustum. Needs the GPU."""
    from . import gpu_backend

    return gpu_backend.shared("screen").render(state, view, mode, shaded, ambient, culling, **options)


def view_irradiance(state, positions, normals, receiver_ids, mode="vector", reflected=True):
    """(N, 3) RGB irradiance, W/m², at points of a camera view on the CPU (float64): ``positions`` and
    unit ``normals`` (N, 3) in water space, on receivers ``receiver_ids`` (N,) (their index in
    ``state.receivers``; what the screen pass's G-buffer holds). Transmitted light plus, where the
    state has it and ``reflected``, the reflected light (the points mirrored into its state), each
    through its state's hierarchy and shadows along the light's path (``draw_uv``'s point kernel,
    clear water). The CPU counterpart of ``draw_view``'s irradiance."""
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    normals = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    ids = np.asarray(receiver_ids, dtype=np.int64).reshape(-1)
    values = np.zeros((len(positions), 3))
    states = [(state, positions, normals)]
    if reflected and state.reflected is not None:
        states.append((state.reflected, mirror_points(positions), mirror_vectors(normals)))
    for light_state, p, n in states:
        for index in np.unique(ids):
            pick = np.flatnonzero(ids == index)
            values[pick] += _irradiance(light_state, int(index), TexelSamples(pick, p[pick], n[pick]), mode, "cpu")
    return values

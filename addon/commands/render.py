"""The ``render`` command: caustics seen from a camera, through the GPU screen passes.

The viewport preview draws with the same ``pipeline.draw_view``, so the two cannot drift apart.
"""

import time

import numpy as np

from ..blender.settings import PASSES, RenderSettings, check_render, render_size
from ..core.errors import CausticInputError
from ..core.io.image_io import write_exr
from ..core.planning.diagnosis import check_float32_range, fits_float32
from ..core.planning.plan import choose_mode
from ..gpu_backend import GPUUnavailable, require_gpu
from ..gpu_backend.screen import View
from ..pipeline import draw_view, frame_restored, prepare_frame, setup

__all__ = ("PASSES", "RenderSettings", "camera_view", "render", "shadow_report", "water_space_view")


CAMERA_TYPES = ("PERSP", "ORTHO")  # panoramic cameras are not modelled by the screen passes


def check_camera(camera):
    """Raise ``CausticInputError`` for a camera the renderer does not model: panoramic, clip range
    empty, or a transform that is not finite or has a zero scale (Blender ignores a camera's
    scale otherwise, and so does ``camera_view``)."""
    data = camera.data
    if data.type not in CAMERA_TYPES:
        raise CausticInputError(f"{data.type.lower()} cameras are not supported; use a perspective or "
                                "orthographic camera", camera.name)
    if not 0.0 < data.clip_start < data.clip_end:
        raise CausticInputError(f"its clip range {data.clip_start:g}–{data.clip_end:g} m is empty", camera.name)
    world = np.array(camera.matrix_world, dtype=np.float64)
    if not np.all(np.isfinite(world)):
        raise CausticInputError("NaN or infinite values in the camera's transform", camera.name)
    axes = np.linalg.norm(world[:3, :3], axis=0)
    if axes.min() <= 1e-9 * max(axes.max(), 1e-300) or abs(np.linalg.det(world[:3, :3] / axes)) < 1e-6:
        raise CausticInputError("its transform is singular (a scale of 0, or axes that coincide): "
                                "give it a non-zero scale", camera.name)


def camera_view(camera, depsgraph, width, height):
    """``View`` in world space (world → clip, camera position) of ``camera`` at that size; the
    camera's scale is ignored, as Blender's renderers do (its axes are normalised)."""
    check_camera(camera)
    projection = np.array(camera.calc_matrix_camera(depsgraph, x=width, y=height), dtype=np.float64)
    world = np.array(camera.matrix_world, dtype=np.float64)
    world[:3, :3] /= np.linalg.norm(world[:3, :3], axis=0)
    if not np.all(np.isfinite(projection)):
        raise CausticInputError("its projection is not finite (check its lens, sensor and clip range)", camera.name)
    return View(projection @ np.linalg.inv(world), world[:3, 3], width, height)


def water_space_view(space, view):
    """A world-space ``View`` folded into water space (float64, before any cast to float32)."""
    local_to_world = np.eye(4)
    local_to_world[:3, :3] = space.rotation.T
    local_to_world[:3, 3] = space.origin
    return View(view.view_proj @ local_to_world, space.points_to_local(view.eye), view.width, view.height)


def render(context, settings, log=print):
    """Render one frame; returns the ``ViewResult`` and writes ``settings.out`` (EXR)."""
    check_render(settings)
    try:
        renderer = require_gpu()
    except GPUUnavailable as error:
        raise CausticInputError(f"render needs the GPU: {error}") from None
    scene = context.scene
    camera = scene.objects.get(settings.camera)
    if camera is None:
        raise CausticInputError("no camera of that name in the scene", settings.camera)
    if camera.type != "CAMERA":
        raise CausticInputError(f"not a camera but a {camera.type.lower()}", settings.camera)
    check_camera(camera)
    width, height = render_size(settings, scene)
    scene_setup = setup(scene, settings, views=True)
    with frame_restored(scene):
        state = prepare_frame(context, scene_setup, settings.frame)
        depsgraph = context.evaluated_depsgraph_get()
        view = camera_view(camera.evaluated_get(depsgraph), depsgraph, width, height)
    for warning in state.warnings:
        log(f"warning: {warning}")
    mode, why = choose_mode(settings.mode, state.beams, state.receivers, "points", frozenset(settings.force))
    plan = {"mode": f"{mode}: {why}", **state.passes}
    reflected_mode = mode
    if state.reflected is not None:  # its own beams' slopes and its (mirrored) receivers' normals decide its mode
        reflected_mode, why = choose_mode(settings.mode, state.reflected.beams, state.reflected.receivers, "points",
                                          frozenset(settings.force))
        plan["reflected mode"] = f"{reflected_mode}: {why}"
    if settings.explain:
        for stage, what in plan.items():
            log(f"plan: {stage}: {what}")
    view = water_space_view(state.scene.space, view)
    medium = scene_setup.medium
    result = draw_view(state, view, mode, settings.render_pass == "shaded", settings.ambient,
                       settings.culling, timed=True, keep_gbuffer=not medium.clear, reflected_mode=reflected_mode)
    if not medium.clear or settings.render_pass == "shafts":
        _through_medium(state, view, settings, mode, result, medium)
    if not fits_float32(result.image):
        _refuse_overflow(state, view, settings, result, mode)
    write_exr(settings.out, result.image)
    stages = ", ".join(f"{name} {seconds * 1000:.0f} ms" for name, seconds in result.timing.items())
    reflected = "" if result.reflected is None else (f", {result.reflected.drawn} of {len(state.reflected.beams)} "
                                                     "reflected beams")
    modes = mode if reflected_mode == mode or result.reflected is None else f"{mode}, reflected {reflected_mode}"
    log(f"rendered {settings.camera} frame {settings.frame} ({width}×{height}, {result.drawn} of {len(state.beams)} "
        f"beams{reflected} drawn after {settings.culling} culling, {settings.render_pass}, {modes}) "
        f"on {renderer}: {stages}")
    log(shadow_report(state.passes))
    return result


def _through_medium(state, view, settings, mode, result, medium):
    """The render through the water's ``medium`` (``core.medium``), in place: the caustics absorbed
    along the beams (the screen pass has no medium yet: E again by the GPU gather at the G-buffer's
    points, per receiver for the underwater shadows), for the shaded pass the receivers' radiance
    dimmed along the view ray and the light shafts added (W·m⁻²·sr⁻¹), for the ``shafts`` pass the
    shafts alone."""
    from .. import gpu_backend
    from ..core.receivers.cpu_irradiance import resolve_irradiance
    from ..core.water.medium import FAR, view_transmittance
    from ..gpu_backend import resources
    from ..gpu_backend.shafts import ShaftPass, view_rays

    width, height = view.width, view.height
    surface_z = float(np.mean(state.scene.water.vertices[:, 2]))  # the water's mean plane, water space
    gbuffer = gpu_backend.shared("screen").gbuffer.targets(width, height)[0]
    started = time.perf_counter()
    shafts = ShaftPass().render(state, view, medium, surface_z, settings.culling) if medium.scatters else None
    result.timing["shafts"] = time.perf_counter() - started
    if settings.render_pass == "shafts":
        result.image = np.zeros((height, width, 3), np.float32) if shafts is None else shafts.image
        return
    if medium.clear:
        return
    # the reflected light never enters the water: its pass (irradiance, or albedo·E/π when shaded) as drawn
    reflected = 0.0
    if result.reflected is not None and result.reflected.texture is not None:
        reflected = resources.read_texture(result.reflected.texture, height, width)[:, :, :3].astype(np.float64)
    covered = result.covered
    albedo = resources.read_texture(gbuffer[2], height, width)
    ids = np.rint(albedo[:, :, 3]).astype(np.int64)  # the pixel's receiver (underwater shadows)
    irradiance = np.zeros((height, width, 3))
    vectors, density = gpu_backend.shared("gather").light_sums(state, result.positions[covered], None, ids[covered],
                                                               medium=medium)
    with np.errstate(over="ignore", invalid="ignore"):  # float32 overflow: checked after, as the screen pass
        irradiance[covered] = resolve_irradiance(state.beams, vectors, density, result.normals[covered], mode)
    if settings.render_pass != "shaded":
        result.image = (irradiance + reflected).astype(np.float32)
        return
    radiance = np.where(covered[..., None], albedo[:, :, :3] * (settings.ambient + irradiance) / np.pi + reflected,
                        0.0)
    o, v = view_rays(view.view_proj, view.eye, width, height)
    s_max = np.where(covered.ravel(), np.sum((result.positions.reshape(-1, 3) - o) * v, axis=1), FAR)
    radiance *= view_transmittance(medium, o, v, s_max, surface_z).reshape(height, width, 3)
    result.image = (radiance + (0.0 if shafts is None else shafts.image)).astype(np.float32)


def _refuse_overflow(state, view, settings, result, mode):
    """Non-finite pixels: ``CausticInputError`` naming the light when the float64 CPU evaluation
    at those pixels' points exceeds float32 too (or the shaded K_a + E does), else a fault."""
    from ..core.light.reflection import mirror_points, mirror_vectors
    from ..core.receivers.cpu_irradiance import irradiance_at_points

    again = draw_view(state, view, mode, settings.render_pass == "shaded", settings.ambient,
                      settings.culling, keep_gbuffer=True)
    bad = result.covered & ~np.isfinite(result.image).all(axis=2)
    values = irradiance_at_points(state.beams, again.positions[bad], again.normals[bad], mode)
    if state.reflected is not None:  # the reflected light at the same points, mirrored into its state
        values = values + irradiance_at_points(state.reflected.beams, mirror_points(again.positions[bad]),
                                               mirror_vectors(again.normals[bad]), mode)
    check_float32_range(values + settings.ambient, getattr(state.scene, "light_name", ""),
                        float(state.scene.light.strength), f"seen by {settings.camera} at frame {settings.frame}")
    raise FloatingPointError(f"non-finite pixels in the render of frame {settings.frame}")


def shadow_report(passes):
    """One line saying which shadow passes of a frame state ran (``FrameState.passes``) and what
    they did: the light's visibility at the water vertices, hierarchical shadow culling (nodes
    tested, beams culled) and the underwater shadows (refracted reach), or why each was skipped."""
    def part(key, name, describe):
        value = passes.get(key)
        if value is None:
            return f"{name} off"
        return f"{name} {value}" if isinstance(value, str) else f"{name}: {describe(value)}"

    light = part("light_visibility", "light visibility",
                 lambda v: f"{v['rays']} rays, {v['shadowed']} water vertices shadowed")
    cull = part("shadow_cull", "shadow culling",
                lambda v: f"S_min {v['s_min']:g}, {v['nodes_tested']} nodes tested, {v['beams_culled']} beams culled"
                          f" ({v['leaves_culled']} leaves)")
    under = part("underwater_shadows", "underwater shadows",
                 lambda v: f"{v['rays']} rays ({v['vertices']} water vertices × {v['objects']} objects)")
    return f"shadows: {light}; {cull}; {under}"

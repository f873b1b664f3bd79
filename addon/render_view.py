"""The ``render`` command: caustics seen from a camera, through the GPU screen passes.

A viewport preview is to draw with the same ``gpu_backend.screen.render_view``, so the
two cannot drift apart.
"""

from dataclasses import dataclass

import numpy as np

from .core.beams import build_beams
from .core.errors import CausticInputError
from .core.image_io import write_exr
from .gpu_backend import GPUUnavailable, require_gpu
from .gpu_backend.screen import render_view
from .scene import read_scene, resolve_roles

PASSES = ("irradiance", "shaded")


@dataclass
class RenderSettings:
    """What to render: one frame of one camera into one EXR."""

    camera: str
    frame: int
    out: str
    width: int = None
    height: int = None
    render_pass: str = "irradiance"
    mode: str = "vector"
    ambient: float = 0.0  # K_a, W/m² of ambient irradiance (shaded pass)
    water: str = None
    receivers: list = None
    light: str = None
    ior: float = None
    culling: str = "hierarchical"  # or "flat" (--no-hierarchy), "none"


def view_matrices(camera, depsgraph, width, height):
    """(world → clip 4×4, camera position (3,)) in float64 for ``camera`` at that size."""
    projection = np.array(camera.calc_matrix_camera(depsgraph, x=width, y=height), dtype=np.float64)
    world = np.array(camera.matrix_world, dtype=np.float64)
    return projection @ np.linalg.inv(world), world[:3, 3]


def local_view(frame, view_proj, eye):
    """The view folded into the water frame: (local → clip, eye in local), float64."""
    local_to_world = np.eye(4)
    local_to_world[:3, :3] = frame.rotation.T
    local_to_world[:3, 3] = frame.origin
    return view_proj @ local_to_world, frame.points_to_local(eye)


def render(context, settings, log=print):
    """Render one frame; returns the ``ViewResult`` and writes ``settings.out`` (EXR)."""
    from .scene import scene_ior

    from .bake import check_frames, check_ior

    if settings.render_pass not in PASSES:
        raise CausticInputError(f"pass must be one of {', '.join(PASSES)}, got {settings.render_pass!r}")
    if not (np.isfinite(settings.ambient) and settings.ambient >= 0.0):
        raise CausticInputError(f"ambient irradiance K_a must be a finite number ≥ 0 W/m², got {settings.ambient}")
    check_frames(settings.frame, settings.frame)
    check_ior(settings.ior)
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
    percent = scene.render.resolution_percentage / 100
    width = int(scene.render.resolution_x * percent) if settings.width is None else settings.width
    height = int(scene.render.resolution_y * percent) if settings.height is None else settings.height
    if not (1 <= width <= 16384 and 1 <= height <= 16384):
        raise CausticInputError(f"image size must be 1–16384 pixels a side, got {width}×{height}")
    roles = resolve_roles(scene, settings.water, settings.receivers, settings.light)
    original_frame = scene.frame_current
    try:
        scene.frame_set(settings.frame)
        depsgraph = context.evaluated_depsgraph_get()
        data = read_scene(depsgraph, roles, settings.ior if settings.ior is not None else scene_ior(scene))
        view_proj, eye = view_matrices(camera.evaluated_get(depsgraph), depsgraph, width, height)
    finally:
        scene.frame_set(original_frame)
    for warning in data.warnings:
        log(f"warning: {warning}")
    beams = build_beams(data.water.vertices, data.water.triangles, data.water.normals, data.light, data.ior)
    view_proj, eye = local_view(data.frame, view_proj, eye)
    result = render_view(beams, data.receivers, view_proj, eye, width, height, settings.mode,
                         settings.render_pass == "shaded", settings.ambient, timed=True, culling=settings.culling)
    if not np.all(np.isfinite(result.image)):  # a bug, never bad input
        raise FloatingPointError(f"non-finite pixels in the render of frame {settings.frame}")
    write_exr(settings.out, result.image)
    stages = ", ".join(f"{name} {seconds * 1000:.0f} ms" for name, seconds in result.timing.items())
    log(f"rendered {settings.camera} frame {settings.frame} ({width}×{height}, {result.drawn} of {len(beams)} "
        f"beams drawn after {settings.culling} culling, {settings.render_pass}, {settings.mode}) on {renderer}: {stages}")
    return result

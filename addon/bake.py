"""Bake caustic irradiance into each receiver's UV space, one EXR per frame.

Output layout (the ``bake`` command's contract):
    DIR/<receiver>/<frame:04d>.exr   float32 linear RGB irradiance, W/m²
    DIR/<receiver>/<frame:04d>.png   8-bit preview (Reinhard-mapped, sRGB)
    DIR/bake.json                    scene, settings, per-frame seconds, beams, warnings
Each file is written to a temporary name and renamed, and bake.json is rewritten
after every frame, so a failed frame never spoils the frames already written (bake.json
then records the failure). Input that fails before any frame is done writes nothing.
"""

import json
import os
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from .core.beams import build_beams
from .core.cpu_irradiance import MODES, irradiance_at_points
from .core.errors import CausticInputError
from .core.image_io import write_exr, write_png, write_text_atomic
from .core.uv_raster import average_subsamples, rasterize_uv
from .gpu_backend import gpu_status
from .gpu_backend.gather import irradiance_at_points_gpu
from .gpu_backend.uv_gbuffer import texel_samples_gpu
from .scene import blend_filepath, read_scene, resolve_roles, scene_ior

FRAME_LIMIT = 1_048_574  # Blender's MAXFRAME
BACKENDS = ("cpu", "gpu")


@dataclass
class BakeSettings:
    """What to bake. ``None`` roles fall back to object settings and auto-detection."""

    frames: tuple
    out_dir: str
    water: str = None
    receivers: list = None
    light: str = None
    resolution: int = 512
    backend: str = "gpu"
    mode: str = "vector"
    ior: float = None
    previews: bool = True
    samples: int = 1  # N: each texel is the mean of N×N sample points (1: its centre)


@dataclass
class BakeReport:
    """What a bake did; written as bake.json."""

    scene: str
    settings: dict
    backend: str
    water: str = ""
    light: str = ""
    receivers: list = field(default_factory=list)
    frames: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    failed: dict = None
    gpu: str = ""


def check_frames(first, last):
    """Raise ``CausticInputError`` unless first ≤ last, both within Blender's frame range."""
    if first > last:
        raise CausticInputError(f"frame range {first}-{last} is empty: the first frame is after the last")
    if min(first, last) < -FRAME_LIMIT or max(first, last) > FRAME_LIMIT:
        raise CausticInputError(f"frames {first}-{last} are out of Blender's range ±{FRAME_LIMIT}")


def check_ior(ior):
    """Raise ``CausticInputError`` unless ``ior`` (``None``: the scene's) is a finite number ≥ 1."""
    if ior is not None and not (np.isfinite(ior) and ior >= 1.0):
        raise CausticInputError(f"water IOR must be a finite number ≥ 1, got {ior}")


def check_settings(settings):
    """Raise ``CausticInputError`` for settings that cannot work, before any frame runs."""
    check_frames(*settings.frames)
    check_ior(settings.ior)
    if not 1 <= settings.resolution <= 16384:
        raise CausticInputError(f"resolution must be 1–16384 pixels, got {settings.resolution}")
    if not 1 <= settings.samples <= 16 or settings.resolution * settings.samples > 16384:
        raise CausticInputError(f"samples must be 1–16 per side with resolution × samples ≤ 16384, "
                                f"got {settings.samples} at {settings.resolution}")
    if settings.mode not in MODES:
        raise CausticInputError(f"mode must be one of {', '.join(MODES)}, got {settings.mode!r}")
    if settings.backend not in BACKENDS:
        raise CausticInputError(f"backend must be one of {', '.join(BACKENDS)}, got {settings.backend!r}")
    _check_writable(settings.out_dir)


def _check_writable(folder):
    try:
        os.makedirs(folder, exist_ok=True)
        probe = os.path.join(folder, f".write-test-{os.getpid()}")
        with open(probe, "wb"):
            pass
        os.unlink(probe)
    except OSError as error:
        raise CausticInputError(f"output folder '{folder}' is not writable: {error.strerror or error}") from None


def bake(context, settings, log=print):
    """Bake ``settings.frames`` of ``context.scene``; returns the ``BakeReport``.

    Raises ``CausticInputError`` for bad input (nothing written for that frame).
    The scene's current frame is restored afterwards.
    """
    check_settings(settings)
    scene = context.scene
    roles = resolve_roles(scene, settings.water, settings.receivers, settings.light)
    folders = {}
    for obj in roles.receivers:
        other = folders.setdefault(_safe_name(obj.name).lower(), obj.name)
        if other != obj.name:
            raise CausticInputError(f"its output folder would be the same as {other}'s; rename one", obj.name)
    ior = settings.ior if settings.ior is not None else scene_ior(scene)
    backend = settings.backend
    report = BakeReport(scene=blend_filepath(), settings=asdict(settings), backend=backend,
                        water=roles.water.name, light=roles.light.name,
                        receivers=[o.name for o in roles.receivers], warnings=list(roles.warnings))
    if backend == "gpu":
        ok, detail = gpu_status()
        if ok:
            report.gpu = detail
        else:
            report.warnings.append(f"the GPU backend is unavailable ({detail}); baked on the CPU")
            report.backend = "cpu"
    for warning in report.warnings:
        log(f"warning: {warning}")

    original_frame = scene.frame_current
    try:
        first, last = settings.frames
        for index, frame in enumerate(range(first, last + 1)):
            started = time.perf_counter()
            scene.frame_set(frame)
            try:
                data = read_scene(context.evaluated_depsgraph_get(), roles, ior)
                record = bake_frame(data, frame, settings, report.backend)
            except (CausticInputError, OSError, FloatingPointError, RuntimeError) as error:
                report.failed = {"frame": frame, "error": str(error)}
                if report.frames:  # keep the record beside the frames already written
                    _write_report(settings, report)
                if isinstance(error, CausticInputError):
                    raise CausticInputError(f"frame {frame}: {error}") from None
                raise
            record["seconds"] = round(time.perf_counter() - started, 4)
            for warning in data.warnings[len(roles.warnings):]:
                log(f"warning: frame {frame}: {warning}")
                report.warnings.append(f"frame {frame}: {warning}")
            report.frames.append(record)
            _write_report(settings, report)
            log(f"frame {frame} ({index + 1}/{last - first + 1}): {record['beams']} beams, "
                f"{record['seconds']:.2f} s")
    finally:
        scene.frame_set(original_frame)
    return report


def _write_report(settings, report):
    write_text_atomic(os.path.join(settings.out_dir, "bake.json"), json.dumps(asdict(report), indent=2))


def bake_frame(data, frame, settings, backend="cpu"):
    """Evaluate one frame's caustics on every receiver (``backend`` cpu or gpu) and
    write its images.

    Returns the frame's record for bake.json, with ``timing``: seconds spent building
    beams, rasterising UVs, evaluating irradiance and writing files.
    """
    timing = dict.fromkeys(("beams", "raster", "irradiance", "write"), 0.0)
    clock = time.perf_counter()

    def lap(part):
        nonlocal clock
        now = time.perf_counter()
        timing[part] += now - clock
        clock = now

    water = data.water
    beams = build_beams(water.vertices, water.triangles, water.normals, data.light, data.ior)
    reference = flat_reference_irradiance(beams)
    lap("beams")
    size, sub = settings.resolution, settings.samples
    outputs = {}
    for receiver in data.receivers:
        if backend == "gpu":
            samples = texel_samples_gpu(receiver, size * sub, size * sub)
        else:
            samples = rasterize_uv(receiver.uv, receiver.positions, receiver.normals, size * sub, size * sub)
        lap("raster")
        evaluate = irradiance_at_points_gpu if backend == "gpu" else irradiance_at_points
        irradiance = evaluate(beams, samples.positions, samples.normals, settings.mode)
        image = average_subsamples(samples.texel, irradiance, size, sub)
        if not np.all(np.isfinite(image)):  # a bug, never bad input: refuse to write it
            raise FloatingPointError(f"{receiver.name}: non-finite irradiance at frame {frame}")
        image = image.reshape(size, size, 3)
        lap("irradiance")
        folder = os.path.join(settings.out_dir, _safe_name(receiver.name))
        os.makedirs(folder, exist_ok=True)
        path = os.path.join(folder, f"{frame:04d}.exr")
        write_exr(path, image)
        if settings.previews:
            write_png(os.path.join(folder, f"{frame:04d}.png"), preview_rgb8(image, reference))
        lap("write")
        outputs[receiver.name] = {"exr": path, "samples": int(len(samples.texel)),
                                  "max_irradiance": float(image.max(initial=0.0))}
    return {"frame": frame, "beams": len(beams), "flux_w_rgb": [float(f) for f in beams.total_flux],
            "receivers": outputs, "timing": {k: round(v, 4) for k, v in timing.items()}}


def flat_reference_irradiance(beams):
    """Mean horizontal flux density entering the water in the light's brightest channel,
    W/m² (flat water's floor value)."""
    if not len(beams):
        return 0.0
    return float(beams.power.sum() * np.max(beams.colour) / max(beams.surface_area().sum(), 1e-30))


def preview_rgb8(image, reference):
    """Tone-map irradiance for a preview: x/(1+x) of E/reference (flat water → 0.5), sRGB."""
    x = image / reference if reference > 0.0 else np.zeros_like(image)
    linear = x / (1.0 + x)
    srgb = np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * np.power(linear, 1 / 2.4) - 0.055)
    return np.clip(np.round(srgb * 255.0), 0, 255).astype(np.uint8)


def _safe_name(name):
    """A receiver name usable as a folder name (path separators replaced)."""
    return "".join("_" if c in '/\\:*?"<>|' else c for c in name).strip() or "receiver"

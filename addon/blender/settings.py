"""What each command is asked to do, checked in one place before any frame runs.

``SceneSettings`` holds what every command shares (which objects play which part, the
water's IOR, the accumulation mode); ``BakeSettings`` and ``RenderSettings`` add their own.
``check_bake`` / ``check_render`` raise ``CausticInputError`` with a one-line message for
anything that cannot work; the operators build settings from the scene's properties with
``bake_settings_from_scene``.
"""

import os
import unicodedata

import numpy as np

from ..core.errors import CausticInputError
from ..core.frame_spec import FRAME_LIMIT, check_frames, frame_spec, is_frame_spec, parse_frame_spec
from .settings_schema import (
    BACKENDS,
    CULLING,
    INTEGRATIONS,
    MAX_AMBIENT,
    MAX_REFINE,
    MAX_SAMPLES,
    MAX_TEXTURE_SIZE,
    MAX_WORKERS,
    NORMALS,
    PASSES,
    check_fields,
    settings_class,
)

__all__ = ("BACKENDS", "CULLING", "FRAME_LIMIT", "INTEGRATIONS", "MAX_AMBIENT", "MAX_REFINE", "MAX_SAMPLES",
           "MAX_TEXTURE_SIZE", "MAX_WORKERS", "NORMALS", "PASSES", "BakeSettings", "RenderSettings",
           "SceneSettings", "check_bake", "check_frames", "check_render", "frame_spec", "is_frame_spec",
           "parse_frame_spec")

BAND_SAMPLES = 1 << 20  # UV sample points evaluated at once (``pipeline.draw_uv`` works in bands of rows)
# Memory a UV bake needs: bytes per texel of the finished image (float64 RGB, its preview) and
# bytes per sample point of one band (raster, candidate pairs, sums; measured in tests).
IMAGE_BYTES_PER_TEXEL = 24 + 3
BAND_BYTES_PER_SAMPLE = 1200
RENDER_BYTES_PER_PIXEL = 160  # the screen passes' float targets and their readback
REPORT_FILE = "bake.json"
# Names a receiver's folder may not take: the report, and names Windows keeps for devices.
RESERVED_FOLDERS = {REPORT_FILE, "con", "prn", "aux", "nul", *(f"{p}{n}" for p in ("com", "lpt") for n in range(10))}
_UNSAFE = set('/\\:*?"<>|')

SceneSettings = settings_class(
    "SceneSettings", "scene",
    """Roles (``None``: Caustic Roles, then auto-detection), optics and the frame build's options
    shared by every command (the rows of ``settings_schema.FIELDS`` every command takes).""")
BakeSettings = settings_class(
    "BakeSettings", "bake",
    """What to bake: ``frames`` (the frame numbers, in order), into ``out_dir``; the rows of
    ``settings_schema.FIELDS`` that ``bake`` takes.""")
RenderSettings = settings_class(
    "RenderSettings", "render", """What to render: one frame of one camera into one EXR.""")


def check_scene_settings(settings):
    """Raise ``CausticInputError`` for any row of ``settings`` outside its limits or choices."""
    check_fields(settings)


def check_bake(settings):
    """Raise ``CausticInputError`` for bake settings that cannot work, before any frame runs."""
    check_fields(settings, skip=("samples", "frames"))
    if not settings.frames:
        raise CausticInputError("no frames to bake")
    check_frames(min(settings.frames), max(settings.frames))
    if not 1 <= settings.samples <= MAX_SAMPLES or settings.resolution * settings.samples > MAX_TEXTURE_SIZE:
        raise CausticInputError(f"samples must be 1–{MAX_SAMPLES} per side with resolution × samples ≤ "
                                f"{MAX_TEXTURE_SIZE}, got {settings.samples} at {settings.resolution}")
    if not str(settings.out_dir).strip():
        raise CausticInputError("the output folder is empty: name one")
    workers = f" in each of {settings.workers} workers" if settings.workers > 1 else ""
    check_memory(bake_memory(settings.resolution, settings.samples, settings.previews) * settings.workers,
                 f"a receiver's bake at --resolution {settings.resolution}{workers}",
                 "lower --resolution" + (" or --workers" if workers else ""))
    check_writable(settings.out_dir)


def check_render(settings):
    """Raise ``CausticInputError`` for render settings that cannot work (the size is checked
    by ``render_size`` once the scene is known); creates the output file's folder."""
    check_fields(settings)
    check_frames(settings.frame, settings.frame)
    out = str(settings.out)
    if not out.strip():
        raise CausticInputError("the output file is empty: name one ending in .exr")
    if os.path.splitext(out)[1].lower() != ".exr":
        raise CausticInputError(f"render writes OpenEXR: the output file must end in .exr, got '{out}'")
    if os.path.isdir(out):
        raise CausticInputError(f"the output file '{out}' is a folder")
    check_writable(os.path.dirname(os.path.abspath(out)))


def render_size(settings, scene):
    """(width, height) in pixels: the settings' or the scene's render resolution, checked."""
    percent = scene.render.resolution_percentage / 100
    width = int(scene.render.resolution_x * percent) if settings.width is None else settings.width
    height = int(scene.render.resolution_y * percent) if settings.height is None else settings.height
    if not (1 <= width <= MAX_TEXTURE_SIZE and 1 <= height <= MAX_TEXTURE_SIZE):
        raise CausticInputError(f"image size must be 1–{MAX_TEXTURE_SIZE} pixels a side, got {width}×{height}")
    check_memory(width * height * RENDER_BYTES_PER_PIXEL, f"a {width}×{height} render", "lower --width/--height")
    return width, height


def bake_memory(resolution, samples, previews=True):
    """Bytes one receiver's bake needs at its peak: the image and one band of sample points."""
    fine = resolution * samples
    band = max(fine * samples, min(BAND_SAMPLES, fine * fine))  # at least one row of texels
    return resolution * resolution * (IMAGE_BYTES_PER_TEXEL if previews else 24) + band * BAND_BYTES_PER_SAMPLE


def available_memory():
    """Bytes of memory the machine can give now (Linux MemAvailable, else free pages), or None."""
    try:
        with open("/proc/meminfo", encoding="ascii") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, AttributeError):
        return None


def check_memory(needed, what, remedy):
    """Raise ``CausticInputError`` when ``needed`` bytes exceed the memory available now."""
    available = available_memory()
    if available is not None and needed > available:
        raise CausticInputError(f"{what} needs about {needed / 2 ** 30:.1f} GiB of memory and "
                                f"{available / 2 ** 30:.1f} GiB are available: {remedy}")


def folder_name(name):
    """A receiver's folder name under the output folder: characters that are not allowed in a
    file name (separators, reserved, control) become '_', as do leading and trailing dots and
    spaces (so never '.', '..' nor a hidden name), and it is at most 200 bytes."""
    text = "".join("_" if c in _UNSAFE or not c.isprintable() else c for c in name)
    core = text.strip(". ")
    lead = len(text) - len(text.lstrip(". "))
    text = "_" * lead + core + "_" * (len(text) - lead - len(core)) if core else "_" * max(len(text), 1)
    while len(text.encode("utf-8")) > 200:
        text = text[:-1]
    return text


def receiver_folders(names, out_dir=None):
    """{receiver name: folder name} for the bake's receivers, checked before any frame runs:
    two receivers whose folders would be the same (case and Unicode form ignored), a folder
    that would take a reserved name (``bake.json``, device names), and, with ``out_dir``, a
    folder that exists as something else than a folder there, raise ``CausticInputError``."""
    folders, seen = {}, {}
    for name in names:
        folder = folder_name(name)
        key = unicodedata.normalize("NFC", folder).casefold()
        if key in RESERVED_FOLDERS or key.split(".")[0] in RESERVED_FOLDERS - {REPORT_FILE}:
            raise CausticInputError(f"its output folder would be '{folder}', a name reserved for "
                                    f"{'the bake report' if key == REPORT_FILE else 'devices on Windows'}; "
                                    "rename the receiver", name)
        other = seen.setdefault(key, name)
        if other != name:
            raise CausticInputError(f"its output folder would be the same as {other}'s; rename one", name)
        folders[name] = folder
        if out_dir is not None:
            path = os.path.join(out_dir, folder)
            if os.path.lexists(path) and (os.path.islink(path) or not os.path.isdir(path)):
                raise CausticInputError(f"its output folder '{path}' exists and is not a folder", name)
    return folders


def check_writable(folder):
    """Create ``folder`` if needed and prove a file can be written there."""
    try:
        os.makedirs(folder, exist_ok=True)
        probe = os.path.join(folder, f".write-test-{os.getpid()}")
        with open(probe, "wb"):
            pass
        os.unlink(probe)
    except OSError as error:
        raise CausticInputError(f"output folder '{folder}' is not writable: {error.strerror or error}") from None


def panel_values(props, command="scene"):
    """{name: value} of ``command``'s rows that the Caustics panel (``scene.caustic_volumes``) sets
    (rows whose panel entry says ``passed: False`` are read where they apply, e.g. the IOR setting
    by ``pipeline.setup`` when the water's material has none)."""
    from .settings_schema import fields_of

    values = {}
    for row in fields_of(command):
        if row.panel is not None and row.panel.get("passed", True):
            value = getattr(props, row.name)
            values[row.name] = _shortest_float32(value) if row.kind == "float" else value
    return values


def _shortest_float32(value):
    """A panel's float (Blender stores float32) as the shortest decimal that is that float32, so
    0.8 set in the panel is the 0.8 of ``--shadow-tolerance 0.8`` (same fingerprint, same pixels)."""
    return float(str(np.float32(value)))


def scene_options_from_props(props):
    """The ``SceneSettings`` fields the Caustics panel sets (``scene.caustic_volumes``), as a dict."""
    return panel_values(props, "scene")


def scene_settings_from_scene(scene, **overrides):
    """``SceneSettings`` from the scene's Caustics panel (the viewport preview's)."""
    return SceneSettings(**{**scene_options_from_props(scene.caustic_volumes), **overrides})


def bake_settings_from_scene(scene, frames, out_dir):
    """``BakeSettings`` from the scene's Caustics panel (``scene.caustic_volumes``); ``frames``:
    the frame numbers."""
    return BakeSettings(frames=frames, out_dir=out_dir, scene=scene.name,
                        **panel_values(scene.caustic_volumes, "bake"))

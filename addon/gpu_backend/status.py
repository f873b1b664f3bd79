"""Whether Blender's ``gpu`` module can draw here, and which backend a bake uses."""

import functools


class GPUUnavailable(RuntimeError):
    """Blender's ``gpu`` module cannot draw here (e.g. Blender < 5.2 in background mode)."""


@functools.cache
def gpu_status():
    """``(True, renderer)`` when the gpu module can draw here, else ``(False, reason)``."""
    try:
        import bpy
        import gpu
    except ImportError as error:
        return False, f"no gpu module ({error})"
    try:
        if bpy.app.background and hasattr(gpu, "init"):
            gpu.init()
        gpu.types.GPUTexture((1, 1), format="RGBA32F")
        return True, gpu.platform.renderer_get()
    except (SystemError, RuntimeError) as error:
        return False, str(error)


SOFTWARE_RENDERERS = ("llvmpipe", "softpipe", "swrast", "software", "swiftshader", "lavapipe")


def choose_backend(requested):
    """(backend, note) for a requested ``auto``, ``gpu`` or ``cpu``: ``auto`` is the GPU where a
    hardware GPU can draw and the CPU elsewhere (a software rasteriser such as Mesa's llvmpipe
    runs the vectorised CPU kernels faster); ``gpu`` falls back to the CPU where nothing draws.
    note: why, for bake.json ('' when the request was taken as it is)."""
    if requested == "cpu":
        return "cpu", ""
    ok, detail = gpu_status()
    if not ok:
        return "cpu", f"the GPU backend is unavailable ({detail}); baked on the CPU"
    if requested == "auto" and any(name in detail.lower() for name in SOFTWARE_RENDERERS):
        return "cpu", f"auto: the only GPU is the software renderer {detail}, slower than the CPU kernels"
    return "gpu", "" if requested == "gpu" else f"auto: the GPU ({detail})"


def require_gpu():
    """Raise ``GPUUnavailable`` with the reason when the gpu module cannot draw."""
    ok, detail = gpu_status()
    if not ok:
        raise GPUUnavailable(f"Blender's gpu module is unavailable here: {detail} "
                             "(background mode needs Blender 5.2 or newer)")
    return detail

"""GPU backend on Blender's ``gpu`` module: G-buffer, beam volumes, UV gather, composite.

Nothing here creates GPU objects at import or register time; every pass builds its
shaders lazily on first use (``resources``). ``status``: whether the gpu module draws here;
``passes``: the shared pass objects.
"""

from . import passes
from .status import SOFTWARE_RENDERERS, GPUUnavailable, choose_backend, gpu_status, require_gpu

__all__ = ("SOFTWARE_RENDERERS", "GPUUnavailable", "choose_backend", "free", "gpu_status", "require_gpu", "shared")


def shared(kind):
    """The process-wide pass object of ``kind`` (``screen``: ``ScreenRenderer``, ``uv_gbuffer``:
    ``UVGBufferPass``, ``gather``: ``GatherPass``, ``footprints``: ``FootprintSplat``), created on
    first use; its render targets persist between calls until ``free``."""
    if kind == "screen":
        from .screen import ScreenRenderer as make
    elif kind == "uv_gbuffer":
        from .uv_gbuffer import UVGBufferPass as make
    elif kind == "gather":
        from .gather import GatherPass as make
    elif kind == "footprints":
        from .footprints_gpu import FootprintSplat as make
    else:
        raise KeyError(f"no GPU pass {kind!r}")
    return passes.shared(kind, make)


def free():
    """Free every GPU object the backend keeps (render targets, shaders, shared batches):
    on unregister and when another file is loaded. Safe to call when none were made."""
    from . import resources, shaders

    passes.free_passes()
    shaders.free()
    resources.free()

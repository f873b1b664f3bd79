"""The process-wide GPU pass objects (one per kind), kept between calls until ``free_passes``."""

_passes = {}


def shared(kind, make):
    """The pass object of ``kind``, made by ``make()`` on first use; its render targets persist
    between calls until ``free_passes``."""
    if kind not in _passes:
        _passes[kind] = make()
    return _passes[kind]


def free_passes():
    """Free every pass object (``free()`` where it has one) and forget them."""
    for item in _passes.values():
        if hasattr(item, "free"):
            item.free()
    _passes.clear()

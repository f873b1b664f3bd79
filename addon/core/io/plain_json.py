"""Values made plain for ``json.dumps``: numpy scalars as Python numbers, tuples as lists, keys as strings."""

import math

import numpy as np


def plain(value, finite=False):
    """``value`` (nested dicts, lists, tuples, numpy or Python scalars) with numpy scalars made Python
    numbers; ``finite``: non-finite floats become ``None`` (JSON has no inf or NaN)."""
    if isinstance(value, dict):
        return {str(k): plain(v, finite) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain(v, finite) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if finite and isinstance(value, float) and not math.isfinite(value):
        return None
    return value

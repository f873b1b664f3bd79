"""Triangle-mesh helpers on plain arrays: area vectors, smooth normals, checks."""

import numpy as np

from .errors import CausticInputError


def triangle_area_vectors(vertices, triangles):
    """Area vectors ½(p₁−p₀)×(p₂−p₀) of each triangle, (T, 3), m²; length = area."""
    p = vertices[triangles]
    return 0.5 * np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])


def vertex_normals(vertices, triangles):
    """Smooth vertex normals, corner-angle weighted as Blender computes them (V, 3).

    Vertices used by no triangle, or only by degenerate ones, get (0, 0, 1).
    """
    p = vertices[triangles]  # (T, 3, 3)
    face = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    face_len = np.linalg.norm(face, axis=1, keepdims=True)
    face = np.divide(face, face_len, out=np.zeros_like(face), where=face_len > 0)
    normals = np.zeros_like(vertices, dtype=np.float64)
    for corner in range(3):
        e1 = p[:, (corner + 1) % 3] - p[:, corner]
        e2 = p[:, (corner + 2) % 3] - p[:, corner]
        n1 = np.linalg.norm(e1, axis=1)
        n2 = np.linalg.norm(e2, axis=1)
        denom = n1 * n2
        cos = np.divide(np.sum(e1 * e2, axis=1), denom, out=np.ones_like(denom), where=denom > 0)
        angle = np.arccos(np.clip(cos, -1.0, 1.0))
        np.add.at(normals, triangles[:, corner], face * angle[:, None])
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    up = np.zeros_like(normals)
    up[:, 2] = 1.0
    return np.where(length > 0, normals / np.where(length > 0, length, 1.0), up)


def require_finite(name, what, array):
    """Raise ``CausticInputError`` naming ``name`` if ``array`` holds NaN or inf."""
    array = np.asarray(array)
    if array.size and not np.all(np.isfinite(array)):
        bad = int(np.count_nonzero(~np.isfinite(array)))
        raise CausticInputError(f"NaN or infinite values in {what} ({bad} of {array.size})", name)

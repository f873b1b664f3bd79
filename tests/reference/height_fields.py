"""Analytic water surfaces z = h(x, y) (metres) and a regular triangulation of them.

A :class:`WaveField` is a sum of sine waves with analytic gradient and normals, so a
photon tracer can use exact surface normals while a beam tracer under test consumes the
triangulated mesh from :func:`grid_mesh`.
"""

from __future__ import annotations

import numpy as np


class WaveField:
    """z(x, y) = z0 + Σ_k a_k · sin(kx_k·x + ky_k·y + φ_k).

    amplitudes a_k in m, wavenumbers kx_k, ky_k in rad/m, phases φ_k in rad, z0 in m.
    All methods broadcast over array-like x, y (m).
    """

    def __init__(self, amplitudes=(), kx=(), ky=(), phases=None, z0=0.0):
        self.amplitudes = np.atleast_1d(np.asarray(amplitudes, dtype=np.float64))
        n = self.amplitudes.size
        self.kx = np.broadcast_to(np.asarray(kx, dtype=np.float64), (n,)).copy()
        self.ky = np.broadcast_to(np.asarray(ky, dtype=np.float64), (n,)).copy()
        if phases is None:
            phases = np.zeros(n)
        self.phases = np.broadcast_to(np.asarray(phases, dtype=np.float64), (n,)).copy()
        self.z0 = float(z0)

    @classmethod
    def flat(cls, z0=0.0):
        """A flat water surface at height z0 (m)."""
        return cls([], [], [], [], z0=z0)

    def __repr__(self):
        return (f"WaveField(amplitudes={self.amplitudes.tolist()}, kx={self.kx.tolist()}, "
                f"ky={self.ky.tolist()}, phases={self.phases.tolist()}, z0={self.z0})")

    def _waves(self):
        return zip(self.amplitudes, self.kx, self.ky, self.phases)

    def height(self, x, y):
        """Surface height z (m) at (x, y) (m)."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        z = np.full(np.broadcast_shapes(x.shape, y.shape), self.z0)
        for a, kx, ky, phi in self._waves():
            z += a * np.sin(kx * x + ky * y + phi)
        return z

    def gradient(self, x, y):
        """Analytic slopes (dz/dx, dz/dy) (dimensionless) at (x, y) (m)."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        shape = np.broadcast_shapes(x.shape, y.shape)
        gx = np.zeros(shape)
        gy = np.zeros(shape)
        for a, kx, ky, phi in self._waves():
            c = a * np.cos(kx * x + ky * y + phi)
            gx += kx * c
            gy += ky * c
        return gx, gy

    def normal(self, x, y):
        """Unit upward normal (..., 3), ∝ (−dz/dx, −dz/dy, 1), at (x, y) (m)."""
        gx, gy = self.gradient(x, y)
        inv = 1.0 / np.sqrt(1.0 + gx * gx + gy * gy)
        return np.stack((-gx * inv, -gy * inv, inv), axis=-1)


def grid_mesh(field, extent, n):
    """Triangulate ``field`` on a regular n×n vertex grid over extent = (x0, x1, y0, y1) (m).

    Returns ``(vertices, triangles)``: vertices (n*n, 3) float64 (m), vertex index
    j*n + i for x_i, y_j (x varies fastest); triangles (2*(n-1)**2, 3) int64, each grid
    quad split along its (i, j)–(i+1, j+1) diagonal into two triangles that are
    counter-clockwise seen from above (their right-hand normals point to +z).
    """
    n = int(n)
    if n < 2:
        raise ValueError("grid_mesh needs n >= 2")
    x0, x1, y0, y1 = (float(e) for e in extent)
    xs = np.linspace(x0, x1, n)
    ys = np.linspace(y0, y1, n)
    gx, gy = np.meshgrid(xs, ys)  # shape (n, n), row j = y_j
    vertices = np.stack((gx, gy, field.height(gx, gy)), axis=-1).reshape(-1, 3)

    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1))
    v00 = (j * n + i).ravel()
    v10 = v00 + 1
    v01 = v00 + n
    v11 = v01 + 1
    first = np.stack((v00, v10, v11), axis=-1)
    second = np.stack((v00, v11, v01), axis=-1)
    triangles = np.stack((first, second), axis=1).reshape(-1, 3).astype(np.int64)
    return vertices, triangles

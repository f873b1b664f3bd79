"""A ray-marching reference for single-scattered light shafts under a water height field
(reference only: imports nothing from ``addon``).

Written from PHYSICS.md ("Water as a medium") on its own. Sunlight enters the analytic surface
``field`` as photons: stratified-jittered (x, y) over the extent, one per cell of area dA, at
(x, y, h(x, y)) with the analytic normal, refracted by this package's own Snell and Fresnel code
(``photon_tracer``), each carrying Φ_k = S·T·max(0, l·n)/n_z·dA (W) along a straight line
p_k + t·d_k. No mesh, no beams.

A view ray x(s) = o + s·v̂ from a camera under the water is marched with the midpoint rule
(step ds) up to s_max. At each march point x the photon lines crossing the horizontal plane
z = x.z (below their surface point) estimate the beam light there with an Epanechnikov kernel
of radius r in that plane, K(ρ) = 2/(πr²)·(1 − ρ²/r²): the horizontal flux density is
H = Σ Φ_k·K and each photon's share of the flux density normal to its direction is Φ_k·K/|d_z|.
The march sums

    L ≈ Σ_points ds · σ_s · Σ_k Φ_k·K(ρ_k)/|d_kz| · p(d_k·(−v̂)) · exp(−σ_t·(L_k + s)),

L_k = (z_k − z)/|d_kz| the photon's path in the water, p Henyey–Greenstein, per channel
(W·m⁻²·sr⁻¹ for a white sun of strength S). Its errors: the kernel's blur (radius r, across the
view ray), the photons' noise (∝ (photons per kernel)^(−1/2) per march point, averaged over the
march) and the midpoint rule's O(ds²).
"""

from __future__ import annotations

import math

import numpy as np

from .photon_tracer import fresnel_transmittance, snell_refract


def photons(field, extent, to_light, strength, ior, n_photons, seed=0):
    """Photon lines (start (N, 3) m, unit direction (N, 3), flux (N,) W) of a sun through ``field``."""
    x0, x1, y0, y1 = (float(e) for e in extent)
    nx = max(1, round(math.sqrt(n_photons * (x1 - x0) / (y1 - y0))))
    ny = max(1, round(n_photons / nx))
    cx, cy = (x1 - x0) / nx, (y1 - y0) / ny
    rng = np.random.default_rng(seed)
    jitter = rng.random((ny, nx, 2))
    px = (x0 + (np.arange(nx)[None, :] + jitter[..., 0]) * cx).ravel()
    py = (y0 + (np.arange(ny)[:, None] + jitter[..., 1]) * cy).ravel()
    pz = np.broadcast_to(field.height(px, py), px.shape).astype(np.float64)
    n = np.broadcast_to(field.normal(px, py), px.shape + (3,))
    light = np.asarray(to_light, dtype=np.float64)
    light = light / np.linalg.norm(light)
    d, cos_i, cos_t = snell_refract(np.broadcast_to(light, n.shape), n, ior)
    lit = cos_i > 0.0
    flux = np.where(lit, float(strength) * fresnel_transmittance(cos_i, cos_t, ior) * np.maximum(cos_i, 0.0)
                    / n[:, 2] * cx * cy, 0.0)
    keep = lit & (d[:, 2] < -1e-3)
    return np.column_stack([px, py, pz])[keep], d[keep], flux[keep]


def henyey_greenstein(cos_theta, g):
    """p(cos θ) = (1 − g²)/(4π(1 + g² − 2g cos θ)^{3/2}) (1/sr)."""
    denom = 1.0 + g * g - 2.0 * g * np.clip(cos_theta, -1.0, 1.0)
    return (1.0 - g * g) / (4.0 * math.pi * denom ** 1.5)


def march(lines, origins, directions, s_max, sigma_a, sigma_s, g, radius, step):
    """In-scattered radiance (R, 3) along view rays from a camera under the water (see the module
    docstring): ``lines`` from ``photons``; origins (R, 3) m, unit directions (R, 3), s_max (R,) m;
    σ_a, σ_s (3,) 1/m; g the anisotropy; radius r (m) of the kernel; step ds (m)."""
    start, dirs, flux = lines
    slope = dirs[:, :2] / dirs[:, 2:3]
    dz = -dirs[:, 2]
    sigma_s = np.asarray(sigma_s, dtype=np.float64)
    sigma_t = np.asarray(sigma_a, dtype=np.float64) + sigma_s
    out = np.zeros((len(origins), 3))
    for r, (o, v, end) in enumerate(zip(np.asarray(origins, float), np.asarray(directions, float), s_max)):
        count = max(1, math.ceil(float(end) / step))
        ds = end / count
        s = (np.arange(count) + 0.5) * ds
        x = o[None, :] + s[:, None] * v[None, :]
        # photons whose line passes near the ray's xy box between its lowest and highest point
        z_lo, z_hi = x[:, 2].min(), x[:, 2].max()
        at_lo = start[:, :2] + (z_lo - start[:, 2:3]) * slope
        at_hi = start[:, :2] + (z_hi - start[:, 2:3]) * slope
        box_lo, box_hi = x[:, :2].min(axis=0) - radius, x[:, :2].max(axis=0) + radius
        near = np.all((np.maximum(at_lo, at_hi) >= box_lo) & (np.minimum(at_lo, at_hi) <= box_hi), axis=1)
        p, sl, f, d, dzk = start[near], slope[near], flux[near], dirs[near], dz[near]
        phase = henyey_greenstein(-(d @ v), g)
        total = np.zeros(3)
        for c0 in range(0, count, 64):
            xs = x[c0:c0 + 64]
            at = p[None, :, :2] + (xs[:, None, 2:3] - p[None, :, 2:3]) * sl[None]  # (m, k, 2)
            rho2 = np.sum((at - xs[:, None, :2]) ** 2, axis=2)
            below = p[None, :, 2] >= xs[:, None, 2]
            kernel = np.where((rho2 < radius * radius) & below,
                              2.0 / (math.pi * radius * radius) * (1.0 - rho2 / (radius * radius)), 0.0)
            path = (p[None, :, 2] - xs[:, None, 2]) / dzk[None, :] + s[c0:c0 + 64, None]  # (m, k)
            weight = kernel * (f * phase / dzk)[None, :]
            for c in range(3):
                total[c] += np.sum(weight * np.exp(-sigma_t[c] * path))
        out[r] = total * sigma_s * ds
    return out

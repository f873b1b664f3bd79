"""A forward photon tracer for sunlight reflected by a water height field (reference only).

Written from ``PHYSICS.md`` ("Reflected beams") on its own: its own reflection law and Fresnel
reflectance, no mirror space, and nothing imported from the project's ``addon`` package (only the
reference height fields and the ``Plane`` receiver of ``reference.photon_tracer``).

Model (metres, watts):

* A sun with unit vector ``to_light`` l (l.z > 0) and strength S (W/m² on a plane facing it).
* Photons start at stratified-jittered (x, y) over the extent, one per cell of area dA, at the
  surface point (x, y, h(x, y)) with the analytic unit normal n. The light reaching the surface
  element over the cell is S·max(0, l·n)/n_z·dA (W); the photon carries the reflected part,
  S·R(θᵢ)·max(0, l·n)/n_z·dA, with R the unpolarised Fresnel reflectance
  ½(rₛ² + rₚ²) from air (η₁ = 1) onto water (η₂ = ior), cos θᵢ = l·n.
* It travels in air along r = −l + 2(l·n)n from the surface point (a straight line) and ends on the
  first receiver plane it meets at t > 0 inside the plane's rectangle, binned as front (r·N < 0)
  or back. Rays going down (r.z ≤ 0: back into the water) are counted in ``flux_into_water``; rays
  re-meeting the wavy surface, wave self-shadowing and any second bounce are ignored (the model's
  approximations too).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_EPS_DENOM = 1e-12  # |r·N| below this: the ray runs parallel to the plane, never hits it
_T_MIN = 1e-9  # m; hits closer than this to the start point are ignored


def fresnel_reflectance(cos_i, ior):
    """Unpolarised Fresnel reflectance ½(rₛ² + rₚ²) from air onto a medium of index ``ior``.

    cos_i: cosine of the incidence angle (clamped to [0, 1]). Grazing (cos_i = 0) gives 1.
    """
    c = np.clip(np.asarray(cos_i, dtype=np.float64), 0.0, 1.0)
    n2 = float(ior)
    sin_t = np.sqrt(1.0 - c * c) / n2  # Snell: sin θₜ = sin θᵢ / η₂
    cos_t = np.sqrt(1.0 - sin_t * sin_t)
    rs = (c - n2 * cos_t) / (c + n2 * cos_t)  # denominators ≥ n2·cos_t > 0 entering water
    rp = (n2 * c - cos_t) / (n2 * c + cos_t)
    return 0.5 * (rs * rs + rp * rp)


@dataclass
class ReflectedTrace:
    """What :func:`trace_reflected` found (white light), fluxes W, irradiances W/m².

    irradiance[k] / irradiance_back[k]: (nv, nu) front / back hits on plane k.
    flux_incident: Σ S·max(0, l·n)/n_z·dA, the light reaching the water.
    flux_reflected: Σ of the photons' reflected flux (all of them).
    flux_transmitted: flux_incident − flux_reflected, computed as Σ S·(1 − R)·… on its own.
    flux_into_water: reflected flux of photons going down (r.z ≤ 0); flux_escaped: reflected
    flux going up that met no plane; flux_front / flux_back: (K,) per plane.
    """

    irradiance: list
    irradiance_back: list
    flux_incident: float
    flux_reflected: float
    flux_transmitted: float
    flux_into_water: float
    flux_escaped: float
    flux_front: np.ndarray
    flux_back: np.ndarray
    n_photons: int


def trace_reflected(field, extent, to_light, strength, ior, planes, n_photons, seed=0, chunk=1 << 16):
    """Trace sun photons reflected by ``field`` (``height``, ``normal``) over ``extent`` =
    (x0, x1, y0, y1) (m) onto ``planes`` (``reference.photon_tracer.Plane``); ``n_photons`` is
    rounded to a near-square stratification grid (reported in the result)."""
    x0, x1, y0, y1 = (float(e) for e in extent)
    lx, ly = x1 - x0, y1 - y0
    light = np.asarray(to_light, dtype=np.float64).reshape(3)
    light = light / np.linalg.norm(light)
    if light[2] <= 0.0:
        raise ValueError("to_light must point upwards (z > 0)")
    planes = list(planes)
    nx = max(1, int(np.rint(np.sqrt(n_photons * lx / ly))))
    ny = max(1, int(np.rint(n_photons / nx)))
    cx, cy = lx / nx, ly / ny
    scale = float(strength) * cx * cy
    rng = np.random.default_rng(seed)
    front = [np.zeros(p.nu * p.nv) for p in planes]
    back = [np.zeros(p.nu * p.nv) for p in planes]
    incident = reflected = transmitted = into_water = escaped = 0.0
    rows = max(1, int(chunk) // nx)
    for r0 in range(0, ny, rows):
        r1 = min(ny, r0 + rows)
        jitter = rng.random((r1 - r0, nx, 2))
        px = (x0 + (np.arange(nx)[None, :] + jitter[..., 0]) * cx).ravel()
        py = (y0 + (np.arange(r0, r1)[:, None] + jitter[..., 1]) * cy).ravel()
        pz = np.broadcast_to(field.height(px, py), px.shape).astype(np.float64)
        n = np.broadcast_to(field.normal(px, py), px.shape + (3,))
        cos_i = n @ light
        lit = cos_i > 0.0
        light_flux = np.where(lit, scale * cos_i / n[:, 2], 0.0)
        refl = fresnel_reflectance(cos_i, ior)
        w = np.where(lit, light_flux * refl, 0.0)
        incident += float(light_flux.sum())
        reflected += float(w.sum())
        transmitted += float(np.where(lit, light_flux * (1.0 - refl), 0.0).sum())
        r = -light[None, :] + (2.0 * cos_i)[:, None] * n
        up = (r[:, 2] > 0.0) & (w > 0.0)
        into_water += float(w[~up & (w > 0.0)].sum())
        p = np.stack((px, py, pz), axis=-1)[up]
        r, w = r[up], w[up]
        best_t = np.full(len(w), np.inf)
        best_k = np.full(len(w), -1)
        best_bin = np.zeros(len(w), dtype=np.int64)
        best_front = np.zeros(len(w), dtype=bool)
        for k, pl in enumerate(planes):
            normal = pl.normal
            denom = r @ normal
            ok = np.abs(denom) > _EPS_DENOM
            rel = p - pl.origin
            t = np.where(ok, -(rel @ normal) / np.where(ok, denom, 1.0), np.inf)
            s = rel @ pl.u_axis + t * (r @ pl.u_axis)
            q = rel @ pl.v_axis + t * (r @ pl.v_axis)
            hit = ok & (t > _T_MIN) & (t < best_t) & (s >= 0.0) & (s <= pl.u_size) & (q >= 0.0) & (q <= pl.v_size)
            iu = np.clip((s * (pl.nu / pl.u_size)).astype(np.int64), 0, pl.nu - 1)
            iv = np.clip((q * (pl.nv / pl.v_size)).astype(np.int64), 0, pl.nv - 1)
            best_t = np.where(hit, t, best_t)
            best_k = np.where(hit, k, best_k)
            best_bin = np.where(hit, iv * pl.nu + iu, best_bin)
            best_front = np.where(hit, denom < 0.0, best_front)
        escaped += float(w[best_k < 0].sum())
        for k, pl in enumerate(planes):
            sel = best_k == k
            f = best_front[sel]
            front[k] += np.bincount(best_bin[sel][f], weights=w[sel][f], minlength=pl.nu * pl.nv)
            back[k] += np.bincount(best_bin[sel][~f], weights=w[sel][~f], minlength=pl.nu * pl.nv)
    return ReflectedTrace([(front[k] / pl.bin_area).reshape(pl.shape) for k, pl in enumerate(planes)],
                          [(back[k] / pl.bin_area).reshape(pl.shape) for k, pl in enumerate(planes)],
                          incident, reflected, transmitted, into_water, escaped,
                          np.array([f.sum() for f in front]), np.array([b.sum() for b in back]), nx * ny)

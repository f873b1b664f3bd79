"""The report's reference: photons traced through the scene's own meshes, independent of the beams.

It shares nothing with the beam method (no ``beams``, ``footprints``, ``cpu_irradiance``,
``hierarchy``, ``optics``): Snell and Fresnel are written again here from PHYSICS.md, so the
report measures the beams against something they cannot agree with by construction. Only the
ray caster (``raycast.TriangleBVH``) and the light model (``lights.Light``) are shared.

Model (water space, m, W; one white light of unit colour, the colour scales the result):

* The water (``surface='flat'``, the default) is the evaluated mesh as flat triangles with the
  vertex normals the bake uses (``frame_state.water_normals`` with the same ``normals`` option),
  interpolated linearly and normalised at each photon: the surface Cycles shades. With
  ``surface='smooth'`` it is instead the smooth surface through the same vertices and normals:
  curved PN triangles after Vlachos et al. 2001 (cubic positions, quadratic normals with the
  quadratic Bézier weights), written here on their own; the photons' flux then follows the patch's own area element. The
  beams' refinement (``core.refine``) refines towards such a surface (its normal field differs
  in a third-order mid-edge correction), so the two references bracket what refinement does: it
  departs from the flat-triangle surface and converges to the smooth one. Winding and normals are
  turned to face up as a whole, as ``beams.build_beams`` does.
* Photons start on the water triangles, stratified by their flux bound g·area (g the largest
  of E·max(0, l·Â) at the corners and centre, Â the unit face normal): N positions
  (k + ξₖ)·G/N along the triangles' cumulative G = Σ g·area pick each photon's triangle, the
  fraction within the triangle's share is one barycentric coordinate, the other is uniform.
  A photon's flux (W) is G·f(x)/(N·g) with f(x) = E(x)·T(x)·max(0, l(x)·Â): the light's
  irradiance on a plane facing it (``Light.incident``) through the facet's projected area, times
  the unpolarised Fresnel transmittance at the interpolated normal. Light from at or below the
  water's plane (l.z ≤ 0) and points whose normal faces away (n·l ≤ 0) send nothing.
* Above the water (``shadows``): a ray from the photon's start to the light (a sun: along l;
  a lamp: up to its position) against the occluders and receivers (the casters the extension
  uses for the water's light visibility); a hit shadows the photon.
* Under the water: the refracted ray's first hit among the receivers (object ids 0..R−1) and
  the occluders (R..): on a receiver's front side (the side its shading normals face) the photon
  lands there; on a back side or an occluder it is absorbed; a ray that hits nothing escapes.
  Without ``shadows`` only receivers stop rays (each receiver still hides what lies behind it).
* With ``reflections`` (the extension's option of that name) each photon's start also sends the
  reflected part, E·R·max(0, l·Â) with R = 1 − T at the same interpolated normal n, along the
  mirror direction r = −l + 2(l·n)n into the air (r.z ≤ 0: back into the water, left out, as the
  beams leave it out); after the same shadow test it is stopped by the first receiver or occluder
  it meets, like the refracted ray under the water: the light that lands on receivers above the
  water (walls above the waterline, ceilings, hulls).
* A landing photon is splatted into its receiver's UV space: barycentrics → UV → texel (i, j)
  = (⌊u·W⌋, ⌊v·H⌋), the bake's layout (texel (i, j) the square [i/W, (i+1)/W] × [j/H, (j+1)/H],
  row 0 is v = 0); irradiance = flux / patch area, the patch area being the surface behind
  the texel's square (``texel_patch_areas``). Photons landing outside [0, 1]² are dropped
  (counted in ``PhotonRun.off_image``).

Noise (``noise_estimate``): K independent runs (different seeds) give K images; the reference
is their mean, and its expected rel-L1 against the truth is √(2/π)·Σ A·s / Σ A·Ē with s the
per-texel standard error of the mean (Gaussian per texel); also the mean pairwise rel-L1 between
runs and the RMSE of the mean. ``converge`` adds runs until that noise falls to a target or a
time budget is spent. Everything is vectorised over photons in chunks of ``CHUNK``.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from ..light.lights import SUN
from ..occlusion.raycast import TriangleBVH
from ..ranges import chunks_by_weight, expand_boxes
from .error_metrics import WIDE, box_filter

SURFACES = ("flat", "smooth")
CHUNK = 1 << 16  # photons traced together
CLIP_BUDGET = 1 << 20  # (triangle, texel) pairs clipped at once in texel_patch_areas
T_MIN = 1e-7  # rays start this fraction of the scene's size past their origin
MIN_RUNS = 4  # runs before the noise is estimated
GAUSS_L1 = np.sqrt(2.0 / np.pi)  # E|X| / σ of a centred Gaussian


# ---------------------------------------------------------------------- optics (PHYSICS.md)
def refract(to_light, normals, ior):
    """Refraction of the light into water: ``(d, cos_i, cos_t)``.

    to_light, normals: (N, 3) unit vectors l (to the light) and n (surface normal, light side);
    ior: η₂ of the water (air η₁ = 1). d (N, 3) is the unit direction of v = −l after the
    surface, d = eta·v + (eta·cos θᵢ − cos θₜ)·n with eta = 1/η₂; cos_i = n·l (≤ 0: unlit).
    """
    l = np.asarray(to_light, dtype=np.float64)
    n = np.asarray(normals, dtype=np.float64)
    eta = 1.0 / float(ior)
    cos_i = np.einsum("ij,ij->i", l, n)
    cos_t = np.sqrt(np.clip(1.0 - eta * eta * (1.0 - cos_i * cos_i), 0.0, 1.0))
    d = -eta * l + (eta * cos_i - cos_t)[:, None] * n
    length = np.linalg.norm(d, axis=1, keepdims=True)
    return np.divide(d, length, out=np.zeros_like(d), where=length > 0.0), cos_i, cos_t


def fresnel_transmittance(cos_i, cos_t, ior):
    """Unpolarised Fresnel transmittance T = 1 − ½(rₛ² + rₚ²) from air into ``ior`` (0 where
    both cosines vanish)."""
    n2 = float(ior)
    cos_i = np.maximum(np.asarray(cos_i, dtype=np.float64), 0.0)
    cos_t = np.asarray(cos_t, dtype=np.float64)
    s_den, p_den = cos_i + n2 * cos_t, cos_t + n2 * cos_i
    rs = np.divide(cos_i - n2 * cos_t, s_den, out=np.ones_like(s_den), where=s_den > 0.0)
    rp = np.divide(cos_t - n2 * cos_i, p_den, out=np.ones_like(p_den), where=p_den > 0.0)
    return np.clip(1.0 - 0.5 * (rs * rs + rp * rp), 0.0, 1.0)


# ---------------------------------------------------------------------- texel layout
def texel_patch_areas(uv, positions, width, height, budget=CLIP_BUDGET):
    """Surface area (H·W,) m² behind each texel's square, and the covered fraction (H·W,) of it.

    uv (T, 3, 2), positions (T, 3, 3) m. Each triangle's UV image is clipped against every texel
    square of its bounding box (Sutherland–Hodgman, vectorised over the pairs); the clipped UV
    area times the triangle's m² per unit UV area is added to the texel. Texels outside the
    image and triangles without UV area add nothing.
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 3, 2)
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3, 3)
    s = uv * np.array([width, height], dtype=np.float64)  # texel units
    uv_area = 0.5 * np.abs((s[:, 1, 0] - s[:, 0, 0]) * (s[:, 2, 1] - s[:, 0, 1])
                           - (s[:, 2, 0] - s[:, 0, 0]) * (s[:, 1, 1] - s[:, 0, 1]))
    surface = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    valid = (uv_area > 1e-12) & np.all(np.isfinite(s.reshape(len(s), -1)), axis=1)
    m2 = np.divide(surface, uv_area, out=np.zeros_like(surface), where=valid)
    lo = np.maximum(np.floor(s.min(axis=1)), 0).astype(np.int64)
    hi = np.minimum(np.ceil(s.max(axis=1)) - 1, [width - 1, height - 1]).astype(np.int64)
    hi[~valid] = lo[~valid] - 1
    counts = np.maximum(hi - lo + 1, 0).prod(axis=1)
    area = np.zeros(width * height)
    cover = np.zeros(width * height)
    for start, stop in chunks_by_weight(counts, budget):
        owner, ix, iy = expand_boxes(lo[start:stop, 0], lo[start:stop, 1], hi[start:stop, 0], hi[start:stop, 1])
        tri = start + owner
        clipped = _clipped_area(s[tri], ix.astype(np.float64), iy.astype(np.float64))
        texel = iy * width + ix
        area += np.bincount(texel, weights=clipped * m2[tri], minlength=width * height)
        cover += np.bincount(texel, weights=clipped, minlength=width * height)
    return area, cover


def _clipped_area(tri, x0, y0):
    """Area (n,) of triangles tri (n, 3, 2) inside the unit squares [x0, x0+1] × [y0, y0+1]."""
    count = len(tri)
    poly = np.zeros((count, 9, 2))
    poly[:, :3] = tri
    size = np.full(count, 3, dtype=np.int64)
    for axis, bound, sign in ((0, x0, 1.0), (0, x0 + 1.0, -1.0), (1, y0, 1.0), (1, y0 + 1.0, -1.0)):
        poly, size = _clip(poly, size, axis, bound, sign)
    x, y = poly[..., 0], poly[..., 1]
    k = np.arange(poly.shape[1])
    nxt = np.where(k[None, :] + 1 < size[:, None], k[None, :] + 1, 0)
    x1, y1 = np.take_along_axis(x, nxt, axis=1), np.take_along_axis(y, nxt, axis=1)
    cross = np.where(k[None, :] < size[:, None], x * y1 - x1 * y, 0.0)
    return 0.5 * np.abs(cross.sum(axis=1))


def _clip(poly, size, axis, bound, sign):
    """Clip polygons (n, K, 2) with ``size`` vertices to sign·(x[axis] − bound) ≥ 0."""
    count, cap = poly.shape[0], poly.shape[1]
    k = np.arange(cap)
    used = k[None, :] < size[:, None]
    nxt = np.where(k[None, :] + 1 < size[:, None], k[None, :] + 1, 0)
    a = poly
    b = np.take_along_axis(poly, nxt[:, :, None], axis=1)
    da = sign * (a[..., axis] - bound[:, None])
    db = sign * (b[..., axis] - bound[:, None])
    inside_a, inside_b = da >= 0.0, db >= 0.0
    cross = used & (inside_a != inside_b)
    denom = np.where(cross, da - db, 1.0)
    t = np.where(cross, da / denom, 0.0)
    cut = a + t[..., None] * (b - a)
    keep_a = used & inside_a
    emit = keep_a.astype(np.int64) + cross.astype(np.int64)  # 0, 1 or 2 points per edge
    slot = np.cumsum(emit, axis=1) - emit
    out = np.zeros_like(poly)
    rows = np.broadcast_to(np.arange(count)[:, None], slot.shape)
    out[rows[keep_a], slot[keep_a]] = a[keep_a]
    second = slot + keep_a.astype(np.int64)
    out[rows[cross], np.minimum(second[cross], cap - 1)] = cut[cross]
    return out, np.minimum(emit.sum(axis=1), cap)


# ---------------------------------------------------------------------- the smooth surface
def pn_patch(corners, normals, bary):
    """Points (n, 3), unit normals (n, 3) and area vectors (n, 3) (m², for the whole unit
    barycentric triangle: flat triangles give their own area vector) of curved PN triangles.

    corners (n, 3, 3) m and normals (n, 3, 3) unit, per point; bary (n, 3). Vlachos et al. 2001:
    cubic Bézier positions with b₂₁₀ = (2Pᵢ + Pⱼ − wᵢⱼNᵢ)/3, wᵢⱼ = (Pⱼ − Pᵢ)·Nᵢ, b₁₁₁ = E + (E − V)/2;
    quadratic normals with n₁₁₀ ∝ Nᵢ + Nⱼ − vᵢⱼ(Pⱼ − Pᵢ), vᵢⱼ = 2(Pⱼ − Pᵢ)·(Nᵢ + Nⱼ)/|Pⱼ − Pᵢ|², weighted
    2wᵢwⱼ (the quadratic Bézier triangle; Vlachos et al. write wᵢwⱼ, first order only). The area
    vector is ½(∂p/∂b₁ − ∂p/∂b₀) × (∂p/∂b₂ − ∂p/∂b₀).
    """
    control = _pn_control(corners, normals)
    b = np.asarray(bary, dtype=np.float64)
    x, partial = _pn_point(control, b)
    area = 0.5 * np.cross(partial[1] - partial[0], partial[2] - partial[0])
    p, n = corners, normals
    mids = []
    for i, j in ((0, 1), (1, 2), (2, 0)):  # three edges
        e = p[:, j] - p[:, i]
        v = 2.0 * np.einsum("ij,ij->i", e, n[:, i] + n[:, j]) / np.maximum(np.einsum("ij,ij->i", e, e), 1e-300)
        m = n[:, i] + n[:, j] - v[:, None] * e
        mids.append(m / np.maximum(np.linalg.norm(m, axis=1, keepdims=True), 1e-300))
    w0, w1, w2 = b[:, 0:1], b[:, 1:2], b[:, 2:3]
    normal = (n[:, 0] * w0 ** 2 + n[:, 1] * w1 ** 2 + n[:, 2] * w2 ** 2
              + 2.0 * (mids[0] * w0 * w1 + mids[1] * w1 * w2 + mids[2] * w2 * w0))
    return x, normal, area


def _pn_control(p, n):
    """The ten control points (n, 10, 3) of cubic PN patches, in ``_PN_TERMS`` order."""
    def edge(i, j):
        w = np.einsum("ij,ij->i", p[:, j] - p[:, i], n[:, i])
        return (2.0 * p[:, i] + p[:, j] - w[:, None] * n[:, i]) / 3.0

    e = [edge(0, 1), edge(1, 0), edge(1, 2), edge(2, 1), edge(2, 0), edge(0, 2)]
    centre = sum(e) / 6.0
    b111 = centre + 0.5 * (centre - p.mean(axis=1))
    return np.stack([p[:, 0], p[:, 1], p[:, 2], *e, b111], axis=1)


# (exponents of b₀, b₁, b₂; multinomial weight) of each control point in ``_pn_control``'s order
_PN_TERMS = ((3, 0, 0, 1), (0, 3, 0, 1), (0, 0, 3, 1), (2, 1, 0, 3), (1, 2, 0, 3), (0, 2, 1, 3), (0, 1, 2, 3),
             (1, 0, 2, 3), (2, 0, 1, 3), (1, 1, 1, 6))


def _pn_point(control, b):
    """Points (n, 3) of the cubic patches at barycentrics b (n, 3) and their partial derivatives
    ∂p/∂bₖ (3, n, 3)."""
    x = np.zeros((len(b), 3))
    partial = np.zeros((3, len(b), 3))
    powers = [[np.ones(len(b))] + [b[:, c] ** e for e in (1, 2, 3)] for c in range(3)]
    for k, (i, j, m, weight) in enumerate(_PN_TERMS):  # ten control points
        exponents = (i, j, m)
        x += (weight * powers[0][i] * powers[1][j] * powers[2][m])[:, None] * control[:, k]
        for c in range(3):  # three barycentric coordinates
            if exponents[c]:
                e = list(exponents)
                e[c] -= 1
                factor = weight * exponents[c] * powers[0][e[0]] * powers[1][e[1]] * powers[2][e[2]]
                partial[c] += factor[:, None] * control[:, k]
    return x, partial


# ---------------------------------------------------------------------- the tracer
@dataclass
class PhotonRun:
    """One run's photons: ``flux`` (one (H·W,) array per receiver, W landed in each texel) and
    where the rest went (W): ``launched`` (all photons, before shadows), ``shadowed`` (blocked
    above the water), ``absorbed`` (occluders and back sides under the water), ``escaped``
    (hit nothing), ``off_image`` (landed outside the UV square); ``photons`` traced; ``seconds``."""

    flux: list
    launched: float = 0.0
    shadowed: float = 0.0
    absorbed: float = 0.0
    escaped: float = 0.0
    off_image: float = 0.0
    photons: int = 0
    seconds: float = 0.0

    @property
    def landed(self):
        return float(sum(f.sum() for f in self.flux))


class MeshPhotonTracer:
    """Photons through one frame's meshes onto its receivers' UV images (see the module docstring).

    water_vertices (V, 3) m, water_triangles (T, 3), water_normals (V, 3) (the bake's),
    receivers: ``ReceiverMesh`` list, occluders: ``OccluderMesh`` list, light: ``Light``, ior,
    resolution: texels a side of every receiver image; shadows: occluders and receivers cast
    shadows (the extension's ``shadows`` option); surface: ``flat`` or ``smooth`` (see the module);
    reflections: photons also carry the reflected part (see the module) onto receivers above the water.
    """

    def __init__(self, water_vertices, water_triangles, water_normals, receivers, occluders, light, ior,
                 resolution, shadows=True, surface="flat", reflections=False):
        v = np.asarray(water_vertices, dtype=np.float64).reshape(-1, 3)
        tri = np.asarray(water_triangles, dtype=np.int64).reshape(-1, 3)
        n = np.asarray(water_normals, dtype=np.float64).reshape(-1, 3)
        p = v[tri]
        area_vec = 0.5 * np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        if area_vec[:, 2].sum() < 0.0:  # the mesh faces down: turn it as a whole
            tri, area_vec = tri[:, ::-1], -area_vec
            p = v[tri]
        if len(n) and n[:, 2].mean() < 0.0:
            n = -n
        if surface not in SURFACES:
            raise ValueError(f"surface must be one of {SURFACES}, got {surface!r}")
        self.light, self.ior, self.resolution, self.shadows = light, float(ior), int(resolution), bool(shadows)
        self.surface, self.reflections = surface, bool(reflections)
        self.receivers, self.occluders = list(receivers), list(occluders)
        self.corners, self.corner_normals = p, n[tri]
        self.area = np.linalg.norm(area_vec, axis=1)
        self.face = np.divide(area_vec, self.area[:, None], out=np.zeros_like(area_vec), where=self.area[:, None] > 0)
        self.bound = self._flux_bound()
        weight = self.bound * self.area
        self.cumulative = np.cumsum(weight)
        self.total_bound = float(self.cumulative[-1]) if len(weight) else 0.0
        scene = [p.reshape(-1, 3)] + [r.positions.reshape(-1, 3) for r in self.receivers]
        scene += [np.asarray(o.vertices, dtype=np.float64).reshape(-1, 3) for o in self.occluders]
        points = np.concatenate(scene)
        self.t_min = T_MIN * max(float(np.ptp(points, axis=0).max()) if len(points) else 1.0, 1e-9)
        self._build_objects()
        size = self.resolution
        self.patch_area = [texel_patch_areas(r.uv, r.positions, size, size)[0] for r in self.receivers]

    def _flux_bound(self):
        """(T,) g: the largest of E·max(0, l·Â) at each triangle's corners and centre (W/m²)."""
        samples = [self.corners[:, c] for c in range(3)] + [self.corners.mean(axis=1)]
        bound = np.zeros(len(self.corners))
        for x in samples:  # four points per triangle
            to_light, irradiance = self.light.incident(x)
            lit = to_light[:, 2] > 0.0
            value = np.where(lit, irradiance * np.maximum(0.0, np.einsum("ij,ij->i", to_light, self.face)), 0.0)
            bound = np.maximum(bound, value)
        return np.where(self.area > 0.0, bound, 0.0)

    def _build_objects(self):
        receivers = [np.asarray(r.positions, dtype=np.float64).reshape(-1, 3, 3) for r in self.receivers]
        occluders = [np.asarray(o.vertices, dtype=np.float64)[np.asarray(o.triangles, dtype=np.int64)].reshape(-1, 3, 3)
                     for o in self.occluders] if self.shadows else []
        parts = receivers + occluders
        self.object_of = np.concatenate([np.full(len(t), k, dtype=np.int64) for k, t in enumerate(parts)]
                                        ) if parts else np.zeros(0, np.int64)
        self.local_of = np.concatenate([np.arange(len(t), dtype=np.int64) for t in parts]
                                       ) if parts else np.zeros(0, np.int64)
        triangles = np.concatenate(parts) if parts else np.zeros((0, 3, 3))
        self.underwater = TriangleBVH(triangles)
        casters = occluders + receivers
        self.casters = TriangleBVH(np.concatenate(casters)) if self.shadows and casters else None
        front = []
        for r in self.receivers:
            q = np.asarray(r.positions, dtype=np.float64).reshape(-1, 3, 3)
            g = np.cross(q[:, 1] - q[:, 0], q[:, 2] - q[:, 0])
            shading = np.asarray(r.normals, dtype=np.float64).reshape(-1, 3, 3).sum(axis=1)
            front.append(np.where((np.einsum("ij,ij->i", g, shading) < 0.0)[:, None], -g, g))
        self.front = front

    def trace(self, photons, seed=0, chunk=CHUNK):
        """A ``PhotonRun`` of ``photons`` photons with random stream ``seed``."""
        started = time.perf_counter()
        size = self.resolution
        run = PhotonRun([np.zeros(size * size) for _ in self.receivers], photons=int(photons))
        photons = int(photons)
        if photons <= 0 or self.total_bound <= 0.0:
            run.seconds = time.perf_counter() - started
            return run
        rng = np.random.default_rng(seed)
        share = self.total_bound / photons  # W of flux bound per photon
        for first in range(0, photons, chunk):
            k = np.arange(first, min(photons, first + chunk), dtype=np.float64)
            self._trace_chunk((k + rng.random(len(k))) * share, share, rng, run)
        run.seconds = time.perf_counter() - started
        return run

    def _trace_chunk(self, position, share, rng, run):
        t = np.minimum(np.searchsorted(self.cumulative, position, side="right"), len(self.cumulative) - 1)
        before = self.cumulative[t] - self.bound[t] * self.area[t]
        r1 = np.clip((position - before) / np.maximum(self.bound[t] * self.area[t], 1e-300), 0.0, 1.0)
        r2 = rng.random(len(t))
        root = np.sqrt(r1)
        bary = np.stack([1.0 - root, root * (1.0 - r2), root * r2], axis=1)
        if self.surface == "smooth":
            x, normal, area_vector = pn_patch(self.corners[t], self.corner_normals[t], bary)
            area_vector = area_vector / np.maximum(self.area[t], 1e-300)[:, None]  # per unit flat area
        else:
            x = np.einsum("nk,nkj->nj", bary, self.corners[t])
            normal = np.einsum("nk,nkj->nj", bary, self.corner_normals[t])
            area_vector = self.face[t]
        length = np.linalg.norm(normal, axis=1, keepdims=True)
        normal = np.divide(normal, length, out=np.zeros_like(normal), where=length > 0.0)
        to_light, irradiance = self.light.incident(x)
        d, cos_i, cos_t = refract(to_light, normal, self.ior)
        facing = np.maximum(0.0, np.einsum("ij,ij->i", to_light, area_vector))
        incident = np.where((to_light[:, 2] > 0.0) & (cos_i > 0.0), irradiance * facing, 0.0)
        transmitted = fresnel_transmittance(cos_i, cos_t, self.ior)
        scale = share * np.divide(incident, self.bound[t], out=np.zeros_like(incident), where=self.bound[t] > 0.0)
        weight = scale * transmitted
        mirrored = scale * (1.0 - transmitted) if self.reflections else np.zeros_like(weight)
        run.launched += float(weight.sum() + mirrored.sum())
        send = (weight > 0.0) | (mirrored > 0.0)
        run.escaped += float(weight[~send].sum() + mirrored[~send].sum())
        x, d, weight, mirrored, to_light, normal, cos_i = (
            a[send] for a in (x, d, weight, mirrored, to_light, normal, cos_i))
        if self.casters is not None and len(x):  # one shadow test for both parts
            if self.light.kind == SUN:
                blocked = self.casters.any_hit(x, to_light, t_min=self.t_min)
            else:
                towards = np.asarray(self.light.position, dtype=np.float64) - x
                reach = np.maximum(np.linalg.norm(towards, axis=1), 1e-300)
                blocked = self.casters.any_hit(x, towards, 1.0, t_min=self.t_min / reach)
            run.shadowed += float(weight[blocked].sum() + mirrored[blocked].sum())
            x, d, weight, mirrored, to_light, normal, cos_i = (
                a[~blocked] for a in (x, d, weight, mirrored, to_light, normal, cos_i))
        if self.reflections:  # the rest, R = 1 − T, mirrored about the same normal into the air
            r = -to_light + (2.0 * cos_i)[:, None] * normal
            up = (mirrored > 0.0) & (r[:, 2] > 0.0)
            run.escaped += float(mirrored[~up].sum())  # back into the water: left out, as by the beams
            self._land(x[up], r[up], mirrored[up], run)
        down = (weight > 0.0) & (d[:, 2] < 0.0)
        run.escaped += float(weight[~down].sum())
        self._land(x[down], d[down], weight[down], run)

    def _land(self, x, d, weight, run):
        """Lit photons leaving the water's surface at ``x`` along ``d``: stopped by the first
        receiver (front: splatted) or occluder they meet."""
        if not len(x):
            return
        _, hit, hit_bary = self.underwater.first_hit(x, d, t_min=self.t_min)
        found = hit >= 0
        run.escaped += float(weight[~found].sum())
        obj = np.where(found, self.object_of[np.maximum(hit, 0)], -1)
        local = self.local_of[np.maximum(hit, 0)]
        receiver = found & (obj < len(self.receivers))
        run.absorbed += float(weight[found & ~receiver].sum())
        size = self.resolution
        for r, mesh in enumerate(self.receivers):  # a handful of receivers
            sel = receiver & (obj == r)
            if not sel.any():
                continue
            tri, b, w, dr = local[sel], hit_bary[sel], weight[sel], d[sel]
            front = np.einsum("ij,ij->i", dr, self.front[r][tri]) < 0.0
            run.absorbed += float(w[~front].sum())
            tri, b, w = tri[front], b[front], w[front]
            uv = np.einsum("nk,nkj->nj", b, np.asarray(mesh.uv, dtype=np.float64)[tri])
            inside = np.all((uv >= 0.0) & (uv <= 1.0), axis=1)
            run.off_image += float(w[~inside].sum())
            texel = np.minimum((uv[inside] * size).astype(np.int64), size - 1)
            run.flux[r] += np.bincount(texel[:, 1] * size + texel[:, 0], weights=w[inside], minlength=size * size)

    def irradiance(self, run):
        """One (H·W,) irradiance image per receiver of ``run``, W/m² (0 where a texel has no surface)."""
        return [np.divide(flux, area, out=np.zeros_like(flux), where=area > 0.0)
                for flux, area in zip(run.flux, self.patch_area)]


# ---------------------------------------------------------------------- noise and convergence
def noise_estimate(images, areas, width, height, masks=None, factor=WIDE):
    """The noise of the mean of K ≥ 2 independent runs, at the texels (``texel``) and through
    the wide box filter (``wide``).

    images: K lists (one (H·W,) array per receiver) of irradiance, W/m²; areas: the receivers'
    patch areas (H·W,) m²; masks: optional texels compared. Each level holds ``rel_l1`` (expected
    rel-L1 of the mean against the truth, √(2/π)·Σ A·s / Σ A·Ē, s the standard error of the mean),
    ``pair_rel_l1`` (mean rel-L1 between two runs, Σ A·|Eᵢ − Eⱼ| / Σ A·Ē), ``rmse`` (√(Σ A·s² / Σ A),
    W/m²) and ``runs``.
    """
    runs = len(images)
    result = {}
    for level in ("texel", "wide"):
        stacks, weights = [], []
        for r, area in enumerate(areas):
            keep = np.asarray(area) > 0.0
            if masks is not None:
                keep &= np.asarray(masks[r], dtype=bool)
            a = np.where(keep, area, 0.0)
            values = [np.asarray(image[r], dtype=np.float64) for image in images]
            if level == "wide":
                filtered = [box_filter(value, a, width, height, factor) for value in values]
                values, a = [f[0] for f in filtered], filtered[0][1]
            stacks.append(np.stack(values))
            weights.append(a)
        stack, a = np.concatenate(stacks, axis=1), np.concatenate(weights)
        mean = stack.mean(axis=0)
        sem = stack.std(axis=0, ddof=1) / np.sqrt(runs) if runs > 1 else np.zeros_like(mean)
        total = float(np.sum(a * np.abs(mean)))
        pair = [float(np.sum(a * np.abs(stack[i] - stack[j]))) for i in range(runs) for j in range(i + 1, runs)]
        result[level] = {"rel_l1": GAUSS_L1 * float(np.sum(a * sem)) / total if total > 0 else 0.0,
                         "pair_rel_l1": float(np.mean(pair)) / total if total > 0 and pair else 0.0,
                         "rmse": float(np.sqrt(np.sum(a * sem ** 2) / max(float(a.sum()), 1e-300))),
                         "runs": runs}
    return result


@dataclass
class Reference:
    """A converged reference: ``irradiance`` (one (H·W,) mean image per receiver, W/m²),
    ``areas`` (patch areas, m²), ``noise`` (``noise_estimate`` of the runs), ``runs`` and
    ``photons`` (in all), ``seconds`` spent, the ``target`` noise (rel-L1 at the texels) and
    whether it was ``reached``; ``balance``: flux bookkeeping of all runs, W (launched,
    landed, shadowed, absorbed, escaped, off_image)."""

    irradiance: list
    areas: list
    noise: dict
    runs: int
    photons: int
    seconds: float
    target: float
    reached: bool
    balance: dict = field(default_factory=dict)


def converge(tracer, target, seconds, photons_per_run, masks=None, min_runs=MIN_RUNS, max_runs=256, seed=0,
             clock=time.perf_counter):
    """Runs of ``photons_per_run`` photons (seeds ``seed``, ``seed`` + 1, …) until the noise of their
    mean (rel-L1 at the texels, ``noise_estimate``) is at most ``target``, or ``seconds`` are spent
    (at least ``min_runs`` runs either way; a run is started only when the time left is expected to
    hold it), or ``max_runs``. Returns a ``Reference``."""
    started = clock()
    size = tracer.resolution
    images, totals = [], {}
    noise = None
    min_runs = max(2, int(min_runs))
    while True:
        run = tracer.trace(photons_per_run, seed + len(images))
        images.append(tracer.irradiance(run))
        for key in ("launched", "landed", "shadowed", "absorbed", "escaped", "off_image"):
            totals[key] = totals.get(key, 0.0) + float(getattr(run, key))
        count = len(images)
        if count < min_runs:
            continue
        noise = noise_estimate(images, tracer.patch_area, size, size, masks)
        spent = clock() - started
        if noise["texel"]["rel_l1"] <= target or count >= max_runs or spent + spent / count > seconds:
            break
    mean = [np.mean([image[r] for image in images], axis=0) for r in range(len(tracer.receivers))]
    balance = {key: value / len(images) for key, value in totals.items()}
    return Reference(mean, tracer.patch_area, noise, len(images), len(images) * int(photons_per_run),
                     clock() - started, float(target), noise["texel"]["rel_l1"] <= target, balance)

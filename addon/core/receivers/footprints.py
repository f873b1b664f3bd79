"""Box-filtered UV bakes: each texel's mean irradiance from the flux of beam footprints.

A texel holds E = (flux landing on its patch of receiver surface) / (patch area), W/m²
(PHYSICS.md, "Texel values as area integrals"). For every candidate pair of a beam and a
planar receiver triangle (plane n·x = c, n oriented with the corners' shading normals):

1. A beam's rays are the lines x(β, z) = (o(β) + z·s(β), z) of PHYSICS.md, o and s linear
   in the barycentrics β (``BeamSet.offset``/``slope``), travelling along −(s, 1). In the
   beam's barycentric triangle keep the rays that meet the plane from the front
   (n·(s(β), 1) ≥ ``MIN_FACING``) below the water (n·p(β) ≥ c, p(β) the water point: pool
   walls rise above the water); both are half-planes linear in β, so this is a polygon clip
   (the second is exact at the corners and linear between them).
2. Map the kept polygon's corners along their own rays onto the plane, at the heights
   z*(β) = (c − n·(o(β), 0)) / (n·(s(β), 1)): the footprint polygon. On a horizontal plane
   z* = z₀ and this is exactly the cross-section q(z₀), an affine image of β with uniform
   density; on a tilted one it is the first-order (straight-edged, uniform-density)
   approximation of PHYSICS.md. Its error falls as 1/k² with k × k sub-beams: pairs on tilted
   planes whose edges bend more than ``SPLIT_TOLERANCE`` texels are split (``split_counts``,
   ``sub_triangles``; at most ``MAX_SPLIT`` a side), each sub-beam the beam's own rays over a
   k⁻² share of its β triangle.
3. Clip the footprint to the receiver triangle; spread the kept flux Φ·(kept fraction of β)
   over the footprint with uniform density and add density × overlap to each texel, all in
   texel units of the triangle's affine plane → UV map (area ratios are affine invariant).
   A footprint collapsed (to rounding) by a focus on the plane deposits its flux in the
   texel holding it if it is a point, or along it with the exact limiting (tent) profile if
   it is a segment (a caustic line), within the triangle. Smooth-shaded triangles (corner
   normals that differ) weigh each polygon's flux by PHYSICS.md's smooth-shading weight at its
   centroid, and any centroid weights given (``integrate_texels(weights=…)``, e.g. absorption)
   likewise: exact per texel for a weight linear over the polygon (``_deposit_weighted``).
4. Divide by each texel's patch area: Σ over triangles of |triangle ∩ texel| in UV times
   the triangle's surface-per-UV-area (m² per texel²), so a UV island's edge texels are not
   darkened; texels no triangle covers stay 0.

Energy on a receiver equals the flux landing on it to rounding (on flat-shaded faces; the
smooth-shading weight re-weights it, as Cycles' shading does) and no concentration cap is
needed. The cosine of incidence is in the footprint's area, so the ``vector`` and
``intensity`` accumulation modes give the same result here (both are exact on floors).
Underwater shadows (``blocked_below``: per beam corner the height hᵢ below which its light is
blocked for this receiver, ``shadows.RefractedReach.corner_heights``): the point kernel weights
a point at barycentrics b by Σ bᵢ·[z ≥ hᵢ − bias], a fade across the beam. Here each (beam,
triangle) pair keeps a uniform share instead (``lit_factor``): the mean of that weight over the
part of the beam kept for the plane, with each corner's indicator taken at the height where
that corner's ray meets the plane, i.e. f = ⅓ Σᵢ [z*ᵢ ≥ hᵢ − bias] for a whole beam (fan-area
weighted over the kept polygon's corners for a cut one). On a horizontal receiver this is the
exact flux of the pair's whole footprint (the weight is linear over it); what it drops is the
fade's shape inside one footprint (the shadow's outline is a step one beam wide, not a ramp)
and, on tilted planes, the variation of z across it. Energy stays exact: the flux landing is
Σ Φ·(kept fraction)·f. bias = ``shadows.reach_bias`` of the receiver's corners.
"""

import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace

import numpy as np

from ..occlusion.shadows import reach_bias
from ..ranges import chunks_by_weight, expand_boxes, expand_ranges
from ..threads import thread_budget
from .polygon_coverage import (
    CoverageAccumulator,
    LinearCoverageAccumulator,
    clip_polygons,
    fold,
    polygon_areas,
    split_segments,
)

MIN_FACING = 1e-3  # rays with n·(s, 1) below this (within ~0.06° of grazing the plane) deposit nothing
COLLAPSED = 1e-9  # a footprint with |area| ≤ COLLAPSED · (extent)² texel² is a segment (or a point)
TINY_EXTENT = 1e-6  # texels: footprints smaller than this are points
MIN_COVERAGE = 1e-9  # texels covered by less than this fraction of their square stay 0
SPLIT_TOLERANCE = 0.5  # texels: sub-beams on tilted planes until the footprint's edges bend less than this
MAX_SPLIT = 4  # sub-beams per side at most (16 per pair)
PAIR_BYTES = 2048  # peak memory per (beam, triangle) pair in flight, bytes (measured ≈ 2 kB)
MEMORY_BUDGET = 200_000 * PAIR_BYTES  # bytes of pairs in flight (≈ 410 MB): 200 000 pairs
FLAT_NORMALS = 1e-6  # corner normals differing by no more than this (rounding of a flat face) are flat-shaded
HORIZONTAL = 1e-9  # planes with 1 − |n_z| below this are horizontal: footprints exact, never split
DEPOSIT_CHUNK = 16_384  # pairs deposited together at most: their temporaries stay in the cache (measured)
# Threads depositing a receiver's pairs: os.cpu_count() capped here; 1 = one accumulator on the
# caller's thread. With n > 1 the pair chunks go in turn to n lanes (chunk i to lane i mod n; lane 0
# the caller's thread, the others one thread each; each lane its own accumulator, its chunks in
# order), summed at the end: the same terms regrouped, the same image on any machine with the same
# n (tests/test_footprints.py bounds the difference from one thread).
DEPOSIT_THREADS = 2
_lanes = []
_lanes_lock = threading.Lock()
FEW_TRIANGLES = 8  # receivers of at most this many usable triangles pair every beam with each (no binning)
BOX_CHUNK = 16_384  # beams per pass of the few-triangle candidate test (measured)
_BETA = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])  # (b₁, b₂) of the beam's corners


@dataclass
class TexelIntegral:
    """A receiver's box-filtered bake, per unit light colour.

    irradiance: (H·W,) mean irradiance over each texel's patch, W/m² (row j·W + i, v = 0 first).
    patch_area: (H·W,) receiver surface inside each texel, m².
    flux: total flux deposited in the image's texels, W (Σ irradiance · patch_area).
    pairs: candidate (beam, triangle) pairs evaluated.
    stats: what the integration used (``integrate_texels``): pairs, sub_pairs (after splitting
    beams on tilted planes), split_pairs (pairs split), peak_pairs (most in flight at once),
    bands (receiver bands), pair_budget, memory_budget_bytes, peak_bytes (peak_pairs ·
    PAIR_BYTES).
    """

    irradiance: np.ndarray
    patch_area: np.ndarray
    flux: float
    pairs: int
    stats: dict = field(default_factory=dict)


def integrate_texels(beams, uv, positions, normals, width, height, pair_budget=None, blocked_below=None,
                     weights=(), tolerance=SPLIT_TOLERANCE, memory_budget=MEMORY_BUDGET, smooth=True):
    """Box-filtered irradiance of ``beams`` on one receiver's UV image (``TexelIntegral``).

    uv (T, 3, 2) corner UVs, positions (T, 3, 3) m and normals (T, 3, 3) corner shading
    normals, in the water frame; width × height texels, texel (i, j) the square
    [i/W, (i+1)/W] × [j/H, (j+1)/H] in UV. memory_budget (bytes) bounds the (beam, triangle)
    pairs in flight (``PAIR_BYTES`` each, sub-beams included; pair_budget overrides the count);
    the receiver's triangles are taken in spatial bands of at most a quarter of that count.
    blocked_below: (M, 3) heights (m) aligned with ``beams`` below which each corner's light is
    blocked on this receiver, or None (no underwater shadows; see the module docstring).
    weights: centroid weights, functions f(``PolygonSites``) → (m,) multiplying each clipped
    footprint polygon's flux by f at its centroid (exact for f linear over the polygon; smooth-
    shaded triangles always get ``smooth_shading_weight``). tolerance: sub-beams on tilted
    planes (``split_counts``, texels); 0: first-order footprints throughout. smooth: False
    deposits by the facets' flat geometry on smooth-shaded faces too (the method before the
    smooth-shading weight).
    """
    width, height = int(width), int(height)
    if pair_budget is None:
        pair_budget = max(1, int(memory_budget) // PAIR_BYTES)
    pair_budget = max(1, int(pair_budget))
    planes = receiver_planes(uv, positions, normals, width, height)
    if not smooth:
        planes = replace(planes, smooth=np.zeros(len(planes), dtype=bool))
    flux = LinearCoverageAccumulator(width, height) if (planes.smooth.any() or weights) else \
        CoverageAccumulator(width, height)
    stats = {"pairs": 0, "sub_pairs": 0, "peak_pairs": 0, "bands": 0, "pair_budget": pair_budget,
             "memory_budget_bytes": pair_budget * PAIR_BYTES, "peak_bytes": 0, "split_pairs": 0}
    shadow = None
    if blocked_below is not None:
        shadow = (np.asarray(blocked_below, dtype=np.float64).reshape(len(beams), 3), reach_bias(positions))
    lanes = deposit_threads(pair_budget)
    if len(beams) and len(planes):
        chunks = ((band[tri_idx], beam_idx)
                  for band in _counted(receiver_bands(planes.positions, max(1, pair_budget // 4)), stats)
                  for beam_idx, tri_idx in candidate_pairs(beams, planes.positions[band],
                                                           min(pair_budget, DEPOSIT_CHUNK)))
        if lanes == 1:
            for tri_idx, beam_idx in chunks:
                done = deposit_pairs(beams, planes, beam_idx, tri_idx, flux, shadow, weights, tolerance,
                                     pair_budget, stats)
                stats["pairs"] += len(beam_idx)
                stats["sub_pairs"] += done
        else:
            def deposit(lane, beam_idx, tri_idx):
                return deposit_pairs(beams, planes, beam_idx, tri_idx, lane[0], shadow, weights, tolerance,
                                     pair_budget, lane[1])

            accumulators = [flux] + [type(flux)(width, height) for _ in range(lanes - 1)]
            lane_state = [(acc, {}) for acc in accumulators]
            pending, threads = [], _deposit_lanes(lanes - 1)  # lane 0 is this thread
            try:
                for index, (tri_idx, beam_idx) in enumerate(chunks):
                    lane = index % lanes
                    stats["pairs"] += len(beam_idx)
                    if lane == 0:
                        stats["sub_pairs"] += deposit(lane_state[0], beam_idx, tri_idx)
                        continue
                    pending.append(threads[lane - 1].submit(deposit, lane_state[lane], beam_idx, tri_idx))
                    while len(pending) > 2 * (lanes - 1):  # in flight: two chunks a lane at most (the budget)
                        stats["sub_pairs"] += pending.pop(0).result()
                while pending:
                    stats["sub_pairs"] += pending.pop(0).result()
            finally:
                for future in pending:  # an error: let no lane go on adding to an accumulator
                    future.cancel()
                for future in pending:
                    if not future.cancelled():
                        future.exception()
            for acc, lane_stats in lane_state:
                if acc is not flux:
                    flux.absorb(acc)
                stats["peak_pairs"] = max(stats["peak_pairs"], lane_stats.get("peak_pairs", 0))
                stats["split_pairs"] += lane_stats.get("split_pairs", 0)
    stats["threads"] = lanes
    stats["peak_bytes"] = stats["peak_pairs"] * PAIR_BYTES
    result = texel_means(planes, flux.result(), width, height, stats["pairs"])
    result.stats = stats
    return result


def deposit_threads(pair_budget=None):
    """Lanes depositing a receiver's pairs: the thread budget (``core.threads``) capped at
    ``DEPOSIT_THREADS``; 1 where the pairs in flight (two ``DEPOSIT_CHUNK`` chunks a lane) would
    exceed ``pair_budget``."""
    lanes = thread_budget(DEPOSIT_THREADS)
    if pair_budget is not None and lanes > 1 and 2 * lanes * DEPOSIT_CHUNK > pair_budget:
        return 1
    return lanes


def _deposit_lanes(count):
    """``count`` single-thread executors (the lanes after the caller's own), made once for the
    process: a lane's chunks run in the order given, one at a time, on its own accumulator."""
    with _lanes_lock:
        while len(_lanes) < count:
            _lanes.append(ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"caustic-deposit-{len(_lanes)}"))
        return _lanes[:count]


def _counted(bands, stats):
    for band in bands:
        stats["bands"] += 1
        yield band


def receiver_bands(triangles, size):
    """Rows of ``triangles`` (T, 3, 3) in spatial bands of at most ``size``: all of them in one
    band (their order kept) when they fit, else slices of their order along the axis of largest
    extent (then the next), so each band is a compact region of the receiver."""
    count = len(triangles)
    if count <= size:
        yield np.arange(count)
        return
    centre = triangles.mean(axis=1)
    spread = centre.max(axis=0) - centre.min(axis=0)
    major, minor = np.argsort(spread)[::-1][:2]
    strips = max(1, round(float(np.sqrt(count / size))))
    order = np.argsort(centre[:, major], kind="stable")
    for strip in np.array_split(order, strips):
        strip = strip[np.argsort(centre[strip, minor], kind="stable")]
        for first in range(0, len(strip), size):
            yield np.sort(strip[first:first + size])


def texel_means(planes, texel_flux, width, height, pairs=0):
    """``TexelIntegral`` from the flux landing in each texel (H·W,) W and the receiver's
    ``ReceiverPlanes``: patch areas Σ |triangle ∩ texel| · m2_per_texel, texels covered by
    less than ``MIN_COVERAGE`` of their square left 0 (``patch_areas``)."""
    area, covered = patch_areas(planes, width, height)
    texel_flux = np.where(covered, np.maximum(texel_flux, 0.0), 0.0)
    irradiance = np.divide(texel_flux, area, out=np.zeros_like(area), where=covered)
    return TexelIntegral(irradiance, np.where(covered, area, 0.0), float(texel_flux.sum()), pairs)


_PATCHES = {}  # the last few receivers' patch areas: {(W, H, texel corners, m² per texel): (area, covered)}
PATCH_CACHE_SIZE = 4


def patch_areas(planes, width, height):
    """(area (H·W,) m² of receiver surface in each texel, covered (H·W,) texels covered by more than
    ``MIN_COVERAGE`` of their square with area > 0) of ``ReceiverPlanes``; kept for the last
    ``PATCH_CACHE_SIZE`` receivers, keyed by their exact texel corners and m² per texel (the same
    receiver in every frame of an animation costs nothing after the first)."""
    key = (int(width), int(height), planes.texel_corners.tobytes(), planes.m2_per_texel.tobytes())
    if key in _PATCHES:
        return _PATCHES[key]
    surface = CoverageAccumulator(width, height)
    surface.add(planes.texel_corners, planes.m2_per_texel * np.sign(planes.texel_area))
    coverage = CoverageAccumulator(width, height)
    coverage.add(planes.texel_corners, np.sign(planes.texel_area))
    area = surface.result()
    covered = (coverage.result() > MIN_COVERAGE) & (area > 0.0)
    area.flags.writeable = covered.flags.writeable = False  # shared by every frame that asks
    while len(_PATCHES) >= PATCH_CACHE_SIZE:
        _PATCHES.pop(next(iter(_PATCHES)))
    _PATCHES[key] = (area, covered)
    return area, covered


@dataclass
class ReceiverPlanes:
    """The usable receiver triangles (non-zero surface and UV area), with their planes.

    index: (T',) rows of the input they came from. positions: (T', 3, 3) m.
    normal: (T', 3) unit plane normal, oriented with the sum of the corner shading normals;
    offset: (T',) c in n·x = c, m. to_texel: (T', 2, 3) and texel_origin: (T', 2), the
    affine map X = to_texel·x + texel_origin from the plane to texel units.
    texel_corners: (T', 3, 2) corners in texel units; texel_area: (T',) their signed area,
    texel²; m2_per_texel: (T',) surface area per unit texel area, m².
    corner_normals: (T', 3, 3) the corners' shading normals; smooth: (T',) True where they
    differ by more than ``FLAT_NORMALS`` (a smooth-shaded face; a flat-shaded one has three
    equal corner normals).
    """

    index: np.ndarray
    positions: np.ndarray
    normal: np.ndarray
    offset: np.ndarray
    to_texel: np.ndarray
    texel_origin: np.ndarray
    texel_corners: np.ndarray
    texel_area: np.ndarray
    m2_per_texel: np.ndarray
    corner_normals: np.ndarray
    smooth: np.ndarray

    def __len__(self):
        return len(self.index)


def receiver_planes(uv, positions, normals, width, height):
    """``ReceiverPlanes`` of triangles ``positions`` (T, 3, 3) with ``uv`` (T, 3, 2) on a W×H image."""
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3, 3)
    corners = np.asarray(uv, dtype=np.float64).reshape(-1, 3, 2) * np.array([width, height], dtype=np.float64)
    corner_normals = np.asarray(normals, dtype=np.float64).reshape(-1, 3, 3)
    shading = corner_normals.sum(axis=1)
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    cross = np.cross(e1, e2)
    area2 = np.linalg.norm(cross, axis=1)
    x1, x2 = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
    texel_area2 = x1[:, 0] * x2[:, 1] - x1[:, 1] * x2[:, 0]
    scale2 = np.maximum(np.sum(e1 * e1, axis=1), np.sum(e2 * e2, axis=1))
    lo, hi = corners.min(axis=1), corners.max(axis=1)
    on_image = np.all(hi > 0.0, axis=1) & (lo[:, 0] < width) & (lo[:, 1] < height)
    usable = (area2 > 1e-12 * scale2) & (area2 > 0.0) & (np.abs(texel_area2) > 1e-12) & on_image
    usable &= np.all(np.isfinite(p), axis=(1, 2)) & np.all(np.isfinite(corners), axis=(1, 2))
    index = np.flatnonzero(usable)
    p, corners, shading, corner_normals = p[index], corners[index], shading[index], corner_normals[index]
    e1, e2, cross, area2 = e1[index], e2[index], cross[index], area2[index]
    x1, x2, texel_area2 = x1[index], x2[index], texel_area2[index]

    normal = cross / area2[:, None]
    normal *= np.where(np.sum(normal * shading, axis=1) < 0.0, -1.0, 1.0)[:, None]
    axis_u = e1 / np.linalg.norm(e1, axis=1, keepdims=True)
    axis_v = np.cross(normal, axis_u)
    basis = np.stack([axis_u, axis_v], axis=1)  # (T, 2, 3) plane coordinates
    s1 = np.einsum("tij,tj->ti", basis, e1)
    s2 = np.einsum("tij,tj->ti", basis, e2)
    plane_edges = np.stack([s1, s2], axis=2)  # columns: edges in plane coordinates
    texel_edges = np.stack([x1, x2], axis=2)
    det = plane_edges[:, 0, 0] * plane_edges[:, 1, 1] - plane_edges[:, 0, 1] * plane_edges[:, 1, 0]
    inverse = np.stack([np.stack([plane_edges[:, 1, 1], -plane_edges[:, 0, 1]], axis=1),
                        np.stack([-plane_edges[:, 1, 0], plane_edges[:, 0, 0]], axis=1)], axis=1) / det[:, None, None]
    to_texel = np.einsum("tij,tjk,tkl->til", texel_edges, inverse, basis)
    origin = corners[:, 0] - np.einsum("tij,tj->ti", to_texel, p[:, 0])
    return ReceiverPlanes(index, p, normal, np.sum(normal * p[:, 0], axis=1), to_texel, origin,
                          corners, 0.5 * texel_area2, area2 / np.abs(texel_area2), corner_normals,
                          np.abs(corner_normals - corner_normals[:, :1]).max(axis=(1, 2), initial=0.0) > FLAT_NORMALS)


def deposit_pairs(beams, planes, beam_idx, tri_idx, flux, shadow=None, weights=(), tolerance=SPLIT_TOLERANCE,
                  pair_budget=None, stats=None):
    """Add the flux of beams ``beam_idx`` landing on triangles ``tri_idx`` (pairs, (n,)) into
    the ``CoverageAccumulator`` ``flux``, per unit light colour (W per texel). ``shadow``:
    (blocked_below (M, 3) m, bias m) or None: each pair's flux times its ``lit_factor``.
    ``weights``: centroid weights (see ``integrate_texels``); smooth-shaded triangles always get
    ``smooth_shading_weight``. ``tolerance``: sub-beams on tilted planes (``split_counts``); 0 or
    None: never split; split pairs go in chunks of at most ``pair_budget`` sub-beams (default:
    as many as there are pairs). ``stats``: a dict whose peak_pairs and split_pairs are updated.
    Returns the (sub-)beam, triangle pairs deposited."""
    counts = np.ones(len(beam_idx), dtype=np.int64)
    if tolerance:
        counts = split_counts(beams, planes, beam_idx, tri_idx, tolerance)
    plain = counts == 1
    budget = max(int(pair_budget or len(beam_idx)), 1)
    peak = len(beam_idx)
    _deposit_beams(beams, planes, beam_idx[plain], tri_idx[plain], None, flux, shadow, weights)
    done = int(plain.sum())
    for n in np.unique(counts[~plain]):
        sub = sub_triangles(int(n))  # (n², 3, 2)
        every = np.flatnonzero(counts == n)
        step = max(1, budget // len(sub))
        for first in range(0, len(every), step):
            rows = every[first:first + step]
            owner = np.repeat(rows, len(sub))
            corners = np.tile(sub, (len(rows), 1, 1))
            _deposit_beams(beams, planes, beam_idx[owner], tri_idx[owner], corners, flux, shadow, weights)
            done += len(owner)
            peak = max(peak, len(owner))
    if stats is not None:
        stats["peak_pairs"] = max(stats.get("peak_pairs", 0), peak)
        stats["split_pairs"] = stats.get("split_pairs", 0) + int((~plain).sum())
    return done


def _deposit_beams(beams, planes, beam_idx, tri_idx, sub, flux, shadow, weights):
    """``deposit_pairs`` for the (sub-)beams with corners ``sub`` (n, 3, 2) in their beam's β
    (None: the whole beams); a sub-beam carries its share 2·|sub| of the beam's flux, and its
    rays are the beam's (o, s linear in β), so nothing is approximated but the footprint's
    straight edges and uniform density on the smaller triangle."""
    if not len(beam_idx):
        return
    normal, offset = planes.normal[tri_idx], planes.offset[tri_idx]
    o, s, top = beams.offset[beam_idx], beams.slope[beam_idx], beams.top[beam_idx]  # (n, 3, 2): q_k(z) = o_k + z·s_k
    rise = _dot2(s, normal) + normal[:, None, 2]  # n·(s_k, 1) > 0: the ray meets the plane's front
    facing = rise - MIN_FACING
    above = _dot(top, normal) - offset[:, None]  # ≥ 0: the water point is in front
    power = beams.power[beam_idx]
    corners = _BETA if sub is None else sub
    if sub is None:
        o_k, s_k, rise_k, facing_k, above_k = o, s, rise, facing, above
    else:  # the sub-beams' corner rays (everything is linear in β)
        o_k, s_k = _linear_in_beta(o, sub), _linear_in_beta(s, sub)
        rise_k, facing_k, above_k = (_linear_in_beta(v, sub) for v in (rise, facing, above))
        power = power * np.abs(2.0 * polygon_areas(sub))
    some = (fold(np.maximum, facing_k) >= 0.0) & (fold(np.maximum, above_k) >= 0.0)
    whole = (fold(np.minimum, facing_k) >= 0.0) & (fold(np.minimum, above_k) >= 0.0)
    weigh = _Weights.make(beams, planes, beam_idx, tri_idx, s, weights)

    # Whole beams: the footprint is the triangle of the three corner rays' hits.
    rows = np.flatnonzero(whole)
    hits = _hits(o_k[rows], s_k[rows], normal[rows], offset[rows], rise_k[rows])
    beta = np.broadcast_to(corners, (len(power), 3, 2))
    if shadow is not None:
        power = power.copy()
        power[rows] *= lit_factor(beta[rows], hits[..., 2], shadow[0][beam_idx[rows]], shadow[1])
    texel = _to_texel(planes, tri_idx[rows], hits)
    sides = _edge_values(planes, tri_idx[rows], texel)  # (n, 3 edges, 3 corners)
    nearest = fold(np.minimum, fold(np.minimum, sides))
    farthest = fold(np.maximum, np.moveaxis(sides, 2, 1))  # (n, 3 edges): the corner deepest inside each
    inside = nearest >= 0.0
    straddle = ~inside & (fold(np.minimum, farthest) >= 0.0)  # else wholly outside an edge
    if weigh is not None:
        weigh.set_beta(rows, beta[rows])
    part = rows[inside]
    footprint = texel[inside]
    _deposit(planes, tri_idx[part], footprint, footprint, power[part], flux,
             None if sub is None else beta[part], _take(weigh, part),
             beams.vertex_ids[beam_idx[part]] if sub is None else None)
    rows, texel = rows[straddle], texel[straddle]
    _deposit(planes, tri_idx[rows], texel, _clip_to_triangle(planes, tri_idx[rows], texel), power[rows], flux,
             None if sub is None else beta[rows], _take(weigh, rows))

    # Beams cut by the plane's horizon or by the plane itself: clip in β, map, clip.
    rows = np.flatnonzero(some & ~whole)
    if not len(rows):
        return
    beta = beta[rows]
    for values in (facing[rows], above[rows]):
        beta = clip_polygons(beta, _linear_in_beta(values, beta))
    kept = np.maximum(2.0 * polygon_areas(beta), 0.0)  # fraction of the beam's (b₁, b₂) triangle (area ½)
    hits = _hits(_linear_in_beta(o[rows], beta), _linear_in_beta(s[rows], beta), normal[rows], offset[rows],
                 np.maximum(_linear_in_beta(rise[rows], beta), MIN_FACING))
    if shadow is not None:
        kept = kept * lit_factor(beta, hits[..., 2], shadow[0][beam_idx[rows]], shadow[1])
    texel = _to_texel(planes, tri_idx[rows], hits)
    if weigh is not None:
        weigh.set_beta(rows, beta)
    _deposit(planes, tri_idx[rows], texel, _clip_to_triangle(planes, tri_idx[rows], texel),
             beams.power[beam_idx[rows]] * kept, flux, beta, _take(weigh, rows))


def sub_triangles(n):
    """The n² congruent triangles (n², 3, 2) tiling the β triangle (0,0), (1,0), (0,1), each
    counter-clockwise like it."""
    out = []
    for i in range(n):
        for j in range(n - i):
            a, b, c = (i, j), (i + 1, j), (i, j + 1)
            out.append([a, b, c])
            if j < n - i - 1:
                out.append([(i + 1, j), (i + 1, j + 1), (i, j + 1)])
    return np.asarray(out, dtype=np.float64) / n


def split_counts(beams, planes, beam_idx, tri_idx, tolerance=SPLIT_TOLERANCE):
    """(n,) sub-beams per side for each pair: 1 on horizontal planes (footprints exact there),
    else the smallest k ≤ ``MAX_SPLIT`` with δ/k² ≤ tolerance, δ the largest distance (texels)
    between where an edge's middle ray meets the plane and the straight edge's middle (the
    first-order footprint's error; it falls as 1/k² with sub-beams of 1/k the size)."""
    counts = np.ones(len(beam_idx), dtype=np.int64)
    normal = planes.normal[tri_idx]
    rows = np.flatnonzero(np.abs(normal[:, 2]) < 1.0 - HORIZONTAL)
    if not len(rows) or not tolerance:
        return counts
    normal, offset, tri = normal[rows], planes.offset[tri_idx[rows]], tri_idx[rows]
    o, s = beams.offset[beam_idx[rows]], beams.slope[beam_idx[rows]]
    rise = _dot2(s, normal) + normal[:, None, 2]
    ends = _to_texel(planes, tri, _hits(o, s, normal, offset, np.maximum(rise, MIN_FACING)))
    mids = np.broadcast_to(_MIDDLES, (len(rows), 3, 2))
    middle = _to_texel(planes, tri, _hits(_linear_in_beta(o, mids), _linear_in_beta(s, mids), normal, offset,
                                          np.maximum(_linear_in_beta(rise, mids), MIN_FACING)))
    straight = 0.5 * (ends + np.roll(ends, -1, axis=1))  # middles of edges (0, 1), (1, 2), (2, 0)
    deviation = fold(np.maximum, np.hypot(*np.moveaxis(middle - straight, 2, 0)))
    with np.errstate(invalid="ignore"):
        k = np.ceil(np.sqrt(np.nan_to_num(deviation, nan=np.inf, posinf=np.inf) / tolerance))
    counts[rows] = np.clip(np.nan_to_num(k, nan=1.0, posinf=MAX_SPLIT), 1, MAX_SPLIT).astype(np.int64)
    return counts


_MIDDLES = np.array([[0.5, 0.0], [0.5, 0.5], [0.0, 0.5]])  # β of the middles of edges (0, 1), (1, 2), (2, 0)


@dataclass
class PolygonSites:
    """Where centroid weights are evaluated, one row per deposited polygon (a footprint clipped
    to its receiver triangle; a collapsed footprint's point, or its segment's middle):

    beam: (m,) rows of the ``beams`` integrated; triangle: (m,) rows of the receiver's input
    triangles; point: (m, 3) the polygon's centroid on the triangle's plane, m (water frame; for
    a polygon that crosses texels also points ½ texel from it, for the weight's gradient);
    barycentric: (m, 3) of that point in the triangle; direction: (m, 3) unit direction the
    light travels there (the beam's ray through its kept part's β centroid); texel: (m, 2) the
    centroid in texel units; surface_height: (m,) height of that ray's water point, m;
    path_length: (m,) the refracted path from the water to the point, (surface_height − z)/|d_z|,
    m (PHYSICS.md "Water as a medium": absorption is exp(−σ_t·path_length))."""

    beam: np.ndarray
    triangle: np.ndarray
    point: np.ndarray
    barycentric: np.ndarray
    direction: np.ndarray
    texel: np.ndarray
    surface_height: np.ndarray
    path_length: np.ndarray


def smooth_shading_weight(planes, sites, rows):
    """(m,) PHYSICS.md's smooth-shading weight w = max(0, n̂_s·(−d̂)) / (n_f·(−d̂)) at ``sites``
    (``rows``: their rows of ``planes``), n̂_s the normalised barycentric blend of the corner
    normals, n_f the plane normal; exactly 1 on flat-shaded triangles (three equal corner
    normals). A zero blend (opposite corner normals) keeps 1; the facet cosine is ≥ MIN_FACING
    wherever a footprint is deposited."""
    w = np.ones(len(rows))
    smooth = planes.smooth[rows]
    if not smooth.any():
        return w
    r = np.flatnonzero(smooth)
    blend = np.einsum("mk,mkd->md", sites.barycentric[r], planes.corner_normals[rows[r]])
    length = np.linalg.norm(blend, axis=1)
    toward = -sites.direction[r]
    facet = np.maximum(np.sum(planes.normal[rows[r]] * toward, axis=1), 0.0)
    cos_s = np.divide(np.sum(blend * toward, axis=1), length, out=facet.copy(), where=length > 1e-12)
    w[r] = np.divide(np.maximum(cos_s, 0.0), facet, out=np.ones(len(r)), where=facet > 0.0)
    return w


class _Weights:
    """Centroid weights of one group of pairs (rows of ``beam``, ``tri``): the product of
    ``smooth_shading_weight`` and the given functions f(``PolygonSites``) → (m,), evaluated at
    texel points, with the light's direction from the slopes ``s`` (n, 3, 2) at each pair's β
    centroid (``set_beta``)."""

    def __init__(self, planes, beam, tri, s, functions, top_z):
        self.planes, self.beam, self.tri, self.s, self.functions = planes, beam, tri, s, functions
        self.top_z = top_z  # (n, 3) heights of the beams' water corners, m
        self.centre = np.full((len(beam), 2), 1.0 / 3.0)
        self.rows = np.arange(len(beam))

    @classmethod
    def make(cls, beams, planes, beam, tri, s, functions):
        """None where nothing is weighted (flat-shaded triangles, no functions): bit for bit the
        unweighted deposit."""
        functions = tuple(functions or ())
        if not functions and not planes.smooth[tri].any():
            return None
        return cls(planes, beam, tri, s, functions, beams.top[beam, :, 2])

    def needs(self, local):
        """(m,) True for rows whose weight may differ from 1 (smooth-shaded, or any function)."""
        if self.functions:
            return np.ones(len(local), dtype=bool)
        return self.planes.smooth[self.tri[self.rows[local]]]

    def set_beta(self, rows, beta):
        self.centre[rows] = polygon_centroids(beta)

    def take(self, rows):
        out = object.__new__(_Weights)
        out.__dict__.update(self.__dict__)
        out.rows = self.rows[rows]
        return out

    def __call__(self, local, texel):
        """(m,) weights of the polygons ``local`` (rows of this view) at texel points (m, 2)."""
        row = self.rows[local]
        tri = self.tri[row]
        planes = self.planes
        c = planes.texel_corners[tri]
        e1, e2, rel = c[:, 1] - c[:, 0], c[:, 2] - c[:, 0], texel - c[:, 0]
        det = _cross2(e1, e2)
        safe = np.where(det != 0.0, det, 1.0)
        b1, b2 = _cross2(rel, e2) / safe, _cross2(e1, rel) / safe
        bary = np.stack([1.0 - b1 - b2, b1, b2], axis=1)
        point = np.einsum("mk,mkd->md", bary, planes.positions[tri])
        centre = self.centre[row][:, None, :]
        slope = _linear_in_beta(self.s[row], centre)[:, 0]
        toward = np.concatenate([slope, np.ones((len(row), 1))], axis=1)  # −d ∝ (s, 1)
        stretch = np.linalg.norm(toward, axis=1)  # 1/|d_z|
        toward /= stretch[:, None]
        surface = _linear_in_beta(self.top_z[row], centre)[:, 0]
        sites = PolygonSites(self.beam[row], planes.index[tri], point, bary, -toward, texel, surface,
                             np.maximum(surface - point[:, 2], 0.0) * stretch)
        w = smooth_shading_weight(planes, sites, tri)
        for function in self.functions:
            w = w * np.asarray(function(sites), dtype=np.float64).reshape(len(row))
        return np.where(np.isfinite(w), w, 0.0)


def _take(weigh, rows):
    return None if weigh is None else weigh.take(rows)


def polygon_centroids(points):
    """Area centroids (n, 2) of polygons (n, K, 2) (repeated corners allowed); a polygon of zero
    area gives the mean of its corners."""
    rel = points - points[:, :1]
    a, b = rel[:, 1:-1], rel[:, 2:]
    cross = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]  # (n, K−2) twice the fan areas
    total = cross.sum(axis=1)
    moment = np.sum(cross[..., None] * (a + b), axis=1) / 3.0
    safe = np.where(total != 0.0, total, 1.0)[:, None]
    centre = np.where((total != 0.0)[:, None], moment / safe, rel.mean(axis=1))
    return points[:, 0] + centre


def lit_factor(beta, z, heights, bias):
    """(n,) the uniform lit share of pairs: the mean over the kept β polygon (n, K, 2), or the
    beam's corners ``_BETA`` (3, 2), of w(β) = Σᵢ bᵢ(β)·[z(β) ≥ hᵢ − bias], with w evaluated at
    the polygon's corners (z (n, K): where their rays meet the plane, m; heights (n, 3) m) and
    averaged over its fan triangles by area (exact for w linear, i.e. z constant: a horizontal
    plane). For the beam's own corners it is ⅓ Σᵢ [zᵢ ≥ hᵢ − bias]; exactly 1 when nothing is
    blocked."""
    beta = np.broadcast_to(beta, z.shape + (2,))
    b = np.stack([1.0 - beta[..., 0] - beta[..., 1], beta[..., 0], beta[..., 1]], axis=-1)  # (n, K, 3)
    lit = z[..., None] >= heights[:, None, :] - bias  # (n, K, 3): corner i's light at polygon corner k
    w = np.sum(b * lit, axis=2)
    rel = beta - beta[:, :1]
    area = rel[:, 1:-1, 0] * rel[:, 2:, 1] - rel[:, 1:-1, 1] * rel[:, 2:, 0]  # (n, K−2) twice the fan areas
    mean = np.sum(area * (w[:, :1] + w[:, 1:-1] + w[:, 2:]), axis=1) / 3.0
    total = area.sum(axis=1)
    factor = np.divide(mean, total, out=w.mean(axis=1), where=total > 0.0)
    return np.where(lit.all(axis=(1, 2)), 1.0, np.clip(factor, 0.0, 1.0))


def _deposit(planes, tri, footprint, clipped, power, flux, beta=None, weigh=None, ids=None):
    """Spread ``power`` (n,) over each ``footprint`` (n, K, 2) texel polygon with uniform
    density and add the part inside ``clipped`` (the footprint ∩ triangle). Collapsed
    footprints: one that is a point puts it in the texel holding it (if the triangle holds it,
    half-open: once); one that is a segment spreads it along the segment as the uniform β
    density projects onto it (``_deposit_segments``; ``beta`` (n, K, 2) the footprint's
    barycentrics, the beam's corners if None). ``weigh``: a ``_Weights`` view of these rows or
    None: each polygon's deposit times its weight at the polygon's centroid (a point: there; a
    segment: its middle inside the triangle). ``ids``: (n, K) water vertex ids of the corners
    of footprints that are whole beams inside their triangles (so neighbours share edges:
    ``CoverageAccumulator.add_mesh``), or None."""
    if not len(tri):
        return
    area = polygon_areas(footprint)
    extent = _ptp(footprint).max(axis=1)
    point = extent <= TINY_EXTENT
    collapsed = (np.abs(area) <= COLLAPSED * extent * extent) & ~point
    flat = point | collapsed
    clipped_area = area if clipped is footprint else polygon_areas(clipped)  # the same: wholly inside
    ratio = np.divide(clipped_area, area, out=np.zeros_like(area), where=~flat)
    # Convex footprints keep 0 ≤ ratio ≤ 1 exactly; a footprint folded on a tilted plane
    # (first-order corners) may not: never deposit more than the beam carries, or less than 0.
    density = np.where(ratio > 1.0, np.divide(power, clipped_area, out=np.zeros_like(area), where=ratio > 1.0),
                       np.divide(power, area, out=np.zeros_like(area), where=~flat))
    density = np.where((ratio >= 0.0) & ~flat, density, 0.0)
    spread = np.flatnonzero(density != 0.0)
    if len(spread) and weigh is not None:
        weighted = weigh.needs(spread)
        _deposit_weighted(clipped[spread[weighted]], density[spread[weighted]], spread[weighted], weigh, flux)
        spread = spread[~weighted]
    if len(spread):
        poly = clipped[spread]
        cell = np.floor(fold(np.minimum, poly))
        alone = np.all(cell == np.floor(fold(np.maximum, poly)), axis=1)  # inside one texel: no splitting
        alone &= np.all((cell >= 0.0) & (cell < [flux.width, flux.height]), axis=1)
        index = (cell[alone, 1] * flux.width + cell[alone, 0]).astype(np.int64)
        flux.add_cells(index, density[spread[alone]] * clipped_area[spread[alone]])
        if ids is None:
            flux.add(poly[~alone], density[spread[~alone]])
        else:  # edges shared with neighbouring footprints go once: |tri| · 1e-16 apart from ``add``
            flux.add_mesh(poly[~alone], density[spread[~alone]], ids[spread[~alone]])
    if point.any():
        rows = np.flatnonzero(point)
        centre = footprint[rows].mean(axis=1)
        held = _point_inside(planes, tri[rows], centre)
        rows, centre = rows[held], centre[held]
        flux.add_points(centre, power[rows] if weigh is None else power[rows] * weigh(rows, centre))
    if collapsed.any():
        rows = np.flatnonzero(collapsed)
        beta = np.broadcast_to(_BETA, (len(rows), 3, 2)) if beta is None else beta[rows]
        _deposit_segments(planes, tri[rows], footprint[rows], beta, power[rows], flux, _take(weigh, rows))


def _deposit_weighted(poly, density, rows, weigh, flux, budget=1_000_000):
    """Polygons (n, K, 2) of uniform ``density`` (n,) times a weight w. Inside one texel: the
    polygon's flux times w at its centroid (exact for w linear). Across texels: w linearised
    over the polygon (its value at the centroid, its gradient by central differences ½ texel away: the
    error is second order in the polygon's size) and integrated exactly in every texel
    (``LinearCoverageAccumulator.add_linear``); where that linear w would turn negative at a
    corner (a terminator crossing the polygon), or ``flux`` takes no linear densities, the
    polygon is cut at texel lines and each piece gets density·|piece|·w(piece centroid)."""
    if not len(rows):
        return
    size = np.array([flux.width - 1, flux.height - 1])
    lo, hi = np.floor(fold(np.minimum, poly)), np.floor(fold(np.maximum, poly))
    alone = np.all(lo == hi, axis=1) & np.all((lo >= 0) & (lo <= size), axis=1)  # inside one texel: no cutting
    if alone.any():
        one = np.flatnonzero(alone)
        w = weigh(rows[one], polygon_centroids(poly[one]))
        cell = lo[one].astype(np.int64)
        flux.add_cells(cell[:, 1] * flux.width + cell[:, 0], density[one] * polygon_areas(poly[one]) * w)
        many = np.flatnonzero(~alone)
        poly, density, rows, lo, hi = poly[many], density[many], rows[many], lo[many], hi[many]
    if len(rows) and hasattr(flux, "add_linear"):
        centre = polygon_centroids(poly)
        steps = [[0.0, 0.0], [0.5, 0.0], [-0.5, 0.0], [0.0, 0.5], [0.0, -0.5]]  # central differences
        w = weigh(np.tile(rows, 5), np.concatenate([centre + step for step in steps])).reshape(5, len(rows))
        w0, gx, gy = w[0], w[1] - w[2], w[3] - w[4]
        offset = w0 - gx * centre[:, 0] - gy * centre[:, 1]
        corner = offset[:, None] + gx[:, None] * poly[..., 0] + gy[:, None] * poly[..., 1]
        linear = fold(np.minimum, corner) >= 0.0
        flux.add_linear(poly[linear], density[linear], offset[linear], gx[linear], gy[linear])
        cut = np.flatnonzero(~linear)
        poly, density, rows, lo, hi = poly[cut], density[cut], rows[cut], lo[cut], hi[cut]
    if not len(rows):
        return
    lo = np.clip(lo, 0, size).astype(np.int64)
    hi = np.clip(hi, 0, size).astype(np.int64)
    cells = (hi[:, 0] - lo[:, 0] + 1) * (hi[:, 1] - lo[:, 1] + 1)
    for a, b in chunks_by_weight(cells, budget):
        owner, cx, cy = expand_boxes(lo[a:b, 0], lo[a:b, 1], hi[a:b, 0], hi[a:b, 1])
        owner = owner + a
        corner = np.stack([cx, cy], axis=1).astype(np.float64)
        piece = poly[owner] - corner[:, None, :]
        for axis in (0, 1):
            piece = clip_polygons(piece, piece[..., axis])
            piece = clip_polygons(piece, 1.0 - piece[..., axis])
        area = polygon_areas(piece)
        keep = np.flatnonzero(area != 0.0)
        if not len(keep):
            continue
        owner, corner = owner[keep], corner[keep]
        w = weigh(rows[owner], polygon_centroids(piece[keep]) + corner)
        flux.add_cells(cy[keep] * flux.width + cx[keep], density[owner] * area[keep] * w)


def _deposit_segments(planes, tri, footprint, beta, power, flux, weigh=None):
    """Footprints collapsed onto a segment (a caustic line on the plane): the uniform density
    over β pushed onto the line. Each fan triangle (0, k, k+1) of the footprint is a collinear
    triple whose share of the flux is its share of the β polygon's area, spread as a triangular
    ("tent") density between its outer corners peaking at the middle one — the exact limit of a
    uniform triangle flattened onto a line. The line is clipped to the receiver triangle and
    split at texel boundaries; each piece gets the tents' mass between its ends."""
    count, corners = footprint.shape[:2]
    reach, first, last = np.full(count, -1.0), np.zeros(count, np.int64), np.zeros(count, np.int64)
    for a in range(corners):  # the farthest pair of corners spans the line (a handful of corners)
        for b in range(a + 1, corners):
            length = np.hypot(*(footprint[:, b] - footprint[:, a]).T)
            better = length > reach
            reach, first, last = np.where(better, length, reach), np.where(better, a, first), np.where(better, b, last)
    rows = np.arange(count)
    origin = footprint[rows, first]
    along = (footprint[rows, last] - origin) / reach[:, None]
    t = np.sum((footprint - origin[:, None]) * along[:, None], axis=2)  # (n, K) along the line
    tents, shares = [], []
    for k in range(1, corners - 1):
        triple = np.stack([t[:, 0], t[:, k], t[:, k + 1]], axis=1)
        lo, hi = triple.min(axis=1), triple.max(axis=1)
        tents.append((lo, triple.sum(axis=1) - lo - hi, hi))
        shares.append(np.abs(_cross(beta[:, 0], beta[:, k], beta[:, None, k + 1])[:, 0]))
    shares = np.stack(shares, axis=1)
    shares /= np.maximum(shares.sum(axis=1, keepdims=True), 1e-300)

    # The part of the line [0, reach] inside the receiver triangle (Liang–Barsky).
    t0, t1 = np.zeros(count), reach.copy()
    corners_tri = planes.texel_corners[tri]
    orient = np.sign(planes.texel_area[tri])
    for a, b in _TRIANGLE_EDGES:  # inside: orient·(B − A) × (origin + t·along − A) ≥ 0, linear in t
        edge = corners_tri[:, b] - corners_tri[:, a]
        at0 = orient * _cross2(edge, origin - corners_tri[:, a])
        slope = orient * _cross2(edge, along)
        cut = np.divide(-at0, slope, out=np.zeros_like(at0), where=slope != 0.0)
        t0 = np.where(slope > 0.0, np.maximum(t0, cut), t0)
        t1 = np.where(slope < 0.0, np.minimum(t1, cut), t1)
        t1 = np.where((slope == 0.0) & (at0 < 0.0), -1.0, t1)
    live = np.flatnonzero(t1 > t0)
    start = origin[live] + t0[live, None] * along[live]
    end = origin[live] + t1[live, None] * along[live]
    for owner, cell, pa, pb in split_segments(start, end, flux.width, flux.height):
        row = live[owner]
        ta = np.sum((pa - origin[row]) * along[row], axis=1)
        tb = np.sum((pb - origin[row]) * along[row], axis=1)
        lo_t, hi_t = np.minimum(ta, tb), np.maximum(ta, tb)
        mass = np.zeros(len(row))
        for k, (lo, mid, hi) in enumerate(tents):
            mass += shares[row, k] * (_tent_cdf(hi_t, lo[row], mid[row], hi[row])
                                      - _tent_cdf(lo_t, lo[row], mid[row], hi[row]))
        if weigh is not None:  # each piece weighted at its middle
            mass = mass * weigh(row, 0.5 * (pa + pb))
        flux.add_cells(cell, power[row] * mass)


def _cross2(a, b):
    """a × b for (n, 2) vectors."""
    return a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]


def _tent_cdf(t, lo, mid, hi):
    """Cumulative share at t of the triangular density on [lo, hi] peaking at mid."""
    width = hi - lo
    with np.errstate(divide="ignore", invalid="ignore"):
        rising = (t - lo) ** 2 / (width * (mid - lo))
        falling = 1.0 - (hi - t) ** 2 / (width * (hi - mid))
    inner = np.where(t < mid, rising, falling)
    return np.where(t <= lo, 0.0, np.where(t >= hi, 1.0, np.clip(np.nan_to_num(inner), 0.0, 1.0)))


def _linear_in_beta(corner_values, beta):
    """Values (n, 3[, D]) given at the beam's corners, linear in β, at points beta (n, K, 2):
    (n, K[, D])."""
    v = corner_values
    b1, b2 = beta[..., 0], beta[..., 1]
    if v.ndim == 3:
        b1, b2 = b1[..., None], b2[..., None]
    return v[:, None, 0] + b1 * (v[:, None, 1] - v[:, None, 0]) + b2 * (v[:, None, 2] - v[:, None, 0])


def _hits(o, s, normal, offset, rise):
    """Where rays (o + z·s, z) (o, s: (n, K, 2)) meet their planes n·x = c, (n, K, 3) m:
    at z* = (c − n·(o, 0)) / n·(s, 1), with ``rise`` = n·(s, 1) ≥ MIN_FACING (n, K)."""
    z = (offset[:, None] - _dot2(o, normal)) / rise
    return np.concatenate([o + z[..., None] * s, z[..., None]], axis=2)


def _dot2(vectors, normal):
    """n.xy·v for vectors (n, K, 2) and normals (n, 3): (n, K)."""
    return vectors[..., 0] * normal[:, None, 0] + vectors[..., 1] * normal[:, None, 1]


def _dot(vectors, normal):
    """n·v for vectors (n, K, 3) and normals (n, 3): (n, K)."""
    n = normal[:, None, :]
    return vectors[..., 0] * n[..., 0] + vectors[..., 1] * n[..., 1] + vectors[..., 2] * n[..., 2]


def _to_texel(planes, tri, points):
    """Points (n, K, 3) on triangle ``tri``'s plane in its texel coordinates (n, K, 2)."""
    m, o = planes.to_texel[tri], planes.texel_origin[tri]
    return np.stack([_dot(points, m[:, 0]) + o[:, None, 0], _dot(points, m[:, 1]) + o[:, None, 1]], axis=2)


def _cross(a, b, points):
    """(b − a) × (points − a) for edges a, b (n, 2) and points (n, K, 2)."""
    e = b - a
    return e[:, None, 0] * (points[..., 1] - a[:, None, 1]) - e[:, None, 1] * (points[..., 0] - a[:, None, 0])


_TRIANGLE_EDGES = ((0, 1), (1, 2), (2, 0))


def _edge_values(planes, tri, points):
    """(n, 3, K): for each edge of triangle ``tri``, ≥ 0 where a point (n, K, 2) is on its inner side."""
    corners = planes.texel_corners[tri]
    orient = np.sign(planes.texel_area[tri])[:, None]
    return np.stack([orient * _cross(corners[:, a], corners[:, b], points) for a, b in _TRIANGLE_EDGES], axis=1)


def _clip_to_triangle(planes, tri, polygons):
    """Polygons (n, K, 2) clipped to their triangles (texel units)."""
    corners = planes.texel_corners[tri]
    orient = np.sign(planes.texel_area[tri])[:, None]
    for a, b in _TRIANGLE_EDGES:
        polygons = clip_polygons(polygons, orient * _cross(corners[:, a], corners[:, b], polygons))
    return polygons


def _point_inside(planes, tri, points):
    """Points (n, 2) in their triangles, half-open so that a point on an edge shared by two
    triangles counts once: each edge is evaluated from its lexicographically first corner
    (the same rounding in both triangles) and a point on it belongs to one side only."""
    corners = planes.texel_corners[tri]
    orient = np.sign(planes.texel_area[tri])
    inside = np.ones(len(tri), dtype=bool)
    for a, b in _TRIANGLE_EDGES:
        ca, cb = corners[:, a], corners[:, b]
        forward = (ca[:, 0] < cb[:, 0]) | ((ca[:, 0] == cb[:, 0]) & (ca[:, 1] < cb[:, 1]))
        u = np.where(forward[:, None], ca, cb)
        v = np.where(forward[:, None], cb, ca)
        side = orient * np.where(forward, 1.0, -1.0)
        value = _cross(u, v, points[:, None, :])[:, 0]
        inside &= (side * value > 0.0) | ((value == 0.0) & (side > 0.0))
    return inside


def candidate_pairs(beams, triangles, pair_budget=200_000):
    """Chunks of (beam index, triangle index) pairs whose bounding boxes meet.

    triangles: (T, 3, 3) corners, m. Triangles are binned like the point kernel's receiver
    points: cells of a grid sheared along the flat-water refraction direction (so oblique
    beams stay compact), in height slabs; each beam lists the cells its cross-sections
    cover in each slab, each triangle the cells its part in the slab covers. Pairs met in
    several cells count once; each is then kept only if the beam's box over the triangle's
    heights meets the triangle's box.
    """
    grid = _TriangleGrid(beams, np.asarray(triangles, dtype=np.float64))
    if grid.empty:
        return
    yield from grid.pairs(pair_budget)


class _TriangleGrid:
    """Receiver triangles binned in (height slab, sheared xy cell)."""

    def __init__(self, beams, triangles):
        self.beams, self.triangles = beams, triangles
        flat = beams.flat_direction
        self.shear = flat[:2] / min(flat[2], -1e-6)  # xy drift per metre of height
        self.beam_top = beams.top[:, :, 2].max(axis=1)
        z = triangles[:, :, 2]
        self.z_lo, self.z_hi = z.min(axis=1), np.minimum(z.max(axis=1), self.beam_top.max())
        self.usable = np.flatnonzero(self.z_lo <= self.z_hi)
        self.empty = not len(self.usable)
        if self.empty:
            return
        self.bottom = float(self.z_lo[self.usable].min())
        depth = float(self.z_hi[self.usable].max()) - self.bottom
        self.box_lo, self.box_hi = fold(np.minimum, triangles[:, :, :2]), fold(np.maximum, triangles[:, :, :2])
        self.few = len(self.usable) <= FEW_TRIANGLES
        if self.few:  # every pair is tested (``_every_pair``): no grid
            self.pad = 1e-9 * max(float(np.abs(triangles[self.usable]).max()), float(np.abs(beams.top).max()), 1.0)
            return
        sheared = triangles[:, :, :2] - z[..., None] * self.shear

        beam_size = float(np.median(_ptp(beams.top[:, :, :2]).max(axis=1)))
        tan = beams.slope - self.shear
        spread = float(np.median(_ptp(tan).max(axis=1) + fold(np.maximum, np.abs(tan)).max(axis=1)))
        used = sheared[self.usable]
        self.origin = used.min(axis=(0, 1))
        extent = used.max(axis=(0, 1)) - self.origin
        tri_size = float(np.median(_ptp(used).max(axis=1)))
        self.cell = _best_cell_size(beam_size, len(beams), tri_size, len(self.usable), extent)
        self.slabs = int(np.clip(np.ceil(depth * spread / max(beam_size, self.cell)), 1, 64))
        self.slab_height = max(depth / self.slabs, 1e-12)
        self.cells = np.maximum(np.ceil(extent / self.cell), 1).astype(np.int64)
        while self.cells.prod() * self.slabs > 1 << 26:  # keep cell ids and memory sane
            self.cell *= 2.0
            self.cells = np.maximum(np.ceil(extent / self.cell), 1).astype(np.int64)
        self.pad = 1e-9 * max(float(np.abs(used).max()), float(np.abs(beams.top).max()), self.cell)
        tri, keys = self._triangle_cells()
        order = np.argsort(keys, kind="stable")
        self.sorted_keys, self.sorted_tri = keys[order], tri[order]

    def _slab_range(self, z_lo, z_hi):
        first = np.floor((z_lo - self.bottom) / self.slab_height).astype(np.int64)
        last = np.floor((z_hi - self.bottom) / self.slab_height).astype(np.int64)
        return np.clip(first, 0, self.slabs - 1), np.clip(last, 0, self.slabs - 1)

    def _cell_box(self, lo, hi):
        lo = np.floor((lo - self.pad - self.origin) / self.cell).astype(np.int64)
        hi = np.floor((hi + self.pad - self.origin) / self.cell).astype(np.int64)
        return np.maximum(lo, 0), np.minimum(hi, self.cells - 1)

    def _triangle_cells(self):
        """(triangle, cell key) for every slab each usable triangle reaches, from the sheared
        box of its part inside the slab."""
        t = self.usable
        first, last = self._slab_range(self.z_lo[t], self.z_hi[t])
        owner, rank = expand_ranges(last - first + 1)
        tri, slab = t[owner], first[owner] + rank
        z0 = self.bottom + slab * self.slab_height
        z1 = np.where(slab == self.slabs - 1, np.inf, z0 + self.slab_height)
        z0 = np.where(slab == 0, -np.inf, z0)
        corners = self.triangles[tri]  # (n, 3, 3)
        part = corners[:, :, :2] - corners[:, :, 2:] * self.shear
        heights = corners[:, :, 2]
        for sign, bound in ((1.0, z0), (-1.0, z1)):  # z ≥ z0, then z ≤ z1
            values = sign * (heights - np.where(np.isfinite(bound), bound, 0.0)[:, None])
            values = np.where(np.isfinite(bound)[:, None], values, 1.0)
            both = clip_polygons(np.concatenate([part, heights[..., None]], axis=2), values)
            part, heights = both[..., :2], both[..., 2]
        lo, hi = self._cell_box(fold(np.minimum, part), fold(np.maximum, part))
        sub, cx, cy = expand_boxes(lo[:, 0], lo[:, 1], hi[:, 0], hi[:, 1])
        meets = self._cells_meet(part, sub, cx, cy)
        sub, cx, cy = sub[meets], cx[meets], cy[meets]
        return tri[sub], (slab[sub] * self.cells[1] + cy) * self.cells[0] + cx

    def _cells_meet(self, polygons, owner, cx, cy):
        """Whether cell (cx, cy) may meet convex polygon ``polygons[owner]`` (sheared xy): no
        polygon edge has the whole (padded) cell on its outer side (with the box test done
        by the caller, this is the separating-axis test)."""
        orient = np.where(polygon_areas(polygons) < 0.0, -1.0, 1.0)[owner]
        corner = self.origin + np.stack([cx, cy], axis=1) * self.cell  # the cell's low corner
        meets = np.ones(len(owner), dtype=bool)
        count = polygons.shape[1]
        for k in range(count):  # a handful of edges
            a, b = polygons[owner, k], polygons[owner, (k + 1) % count]
            e = (b - a) * orient[:, None]
            # max over the cell's corners of e × (corner − a): take each axis at its best end
            best = (e[:, 0] * (corner[:, 1] - a[:, 1] + np.where(e[:, 0] > 0.0, self.cell, 0.0))
                    - e[:, 1] * (corner[:, 0] - a[:, 0] + np.where(e[:, 1] < 0.0, self.cell, 0.0)))
            meets &= best >= -self.pad * (np.abs(e).sum(axis=1) + 1.0)
        return meets

    def _beam_cells(self, start, stop):
        """(beam index, cell key) for beams[start:stop] in every slab they reach."""
        top = self.beam_top[start:stop]
        slabs = np.arange(self.slabs)
        z0 = np.broadcast_to(self.bottom + slabs * self.slab_height, (len(top), self.slabs))
        z1 = np.minimum(z0 + self.slab_height, top[:, None])
        live = z1 >= z0
        beam, slab = np.nonzero(live)
        beam_abs = start + beam
        corners = np.concatenate([self.beams.cross_section(z[live], rows=beam_abs) - z[live, None, None] * self.shear
                                  for z in (z0, z1)], axis=1)
        lo, hi = self._cell_box(fold(np.minimum, corners), fold(np.maximum, corners))
        sub, cx, cy = expand_boxes(lo[:, 0], lo[:, 1], hi[:, 0], hi[:, 1])
        return beam_abs[sub], (slab[sub] * self.cells[1] + cy) * self.cells[0] + cx

    def pairs(self, pair_budget):
        if self.few:
            yield from self._every_pair(pair_budget)
            return
        count = len(self.beams)
        step = max(1, pair_budget // (4 * self.slabs))
        tri_count = len(self.triangles)
        for start in range(0, count, step):
            beam, keys = self._beam_cells(start, min(start + step, count))
            lo = np.searchsorted(self.sorted_keys, keys, side="left")
            hi = np.searchsorted(self.sorted_keys, keys, side="right")
            for a, b in chunks_by_weight(hi - lo, 8 * pair_budget):
                owner, rank = expand_ranges(hi[a:b] - lo[a:b])
                pair = np.unique(beam[a:b][owner] * tri_count + self.sorted_tri[lo[a:b][owner] + rank])
                beam_idx, tri_idx = np.divmod(pair, tri_count)
                keep = self._boxes_meet(beam_idx, tri_idx)
                beam_idx, tri_idx = beam_idx[keep], tri_idx[keep]
                for first in range(0, len(beam_idx), pair_budget):
                    yield beam_idx[first:first + pair_budget], tri_idx[first:first + pair_budget]

    def _every_pair(self, pair_budget):
        """A receiver of a few triangles (a floor, a wall): every beam against each usable triangle
        by ``_beams_meet``, ``BOX_CHUNK`` beams at a time, in the binned path's order (by beam,
        then triangle), in chunks of at most ``pair_budget`` pairs."""
        held, size = [], 0
        for start in range(0, len(self.beams), BOX_CHUNK):
            rows = slice(start, min(start + BOX_CHUNK, len(self.beams)))
            boxes = {}  # the beams' boxes over each height range met (a floor's two triangles share one)
            meets = np.stack([self._beams_meet(t, rows, boxes) for t in self.usable], axis=1)  # (n, T')
            beam_idx, which = np.nonzero(meets)
            held.append((start + beam_idx, self.usable[which]))
            size += len(beam_idx)
            if size >= pair_budget or start + BOX_CHUNK >= len(self.beams):
                beam_idx, tri_idx = (np.concatenate(v) for v in zip(*held))
                whole = size - size % pair_budget if start + BOX_CHUNK < len(self.beams) else size
                for first in range(0, whole, pair_budget):
                    stop = min(first + pair_budget, whole)
                    yield beam_idx[first:stop], tri_idx[first:stop]
                held, size = [(beam_idx[whole:], tri_idx[whole:])], size - whole

    def _beams_meet(self, t, rows, boxes):
        """``_boxes_meet`` of beams ``rows`` (a slice) with the one triangle ``t``: (n,) bool.
        boxes: {(z_lo, z_hi): the beams' xy boxes over that height range and where it is not
        empty}, filled here and shared by the triangles of one chunk of beams."""
        key = (float(self.z_lo[t]), float(self.z_hi[t]))
        if key not in boxes:
            z_lo, top = self.z_lo[t], self.beam_top[rows]
            offset, slope = self.beams.offset[rows], self.beams.slope[rows]
            low = offset + slope * z_lo
            if self.z_hi[t] == z_lo:  # a level triangle: where the range is not empty both heights are z_lo
                boxes[key] = (fold(np.minimum, low), fold(np.maximum, low), top >= z_lo)
            else:
                z_hi = np.minimum(self.z_hi[t], top)
                corners = np.concatenate([low, offset + slope * z_hi[:, None, None]], axis=1)
                boxes[key] = (fold(np.minimum, corners), fold(np.maximum, corners), z_lo <= z_hi)
        lo, hi, live = boxes[key]
        meet = live.copy()
        meet &= (hi[:, 0] >= self.box_lo[t, 0] - self.pad) & (hi[:, 1] >= self.box_lo[t, 1] - self.pad)
        meet &= (lo[:, 0] <= self.box_hi[t, 0] + self.pad) & (lo[:, 1] <= self.box_hi[t, 1] + self.pad)
        shadow = self.triangles[t, :, :2]
        orient = -1.0 if polygon_areas(shadow[None])[0] < 0.0 else 1.0
        for a, b in _TRIANGLE_EDGES:  # the separating axes of the triangle's xy shadow
            e = (shadow[b] - shadow[a]) * orient
            best = (e[0] * ((hi[:, 1] if e[0] > 0.0 else lo[:, 1]) - shadow[a, 1])
                    - e[1] * ((hi[:, 0] if e[1] < 0.0 else lo[:, 0]) - shadow[a, 0]))
            meet &= best >= -self.pad * (np.abs(e).sum() + 1.0)
        return meet

    def _boxes_meet(self, beam_idx, tri_idx):
        """The beam's xy box between the triangle's lowest height and min(its highest, the
        beam's top) meets the triangle's xy box."""
        z_lo = self.z_lo[tri_idx]
        z_hi = np.minimum(self.z_hi[tri_idx], self.beam_top[beam_idx])
        corners = np.concatenate([self.beams.cross_section(z_lo, rows=beam_idx),
                                  self.beams.cross_section(z_hi, rows=beam_idx)], axis=1)
        lo, hi = fold(np.minimum, corners), fold(np.maximum, corners)
        meet = (z_lo <= z_hi)
        meet &= np.all(hi >= self.box_lo[tri_idx] - self.pad, axis=1)
        meet &= np.all(lo <= self.box_hi[tri_idx] + self.pad, axis=1)
        # Separating axes of the triangle's xy shadow (its hits lie in it and in the beam's box).
        shadow = self.triangles[tri_idx, :, :2]
        orient = np.where(polygon_areas(shadow) < 0.0, -1.0, 1.0)
        for a, b in _TRIANGLE_EDGES:
            e = (shadow[:, b] - shadow[:, a]) * orient[:, None]
            best = (e[:, 0] * (np.where(e[:, 0] > 0.0, hi[:, 1], lo[:, 1]) - shadow[:, a, 1])
                    - e[:, 1] * (np.where(e[:, 1] < 0.0, hi[:, 0], lo[:, 0]) - shadow[:, a, 0]))
            meet &= best >= -self.pad * (np.abs(e).sum(axis=1) + 1.0)
        return meet


def _ptp(a):
    """Range over axis 1 of (n, K, ...)."""
    return fold(np.maximum, a) - fold(np.minimum, a)


def _best_cell_size(beam_size, beam_count, tri_size, tri_count, extent):
    """Cell edge (m) minimising the binning work: beam keys, triangle keys and raw pairs."""
    area = max(float(np.prod(np.maximum(extent, max(beam_size, 1e-9)))), 1e-18)
    base = max(beam_size, 1e-9)
    sizes = base * 2.0 ** np.arange(-2, 16)
    sizes = sizes[sizes <= max(2.0 * float(extent.max()), base)]
    beam_keys = beam_count * (beam_size / sizes + 1.0) ** 2
    tri_keys = tri_count * (tri_size / sizes + 1.0) ** 2
    raw_pairs = beam_keys * tri_keys * sizes**2 / area
    return float(sizes[np.argmin(beam_keys + tri_keys + 2.0 * raw_pairs)])

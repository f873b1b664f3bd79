"""Shadows in the caustics: occluders above the water, underwater objects, shadow culling.

Three mechanisms (Barczak & Olano §3.4 and the issue), all in the water frame (m, +z up):

1. **Above the water** (``vertex_light_visibility``): a ray from each water vertex towards
   the light against the occluders' triangles (``raycast.TriangleBVH``) gives a visibility
   0 or 1 per vertex. ``beams.build_beams(..., light_weights=visibility)`` turns it into
   beam flux: Φ is the mean of the corners' weighted flux, so a beam with k of 3 corners
   shadowed keeps (3 − k)/3 of its flux, spread uniformly over its cross-section. The
   shadow's outline on a receiver is thereby a ramp about one water triangle wide (the
   tests measure it), and light refracted by lit water into the region under the occluder
   is kept, which is what makes the shadow irregular.
2. **Skip test** (the paper's §5 suggestion, ``occluders_overlap_water_in_light_space``):
   bounding boxes of the water's and each occluder's projections along the light, and the
   occluder on the light's side of some water; where nothing overlaps no ray is cast.
3. **Under the water** (``UnderwaterShadowMap``): every underwater surface (receivers, the
   underwater part of occluders) blocks refracted light to what lies behind it along the
   flat-water refraction direction d_flat (an approximation: each beam's own direction
   varies with the waves). A height map over the plane z = z_ref (the water's top) in
   coordinates sheared along d_flat stores the highest underwater surface of each texel; a
   point is lit when it is not below it (see the class for the exact layout).
   ``refracted_reach`` is the alternative measured against it (tests/test_shadows.py): each
   beam corner's own refracted ray is cast (one first-hit ray per water vertex and underwater
   object), and a point gets the barycentric share of the corners whose rays reach its height
   before meeting another object; on moving water its shadows are 3.7–6.5× closer to the reference.
4. **Hierarchical shadow culling** (``shadow_cull``): per node of ``hierarchy.BeamHierarchy``
   the shadowed fraction of its water area; leaves above the tolerance S_min lose all
   their beams, subtrees that cannot hold such a leaf are not tested further.
"""

from dataclasses import dataclass, field

import numpy as np

from ..light.beams import canonical_vertex_ids
from ..light.lights import SUN
from ..ranges import chunks_by_weight, expand_boxes
from .raycast import TriangleBVH

S_MIN = 0.65  # the paper's shadowing tolerance (§4)
# Light visibility rays start this fraction of the scene's size past their water vertex: Blender's float32
# coordinates leave a wall ~1e-7 of the scene's size off the water vertices it stands on (a pool's edge),
# which a ray toward the light meets up to 1/|l·n| farther on (grazing on the wall).
SELF_HIT = 1e-5
MAX_MAP_SIZE = 4096  # texels per side of the underwater shadow map (at most)
DEFAULT_TEXEL = 0.01  # m
EMPTY = -np.inf  # stored height of texels no underwater surface covers (GPU: -FLT_MAX)
BIAS_CONST = 0.05  # texels of height: a point this close below the stored surface is still lit
BIAS_SLOPE = 0.25  # texels of height per unit of surface slope |∇z| (facets of curved surfaces)
MAX_SLOPE = 20.0  # slopes beyond this (surfaces almost along d_flat) count as this steep
_RASTER_BUDGET = 4_000_000  # (triangle, texel) pairs rasterised at once


# ---------------------------------------------------------------------- geometry helpers
def occluder_triangles(occluders):
    """Triangles (T, 3, 3) of occluders: ``OccluderMesh``-like objects (``vertices`` (V, 3),
    ``triangles`` (T, 3)), ``ReceiverMesh``-like ones (``positions`` (T, 3, 3)) or arrays of
    triangle corners (T, 3, 3), m."""
    parts = [_corners(o) for o in occluders]
    return np.concatenate(parts) if parts else np.zeros((0, 3, 3))


def _corners(item):
    if hasattr(item, "positions"):  # a ReceiverMesh: corners already
        return np.asarray(item.positions, dtype=np.float64).reshape(-1, 3, 3)
    if hasattr(item, "vertices") and hasattr(item, "triangles"):
        vertices = np.asarray(item.vertices, dtype=np.float64).reshape(-1, 3)
        return vertices[np.asarray(item.triangles, dtype=np.int64).reshape(-1, 3)]
    return np.asarray(item, dtype=np.float64).reshape(-1, 3, 3)


def _to_light(light):
    """Unit vector to a sun (3,)."""
    v = -np.asarray(light.direction, dtype=np.float64)
    return v / max(float(np.linalg.norm(v)), 1e-300)


# ---------------------------------------------------------------------- skip test
def occluder_overlaps(water_vertices, occluders, light):
    """(K,) True for each occluder that may shadow some water vertex (conservative).

    In light space (sun: orthographic along l; point and spot: the perspective from the lamp,
    directions projected on the plane across the axis from the lamp to the water's centre),
    an occluder can shadow a water vertex only if the vertex's projection lies in the
    occluder's projected bounding box and the occluder reaches closer to the light than the
    vertex (sun: max l·x over the occluder above the vertex's l·x; lamps: the occluder's box
    nearer the lamp than the vertex), and the path's own box meets the occluder's (a receiver
    wholly below the water cannot shadow it under a sun above). False: no ray from the water can
    meet it.
    """
    water = np.asarray(water_vertices, dtype=np.float64).reshape(-1, 3)
    return np.array([bool(_shadow_candidates(water, _corners(o).reshape(-1, 3), light).any())
                     for o in occluders], dtype=bool)


def occluders_overlap_water_in_light_space(water_vertices, occluders, light):
    """True when some occluder may shadow the water (``occluder_overlaps``); False: cast nothing."""
    return bool(occluder_overlaps(water_vertices, occluders, light).any())


def _shadow_candidates(water, points, light, memo=None):
    """(V,) water vertices that the occluder with corner ``points`` (n, 3) may shadow (above).
    memo: a dict kept across the occluders of one call (a sun's projection of the water is made once)."""
    if not len(points) or not len(water):
        return np.zeros(len(water), dtype=bool)
    if light.kind == SUN:
        axis, origin = _to_light(light), np.zeros(3)
    else:
        origin = np.asarray(light.position, dtype=np.float64)
        axis = 0.5 * (water.min(axis=0) + water.max(axis=0)) - origin
        axis = -axis / max(float(np.linalg.norm(axis)), 1e-300)  # from the water towards the lamp
    e1 = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    basis = np.stack([e1, np.cross(axis, e1)])
    w_rel, o_rel = water - origin, points - origin
    if light.kind == SUN:
        if memo is None or "sun" not in memo:
            projected = (w_rel @ basis.T, w_rel @ axis)
            if memo is not None:
                memo["sun"] = projected
        else:
            projected = memo["sun"]
        (w_xy, w_axis), o_xy = projected, o_rel @ basis.T
        closer = w_axis < float((o_rel @ axis).max())
    else:
        w_depth, o_depth = -(w_rel @ axis), -(o_rel @ axis)  # distance along the lamp's axis
        scale = max(float(np.abs(w_rel).max()), float(np.abs(o_rel).max()), 1e-30)
        if w_depth.min() <= 1e-9 * scale or o_depth.min() <= 1e-9 * scale:
            return np.ones(len(water), dtype=bool)  # behind the lamp's plane: no projection; keep all
        w_xy, o_xy = (w_rel @ basis.T) / w_depth[:, None], (o_rel @ basis.T) / o_depth[:, None]
        nearest = np.clip(origin, points.min(axis=0), points.max(axis=0))
        closer = np.linalg.norm(w_rel, axis=1) > float(np.linalg.norm(nearest - origin))
    pad = 1e-9 * max(float(np.abs(o_xy).max()), float(np.abs(w_xy).max()), 1e-30)
    inside = np.all((w_xy >= o_xy.min(axis=0) - pad) & (w_xy <= o_xy.max(axis=0) + pad), axis=1)
    return inside & closer & _path_box_meets(water, points, light)


def _path_box_meets(water, points, light):
    """(V,) False where the path from a water vertex to the light (a sun: the ray along l; a
    lamp: the segment to it) cannot meet the box of ``points`` (n, 3): along some axis it only
    moves away from it (e.g. a receiver wholly below the water under a sun above)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    pad = 1e-9 * max(float(np.abs(points).max()), float(np.abs(water).max()), 1e-30)
    if light.kind == SUN:
        l = _to_light(light)
        ok = np.ones(len(water), dtype=bool)
        for k in range(3):  # three axes
            if l[k] > 0.0:
                ok &= water[:, k] <= hi[k] + pad
            elif l[k] < 0.0:
                ok &= water[:, k] >= lo[k] - pad
            else:
                ok &= (water[:, k] >= lo[k] - pad) & (water[:, k] <= hi[k] + pad)
        return ok
    lamp = np.asarray(light.position, dtype=np.float64)
    return np.all((np.minimum(water, lamp) <= hi + pad) & (np.maximum(water, lamp) >= lo - pad), axis=1)


# ---------------------------------------------------------------------- above the water
def vertex_light_visibility(water_vertices, light, occluders, stats=None, everywhere=False):
    """Visibility (V,) in {0, 1} of each water vertex from ``light`` past ``occluders``.

    water_vertices (V, 3) m; light a ``lights.Light``; occluders a list of ``OccluderMesh``
    (or (T, 3, 3) triangle arrays). A vertex is shadowed (0) when the segment from it to
    the light (a sun: the ray along l; a lamp: up to its position) meets an occluder's
    triangle past ``SELF_HIT`` × the scene's size from it (a vertex on a wall's plane, where a
    pool's water meets its wall, is not shadowed by that wall) and before the light. Rays are
    cast only from the vertices the skip test leaves
    (``occluder_overlaps``: in an occluder's light-space box and farther from the light), against
    the occluders that have such vertices; with none, no ray is cast at all. ``stats`` (a dict,
    optional) receives ``occluders``, ``overlapping``, ``triangles``, ``rays`` and ``shadowed``.
    Feed the result to ``build_beams(..., light_weights=visibility)``. ``everywhere``: no skip
    test (a ray from every vertex against every occluder: what the test saves, forced on).
    """
    water = np.asarray(water_vertices, dtype=np.float64).reshape(-1, 3)
    visibility = np.ones(len(water))
    shapes = [_corners(o) for o in occluders]
    if everywhere:
        masks = [np.full(len(water), len(t) > 0) for t in shapes]
    else:
        memo = {}
        masks = [_shadow_candidates(water, t.reshape(-1, 3), light, memo) for t in shapes]
    overlapping = [t for t, m in zip(shapes, masks) if m.any()]
    info = {"occluders": len(shapes), "overlapping": len(overlapping), "triangles": 0, "rays": 0, "shadowed": 0}
    if overlapping:
        tri = np.concatenate(overlapping)
        candidates = np.flatnonzero(np.logical_or.reduce(masks))
        info["triangles"], info["rays"] = len(tri), int(candidates.size)
        x = water[candidates]
        # Rays start SELF_HIT × the scene's size past the vertex, so a water vertex lying on a wall's
        # plane (a pool's edge) is not shadowed by the wall it touches.
        size = max(float(np.ptp(np.concatenate([water, tri.reshape(-1, 3)]), axis=0).max()), 1e-9)
        if light.kind == SUN:
            direction, t_max = np.broadcast_to(_to_light(light), x.shape), np.inf
            t_min = SELF_HIT * size
        else:
            direction, t_max = np.asarray(light.position, dtype=np.float64) - x, 1.0
            t_min = SELF_HIT * size / np.maximum(np.linalg.norm(direction, axis=1), 1e-300)
        hit = cached_bvh(tri).any_hit(x, direction, t_max, t_min)
        visibility[candidates[hit]] = 0.0
        info["shadowed"] = int(hit.sum())
    if stats is not None:
        stats.update(info)
    return visibility


# ---------------------------------------------------------------------- under the water
def clip_below(triangles, z_ref):
    """The parts (n, 3, 3) of triangles (T, 3, 3) at heights z ≤ z_ref (m): a triangle with one
    corner above becomes two triangles, one with two corners above becomes one."""
    tri = np.asarray(triangles, dtype=np.float64).reshape(-1, 3, 3)
    above = tri[:, :, 2] > z_ref
    n_above = above.sum(axis=1)
    keep = [tri[n_above == 0]]
    for count in (1, 2):
        sel = tri[n_above == count]
        if not len(sel):
            continue
        flags = above[n_above == count]
        odd = flags if count == 1 else ~flags  # the corner alone on its side
        first = np.argmax(odd, axis=1)
        roll = (first[:, None] + np.arange(3)) % 3  # the odd corner first, winding kept
        t = np.take_along_axis(sel, roll[:, :, None], axis=1)
        a, b, c = t[:, 0], t[:, 1], t[:, 2]
        ab = _cut(a, b, z_ref)
        ac = _cut(a, c, z_ref)
        if count == 1:  # a above: the quad ab, b, c, ac stays
            keep += [np.stack([ab, b, c], axis=1), np.stack([ab, c, ac], axis=1)]
        else:  # only a below: the triangle a, ab, ac stays
            keep.append(np.stack([a, ab, ac], axis=1))
    return np.concatenate(keep)


def _cut(p, q, z):
    """Point on segments p→q (n, 3) at height z (their ends lie on opposite sides)."""
    dz = q[:, 2] - p[:, 2]
    s = np.divide(z - p[:, 2], dz, out=np.zeros_like(dz), where=dz != 0.0)
    point = p + np.clip(s, 0.0, 1.0)[:, None] * (q - p)
    point[:, 2] = z
    return point


@dataclass
class UnderwaterShadowMap:
    """Highest underwater surface along the flat-water refraction direction, per texel.

    Layout (what a GPU twin reproduces):
    - shear s = d_flat.xy / d_flat.z; a point x maps to (u, v) = x.xy − (x.z − z_ref)·s,
      where the line through x along d_flat meets the plane z = z_ref (the water's top);
      every point of one refracted flat-water ray has the same (u, v);
    - texel (i, j) covers u ∈ [origin_u + i·texel, origin_u + (i+1)·texel) and likewise v
      with j; its centre is origin + (i + ½, j + ½)·texel; arrays are (H, W) with row j
      (row 0 is the lowest v, as images are stored bottom row first);
    - ``height[j, i]``: z (m) of the highest underwater surface (below z_ref; triangles are
      clipped there) whose projection covers the texel *centre* (centre-sampled, edges
      inclusive), ``EMPTY`` where none; ``gradient[j, i]`` = (∂z/∂u, ∂z/∂v) of that
      triangle's plane, so the surface's height anywhere in the texel is
      z(u, v) = height + ∂z/∂u·(u − u_c) + ∂z/∂v·(v − v_c) (on the GPU: an RGBA32F target
      drawn with a sheared orthographic projection along d_flat, depth test keeping the
      greatest z, the fragment writing (z, dFdx(z)/texel, dFdy(z)/texel)).
    - a point at height z is lit when z ≥ z(u, v) − bias, bias = texel·(BIAS_CONST +
      BIAS_SLOPE·min(|∇z|, MAX_SLOPE)); points above z_ref or outside the map are lit.
    Planar receivers (floor, walls, box faces) match their own plane exactly, so they never
    shadow themselves; a facet of a curved surface may meet its neighbour's plane within a
    texel, which the slope term of the bias absorbs.
    """

    origin: np.ndarray
    texel: float
    shear: np.ndarray
    z_ref: float
    height: np.ndarray
    gradient: np.ndarray
    stats: dict = field(default_factory=dict)

    @property
    def shape(self):
        return self.height.shape

    @classmethod
    def build(cls, triangles_list, d_flat, z_ref, texel=DEFAULT_TEXEL, max_size=MAX_MAP_SIZE):
        """Map of the triangles in ``triangles_list`` (each (T, 3, 3) corners, or an object with
        ``positions`` (T, 3, 3), e.g. ``ReceiverMesh``, or ``vertices``/``triangles``, e.g.
        ``OccluderMesh``), for the unit refracted direction ``d_flat`` (d.z < 0) and the water's
        top z_ref (m). texel: edge in m (e.g. ``bake_texel_size``), grown so the map has at most
        ``max_size`` texels a side."""
        d = np.asarray(d_flat, dtype=np.float64).reshape(3)
        shear = d[:2] / min(float(d[2]), -1e-6)
        parts = [_receiver_corners(t) for t in triangles_list]
        tri = clip_below(np.concatenate(parts) if parts else np.zeros((0, 3, 3)), float(z_ref))
        uv = tri[:, :, :2] - (tri[:, :, 2:3] - z_ref) * shear
        texel = float(texel)
        if len(tri):
            lo, hi = uv.reshape(-1, 2).min(axis=0), uv.reshape(-1, 2).max(axis=0)
            texel = max(texel, float((hi - lo).max()) / (max_size - 2))
            origin = lo - texel
            size = np.minimum(np.ceil((hi - origin) / texel).astype(np.int64) + 1, max_size)
        else:
            origin, size = np.zeros(2), np.array([1, 1])
        width, height = int(size[0]), int(size[1])
        z_map = np.full(width * height, EMPTY)
        grad = np.zeros((width * height, 2))
        pairs = _rasterise_max(uv, tri[:, :, 2], origin, texel, width, height, z_map, grad)
        return cls(origin, texel, shear, float(z_ref), z_map.reshape(height, width),
                   grad.reshape(height, width, 2), {"triangles": len(tri), "pairs": pairs})

    def uv(self, points):
        """(P, 2) map coordinates of points (P, 3), m."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return p[:, :2] - (p[:, 2:3] - self.z_ref) * self.shear

    def surface_height(self, points, offsets=(0.0, 0.0)):
        """Height (P,) of the stored surface's plane at each point's (u, v), taken from the
        texel that holds (u, v) + offsets (m); ``EMPTY`` outside the map or on empty texels."""
        uv = self.uv(points)
        at = uv + np.asarray(offsets, dtype=np.float64)
        ij = np.floor((at - self.origin) / self.texel).astype(np.int64)
        h, w = self.height.shape
        inside = (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
        i, j = np.clip(ij[:, 0], 0, w - 1), np.clip(ij[:, 1], 0, h - 1)
        z = self.height[j, i]
        g = self.gradient[j, i]
        centre = self.origin + (np.stack([i, j], axis=1) + 0.5) * self.texel
        filled = inside & np.isfinite(z)
        plane = np.where(filled, z, 0.0) + np.sum(g * (uv - centre), axis=1)
        return np.where(filled, plane, EMPTY), np.where(filled, np.linalg.norm(g, axis=1), 0.0)

    def lit(self, points):
        """(P,) True where the refracted flat-water ray reaches the point unblocked."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        top, slope = self.surface_height(p)
        return (p[:, 2] >= top - self._bias(slope)) | (p[:, 2] > self.z_ref)

    def lit_fraction(self, points, samples=3):
        """(P,) mean of ``lit`` over samples × samples taps spread over one texel around each
        point's (u, v) (each tap compares the point with the plane of the surface stored at the
        tap's texel, evaluated at the point itself): a shadow edge smoothed over a texel."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        steps = ((np.arange(samples) + 0.5) / samples - 0.5) * self.texel
        total = np.zeros(len(p))
        for du in steps:  # samples² taps: a loop over a handful of offsets
            for dv in steps:
                top, slope = self.surface_height(p, (du, dv))
                total += (p[:, 2] >= top - self._bias(slope)) | (p[:, 2] > self.z_ref)
        return total / (samples * samples)

    def _bias(self, slope):
        return self.texel * (BIAS_CONST + BIAS_SLOPE * np.minimum(slope, MAX_SLOPE))


def _receiver_corners(item):
    if hasattr(item, "positions"):
        return np.asarray(item.positions, dtype=np.float64).reshape(-1, 3, 3)
    return _corners(item)


def _rasterise_max(uv, z, origin, texel, width, height, z_map, grad):
    """Centre-sampled z-buffer keeping the greatest z per texel (in place); returns the number
    of (triangle, texel) pairs tested. uv (T, 3, 2), z (T, 3) per corner."""
    s = (uv - origin) / texel - 0.5  # texel-centre units: centre of (i, j) at (i, j)
    e1, e2 = s[:, 1] - s[:, 0], s[:, 2] - s[:, 0]
    area2 = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    valid = np.abs(area2) > 1e-12 * np.maximum(np.abs(s).max(axis=(1, 2)), 1.0)
    # Plane of z over (u, v) in metres: ∇z = (∂z/∂u, ∂z/∂v) from the two edges.
    dz1, dz2 = z[:, 1] - z[:, 0], z[:, 2] - z[:, 0]
    safe = np.where(valid, area2, 1.0)
    gu = np.where(valid, (dz1 * e2[:, 1] - dz2 * e1[:, 1]) / safe, 0.0) / texel
    gv = np.where(valid, (dz2 * e1[:, 0] - dz1 * e2[:, 0]) / safe, 0.0) / texel
    lo = np.maximum(np.ceil(s.min(axis=1)), 0).astype(np.int64)
    hi = np.minimum(np.floor(s.max(axis=1)), [width - 1, height - 1]).astype(np.int64)
    hi[~valid] = -1
    counts = np.maximum(hi[:, 0] - lo[:, 0] + 1, 0) * np.maximum(hi[:, 1] - lo[:, 1] + 1, 0)
    pairs = 0
    for a, b in chunks_by_weight(counts, _RASTER_BUDGET):
        owner, ix, iy = expand_boxes(lo[a:b, 0], lo[a:b, 1], hi[a:b, 0], hi[a:b, 1])
        if not len(owner):
            continue
        pairs += len(owner)
        t = owner + a
        c0 = s[t, 0]
        px, py = ix - c0[:, 0], iy - c0[:, 1]
        w1 = (px * e2[t, 1] - py * e2[t, 0]) / area2[t]
        w2 = (py * e1[t, 0] - px * e1[t, 1]) / area2[t]
        tol = -1e-9
        inside = (w1 >= tol) & (w2 >= tol) & (w1 + w2 <= 1.0 - tol)
        t, ix, iy, w1, w2 = t[inside], ix[inside], iy[inside], w1[inside], w2[inside]
        zz = z[t, 0] + w1 * dz1[t] + w2 * dz2[t]
        cell = iy * width + ix
        order = np.lexsort((zz, cell))  # the greatest z of each cell last
        cell, zz, t = cell[order], zz[order], t[order]
        last = np.concatenate([cell[1:] != cell[:-1], [True]])
        cell, zz, t = cell[last], zz[last], t[last]
        better = zz > z_map[cell]
        cell, zz, t = cell[better], zz[better], t[better]
        z_map[cell] = zz
        grad[cell, 0] = gu[t]
        grad[cell, 1] = gv[t]
    return pairs


@dataclass
class RefractedReach:
    """Where each beam corner's refracted ray first meets each underwater object, reduced to what
    a receiver point needs (the alternative to the flat-direction map; ``refracted_reach``).

    z_first (M, 3): height (m) of the first object the corner's ray d_i meets going down from p_i
    (−inf: none); first (M, 3): that object's index (−1: none); z_second (M, 3): height of the
    first hit on any *other* object. For a point on object R the corner's light stops at
    z_second where first == R (an object does not shadow itself: its own back is handled by
    N·d < 0), else at z_first.
    """

    z_first: np.ndarray
    first: np.ndarray
    z_second: np.ndarray
    stats: dict = field(default_factory=dict)

    def corner_heights(self, rows, receiver):
        """(n, 3) heights below which the corners' light is blocked for points on ``receiver``
        (an object index per row or one for all; −1: a point on none of the objects)."""
        receiver = np.asarray(receiver)[..., None] if np.ndim(receiver) else receiver
        return np.where(self.first[rows] == receiver, self.z_second[rows], self.z_first[rows])

    def lit_weight(self, rows, barycentrics, z, receiver, bias=0.0):
        """(n,) Σ bᵢ·[z ≥ hᵢ − bias]: the fraction of beam ``rows``' light reaching points at
        heights z (n,) with barycentrics (n, 3) in their cross-sections, on ``receiver``. It
        multiplies the beam's irradiance there, like ``light_weights`` above the water: a
        partly blocked beam fades over its own footprint."""
        h = self.corner_heights(rows, receiver)
        reach = np.asarray(z, dtype=np.float64)[:, None] >= h - bias
        return np.sum(np.asarray(barycentrics, dtype=np.float64) * reach, axis=1)


REACH_BIAS = 4e-6  # of the scene's size: a point this close below a corner's blocking height is still lit


def reach_bias(*points):
    """Tolerance (m) of the kernels' test z ≥ h − bias against ``RefractedReach`` heights:
    ``REACH_BIAS`` × the largest |coordinate| of the given arrays (water frame, so the scene's
    size): a few float32 ulps there, so the GPU's float32 heights decide as the CPU does."""
    scale = max((float(np.abs(np.asarray(p, dtype=np.float64)).max(initial=0.0)) for p in points), default=0.0)
    return REACH_BIAS * scale


BOX_TEST_PAD = 1e-7  # of the box's size: rays this close outside an object's box are cast too


def rays_meeting_box(origins, directions, lo, hi, inverse=None):
    """(R,) False where the ray o + t·d (t > 0) cannot meet the box [lo, hi] (padded by
    ``BOX_TEST_PAD`` × its size, more than ``TriangleBVH``'s own padding); True otherwise
    (non-finite rays included: the BVH refuses them itself). inverse: (3, R) 1/d per axis
    (``ray_inverse``) when already made, origins then (3, R) too."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    pad = BOX_TEST_PAD * max(float(np.abs(np.concatenate([lo, hi])).max()), float(np.max(hi - lo)), 1e-30)
    if inverse is None:
        origins, inverse = np.ascontiguousarray(np.asarray(origins, dtype=np.float64).T), ray_inverse(directions)
    near = far = None
    with np.errstate(invalid="ignore", over="ignore"):
        for k in range(3):
            t1 = (lo[k] - pad - origins[k]) * inverse[k]
            t2 = (hi[k] + pad - origins[k]) * inverse[k]
            low, high = np.minimum(t1, t2), np.maximum(t1, t2)
            near = low if near is None else np.maximum(near, low, out=near)
            far = high if far is None else np.minimum(far, high, out=far)
    return ~(far < np.maximum(near, 0.0))


def ray_inverse(directions):
    """(3, R) 1/d per axis, components below 1e-200 replaced by ±1e-200 (signs kept, finite)."""
    d = np.asarray(directions, dtype=np.float64)
    d = np.where(np.abs(d) < 1e-200, np.copysign(1e-200, d), d)
    return np.ascontiguousarray((1.0 / d).T)


_BVHS = []  # (triangles, TriangleBVH) of the last objects cast against, newest first
BVH_CACHE_SIZE = 32  # objects
BVH_CACHE_TRIANGLES = 2_000_000  # at most this many triangles held (about 0.5 GB with their BVHs)


def cached_bvh(triangles):
    """The ``TriangleBVH`` of ``triangles`` (T, 3, 3), reused while an object keeps the same
    corners bit for bit (receivers and occluders rarely move during playback or a bake)."""
    for k, (tri, bvh) in enumerate(_BVHS):
        if tri.shape == triangles.shape and np.array_equal(tri, triangles):
            _BVHS.insert(0, _BVHS.pop(k))
            return bvh
    bvh = TriangleBVH(triangles)
    _BVHS.insert(0, (np.array(triangles, dtype=np.float64, copy=True), bvh))
    del _BVHS[BVH_CACHE_SIZE:]
    while len(_BVHS) > 1 and sum(len(t) for t, _ in _BVHS) > BVH_CACHE_TRIANGLES:
        _BVHS.pop()
    return bvh


def _unique_ids(ids):
    """``np.unique(ids, return_index=True, return_inverse=True)`` of non-negative ids (n,), by
    counting instead of sorting: (sorted distinct ids, first position of each, each id's rank)."""
    if not len(ids):
        return ids, np.zeros(0, np.int64), np.zeros(0, np.int64)
    present = np.zeros(int(ids.max()) + 1, dtype=bool)
    present[ids] = True
    unique = np.flatnonzero(present)
    first = np.full(len(present), len(ids), dtype=np.int64)
    np.minimum.at(first, ids, np.arange(len(ids), dtype=np.int64))
    rank = np.cumsum(present) - 1
    return unique, first[unique], rank[ids]


def refracted_reach(beams, objects, stats=None):
    """``RefractedReach`` of ``beams`` against ``objects`` (a list, one entry per underwater
    object: (T, 3, 3) corners, ``ReceiverMesh`` or ``OccluderMesh``; their index is the object
    id). One first-hit ray per distinct water vertex (its beams share p and d) per object,
    each object in its own BVH: K·V rays (V water vertices, K objects)."""
    ids = np.asarray(beams.vertex_ids, dtype=np.int64).ravel()
    unique, first_at, inverse = _unique_ids(ids)
    start = beams.top.reshape(-1, 3)[first_at]
    direction = beams.directions.reshape(-1, 3)[first_at]
    heights = np.full((max(len(objects), 1), len(unique)), -np.inf)
    cast, columns, inverse_d = 0, np.ascontiguousarray(start.T), ray_inverse(direction)
    for k, obj in enumerate(objects):  # a handful of objects
        tri = _receiver_corners(obj)
        if len(tri) and len(unique):
            # Only the rays that can enter the object's box are cast (the same hits: the BVH's root
            # box is that box, padded by less), against the object's BVH, kept while it does not change.
            rays = np.flatnonzero(rays_meeting_box(columns, None, tri.reshape(-1, 3).min(axis=0),
                                                   tri.reshape(-1, 3).max(axis=0), inverse_d))
            cast += len(rays)
            if len(rays):
                t, hit, _ = cached_bvh(tri).first_hit(start[rays], direction[rays])
                heights[k, rays] = np.where(hit >= 0, start[rays, 2] + np.where(hit >= 0, t, 0.0)
                                            * direction[rays, 2], -np.inf)
    # The highest hit and the next (the first of equal heights leads, as a stable sort would put it).
    leader = np.argmax(heights, axis=0)
    top = np.take_along_axis(heights, leader[None], axis=0)[0]
    if len(heights) > 1:
        others = heights.copy()
        np.put_along_axis(others, leader[None], -np.inf, axis=0)
        second = others.max(axis=0)
    else:
        second = np.full(len(unique), -np.inf)
    first = np.where(np.isfinite(top), leader, -1)
    shape = beams.vertex_ids.shape
    info = {"objects": len(objects), "vertices": len(unique), "rays": cast,
            "rays_without_box_test": len(objects) * len(unique)}
    if stats is not None:
        stats.update(info)
    return RefractedReach(top[inverse].reshape(shape), first[inverse].reshape(shape),
                          second[inverse].reshape(shape), info)


def bake_texel_size(receivers, resolution):
    """Edge (m) of the finest bake texel: min over receivers of √(surface area) / resolution."""
    sizes = []
    for r in receivers:
        p = _receiver_corners(r)
        area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum()
        if area > 0.0:
            sizes.append(np.sqrt(area) / float(resolution))
    return float(min(sizes)) if sizes else DEFAULT_TEXEL


# ---------------------------------------------------------------------- shadow culling
@dataclass
class ShadowCull:
    """Result of ``shadow_cull``: ``rows`` (kept beams, increasing), ``culled`` (dropped beams),
    ``leaf_ratio`` (leaf_count,) shadowed fraction of each leaf's water area (NaN: no area),
    ``stats``: ``nodes_tested``, ``leaves_culled``, ``beams_culled``, ``flux_culled`` (W per unit
    colour), ``beams_partly_lit`` (beams with a shadowed corner), ``s_min``."""

    rows: np.ndarray
    culled: np.ndarray
    leaf_ratio: np.ndarray
    stats: dict


def shadow_cull(hierarchy, beams, visibility, s_min=S_MIN, water=None):
    """Hierarchical shadow culling (§3.4) of ``beams`` with per-vertex ``visibility`` (V,).

    A beam's shadowed fraction is 1 − the mean visibility of its corners; a node's shadow
    ratio is the area-weighted shadowed fraction of its water triangles (their area projected
    on the slicing plane). Top-down from the buckets, a node is tested when its parent could
    hold a culled leaf: its shadowed area over its smallest leaf's area exceeds s_min (no
    leaf under it can have a larger ratio); leaves with a ratio > s_min lose all their beams
    (partly lit ones too, the paper's approximation); s_min ≥ 1 culls nothing.

    hierarchy: a ``BeamHierarchy`` built for the whole water mesh (``BeamHierarchy.build(
    vertices, triangles)``), read only. water: the ``WaterMesh`` (vertices, triangles,
    normals) the beams came from. Beams whose three corners are shadowed carry no flux and
    ``build_beams`` drops them, so their area is known only from the mesh: with ``water`` the
    ratios count every water triangle; without it they count only the given beams (and
    underestimate the ratio of nodes whose wholly shadowed beams were dropped).
    """
    vis = np.asarray(visibility, dtype=np.float64)
    depth, leaf_count = hierarchy.depth, hierarchy.leaf_count
    leaf_of_vertex = np.asarray(hierarchy.leaf_of_vertex, dtype=np.int64)
    ids = np.asarray(beams.vertex_ids, dtype=np.int64)
    beam_leaf = leaf_of_vertex[ids.min(axis=1)] if len(ids) else np.zeros(0, np.int64)
    beam_shadow = 1.0 - vis[ids].mean(axis=1) if len(ids) else np.zeros(0)
    if water is not None:
        vertices = np.asarray(water.vertices, dtype=np.float64)
        if len(vertices) != hierarchy.vertex_count:
            raise ValueError("the hierarchy was not built for this water mesh")
        tri = canonical_vertex_ids(vertices, np.asarray(water.normals, dtype=np.float64))[
            np.asarray(water.triangles, dtype=np.int64)]
        p = vertices[tri]
        area = 0.5 * np.abs((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
                            - (p[:, 2, 0] - p[:, 0, 0]) * (p[:, 1, 1] - p[:, 0, 1]))
        leaf, shadow = leaf_of_vertex[tri.min(axis=1)], 1.0 - vis[tri].mean(axis=1)
    else:
        leaf, shadow, area = beam_leaf, beam_shadow, beams.surface_area()
    total = np.bincount(leaf, weights=area, minlength=leaf_count)
    shadowed = np.minimum(np.bincount(leaf, weights=area * shadow, minlength=leaf_count), total)
    smallest = np.where(total > 0.0, total, np.inf)
    levels = [(total, shadowed, smallest)]
    for _ in range(depth):  # a handful of levels
        t, s, m = levels[0]
        levels.insert(0, (t.reshape(-1, 4).sum(axis=1), s.reshape(-1, 4).sum(axis=1), m.reshape(-1, 4).min(axis=1)))
    with np.errstate(invalid="ignore", divide="ignore"):
        leaf_ratio = np.where(total > 0.0, shadowed / np.where(total > 0.0, total, 1.0), np.nan)
    tested = 0
    nodes = np.flatnonzero(levels[0][0] > 0.0)
    culled_leaves = np.zeros(0, np.int64)
    for level in range(depth + 1):
        t, s, m = (a[nodes] for a in levels[level])
        tested += len(nodes)
        if level == depth:
            culled_leaves = nodes[s > s_min * t]
            break
        could = (s > s_min * m) & (s_min < 1.0)  # some leaf below may have a ratio above s_min (≤ 1)
        children = (4 * nodes[could][:, None] + np.arange(4)).ravel()
        nodes = children[levels[level + 1][0][children] > 0.0]
        if not len(nodes):
            break
    cull_leaf = np.zeros(leaf_count, dtype=bool)
    cull_leaf[culled_leaves] = True
    dropped = cull_leaf[beam_leaf] if len(beam_leaf) else np.zeros(0, bool)
    stats = {"s_min": float(s_min), "nodes_tested": int(tested), "leaves_culled": len(culled_leaves),
             "beams_culled": int(dropped.sum()), "flux_culled": float(beams.power[dropped].sum()),
             "beams_partly_lit": int((beam_shadow > 0.0).sum()), "beams": len(beam_leaf)}
    return ShadowCull(np.flatnonzero(~dropped), np.flatnonzero(dropped), leaf_ratio, stats)

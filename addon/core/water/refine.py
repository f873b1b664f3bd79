"""Beam refinement: water triangles split into K² sub-triangles over curved PN triangles.

A beam's refracted directions are interpolated linearly between its three vertices, so
within one water triangle the caustic is that of a surface of constant curvature. Splitting
each triangle into K² sub-triangles over a smooth surface through its vertices and
normals gives the caustic the curvature's variation across the triangle.

Surface: curved PN triangles (Vlachos et al. 2001): a cubic Bézier patch per triangle from
its vertices and normals, with a quadratic normal field of its own. Chosen over Phong
tessellation (Boubekeur & Alexa 2008), whose normals are interpolated linearly: the
refracted directions follow the normals, and linearly interpolated normals would give the
sub-beams nearly the directions the coarse beam already interpolates, so the caustic
would barely change (measured: it does not). PN's quadratic normals carry each edge's
bending (the mid-edge normal is the endpoints' mean reflected across the plane ⟂ the
edge, exact on a circle), which is what focusing depends on; here the normal field is the
quadratic Bézier one with that mid-edge normal corrected to third order (``MID_BLEND``).
Both fields are C⁰ across edges, and a point on an edge depends only on that edge's
endpoints and their normals.

Watertight: lattice points on a shared edge are created once per unique edge (ordered from
its lower vertex index), so neighbouring triangles share their indices and positions.
Adaptive refinement splits only selected triangles; a coarse triangle next to refined ones
is fanned from a point on its patch's centre to every point on its boundary (its corners
and the new points on its split edges), so there are no T-junctions.

Positions are evaluated as the flat triangle plus a displacement that vanishes exactly on
planes, so refining flat water reproduces its beams (to rounding) with the same flux.
"""

import numpy as np

from ..light.optics import refract_into_water

PAIR_BUDGET = 1 << 17  # lattice points evaluated at once (memory bound)
# The quadratic normal field n = Σ wᵢ²Nᵢ + 2Σ wᵢwⱼ·c_ij (a Bézier triangle: Vlachos et al. weight
# the mid-edge terms by wᵢwⱼ, not 2wᵢwⱼ, which mixes unit and half-sum magnitudes and is only
# first-order: ≈ 3× the normal error here). On a curve whose tangent angle is θ(s) = κs + ½κ's²,
# PN's mid-edge normal (the endpoints' mean m reflected across the plane ⟂ the edge, r) is off
# by −κ'h²/24 and m by +κ'h²/8, so the field's mid-edge value ½m + ½c is exact to O(h³) for
# c = 1.5·r − 0.5·m. Measured (tests/test_refine.py, exact vertex normals, 100² over 2 m): normal
# error at the new points 0.034° (1.5) against 0.050° (1.0: PN's r) and 0.105° (0: linear);
# bench/normals_refine.py's scene, cubic normals, 3-split: floor rel-L1 0.50% (1.5) against
# 0.79% (1.0) and 1.50% (0: no better than the unrefined 1.45%), 128² bins.
MID_BLEND = 1.5
DEFAULT_THRESHOLD = 0.5  # refine beams whose cross-section shrinks below this fraction in range
DEFAULT_VARIATION = 0.05  # ... or whose concentration differs from a neighbour's by more than this


def refine_mesh(vertices, triangles, normals, k, select=None):
    """Split triangles into k² sub-triangles over their PN patches.

    vertices (V, 3) m, triangles (T, 3) indices, normals (V, 3) unit vertex normals,
    k ≥ 1 the split of each edge, select (T,) bool: the triangles to refine (all if None).
    Unselected triangles that share an edge with a selected one are fanned from their centre
    to include the new edge points (conforming, no T-junctions); the others stay as they are.

    Returns ``(vertices (V', 3), triangles (T', 3), normals (V', 3), parent (T',))``: the
    original vertices come first with their indices, then one set of k − 1 points per split
    edge, then interior and centre points; sub-triangles keep their parent's winding;
    parent[i] is the input triangle that sub-triangle i lies in.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    normals = np.asarray(normals, dtype=np.float64)
    k = int(k)
    if k < 1:
        raise ValueError("refine_mesh needs k >= 1")
    count = len(vertices)
    tri_count = len(triangles)
    select = np.ones(tri_count, dtype=bool) if select is None else np.asarray(select, dtype=bool)
    if k == 1 or not select.any():
        return vertices.copy(), triangles.copy(), normals.copy(), np.arange(tri_count)

    # Unique edges, each triangle's edge c running from corner c to corner c + 1.
    a = triangles
    b = np.roll(triangles, -1, axis=1)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    keys, edge_of = np.unique((lo * count + hi).ravel(), return_inverse=True)
    edge_of = edge_of.reshape(-1, 3)
    forward = a < b  # the triangle walks the edge from its lower index
    split = np.zeros(len(keys), dtype=bool)
    split[edge_of[select].ravel()] = True
    split_edges = np.flatnonzero(split)
    slot = np.full(len(keys), -1, dtype=np.int64)
    slot[split_edges] = np.arange(len(split_edges))

    # Points on split edges: k − 1 per edge, from its lower-index end.
    edge_lo, edge_hi = keys[split_edges] // count, keys[split_edges] % count
    t = np.arange(1, k) / k
    edge_p, edge_n = _pn_edge(vertices[edge_lo], vertices[edge_hi], normals[edge_lo], normals[edge_hi], t)
    edge_base = count

    refined = np.flatnonzero(select)
    fanned = np.flatnonzero(~select & split[edge_of].any(axis=1))
    kept = np.flatnonzero(~select & ~split[edge_of].any(axis=1))

    # Interior lattice points of refined triangles, and centre points of fanned ones.
    lattice = _lattice(k)
    inner = lattice[(lattice > 0).all(axis=1)]  # (m, 3) integer barycentrics, all > 0
    inner_base = edge_base + len(split_edges) * (k - 1)
    inner_p, inner_n = _pn_points(vertices, triangles[refined], normals, inner / k)
    centre_base = inner_base + len(refined) * len(inner)
    centre_p, centre_n = _pn_points(vertices, triangles[fanned], normals, np.full((1, 3), 1.0 / 3.0))

    def edge_point(tris, corner, step):
        """Global index of lattice point ``step`` (1..k−1) along edge ``corner`` of ``tris``."""
        e = slot[edge_of[tris, corner]]
        along = np.where(forward[tris, corner], step, k - step)
        return edge_base + e * (k - 1) + along - 1

    # Refined triangles: global index of every lattice point, then the k² sub-triangles.
    index = np.empty((len(refined), len(lattice)), dtype=np.int64)
    inner_id = np.cumsum((lattice > 0).all(axis=1)) - 1
    for j, (c0, c1, c2) in enumerate(lattice):  # the (k+1)(k+2)/2 lattice points: a handful
        if (c0, c1, c2).count(0) == 2:
            index[:, j] = triangles[refined, int(np.argmax((c0, c1, c2)))]
        elif min(c0, c1, c2) > 0:
            index[:, j] = inner_base + np.arange(len(refined)) * len(inner) + inner_id[j]
        else:  # on edge c: from corner c (weight c_c) to corner c + 1
            corner = next(c for c in range(3) if (c0, c1, c2)[(c + 2) % 3] == 0)
            step = (c0, c1, c2)[(corner + 1) % 3]
            index[:, j] = edge_point(refined, corner, step)
    sub = _sub_triangles(k)
    refined_tris = index[:, sub].reshape(-1, 3)
    refined_parent = np.repeat(refined, len(sub))

    # Fanned triangles: boundary loop of 3k slots (corner, k − 1 edge points, next corner …);
    # on an unsplit edge the slots repeat its first corner and the degenerate fans are dropped.
    loop = np.empty((len(fanned), 3 * k), dtype=np.int64)
    for corner in range(3):
        loop[:, corner * k] = triangles[fanned, corner]
        on = split[edge_of[fanned, corner]]
        for step in range(1, k):
            loop[:, corner * k + step] = np.where(on, edge_point(fanned, corner, step), triangles[fanned, corner])
    centre = (centre_base + np.arange(len(fanned)))[:, None]
    fan = np.stack([np.broadcast_to(centre, loop.shape), loop, np.roll(loop, -1, axis=1)], axis=2).reshape(-1, 3)
    fan_parent = np.repeat(fanned, 3 * k)
    real = fan[:, 1] != fan[:, 2]
    fan, fan_parent = fan[real], fan_parent[real]

    out_vertices = np.concatenate([vertices, edge_p.reshape(-1, 3), inner_p.reshape(-1, 3), centre_p.reshape(-1, 3)])
    out_normals = np.concatenate([normals, edge_n.reshape(-1, 3), inner_n.reshape(-1, 3), centre_n.reshape(-1, 3)])
    out_triangles = np.concatenate([triangles[kept], refined_tris, fan])
    parent = np.concatenate([kept, refined_parent, fan_parent])
    order = np.argsort(parent, kind="stable")
    return out_vertices, out_triangles[order], out_normals, parent[order]


def convergence_ratio(vertices, triangles, normals, light, ior, z_lo, z_hi):
    """Smallest |a(z)| / |a_surface| of each triangle's beam over heights z in [z_lo, z_hi] (T,).

    a(z) is the signed area of the beam's cross-section with the plane at height z (water
    frame, m), a quadratic in z because its corners q_i(z) = o_i + z·s_i are linear;
    a_surface the area of the triangle projected on that plane. 0 where the beam passes a
    focus or flips in the range; the range is clipped to below the triangle's lowest vertex.
    Beams with no light or a degenerate triangle get 1 (nothing to refine).
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    normals = np.asarray(normals, dtype=np.float64)
    to_light, _ = light.incident(vertices)
    directions, _, _ = refract_into_water(to_light, normals, ior)
    d = directions[triangles]
    p = vertices[triangles]
    down = np.all(d[:, :, 2] < -1e-2, axis=1)
    dz = np.where(down[:, None], d[:, :, 2], -1.0)
    slope = d[:, :, :2] / dz[:, :, None]
    offset = p[:, :, :2] - slope * p[:, :, 2:3]
    o1, o2 = offset[:, 1] - offset[:, 0], offset[:, 2] - offset[:, 0]
    s1, s2 = slope[:, 1] - slope[:, 0], slope[:, 2] - slope[:, 0]
    # 2a(z) = c0 + c1·z + c2·z²
    c0 = _cross(o1, o2)
    c1 = _cross(o1, s2) + _cross(s1, o2)
    c2 = _cross(s1, s2)
    e1, e2 = p[:, 1, :2] - p[:, 0, :2], p[:, 2, :2] - p[:, 0, :2]
    surface = _cross(e1, e2)
    top = p[:, :, 2].min(axis=1)
    z0 = np.minimum(float(z_lo), top)
    z1 = np.minimum(float(z_hi), top)

    def area(z):
        return c0 + z * (c1 + z * c2)

    a0, a1 = area(z0), area(z1)
    with np.errstate(divide="ignore", invalid="ignore"):
        z_vertex = np.where(c2 != 0.0, -0.5 * c1 / np.where(c2 != 0.0, c2, 1.0), z0)
    inside = (z_vertex > z0) & (z_vertex < z1)
    av = np.where(inside, area(np.clip(z_vertex, z0, z1)), a0)
    smallest = np.minimum(np.minimum(np.abs(a0), np.abs(a1)), np.abs(av))
    flips = (np.sign(a0) != np.sign(a1)) | (np.sign(a0) != np.sign(av)) | (a0 == 0.0) | (a1 == 0.0)
    smallest = np.where(flips, 0.0, smallest)
    valid = down & (surface != 0.0) & np.isfinite(smallest) & (float(z_lo) <= top)
    ratio = np.divide(smallest, np.abs(surface), out=np.ones_like(smallest), where=valid)
    return np.where(valid, ratio, 1.0)


def converging_triangles(vertices, triangles, normals, light, ior, z_lo, z_hi, threshold=DEFAULT_THRESHOLD):
    """(T,) True for triangles whose beams shrink to below ``threshold`` of their surface
    cross-section (or pass a focus) at some height in [z_lo, z_hi] (m, water space)."""
    return convergence_ratio(vertices, triangles, normals, light, ior, z_lo, z_hi) < float(threshold)


def ratio_variation(triangles, ratio):
    """(T,) largest relative difference |rᵢ − rⱼ| / min(rᵢ, rⱼ) of ``ratio`` between each triangle
    and its edge neighbours (0 without neighbours; large near a focus).

    Where the concentration of neighbouring beams differs, it varies inside each of them too,
    which one linear beam cannot represent: the error that refinement removes. This finds it
    where the beams do not converge, e.g. around the inflections of a wave or a lens's rim.
    """
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    ratio = np.asarray(ratio, dtype=np.float64)
    a, b = triangles, np.roll(triangles, -1, axis=1)
    count = int(triangles.max()) + 1 if triangles.size else 0
    key = (np.minimum(a, b) * count + np.maximum(a, b)).ravel()
    owner = np.repeat(np.arange(len(triangles)), 3)
    order = np.argsort(key, kind="stable")
    key, owner = key[order], owner[order]
    same = key[1:] == key[:-1]  # consecutive uses of one edge (manifold edges: two)
    i, j = owner[:-1][same], owner[1:][same]
    low = np.minimum(ratio[i], ratio[j])
    diff = np.abs(ratio[i] - ratio[j])
    step = np.divide(diff, low, out=np.where(diff > 0, np.inf, 0.0), where=low > 0)
    result = np.zeros(len(triangles))
    np.maximum.at(result, i, step)
    np.maximum.at(result, j, step)
    return result


def refinement_selection(vertices, triangles, normals, light, ior, z_lo, z_hi, threshold=DEFAULT_THRESHOLD,
                         variation=DEFAULT_VARIATION):
    """(T,) triangles to refine for receivers in [z_lo, z_hi] (m): beams that converge below
    ``threshold`` there (``converging_triangles``), or whose concentration there differs from a
    neighbour's by more than ``variation`` (``ratio_variation``; None: converging ones only)."""
    ratio = convergence_ratio(vertices, triangles, normals, light, ior, z_lo, z_hi)
    select = ratio < float(threshold)
    if variation is not None:
        select |= ratio_variation(triangles, ratio) > float(variation)
    return select


def refine_for_receivers(vertices, triangles, normals, light, ior, z_lo, z_hi, k=3, threshold=DEFAULT_THRESHOLD,
                         variation=DEFAULT_VARIATION):
    """Adaptive refinement: ``refine_mesh`` of the ``refinement_selection`` (same arguments)."""
    select = refinement_selection(vertices, triangles, normals, light, ior, z_lo, z_hi, threshold, variation)
    return refine_mesh(vertices, triangles, normals, k, select)


def pn_points(vertices, triangles, normals, barycentric):
    """Points (n, m, 3) m and unit normals (n, m, 3) of the PN patches of ``triangles`` (n, 3)
    at barycentric coordinates (m, 3) (weights of corners 0, 1, 2)."""
    return _pn_points(np.asarray(vertices, np.float64), np.asarray(triangles, np.int64).reshape(-1, 3),
                      np.asarray(normals, np.float64), np.asarray(barycentric, np.float64).reshape(-1, 3))


def _pn_points(vertices, triangles, normals, bary):
    """PN patch points and normals, chunked over triangles."""
    n, m = len(triangles), len(bary)
    points = np.empty((n, m, 3))
    out_normals = np.empty((n, m, 3))
    step = max(1, PAIR_BUDGET // max(m, 1))
    w0, w1, w2 = (bary[:, c][None, :, None] for c in range(3))
    for start in range(0, n, step):
        tri = triangles[start:start + step]
        p = vertices[tri]  # (c, 3, 3)
        nn = normals[tri]
        p0, p1, p2 = (p[:, c][:, None, :] for c in range(3))
        n0, n1, n2 = (nn[:, c][:, None, :] for c in range(3))
        w = _edge_weights(p, nn)  # (c, 3, 3): w[i, j] = (P_j − P_i)·N_i
        linear = p0 + w1 * (p1 - p0) + w2 * (p2 - p0)
        bend = (w0 * w0 * w1 * _wn(w, 0, 1, n0) + w0 * w1 * w1 * _wn(w, 1, 0, n1)
                + w1 * w1 * w2 * _wn(w, 1, 2, n1) + w1 * w2 * w2 * _wn(w, 2, 1, n2)
                + w2 * w2 * w0 * _wn(w, 2, 0, n2) + w2 * w0 * w0 * _wn(w, 0, 2, n0))
        centre = 0.5 * w0 * w1 * w2 * (_wn(w, 0, 1, n0) + _wn(w, 0, 2, n0) + _wn(w, 1, 0, n1)
                                       + _wn(w, 1, 2, n1) + _wn(w, 2, 0, n2) + _wn(w, 2, 1, n2))
        points[start:start + step] = linear - bend - centre
        m01 = _mid_normal(p[:, 0], p[:, 1], nn[:, 0], nn[:, 1])[:, None, :]
        m12 = _mid_normal(p[:, 1], p[:, 2], nn[:, 1], nn[:, 2])[:, None, :]
        m20 = _mid_normal(p[:, 2], p[:, 0], nn[:, 2], nn[:, 0])[:, None, :]
        field = w0 * w0 * n0 + w1 * w1 * n1 + w2 * w2 * n2 + 2.0 * (w0 * w1 * m01 + w1 * w2 * m12 + w2 * w0 * m20)
        out_normals[start:start + step] = _normalise(field)
    return points, out_normals


def _pn_edge(pa, pb, na, nb, t):
    """PN points and normals (E, m, 3) at parameters t (m,) along edges from pa to pb (E, 3)."""
    s = t[None, :, None]
    r = 1.0 - s
    wab = np.sum((pb - pa) * na, axis=1)[:, None, None]
    wba = np.sum((pa - pb) * nb, axis=1)[:, None, None]
    points = pa[:, None] + s * (pb - pa)[:, None] - r * r * s * wab * na[:, None] - r * s * s * wba * nb[:, None]
    mid = _mid_normal(pa, pb, na, nb)[:, None, :]
    field = r * r * na[:, None] + s * s * nb[:, None] + 2.0 * r * s * mid
    return points, _normalise(field)


def _mid_normal(pa, pb, na, nb):
    """Mid-edge control normal (E, 3) of the quadratic normal field (see ``MID_BLEND``)."""
    e = pb - pa
    length2 = np.sum(e * e, axis=1)
    v = np.divide(2.0 * np.sum(e * (na + nb), axis=1), length2, out=np.zeros_like(length2), where=length2 > 0)
    half = 0.5 * (na + nb)
    reflected = _normalise(na + nb - v[:, None] * e) * np.linalg.norm(half, axis=1, keepdims=True)
    return MID_BLEND * reflected + (1.0 - MID_BLEND) * half


def _edge_weights(p, n):
    """w[:, i, j] = (P_j − P_i)·N_i for the corners of each triangle (c, 3, 3)."""
    return np.einsum("cjk,cik->cij", p, n) - np.einsum("cik,cik->ci", p, n)[:, :, None]


def _wn(w, i, j, n_i):
    return w[:, i, j][:, None, None] * n_i


def _lattice(k):
    """Integer barycentrics (c0, c1, c2), c0 + c1 + c2 = k, ordered by (c1, c2): ((k+1)(k+2)/2, 3)."""
    c1, c2 = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
    c1, c2 = c1.ravel(), c2.ravel()
    keep = c1 + c2 <= k
    c1, c2 = c1[keep], c2[keep]
    return np.stack([k - c1 - c2, c1, c2], axis=1)


def _sub_triangles(k):
    """The k² sub-triangles as lattice-point indices (k², 3), winding as the parent's."""
    lattice = _lattice(k)
    where = {(int(c1), int(c2)): j for j, (_, c1, c2) in enumerate(lattice)}
    up = [(where[i, j], where[i + 1, j], where[i, j + 1]) for i in range(k) for j in range(k - i)]
    down = [(where[i + 1, j], where[i + 1, j + 1], where[i, j + 1]) for i in range(k) for j in range(k - i - 1)]
    return np.array(up + down, dtype=np.int64)


def _cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _normalise(v):
    length = np.linalg.norm(v, axis=-1, keepdims=True)
    good = length > 0.0
    return np.where(good, v / np.where(good, length, 1.0), np.array([0.0, 0.0, 1.0]))

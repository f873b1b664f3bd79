"""The numpy BVH (addon/core/occlusion/raycast.py) against brute force and analytic geometry.

Brute force here is a plain loop over triangles with its own Möller–Trumbore (no BVH, no
tolerance); the analytic checks use a convex mesh inscribed in a sphere, whose surface lies
between the sphere and the ball of its least facet distance.
"""

import numpy as np
import pytest

from addon.core.occlusion import raycast
from addon.core.occlusion.raycast import TriangleBVH


def brute_first_hit(tri, o, d, t_min=0.0, t_max=np.inf):
    """(t, index) of the nearest triangle hit with t_min < t < t_max, by looping over triangles."""
    best = np.full(len(o), np.inf)
    index = np.full(len(o), -1)
    for k, (p0, p1, p2) in enumerate(tri):
        e1, e2 = p1 - p0, p2 - p0
        p = np.cross(d, e2)
        det = p @ e1
        with np.errstate(divide="ignore", invalid="ignore"):
            s = o - p0
            u = np.sum(s * p, axis=1) / det
            q = np.cross(s, e1)
            v = np.sum(d * q, axis=1) / det
            t = (q @ e2) / det
        hit = (det != 0) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > t_min) & (t < t_max) & (t < best)
        best[hit] = t[hit]
        index[hit] = k
    return best, index


def brute_first_hit_few_rays(tri, o, d):
    """The same as ``brute_first_hit``, looping over rays instead (for many triangles)."""
    p0, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    best, index = np.full(len(o), np.inf), np.full(len(o), -1)
    for r in range(len(o)):
        p = np.cross(d[r], e2)
        det = np.sum(p * e1, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = o[r] - p0
            u = np.sum(s * p, axis=1) / det
            q = np.cross(s, e1)
            v = q @ d[r] / det
            t = np.sum(q * e2, axis=1) / det
        t = np.where((det != 0) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0), t, np.inf)
        if np.isfinite(t.min()):
            index[r], best[r] = np.argmin(t), t.min()
    return best, index


def random_soup(rng, count, spread=1.0, size=0.2):
    centres = rng.uniform(-spread, spread, (count, 1, 3))
    return centres + rng.normal(0.0, size, (count, 3, 3))


def icosphere(radius, subdivisions, centre=(0.0, 0.0, 0.0)):
    """Triangles (T, 3, 3) of a subdivided icosahedron with every vertex on the sphere."""
    g = (1 + 5 ** 0.5) / 2
    v = np.array([[-1, g, 0], [1, g, 0], [-1, -g, 0], [1, -g, 0], [0, -1, g], [0, 1, g],
                  [0, -1, -g], [0, 1, -g], [g, 0, -1], [g, 0, 1], [-g, 0, -1], [-g, 0, 1]], float)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
                  [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
                  [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])
    tri = v[f] / np.linalg.norm(v[f], axis=2, keepdims=True)
    for _ in range(subdivisions):
        a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
        ab, bc, ca = (x / np.linalg.norm(x, axis=1, keepdims=True) for x in (a + b, b + c, c + a))
        tri = np.concatenate([np.stack(t, axis=1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))])
    return tri * radius + np.asarray(centre, float)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_first_and_any_hit_match_brute_force(seed):
    """Random triangle soups (500 triangles, leaf size 4 and 8) and 4000 random rays: the same
    nearest triangle as brute force, t within 1e-12 m, any_hit equal to brute force for random
    t_max and t_min, and the barycentrics give the hit point (1e-12) and sum to one."""
    rng = np.random.default_rng(seed)
    tri = random_soup(rng, 500)
    o = rng.uniform(-2.0, 2.0, (4000, 3))
    d = rng.normal(size=(4000, 3))
    t_ref, k_ref = brute_first_hit(tri, o, d)
    assert 0.2 < np.mean(k_ref >= 0) < 0.95
    for leaf in (4, 8):
        bvh = TriangleBVH(tri, leaf_size=leaf)
        t, k, bary = bvh.first_hit(o, d)
        np.testing.assert_array_equal(k, k_ref)
        np.testing.assert_array_equal(np.isfinite(t), k_ref >= 0)
        hit = k >= 0
        np.testing.assert_allclose(t[hit], t_ref[hit], rtol=0, atol=1e-12)
        points = np.einsum("rk,rkj->rj", bary[hit], tri[k[hit]])
        np.testing.assert_allclose(points, o[hit] + t[hit, None] * d[hit], atol=1e-12)
        np.testing.assert_allclose(bary.sum(axis=1)[hit], 1.0, atol=1e-15)
        assert bary.min() >= 0.0 and np.all(bary[~hit] == 0.0)
        t_max = rng.uniform(0.0, 3.0, len(o))
        t_min = rng.uniform(0.0, 0.5, len(o))
        ref, _ = brute_first_hit(tri, o, d, t_min, t_max)
        np.testing.assert_array_equal(bvh.any_hit(o, d, t_max, t_min), np.isfinite(ref))
        _, k2, _ = bvh.first_hit(o, d, t_max, t_min)
        np.testing.assert_array_equal(k2, np.where(np.isfinite(ref), brute_first_hit(tri, o, d, t_min, t_max)[1], -1))


def test_build_invariants():
    """Every triangle in exactly one leaf; leaves hold ≤ leaf_size triangles; every node's box
    holds its triangles and every child's box lies inside its parent's."""
    rng = np.random.default_rng(3)
    tri = np.concatenate([random_soup(rng, 3000, 5.0, 0.05), random_soup(rng, 50, 1.0, 2.0)])
    bvh = TriangleBVH(tri, leaf_size=6)
    leaf = bvh.node_child < 0
    assert bvh.node_count[leaf].max() <= 6
    slots = np.concatenate([np.arange(s, s + n) for s, n in zip(bvh.node_start[leaf], bvh.node_count[leaf])])
    np.testing.assert_array_equal(np.sort(bvh.order[slots]), np.arange(len(tri)))
    for node in np.flatnonzero(~leaf)[:200]:
        for c in (bvh.node_child[node], bvh.node_child[node] + 1):
            assert np.all(bvh.node_lo[c] >= bvh.node_lo[node]) and np.all(bvh.node_hi[c] <= bvh.node_hi[node])
        assert bvh.node_count[bvh.node_child[node]] + bvh.node_count[bvh.node_child[node] + 1] == bvh.node_count[node]
    for node in range(len(bvh.node_count)):
        t = tri[bvh.order[bvh.node_start[node]:bvh.node_start[node] + bvh.node_count[node]]]
        assert np.all(t.min(axis=(0, 1)) >= bvh.node_lo[node]) and np.all(t.max(axis=(0, 1)) <= bvh.node_hi[node])


def test_sphere_mesh_against_the_analytic_sphere():
    """A convex icosphere (1280 triangles) inscribed in a sphere of radius r lies between the
    sphere and the ball of radius r_in (its least facet distance, ≥ 0.99 r here). Rays from
    outside: those passing the centre closer than r_in hit with t between the analytic entry
    distances of the two spheres; those passing farther than r miss. Rays from the centre hit
    at r_in ≤ t ≤ r in every direction; any_hit with t_max below r_in is false, above r true."""
    rng = np.random.default_rng(4)
    r, centre = 0.5, np.array([0.3, -0.2, -1.0])
    tri = icosphere(r, 3, centre)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    plane = np.einsum("ij,ij->i", normal, tri[:, 0] - centre)
    # convex: every vertex of the mesh lies on the inner side of every facet's plane
    assert np.all((tri.reshape(-1, 3) - centre) @ normal.T <= plane + 1e-12)
    r_in = np.abs(plane).min()
    assert r_in > 0.99 * r
    bvh = TriangleBVH(tri)

    count = 20000
    o = centre + rng.normal(size=(count, 3)) * 3.0
    o = centre + (o - centre) * (1.5 * r / np.linalg.norm(o - centre, axis=1, keepdims=True)).clip(1.0)
    target = centre + rng.uniform(-1.2 * r, 1.2 * r, (count, 3))
    d = target - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    rel = o - centre
    along = -np.sum(rel * d, axis=1)
    miss_dist = np.linalg.norm(rel + along[:, None] * d, axis=1)
    t, k, _ = bvh.first_hit(o, d)
    inner, outer = miss_dist < r_in, miss_dist > r
    assert inner.sum() > 3000 and outer.sum() > 3000
    assert np.all(k[inner] >= 0) and np.all(k[outer] == -1)
    t_outer = along - np.sqrt(np.maximum(r * r - miss_dist ** 2, 0.0))
    t_inner = along - np.sqrt(np.maximum(r_in * r_in - miss_dist ** 2, 0.0))
    assert np.all(t[inner] >= t_outer[inner] - 1e-12) and np.all(t[inner] <= t_inner[inner] + 1e-12)

    d = rng.normal(size=(count, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = np.broadcast_to(centre, d.shape)
    t, k, _ = bvh.first_hit(o, d)
    assert np.all(k >= 0) and np.all(t >= r_in - 1e-12) and np.all(t <= r + 1e-12)
    assert not bvh.any_hit(o, d, 0.999 * r_in).any()
    assert bvh.any_hit(o, d, 1.001 * r).all()


def test_no_cracks_on_shared_edges_and_vertices():
    """A flat 40×40 grid (3200 triangles): rays straight down through every vertex and every
    edge midpoint hit (the barycentric tolerance closes edges), at exactly the grid's height."""
    n = 41
    x = np.linspace(-1.0, 1.0, n)
    gx, gy = np.meshgrid(x, x)
    v = np.stack([gx, gy, np.full_like(gx, 0.25)], axis=-1)
    a, b, c, e = v[:-1, :-1], v[:-1, 1:], v[1:, 1:], v[1:, :-1]
    tri = np.concatenate([np.stack([a, b, c], -2).reshape(-1, 3, 3), np.stack([a, c, e], -2).reshape(-1, 3, 3)])
    bvh = TriangleBVH(tri)
    corners = v.reshape(-1, 3)
    mids = np.concatenate([(0.5 * (a + b)).reshape(-1, 3), (0.5 * (a + e)).reshape(-1, 3),
                           (0.5 * (a + c)).reshape(-1, 3)])
    points = np.concatenate([corners, mids])
    o = points + np.array([0.0, 0.0, 1.0])
    t, k, _ = bvh.first_hit(o, np.tile([0.0, 0.0, -1.0], (len(o), 1)))
    assert np.all(k >= 0)
    np.testing.assert_allclose(t, 1.0, atol=1e-15)


def test_degenerate_and_invalid_rays_and_triangles():
    """Zero-area triangles are never hit; a ray in a triangle's plane misses it; NaN or zero
    directions and NaN origins hit nothing; t_min and t_max are strict; no NaN reaches an
    output; an empty BVH hits nothing; non-finite triangles are refused."""
    tri = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]],
                    [[0, 0, 1], [1, 1, 1], [2, 2, 1]],  # collinear: zero area
                    [[5, 5, 5], [5, 5, 5], [5, 5, 5]]], float)  # a point
    bvh = TriangleBVH(tri)
    o = np.array([[0.2, 0.2, 1.0], [0.2, 0.2, 1.0], [-1.0, 0.2, 0.0], [1.5, 1.5, 3.0],
                  [5.0, 5.0, 6.0], [np.nan, 0.0, 1.0], [0.2, 0.2, 1.0], [0.2, 0.2, 1.0], [0.2, 0.2, 1.0]])
    d = np.array([[0, 0, -1], [0, 0, -1], [1, 0, 0], [0, 0, -1], [0, 0, -1], [0, 0, -1],
                  [0, 0, 0], [np.nan, 0, -1], [0, 0, -1]], float)
    t_max = np.array([np.inf, 1.0, np.inf, np.inf, np.inf, np.inf, np.inf, np.inf, 1.0 + 1e-9])
    t, k, bary = bvh.first_hit(o, d, t_max)
    np.testing.assert_array_equal(k, [0, -1, -1, -1, -1, -1, -1, -1, 0])
    assert np.all(np.isfinite(bary)) and not np.isnan(t).any()
    assert bvh.any_hit(o[:1], d[:1], 2.0, t_min=1.0).tolist() == [False]  # t = 1 is not > t_min
    empty = TriangleBVH(np.zeros((0, 3, 3)))
    t, k, _ = empty.first_hit(o, np.nan_to_num(d))
    assert np.all(k == -1) and np.all(np.isinf(t)) and not empty.any_hit(o, d).any()
    with pytest.raises(ValueError):
        TriangleBVH(np.full((1, 3, 3), np.nan))


def test_results_do_not_depend_on_chunks_or_budgets(monkeypatch):
    """Tiny ray chunks, a tiny pair budget (wavefronts split many times) and one leaf round give
    bit-identical results to the defaults."""
    rng = np.random.default_rng(5)
    tri = random_soup(rng, 2000, 2.0, 0.1)
    bvh = TriangleBVH(tri)
    o, d = rng.uniform(-3, 3, (3000, 3)), rng.normal(size=(3000, 3))
    ref = bvh.first_hit(o, d)
    ref_any = bvh.any_hit(o, d, 2.0)
    monkeypatch.setattr(raycast, "RAY_CHUNK", 97)
    monkeypatch.setattr(raycast, "PAIR_BUDGET", 64)
    monkeypatch.setattr(raycast, "LEAF_ROUNDS", 1)
    for a, b in zip(bvh.first_hit(o, d), ref):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(bvh.any_hit(o, d, 2.0), ref_any)


def test_pathological_builds_terminate(monkeypatch):
    """1000 copies of one triangle (identical centres: lists halved) and 300 triangles at
    exponentially growing distances (1 mm to 2600 km: SAH peels a few per level) build with
    bounded depth and give brute force's hits; so does a build halving every list below
    level 2 (the depth guard, forced)."""
    same = np.tile(np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], float), (1000, 1, 1))
    bvh = TriangleBVH(same)
    assert bvh.depth <= 12
    t, k, _ = bvh.first_hit(np.array([[0.2, 0.2, 1.0]]), np.array([[0.0, 0.0, -1.0]]))
    assert t[0] == 1.0 and 0 <= k[0] < 1000
    x = 1.1 ** np.arange(300) * 1e-3
    zero, one = np.zeros_like(x), np.ones_like(x)
    tri = np.stack([np.stack([x, zero, zero], 1), np.stack([x, one, zero], 1), np.stack([x, zero, one], 1)], axis=1)
    gap = np.diff(x, prepend=x[0] - 1e-4)
    o = np.stack([x - 0.25 * gap, np.full_like(x, 0.25), np.full_like(x, 0.25)], 1)
    d = np.tile([1.0, 0.0, 0.0], (len(x), 1))
    for guard in (raycast.MAX_SAH_LEVELS, 2):
        monkeypatch.setattr(raycast, "MAX_SAH_LEVELS", guard)
        bvh = TriangleBVH(tri, leaf_size=2)
        assert bvh.depth <= 40
        t, k, _ = bvh.first_hit(o, d)
        np.testing.assert_array_equal(k, np.arange(len(x)))
        np.testing.assert_allclose(t, 0.25 * gap, rtol=1e-9)


def test_from_mesh_and_large_scenes_stay_exact():
    """An indexed mesh gives the same BVH as its triangle soup; a 20 000-triangle scene far from
    the origin (10⁴ m) agrees with brute force on the rays' nearest hits."""
    rng = np.random.default_rng(6)
    vertices = rng.normal(size=(300, 3))
    faces = rng.integers(0, 300, (400, 3))
    a, b = TriangleBVH.from_mesh(vertices, faces), TriangleBVH(vertices[faces])
    np.testing.assert_array_equal(a.order, b.order)
    tri = random_soup(rng, 20000, 10.0, 0.15) + 1e4
    bvh = TriangleBVH(tri)
    o = rng.uniform(-11, 11, (300, 3)) + 1e4
    d = rng.normal(size=(300, 3))
    t, k, _ = bvh.first_hit(o, d)
    t_ref, k_ref = brute_first_hit_few_rays(tri, o, d)
    assert (k_ref >= 0).sum() > 50
    np.testing.assert_array_equal(k, k_ref)
    np.testing.assert_allclose(t[k >= 0], t_ref[k >= 0], atol=1e-9)

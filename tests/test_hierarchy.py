"""Hierarchical light volumes (addon/core/light/hierarchy.py) against their definitions.

References: the beams' own cross-sections (``BeamSet.cross_section``) for containment, a
brute-force per-beam test on sampled points of each beam's lit region for conservativeness,
the flat (per-beam) mode for the hierarchical one, and the CPU evaluator
(``cpu_irradiance.irradiance_at_points``) for "a dropped beam lights nothing that is seen".
"""


import numpy as np
import pytest

from addon.core.light.beams import BeamSet, build_beams
from addon.core.light.hierarchy import (
    BHX,
    BHY,
    BLX,
    BLY,
    THX,
    THY,
    TLX,
    TLY,
    ZMAX,
    ZMIN,
    BeamHierarchy,
    frustum_planes,
    look_at_matrix,
    perspective_matrix,
)
from addon.core.mesh import vertex_normals
from addon.core.receivers.cpu_irradiance import irradiance_at_points
from bench.hierarchy import demo_boxes, paper_views, pool_beams, pool_mesh, view_matrix
from helpers import IOR, sun, sun_to_light
from reference.height_fields import WaveField, grid_mesh

Z_BOTTOM = -1.0  # m: the deepest receiver plane of the small test meshes
EXTENT = (-1.0, 1.0, -1.0, 1.0)
LIGHT = sun(sun_to_light(35.0, 20.0))


# ---------------------------------------------------------------- water meshes
def _beams(vertices, triangles, light=LIGHT):
    return build_beams(vertices, triangles, vertex_normals(vertices, triangles), light, IOR)


def wavy_grid(seed, n=41):
    """A grid under three random waves (slopes ≲ 0.5)."""
    rng = np.random.default_rng(seed)
    k = rng.uniform(-12.0, 12.0, (3, 2))
    field = WaveField(rng.uniform(0.005, 0.02, 3), k[:, 0], k[:, 1], rng.uniform(0, 2 * np.pi, 3))
    return grid_mesh(field, EXTENT, n)


def steep_folded(seed, n=41):
    """Waves with slopes > 1 and a horizontal (Gerstner-like) displacement strong enough to
    fold the surface over itself; beams cross through foci within the depth."""
    rng = np.random.default_rng(seed)
    k = np.array([[9.0, 3.0], [-4.0, 10.0]])
    amplitude = np.array([0.12, 0.08])  # slopes a·|k| ≈ 1.1 and 0.86
    field = WaveField(amplitude, k[:, 0], k[:, 1], rng.uniform(0, 2 * np.pi, 2))
    vertices, triangles = grid_mesh(field, EXTENT, n)
    x, y = vertices[:, 0].copy(), vertices[:, 1].copy()
    for a, (kx, ky), phase in zip(amplitude, k, field.phases):
        knorm = np.hypot(kx, ky)
        c = np.cos(kx * x + ky * y + phase)
        vertices[:, 0] -= 1.6 * a * kx / knorm * c  # choppiness 1.6·a·|k| > 1: folds
        vertices[:, 1] -= 1.6 * a * ky / knorm * c
    return vertices, triangles


def jittered_flipped(seed, n=36):
    """Not a grid: jittered vertices, random quad diagonals, vertex ids and triangle order
    shuffled (so a triangle's lowest id is a random corner)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(-1.0, 1.0, n)
    x, y = np.meshgrid(t, t)
    step = t[1] - t[0]
    xy = np.stack([x.ravel(), y.ravel()], axis=1) + rng.uniform(-0.3, 0.3, (n * n, 2)) * step
    z = 0.02 * np.sin(7.0 * xy[:, 0] + 2.0) * np.cos(5.0 * xy[:, 1])
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1))
    v00 = (j * n + i).ravel()
    v10, v01, v11 = v00 + 1, v00 + n, v00 + n + 1
    flip = rng.random(len(v00)) < 0.5
    first = np.where(flip[:, None], np.stack([v00, v10, v01], 1), np.stack([v00, v10, v11], 1))
    second = np.where(flip[:, None], np.stack([v10, v11, v01], 1), np.stack([v00, v11, v01], 1))
    triangles = np.concatenate([first, second])
    perm = rng.permutation(n * n)  # new id of each old vertex
    vertices = np.empty((n * n, 3))
    vertices[perm] = np.column_stack([xy, z])
    triangles = perm[triangles][rng.permutation(len(triangles))]
    return vertices, triangles


def disk_fan(seed, rings=14, segments=48):
    """A round pond: a centre vertex fanned to concentric rings (non-uniform triangle sizes,
    one vertex shared by ``segments`` triangles)."""
    rng = np.random.default_rng(seed)
    radius = np.linspace(0.0, 1.0, rings + 1)[1:]
    angle = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    r, a = np.meshgrid(radius, angle + rng.uniform(0, 0.1), indexing="ij")
    xy = np.concatenate([[[0.0, 0.0]], np.stack([r * np.cos(a), r * np.sin(a)], -1).reshape(-1, 2)])
    z = 0.015 * np.sin(9.0 * np.hypot(xy[:, 0], xy[:, 1]) + rng.uniform(0, 6))
    ring = lambda k, s: 1 + k * segments + s % segments  # noqa: E731
    s = np.arange(segments)
    tris = [np.stack([np.zeros(segments, int), ring(0, s), ring(0, s + 1)], 1)]
    for k in range(rings - 1):
        tris.append(np.stack([ring(k, s), ring(k + 1, s), ring(k + 1, s + 1)], 1))
        tris.append(np.stack([ring(k, s), ring(k + 1, s + 1), ring(k, s + 1)], 1))
    return np.column_stack([xy, z]), np.concatenate(tris)


MESHES = {
    "wavy grid": lambda: wavy_grid(1),
    "wavy grid 2": lambda: wavy_grid(2, n=57),
    "steep folded": lambda: steep_folded(3),
    "jittered flipped": lambda: jittered_flipped(4),
    "disk fan": lambda: disk_fan(5),
}


@pytest.fixture(scope="module", params=sorted(MESHES))
def scene(request):
    vertices, triangles = MESHES[request.param]()
    beams = _beams(vertices, triangles)
    hierarchy = BeamHierarchy.build(vertices, triangles).update(beams, Z_BOTTOM)
    return request.param, vertices, triangles, beams, hierarchy


# ---------------------------------------------------------------- random views and receivers
def random_camera(rng):
    eye = np.concatenate([rng.uniform(-4, 4, 2), rng.uniform(-0.5, 4.0, 1)])
    target = np.concatenate([rng.uniform(-1, 1, 2), rng.uniform(-1, 0, 1)])
    matrix = perspective_matrix(rng.uniform(10, 110), rng.uniform(0.5, 2.0), rng.uniform(0.05, 1.0),
                                rng.uniform(3.0, 30.0)) @ look_at_matrix(eye, target)
    return frustum_planes(matrix, normalize=bool(rng.random() < 0.5))


def random_boxes(rng, count=None):
    """Receiver boxes around the water, some flat (zero thickness), some reaching above it."""
    count = rng.integers(1, 8) if count is None else count
    centre = np.column_stack([rng.uniform(-1.4, 1.4, (count, 2)), rng.uniform(Z_BOTTOM, 0.2, count)])
    half = rng.uniform(0.0, 0.6, (count, 3)) * (rng.random((count, 3)) > 0.15)
    lo, hi = centre - half, centre + half
    lo[:, 2] = np.maximum(lo[:, 2], Z_BOTTOM)
    return np.stack([lo, hi], axis=1)


def same(a, b):
    a, b = a.sorted(), b.sorted()
    return np.array_equal(a.rows, b.rows) and np.array_equal(a.z_lo, b.z_lo) and np.array_equal(a.z_hi, b.z_hi)


# ---------------------------------------------------------------- containment
def _lerp_rect(bounds, s):
    """The parent beam's cross-section rectangle at fractions s of the way up (n,)."""
    lo = np.stack([bounds[:, BLX] + (bounds[:, TLX] - bounds[:, BLX]) * s,
                   bounds[:, BLY] + (bounds[:, TLY] - bounds[:, BLY]) * s], axis=1)
    hi = np.stack([bounds[:, BHX] + (bounds[:, THX] - bounds[:, BHX]) * s,
                   bounds[:, BHY] + (bounds[:, THY] - bounds[:, BHY]) * s], axis=1)
    return lo, hi


def test_parent_beams_contain_their_beams(scene):
    """Every beam's six bounding points (its cross-sections at Z and z_bottom, as
    BeamSet.cross_section gives them) lie in its leaf's two rectangles exactly (no
    tolerance), its surface vertices and 64 random points of its lit region lie inside the
    leaf's parent beam (1e-9 m), and every child's rectangles lie in its parent's exactly."""
    name, _, _, beams, h = scene
    m = len(beams)
    z_top, z_b = h.z_top, h.z_bottom
    points = h.beam_points()
    assert np.allclose(points[:, :3, :2], beams.cross_section(z_top), rtol=0, atol=1e-12)
    assert np.allclose(points[:, 3:, :2], beams.cross_section(z_b), rtol=0, atol=1e-12)
    assert z_top == beams.top[:, :, 2].max()

    bounds, counts = h.node_bounds(h.depth)
    leaf = bounds[h.node_of_beams()]
    top, bottom = points[:, :3], points[:, 3:]
    for pts, (lx, hx, ly, hy) in ((top, (TLX, THX, TLY, THY)), (bottom, (BLX, BHX, BLY, BHY))):
        assert np.all(pts[:, :, 0] >= leaf[:, [lx]]) and np.all(pts[:, :, 0] <= leaf[:, [hx]])
        assert np.all(pts[:, :, 1] >= leaf[:, [ly]]) and np.all(pts[:, :, 1] <= leaf[:, [hy]])
    ztop = beams.top[:, :, 2].max(axis=1)
    assert np.all(leaf[:, ZMIN] <= ztop) and np.all(ztop <= leaf[:, ZMAX])

    # The surface vertices and random points of the lit region (xy ∈ q₀q₁q₂(z), z between
    # z_bottom and the water triangle, as the exact per-pixel test defines it).
    rng = np.random.default_rng(0)
    samples = 64
    rows = np.repeat(np.arange(m), samples)
    bary = rng.dirichlet(np.ones(3), len(rows))
    surface = np.sum(bary * beams.top[rows, :, 2], axis=1)
    z = z_b + rng.random(len(rows)) * (surface - z_b)
    lit = np.einsum("nk,nkj->nj", bary, beams.cross_section(z, rows))
    for xy, zz, owner in ((lit, z, rows), (beams.top[:, :, :2].reshape(-1, 2), beams.top[:, :, 2].ravel(),
                                           np.repeat(np.arange(m), 3))):
        lo, hi = _lerp_rect(leaf[owner], (zz - z_b) / (z_top - z_b))
        assert np.all(xy >= lo - 1e-9) and np.all(xy <= hi + 1e-9), name

    for level in range(h.depth):
        parent, parent_counts = h.node_bounds(level)
        child, child_counts = h.node_bounds(level + 1)
        assert np.array_equal(child_counts.reshape(-1, 4).sum(axis=1), parent_counts)
        filled = child_counts > 0
        up = parent[np.arange(len(child)) // 4]
        for c in (TLX, TLY, BLX, BLY, ZMIN):
            assert np.all(child[filled, c] >= up[filled, c])
        for c in (THX, THY, BHX, BHY, ZMAX):
            assert np.all(child[filled, c] <= up[filled, c])
    hulls = h.parent_hulls(h.depth)[counts > 0]
    assert np.array_equal(hulls[:, :4, 0].min(axis=1), bounds[counts > 0, TLX])
    assert np.all(hulls[:, :4, 2] == z_top) and np.all(hulls[:, 4:, 2] == z_b)
    assert counts.sum() == m


def test_every_beam_in_exactly_one_leaf(scene):
    """The leaves partition the beams: the sort order is a permutation, each leaf's range
    holds exactly its beams, and a triangle sits in the leaf of its lowest-numbered vertex."""
    _, _, _, beams, h = scene
    order = h._state.order
    assert np.array_equal(np.sort(order), np.arange(len(beams)))
    leaf = h.node_of_beams()
    assert np.all(np.diff(leaf[order]) >= 0)
    _, counts = h.node_bounds(h.depth)
    assert np.array_equal(np.bincount(leaf, minlength=len(counts)), counts)
    assert np.array_equal(leaf, h.leaf_of_vertex[beams.vertex_ids.min(axis=1)])


# ---------------------------------------------------------------- hierarchical == flat
def test_hierarchical_equals_flat_random_views(scene):
    """40 random cameras (inside and outside the pool, normalised or raw planes, near and far
    planes cutting the beams) × random receiver boxes (flat ones, ones above the water), then
    60 sets of boxes whose tops end among the wave crests, and no planes or no boxes: the
    hierarchical mode returns exactly the flat mode's beams and spans (bit for bit)."""
    name, _, _, beams, h = scene
    rng = np.random.default_rng(11)
    kept_any = False
    for _ in range(40):
        planes, boxes = random_camera(rng), random_boxes(rng)
        flat = h.cull_and_clamp(planes, boxes, hierarchical=False)
        hier = h.cull_and_clamp(planes, boxes, hierarchical=True)
        assert same(flat, hier), name
        kept_any |= 0 < len(flat.rows) < len(beams)
    assert kept_any
    # Boxes whose tops end among the wave crests (a rock breaking the surface): the beams of
    # one node reach different heights, so only heights every beam reaches decide for all.
    z_lo, z_hi = beams.top[:, :, 2].min(), beams.top[:, :, 2].max()
    for _ in range(60):
        boxes = random_boxes(rng, 6)
        boxes[:, 1, 2] = rng.uniform(z_lo, z_hi, len(boxes))
        boxes[:, 0, 2] = np.minimum(boxes[:, 0, 2], boxes[:, 1, 2])
        planes = random_camera(rng) if rng.random() < 0.5 else np.zeros((0, 4))
        assert same(h.cull_and_clamp(planes, boxes, False), h.cull_and_clamp(planes, boxes, True)), name
    for planes, boxes in ((np.zeros((0, 4)), random_boxes(rng, 3)), (random_camera(rng), np.zeros((0, 2, 3)))):
        assert same(h.cull_and_clamp(planes, boxes, False), h.cull_and_clamp(planes, boxes, True))


def test_node_decides_only_at_heights_all_its_beams_reach():
    """Two beams in one leaf, tops at z = 0 and 0.5, slanting +1 m in x per metre up; a box
    from x = 0.7 whose top (0.25) lies between the tops. Extrapolated to 0.25 both beams
    overlap the box, but the low beam ends at z = 0, where it is still left of x = 0.7: it
    must be dropped (brute force by hand), the high one kept with span [z_bottom, 0.25]."""
    top = np.array([[[0.5, 0.0, 0.0], [0.55, 0.0, 0.0], [0.5, 0.05, 0.0]],
                    [[1.0, 0.0, 0.5], [1.05, 0.0, 0.5], [1.0, 0.05, 0.5]]])
    directions = np.broadcast_to(np.array([-1.0, 0.0, -1.0]) / np.sqrt(2.0), top.shape).copy()
    beams = BeamSet(top, directions, np.ones(2), np.ones(3), np.array([[0, 1, 2], [3, 4, 5]]),
                    directions[0, 0])
    h = BeamHierarchy.build(top.reshape(-1, 3), beams.vertex_ids, depth=0, buckets=(1, 1)).update(beams, -1.0)
    box = np.array([[[0.7, -5.0, -1.0], [5.0, 5.0, 0.25]]])
    for hierarchical in (True, False):
        rows, z_lo, z_hi, _ = h.cull_and_clamp(np.zeros((0, 4)), box, hierarchical)
        assert rows.tolist() == [1] and z_lo.tolist() == [-1.0] and z_hi.tolist() == [0.25]


@pytest.fixture(scope="module")
def pool():
    vertices, triangles = pool_mesh(120)
    beams = pool_beams(vertices, triangles)
    boxes = demo_boxes()
    hierarchy = BeamHierarchy.build(vertices, triangles).update(beams, boxes[:, 0, 2].min())
    return beams, boxes, hierarchy


def test_paper_views_identical_and_fractions(pool):
    """The demo pool (120² water, its 7 receiver boxes) seen by the demo camera and by the four
    views fitted to hold 100%, 50%, 35% and 25% of the beams (±2%): both modes return the same
    beams and spans, and the hierarchy tests far fewer beams than there are."""
    _, boxes, h = pool
    views = paper_views(h, boxes)
    fractions = {name: got for name, _, _, got in views}
    print("visible fractions:", {k: round(v, 4) for k, v in fractions.items()})
    for (name, planes, _, got), want in zip(views, (1.0, 0.5, 0.35, 0.25)):
        assert abs(got - want) <= 0.02, (name, got)
        flat = h.cull_and_clamp(planes, boxes, hierarchical=False)
        hier = h.cull_and_clamp(planes, boxes, hierarchical=True)
        assert same(flat, hier), name
        tested = hier.stats["beam_plane_tests"] + hier.stats["beam_box_tests"]
        assert tested < 0.5 * (flat.stats["beam_plane_tests"] + flat.stats["beam_box_tests"]), name
    # The demo camera: 50 mm lens on a 36 mm sensor, 16:9, at (0, −6.5, 2.2) pitched 72°.
    fov_y = np.degrees(2 * np.arctan(18.0 / 50.0 * 9.0 / 16.0))
    look = np.array([0.0, np.sin(np.radians(72)), -np.cos(np.radians(72))])
    planes = frustum_planes(view_matrix((0.0, -6.5, 2.2), np.array([0.0, -6.5, 2.2]) + look, fov_y))
    assert same(h.cull_and_clamp(planes, boxes, False), h.cull_and_clamp(planes, boxes, True))


# ---------------------------------------------------------------- conservativeness
def _inside_planes(planes, points):
    return np.all(points @ planes[:, :3].T + planes[:, 3] >= 0.0, axis=1)


def test_conservative_against_brute_force(scene):
    """Brute force per beam, 24 random views × boxes: (1) a beam whose six bounding points
    are all outside one frustum plane is never kept; (2) a beam with a sampled point of its
    lit region inside a box and the frustum is kept, and its span holds that point's height;
    (3) every span lies in [z_bottom, beam top] and starts at a box's bottom (or z_bottom)."""
    name, _, _, beams, h = scene
    rng = np.random.default_rng(5)
    m = len(beams)
    ztop = beams.top[:, :, 2].max(axis=1)
    six = np.concatenate([np.dstack([beams.cross_section(h.z_top), np.full((m, 3, 1), h.z_top)]),
                          np.dstack([beams.cross_section(h.z_bottom), np.full((m, 3, 1), h.z_bottom)])], axis=1)
    samples = 32
    rows = np.repeat(np.arange(m), samples)
    bary = rng.dirichlet(np.ones(3), len(rows))
    surface = np.sum(bary * beams.top[rows, :, 2], axis=1)
    z = h.z_bottom + rng.random(len(rows)) * (surface - h.z_bottom)
    lit = np.column_stack([np.einsum("nk,nkj->nj", bary, beams.cross_section(z, rows)), z])
    witnessed = 0
    for _ in range(24):
        planes, boxes = random_camera(rng), random_boxes(rng)
        result = h.cull_and_clamp(planes, boxes, hierarchical=True)
        kept = np.zeros(m, dtype=bool)
        kept[result.rows] = True
        values = np.einsum("mpj,kj->mpk", six, planes[:, :3]) + planes[:, 3]
        wholly_outside = np.any(np.all(values < 0.0, axis=1), axis=1)
        assert not np.any(kept & wholly_outside), name
        in_box = np.zeros(len(rows), dtype=bool)
        for lo, hi in boxes:
            in_box |= np.all((lit >= lo) & (lit <= hi), axis=1)
        seen = in_box & _inside_planes(planes, lit)
        assert np.all(kept[rows[seen]]), name
        span_lo = np.full(m, np.nan)
        span_hi = np.full(m, np.nan)
        span_lo[result.rows], span_hi[result.rows] = result.z_lo, result.z_hi
        assert np.all(span_lo[rows[seen]] <= z[seen]) and np.all(z[seen] <= span_hi[rows[seen]])
        witnessed += int(seen.sum())
        assert np.all(result.z_lo >= h.z_bottom) and np.all(result.z_hi <= ztop[result.rows])
        starts = np.append(np.maximum(boxes[:, 0, 2], h.z_bottom), h.z_bottom)
        assert np.all(np.isin(result.z_lo, starts))
    assert witnessed > 1000


# ---------------------------------------------------------------- dropped beams light nothing seen
@pytest.mark.parametrize("view", [1, 2, 3])
def test_dropped_beams_contribute_nothing(pool, view):
    """Demo pool, the 50/35/25% views: at 4000 random points inside the receivers' boxes and
    the frustum (random normals), the CPU irradiance of the kept beams equals that of all
    beams (rel ≤ 1e-12); at heights z_j, the beams whose span holds z_j alone give it too."""
    beams, boxes, h = pool
    _, planes, _, _ = paper_views(h, boxes)[view]
    result = h.cull_and_clamp(planes, boxes, hierarchical=True)
    assert len(result.rows) < 0.7 * len(beams)
    rng = np.random.default_rng(view)
    per_box = 4000
    lo, hi = boxes[:, 0], boxes[:, 1]
    which = rng.integers(0, len(boxes), per_box * 3)
    points = lo[which] + rng.random((len(which), 3)) * (hi - lo)[which]
    points = points[_inside_planes(planes, points)][:4000]
    normals = rng.normal(size=points.shape)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    normals[:, 2] = np.abs(normals[:, 2])  # mostly facing the light from above
    everything = irradiance_at_points(beams, points, normals)
    kept = irradiance_at_points(beams.subset(result.rows), points, normals)
    assert np.count_nonzero(everything[:, 0]) > 0.3 * len(points)
    assert np.abs(kept - everything).sum() <= 1e-12 * np.abs(everything).sum()

    # Spans: horizontal layers of points; only beams whose span holds the layer's height.
    for z in (-1.5, -1.2, -0.95, -0.6, -0.2, 0.0):
        mask = (boxes[:, 0, 2] <= z) & (z <= boxes[:, 1, 2])
        which = rng.choice(np.flatnonzero(mask), 1500)
        layer = lo[which] + rng.random((len(which), 3)) * (hi - lo)[which]
        layer[:, 2] = z
        layer = layer[_inside_planes(planes, layer)]
        up = np.tile([0.0, 0.0, 1.0], (len(layer), 1))
        rows = result.rows[(result.z_lo <= z) & (z <= result.z_hi)]
        a = irradiance_at_points(beams, layer, up)
        b = irradiance_at_points(beams.subset(rows), layer, up)
        assert np.abs(a - b).sum() <= 1e-12 * max(np.abs(a).sum(), 1e-300), z


# ---------------------------------------------------------------- frame to frame, subsets, API
def test_changing_beam_sets(scene):
    """Dropping a random 30% of the beams (as unlit or degenerate triangles are), then going
    back: the leaves follow the beams (cache invalidated and reused), both modes agree and
    every beam stays inside its leaf's rectangles."""
    name, _, _, beams, h = scene
    rng = np.random.default_rng(2)
    planes, boxes = random_camera(rng), random_boxes(rng, 4)
    for subset in (beams.subset(np.sort(rng.choice(len(beams), int(0.7 * len(beams)), replace=False))), beams):
        h.update(subset, Z_BOTTOM)
        assert same(h.cull_and_clamp(planes, boxes, False), h.cull_and_clamp(planes, boxes, True)), name
        bounds, counts = h.node_bounds(h.depth)
        assert counts.sum() == len(subset)
        leaf = bounds[h.node_of_beams()]
        pts = h.beam_points()
        assert np.all(pts[:, 3:, 0] >= leaf[:, [BLX]]) and np.all(pts[:, 3:, 0] <= leaf[:, [BHX]])
        assert np.all(pts[:, :3, 1] >= leaf[:, [TLY]]) and np.all(pts[:, :3, 1] <= leaf[:, [THY]])


def test_next_frame_reuses_leaf_order():
    """A moving wave (same topology, all beams lit) keeps the leaf sort; the result still
    equals the flat mode's and beams stay inside their leaves."""
    vertices, triangles = wavy_grid(7)
    h = BeamHierarchy.build(vertices, triangles)
    h.update(_beams(vertices, triangles), Z_BOTTOM)
    cache = h._sort_cache
    vertices[:, 2] = 0.015 * np.sin(6.0 * vertices[:, 0] + 1.0)
    beams = _beams(vertices, triangles)
    h.update(beams, Z_BOTTOM)
    assert len(beams) == len(triangles) and h._sort_cache is cache
    rng = np.random.default_rng(3)
    for _ in range(10):
        planes, boxes = random_camera(rng), random_boxes(rng)
        assert same(h.cull_and_clamp(planes, boxes, False), h.cull_and_clamp(planes, boxes, True))


def test_depth_from_mesh_size():
    """Depth and buckets follow the triangle count: 16–64 triangles per leaf for grids from
    120² to 1000², at least 4 buckets along a side; ``depth``/``buckets`` override it."""
    for n in (120, 160, 200, 500, 1000):
        t = np.linspace(-2, 2, n)
        x, y = np.meshgrid(t, t)
        vertices = np.stack([x.ravel(), y.ravel()], 1)
        triangles = np.zeros((2 * (n - 1) ** 2, 3), dtype=np.int64)
        triangles[:, 0] = np.repeat(np.arange((n - 1) ** 2), 2) % (n * n)
        h = BeamHierarchy.build(vertices, triangles)
        per_leaf = len(triangles) / h.leaf_count
        assert 16 <= per_leaf <= 64, (n, per_leaf)
        assert min(h.buckets) >= 4
    h = BeamHierarchy.build(vertices, triangles, depth=2, buckets=(3, 5))
    assert h.depth == 2 and h.buckets == (3, 5) and h.leaf_count == 3 * 5 * 16
    assert h.fits(vertices, triangles) and not h.fits(vertices[:-1], triangles)


def test_for_beams_needs_no_mesh(scene):
    """A hierarchy built from a beam set alone gives the same culling as the mesh's."""
    _, _, _, beams, h = scene
    other = BeamHierarchy.for_beams(beams).update(beams, Z_BOTTOM)
    h.update(beams, Z_BOTTOM)
    rng = np.random.default_rng(8)
    for _ in range(5):
        planes, boxes = random_camera(rng), random_boxes(rng)
        assert same(other.cull_and_clamp(planes, boxes, True), h.cull_and_clamp(planes, boxes, False))


def test_frustum_planes_match_clip_test():
    """A point is inside all six planes exactly when its clip coordinates satisfy
    −w ≤ x, y, z ≤ w (OpenGL), for a random camera and 20 000 points."""
    rng = np.random.default_rng(4)
    matrix = perspective_matrix(50.0, 1.5, 0.3, 12.0) @ look_at_matrix((3.0, -2.0, 2.0), (0.0, 0.5, -1.0))
    points = rng.uniform(-8, 8, (20000, 3))
    clip = np.column_stack([points, np.ones(len(points))]) @ matrix.T
    w = clip[:, 3:4]
    inside = np.all((clip[:, :3] >= -w) & (clip[:, :3] <= w), axis=1)
    assert 100 < inside.sum() < len(points)
    for normalize in (True, False):
        assert np.array_equal(_inside_planes(frustum_planes(matrix, normalize), points), inside)


def test_pad_and_input_checks(pool):
    """``pad`` grows boxes (a superset of beams, spans that contain the unpadded ones); a box
    below z_bottom, reversed boxes and culling before ``update`` are refused."""
    beams, boxes, h = pool
    _, planes, _, _ = paper_views(h, boxes)[1]
    plain = h.cull_and_clamp(planes, boxes).sorted()
    padded = h.cull_and_clamp(planes, boxes, pad=1e-3).sorted()
    assert same(padded, h.cull_and_clamp(planes, boxes, hierarchical=False, pad=1e-3))
    where = np.searchsorted(padded.rows, plain.rows)
    assert np.array_equal(padded.rows[where], plain.rows)
    assert np.all(padded.z_lo[where] <= plain.z_lo) and np.all(padded.z_hi[where] >= plain.z_hi)
    with pytest.raises(ValueError, match="below z_bottom"):
        h.cull_and_clamp(planes, boxes - [0.0, 0.0, 0.5])
    with pytest.raises(ValueError, match="min > max"):
        h.cull_and_clamp(planes, boxes[:, ::-1])
    fresh = BeamHierarchy.for_beams(beams)
    with pytest.raises(RuntimeError):
        fresh.cull_and_clamp(planes, boxes)


def test_deferred_levels_and_the_cull_planner_change_no_result():
    """``update(levels=False)`` defers the parent beams to the first query that needs them, and
    ``FrameState.cull``'s cost model (``frame_state.CullPlanner``) picks flat or hierarchical per
    query: one box query on a 200² mesh goes flat and builds no level; a query with seven boxes, a
    frustum, or any query once the levels exist goes hierarchical. Every choice returns the same
    beams and bit-identical spans as the eager hierarchical query."""
    from addon.core.frame_state import SPAN_PAD, FrameState

    vertices, triangles = pool_mesh(200)
    beams = pool_beams(vertices, triangles)
    boxes = demo_boxes()
    z_bottom = float(boxes[:, 0, 2].min()) - 2 * SPAN_PAD
    eager = BeamHierarchy.build(vertices, triangles).update(beams, z_bottom)
    planes = paper_views(eager, boxes)[1][1]  # the 50% view's frustum

    def same(result, reference):
        a, b = np.argsort(result.rows), np.argsort(reference.rows)
        np.testing.assert_array_equal(result.rows[a], reference.rows[b])
        np.testing.assert_array_equal(result.z_lo[a], reference.z_lo[b])
        np.testing.assert_array_equal(result.z_hi[a], reference.z_hi[b])

    lazy = BeamHierarchy.build(vertices, triangles).update(beams, z_bottom, levels=False)
    state = FrameState(0, None, beams, lazy, boxes, z_bottom)
    one = boxes[:1]
    same(state.cull((), boxes=one), eager.cull_and_clamp((), one, pad=SPAN_PAD))
    assert not lazy.levels_built and state.passes["hierarchy"]["queries"] == {"flat": 1, "hierarchical": 0}
    same(state.cull((), boxes=boxes), eager.cull_and_clamp((), boxes, pad=SPAN_PAD))  # seven boxes: worth the levels
    assert lazy.levels_built and state.passes["hierarchy"]["queries"] == {"flat": 1, "hierarchical": 1}
    same(state.cull((), boxes=one), eager.cull_and_clamp((), one, pad=SPAN_PAD))
    assert state.passes["hierarchy"]["queries"]["hierarchical"] == 2
    fresh = BeamHierarchy.build(vertices, triangles).update(beams, z_bottom, levels=False)
    framed = FrameState(0, None, beams, fresh, boxes, z_bottom)
    same(framed.cull(planes), eager.cull_and_clamp(planes, boxes, pad=SPAN_PAD))
    assert fresh.levels_built and framed.passes["hierarchy"]["last"] == "a frustum: hierarchical"
    for hierarchical in (True, False):
        again = BeamHierarchy.build(vertices, triangles).update(beams, z_bottom, levels=False)
        same(again.cull_and_clamp(planes, boxes, hierarchical=hierarchical, pad=SPAN_PAD),
             eager.cull_and_clamp(planes, boxes, pad=SPAN_PAD))

"""Vertex normals from local polynomial fits (addon/core/water/normals.py) against exact normals.

References: the analytic normals of ``reference.height_fields.WaveField`` (sampled meshes:
regular grids and irregular triangulations), planes, paraboloids and cubic height fields
(which the fits reproduce exactly), and a sphere (normal = position / radius).
"""

import warnings

import numpy as np
import pytest

from addon.core.mesh import vertex_normals
from addon.core.water.normals import (
    METHODS,
    estimate_normals,
    smooth_normals,
    vertex_normals_from_corners,
    vertex_rings,
)
from reference.height_fields import WaveField, grid_mesh

# The benchmark's water (bench/normals_refine.py): two crossing waves, 3 and 2 cm high, 0.7 and 0.45 m long.
FIELD = WaveField([0.03, 0.02], [2 * np.pi / 0.7, 2 * np.pi * 0.6 / 0.45], [0.0, 2 * np.pi * 0.8 / 0.45],
                  [0.0, 0.0], z0=1.0)
EXTENT = (-2.0, 2.0, -2.0, 2.0)
SIZES = (50, 100, 200, 400)


def irregular_mesh(field, extent, n, jitter=0.2, flips=0.5, seed=0):
    """An n×n grid mesh of ``field`` with interior vertices moved by up to ``jitter`` cells in x and y
    (heights re-sampled on the field) and a fraction ``flips`` of the quad diagonals flipped where
    the quad stays convex: valences 4–8, no two neighbourhoods alike. The boundary stays straight."""
    vertices, triangles = grid_mesh(field, extent, n)
    rng = np.random.default_rng(seed)
    x0, x1, y0, y1 = extent
    cell = np.array([(x1 - x0) / (n - 1), (y1 - y0) / (n - 1)])
    inner = ((vertices[:, 0] > x0) & (vertices[:, 0] < x1) & (vertices[:, 1] > y0) & (vertices[:, 1] < y1))
    moved = vertices[:, :2] + rng.uniform(-jitter, jitter, (len(vertices), 2)) * cell
    vertices[inner, :2] = moved[inner]
    vertices[:, 2] = field.height(vertices[:, 0], vertices[:, 1])
    quads = triangles.reshape(-1, 2, 3).copy()  # (v00, v10, v11), (v00, v11, v01)
    v00, v10, v11, v01 = (quads[:, r, c].copy() for r, c in ((0, 0), (0, 1), (0, 2), (1, 2)))

    def ccw(a, b, c):
        pa, pb, pc = vertices[a, :2], vertices[b, :2], vertices[c, :2]
        return (pb[:, 0] - pa[:, 0]) * (pc[:, 1] - pa[:, 1]) - (pc[:, 0] - pa[:, 0]) * (pb[:, 1] - pa[:, 1]) > 0

    flip = (rng.random(len(quads)) < flips) & ccw(v00, v10, v01) & ccw(v10, v11, v01)
    quads[flip, 0] = np.stack([v00, v10, v01], axis=1)[flip]
    quads[flip, 1] = np.stack([v10, v11, v01], axis=1)[flip]
    return vertices, quads.reshape(-1, 3)


def angle_degrees(a, b):
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=1), -1.0, 1.0)))


def grid_regions(n):
    """Masks (interior: ≥ 3 rings from the boundary; boundary: on it) of an n×n grid's vertices."""
    i, j = np.meshgrid(np.arange(n), np.arange(n))
    ring = np.minimum(np.minimum(i, n - 1 - i), np.minimum(j, n - 1 - j)).ravel()
    return ring >= 3, ring == 0


def measured_errors(make_mesh):
    """RMS interior and max boundary angle errors (degrees) per method and size, and h (m)."""
    rows = {name: {"interior": [], "boundary": []} for name in ("blender", "quadric", "cubic")}
    for n in SIZES:
        vertices, triangles = make_mesh(n)
        exact = FIELD.normal(vertices[:, 0], vertices[:, 1])
        interior, boundary = grid_regions(n)
        base = vertex_normals(vertices, triangles)
        for name, normals in (("blender", base), ("quadric", smooth_normals(vertices, triangles, base, degree=2)),
                              ("cubic", smooth_normals(vertices, triangles, base, degree=3))):
            error = angle_degrees(normals, exact)
            rows[name]["interior"].append(np.sqrt(np.mean(error[interior] ** 2)))
            rows[name]["boundary"].append(error[boundary].max())
    h = 4.0 / (np.array(SIZES) - 1)
    return rows, h


def order(errors, h):
    """Least-squares slope of log(error) against log(h)."""
    return float(np.polyfit(np.log(h), np.log(errors), 1)[0])


def test_orders_on_a_regular_grid():
    """Angle error against the analytic normals on 50²…400² grids over 4 m (h = 8.2 … 1.0 cm).

    Measured (RMS interior / max boundary, degrees, at 50², 400²): Blender 2.76 → 0.046 (order 2.0)
    / 10.2 → 1.23 (order 1.0); quadric 4.75 → 0.086 (order 1.9) / 10.0 → 0.096 (order 2.2);
    cubic 0.77 → 2.3e-4 (order 3.9) / 10.0 → 0.096 (order 2.2; boundary vertices use the
    quadric, corners a 3-ring). So on symmetric grids only the cubic beats Blender's order
    inside; the quadric beats it at the boundary.
    """
    rows, h = measured_errors(lambda n: grid_mesh(FIELD, EXTENT, n))
    blender, quadric, cubic = rows["blender"], rows["quadric"], rows["cubic"]
    assert order(blender["interior"], h) == pytest.approx(2.0, abs=0.2)
    assert order(cubic["interior"], h) > 3.5
    assert order(quadric["interior"], h) > 1.8
    assert order(blender["boundary"], h) < 1.2
    assert order(quadric["boundary"], h) > 1.8 and order(cubic["boundary"], h) > 1.8
    assert cubic["interior"][2] < 0.05 * blender["interior"][2]  # 200²: 3.6e-3° against 0.18°
    assert cubic["boundary"][-1] < 0.15 * blender["boundary"][-1]


def test_orders_on_an_irregular_triangulation():
    """The same on jittered grids (vertices moved by up to 0.2 cells, half the diagonals flipped).

    Measured (RMS interior, degrees, 50² → 400²): Blender 2.53 → 0.19 (order 1.2: its angle
    weighting is not consistent on irregular rings), quadric 4.3 → 0.075 (order 2.0), cubic
    0.84 → 1.5e-3 (order 3.0).
    """
    rows, h = measured_errors(lambda n: irregular_mesh(FIELD, EXTENT, n))
    blender, quadric, cubic = rows["blender"], rows["quadric"], rows["cubic"]
    assert order(blender["interior"], h) < 1.5
    assert order(quadric["interior"], h) > 1.8
    assert order(cubic["interior"], h) > 2.7
    assert cubic["interior"][2] < 0.1 * blender["interior"][2]  # 200²: 0.012° against 0.39°
    assert quadric["interior"][-1] < 0.5 * blender["interior"][-1]
    assert order(cubic["boundary"], h) > order(blender["boundary"], h) + 0.7


@pytest.mark.parametrize("degree", [2, 3])
def test_exact_on_planes_and_paraboloids(degree):
    """Fits through the vertex reproduce any plane and any quadratic height field exactly, on an
    irregular mesh, boundaries and corners included (to 1e-10: the ridge of 1e-12 on the scaled
    normal equations and rounding)."""
    vertices, triangles = irregular_mesh(WaveField.flat(), (-1.0, 1.0, -0.5, 1.5), 30, seed=3)
    x, y = vertices[:, 0], vertices[:, 1]
    for height, gx, gy in ((0.3 * x - 0.2 * y + 1.0, 0.3 + 0 * x, -0.2 + 0 * x),
                           (0.2 * x * x - 0.1 * x * y + 0.15 * y * y + 0.1 * x,
                            0.4 * x - 0.1 * y + 0.1, -0.1 * x + 0.3 * y)):
        vertices[:, 2] = height
        exact = np.stack([-gx, -gy, np.ones_like(x)], axis=1)
        exact /= np.linalg.norm(exact, axis=1, keepdims=True)
        normals = smooth_normals(vertices, triangles, degree=degree)
        assert np.abs(normals - exact).max() < 1e-10


def test_cubic_exact_on_cubic_height_fields():
    """Degree 3 reproduces a cubic height field at interior vertices (boundary ones use degree 2)."""
    n = 30
    vertices, triangles = irregular_mesh(WaveField.flat(), (-1.0, 1.0, -1.0, 1.0), n, seed=4)
    x, y = vertices[:, 0], vertices[:, 1]
    vertices[:, 2] = 0.05 * x**3 - 0.03 * x * y * y + 0.02 * y**3 + 0.1 * x * x
    exact = np.stack([-(0.15 * x * x - 0.03 * y * y + 0.2 * x), -(-0.06 * x * y + 0.06 * y * y),
                      np.ones_like(x)], axis=1)
    exact /= np.linalg.norm(exact, axis=1, keepdims=True)
    interior, boundary = grid_regions(n)
    normals = smooth_normals(vertices, triangles, degree=3)
    assert np.abs(normals - exact)[~boundary].max() < 1e-10
    blender = vertex_normals(vertices, triangles)
    assert angle_degrees(blender, exact)[interior].max() > 0.05  # the reference is not trivial


def cube_sphere(n, radius=1.0):
    """A sphere from the six n×n grids of a cube, projected out; the cube's edges hold duplicate
    vertices (each face has its own), as an imported mesh with split edges would."""
    s = np.linspace(-1.0, 1.0, n)
    a, b = np.meshgrid(s, s)
    a, b = a.ravel(), b.ravel()
    one = np.ones_like(a)
    faces = [(one, a, b), (-one, a, b), (a, one, b), (a, -one, b), (a, b, one), (a, b, -one)]
    vertices, triangles = [], []
    _, grid = grid_mesh(WaveField.flat(), (0, 1, 0, 1), n)
    for k, (x, y, z) in enumerate(faces):
        p = np.stack([x, y, z], axis=1)
        p = radius * p / np.linalg.norm(p, axis=1, keepdims=True)
        outward = np.dot(np.cross(p[grid[0, 1]] - p[grid[0, 0]], p[grid[0, 2]] - p[grid[0, 0]]), p[grid[0, 0]]) > 0
        vertices.append(p)
        triangles.append((grid if outward else grid[:, ::-1]) + k * n * n)
    # Rounded so that the copies of a seam vertex are bit-identical (as Blender's split copies are).
    return np.round(np.concatenate(vertices), 12), np.concatenate(triangles)


def test_sphere_with_split_seams():
    """On a closed cube-sphere (all orientations: the tangent-frame fit below 30° elevation, the
    height-field fit above) with duplicate vertices along the cube's edges, the fitted normals
    approach position/radius faster than Blender's, and copies of a seam vertex agree (they are
    welded for the fit), while Blender's copies see one side each.

    Measured (max angle error, degrees, 17² faces → 33² → 65²): Blender 3.5 → 1.7 → 0.85
    (order 1: its seam copies are one-sided), quadric 1.35 → 0.34 → 0.092, cubic 0.114 → 0.0125
    → 0.0017 (order 3).
    """
    errors = {}
    for n in (17, 33):
        vertices, triangles = cube_sphere(n)
        exact = vertices / np.linalg.norm(vertices, axis=1, keepdims=True)
        blender = vertex_normals(vertices, triangles)
        cubic = estimate_normals(vertices, triangles, "cubic")
        errors[n] = angle_degrees(blender, exact).max(), angle_degrees(cubic, exact).max()
        assert np.all(np.isfinite(cubic))
        _, first, inverse = np.unique(vertices, axis=0, return_index=True, return_inverse=True)
        assert np.abs(cubic - cubic[first[inverse.ravel()]]).max() < 1e-12  # copies agree
    assert errors[33][1] < 0.02 * errors[33][0]
    assert errors[17][1] / errors[33][1] > 6.0  # order ≥ 2.6 (h halves)
    assert errors[17][0] / errors[33][0] < 2.5  # Blender: order ≈ 1


def test_fold_and_degenerate_input_fall_back_without_nan():
    """A roof folded at 140° (the rings across its ridge fold: normals 70° from the ridge's) keeps
    the base normals along the ridge and fits exactly (or keeps the exact face normal) elsewhere;
    an isolated vertex, a zero-area triangle, a triangle with a repeated index, a vertex at
    infinity and a NaN vertex give unit, finite normals, with no floating-point warnings."""
    n = 21
    vertices, triangles = grid_mesh(WaveField.flat(), (-1.0, 1.0, -1.0, 1.0), n)
    slope = np.tan(np.radians(70.0))
    vertices[:, 2] = slope * (1.0 - np.abs(vertices[:, 0]))  # faces at ±70°
    base = vertex_normals(vertices, triangles)
    normals = smooth_normals(vertices, triangles, base)
    ridge = np.abs(vertices[:, 0]) < 1e-9
    assert np.array_equal(normals[ridge], base[ridge])
    side = np.sign(vertices[:, 0])
    plane = np.stack([side * slope, 0 * side, np.ones(len(side))], axis=1) / np.hypot(slope, 1.0)
    assert np.abs(normals[~ridge] - plane[~ridge]).max() < 1e-10

    vertices, triangles = grid_mesh(FIELD, (-0.5, 0.5, -0.5, 0.5), 12)
    count = len(vertices)
    extra = np.array([[5.0, 5.0, 1.0],  # isolated
                      [0.6, 0.0, 1.0], [0.7, 0.0, 1.0], [0.8, 0.0, 1.0],  # collinear: zero area
                      [np.nan, 0.0, 1.0], [np.inf, 0.0, 1.0]])
    vertices = np.concatenate([vertices, extra, vertices[:5]])  # and five duplicates
    triangles = np.concatenate([triangles, [[count + 1, count + 2, count + 3], [count + 1, count + 1, 11],
                                            [count + 4, count + 5, 11]],
                                triangles[:4] + 0 * triangles[:4]])
    base = vertex_normals(np.where(np.isfinite(vertices), vertices, 0.0), triangles)
    for degree in (2, 3):
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # no overflow or invalid-value warnings either
            normals = smooth_normals(vertices, triangles, base, degree=degree)
        assert np.all(np.isfinite(normals))
        assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)
        assert np.array_equal(normals[count], base[count])  # isolated: unused, kept
        assert np.array_equal(normals[count + 4:count + 6], base[count + 4:count + 6])  # not finite: kept


def test_singular_fits_fall_back():
    """A strip two vertices wide: every ring lies on two parallel lines, where y² = h·y, so the
    normal equations are singular (their condition number is rejected) and every vertex keeps its
    base normal, bit for bit; one row wider (three lines) the quadric is determined again."""
    for rows, expect_base in ((2, True), (3, False)):
        vertices, triangles = grid_mesh(FIELD, (0.0, 1.0, 0.0, 0.02 * (rows - 1)), 2)
        xs = np.linspace(0.0, 1.0, 51)
        ys = np.linspace(0.0, 0.02 * (rows - 1), rows)
        gx, gy = np.meshgrid(xs, ys)
        vertices = np.stack([gx, gy, FIELD.height(gx, gy)], axis=-1).reshape(-1, 3)
        i, j = np.meshgrid(np.arange(50), np.arange(rows - 1))
        v00 = (j * 51 + i).ravel()
        triangles = np.concatenate([np.stack([v00, v00 + 1, v00 + 52], 1), np.stack([v00, v00 + 52, v00 + 51], 1)])
        base = vertex_normals(vertices, triangles)
        normals = smooth_normals(vertices, triangles, base, degree=2)
        assert np.array_equal(normals, base) == expect_base


def test_rings_are_the_graph_neighbourhoods():
    """The 2-ring of a regular grid's inner vertex is the 18 vertices within graph distance 2
    (6 at distance 1); rings hold no repeats and never the vertex itself."""
    n = 7
    vertices, triangles = grid_mesh(WaveField.flat(), (0, 1, 0, 1), n)
    centre = 3 * n + 3
    for rings, size in ((1, 6), (2, 18)):
        indptr, neighbours = vertex_rings(triangles, len(vertices), rings)
        ring = neighbours[indptr[centre]:indptr[centre + 1]]
        assert len(ring) == size and len(np.unique(ring)) == size and centre not in ring
        assert np.all(np.diff(neighbours[indptr[0]:indptr[1]]) > 0)
    # grid offsets reachable in two steps over the edges (1, 0), (0, 1), (1, 1) and their negatives
    steps = {(1, 0), (0, 1), (1, 1), (-1, 0), (0, -1), (-1, -1)}
    two = {(a[0] + b[0], a[1] + b[1]) for a in steps for b in steps} | steps
    two.discard((0, 0))
    expected = sorted((3 + dj) * n + 3 + di for di, dj in two)
    assert ring.tolist() == expected


def test_vertex_normals_from_corners():
    """Corners that agree give their normal bit for bit; split corners (a flat-shaded cube's corner,
    three faces) give the normalised mean; vertices without corners give +z."""
    vertices, triangles = grid_mesh(FIELD, (-0.5, 0.5, -0.5, 0.5), 9)
    smooth = vertex_normals(vertices, triangles)
    assert np.array_equal(vertex_normals_from_corners(triangles, smooth[triangles], len(vertices)), smooth)
    corner_normals = np.array([[[1.0, 0, 0]] * 3, [[0, 1.0, 0]] * 3, [[0, 0, 1.0]] * 3])
    result = vertex_normals_from_corners(np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1]]), corner_normals, 5)
    assert np.allclose(result[0], np.ones(3) / np.sqrt(3.0))
    assert np.array_equal(result[4], [0.0, 0.0, 1.0])
    assert len(vertex_normals_from_corners(np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1]]), corner_normals)) == 4


def test_method_switch():
    """``blender`` is the base normals (or the ones given); ``cubic`` is closer to the exact ones
    than Blender's even on a coarse mesh (h = 2.6 cm, 17 per wavelength), ``quadric`` differs
    from both; an unknown name is refused."""
    vertices, triangles = irregular_mesh(FIELD, (-0.5, 0.5, -0.5, 0.5), 40)
    base = vertex_normals(vertices, triangles)
    assert METHODS == ("blender", "quadric", "cubic")
    assert np.array_equal(estimate_normals(vertices, triangles, "blender"), base)
    assert np.array_equal(estimate_normals(vertices, triangles, "blender", base[::-1]), base[::-1])
    exact = FIELD.normal(vertices[:, 0], vertices[:, 1])
    cubic = estimate_normals(vertices, triangles, "cubic")
    quadric = estimate_normals(vertices, triangles, "quadric")
    assert angle_degrees(cubic, exact).mean() < 0.5 * angle_degrees(base, exact).mean()
    assert np.abs(quadric - base).max() > 1e-3 and np.abs(quadric - cubic).max() > 1e-3
    with pytest.raises(ValueError):
        estimate_normals(vertices, triangles, "loop")


def test_topology_cache_reuses_and_is_invalidated():
    """``TopologyCache`` (the rings and the factorised fits of one water topology, used by every
    frame build): an animated height field (z changes, xy and triangles stay) hits the cache and
    gives bit for bit the uncached normals; a changed triangle array (one diagonal flipped, the
    same count), a reordered one, a welded vertex (a new duplicate) or moved xy each give the
    uncached result of the new mesh, never the stale one. Steep rings (a sphere: fitted in
    their own tangent frames each frame) too. The fits themselves differ from a direct solve of
    each system only by rounding: cubic and quadric are exact on cubic and quadratic fields
    (``test_cubic_exact_on_cubic_height_fields``, ``test_exact_on_planes_and_paraboloids``)."""
    from addon.core.water.normals import TopologyCache

    vertices, triangles = irregular_mesh(FIELD, (-0.5, 0.5, -0.5, 0.5), 30)
    cache = TopologyCache()

    def both(v, t, degree=3):
        base = vertex_normals(v, t)
        return smooth_normals(v, t, base, degree=degree, cache=cache), smooth_normals(v, t, base, degree=degree)

    for degree in (3, 2):
        cached, plain = both(vertices, triangles, degree)
        np.testing.assert_array_equal(cached, plain)
    misses = cache.misses
    for k in range(3):  # frames of an animation: only z moves
        moved = vertices.copy()
        moved[:, 2] = FIELD.height(moved[:, 0] + 0.05 * k, moved[:, 1])
        cached, plain = both(moved, triangles)
        np.testing.assert_array_equal(cached, plain)
    assert cache.misses == misses and cache.hits >= 3
    flipped = triangles.copy()
    q = flipped.reshape(-1, 2, 3)[5]
    a, b, c, d = q[0, 0], q[0, 1], q[0, 2], q[1, 2]  # (a, b, c), (a, c, d) → (a, b, d), (b, c, d)
    flipped.reshape(-1, 2, 3)[5] = [[a, b, d], [b, c, d]]
    changed = [flipped, triangles[::-1].copy()]
    for t in changed:
        cached, plain = both(vertices, t)
        np.testing.assert_array_equal(cached, plain)
    assert cache.misses == misses + 2
    stale = smooth_normals(vertices, triangles, vertex_normals(vertices, triangles), cache=cache)
    assert not np.array_equal(stale, both(vertices, flipped)[1])  # the flip changes some normals
    shifted = vertices.copy()
    shifted[:, :2] *= 1.01  # xy moved: the stencils are refitted (the rings reused)
    shifted[:, 2] = FIELD.height(shifted[:, 0], shifted[:, 1])
    cached, plain = both(shifted, triangles)
    np.testing.assert_array_equal(cached, plain)
    welded = np.vstack([vertices, vertices[triangles[7, 0]]])  # a duplicate vertex takes one corner
    t = triangles.copy()
    t[7, 0] = len(vertices)
    cached, plain = both(welded, t)
    np.testing.assert_array_equal(cached, plain)
    sphere, quads = cube_sphere(17)  # seams welded; rings below 30° elevation fitted in tilted frames
    for radius in (1.0, 1.02):
        cached, plain = both(sphere * radius, quads)
        np.testing.assert_array_equal(cached, plain)


def test_topology_cache_over_its_memory_budget_fits_per_frame(monkeypatch):
    """A water whose stencils would exceed ``STENCIL_CACHE_BYTES`` keeps only its rings cached and
    fits per frame (bounded chunks): the same normals, bit for bit."""
    from addon.core.water import normals as module

    vertices, triangles = irregular_mesh(FIELD, (-0.5, 0.5, -0.5, 0.5), 20)
    base = vertex_normals(vertices, triangles)
    monkeypatch.setattr(module, "STENCIL_CACHE_BYTES", 1)
    cache = module.TopologyCache()
    for _ in range(2):
        np.testing.assert_array_equal(smooth_normals(vertices, triangles, base, cache=cache),
                                      smooth_normals(vertices, triangles, base))
    assert cache.entries[0].stencils.made is None and cache.hits == 1

"""Exact texel coverage of polygons (addon/core/receivers/polygon_coverage.py) against an independent
reference: each polygon clipped against each texel square one by one (plain Python), and
hand-computed areas."""

import numpy as np
import pytest

from addon.core.receivers.polygon_coverage import CoverageAccumulator, clip_polygons, polygon_areas


def _clip_scalar(poly, inside, cross):
    """Sutherland–Hodgman on a list of (x, y) for one half-plane (scalar reference)."""
    out = []
    for k, s in enumerate(poly):
        e = poly[(k + 1) % len(poly)]
        if inside(s):
            out.append(s)
        if inside(s) != inside(e):
            out.append(cross(s, e))
    return out


def _area_scalar(poly):
    return 0.5 * sum(a[0] * b[1] - b[0] * a[1] for a, b in zip(poly, poly[1:] + poly[:1])) if poly else 0.0


def reference_coverage(poly, width, height):
    """|convex poly ∩ texel| for every texel (H, W), by clipping the polygon to each square."""
    out = np.zeros((height, width))
    for j in range(height):
        for i in range(width):
            p = [tuple(v) for v in poly]
            for axis, bound, keep_above in ((0, i, True), (0, i + 1, False), (1, j, True), (1, j + 1, False)):
                def inside(v, axis=axis, bound=bound, keep_above=keep_above):
                    return v[axis] >= bound if keep_above else v[axis] <= bound

                def cross(s, e, axis=axis, bound=bound):
                    t = (bound - s[axis]) / (e[axis] - s[axis])
                    return (s[0] + t * (e[0] - s[0]), s[1] + t * (e[1] - s[1]))
                p = _clip_scalar(p, inside, cross)
            out[j, i] = _area_scalar(p)
    return out


def _random_convex(rng, centre, radius, corners):
    angles = np.sort(rng.uniform(0.0, 2.0 * np.pi, corners))
    return centre + radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)


def coverage(polygons, weights, width, height):
    acc = CoverageAccumulator(width, height)
    acc.add(np.asarray(polygons, float), np.asarray(weights, float))
    return acc.result().reshape(height, width)


def test_random_convex_polygons_match_per_texel_clipping():
    """Convex polygons of 3–7 corners, some reaching past every side of a 9×6 grid: each texel's
    coverage equals the polygon clipped to that square, to 1e-12 texel²."""
    rng = np.random.default_rng(4)
    width, height = 9, 6
    for trial in range(12):
        corners = 3 + trial % 5
        poly = _random_convex(rng, rng.uniform([-1.0, -1.0], [width + 1.0, height + 1.0]),
                              rng.uniform(0.05, 4.0), corners)
        got = coverage(poly[None], [1.0], width, height)
        np.testing.assert_allclose(got, reference_coverage(poly, width, height), atol=1e-12)


def test_orientation_and_weights_are_linear():
    """A clockwise polygon with weight −w equals the counter-clockwise one with +w; the
    weighted sum of polygons in one buffer equals the sum of their separate coverages."""
    rng = np.random.default_rng(5)
    polys = np.stack([_random_convex(rng, rng.uniform(2.0, 6.0, 2), rng.uniform(0.2, 1.9), 5) for _ in range(20)])
    weights = rng.uniform(0.1, 3.0, 20)
    together = coverage(polys, weights, 8, 8)
    apart = sum(w * reference_coverage(p, 8, 8) for p, w in zip(polys, weights))
    np.testing.assert_allclose(together, apart, atol=1e-11)
    np.testing.assert_allclose(coverage(polys[:, ::-1], -weights, 8, 8), together, atol=1e-11)
    assert together.sum() == pytest.approx(float(np.sum(weights * polygon_areas(polys))), rel=1e-12)


def test_non_convex_polygon_and_grid_aligned_edges():
    """An L-shaped hexagon with edges on texel lines: its coverage is that of its two
    rectangles (texels fully in: 1, half in: 0.5), repeated corners change nothing."""
    ell = np.array([[1.0, 1.0], [4.0, 1.0], [4.0, 2.5], [2.0, 2.5], [2.0, 4.0], [1.0, 4.0], [1.0, 4.0]])
    got = coverage(ell[None], [1.0], 5, 5)
    expected = np.zeros((5, 5))
    expected[1, 1:4] = 1.0
    expected[2, 1:4] = [1.0, 0.5, 0.5]
    expected[3, 1] = 1.0
    np.testing.assert_allclose(got, expected, atol=1e-14)


def test_tiny_polygon_in_one_texel_and_points():
    """A triangle of area 1e-10 texel² puts weight × area in its texel only; points add
    their weight to the texel holding them and nothing outside the grid."""
    tri = np.array([[[3.2, 1.7], [3.2 + 1e-5, 1.7], [3.2, 1.7 + 2e-5]]])
    got = coverage(tri, [1e10], 6, 4)
    assert got[1, 3] == pytest.approx(1.0, rel=1e-9)
    assert np.abs(got).sum() == pytest.approx(1.0, rel=1e-9)
    acc = CoverageAccumulator(6, 4)
    points = np.array([[0.0, 0.0], [5.999, 3.5], [6.0, 1.0], [-0.1, 2.0], [2.5, 4.0]])
    acc.add_points(points, np.array([1, 2, 3, 4, 5.0]))
    grid = acc.result().reshape(4, 6)
    assert grid[0, 0] == 1.0 and grid[3, 5] == 2.0 and grid.sum() == 3.0


def test_clip_polygons_half_planes():
    """A unit square clipped by x + y ≤ 1.5 keeps area 1 − 0.125; by x ≥ 2 nothing; by x ≥ 0
    (corners exactly on the line) all of it."""
    square = np.array([[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]])
    for values, area in ((1.5 - square[..., 0] - square[..., 1], 0.875), (square[..., 0] - 2.0, 0.0),
                         (square[..., 0], 1.0)):
        clipped = clip_polygons(square, values)
        assert polygon_areas(clipped)[0] == pytest.approx(area, abs=1e-15)
        assert np.all(np.isfinite(clipped))


def reference_linear(poly, w0, gx, gy, width, height):
    """∫ (w0 + gx·X + gy·Y) over poly ∩ texel for every texel (H, W): each texel's clipped
    polygon (scalar clipping, as ``reference_coverage``) cut into fan triangles, whose
    centroid rule is exact for a linear integrand."""
    out = np.zeros((height, width))
    for j in range(height):
        for i in range(width):
            p = [tuple(v) for v in poly]
            for axis, bound, keep_above in ((0, i, True), (0, i + 1, False), (1, j, True), (1, j + 1, False)):
                def inside(v, axis=axis, bound=bound, keep_above=keep_above):
                    return v[axis] >= bound if keep_above else v[axis] <= bound

                def cross(s, e, axis=axis, bound=bound):
                    t = (bound - s[axis]) / (e[axis] - s[axis])
                    return (s[0] + t * (e[0] - s[0]), s[1] + t * (e[1] - s[1]))
                p = _clip_scalar(p, inside, cross)
            total = 0.0
            for k in range(1, len(p) - 1):
                tri = [p[0], p[k], p[k + 1]]
                cx, cy = sum(v[0] for v in tri) / 3.0, sum(v[1] for v in tri) / 3.0
                total += _area_scalar(tri) * (w0 + gx * cx + gy * cy)
            out[j, i] = total
    return out


def test_linear_density_is_exact_in_every_texel():
    """``LinearCoverageAccumulator.add_linear``: convex polygons of 3–6 corners, either
    orientation, some reaching past the grid, with densities and linear weights w0 + gx·X + gy·Y:
    each texel gets the exact integral (1e-10 of the scale) of the scalar clipped reference; a
    uniform weight agrees with ``add``; ``add`` and ``add_linear`` sum in one buffer."""
    from addon.core.receivers.polygon_coverage import LinearCoverageAccumulator

    rng = np.random.default_rng(4)
    width, height = 9, 7
    polys, coefficients = [], []
    for _ in range(40):
        corners = int(rng.integers(3, 7))
        p = _random_convex(rng, rng.uniform([-1.5, -1.5], [width + 1.5, height + 1.5]), rng.uniform(0.2, 3.5), corners)
        if rng.random() < 0.5:
            p = p[::-1]
        p = np.concatenate([p, np.repeat(p[-1:], 6 - corners, axis=0)])
        polys.append(p)
        coefficients.append((rng.uniform(0.5, 2.0), rng.uniform(-1, 1), rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3)))
    polys = np.array(polys)
    density, w0, gx, gy = np.array(coefficients).T
    acc = LinearCoverageAccumulator(width, height)
    acc.add_linear(polys, density, w0, gx, gy)
    expected = sum(d * reference_linear(p, a, b, c, width, height) for p, d, a, b, c in zip(polys, density, w0, gx, gy))
    scale = np.abs(expected).max()
    np.testing.assert_allclose(acc.result().reshape(height, width), expected, atol=1e-10 * scale)
    uniform = LinearCoverageAccumulator(width, height)
    uniform.add_linear(polys, density, np.ones(len(polys)), 0.0, 0.0)
    plain = CoverageAccumulator(width, height)
    plain.add(polys, density)
    np.testing.assert_allclose(uniform.result(), plain.result(), atol=1e-12 * np.abs(plain.result()).max())
    both = LinearCoverageAccumulator(width, height)
    both.add(polys, density)
    both.add_linear(polys, density, w0, gx, gy)
    np.testing.assert_allclose(both.result(), plain.result() + acc.result(), atol=1e-10 * scale)


def test_long_edges_and_wide_rows_match_per_texel_clipping():
    """Polygons spanning more rows and columns than the dense path takes (``DENSE``), thin slivers
    along a row and a column, and ones reaching past every side of a 24×20 grid, in several
    chunks of ``EDGE_CHUNK``: each texel equals the scalar clipped reference to 1e-11 texel²."""
    from addon.core.receivers import polygon_coverage

    rng = np.random.default_rng(9)
    width, height = 24, 20
    polys = [_random_convex(rng, rng.uniform([-3.0, -3.0], [width + 3.0, height + 3.0]), rng.uniform(4.0, 14.0), 5)
             for _ in range(6)]
    polys += [np.array([[0.5, 3.2], [23.7, 3.25], [0.6, 3.4], [0.5, 3.3], [0.5, 3.3]]),  # a sliver along a row
              np.array([[7.2, -1.0], [7.3, 21.0], [7.25, 21.0], [7.2, 5.0], [7.2, 5.0]])]  # along a column
    polys = np.stack(polys)
    weights = rng.uniform(0.5, 2.0, len(polys))
    expected = sum(w * reference_coverage(p, width, height) for p, w in zip(polys, weights))
    chunk = polygon_coverage.EDGE_CHUNK
    try:
        polygon_coverage.EDGE_CHUNK = 10  # two polygons a pass
        got = coverage(polys, weights, width, height)
    finally:
        polygon_coverage.EDGE_CHUNK = chunk
    np.testing.assert_allclose(got, expected, atol=1e-11)
    np.testing.assert_allclose(coverage(polys, weights, width, height), expected, atol=1e-11)


def test_shared_edges_of_a_mesh_are_added_once_and_exactly():
    """``add_mesh``: a 12×10 jittered grid of triangles (folded ones included, weights of either
    sign) whose corners are named by vertex ids equals the per-texel clipped reference of every
    triangle to 1e-10 of the scale; a corner moved in one triangle only (same ids, other point)
    is added apart, not merged; fewer edges reach the rows than ``add`` sends."""
    from addon.core.receivers.polygon_coverage import CoverageAccumulator

    rng = np.random.default_rng(11)
    nx, ny, width, height = 12, 10, 16, 13
    gx, gy = np.meshgrid(np.linspace(-0.5, width + 0.5, nx + 1), np.linspace(0.3, height - 0.3, ny + 1))
    points = np.stack([gx, gy], axis=-1).reshape(-1, 2) + rng.uniform(-0.45, 0.45, ((nx + 1) * (ny + 1), 2))
    ids = []
    for j in range(ny):
        for i in range(nx):
            a, b, c, d = j * (nx + 1) + i, j * (nx + 1) + i + 1, (j + 1) * (nx + 1) + i, (j + 1) * (nx + 1) + i + 1
            ids += [[a, b, d], [a, d, c]]
    ids = np.array(ids)
    polys = points[ids].copy()
    polys[5, 1] += [0.3, 0.2]  # the same ids, another point: its edges are not its neighbours'
    weights = rng.uniform(-1.0, 3.0, len(ids))
    expected = sum(w * reference_coverage(p, width, height) for p, w in zip(polys, weights))
    sent = []

    class Counting(CoverageAccumulator):
        def _add_edges(self, start, end, w):
            sent.append(len(start))
            super()._add_edges(start, end, w)

    mesh = Counting(width, height)
    mesh.add_mesh(polys, weights, ids)
    merged = sum(sent)
    sent.clear()
    plain = Counting(width, height)
    plain.add(polys, weights)
    scale = np.abs(expected).max()
    np.testing.assert_allclose(mesh.result().reshape(height, width), expected, atol=1e-10 * scale)
    np.testing.assert_allclose(plain.result().reshape(height, width), expected, atol=1e-10 * scale)
    assert merged < 0.7 * sum(sent)

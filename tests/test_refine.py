"""Beam refinement over PN triangles (addon/core/water/refine.py): mesh properties, and floor irradiance
against the independent photon tracer (tests/reference), which uses the analytic surfaces.

Beam irradiance on the floor is taken as each bin's flux over its area, exactly
(``exact_floor_irradiance``): on a horizontal plane a beam's footprint is the triangle q₀q₁q₂(z)
with uniform density Φ/|a(z)| (PHYSICS.md), clipped to each bin, finite through foci. Point
sampling (``helpers.plane_bin_average``) converges to the same numbers, but slowly where beams
focus (``test_exact_floor_is_the_limit_of_point_sampling``), so it would be the error floor here.
"""

import numpy as np
import pytest
from test_normals import irregular_mesh

from addon.core.light.beams import build_beams, canonical_vertex_ids
from addon.core.mesh import triangle_area_vectors, vertex_normals
from addon.core.ranges import chunks_by_weight, expand_boxes
from addon.core.water import refine as refine_module
from addon.core.water.normals import smooth_normals
from addon.core.water.refine import (
    convergence_ratio,
    converging_triangles,
    pn_points,
    refine_for_receivers,
    refine_mesh,
    refinement_selection,
)
from helpers import IOR, plane_bin_average, rel_l1, sun, sun_to_light
from reference.height_fields import WaveField, grid_mesh
from reference.photon_tracer import Plane, trace

TO_LIGHT = sun_to_light(20.0)
TAN_REFRACTED = np.tan(np.arcsin(np.sin(np.radians(20.0)) / IOR))  # horizontal drift per metre of depth


def bench_waves(scale=1.0):
    """The benchmark's water (bench/normals_refine.py), amplitudes × ``scale``, mean height 1 m."""
    return WaveField([0.03 * scale, 0.02 * scale], [2 * np.pi / 0.7, 2 * np.pi * 0.6 / 0.45],
                     [0.0, 2 * np.pi * 0.8 / 0.45], [0.0, 0.0], z0=1.0)


def _clip(poly, axis, bound, keep_below):
    """Clip convex polygons (n, M, 2), padded by repeating their last vertex, to x[axis] ≤ bound
    (keep_below) or ≥ bound (Sutherland–Hodgman, one half-plane): (n, M + 1, 2)."""
    ahead = np.roll(poly, -1, axis=1)
    s = poly[..., axis] - bound[:, None]
    t = ahead[..., axis] - bound[:, None]
    if not keep_below:
        s, t = -s, -t
    inside = s <= 0.0
    cross = inside != (t <= 0.0)
    f = np.where(cross, s / np.where(cross, s - t, 1.0), 0.0)
    hit = poly + f[..., None] * (ahead - poly)
    hit[..., axis] = np.where(cross, bound[:, None], hit[..., axis])
    slots = np.stack([poly, hit], axis=2).reshape(len(poly), -1, 2)
    valid = np.stack([inside, cross], axis=2).reshape(len(poly), -1)
    slots = np.take_along_axis(slots, np.argsort(~valid, axis=1, kind="stable")[..., None], axis=1)
    count = valid.sum(axis=1)
    last = np.minimum(np.arange(poly.shape[1] + 1)[None, :], np.maximum(count - 1, 0)[:, None])
    out = np.take_along_axis(slots, last[..., None], axis=1)
    out[count == 0] = 0.0
    return out


def exact_floor_irradiance(beams, plane, pair_budget=1 << 20):
    """Mean beam irradiance (nv, nu), W/m², over each bin of a horizontal reference ``Plane``: each
    beam puts Φ·|footprint ∩ bin| / |footprint| into it, the footprint being its cross-section
    triangle at the plane's height (uniform density Φ/|a|, PHYSICS.md), clipped to the bin exactly."""
    q = beams.cross_section(plane.origin[2])  # (M, 3, 2)
    size = np.array([plane.u_size / plane.nu, plane.v_size / plane.nv])
    uv = (q - plane.origin[:2]) / size  # in bins
    e1, e2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    full = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    density = np.divide(beams.power, full, out=np.zeros_like(full), where=full > 0)  # flux per bin area
    lo = np.floor(uv.min(axis=1)).astype(np.int64).clip(0, [plane.nu, plane.nv])
    hi = np.floor(uv.max(axis=1)).astype(np.int64).clip(-1, [plane.nu - 1, plane.nv - 1])
    count = np.prod(np.maximum(hi - lo + 1, 0), axis=1)
    flux = np.zeros(plane.nu * plane.nv)
    for a, b in chunks_by_weight(count, pair_budget):
        owner, iu, iv = expand_boxes(lo[a:b, 0], lo[a:b, 1], hi[a:b, 0], hi[a:b, 1])
        beam = owner + a
        poly = uv[beam]
        for axis, cell in ((0, iu), (1, iv)):
            poly = _clip(_clip(poly, axis, cell.astype(float), False), axis, cell + 1.0, True)
        x, y = poly[..., 0], poly[..., 1]
        area = 0.5 * np.abs(np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1))
        flux += np.bincount(iv * plane.nu + iu, weights=area * density[beam], minlength=len(flux))
    return flux.reshape(plane.nv, plane.nu) / plane.bin_area * beams.colour[0]


def floor_under(depth, half=0.7, bins=32):
    """A floor ``depth`` below the mean surface (z = 1 m), centred under the water's centre along the
    refracted sunlight, 2·half wide: inside the lit footprint of a 2 m water patch."""
    shift = -TAN_REFRACTED * depth
    return Plane.horizontal(1.0 - depth, shift - half, shift + half, -half, half, bins, bins)


def refined_beams(vertices, triangles, normals, k, select=None):
    return build_beams(*refine_mesh(vertices, triangles, normals, k, select)[:3], sun(TO_LIGHT), IOR)


def edge_uses(triangles, count):
    """How many triangles use each undirected edge, and each directed edge (arrays of counts)."""
    e = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    undirected = np.unique(np.sort(e, axis=1) @ [count, 1], return_counts=True)[1]
    directed = np.unique(e @ [count, 1], return_counts=True)[1]
    return undirected, directed


@pytest.mark.parametrize("k", [2, 3, 4])
def test_refined_mesh_is_watertight(k):
    """Every sub-edge is used by one or two sub-triangles, never twice in one direction (so shared
    sub-edges have identical endpoint indices and consistent winding); the open sub-edges are the
    k pieces of each coarse boundary edge; counts are V + (k−1)E + T(k−1)(k−2)/2 vertices and k²T
    triangles; the original vertices keep their indices; sub-triangles face up like their parents;
    canonical_vertex_ids finds no duplicates (each point is created once)."""
    vertices, triangles = irregular_mesh(bench_waves(), (-0.5, 0.5, -0.5, 0.5), 15, seed=1)
    normals = smooth_normals(vertices, triangles)
    out_v, out_t, out_n, parent = refine_mesh(vertices, triangles, normals, k)
    coarse_undirected, _ = edge_uses(triangles, len(vertices))
    undirected, directed = edge_uses(out_t, len(out_v))
    assert set(np.unique(undirected)) == {1, 2} and directed.max() == 1
    assert np.sum(undirected == 1) == k * np.sum(coarse_undirected == 1)
    edges = len(coarse_undirected)
    assert len(out_v) == len(vertices) + (k - 1) * edges + len(triangles) * (k - 1) * (k - 2) // 2
    assert len(out_t) == k * k * len(triangles) and np.array_equal(np.bincount(parent), np.full(len(triangles), k * k))
    assert np.array_equal(out_v[:len(vertices)], vertices) and np.array_equal(out_n[:len(vertices)], normals)
    assert triangle_area_vectors(out_v, out_t)[:, 2].min() > 0.0
    assert np.array_equal(canonical_vertex_ids(out_v, out_n), np.arange(len(out_v)))
    assert np.allclose(np.linalg.norm(out_n, axis=1), 1.0)


def test_points_lie_on_each_triangles_patch():
    """Every refined vertex, shared edge points included, is the PN patch point of its parent
    triangle at that lattice position (to 1e-15 m): both triangles beside an edge give the same
    curve there, so edge points are created once and both use them."""
    vertices, triangles = irregular_mesh(bench_waves(), (-0.5, 0.5, -0.5, 0.5), 10, seed=2)
    normals = smooth_normals(vertices, triangles)
    k = 3
    out_v, out_t, out_n, _ = refine_mesh(vertices, triangles, normals, k)
    c1, c2 = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
    keep = (c1 + c2 <= k).ravel()
    bary = np.stack([k - c1 - c2, c1, c2], axis=-1).reshape(-1, 3)[keep] / k
    patch_p, patch_n = pn_points(vertices, triangles, normals, bary)  # (T, 10, 3)
    corners = out_t.reshape(len(triangles), k * k, 3)
    used = out_v[corners.reshape(len(triangles), -1)]  # each parent's refined vertices
    gap = np.linalg.norm(used[:, :, None, :] - patch_p[:, None, :, :], axis=3).min(axis=2)
    assert gap.max() < 1e-15
    normal_of = out_n[corners.reshape(len(triangles), -1)]
    nearest = np.linalg.norm(used[:, :, None, :] - patch_p[:, None, :, :], axis=3).argmin(axis=2)
    assert np.abs(normal_of - np.take_along_axis(patch_n, nearest[..., None], axis=1)).max() < 1e-14


def test_pn_surface_approaches_the_height_field(monkeypatch):
    """With exact vertex normals the refined points' heights approach the analytic surface much
    faster than the flat triangles', and their normals its normals better than linear
    interpolation of the same vertex normals at the same points (the refracted directions follow
    the normals; ``MID_BLEND = 0`` makes the normal field linear).

    Measured (RMS over the new points of a 3-split, bench waves, irregular 50² → 100² over 2 m):
    height error 1.2e-5 → 9.9e-7 m (order 3.6) against 6.7e-4 → 1.6e-4 m (order 2) at the flat
    triangles' centroids; normal error 0.140° → 0.034° (order 2) against 0.43° → 0.105°
    interpolated linearly (PN's own mid-edge normal, ``MID_BLEND = 1``: 0.20° → 0.050°).
    """
    field = bench_waves()
    rows = []
    for n in (50, 100):
        vertices, triangles = irregular_mesh(field, (-1.0, 1.0, -1.0, 1.0), n, seed=5)
        exact_n = field.normal(vertices[:, 0], vertices[:, 1])
        errors = []
        for blend in (refine_module.MID_BLEND, 0.0):
            monkeypatch.setattr(refine_module, "MID_BLEND", blend)
            out_v, _, out_n, _ = refine_mesh(vertices, triangles, exact_n, 3)
            new = np.arange(len(vertices), len(out_v))
            truth = field.normal(out_v[new, 0], out_v[new, 1])
            errors.append(np.degrees(np.sqrt(np.mean(np.arccos(np.clip(np.sum(out_n[new] * truth, 1), -1, 1)) ** 2))))
        monkeypatch.undo()
        height = np.sqrt(np.mean((out_v[new, 2] - field.height(out_v[new, 0], out_v[new, 1])) ** 2))
        centroid = vertices[triangles].mean(axis=1)
        flat = np.sqrt(np.mean((centroid[:, 2] - field.height(centroid[:, 0], centroid[:, 1])) ** 2))
        rows.append((height, flat, *errors))
    (h50, f50, pn50, lin50), (h100, f100, pn100, lin100) = rows
    assert h50 < 0.05 * f50 and h100 < 0.01 * f100
    assert h50 / h100 > 10.0  # order > 3.3
    assert pn50 < 0.4 * lin50 and pn100 < 0.4 * lin100
    assert pn50 / pn100 > 3.5  # order ≈ 2


def test_flat_water_is_unchanged_exactly():
    """Refining flat water puts every new point on the plane with the plane's normal, bit for bit,
    and the refined beams give the same floor irradiance (to 1e-12) and total flux (to 1e-13)."""
    field = WaveField.flat(z0=1.0)
    vertices, triangles = irregular_mesh(field, (-1.0, 1.0, -1.0, 1.0), 20, seed=6)
    normals = vertex_normals(vertices, triangles)
    coarse = build_beams(vertices, triangles, normals, sun(TO_LIGHT), IOR)
    floor = floor_under(0.5, half=0.5, bins=16)
    for k in (2, 3):
        out_v, out_t, out_n, _ = refine_mesh(vertices, triangles, normals, k)
        assert np.all(out_v[:, 2] == 1.0) and np.all(out_n == [0.0, 0.0, 1.0])
        fine = build_beams(out_v, out_t, out_n, sun(TO_LIGHT), IOR)
        assert fine.total_flux[0] == pytest.approx(coarse.total_flux[0], rel=1e-13)
        expected = exact_floor_irradiance(coarse, floor)
        assert np.abs(exact_floor_irradiance(fine, floor) - expected).max() < 1e-12 * expected.max()
        points = np.stack(np.meshgrid(np.linspace(-0.6, 0.4, 23), np.linspace(-0.5, 0.5, 23), [0.5]), -1).reshape(-1, 3)
        up = np.tile([0.0, 0.0, 1.0], (len(points), 1))
        from addon.core.receivers.cpu_irradiance import irradiance_at_points
        assert np.allclose(irradiance_at_points(fine, points, up), irradiance_at_points(coarse, points, up), rtol=1e-12)


def test_flux_is_conserved():
    """ΣΦ of the refined beams equals the coarse surface's within 4e-5 (50²) and 1e-5 (100²) and
    the photon tracer's exact integral of S·T·max(0, l·n)/n_z over the water within 4e-5.

    Why it changes at all: Σ l·A over a triangulated surface is l·(the area vector of its boundary
    polygon), so only the boundary edges' PN bulge changes the projected area, by −3.1e-5 (50²)
    and −7.1e-6 (100²) here; the Fresnel factor T at the new normals adds +0.5e-5 and +2e-6.
    Measured: ΣΦ₃/ΣΦ₁ − 1 = −2.6e-5 (50²), −5.1e-6 (100²), i.e. O(h²).
    """
    field = bench_waves()
    extent = (-1.0, 1.0, -1.0, 1.0)
    exact = trace(field, extent, TO_LIGHT, 1.0, IOR, [], 4_000_000, seed=3).flux_launched
    for n, bound in ((50, 4e-5), (100, 1e-5)):
        vertices, triangles = grid_mesh(field, extent, n)
        normals = smooth_normals(vertices, triangles)
        coarse = build_beams(vertices, triangles, normals, sun(TO_LIGHT), IOR).total_flux[0]
        for k in (2, 3):
            fine = refined_beams(vertices, triangles, normals, k).total_flux[0]
            assert fine == pytest.approx(coarse, rel=bound)
            assert fine == pytest.approx(exact, rel=4e-5)


def test_exact_floor_is_the_limit_of_point_sampling():
    """Point-sampled bin averages (sub×sub points per bin) approach ``exact_floor_irradiance`` as
    sub grows (measured rel-L1 between them at sub 4, 8, 16, 32: 6.6%, 4.1%, 1.4%, 0.66%: slowly, as
    point samples resolve the foci),
    and the exact evaluation deposits ΣΦ on a floor that catches every beam (to 1e-12) and the
    flat-water value S·cos θᵢ·T(θᵢ) everywhere under flat water."""
    field = bench_waves()
    vertices, triangles = grid_mesh(field, (-1.0, 1.0, -1.0, 1.0), 60)
    beams = build_beams(vertices, triangles, smooth_normals(vertices, triangles), sun(TO_LIGHT), IOR)
    floor = floor_under(1.0, half=0.4, bins=16)
    exact = exact_floor_irradiance(beams, floor)
    gaps = [rel_l1(plane_bin_average(beams, floor, sub=sub), exact) for sub in (4, 8, 16, 32)]
    assert gaps[0] > gaps[1] > gaps[2] > gaps[3] and gaps[0] / gaps[3] > 5.0
    catch_all = Plane.horizontal(0.0, -2.0, 2.0, -2.0, 2.0, 40, 40)
    assert exact_floor_irradiance(beams, catch_all).sum() * catch_all.bin_area == pytest.approx(
        beams.total_flux[0], rel=1e-12)
    flat_v, flat_t = grid_mesh(WaveField.flat(1.0), (-1.0, 1.0, -1.0, 1.0), 20)
    flat = build_beams(flat_v, flat_t, vertex_normals(flat_v, flat_t), sun(TO_LIGHT), IOR)
    cos_i = TO_LIGHT[2]
    cos_t = np.sqrt(1.0 - (1.0 - cos_i**2) / IOR**2)
    rs = (cos_i - IOR * cos_t) / (cos_i + IOR * cos_t)
    rp = (cos_t - IOR * cos_i) / (cos_t + IOR * cos_i)
    expected = cos_i * (1.0 - 0.5 * (rs * rs + rp * rp))
    assert np.allclose(exact_floor_irradiance(flat, floor_under(0.5, half=0.5, bins=16)), expected, rtol=1e-12)


SCENES = {
    # name: (amplitude scale, floor depth m); the steep one focuses at its floor
    "gentle": (1.0, 1.0),
    "steep": (1.5, 0.5),
}


@pytest.fixture(scope="module", params=sorted(SCENES))
def scene(request):
    scale, depth = SCENES[request.param]
    field = bench_waves(scale)
    floor = floor_under(depth)
    photons = trace(field, (-1.0, 1.0, -1.0, 1.0), TO_LIGHT, 1.0, IOR, [floor], 10_000_000, seed=1).irradiance[0]
    vertices, triangles = grid_mesh(field, (-1.0, 1.0, -1.0, 1.0), 100)
    return request.param, field, floor, photons, vertices, triangles


def test_normals_and_refinement_each_reduce_the_error(scene):
    """rel-L1 of floor irradiance (32² bins of 4.4 cm) against 10⁷ stratified photons (noise floor
    0.16%, from a second seed), 100² grid over 2 m (h = 2 cm):

    | scene  | normals  | K = 1 | K = 2 | K = 3 |
    | gentle | Blender  | 2.37% | 1.01% | 0.78% |
    | gentle | cubic    | 0.95% | 0.39% | 0.29% |
    | gentle | analytic | 0.92% | 0.38% | 0.28% |
    | steep  | Blender  | 1.55% | 0.73% | 0.62% |
    | steep  | cubic    | 0.65% | 0.26% | 0.21% |
    | steep  | analytic | 0.64% | 0.25% | 0.20% |

    gentle: waves of 3 and 2 cm, floor 1 m down (past the first foci, max/mean 7.9); steep:
    amplitudes × 1.5, floor 0.5 m down where the beams focus (max/mean 7.5). The fitted normals
    come within 5% of the analytic bound; each of the two changes alone cuts the error ≥ 2×.
    """
    _, field, floor, photons, vertices, triangles = scene
    normals = {"blender": vertex_normals(vertices, triangles), "cubic": smooth_normals(vertices, triangles),
               "analytic": field.normal(vertices[:, 0], vertices[:, 1])}
    error = {(method, k): rel_l1(exact_floor_irradiance(refined_beams(vertices, triangles, n, k), floor), photons)
             for method, n in normals.items() for k in (1, 3)}
    assert error["cubic", 1] < 0.5 * error["blender", 1]
    assert error["blender", 3] < 0.5 * error["blender", 1]
    assert error["cubic", 3] < 0.5 * error["cubic", 1]
    for k in (1, 3):
        assert error["analytic", k] <= error["cubic", k] < 1.1 * error["analytic", k]
    assert error["cubic", 3] < 0.004


class GaussianLens:
    """Flat water at z = 1 m with one round bump h(r) = A·exp(−r²/2σ²) at the origin (a converging
    lens): analytic heights and normals for the photon tracer."""

    def __init__(self, amplitude=0.02, sigma=0.08):
        self.amplitude, self.sigma = amplitude, sigma

    def height(self, x, y):
        x, y = np.asarray(x, float), np.asarray(y, float)
        return 1.0 + self.amplitude * np.exp(-(x * x + y * y) / (2 * self.sigma**2))

    def normal(self, x, y):
        x, y = np.asarray(x, float), np.asarray(y, float)
        bump = self.amplitude * np.exp(-(x * x + y * y) / (2 * self.sigma**2))
        gx, gy = -x / self.sigma**2 * bump, -y / self.sigma**2 * bump
        inv = 1.0 / np.sqrt(1.0 + gx * gx + gy * gy)
        return np.stack((-gx * inv, -gy * inv, inv), axis=-1)


def test_adaptive_refinement_of_one_focusing_region():
    """One converging lens (a 2 cm bump, σ = 8 cm, focal length ≈ 1.3 m) in flat water over 1 m²,
    50² grid (h = 2 cm), floor 1 m down. Selected: the converging beams (ratio < 0.5) lie on the
    bump (r < 1.05σ); with the variation criterion (> 0.05 between neighbours) also its rim and
    diverging flank (r < 3.2σ), never the flat water beyond. The adaptive meshes are conforming
    (every edge used by one or two triangles, once per direction; the open ones all on the outer
    boundary) and conserve the flux.

    Measured rel-L1 (24² bins of 2.5 cm against 8·10⁶ photons, noise floor 0.16%):
    K = 1: 0.48% (4 802 beams), uniform K = 3: 0.21% (43 218), adaptive K = 3: converging only
    0.32% (5 738, 13%), with the variation criterion 0.22% (10 432, 24%).
    """
    lens = GaussianLens()
    extent = (-0.5, 0.5, -0.5, 0.5)
    vertices, triangles = grid_mesh(lens, extent, 50)
    normals = smooth_normals(vertices, triangles)
    light = sun(TO_LIGHT)
    centre = vertices[triangles].mean(axis=1)
    radius = np.hypot(centre[:, 0], centre[:, 1])
    converging = converging_triangles(vertices, triangles, normals, light, IOR, 0.0, 0.0)
    assert converging.any() and radius[converging].max() < 1.1 * lens.sigma
    varying = refinement_selection(vertices, triangles, normals, light, IOR, 0.0, 0.0)
    assert np.all(varying[converging]) and radius[varying].max() < 3.3 * lens.sigma

    shift = -TAN_REFRACTED
    floor = Plane.horizontal(0.0, shift - 0.3, shift + 0.3, -0.3, 0.3, 24, 24)
    photons = trace(lens, extent, TO_LIGHT, 1.0, IOR, [floor], 8_000_000, seed=1).irradiance[0]
    coarse = build_beams(vertices, triangles, normals, light, IOR)
    uniform = refined_beams(vertices, triangles, normals, 3)
    error = {"coarse": rel_l1(exact_floor_irradiance(coarse, floor), photons),
             "uniform": rel_l1(exact_floor_irradiance(uniform, floor), photons)}
    beams = {}
    for name, select in (("converging", converging), ("varying", varying)):
        out_v, out_t, out_n, _ = refine_mesh(vertices, triangles, normals, 3, select)
        undirected, directed = edge_uses(out_t, len(out_v))
        assert set(np.unique(undirected)) == {1, 2} and directed.max() == 1
        e = np.sort(np.concatenate([out_t[:, [0, 1]], out_t[:, [1, 2]], out_t[:, [2, 0]]]), axis=1)
        key, uses = np.unique(e, axis=0, return_counts=True)
        open_ends = out_v[key[uses == 1]]
        assert np.all(np.isclose(np.abs(open_ends[..., :2]), 0.5, atol=1e-12).any(axis=-1))
        assert triangle_area_vectors(out_v, out_t)[:, 2].min() > 0.0
        adaptive = build_beams(out_v, out_t, out_n, light, IOR)
        assert adaptive.total_flux[0] == pytest.approx(uniform.total_flux[0], rel=1e-5)
        error[name] = rel_l1(exact_floor_irradiance(adaptive, floor), photons)
        beams[name] = len(adaptive)
    assert error["uniform"] < 0.55 * error["coarse"]
    assert error["varying"] < 1.1 * error["uniform"] and beams["varying"] < 0.3 * len(uniform)
    assert error["converging"] < 0.75 * error["coarse"] and beams["converging"] < 0.15 * len(uniform)
    assert np.array_equal(refine_for_receivers(vertices, triangles, normals, light, IOR, 0.0, 0.0, k=3)[1], out_t)


def test_convergence_ratio_of_a_focusing_beam():
    """Three rays aimed through one point F (normals from Snell's law solved backwards): the beam's
    cross-section is its top scaled by (z − z_F)/(z_top − z_F), so its least area ratio over a
    range is ((z − z_F)/(z_top − z_F))² at the range's end nearest F, and 0 when F is in range."""
    top = np.array([[0.0, 0.0, 1.0], [0.1, 0.0, 1.0], [0.0, 0.1, 1.0]])
    focus = np.array([0.03, 0.04, 0.4])
    to_light = np.array([0.0, 0.0, 1.0])
    d = focus - top
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    normals = -to_light - IOR * d  # η₁·v − η₂·d is along n for v = −l (Snell's law, vector form)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    light = sun(to_light)
    tri = np.array([[0, 1, 2]])

    def ratio(lo, hi):
        return float(convergence_ratio(top, tri, normals, light, IOR, lo, hi)[0])

    assert ratio(0.6, 0.8) == pytest.approx(((0.6 - 0.4) / 0.6) ** 2, rel=1e-9)
    assert ratio(0.0, 0.2) == pytest.approx(((0.4 - 0.2) / 0.6) ** 2, rel=1e-9)
    assert ratio(0.3, 0.5) == 0.0
    assert ratio(0.5, 0.5) == pytest.approx((0.1 / 0.6) ** 2, rel=1e-9)
    assert ratio(1.5, 2.0) == 1.0  # the range is above the water: nothing to refine
    assert converging_triangles(top, tri, normals, light, IOR, 0.6, 0.8, threshold=0.2)[0]
    assert not converging_triangles(top, tri, normals, light, IOR, 0.6, 0.8, threshold=0.1)[0]


def test_refine_k1_and_empty_selection_are_identity():
    vertices, triangles = grid_mesh(bench_waves(), (0, 1, 0, 1), 6)
    normals = vertex_normals(vertices, triangles)
    for k, select in ((1, None), (3, np.zeros(len(triangles), bool))):
        out = refine_mesh(vertices, triangles, normals, k, select)
        assert np.array_equal(out[0], vertices) and np.array_equal(out[1], triangles)
        assert np.array_equal(out[2], normals) and np.array_equal(out[3], np.arange(len(triangles)))
    with pytest.raises(ValueError):
        refine_mesh(vertices, triangles, normals, 0)

"""Exact texel integration on every receiver (issue 20): smooth-shaded receivers against
PHYSICS.md's analytic irradiance with the interpolated normal (tests/reference/smooth_receivers.py),
tilted receivers under waves against the photon tracer, UV layouts against the beams' flux, the
centroid-weight mechanism against closed forms, and the bounded memory of banded pairs."""

import numpy as np
import pytest
from test_footprints import ISSUE_FIELD, floor, quad_receiver

from addon.core.receivers.footprints import PAIR_BYTES, integrate_texels, sub_triangles
from helpers import IOR, field_beams, rel_l1, sun, sun_to_light
from reference.height_fields import WaveField
from reference.photon_tracer import Plane, fresnel_transmittance, snell_refract, trace
from reference.smooth_receivers import open_cylinder, texel_means, uv_sphere

SPHERE_LIGHT = sun_to_light(25.0, 30.0)
FLAT = WaveField.flat(0.0)


def flat_water(to_light, n=100, extent=(-1.5, 1.5, -1.5, 1.5)):
    """Beams of flat water at z = 0 under a unit sun, the travel direction d and H = cos θᵢ·T(θᵢ)."""
    d, cos_i, cos_t = snell_refract(to_light, np.array([0.0, 0.0, 1.0]), IOR)
    return field_beams(FLAT, extent, n, sun(to_light)), d, cos_i * fresnel_transmittance(cos_i, cos_t, IOR)


@pytest.fixture(scope="module")
def sphere_case():
    beams, d, h = flat_water(SPHERE_LIGHT)
    receiver = uv_sphere((0.1, -0.05, -1.0), 0.5, 64, 32)
    reference, patch = texel_means(*receiver, d, h, 128, 64, k=16)
    return beams, receiver, reference, patch


def test_smooth_sphere_matches_the_interpolated_normal(sphere_case):
    """A smooth-shaded 64×32 UV sphere under flat water, sun 25°: the default exact bake (128×64
    texels) is within 0.5% rel-L1 of the texel means of H·max(0, n̂_s·(−d))/|d_z| (0.015% measured);
    the facets' flat geometry (smooth=False, the method before) is ≥ 2% off (2.5%); patch areas
    are the faces' exact areas."""
    beams, receiver, reference, patch = sphere_case
    exact = integrate_texels(beams, *receiver, 128, 64)
    facets = integrate_texels(beams, *receiver, 128, 64, smooth=False)
    assert rel_l1(exact.irradiance.reshape(64, 128), reference) <= 0.005
    assert rel_l1(facets.irradiance.reshape(64, 128), reference) >= 0.02
    np.testing.assert_allclose(exact.patch_area.reshape(64, 128), patch, rtol=1e-9, atol=1e-15)
    assert np.isfinite(exact.irradiance).all() and exact.irradiance.min() >= 0.0


def test_smooth_cylinder_matches_the_interpolated_normal():
    """An open smooth cylinder (48 segments, axis along x) under flat water: within 0.5% rel-L1
    of the analytic texel means at 96×8 texels (0.03% measured; its flat facets: 3.2%)."""
    beams, d, h = flat_water(SPHERE_LIGHT)
    receiver = open_cylinder((0.0, 0.05, -0.8), 0.3, 1.2, 48, axis=0)
    reference, _ = texel_means(*receiver, d, h, 96, 8, k=32)
    exact = integrate_texels(beams, *receiver, 96, 8)
    assert rel_l1(exact.irradiance.reshape(8, 96), reference) <= 0.005
    assert rel_l1(integrate_texels(beams, *receiver, 96, 8, smooth=False).irradiance.reshape(8, 96),
                  reference) >= 0.02


def test_flat_shaded_faces_keep_the_facet_result_bit_for_bit():
    """A faceted sphere (three equal corner normals per face) under waves, and a tilted plane:
    the smooth-shading weight changes nothing, bit for bit, also where the corner normals differ
    by rounding (1e-8); on such faces each beam's flux is conserved (the image's flux equals
    smooth=False's)."""
    beams = field_beams(ISSUE_FIELD, (-1.5, 1.5, -1.5, 1.5), 60, sun(SPHERE_LIGHT))
    uv, pos, _ = uv_sphere((0.0, 0.0, 0.2), 0.5, 32, 16)
    face = np.cross(pos[:, 1] - pos[:, 0], pos[:, 2] - pos[:, 0])
    face /= np.linalg.norm(face, axis=1, keepdims=True)
    flat = np.repeat(face[:, None, :], 3, axis=1)
    for tolerance in (0.0, None):
        options = {} if tolerance is None else {"tolerance": tolerance}
        on = integrate_texels(beams, uv, pos, flat, 64, 32, **options)
        off = integrate_texels(beams, uv, pos, flat, 64, 32, smooth=False, **options)
        np.testing.assert_array_equal(on.irradiance, off.irradiance)
        assert on.flux == off.flux and on.flux > 0.0
    # corner normals that differ by rounding only (≤ FLAT_NORMALS) are a flat face too
    noisy = flat + np.random.default_rng(1).uniform(-1e-8, 1e-8, flat.shape)
    np.testing.assert_array_equal(integrate_texels(beams, uv, pos, noisy, 64, 32, tolerance=0.0).irradiance,
                                  integrate_texels(beams, uv, pos, flat, 64, 32, tolerance=0.0).irradiance)


def test_centroid_weights_integrate_linear_factors_exactly():
    """The per-polygon centroid weight (the hook absorption uses): f = 1 + 0.3·x − 0.2·y on a
    floor fully lit by flat water gives every texel H·f(texel centre) (the mean of a linear
    function over a square), to 1e-9, including texels cut by the triangles' diagonal; a
    constant 0.5 halves the flux; the sites' points lie on the floor with unit directions, their
    water points at z = 0 and path lengths 0.4 m/|d_z|, so exp(−σ·L) gives H·exp(−σ·0.4/|d_z|)."""
    to_light = sun_to_light(20.0, -90.0)
    beams, d, h = flat_water(to_light, 41, (-1.5, 1.5, -1.5, 1.5))
    receiver = floor(-0.5, 0.5, -0.5, 0.5, -0.4)
    seen = []

    def linear(sites):
        seen.append(sites)
        return 1.0 + 0.3 * sites.point[:, 0] - 0.2 * sites.point[:, 1]

    result = integrate_texels(beams, *receiver, 20, 20, weights=(linear,))
    centre = (np.arange(20) + 0.5) / 20 - 0.5
    x, y = np.meshgrid(centre, centre)
    np.testing.assert_allclose(result.irradiance.reshape(20, 20), h * (1.0 + 0.3 * x - 0.2 * y), rtol=1e-9)
    sites = seen[0]
    np.testing.assert_allclose(sites.point[:, 2], -0.4)
    np.testing.assert_allclose(np.linalg.norm(sites.direction, axis=1), 1.0)
    np.testing.assert_allclose(sites.direction, np.broadcast_to(d, sites.direction.shape), atol=1e-12)
    np.testing.assert_allclose(sites.surface_height, 0.0, atol=1e-12)
    np.testing.assert_allclose(sites.path_length, 0.4 / abs(d[2]), rtol=1e-12)
    sigma = 0.7  # 1/m: absorption, PHYSICS.md "Water as a medium"
    absorbed = integrate_texels(beams, *receiver, 20, 20, weights=(lambda sites: np.exp(-sigma * sites.path_length),))
    np.testing.assert_allclose(absorbed.irradiance, h * np.exp(-sigma * 0.4 / abs(d[2])), rtol=1e-9)
    plain = integrate_texels(beams, *receiver, 20, 20)
    half = integrate_texels(beams, *receiver, 20, 20, weights=(lambda sites: np.full(len(sites.beam), 0.5),))
    assert half.flux == pytest.approx(0.5 * plain.flux, rel=1e-12)


def test_uv_islands_mirrored_overlapping_and_stretched_keep_the_energy():
    """A 1×1 m floor of four quads under flat water, UV islands mirrored (u flipped), two
    overlapping on the same UV square, and one scaled 2× in u and ½ in v: Σ E·patch over the
    image equals the flux landing, H·1 m² (1e-9), and every covered texel holds H."""
    beams, _, h = flat_water(sun_to_light(20.0, 45.0), 41, (-1.5, 1.5, -1.5, 1.5))
    quads = [((-0.5, 0.0, -0.5, 0.0), ((0.5, 0.0), (0.0, 0.0), (0.0, 0.5), (0.5, 0.5))),  # mirrored
             ((0.0, 0.5, -0.5, 0.0), ((0.5, 0.0), (1.0, 0.0), (1.0, 0.5), (0.5, 0.5))),
             ((-0.5, 0.0, 0.0, 0.5), ((0.5, 0.0), (1.0, 0.0), (1.0, 0.5), (0.5, 0.5))),  # overlaps the last
             ((0.0, 0.5, 0.0, 0.5), ((0.0, 0.5), (1.0, 0.5), (1.0, 0.75), (0.0, 0.75)))]  # 2× u, ½ v
    parts = []
    for (x0, x1, y0, y1), uvs in quads:
        parts.append(quad_receiver([[x0, y0, -0.3], [x1, y0, -0.3], [x1, y1, -0.3], [x0, y1, -0.3]], uvs,
                                   [0.0, 0.0, 1.0]))
    uv, pos, nrm = (np.concatenate([p[k] for p in parts]) for k in range(3))
    result = integrate_texels(beams, uv, pos, nrm, 32, 32)
    assert result.flux == pytest.approx(h * 1.0, rel=1e-9)
    assert float(np.sum(result.irradiance * result.patch_area)) == pytest.approx(h, rel=1e-9)
    covered = result.patch_area > 0.0
    np.testing.assert_allclose(result.irradiance[covered], h, rtol=1e-9)


def _wall_photons(to_light, plane, photons, launch):
    return trace(ISSUE_FIELD, launch, to_light, 1.0, IOR, [plane], photons, seed=7).irradiance[0]


def test_wall_under_waves_matches_photons_with_sub_beams():
    """A wall y = 1 facing −y under the issue's waves, sun 20° (rays meet it 15° from grazing),
    water 1 cm × 2 cm, 128×64 texels, against 8·10⁶ photons on 64×32 bins: the default bake is
    within 2% rel-L1; sub-beams at a tight tolerance (0.05 texel) are closer than first-order
    footprints (0.86% against 0.95% measured; photon noise ≈ 0.6%, the rest is the water mesh);
    the flux on the wall is the same to 0.1% (sub-beams split flux, they neither add nor drop
    it: only footprints cut by the wall's edges move)."""
    to_light = np.array([0.0, -np.sin(np.radians(20.0)), np.cos(np.radians(20.0))])
    plane = Plane((-0.8, 1.0, 0.1), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0), 1.6, 0.8, 64, 32)
    photons = _wall_photons(to_light, plane, 8_000_000, (-1.0, 1.0, 0.5, 1.0))
    wall = quad_receiver([[-0.8, 1.0, 0.1], [0.8, 1.0, 0.1], [0.8, 1.0, 0.9], [-0.8, 1.0, 0.9]],
                         [[0, 0], [1, 0], [1, 1], [0, 1]], [0.0, -1.0, 0.0])
    beams = field_beams(ISSUE_FIELD, (-1.2, 1.2, 0.0, 1.2), 120, sun(to_light))
    runs = [integrate_texels(beams, *wall, 128, 64, **o) for o in ({}, {"tolerance": 0.05}, {"tolerance": 0.0})]
    errors = [rel_l1(r.irradiance.reshape(32, 2, 64, 2).mean(axis=(1, 3)), photons) for r in runs]
    assert runs[1].stats["split_pairs"] > 1000 and runs[2].stats["split_pairs"] == 0
    assert errors[0] <= 0.02 and errors[1] < 0.95 * errors[2], errors
    assert runs[1].flux == pytest.approx(runs[2].flux, rel=1e-3)


def test_tilted_plane_under_waves_matches_photons():
    """A plane tilted 50° (normal towards the light's source side) under the issue's waves:
    within 2.5% rel-L1 of 8·10⁶ photons on 48×48 bins, sub-beams no worse than first order."""
    to_light = np.array([0.0, -np.sin(np.radians(20.0)), np.cos(np.radians(20.0))])
    tilt = np.radians(50.0)
    u_axis, v_axis = np.array([1.0, 0.0, 0.0]), np.array([0.0, np.sin(tilt), np.cos(tilt)])
    origin = np.array([-0.6, -0.3, 0.1])
    plane = Plane(origin, u_axis, v_axis, 1.2, 0.9, 48, 48)
    photons = _wall_photons(to_light, plane, 8_000_000, (-0.9, 0.9, -0.8, 0.9))
    c = [origin, origin + 1.2 * u_axis, origin + 1.2 * u_axis + 0.9 * v_axis, origin + 0.9 * v_axis]
    receiver = quad_receiver(c, [[0, 0], [1, 0], [1, 1], [0, 1]], np.cross(u_axis, v_axis))
    beams = field_beams(ISSUE_FIELD, (-1.0, 1.0, -1.0, 1.0), 140, sun(to_light))
    errors = [rel_l1(integrate_texels(beams, *receiver, 96, 96, **o).irradiance.reshape(48, 2, 48, 2)
                     .mean(axis=(1, 3)), photons) for o in ({}, {"tolerance": 0.0})]
    assert photons.max() > 4.0 * photons.mean()
    assert errors[0] <= 0.025 and errors[0] <= errors[1] * 1.001, errors


def test_sub_triangles_tile_the_beam():
    """k² congruent counter-clockwise triangles of area 1/(2k²) covering the β triangle once."""
    for k in (1, 2, 3, 4):
        sub = sub_triangles(k)
        rel = sub[:, 1:] - sub[:, :1]
        area = 0.5 * (rel[:, 0, 0] * rel[:, 1, 1] - rel[:, 0, 1] * rel[:, 1, 0])
        assert len(sub) == k * k
        np.testing.assert_allclose(area, 0.5 / k**2)
        centre = sub.mean(axis=1)
        assert len(np.unique(np.round(centre * 3 * k).astype(int), axis=0)) == k * k


def test_banded_pairs_stay_in_the_budget_and_change_nothing():
    """A 64×64-quad floor and a smooth sphere under waves with a budget of 3000 pairs: the
    triangles go in several bands, no more than the budget is in flight (peak_pairs, peak_bytes
    = peak · PAIR_BYTES), and the image equals the unbanded one to 1e-12."""
    beams = field_beams(ISSUE_FIELD, (-1.5, 1.5, -1.5, 1.5), 60, sun(SPHERE_LIGHT))
    x = np.linspace(-1.0, 1.0, 65)
    quads = [floor(x[i], x[i + 1], x[j], x[j + 1], 0.0, ((i / 64), (j / 64)), ((i + 1) / 64, (j + 1) / 64))
             for i in range(64) for j in range(64)]
    grid = tuple(np.concatenate([q[k] for q in quads]) for k in range(3))
    for receiver in (grid, uv_sphere((0.0, 0.0, 0.2), 0.5, 48, 24)):
        small = integrate_texels(beams, *receiver, 64, 64, memory_budget=3000 * PAIR_BYTES)
        whole = integrate_texels(beams, *receiver, 64, 64)
        assert small.stats["bands"] > 1 and whole.stats["bands"] == 1
        assert 0 < small.stats["peak_pairs"] <= 3000
        assert small.stats["peak_bytes"] == small.stats["peak_pairs"] * PAIR_BYTES <= 3000 * PAIR_BYTES
        assert small.stats["pairs"] >= whole.stats["pairs"] * 0.999
        np.testing.assert_allclose(small.irradiance, whole.irradiance, rtol=1e-12,
                                   atol=1e-12 * whole.irradiance.max())


def test_smooth_degenerate_normals_stay_finite():
    """Smooth corner normals that cancel (opposite), point away, or are zero; grazing light on a
    smooth wall: no NaN or inf, nothing negative."""
    beams, _, _ = flat_water(sun_to_light(85.0, 0.0), 21)
    uv, pos, _ = floor(-0.5, 0.5, -0.5, 0.5, -0.5)
    for normals in ([[0, 0, 1], [0, 0, -1], [0, 0, 1]], [[0, 0, -1], [0, 0, -1], [0, 0, 1]],
                    [[0, 0, 0], [0, 0, 0], [0, 0, 1.0]], [[1, 0, 0.01], [-1, 0, 0.01], [0, 0, 1]]):
        nrm = np.broadcast_to(np.asarray(normals, float), (2, 3, 3))
        result = integrate_texels(beams, uv, pos, nrm, 16, 16)
        assert np.isfinite(result.irradiance).all() and result.irradiance.min() >= 0.0
    wall = quad_receiver([[0.5, -1, -1], [0.5, 1, -1], [0.5, 1, -0.1], [0.5, -1, -0.1]],
                         [[0, 0], [1, 0], [1, 1], [0, 1]], [-1.0, 0.0, 0.0])
    tilted = np.array(wall[2], float)
    tilted[:, 1:] = [[-0.9, 0.1, 0.3], [-0.9, -0.1, 0.3]]
    result = integrate_texels(beams, wall[0], wall[1], tilted, 16, 16)
    assert np.isfinite(result.irradiance).all() and result.irradiance.min() >= 0.0


@pytest.fixture(scope="module")
def gpu_splat():
    from addon.gpu_backend import require_gpu
    from addon.gpu_backend.footprints_gpu import integrate_texels_gpu

    require_gpu()
    return integrate_texels_gpu


@pytest.mark.gpu
def test_gpu_splat_weighs_smooth_receivers_like_the_cpu(gpu_splat, sphere_case):
    """The GPU footprint splat on the smooth sphere: within 0.5% of the analytic means, and per
    texel within 0.2% of the CPU (the GPU takes the weight at each footprint ∩ texel piece's
    centroid, the CPU linearises it over footprints that cross texels: both second order;
    0.06% measured); smooth=False gives the CPU's facets to float32 rounding."""
    beams, receiver, reference, _ = sphere_case
    cpu = integrate_texels(beams, *receiver, 128, 64)
    gpu = gpu_splat(beams, *receiver, 128, 64)
    scale = float(cpu.irradiance.max())
    np.testing.assert_allclose(gpu.irradiance, cpu.irradiance, rtol=2e-3, atol=2e-5 * scale)
    assert rel_l1(gpu.irradiance.reshape(64, 128), reference) <= 0.005
    facets = gpu_splat(beams, *receiver, 128, 64, smooth=False)
    np.testing.assert_allclose(facets.irradiance, integrate_texels(beams, *receiver, 128, 64, smooth=False).irradiance,
                               rtol=1e-4, atol=2e-5 * scale)


@pytest.mark.gpu
def test_gpu_splat_splits_beams_on_walls_like_the_cpu(gpu_splat):
    """Sub-beams on a wall under waves (grazing rays, a tolerance of 0.05 texel: many pairs split,
    up to MAX_SPLIT² sub-beams each): GPU = CPU per texel to
    float32 rounding, and the same flux."""
    to_light = np.array([0.0, -np.sin(np.radians(20.0)), np.cos(np.radians(20.0))])
    wall = quad_receiver([[-0.8, 1.0, 0.1], [0.8, 1.0, 0.1], [0.8, 1.0, 0.9], [-0.8, 1.0, 0.9]],
                         [[0, 0], [1, 0], [1, 1], [0, 1]], [0.0, -1.0, 0.0])
    beams = field_beams(ISSUE_FIELD, (-1.2, 1.2, 0.0, 1.2), 60, sun(to_light))
    cpu = integrate_texels(beams, *wall, 128, 64, tolerance=0.05)
    assert cpu.stats["split_pairs"] > 100
    gpu = gpu_splat(beams, *wall, 128, 64, tolerance=0.05)
    scale = float(cpu.irradiance.max())
    np.testing.assert_allclose(gpu.irradiance, cpu.irradiance, rtol=1e-4, atol=2e-5 * scale)
    assert gpu.flux == pytest.approx(cpu.flux, rel=2e-6)

"""Box-filtered texel integration (addon/core/receivers/footprints.py) against real references:
flat water's analytic floor, beams built by hand with known footprints, energy
conservation on focusing water, and the independent photon tracer (tests/reference)."""

import numpy as np
import pytest
from test_polygon_coverage import reference_coverage

from addon.core.light.beams import BeamSet
from addon.core.receivers.cpu_irradiance import irradiance_at_points
from addon.core.receivers.footprints import MIN_FACING, integrate_texels
from addon.core.receivers.uv_raster import rasterize_uv
from helpers import IOR, field_beams, rel_l1, sun, sun_to_light
from reference.height_fields import WaveField
from reference.photon_tracer import Plane, fresnel_transmittance, snell_refract, trace

# The issue's scene: two crossing waves on a 4×4 m pool 1 m deep, sun 20° from vertical
# shining towards +y (shared with bench/accuracy_scenes.py).
ISSUE_FIELD = WaveField([0.03, 0.02], [2 * np.pi / 0.7, 2 * np.pi * 0.6 / 0.45], [0.0, 2 * np.pi * 0.8 / 0.45],
                        [0.0, 0.0], z0=1.0)
ISSUE_EXTENT = (-2.0, 2.0, -2.0, 2.0)
ISSUE_TO_LIGHT = np.array([0.0, -np.sin(np.radians(20.0)), np.cos(np.radians(20.0))])
# Steep short waves whose first foci lie ≈ 0.5 m down (curvature a·k² ≈ 8 /m).
FOCUS_FIELD = WaveField([0.02, 0.015], [20.0, 0.0], [0.0, 24.0], [0.3, 1.1])
FOCUS_TO_LIGHT = sun_to_light(15.0, 40.0)


def quad_receiver(corners, uvs, normal):
    """Two triangles (0, 1, 2), (0, 2, 3) of a planar quad: uv (2, 3, 2), positions, normals."""
    tris = np.array([[0, 1, 2], [0, 2, 3]])
    normals = np.broadcast_to(np.asarray(normal, float), (2, 3, 3))
    return np.asarray(uvs, float)[tris], np.asarray(corners, float)[tris], normals


def floor(x0, x1, y0, y1, z, uv_lo=(0.0, 0.0), uv_hi=(1.0, 1.0)):
    """The rectangle [x0, x1] × [y0, y1] at height z, facing up, mapped onto a UV rectangle."""
    (u0, v0), (u1, v1) = uv_lo, uv_hi
    return quad_receiver([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]],
                         [[u0, v0], [u1, v0], [u1, v1], [u0, v1]], [0.0, 0.0, 1.0])


def hand_beams(top, targets, power):
    """Beams with corners ``top`` (M, 3, 3) whose rays pass through ``targets`` (M, 3, 3)."""
    top = np.asarray(top, float).reshape(-1, 3, 3)
    d = np.asarray(targets, float).reshape(-1, 3, 3) - top
    d /= np.linalg.norm(d, axis=2, keepdims=True)
    return BeamSet(top, d, np.atleast_1d(np.asarray(power, float)), np.ones(3),
                   np.arange(3 * len(top)).reshape(-1, 3), np.array([0.0, 0.0, -1.0]))


def box_fraction(lo, hi, lit_lo, lit_hi):
    """|[lo, hi] ∩ [lit_lo, lit_hi]| / |[lo, hi]| for axis-aligned boxes (..., 2)."""
    overlap = np.clip(np.minimum(hi, lit_hi) - np.maximum(lo, lit_lo), 0.0, None).prod(axis=-1)
    return overlap / np.prod(hi - lo, axis=-1)


def test_flat_water_floor_is_analytic_in_every_texel():
    """Flat water under a sun of 2.5 W/m²: a texel of a floor 1 m down holds 2.5·cos θᵢ·T(θᵢ)
    (independent Fresnel code) times the lit fraction of its patch, to 1e-9; texels on the UV
    island's edge are not darkened, texels off it stay 0, patch areas are exact; the texel
    layout is uv_raster's (texel centres from rasterize_uv map to the patch centres)."""
    strength, width, height = 2.5, 48, 40
    to_light = sun_to_light(20.0, -90.0)  # light travels towards +y
    beams = field_beams(WaveField.flat(1.0), (-1.0, 1.0, -1.0, 1.0), 41, sun(to_light, strength))
    x0, x1, y0, y1 = -1.3, 0.9, -0.6, 1.5  # edges x = 0.9 and y = −0.6 lit, the others dark
    uv_lo, uv_hi = np.array([0.1, 0.15]), np.array([0.8, 0.95])
    uv, pos, nrm = floor(x0, x1, y0, y1, 0.0, uv_lo, uv_hi)
    result = integrate_texels(beams, uv, pos, nrm, width, height)

    d, cos_i, cos_t = snell_refract(to_light, np.array([0.0, 0.0, 1.0]), IOR)
    e0 = strength * cos_i * fresnel_transmittance(cos_i, cos_t, IOR)
    shift = d[:2] / -d[2]  # the lit square moves this far per metre of depth
    i, j = np.meshgrid(np.arange(width), np.arange(height))
    t_lo = np.stack([i / width, j / height], axis=-1).reshape(-1, 2)
    t_hi = t_lo + [1.0 / width, 1.0 / height]
    lo, hi = np.maximum(t_lo, uv_lo), np.minimum(t_hi, uv_hi)  # the texel's part of the island (UV)
    scale = np.array([x1 - x0, y1 - y0]) / (uv_hi - uv_lo)
    m_lo, m_hi = [x0, y0] + (lo - uv_lo) * scale, [x0, y0] + (hi - uv_lo) * scale  # ... on the floor (m)
    patch = np.clip(m_hi - m_lo, 0.0, None).prod(axis=1)
    on = patch > 0.0
    expected = np.zeros(width * height)
    expected[on] = e0 * box_fraction(m_lo[on], m_hi[on], -1.0 + shift, 1.0 + shift)

    np.testing.assert_allclose(result.irradiance, expected, rtol=0.0, atol=1e-9 * e0)
    np.testing.assert_allclose(result.patch_area, patch, rtol=1e-9, atol=1e-15)
    edge = on & (patch < 0.99 * patch.max()) & (expected == e0)
    assert edge.sum() > 20  # island-edge texels, lit: full value, not darkened
    samples = rasterize_uv(uv, pos, nrm, width, height)
    centres = ([x0, y0] + ((t_lo + t_hi) / 2 - uv_lo) * scale)[samples.texel]
    np.testing.assert_allclose(samples.positions[:, :2], centres, atol=1e-12)
    assert np.all(result.patch_area[samples.texel] > 0.0)
    assert result.flux == pytest.approx(float(np.sum(expected * patch)), rel=1e-9)


def test_footprint_inside_one_texel():
    """Rays converging from a 3× larger triangle onto a footprint inside texel (5, 7) of a
    16×16 image on a 1 m² floor: that texel holds Φ/(1/256 m²), every other 0."""
    q = np.array([[5.2, 7.3, 0.0], [5.7, 7.4, 0.0], [5.4, 7.9, 0.0]]) / [16.0, 16.0, 1.0]
    top = q.mean(axis=0) + 3.0 * (q - q.mean(axis=0)) + [0.0, 0.0, 0.5]
    result = integrate_texels(hand_beams(top, q, 2.0), *floor(0.0, 1.0, 0.0, 1.0, 0.0), 16, 16)
    expected = np.zeros(256)
    expected[7 * 16 + 5] = 2.0 * 256.0
    np.testing.assert_allclose(result.irradiance, expected, rtol=1e-12, atol=1e-9)
    assert result.flux == pytest.approx(2.0, rel=1e-12)


def test_footprint_across_a_texel_corner():
    """A right triangle with legs of one texel around the texel corner (8, 8), which also lies
    on the floor's diagonal seam, reached by parallel oblique rays: the four texels hold
    1/8, 5/16, 5/16 and 1/4 of Φ (hand-computed areas)."""
    h = 1.0 / 16.0
    c = 0.5 - 0.25 * h
    q = np.array([[c, c, 0.0], [c + h, c, 0.0], [c, c + h, 0.0]])
    d = np.array([0.3, -0.2, -1.0])
    top = q + d * (0.7 / d[2])  # start 0.7 m up, along −d
    result = integrate_texels(hand_beams(top, q, 1.0), *floor(0.0, 1.0, 0.0, 1.0, 0.0), 16, 16)
    flux = result.irradiance * result.patch_area
    expected = np.zeros(256)
    expected[[7 * 16 + 7, 7 * 16 + 8, 8 * 16 + 7, 8 * 16 + 8]] = [0.125, 0.3125, 0.3125, 0.25]
    np.testing.assert_allclose(flux, expected, atol=1e-12)


def test_footprint_collapsed_to_a_point_counts_once():
    """Three rays meeting at one point of the floor (a focus exactly on the plane): all of Φ
    lands in the texel holding it, once, also where that point is on the triangles' shared
    diagonal or on a texel corner; no cap, no NaN."""
    for focus in ([0.3, 0.3, 0.0], [0.55, 0.2, 0.0], [0.5, 0.5, 0.0]):
        top = np.array([[0.1, 0.1, 0.8], [0.9, 0.2, 0.8], [0.4, 0.9, 0.8]])
        result = integrate_texels(hand_beams(top, np.broadcast_to(focus, (3, 3)), 3.0),
                                  *floor(0.0, 1.0, 0.0, 1.0, 0.0), 16, 16)
        flux = result.irradiance * result.patch_area
        texel = int(np.floor(focus[1] * 16)) * 16 + int(np.floor(focus[0] * 16))
        assert flux[texel] == pytest.approx(3.0, rel=1e-12), focus
        assert flux.sum() == pytest.approx(3.0, rel=1e-12)


def test_footprint_collapsed_onto_a_segment_spreads_along_it():
    """Rays meeting a line of the floor (a caustic line exactly on the plane), crossing the
    triangles' shared diagonal and 17 texels: the flux spreads along the segment as thin
    triangles of width ε converge to (the texel fluxes of the collapsed footprint equal
    the limit of the ε-wide ones, the difference falling ∝ ε: 6e-5, 6e-6, 6e-7 W)."""
    q0, q2 = np.array([0.1, 0.2, 0.0]), np.array([0.8, 0.55, 0.0])
    q1 = q0 + 0.3 * (q2 - q0)
    normal = np.array([-(q2 - q0)[1], (q2 - q0)[0], 0.0]) / np.linalg.norm((q2 - q0)[:2])
    top = np.array([[0.2, 0.1, 0.9], [0.9, 0.3, 0.8], [0.4, 0.9, 0.85]])
    receiver = floor(0.0, 1.0, 0.0, 1.0, 0.0)

    def texel_flux(eps):
        result = integrate_texels(hand_beams(top, np.stack([q0, q1 + eps * normal, q2]), 2.0), *receiver, 16, 16)
        return result.irradiance * result.patch_area

    collapsed = texel_flux(0.0)
    assert collapsed.sum() == pytest.approx(2.0, rel=1e-12)
    assert np.count_nonzero(collapsed > 1e-3) >= 12
    gaps = [np.abs(texel_flux(eps) - collapsed).max() for eps in (1e-5, 1e-6, 1e-7)]
    assert gaps[0] < 1e-4 and gaps[1] < 0.15 * gaps[0] and gaps[2] < 0.15 * gaps[1], gaps


def test_wall_rising_above_the_water_keeps_the_rays_in_front():
    """Parallel rays (1, 0, −1)/√2 from a water triangle straddling a wall x = 0.5 that rises
    above the water: only rays starting in front of it (3/4 of the triangle) land, spread
    uniformly over their trapezoid footprint (area 0.135 m²); each texel holds the hand
    footprint's overlap (clipped square by square) times that density."""
    top = np.array([[0.2, 0.0, 0.0], [0.8, 0.0, 0.0], [0.2, 0.6, 0.0]])
    beams = hand_beams(top, top + [1.0, 0.0, -1.0], 1.0)
    wall = quad_receiver([[0.5, -1.0, -1.0], [0.5, 1.0, -1.0], [0.5, 1.0, 1.0], [0.5, -1.0, 1.0]],
                         [[0, 0], [1, 0], [1, 1], [0, 1]], [-1.0, 0.0, 0.0])
    result = integrate_texels(beams, *wall, 8, 8)
    assert result.flux == pytest.approx(0.75, rel=1e-12)
    trapezoid = (np.array([[0.0, -0.3], [0.6, -0.3], [0.3, 0.0], [0.0, 0.0]]) + 1.0) * 4.0  # (y, z) → texels
    # flux = density · overlap (texel² × 0.0625 m²); the patch is one texel's 0.0625 m².
    expected = reference_coverage(trapezoid, 8, 8).ravel() * (0.75 / 0.135)
    np.testing.assert_allclose(result.irradiance, expected, rtol=1e-9, atol=1e-9)


def test_rays_meeting_a_plane_from_behind_deposit_nothing():
    """Corner rays along (±0.5, 0, −1): on a wall facing −x, n·(s, 1) = 0.5 − b₂ (s = d.xy/d.z,
    linear in the barycentrics), so the rays with b₂ ≤ ½ − MIN_FACING meet it from the front;
    their share of the beam, 1 − (½ + MIN_FACING)², is the flux on a 2 km wall, however far
    the nearly grazing rays travel."""
    top = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0]])
    beams = hand_beams(top, top + [[0.5, 0.0, -1.0], [0.5, 0.0, -1.0], [-0.5, 0.0, -1.0]], 1.0)
    wall = quad_receiver([[0.5, -1e3, -1e3], [0.5, 1e3, -1e3], [0.5, 1e3, 1e3], [0.5, -1e3, 1e3]],
                         [[0, 0], [1, 0], [1, 1], [0, 1]], [-1.0, 0.0, 0.0])
    result = integrate_texels(beams, *wall, 4, 4)
    assert result.flux == pytest.approx(1.0 - (0.5 + MIN_FACING) ** 2, rel=1e-9)
    assert np.all(np.isfinite(result.irradiance))


def _atlas_floor(size, quads, z, rng):
    """A size × size m floor at height z cut into quads × quads squares, each its own UV
    island at a shuffled slot of a quads × quads atlas (with gaps): seams everywhere."""
    uvs, positions = [], []
    slots = rng.permutation(quads * quads)
    edge = size / quads
    for k in range(quads * quads):
        x, y = -size / 2 + (k % quads) * edge, -size / 2 + (k // quads) * edge
        su, sv = (slots[k] % quads + 0.05) / quads, (slots[k] // quads + 0.05) / quads
        w = 0.9 / quads
        uv, pos, _ = floor(x, x + edge, y, y + edge, z, (su, sv), (su + w, sv + w))
        uvs.append(uv)
        positions.append(pos)
    uv, pos = np.concatenate(uvs), np.concatenate(positions)
    return uv, pos, np.broadcast_to([0.0, 0.0, 1.0], pos.shape)


def test_energy_is_exact_on_focusing_floors_and_tilted_planes():
    """Steep short waves with the floor at their focal depth (0.5 m): the flux in the texels of
    a 6 m floor cut into 16 UV islands equals ΣΦ of the beams to 1e-9 (every footprint lies on
    it), as does the flux on a plane tilted 30° below the water; the floor's peak is ≥ 20× its
    mean (real foci) and finite without any cap."""
    beams = field_beams(FOCUS_FIELD, (-1.0, 1.0, -1.0, 1.0), 80, sun(FOCUS_TO_LIGHT))
    total = float(beams.power.sum())
    result = integrate_texels(beams, *_atlas_floor(6.0, 4, -0.5, np.random.default_rng(1)), 256, 256)
    assert result.flux == pytest.approx(total, rel=1e-9)
    assert float(np.sum(result.irradiance * result.patch_area)) == pytest.approx(total, rel=1e-9)
    lit = result.irradiance[result.irradiance > 0]
    assert np.all(np.isfinite(result.irradiance)) and lit.max() > 20.0 * lit.mean()

    tilt = np.radians(30.0)
    normal = np.array([np.sin(tilt), 0.0, np.cos(tilt)])
    u_axis = np.array([np.cos(tilt), 0.0, -np.sin(tilt)])
    centre = np.array([0.0, 0.0, -1.2])
    corners = [centre + a * 4.0 * u_axis + b * 4.0 * np.array([0.0, 1.0, 0.0])
               for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    tilted = quad_receiver(corners, [[0, 0], [1, 0], [1, 1], [0, 1]], normal)
    assert integrate_texels(beams, *tilted, 128, 128).flux == pytest.approx(total, rel=1e-9)


def _cut_quad(corners, n):
    """The quad ``corners`` (4, 3) with UV 0..1 cut into n × n squares of two triangles each."""
    g = np.linspace(0.0, 1.0, n + 1)
    u, v = np.meshgrid(g, g)
    grid = np.stack([u, v], axis=-1)
    a, b, c, d = grid[:-1, :-1], grid[:-1, 1:], grid[1:, 1:], grid[1:, :-1]
    uv = np.stack([np.stack([a, b, c], 2), np.stack([a, c, d], 2)], 2).reshape(-1, 3, 2)
    k = np.asarray(corners, float)
    s, t = uv[..., :1], uv[..., 1:]
    pos = (1 - s) * (1 - t) * k[0] + s * (1 - t) * k[1] + s * t * k[2] + (1 - s) * t * k[3]
    normal = np.cross(k[1] - k[0], k[3] - k[0])
    return uv, pos, np.broadcast_to(normal / np.linalg.norm(normal), pos.shape)


def test_cut_receivers_match_whole_ones():
    """The candidate search misses no pair: a floor cut into 3200 triangles and a wall (under
    the water and rising above it) cut into 800 give the texels of their two-triangle selves
    to 1e-9 (their shared edges split footprints exactly)."""
    beams = field_beams(ISSUE_FIELD, ISSUE_EXTENT, 100, sun(ISSUE_TO_LIGHT))
    floor_corners = [[-2.0, -2.0, 0.0], [2.0, -2.0, 0.0], [2.0, 2.0, 0.0], [-2.0, 2.0, 0.0]]
    wall_corners = [[-2.0, 1.9, -0.2], [2.0, 1.9, -0.2], [2.0, 1.9, 1.5], [-2.0, 1.9, 1.5]]  # faces −y
    for corners, n in ((floor_corners, 40), (wall_corners, 20)):
        whole = integrate_texels(beams, *_cut_quad(corners, 1), 256, 128)
        cut = integrate_texels(beams, *_cut_quad(corners, n), 256, 128)
        assert whole.flux > 1.0
        np.testing.assert_allclose(cut.irradiance, whole.irradiance, rtol=0.0, atol=1e-9 * whole.irradiance.max())
        assert cut.flux == pytest.approx(whole.flux, rel=1e-12)


def test_degenerate_inputs_stay_finite():
    """A zero-area beam (its rays all one line), a beam with a corner on a wall's plane (t = 0),
    a beam parallel to the wall, receiver triangles of zero surface or UV area, no beams, no
    triangles: finite, non-negative results, and each beam's flux lands where it can (the
    wall x = 0 facing +x gets the first two beams, the floor below all three), exactly."""
    top = np.array([[[0.2, 0.2, 0.0]] * 3,  # zero-area beam: all corners on one point
                    [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0]],  # corners 0 and 2 on the wall plane
                    [[0.3, 0.3, 0.0], [0.4, 0.3, 0.0], [0.3, 0.4, 0.0]]])
    targets = top + np.array([[[-0.1, 0.0, -1.0]] * 3,
                              [[-0.2, 0.0, -1.0]] * 3,
                              [[0.0, 0.0, -1.0], [0.0, 0.3, -1.0], [0.0, -0.3, -1.0]]])  # parallel to x = 0
    beams = hand_beams(top, targets, [1.0, 1.0, 1.0])
    wall = quad_receiver([[0.0, 1.0, -2.0], [0.0, -1.0, -2.0], [0.0, -1.0, 1.0], [0.0, 1.0, 1.0]],
                         [[0, 0], [0.5, 0], [0.5, 0.5], [0, 0.5]], [1.0, 0.0, 0.0])
    ground = floor(-1.0, 1.0, -1.0, 1.0, -1.0, (0.5, 0.5), (1.0, 1.0))
    sliver_uv = np.array([[[0.1, 0.6], [0.2, 0.7], [0.3, 0.8]], [[0.2, 0.9]] * 3])  # no UV area
    sliver_pos = np.array([[[0.0, 0.0, -1.0], [1.0, 0.0, -1.0], [0.0, 1.0, -1.0]],
                           [[0.0, 0.0, -1.0], [1.0, 1.0, -1.0], [2.0, 2.0, -1.0]]])  # 2nd: no surface area
    uv = np.concatenate([wall[0], sliver_uv, ground[0]])
    pos = np.concatenate([wall[1], sliver_pos, ground[1]])
    nrm = np.concatenate([wall[2], np.broadcast_to([0.0, 0.0, 1.0], (4, 3, 3))])
    result = integrate_texels(beams, uv, pos, nrm, 32, 32)
    for array in (result.irradiance, result.patch_area):
        assert np.all(np.isfinite(array)) and array.min() >= 0.0
    flux = (result.irradiance * result.patch_area).reshape(32, 32)
    assert flux[:16, :16].sum() == pytest.approx(2.0, rel=1e-12)  # the wall's UV quarter
    assert flux[16:, 16:].sum() == pytest.approx(3.0, rel=1e-12)  # the floor's
    assert result.flux == pytest.approx(5.0, rel=1e-12)
    empty = integrate_texels(beams.subset(np.zeros(3, bool)), uv, pos, nrm, 8, 8)
    assert empty.flux == 0.0 and not empty.irradiance.any()
    nothing = integrate_texels(beams, np.zeros((0, 3, 2)), np.zeros((0, 3, 3)), np.zeros((0, 3, 3)), 8, 8)
    assert nothing.flux == 0.0 and not nothing.patch_area.any()


def _point_sampled(beams, uv, pos, nrm, width, height):
    samples = rasterize_uv(uv, pos, nrm, width, height)
    image = np.zeros(width * height)
    image[samples.texel] = irradiance_at_points(beams, samples.positions, samples.normals)[:, 0]
    return image.reshape(height, width)


def test_wavy_floor_matches_photons_better_than_point_samples():
    """The issue's scene (200² water, Blender-like normals) on its 4×4 m floor at 128×128
    texels = bins: within 4.5% rel-L1 of 8·10⁶ stratified photons (whose own noise there is
    ≈ 0.65%; 3.3% is measured), and under a quarter of the point-sampled kernel's error at
    the same texels (≈ 38%: texel centres miss the mean near foci)."""
    plane = Plane.horizontal(0.0, -2.0, 2.0, -2.0, 2.0, 128, 128)
    photons = trace(ISSUE_FIELD, ISSUE_EXTENT, ISSUE_TO_LIGHT, 1.0, IOR, [plane], 8_000_000, seed=5).irradiance[0]
    beams = field_beams(ISSUE_FIELD, ISSUE_EXTENT, 200, sun(ISSUE_TO_LIGHT))
    receiver = floor(-2.0, 2.0, -2.0, 2.0, 0.0)
    exact = rel_l1(integrate_texels(beams, *receiver, 128, 128).irradiance.reshape(128, 128), photons)
    point = rel_l1(_point_sampled(beams, *receiver, 128, 128), photons)
    assert photons.max() > 8.0 * photons.mean()
    assert exact <= 0.045, exact
    assert exact < 0.25 * point, (exact, point)


def test_vertical_wall_matches_photons():
    """A wall x = 0.8 facing −x, 1.2 m high under the water, lit by rays refracted towards +x
    (first-order footprints on a tilted plane): 200² water within 2% rel-L1 of 8·10⁶ photons
    on 64×48 bins (photon noise ≈ 0.8%; 1.1% measured), and closer than 100² water."""
    field = WaveField([0.02, 0.015, 0.01], [9.0, -4.0, 12.0], [3.0, 9.0, -6.0], [0.3, 1.1, 2.0])
    to_light = sun_to_light(30.0, 180.0)
    y0, y1, z0, z1, x = -0.8, 0.8, -1.5, -0.3, 0.8
    plane = Plane.vertical_x(x, y0, y1, z0, z1, 64, 48, facing=-1)
    photons = trace(field, (-1, 1, -1, 1), to_light, 1.0, IOR, [plane], 8_000_000, seed=3).irradiance[0]
    # u runs along −y from y1 (the tracer's u axis), v up along z.
    wall = quad_receiver([[x, y1, z0], [x, y0, z0], [x, y0, z1], [x, y1, z1]],
                         [[0, 0], [1, 0], [1, 1], [0, 1]], [-1.0, 0.0, 0.0])
    errors = [rel_l1(integrate_texels(field_beams(field, (-1, 1, -1, 1), n, sun(to_light)), *wall, 64, 48)
                     .irradiance.reshape(48, 64), photons) for n in (100, 200)]
    assert photons.max() > 8.0 * photons.mean()
    assert errors[1] <= 0.02 and errors[1] < errors[0], errors


def test_focusing_floor_converges_without_a_cap():
    """The floor at the focal depth of steep short waves (peak ≈ 26× mean): rel-L1 against
    8·10⁶ photons on 48×48 texels = bins falls ≥ 3× per doubling of the water mesh (60² →
    120² → 240²) to ≤ 2% at 240² (1.2% measured; photon noise ≈ 0.5%), no concentration cap."""
    plane = Plane.horizontal(-0.5, -0.6, 0.6, -0.6, 0.6, 48, 48)
    photons = trace(FOCUS_FIELD, (-1, 1, -1, 1), FOCUS_TO_LIGHT, 1.0, IOR, [plane], 8_000_000, seed=2).irradiance[0]
    receiver = floor(-0.6, 0.6, -0.6, 0.6, -0.5)
    errors = [rel_l1(integrate_texels(field_beams(FOCUS_FIELD, (-1, 1, -1, 1), n, sun(FOCUS_TO_LIGHT)), *receiver,
                                      48, 48).irradiance.reshape(48, 48), photons) for n in (60, 120, 240)]
    assert photons.max() > 20.0 * photons.mean()
    assert errors[0] > 3.0 * errors[1] > 9.0 * errors[2], errors
    assert errors[2] <= 0.02, errors


@pytest.fixture(scope="module")
def gpu_splat():
    from addon.gpu_backend import require_gpu
    from addon.gpu_backend.footprints_gpu import integrate_texels_gpu

    require_gpu()
    return integrate_texels_gpu


@pytest.mark.gpu
def test_gpu_twin_matches_cpu_on_the_issue_scene(gpu_splat):
    """GPU footprint splat against the CPU kernel, 100² water on the issue's floor at 128² and
    256² texels: rel-L1 ≤ 2e-5 and the flux to 2e-6 (float32 against float64)."""
    beams = field_beams(ISSUE_FIELD, ISSUE_EXTENT, 100, sun(ISSUE_TO_LIGHT))
    receiver = floor(-2.0, 2.0, -2.0, 2.0, 0.0)
    for size in (128, 256):
        cpu = integrate_texels(beams, *receiver, size, size)
        gpu = gpu_splat(beams, *receiver, size, size)
        assert rel_l1(gpu.irradiance, cpu.irradiance) <= 2e-5
        assert gpu.flux == pytest.approx(cpu.flux, rel=2e-6)
        np.testing.assert_allclose(gpu.patch_area, cpu.patch_area)


@pytest.mark.gpu
def test_gpu_twin_matches_cpu_on_hand_built_and_tilted_receivers(gpu_splat):
    """Hand-built footprints (a texel corner, a focus on the triangles' shared diagonal, a
    caustic line on the floor, rays cut by a wall rising above the water and by its horizon) and
    focusing water on a 30° plane and a 16-island floor: GPU = CPU per texel to float32 rounding."""
    h = 1.0 / 16.0
    q = 0.5 - h / 4 + np.array([[0.0, 0.0, 0.0], [h, 0.0, 0.0], [0.0, h, 0.0]])
    q[:, 2] = 0.0
    line = np.array([[0.1, 0.2, 0.0], [0.31, 0.305, 0.0], [0.8, 0.55, 0.0]])  # collinear: a caustic line
    top = np.array([[0.1, 0.1, 0.8], [0.9, 0.2, 0.8], [0.4, 0.9, 0.8]])
    wall_top = np.array([[0.2, 0.0, 0.0], [0.8, 0.0, 0.0], [0.2, 0.6, 0.0]])
    fan = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0]])
    wall = quad_receiver([[0.5, -1.0, -1.0], [0.5, 1.0, -1.0], [0.5, 1.0, 1.0], [0.5, -1.0, 1.0]],
                         [[0, 0], [1, 0], [1, 1], [0, 1]], [-1.0, 0.0, 0.0])
    cases = [(hand_beams(q + [0.21, -0.14, 0.7], q, 1.0), floor(0.0, 1.0, 0.0, 1.0, 0.0), 16),
             (hand_beams(top, np.broadcast_to([0.5, 0.5, 0.0], (3, 3)), 3.0), floor(0.0, 1.0, 0.0, 1.0, 0.0), 16),
             (hand_beams(top, line, 2.0), floor(0.0, 1.0, 0.0, 1.0, 0.0), 16),
             (hand_beams(wall_top, wall_top + [1.0, 0.0, -1.0], 1.0), wall, 8),
             (hand_beams(fan, fan + [[0.5, 0.0, -1.0], [0.5, 0.0, -1.0], [-0.5, 0.0, -1.0]], 1.0), wall, 8)]
    focus = field_beams(FOCUS_FIELD, (-1.0, 1.0, -1.0, 1.0), 60, sun(FOCUS_TO_LIGHT))
    tilt = np.radians(30.0)
    u_axis = np.array([np.cos(tilt), 0.0, -np.sin(tilt)])
    corners = [[0.0, 4.0 * b, -1.2] + a * 4.0 * u_axis for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    cases.append((focus, quad_receiver(corners, [[0, 0], [1, 0], [1, 1], [0, 1]],
                                       [np.sin(tilt), 0.0, np.cos(tilt)]), 64))
    cases.append((focus, _atlas_floor(3.0, 4, -0.5, np.random.default_rng(2)), 128))
    for beams, receiver, size in cases:
        cpu = integrate_texels(beams, *receiver, size, size)
        gpu = gpu_splat(beams, *receiver, size, size)
        scale = float(cpu.irradiance.max())
        np.testing.assert_allclose(gpu.irradiance, cpu.irradiance, rtol=1e-4, atol=2e-5 * scale)
        assert gpu.flux == pytest.approx(cpu.flux, rel=2e-6)


@pytest.mark.parametrize("receiver", ["atlas", "tilted"])
def test_deposit_lanes_give_the_one_thread_image_to_rounding(monkeypatch, receiver):
    """Pair chunks deposited on two lanes (``DEPOSIT_THREADS``; chunk i on lane i mod 2, each its
    own accumulator, summed at the end): the one-thread image to 1e-12 of its peak (the same terms
    regrouped), the same flux to 1e-12 and the same stats but the threads; DEPOSIT_THREADS = 1 or a
    pair budget below two chunks a lane: one lane."""
    from addon.core.receivers import footprints

    beams = field_beams(FOCUS_FIELD, (-1.0, 1.0, -1.0, 1.0), 60, sun(FOCUS_TO_LIGHT))
    if receiver == "atlas":  # 32 triangles: binned candidates
        geometry = _atlas_floor(6.0, 4, -0.5, np.random.default_rng(1))
    else:  # split sub-beams on a plane tilted 30°, smooth-shaded (the linear accumulator)
        tilt = np.radians(30.0)
        u_axis, v_axis = np.array([np.cos(tilt), 0.0, -np.sin(tilt)]), np.array([0.0, 1.0, 0.0])
        corners = [np.array([0.0, 0.0, -1.2]) + 4.0 * (a * u_axis + b * v_axis)
                   for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        uv, pos, nrm = quad_receiver(corners, [[0, 0], [1, 0], [1, 1], [0, 1]],
                                     [np.sin(tilt), 0.0, np.cos(tilt)])
        geometry = uv, pos, nrm + np.array([0.02, 0.0, 0.0]) * np.array([[[1], [0], [-1]], [[1], [-1], [0]]])
    monkeypatch.setattr(footprints, "DEPOSIT_CHUNK", 700)
    results = {}
    for threads in (1, 2):
        monkeypatch.setattr(footprints, "DEPOSIT_THREADS", threads)
        results[threads] = integrate_texels(beams, *geometry, 96, 96)
    one, two = results[1], results[2]
    assert one.stats.pop("threads") == 1 and two.stats.pop("threads") == 2
    assert one.stats == two.stats and one.stats["pairs"] > 8 * 700
    peak = float(one.irradiance.max())
    assert peak > 0.0 and np.max(np.abs(two.irradiance - one.irradiance)) <= 1e-12 * peak
    assert two.flux == pytest.approx(one.flux, rel=1e-12)
    assert footprints.deposit_threads(2 * 2 * 700 - 1) == 1 and footprints.deposit_threads(4 * 700) == 2
    monkeypatch.setattr(footprints, "DEPOSIT_THREADS", 1)
    assert footprints.deposit_threads() == 1

"""Numerical stability on stiff and extreme cases (issue #5), CPU and GPU backends.

Every test states its expectation and prints what it measured (``pytest -s``); the README's
stability table quotes those figures. Core-level cases build water meshes as arrays and
call ``build_beams`` with ``irradiance_at_points`` (CPU) or ``irradiance_at_points_gpu``
(GPU gather, float32 in water space). The Blender-level cases of the issue (n-gons,
the sun-below-horizon warning, animated water, NaN input) are not here yet.

How the focal singularity is bounded: a beam's flux density is H = Φ / max(|a(z)|, a₀/C),
a₀ its water triangle's projected area, C = ``MAX_CONCENTRATION`` = 10⁴. Point samples of
Φ/|a| are unbiased for a texel's mean, so texels are not clamped; the cap only bites
within a beam's own focal zone (|a| < a₀/C), where it withholds Φ·(1 − C|a|/a₀) from that
plane (``test_cap_bounds_a_perfect_focus``). On real waves it never bit in these tests.
"""

import time
import tracemalloc

import numpy as np
import pytest

from addon.core.light.beams import MAX_CONCENTRATION, BeamSet, build_beams
from addon.core.mesh import triangle_area_vectors, vertex_normals
from addon.core.receivers.cpu_irradiance import irradiance_at_points
from addon.core.water.water_space import WaterSpace
from helpers import IOR, field_beams, plane_bin_average, rel_l1, sun, sun_to_light
from reference.height_fields import WaveField, grid_mesh
from reference.photon_tracer import Plane, snell_refract, trace
from reference.photon_tracer import fresnel_transmittance as ref_fresnel

UP = np.array([0.0, 0.0, 1.0])
EXTENT = (-1.0, 1.0, -1.0, 1.0)
# Gentle crossing waves (as in test_beams_vs_photons) for cases that are not about foci.
WAVES = WaveField([0.02, 0.015, 0.01], [9.0, -4.0, 12.0], [3.0, 9.0, -6.0], [0.3, 1.1, 2.0])
# Steep short waves (slopes ≈ 0.2, curvature ≈ 4 /m): the brightest foci lie ≈ 1.25 m down.
FOCAL = WaveField([0.01, 0.008], [20.0, -6.0], [5.0, 19.0], [0.3, 1.1])
FOCAL_DEPTH = -1.25


def _gpu_evaluate(beams, points, normals, mode="vector"):
    from addon.gpu_backend import gather, require_gpu

    require_gpu()
    return gather.irradiance_at_points_gpu(beams, points, normals, mode)


BACKENDS = [pytest.param("cpu"), pytest.param("gpu", marks=pytest.mark.gpu)]
EVALUATORS = {"cpu": irradiance_at_points, "gpu": _gpu_evaluate}
# float64 on the CPU; float32 in water space on the GPU
TOLERANCE = {"cpu": 1e-9, "gpu": 1e-4}


@pytest.fixture(params=BACKENDS)
def backend(request):
    return request.param


def floor_grid(z, half, n, centre=(0.0, 0.0)):
    """n×n cell centres over a square of half-width ``half`` at height z; (points, cell area)."""
    g = np.linspace(-half, half, n + 1)
    c = 0.5 * (g[1:] + g[:-1])
    x, y = np.meshgrid(c + centre[0], c + centre[1])
    return np.stack([x.ravel(), y.ravel(), np.full(x.size, float(z))], axis=1), (g[1] - g[0]) ** 2


def up_normals(points):
    return np.broadcast_to(UP, np.shape(points)).copy()


def floor_energy(beams, evaluate, z, half, n, centre=(0.0, 0.0)):
    """(∫E dA over the floor / ΣΦ, E) with E sampled at n² cell centres."""
    points, cell = floor_grid(z, half, n, centre)
    e = evaluate(beams, points, up_normals(points))[:, 0]
    return e.sum() * cell / beams.total_flux[0], e


def flat_value(tilt_degrees, ior, strength=1.0):
    """S·cos θᵢ·T(θᵢ) from the reference tracer's own Snell and Fresnel."""
    l = sun_to_light(tilt_degrees)
    _, cos_i, cos_t = snell_refract(l, UP, ior)
    return strength * cos_i * ref_fresnel(cos_i, cos_t, ior)


def mesh_beams(vertices, triangles, light, ior=IOR, normals=None):
    normals = vertex_normals(vertices, triangles) if normals is None else normals
    return build_beams(vertices, triangles, normals, light, ior)


# --------------------------------------------------------------------------- focal points

@pytest.fixture(scope="module")
def focal_photons():
    plane = Plane.horizontal(FOCAL_DEPTH, -0.5, 0.5, -0.5, 0.5, 32, 32)
    return plane, trace(FOCAL, EXTENT, UP, 1.0, IOR, [plane], 6_000_000, seed=1).irradiance[0]


def test_focal_floor_is_finite_and_conserves_energy(backend):
    """A floor at the focal depth of steep short waves (200² mesh, 1200² samples 2 mm
    apart for 1 cm beams): every value finite, ≥ 0 and below the cap (C × the surface
    density / |d.z|); ∫E dA = ΣΦ within 1%. Measured (CPU): 0.9946; the cap changes
    nothing there (C = 10⁴ and 10¹² agree to the last bit). The energy error is the point
    sampling's, not the cap's: 1.019 with samples 3 mm apart (800²), 0.9938 at 2.4 mm
    (1000²), 1.0007 at 1.5 mm (1600²)."""
    beams = field_beams(FOCAL, EXTENT, 200, sun(UP))
    ratio, e = floor_energy(beams, EVALUATORS[backend], FOCAL_DEPTH, 1.2, 1200)
    print(f"{backend}: focal floor energy ratio {ratio:.5f}, max E {e.max():.0f} (flat 0.98)")
    assert np.all(np.isfinite(e)) and e.min() >= 0.0
    assert e.max() < MAX_CONCENTRATION * 1.0 / 0.5
    assert ratio == pytest.approx(1.0, abs=1e-2)


def test_focal_floor_converges_with_samples_per_bin(focal_photons):
    """At the focal depth the bin average is limited by point sampling, not by the mesh:
    the point samples of Φ/|a| are unbiased but their variance is large near a focus
    (1/√distance singularity). 400² mesh, 32² bins against 6·10⁶ photons: rel-L1 falls
    with more samples per bin, ≤ 6% at 16×16 samples. Measured: 4×4 18.5%, 8×8 8.1%,
    16×16 4.8%, and (run once, too slow here) 32×32 1.9% (photon noise ≈ 0.3%);
    jittered instead of regular samples: 12.3%, 4.8%, 3.0% at 8, 16, 32. The bake's single sample per texel is
    thus noisy at a focus, however fine the water mesh; supersample texels there."""
    plane, photons = focal_photons
    beams = field_beams(FOCAL, EXTENT, 400, sun(UP))
    errors = {sub: rel_l1(plane_bin_average(beams, plane, sub=sub), photons) for sub in (4, 8, 16)}
    print("focal floor rel-L1 by samples per bin:", {k: round(v, 4) for k, v in errors.items()})
    assert errors[4] > errors[8] > errors[16]
    assert errors[16] <= 0.06


def test_focal_floor_mesh_refinement_stalls_at_the_sampling_floor(focal_photons):
    """16×16 samples per bin: rel-L1 against photons shrinks from 100² to 200² and then
    stalls at the point-sampling floor (≈ 5%, see the test above). Measured: 100² 6.9%,
    200² 4.8%, 400² 4.8%."""
    plane, photons = focal_photons
    errors = {n: rel_l1(plane_bin_average(field_beams(FOCAL, EXTENT, n, sun(UP)), plane, sub=16), photons)
              for n in (100, 200, 400)}
    print("focal floor rel-L1 by mesh (16×16 samples):", {k: round(v, 4) for k, v in errors.items()})
    assert errors[100] > 1.3 * errors[400] and errors[100] > errors[200]
    assert max(errors.values()) <= 0.08


def _focusing_beam(focus_depth=1.0, size=1.0):
    """One flat triangle whose refracted rays meet in a point ``focus_depth`` below it."""
    top = np.array([[[0.0, 0.0, 0.0], [size, 0.0, 0.0], [0.0, size, 0.0]]])
    target = np.array([size / 3, size / 3, -focus_depth])
    d = target - top[0]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return BeamSet(top, d[None], np.array([1.0]), np.ones(3), np.array([[0, 1, 2]]), np.array([0, 0, -1.0]))


@pytest.mark.parametrize("gap", [0.1, 1e-2, 1e-3, 1e-4, 0.0])
def test_cap_bounds_a_perfect_focus(backend, gap):
    """A beam focused to a point: at distance ``gap`` (relative) from the focus its
    cross-section is a₀·gap². Expectation: values finite and ≤ C·Φ/a₀ / |d.z|; the energy
    on that plane is Φ·min(1, C·gap²) (the cap withholds the rest inside the focal zone,
    |gap| < 1/√C = 1%); exactly at the focus the section is a point and nothing is added."""
    beam = _focusing_beam()
    z = -1.0 + gap
    q = beam.cross_section(z)[0]
    lo, hi = q.min(axis=0), q.max(axis=0)
    n = 200
    if gap > 0:
        gx = lo[0] + (np.arange(n) + 0.5) * (hi[0] - lo[0]) / n
        gy = lo[1] + (np.arange(n) + 0.5) * (hi[1] - lo[1]) / n
        cell = (hi[0] - lo[0]) * (hi[1] - lo[1]) / n**2
    else:
        gx = gy = np.array([1.0 / 3.0])
        cell = 0.0
    x, y = np.meshgrid(gx, gy)
    points = np.stack([x.ravel(), y.ravel(), np.full(x.size, z)], axis=1)
    e = EVALUATORS[backend](beam, points, up_normals(points))[:, 0]
    a0 = beam.surface_area()[0]
    assert np.all(np.isfinite(e)) and e.min() >= 0.0
    assert e.max() <= MAX_CONCENTRATION / a0 / np.min(-beam.directions[0, :, 2]) * (1 + 1e-5)
    expected = min(1.0, MAX_CONCENTRATION * gap**2)
    print(f"{backend}: focus gap {gap:g}: energy {e.sum() * cell:.4f} (expected {expected:.4f})")
    tol = 0.02 if gap >= 1e-3 or backend == "cpu" else 0.2  # float32 at a 10⁻⁴ m section
    assert e.sum() * cell == pytest.approx(expected, rel=tol, abs=1e-9)


# --------------------------------------------------------------------------- flips, twists, folds

def test_beams_flipped_past_the_focus_conserve_energy(backend):
    """A floor 2 m under the steep waves, past the first foci (the cross-sections of a third
    of the beams have flipped orientation): finite, no negative light, ∫E dA = ΣΦ within
    1%. Measured: see the printout (3 m, 47% flipped: 1.0024 at 1600² samples)."""
    beams = field_beams(FOCAL, EXTENT, 200, sun(UP))
    flipped = np.mean(np.sign(_signed_areas(beams, -2.0)) != np.sign(_signed_areas(beams, 0.0)))
    ratio, e = floor_energy(beams, EVALUATORS[backend], -2.0, 1.4, 1000)
    print(f"{backend}: 2 m floor, {flipped:.0%} of beams flipped, energy ratio {ratio:.5f}")
    assert flipped > 0.1
    assert np.all(np.isfinite(e)) and e.min() >= 0.0
    assert ratio == pytest.approx(1.0, abs=1e-2)


def _signed_areas(beams, z):
    q = beams.cross_section(z)
    return 0.5 * ((q[:, 1, 0] - q[:, 0, 0]) * (q[:, 2, 1] - q[:, 0, 1])
                  - (q[:, 2, 0] - q[:, 0, 0]) * (q[:, 1, 1] - q[:, 0, 1]))


@pytest.mark.parametrize("z", [-0.5, -0.9, -1.1, -2.0])
def test_twisted_beam_carries_its_flux_at_every_depth(backend, z):
    """A beam whose rays are rotated about its axis (a twist: the section turns and, at
    1 m, passes through zero area and comes out mirrored). At each depth: no negative
    light, ∫E dA = Φ within 1% (the section is a different triangle at each depth)."""
    top = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    centre = top.mean(axis=0)
    r = top - centre
    swirl = np.stack([-r[:, 1], r[:, 0], np.zeros(3)], axis=1)  # tangential
    d = -r + 0.8 * swirl + np.array([0.1, 0.0, -1.0])  # converge, swirl, drift, go down
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    beam = BeamSet(top[None], d[None], np.array([1.0]), np.ones(3), np.array([[0, 1, 2]]), np.array([0, 0, -1.0]))
    q = beam.cross_section(z)[0]
    lo, hi = q.min(axis=0) - 1e-3, q.max(axis=0) + 1e-3
    n = 300
    gx = lo[0] + (np.arange(n) + 0.5) * (hi[0] - lo[0]) / n
    gy = lo[1] + (np.arange(n) + 0.5) * (hi[1] - lo[1]) / n
    x, y = np.meshgrid(gx, gy)
    points = np.stack([x.ravel(), y.ravel(), np.full(x.size, z)], axis=1)
    e = EVALUATORS[backend](beam, points, up_normals(points))[:, 0]
    energy = e.sum() * (hi[0] - lo[0]) * (hi[1] - lo[1]) / n**2
    print(f"{backend}: twisted beam at z = {z}: area {_signed_areas(beam, z)[0]:+.4f}, energy {energy:.4f}")
    assert np.all(np.isfinite(e)) and e.min() >= 0.0
    assert energy == pytest.approx(1.0, rel=1e-2)


def test_overlapping_folds_of_steep_waves(backend):
    """Waves with slopes up to 1.25 (45°–51° faces) under a sun 30° from vertical: faces
    turned away from the sun carry nothing, refracted beams cross and overlap in folds.
    Expectation: finite, no negative light, no holes under the water's middle (every
    sample lit), ∫E dA = ΣΦ within 1%, and ΣΦ = the photon tracer's transmitted flux
    within 1% (both ignore wave self-shadowing)."""
    field = WaveField([0.05, 0.03], [25.0, 5.0], [4.0, -22.0], [0.0, 0.7])
    slope = np.hypot(*field.gradient(*np.meshgrid(np.linspace(-1, 1, 400), np.linspace(-1, 1, 400)))).max()
    to_light = sun_to_light(30.0)
    beams = field_beams(field, EXTENT, 160, sun(to_light))
    ratio, e = floor_energy(beams, EVALUATORS[backend], -0.3, 1.4, 1000, centre=(-0.2, 0.0))
    launched = trace(field, EXTENT, to_light, 1.0, IOR, [], 500_000, seed=4).flux_launched
    middle, _ = floor_grid(-0.2, 0.5, 60)
    lit = EVALUATORS[backend](beams, middle + [0.15, 0.0, 0.0], up_normals(middle))[:, 0]
    print(f"{backend}: max slope {slope:.2f}: energy ratio {ratio:.5f}, "
          f"ΣΦ/photons {beams.total_flux[0] / launched:.5f}, "
          f"min lit {lit.min():.3f}")
    assert slope > 1.0
    assert np.all(np.isfinite(e)) and e.min() >= 0.0
    assert ratio == pytest.approx(1.0, abs=1e-2)
    assert beams.total_flux[0] == pytest.approx(launched, rel=1e-2)
    assert lit.min() > 0.0


def test_points_on_shared_edges_are_counted_once(backend):
    """No cracks, no doubles: IOR 1 under a vertical sun makes vertical prisms; samples
    exactly on the water grid's vertices and edges get exactly S (neither 0 nor 2S), for
    the mesh as built and with every triangle given its own (duplicate) vertices."""
    vertices, triangles = grid_mesh(WaveField.flat(), EXTENT, 11)
    split_v = vertices[triangles].reshape(-1, 3)
    split_t = np.arange(len(split_v)).reshape(-1, 3)
    xs = np.linspace(-0.8, 0.8, 33)  # the grid lines lie every 0.2 m
    x, y = np.meshgrid(xs, xs)
    points = np.stack([x.ravel(), y.ravel(), np.full(x.size, -0.5)], axis=1)
    for v, t in ((vertices, triangles), (split_v, split_t)):
        e = EVALUATORS[backend](mesh_beams(v, t, sun(UP), 1.0), points, up_normals(points))[:, 0]
        assert np.allclose(e, 1.0, rtol=TOLERANCE[backend]), np.unique(np.round(e, 6), return_counts=True)


# --------------------------------------------------------------------------- grazing light

@pytest.mark.parametrize("tilt", [85.0, 87.0, 89.0, 89.9])
def test_grazing_sun_on_flat_water_is_analytic(backend, tilt):
    """Flat water, sun 85°–89.9° from vertical: floor = S·cos θᵢ·T(θᵢ) (the reference's own
    Fresnel), no NaN; T → 0 smoothly (at 89.9°: cos θᵢ·T ≈ 1.2·10⁻⁵)."""
    vertices, triangles = grid_mesh(WaveField.flat(), EXTENT, 21)
    beams = mesh_beams(vertices, triangles, sun(sun_to_light(tilt)))
    points, _ = floor_grid(-0.5, 0.4, 20)
    e = EVALUATORS[backend](beams, points, up_normals(points))
    expected = flat_value(tilt, IOR)
    print(f"{backend}: tilt {tilt}: floor {e[:, 0].mean():.4e}, analytic {expected:.4e}")
    assert np.all(np.isfinite(e))
    assert np.allclose(e, expected, rtol=TOLERANCE[backend] * 10)


def test_grazing_transmittance_falls_smoothly_to_zero():
    """cos θᵢ·T(θᵢ) on the floor decreases monotonically from 80° to 90° (no jump, no
    negative) and is 0 at 90°, for the beams as built (CPU)."""
    vertices, triangles = grid_mesh(WaveField.flat(), EXTENT, 5)
    points, _ = floor_grid(-0.3, 0.2, 4)
    values = []
    for tilt in np.linspace(80.0, 90.0, 41):
        beams = mesh_beams(vertices, triangles, sun(sun_to_light(tilt)))
        values.append(irradiance_at_points(beams, points, up_normals(points))[:, 0].mean() if len(beams) else 0.0)
    values = np.array(values)
    assert np.all(np.diff(values) < 0.0) and values[-1] < 1e-30 and values.min() >= 0.0


@pytest.mark.parametrize("tilt", [85.0, 88.0])
def test_grazing_sun_on_waves_follows_photons(tilt):
    """Waves under a sun 85° / 88° from vertical (many faces turned away). Near grazing the
    refracted direction is very sensitive to the normal, so the 0.6 m floor is already in
    the focal regime (photon max/mean ≈ 16): point sampling needs 16×16 samples per bin.
    Against 4·10⁶ photons on 24² bins: rel-L1 shrinks from 100² to 200² and is ≤ 5% at
    200² (≤ 6% at 88°); ΣΦ = transmitted photon flux within 1%; finite everywhere.
    Measured, 16×16 samples: 85°: 100² 9.1%, 200² 3.9%, 400² 2.4% (4×4 samples: 14.8%,
    8.3%, 11.8%); 88°: 100² 14.2%, 200² 5.1%."""
    to_light = sun_to_light(tilt)
    floor = Plane.horizontal(-0.6, -0.2, 0.6, -0.4, 0.4, 24, 24)
    result = trace(WAVES, EXTENT, to_light, 1.0, IOR, [floor], 4_000_000, seed=7)
    errors = {}
    for n in (100, 200):
        beams = field_beams(WAVES, EXTENT, n, sun(to_light))
        e = plane_bin_average(beams, floor, sub=16)
        errors[n] = rel_l1(e, result.irradiance[0])
        assert np.all(np.isfinite(e)) and e.min() >= 0.0
    print(f"tilt {tilt}: rel-L1 {errors}, ΣΦ/photons {beams.total_flux[0] / result.flux_launched:.5f}")
    assert errors[100] > errors[200] and errors[200] <= {85.0: 0.05, 88.0: 0.06}[tilt]
    assert beams.total_flux[0] == pytest.approx(result.flux_launched, rel=1e-2)


@pytest.mark.parametrize("tilt", [90.5, 95.0, 135.0, 180.0])
def test_sun_at_or_below_the_horizon_gives_zero_caustics(backend, tilt):
    """A sun below the horizon, or under the water (180°): no beams, zero irradiance,
    no error, even where steep wave faces would face it (they lie in the water's shadow).
    (Before this issue, waves under a sun at 90°–95° still let 1–12% of the light in.)
    (The bake's warning comes from ``scene.read_scene``; no bake test for it yet.)"""
    beams = field_beams(WaveField([0.05], [25.0], [4.0]), EXTENT, 60, sun(sun_to_light(tilt)))
    points, _ = floor_grid(-0.5, 1.0, 10)
    e = EVALUATORS[backend](beams, points, up_normals(points))
    assert len(beams) == 0 and np.all(e == 0.0)


# --------------------------------------------------------------------------- IOR

@pytest.mark.parametrize("field", [WaveField.flat(), WAVES], ids=["flat", "waves"])
def test_ior_one_is_plain_light(backend, field):
    """IOR = 1: no refraction and T = 1, so under flat or wavy water (slopes below the sun's
    angle) the floor gets uniform S·cos θ: no caustics, to rounding."""
    beams = field_beams(field, EXTENT, 80, sun(sun_to_light(30.0)), ior=1.0)
    points, _ = floor_grid(-0.7, 0.4, 30)
    e = EVALUATORS[backend](beams, points, up_normals(points))[:, 0]
    assert np.allclose(e, np.cos(np.radians(30.0)), rtol=TOLERANCE[backend] * 10)


def test_ior_barely_above_one_is_continuous():
    """IOR 1.0001 under the wavy water: the floor differs from IOR 1 by ≈ (η − 1)·depth·
    curvature ≲ 10⁻³ relative (no threshold or branch at η → 1); flat water is analytic."""
    to_light = sun_to_light(30.0)
    points, _ = floor_grid(-0.7, 0.4, 30)
    e1, e2 = (irradiance_at_points(field_beams(WAVES, EXTENT, 80, sun(to_light), ior=ior), points,
                                   up_normals(points))[:, 0] for ior in (1.0, 1.0001))
    diff = np.abs(e2 / e1 - 1).max()
    print(f"IOR 1.0001 against 1: max relative difference {diff:.2e}")
    assert 0.0 < diff < 1e-3
    flat = irradiance_at_points(field_beams(WaveField.flat(), EXTENT, 10, sun(to_light), ior=1.0001),
                                points, up_normals(points))[:, 0]
    assert np.allclose(flat, flat_value(30.0, 1.0001), rtol=1e-9)


def test_ior_of_diamond(backend):
    """IOR 2.42: flat water analytic; waves against 4·10⁶ photons within 1% rel-L1 on a
    floor 0.3 m down (the stronger refraction brings the foci 2.4× closer than in water,
    so 0.3 m here is like 0.7 m in water; at 0.7 m it is 4.3%, sampling-limited).
    200² mesh; measured 0.53% (100²: 0.72%)."""
    to_light = sun_to_light(25.0, 30.0)
    evaluate = EVALUATORS[backend]
    points, _ = floor_grid(-0.5, 0.4, 20)
    flat = evaluate(field_beams(WaveField.flat(), EXTENT, 10, sun(to_light), ior=2.42), points, up_normals(points))
    assert np.allclose(flat, flat_value(25.0, 2.42), rtol=TOLERANCE[backend] * 10)
    floor = Plane.horizontal(-0.3, -0.5, 0.5, -0.5, 0.5, 32, 32)
    photons = trace(WAVES, EXTENT, to_light, 1.0, 2.42, [floor], 4_000_000, seed=2).irradiance[0]
    e = plane_bin_average(field_beams(WAVES, EXTENT, 200, sun(to_light), ior=2.42), floor, evaluate=evaluate)
    print(f"{backend}: IOR 2.42 waves rel-L1 {rel_l1(e, photons):.4f}")
    assert rel_l1(e, photons) <= 0.01


# --------------------------------------------------------------------------- degenerate meshes

def _base_mesh():
    return grid_mesh(WAVES, EXTENT, 40)


def _variant(name):
    """(vertices, triangles, normals) of the base mesh changed as ``name`` says; normals
    are the base mesh's smooth normals carried along (as Blender would keep them)."""
    v, t = _base_mesh()
    n = vertex_normals(v, t)
    if name == "zero_area":  # collinear slivers, repeated corners, a triangle of one point
        k = len(v)
        line = np.array([[0.0, 0.0, 0.0], [0.25, 0.5, 0.125], [0.5, 1.0, 0.25]])  # exactly collinear
        extra = np.array([[k, k + 1, k + 2], [5, 5, 9], [7, 7, 7]])
        return np.concatenate([v, line]), np.concatenate([t, extra]), np.concatenate([n, np.tile(UP, (3, 1))])
    if name == "duplicate_vertices":  # every triangle its own copies of its corners
        return v[t].reshape(-1, 3), np.arange(t.size).reshape(-1, 3), n[t].reshape(-1, 3)
    if name == "loose_vertices":  # unused vertices, far away and at NaN-free extremes
        loose = np.array([[1e6, -1e6, 50.0], [0.0, 0.0, -30.0], [0.1, 0.1, 0.0]])
        return np.concatenate([v, loose]), t, np.concatenate([n, np.tile(UP, (3, 1))])
    if name == "normals_down":  # winding and normals flipped as a whole
        return v, t[:, ::-1].copy(), -n
    raise KeyError(name)


@pytest.mark.parametrize("variant", ["zero_area", "duplicate_vertices", "loose_vertices", "normals_down"])
def test_degenerate_mesh_variants_change_nothing(backend, variant):
    """Zero-area triangles, duplicate vertices, loose vertices, a mesh whose normals point
    down: the floor equals the clean mesh's to rounding (the degenerate triangles are
    dropped, duplicates share their edges exactly, loose vertices are ignored, a
    downward mesh is flipped as a whole)."""
    light = sun(sun_to_light(25.0, 30.0))
    v, t = _base_mesh()
    clean = build_beams(v, t, vertex_normals(v, t), light, IOR)
    changed = build_beams(*_variant(variant), light, IOR)
    points, _ = floor_grid(-0.7, 0.6, 60)
    evaluate = EVALUATORS[backend]
    e0 = evaluate(clean, points, up_normals(points))[:, 0]
    e1 = evaluate(changed, points, up_normals(points))[:, 0]
    assert len(changed) == len(clean)
    assert np.all(np.isfinite(e1)) and np.allclose(e1, e0, rtol=TOLERANCE[backend], atol=0.0)


def test_non_manifold_fin_and_overlapping_sheet(backend):
    """Non-manifold edges: a vertical fin on an interior edge (three faces share it) and a
    second flat sheet sharing a border edge. Expectation: finite, no negative light,
    ∫E dA = ΣΦ of all beams within 1% (each sheet carries the light it catches; the fin
    catches a tilted sun's light: no self-shadowing)."""
    v, t = grid_mesh(WaveField.flat(), EXTENT, 11)
    n = vertex_normals(v, t)
    fin_top = np.array([[v[t[50, 0]] + [0, 0, 0.3], v[t[50, 1]] + [0, 0, 0.3]]]).reshape(-1, 3)
    sheet = np.array([[1.0, -1.0, 0.0], [1.0, 1.0, 0.0], [1.5, 0.0, 0.05]])
    vv = np.concatenate([v, fin_top, sheet])
    k = len(v)
    tt = np.concatenate([t, [[t[50, 0], t[50, 1], k], [t[50, 1], k + 1, k]], [[k + 2, k + 3, k + 4]]])
    nn = np.concatenate([n, np.tile([1.0, 0, 0], (2, 1)), np.tile(UP, (3, 1))])
    beams = build_beams(vv, tt, nn, sun(sun_to_light(30.0)), IOR)
    ratio, e = floor_energy(beams, EVALUATORS[backend], -0.5, 2.0, 500, centre=(0.0, 0.0))
    print(f"{backend}: non-manifold mesh: {len(beams)} beams, energy ratio {ratio:.5f}")
    assert np.all(np.isfinite(e)) and e.min() >= 0.0
    assert ratio == pytest.approx(1.0, abs=1e-2)


def test_single_triangle(backend):
    """One triangle of flat water: its floor is S·cos θᵢ·T inside the refracted triangle,
    0 outside, and ∫E dA = Φ = S·cos θᵢ·T·area within 1% (sampled on 5 mm cells)."""
    v = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    t = np.array([[0, 1, 2]])
    beams = mesh_beams(v, t, sun(sun_to_light(30.0)))
    ratio, e = floor_energy(beams, EVALUATORS[backend], -0.5, 1.5, 600)
    expected = flat_value(30.0, IOR)
    assert len(beams) == 1 and beams.total_flux[0] == pytest.approx(0.5 * expected, rel=1e-12)
    assert ratio == pytest.approx(1.0, abs=1e-2)
    assert np.allclose(e[e > 0], expected, rtol=TOLERANCE[backend] * 10)


# --------------------------------------------------------------------------- scale and position

@pytest.fixture(scope="module")
def unit_scene():
    """Wavy water on [−1, 1]², its beams and a floor 0.7 m down (the photon-checked case)."""
    v, t = grid_mesh(WAVES, EXTENT, 80)
    points, _ = floor_grid(-0.7, 0.5, 40)
    return v, t, points


@pytest.mark.parametrize("scale", [5e-4, 1.0, 1e3], ids=["1mm_pool", "unit", "2km_lake"])
def test_scale_invariance(backend, unit_scene, scale):
    """The same wavy water scaled to a 1 mm pool and a 2 km lake (sun irradiance does not
    depend on scale): the floor equals the unit-scale result within the backend's
    precision (1e-9 CPU, 1e-4 GPU), so the error against photons stays what it is at unit
    scale (test_beams_vs_photons)."""
    v, t, points = unit_scene
    light = sun(sun_to_light(25.0, 30.0))
    evaluate = EVALUATORS[backend]
    e_unit = evaluate(mesh_beams(v, t, light), points, up_normals(points))[:, 0]
    e = evaluate(mesh_beams(v * scale, t, light), points * scale, up_normals(points))[:, 0]
    print(f"{backend}: scale {scale:g}: rel-L1 against unit scale {rel_l1(e, e_unit):.2e}")
    assert rel_l1(e, e_unit) <= TOLERANCE[backend]


@pytest.mark.parametrize("offset", [[1e5, 0, 0], [-7e4, 7e4, 3e3]], ids=["x_1e5", "xyz"])
def test_water_far_from_the_origin(backend, unit_scene, offset):
    """Water and floor 10⁵ m from the world origin, through ``WaterSpace`` (world → local,
    as the scene reader does): the floor equals the same scene at the origin within the
    backend's precision (float32 on the GPU sees local coordinates only). Both go through
    the frame: the waves' mean normal tilts it slightly, and slicing beams on tilted
    planes is a (1e-4) different discretisation, not a precision loss."""
    v, t, points = unit_scene
    light = sun(sun_to_light(25.0, 30.0))
    evaluate = EVALUATORS[backend]

    def through_frame(world_v, world_p):
        space = WaterSpace.from_water(world_v, triangle_area_vectors(world_v, t))
        local_v = space.points_to_local(world_v)
        beams = build_beams(local_v, t, vertex_normals(local_v, t), light.to_space(space), IOR)
        normals = np.broadcast_to(space.vectors_to_local(UP), world_p.shape)
        return evaluate(beams, space.points_to_local(world_p), normals)[:, 0]

    e_origin = through_frame(v, points)
    e = through_frame(v + offset, points + offset)
    print(f"{backend}: offset {offset}: rel-L1 against the origin {rel_l1(e, e_origin):.2e}")
    assert rel_l1(e, e_origin) <= TOLERANCE[backend]


@pytest.mark.parametrize("depth", [1e-4, 1e3])
def test_receivers_very_shallow_and_very_deep(backend, depth):
    """Flat water, sun 30°: a floor 10⁻⁴ m and 10³ m under the surface gets S·cos θᵢ·T
    (the 10³ m floor sampled where the refracted light lands, 370 m aside) within the
    backend's precision (GPU 10³ m: float32 sections 370 m out, measured below)."""
    v, t = grid_mesh(WaveField.flat(), EXTENT, 21)
    beams = mesh_beams(v, t, sun(sun_to_light(30.0)))
    shift = depth * beams.flat_direction[:2] / -beams.flat_direction[2]
    points, _ = floor_grid(-depth, 0.5, 20, centre=shift)
    e = EVALUATORS[backend](beams, points, up_normals(points))[:, 0]
    err = np.abs(e / flat_value(30.0, IOR) - 1).max()
    print(f"{backend}: depth {depth:g} m: max relative error {err:.2e}")
    assert err <= TOLERANCE[backend] * 10


def test_waves_just_above_a_shallow_receiver():
    """Wavy water with the floor 10⁻⁴ m under its lowest trough: finite, ≥ 0, and against
    4·10⁶ photons on 24² bins within 1% rel-L1 (the light is nearly uniform there)."""
    v, t = grid_mesh(WAVES, EXTENT, 200)
    z = v[:, 2].min() - 1e-4
    to_light = sun_to_light(25.0, 30.0)
    floor = Plane.horizontal(z, -0.5, 0.5, -0.5, 0.5, 24, 24)
    photons = trace(WAVES, EXTENT, to_light, 1.0, IOR, [floor], 4_000_000, seed=9).irradiance[0]
    e = plane_bin_average(mesh_beams(v, t, sun(to_light)), floor)
    print(f"floor 1e-4 m under the trough: rel-L1 {rel_l1(e, photons):.4f}")
    assert np.all(np.isfinite(e)) and e.min() >= 0.0 and rel_l1(e, photons) <= 0.01


# --------------------------------------------------------------------------- size

def test_big_mesh_memory_is_bounded():
    """A 700² water mesh (0.98 M beams) on a 512² floor: the irradiance pass works in
    chunks of 2·10⁶ candidate pairs, so its peak extra memory stays far below the beams'
    own arrays' size × 3; time reported. (2000², 8 M beams: see the README.)"""
    started = time.perf_counter()
    beams = field_beams(WAVES, EXTENT, 700, sun(sun_to_light(25.0, 30.0)))
    built = time.perf_counter()
    beam_bytes = beams.top.nbytes + beams.directions.nbytes + beams.power.nbytes + beams.vertex_ids.nbytes
    points, _ = floor_grid(-0.7, 0.9, 512)
    tracemalloc.start()
    e = irradiance_at_points(beams, points, up_normals(points))[:, 0]
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    done = time.perf_counter()
    print(f"700² mesh: {len(beams)} beams built in {built - started:.1f} s, irradiance {done - built:.1f} s, "
          f"peak {peak / 2**20:.0f} MiB (beams {beam_bytes / 2**20:.0f} MiB)")
    assert np.all(np.isfinite(e)) and e.min() >= 0.0
    assert peak < 3 * beam_bytes

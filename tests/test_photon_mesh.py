"""The report's mesh photon tracer (``addon/core/reference/photon_mesh.py``) against analytic results, the
independent analytic-field tracer in ``tests/reference/`` and its own noise estimate."""

import numpy as np
import pytest
from test_footprints import ISSUE_EXTENT, ISSUE_FIELD, ISSUE_TO_LIGHT, floor

from addon.core.light.beams import build_beams
from addon.core.light.lights import Light
from addon.core.receivers.footprints import integrate_texels
from addon.core.reference import photon_mesh
from addon.core.reference.photon_mesh import MeshPhotonTracer, converge, noise_estimate, pn_patch, texel_patch_areas
from addon.core.scene_data import OccluderMesh, ReceiverMesh
from addon.core.water.refine import refine_mesh
from helpers import IOR, rel_l1, sun, sun_to_light
from reference.height_fields import WaveField, grid_mesh
from reference.occluders import Box
from reference.photon_tracer import Plane, fresnel_transmittance, snell_refract, trace


def floor_receiver(z=0.0, half=2.0):
    return ReceiverMesh("floor", *floor(-half, half, -half, half, z))


def flat_water(n=11, z=1.0, half=2.5):
    vertices, triangles = grid_mesh(WaveField.flat(z), (-half, half, -half, half), n)
    return vertices, triangles, np.tile([0.0, 0.0, 1.0], (len(vertices), 1))


def flat_value(to_light, strength=1.0):
    """S·cos θᵢ·T(θᵢ) (W/m²): the irradiance under flat water, from the reference tracer's optics."""
    light = np.asarray(to_light, float) / np.linalg.norm(to_light)
    _, cos_i, cos_t = snell_refract(light, np.array([0.0, 0.0, 1.0]), IOR)
    return strength * float(cos_i * fresnel_transmittance(cos_i, cos_t, IOR))


def box_corners(lo, hi):
    """An axis-aligned box as an ``OccluderMesh`` (12 outward triangles)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    corners = np.array([[x, y, z] for z in (lo[2], hi[2]) for y in (lo[1], hi[1]) for x in (lo[0], hi[0])])
    faces = [(0, 2, 1), (1, 2, 3), (4, 5, 6), (5, 7, 6), (0, 1, 4), (1, 5, 4), (2, 6, 3), (3, 6, 7),
             (0, 4, 2), (2, 4, 6), (1, 3, 5), (3, 7, 5)]
    return OccluderMesh("box", corners, np.array(faces))


def test_optics_match_the_reference_tracer():
    """Snell and Fresnel, written again here, agree with tests/reference's to rounding."""
    rng = np.random.default_rng(1)
    normals = rng.normal(size=(500, 3)) * [0.3, 0.3, 1.0]
    normals[:, 2] = np.abs(normals[:, 2]) + 0.2
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    light = np.tile(sun_to_light(35.0, 20.0), (500, 1))
    d, cos_i, cos_t = photon_mesh.refract(light, normals, IOR)
    d_ref, cos_i_ref, cos_t_ref = snell_refract(light, normals, IOR)
    lit = cos_i > 0
    assert np.allclose(d[lit], d_ref[lit], atol=1e-12)
    assert np.allclose(photon_mesh.fresnel_transmittance(cos_i[lit], cos_t[lit], IOR),
                       fresnel_transmittance(cos_i_ref[lit], cos_t_ref[lit], IOR), atol=1e-12)


def test_texel_patch_areas_are_the_surface_behind_each_texel():
    """A 4×4 m floor on the whole UV square: every texel 16/W² m²; a triangle mapped onto half of
    it (the lower-right half of the square): texels under the diagonal whole, on it half, the
    total its 3-D area (8 m² stretched ×2 in UV: 16 m² over 0.5 UV)."""
    uv, positions, _ = floor(-2.0, 2.0, -2.0, 2.0, 0.0)
    area, cover = texel_patch_areas(uv, positions, 16, 8)
    assert np.allclose(area, 16.0 / 128) and np.allclose(cover, 1.0)
    tri_uv = np.array([[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]])
    tri_pos = np.array([[[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [4.0, 4.0, 0.0]]])
    area, cover = texel_patch_areas(tri_uv, tri_pos, 8, 8)
    assert area.sum() == pytest.approx(8.0)
    grid = cover.reshape(8, 8)
    j, i = np.indices((8, 8))
    assert np.allclose(grid[i > j], 1.0) and np.allclose(grid[i < j], 0.0) and np.allclose(np.diag(grid), 0.5)


def test_texel_areas_of_a_uv_sphere_sum_to_its_surface():
    """Random UV charts of a sphere's triangles inside the image: Σ patch areas = Σ triangle areas."""
    rng = np.random.default_rng(3)
    positions = rng.normal(size=(300, 3, 3))
    uv = rng.random((300, 3, 2))
    area, _ = texel_patch_areas(uv, positions, 37, 23)
    surface = 0.5 * np.linalg.norm(np.cross(positions[:, 1] - positions[:, 0], positions[:, 2] - positions[:, 0]),
                                   axis=1).sum()
    assert area.sum() == pytest.approx(surface, rel=1e-9)


def test_flat_water_gives_the_analytic_irradiance_within_its_noise():
    """Sun 30° from vertical on flat water: every floor texel S·cos θᵢ·T; the mean of the runs is
    off by about the noise it claims (the estimate is honest, neither far above nor below)."""
    to_light = sun_to_light(30.0, 40.0)
    vertices, triangles, normals = flat_water()
    tracer = MeshPhotonTracer(vertices, triangles, normals, [floor_receiver()], [], sun(to_light, 2.0), IOR, 16)
    reference = converge(tracer, 1e-9, 1e9, 200_000, min_runs=6, max_runs=6)
    expected = 2.0 * flat_value(to_light)
    actual = rel_l1(reference.irradiance[0], np.full(256, expected))
    claimed = reference.noise["texel"]["rel_l1"]
    assert 0.5 * claimed <= actual <= 2.0 * claimed, (actual, claimed)
    assert np.mean(reference.irradiance[0]) == pytest.approx(expected, rel=3 * claimed / 16)


def test_noise_estimate_shrinks_as_one_over_root_photons():
    """Eight runs of N and of 4N photons: the estimated noise halves (1/√photons), at both filters
    (within the scatter of an estimate from eight runs)."""
    vertices, triangles = grid_mesh(ISSUE_FIELD, ISSUE_EXTENT, 60)
    normals = ISSUE_FIELD.normal(vertices[:, 0], vertices[:, 1])
    tracer = MeshPhotonTracer(vertices, triangles, normals, [floor_receiver()], [], sun(ISSUE_TO_LIGHT), IOR, 32)
    noise = []
    for photons in (100_000, 400_000):
        images = [tracer.irradiance(tracer.trace(photons, seed)) for seed in range(8)]
        noise.append(noise_estimate(images, tracer.patch_area, 32, 32))
    for level in ("texel", "wide"):
        ratio = noise[0][level]["rel_l1"] / noise[1][level]["rel_l1"]
        pair = noise[0][level]["pair_rel_l1"] / noise[1][level]["pair_rel_l1"]
        assert 1.6 <= ratio <= 2.6 and 1.6 <= pair <= 2.6, (level, ratio, pair)


def test_mesh_reference_agrees_with_the_analytic_field_tracer():
    """The issue's waves (foci near the floor) on a 300² mesh with the field's own vertex normals:
    the mesh tracer's mean agrees with tests/reference's analytic tracer within their noise."""
    vertices, triangles = grid_mesh(ISSUE_FIELD, ISSUE_EXTENT, 300)
    normals = ISSUE_FIELD.normal(vertices[:, 0], vertices[:, 1])
    tracer = MeshPhotonTracer(vertices, triangles, normals, [floor_receiver()], [], sun(ISSUE_TO_LIGHT), IOR, 32)
    reference = converge(tracer, 1e-9, 1e9, 600_000, min_runs=4, max_runs=4)
    plane = Plane.horizontal(0.0, -2.0, 2.0, -2.0, 2.0, 32, 32)
    runs = [trace(ISSUE_FIELD, ISSUE_EXTENT, ISSUE_TO_LIGHT, 1.0, IOR, [plane], 1_200_000, seed=s).irradiance[0].ravel()
            for s in (11, 12)]
    analytic = 0.5 * (runs[0] + runs[1])
    noise_analytic = rel_l1(runs[0], runs[1]) / 2.0  # pair rel-L1 / √(2·2) for the mean of two
    noise_mesh = reference.noise["texel"]["rel_l1"]
    assert reference.irradiance[0].max() > 3.0 * reference.irradiance[0].mean()  # real caustics
    difference = rel_l1(reference.irradiance[0], analytic)
    assert difference <= 1.5 * np.hypot(noise_mesh, noise_analytic), (difference, noise_mesh, noise_analytic)


def test_occluders_shadow_above_and_absorb_under_the_water():
    """A box above flat water removes S·T·cos θᵢ·(its shadow's area) from the floor; a box under the
    water absorbs the light that meets it; balance: launched = landed + shadowed + absorbed + escaped."""
    to_light = sun_to_light(20.0, 0.0)
    vertices, triangles, normals = flat_water(z=1.0, half=3.0)
    above = Box([-0.5, -0.4, 1.5], [0.3, 0.4, 1.7])
    below = Box([0.8, -0.3, 0.4], [1.2, 0.3, 0.6])
    occluders = [box_corners(above.lo, above.hi), box_corners(below.lo, below.hi)]
    receiver = floor_receiver(half=3.0)
    free = MeshPhotonTracer(vertices, triangles, normals, [receiver], [], sun(to_light), IOR, 16)
    shaded = MeshPhotonTracer(vertices, triangles, normals, [receiver], occluders, sun(to_light), IOR, 16)
    open_run, run = free.trace(400_000, 1), shaded.trace(400_000, 1)
    per_area = flat_value(to_light)  # W per m² of horizontal plane, above and under flat water
    d, _, _ = snell_refract(to_light, np.array([0.0, 0.0, 1.0]), IOR)
    assert run.shadowed == pytest.approx(per_area * above.projected_area(to_light), rel=0.02)
    assert run.absorbed == pytest.approx(per_area * below.projected_area(-d), rel=0.03)
    assert open_run.landed - run.landed == pytest.approx(run.shadowed + run.absorbed, rel=1e-9, abs=1e-9)
    balance = run.landed + run.shadowed + run.absorbed + run.escaped + run.off_image
    assert balance == pytest.approx(run.launched, rel=1e-12)
    no_shadows = MeshPhotonTracer(vertices, triangles, normals, [receiver], occluders, sun(to_light), IOR, 16,
                                  shadows=False)
    assert no_shadows.trace(400_000, 1).landed == pytest.approx(open_run.landed, rel=1e-12)


def test_point_light_through_flat_water_matches_the_light_model():
    """A point lamp 3 m above flat water: the flux entering the water is Σ over the water of
    I/r²·cos·T, checked by a fine midpoint sum of the same integrand (independent of the photons)."""
    lamp = Light("POINT", np.ones(3), 1000.0, position=np.array([0.3, -0.2, 4.0]))
    vertices, triangles, normals = flat_water(z=1.0, half=2.0)
    tracer = MeshPhotonTracer(vertices, triangles, normals, [floor_receiver()], [], lamp, IOR, 8)
    run = tracer.trace(300_000, 2)
    xs = (np.arange(800) + 0.5) / 800 * 4.0 - 2.0
    gx, gy = np.meshgrid(xs, xs)
    points = np.stack([gx.ravel(), gy.ravel(), np.ones(gx.size)], axis=1)
    offset = lamp.position - points
    r2 = np.sum(offset ** 2, axis=1)
    cos_i = offset[:, 2] / np.sqrt(r2)
    _, _, cos_t = snell_refract(offset / np.sqrt(r2)[:, None], np.array([0.0, 0.0, 1.0]), IOR)
    expected = np.sum(1000.0 / (4 * np.pi) / r2 * cos_i * fresnel_transmittance(cos_i, cos_t, IOR)) * (4.0 / 800) ** 2
    assert run.launched == pytest.approx(expected, rel=2e-3)


def test_smooth_surface_of_a_plane_is_the_plane():
    """PN patches of flat triangles with flat normals: the same points, normals and area vectors."""
    vertices, triangles, normals = flat_water(n=4)
    corners = vertices[triangles]
    rng = np.random.default_rng(0)
    bary = rng.dirichlet(np.ones(3), size=len(triangles))
    x, n, area = pn_patch(corners, normals[triangles], bary)
    assert np.allclose(x, np.einsum("nk,nkj->nj", bary, corners), atol=1e-12)
    assert np.allclose(n / np.linalg.norm(n, axis=1, keepdims=True), [0.0, 0.0, 1.0], atol=1e-12)
    flat = 0.5 * np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    assert np.allclose(area, flat, rtol=1e-6, atol=1e-9)


def test_refinement_departs_from_the_flat_mesh_and_approaches_the_smooth_surface():
    """A coarse 60² mesh of the issue's waves with the field's normals. Against the flat-triangle
    reference (the mesh as Blender renders it) the unrefined beams agree within a few times its
    noise and refinement moves away; against the smooth (PN) reference refinement lowers the error.
    Both are measured numbers of the report's two references, not a property of either method."""
    vertices, triangles = grid_mesh(ISSUE_FIELD, ISSUE_EXTENT, 60)
    normals = ISSUE_FIELD.normal(vertices[:, 0], vertices[:, 1])
    receiver = floor_receiver()
    errors = {}
    for surface in ("flat", "smooth"):
        tracer = MeshPhotonTracer(vertices, triangles, normals, [receiver], [], sun(ISSUE_TO_LIGHT), IOR, 32,
                                  surface=surface)
        reference = converge(tracer, 1e-9, 1e9, 500_000, min_runs=4, max_runs=4)
        for k in (1, 2):
            v, t, n, _ = refine_mesh(vertices, triangles, normals, k)
            beams = build_beams(v, t, n, sun(ISSUE_TO_LIGHT), IOR)
            image = integrate_texels(beams, receiver.uv, receiver.positions, receiver.normals, 32, 32).irradiance
            errors[surface, k] = rel_l1(image, reference.irradiance[0])
        errors[surface, "noise"] = reference.noise["texel"]["rel_l1"]
    assert errors["flat", 1] <= 3.0 * errors["flat", "noise"] + 0.005, errors
    assert errors["flat", 2] > 3.0 * errors["flat", 1], errors
    assert errors["smooth", 2] < 0.6 * errors["smooth", 1], errors

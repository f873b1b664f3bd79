"""Reflected caustics (core/reflection.py) against closed forms and the reflected-photon tracer.

numpy only: the reflected state is baked with the core's exact texel integration
(``reflection.reflected_texels``, what ``pipeline.draw_uv`` runs); tests/test_reflection_pipeline.py
bakes the same state through the pipeline. References: PHYSICS.md's closed form for flat water
(S·R(θᵢ)·(n·(−r))), the independent photon tracer tests/reference/reflected_photons.py (its own
reflection law and Fresnel, no mirror space), and fluxes summed from the mesh's own area vectors.
"""

import numpy as np
import pytest

from addon.core.frame_state import FrameOptions, build_frame_state
from addon.core.light.beams import build_beams
from addon.core.light.lights import Light
from addon.core.light.optics import refract_into_water
from addon.core.light.reflection import (
    MIN_UPWARD,
    bake_reflected,
    flux_split,
    mirror_scene,
    receivers_above_water,
    reflect_off_water,
    reflected_beams,
    reflected_frame_state,
    reflected_rgb,
    reflected_texels,
    reflections_plan,
)
from addon.core.mesh import vertex_normals
from addon.core.receivers.footprints import integrate_texels
from addon.core.scene_data import OccluderMesh, ReceiverMesh, SceneData, WaterMesh
from addon.core.water.water_space import WaterSpace
from helpers import IOR, rel_l1, sun, sun_to_light
from reference.height_fields import WaveField, grid_mesh
from reference.photon_tracer import Plane
from reference.reflected_photons import fresnel_reflectance, trace_reflected

EXTENT = (-1.0, 1.0, -1.0, 1.0)
# Three crossing waves, 1 cm high, 0.5–1.5 m long (slopes ≤ 0.24): reflection doubles the
# normal's tilt, so their reflected foci lie ~0.5–1 m above the water, on the wall below.
WAVES = WaveField([0.01, 0.0075, 0.005], [9.0, -4.0, 12.0], [3.0, 9.0, -6.0], [0.3, 1.1, 2.0])
TILT = 60.0  # sun, degrees from vertical; it stands toward +x, so its light and reflection travel toward −x


def plane_receiver(name, plane):
    """A ``ReceiverMesh`` of a reference ``Plane``: two triangles, uv (0, 0) at the origin, u along
    u_axis, v along v_axis, so texel (i, j) is the plane's bin (j, i)."""
    o, u, v = plane.origin, plane.u_axis * plane.u_size, plane.v_axis * plane.v_size
    corners = np.array([o, o + u, o + u + v, o + v])
    uv = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    tri = np.array([[0, 1, 2], [0, 2, 3]])
    return ReceiverMesh(name, uv[tri], corners[tri], np.broadcast_to(plane.normal, (2, 3, 3)).copy())


def water_scene(field, n, light, receivers, occluders=()):
    vertices, triangles = grid_mesh(field, EXTENT, n)
    water = WaterMesh("water", vertices, triangles, vertex_normals(vertices, triangles))
    return SceneData(WaterSpace(np.zeros(3), np.eye(3)), water, list(receivers), light, IOR,
                     occluders=list(occluders))


def bake(state, index, size):
    return reflected_texels(state, index, size).irradiance.reshape(size, size)


# ---------------------------------------------------------------------------------------- optics
def test_reflectance_and_direction_against_independent_fresnel():
    """R(θᵢ) equals the reference's own Fresnel reflectance (0°–90°) to 1e-12, R(0) = ((η−1)/(η+1))²,
    R(90°) = 1, R + T = 1 with optics.refract_into_water; r is the mirror image of −l about n
    (r·n = l·n, r + l ∥ n) and unit."""
    angles = np.radians(np.linspace(0.0, 90.0, 181))
    to_light = np.stack([np.sin(angles), np.zeros_like(angles), np.cos(angles)], axis=1)
    normals = np.broadcast_to([0.0, 0.0, 1.0], to_light.shape)
    r = reflect_off_water(to_light, normals, IOR)
    assert np.allclose(r.reflectance, fresnel_reflectance(np.cos(angles), IOR), rtol=0, atol=1e-12)
    assert r.reflectance[0] == pytest.approx(((IOR - 1) / (IOR + 1)) ** 2, rel=1e-12)
    assert r.reflectance[-1] == pytest.approx(1.0, abs=1e-12)
    assert np.allclose(r.reflectance + refract_into_water(to_light, normals, IOR).transmittance, 1.0, atol=1e-14)
    rng = np.random.default_rng(5)
    n = rng.normal(size=(200, 3)) * [0.3, 0.3, 0.0] + [0.0, 0.0, 1.0]
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    lit = np.broadcast_to(sun_to_light(40.0, 20.0), n.shape)
    rr = reflect_off_water(lit, n, IOR).directions
    assert np.allclose(np.linalg.norm(rr, axis=1), 1.0)
    assert np.allclose(np.sum(rr * n, axis=1), np.sum(lit * n, axis=1))
    assert np.allclose(np.cross(rr + lit, n), 0.0, atol=1e-12)


# ---------------------------------------------------------------------------------- flat water
def test_flat_water_wall_matches_closed_form():
    """Flat water, sun 60° from vertical, a vertical wall above the water facing the reflected light
    (x = −1.5, normal +x, from 1.5 m under the water to 1.5 m above): every texel within 1% of
    S·R(60°)·(n·(−r)) times the share of its patch inside the band the reflected light reaches
    (z from 0.5·cot 60° to 2.5·cot 60°: the water spans x ∈ [−1, 1]); texels below the water
    line get no reflected light, and the transmitted state (core.frame_state) none above it."""
    strength, size = 3.0, 64
    wall = Plane.vertical_x(-1.5, -0.5, 0.5, -1.5, 1.5, size, size, facing=1)
    data = water_scene(WaveField.flat(), 33, sun(sun_to_light(TILT), strength), [plane_receiver("wall", wall)])
    image = bake(reflected_frame_state(data), 0, size)
    cot = 1.0 / np.tan(np.radians(TILT))
    z = np.linspace(-1.5, 1.5, size + 1)
    share = np.clip(np.minimum(z[1:], 2.5 * cot) - np.maximum(z[:-1], 0.5 * cot), 0.0, None) / (z[1] - z[0])
    expected = strength * fresnel_reflectance(np.cos(np.radians(TILT)), IOR) * np.sin(np.radians(TILT))
    assert np.abs(image - expected * share[:, None]).max() <= 0.01 * expected
    assert image[share > 0.999].min() >= 0.99 * expected
    assert np.all(image[z[1:] <= 0.0] == 0.0)
    transmitted = build_frame_state(data, FrameOptions(normals="mesh", shadows=False), 0)
    below = integrate_texels(transmitted.beams, data.receivers[0].uv, data.receivers[0].positions,
                             data.receivers[0].normals, size, size).irradiance.reshape(size, size)
    assert below[z[:-1] < -0.01].max() > 0.0  # it lights the part under the water
    assert np.all(below[z[:-1] >= 0.0] == 0.0)


def test_rgb_colour_and_receiver_order_kept():
    """``reflected_rgb`` is the per-colour bake times the light's colour (``bake_reflected`` of the
    SceneData the same), and the mirrored state keeps
    the receivers in order (a floor under the water first, unreachable: zeros; the wall second)."""
    wall = Plane.vertical_x(-1.5, -0.5, 0.5, 0.0, 1.5, 16, 16, facing=1)
    floor = Plane.horizontal(-1.0, -1.0, 1.0, -1.0, 1.0, 16, 16)
    light = sun(sun_to_light(TILT), 2.0, colour=(1.0, 0.5, 0.25))
    data = water_scene(WaveField.flat(), 9, light, [plane_receiver("floor", floor), plane_receiver("wall", wall)])
    state = reflected_frame_state(data)
    assert [r.name for r in state.receivers] == ["floor", "wall"]
    assert receivers_above_water(data) == [1]
    rgb = reflected_rgb(state, 1, 16)
    assert np.allclose(rgb, bake(state, 1, 16)[..., None] * [1.0, 0.5, 0.25])
    assert rgb.max() > 0.0 and not reflected_rgb(state, 0, 16).any()
    assert np.array_equal(bake_reflected(data, 1, 16), rgb)  # from the SceneData: the same state built


def test_downward_wound_water_gives_the_same_beams():
    """Water faces and normals wound downward (as build_beams accepts) give the same reflected beams."""
    light = sun(sun_to_light(TILT, 15.0))
    vertices, triangles = grid_mesh(WAVES, EXTENT, 40)
    normals = vertex_normals(vertices, triangles)
    up = reflected_beams(vertices, triangles, normals, light, IOR)
    down = reflected_beams(vertices, triangles[:, ::-1], -normals, light, IOR)
    assert len(up) == len(down) == len(triangles)
    assert np.allclose(np.sort(up.power), np.sort(down.power), rtol=1e-12)
    assert up.power.sum() == pytest.approx(down.power.sum(), rel=1e-12)
    assert np.all(up.directions[:, :, 2] < -MIN_UPWARD)  # mirror space: going down


# --------------------------------------------------------------------------------------- energy
def test_transmitted_plus_reflected_is_incident_per_beam_and_in_total():
    """Per triangle of a wavy mesh, Φ_t + Φ_r = S·max(0, l·A) (A from the mesh's own corners) to
    1e-12; build_beams' Φ and reflected_beams' Φ_r are those parts; in total Σ Φ_t + Σ Φ_r =
    S·l·Σ A, and the reflected share Σ Φ_r / incident agrees with the photon tracer's independent
    integral of S·R·max(0, l·n)/n_z within 0.2%."""
    to_light = sun_to_light(TILT, 15.0)
    light = sun(to_light, 2.5)
    vertices, triangles = grid_mesh(WAVES, EXTENT, 120)
    normals = vertex_normals(vertices, triangles)
    p = vertices[triangles]
    area = 0.5 * np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    incident = 2.5 * np.maximum(area @ to_light, 0.0)
    split = flux_split(vertices, triangles, normals, light, IOR)
    assert np.allclose(split.incident, incident, rtol=1e-12, atol=0)
    assert np.allclose(split.transmitted + split.reflected, incident, rtol=1e-12, atol=0)
    transmitted = build_beams(vertices, triangles, normals, light, IOR)
    reflected = reflected_beams(vertices, triangles, normals, light, IOR)
    assert len(transmitted) == len(reflected) == len(triangles)  # gentle waves: every beam kept
    assert np.allclose(transmitted.power, split.transmitted, rtol=1e-12)
    assert np.allclose(reflected.power, split.reflected, rtol=1e-12)
    total = 2.5 * float(area.sum(axis=0) @ to_light)
    assert transmitted.power.sum() + reflected.power.sum() == pytest.approx(total, rel=1e-12)
    photons = trace_reflected(WAVES, EXTENT, to_light, 2.5, IOR, [], 1_000_000, seed=2)
    assert photons.flux_reflected / photons.flux_incident == pytest.approx(reflected.power.sum() / total, rel=2e-3)


def test_reflected_flux_all_lands_on_a_large_ceiling():
    """Every reflected beam's flux lands on a ceiling 0.6 m above wavy water that catches all of it
    (through the foci): ∫E dA over the bake = Σ Φ_r within 1e-9 (exact footprints, no cap). Shadows
    off: the ceiling would shade the water from the sun."""
    light = sun(sun_to_light(30.0, 10.0))
    ceiling = Plane((-3.0, 3.0, 0.6), (1.0, 0.0, 0.0), (0.0, -1.0, 0.0), 6.0, 6.0, 8, 8)  # normal −z, facing down
    data = water_scene(WAVES, 60, light, [plane_receiver("ceiling", ceiling)])
    state = reflected_frame_state(data, shadows=False)
    result = reflected_texels(state, 0, 64)
    assert len(state.beams) == 2 * 59 * 59
    assert result.flux == pytest.approx(state.beams.power.sum(), rel=1e-9)
    assert (result.irradiance * result.patch_area).sum() == pytest.approx(result.flux, rel=1e-12)


# ---------------------------------------------------------------------------------------- waves
@pytest.fixture(scope="module")
def wavy_wall():
    wall = Plane.vertical_x(-1.2, -0.5, 0.5, 0.3, 1.2, 128, 128, facing=1)
    photons = trace_reflected(WAVES, EXTENT, sun_to_light(TILT), 1.0, IOR, [wall], 8_000_000, seed=3)
    return wall, photons


def test_waves_on_a_wall_match_reflected_photons(wavy_wall):
    """Wavy water, sun 60°, a wall above the water facing the reflected light: the 300² mesh's bake at
    128² texels within 5% rel-L1 of 8·10⁶ stratified reflected photons binned alike (their own
    noise: ≈ 2.2%, from two seeds 3.1% apart); the reference shows focused light (max/mean > 5), and
    the flux on the wall agrees within 1%."""
    wall, photons = wavy_wall
    reference = photons.irradiance[0]
    assert reference.max() / reference.mean() > 5.0
    data = water_scene(WAVES, 300, sun(sun_to_light(TILT)), [plane_receiver("wall", wall)])
    image = bake(reflected_frame_state(data), 0, 128)
    assert rel_l1(image, reference) <= 0.05
    assert image.sum() == pytest.approx(reference.sum(), rel=0.01)
    assert photons.flux_into_water == 0.0


# ------------------------------------------------------------------------------ edges and limits
@pytest.mark.parametrize("tilt", [85.0, 89.9, 90.0, 95.0, 180.0])
def test_grazing_sun_and_light_below_the_horizon_stay_finite(tilt):
    """A sun at 85°–89.9° (R → 1), on the horizon, below it and straight below the water: finite
    reflectances, beams and bakes (no inf/NaN), R ≤ 1; light at or below the horizon reflects
    nothing. At 85° the flat-water wall still gets S·R(85°)·sin 85° where lit (within 1%)."""
    to_light = sun_to_light(tilt)
    r = reflect_off_water(to_light[None], np.array([[0.0, 0.0, 1.0]]), IOR)
    assert np.all(np.isfinite(r.directions)) and 0.0 <= r.reflectance[0] <= 1.0
    wall = Plane.vertical_x(-1.5, -0.5, 0.5, -0.2, 0.4, 32, 32, facing=1)
    for field in (WaveField.flat(), WAVES):
        data = water_scene(field, 33, sun(to_light), [plane_receiver("wall", wall)])
        beams = reflected_beams(data.water.vertices, data.water.triangles, data.water.normals, data.light, IOR)
        assert np.all(np.isfinite(beams.power)) and np.all(np.isfinite(beams.directions))
        assert np.all(np.isfinite(beams.flat_direction)) and beams.flat_direction[2] < 0.0
        image = bake(reflected_frame_state(data), 0, 32)
        assert np.all(np.isfinite(image))
        if tilt > 90.0:
            assert len(beams) == 0 and not image.any()
    if tilt == 85.0:
        expected = fresnel_reflectance(np.cos(np.radians(tilt)), IOR) * np.sin(np.radians(tilt))
        flat = bake(reflected_frame_state(water_scene(WaveField.flat(), 33, sun(to_light),
                                                      [plane_receiver("wall", wall)])), 0, 32)
        lit = flat[flat > 0.0]
        assert expected > 0.5 and lit.max() == pytest.approx(expected, rel=0.01)


def test_lamp_under_the_water_reflects_nothing():
    """A point lamp below the water (every vertex sees it from below the horizon): no beams, zeros."""
    lamp = Light("POINT", np.ones(3), 100.0, position=np.array([0.0, 0.0, -1.0]))
    wall = Plane.vertical_x(-1.5, -0.5, 0.5, 0.0, 1.0, 8, 8, facing=1)
    state = reflected_frame_state(water_scene(WAVES, 20, lamp, [plane_receiver("wall", wall)]))
    assert len(state.beams) == 0 and not bake(state, 0, 8).any()


def test_occluder_above_the_water_shadows_the_reflection():
    """A board 0.6 m above flat water between it and the wall (x ∈ [−1.45, −1.2]) casts a reflected
    shadow (``shadows.refracted_reach`` in mirror space; the sun's own shadow on the water is left
    out with light_weights = 1): the wall gets nothing in the band where the board's mirror image
    cuts the rays (closed form, less one beam footprint each side), the same light elsewhere, and
    nowhere more."""
    size = 64
    wall = Plane.vertical_x(-1.5, -0.5, 0.5, 0.0, 1.5, size, size, facing=1)
    board = np.array([[-1.45, -2.0, 0.6], [-1.2, -2.0, 0.6], [-1.2, 2.0, 0.6], [-1.45, 2.0, 0.6]])
    occluder = OccluderMesh("board", board, np.array([[0, 1, 2], [0, 2, 3]]))
    light = sun(sun_to_light(TILT))
    plain_data = water_scene(WaveField.flat(), 129, light, [plane_receiver("wall", wall)])
    data = water_scene(WaveField.flat(), 129, light, [plane_receiver("wall", wall)], [occluder])
    ones = np.ones(len(data.water.vertices))
    plain = bake(reflected_frame_state(plain_data, light_weights=ones), 0, size)
    state = reflected_frame_state(data, light_weights=ones)
    assert state.reach is not None
    shadowed = bake(state, 0, size)
    assert np.all(shadowed <= plain * (1 + 1e-12))
    # Rays cross 0.6 m at x ∈ [−1.45, −1.2] and reach the wall (x = −1.5) 0.05–0.3 m further on,
    # 0.05·cot 60° to 0.3·cot 60° higher.
    cot = 1.0 / np.tan(np.radians(TILT))
    lo, hi, margin = 0.6 + 0.05 * cot, 0.6 + 0.3 * cot, 0.01
    z = np.linspace(0.0, 1.5, size + 1)
    inside = (z[:-1] >= lo + margin) & (z[1:] <= hi - margin)
    outside = (z[1:] <= lo - margin) | (z[:-1] >= hi + margin)
    assert inside.sum() >= 4 and np.all(shadowed[inside] == 0.0) and plain[inside].min() > 0.0
    assert np.allclose(shadowed[outside], plain[outside], rtol=1e-12)
    assert plain[outside].max() > 0.0


def test_mirror_scene_keeps_geometry():
    """Mirrored receivers: z negated, corners reversed (uv with them), area vectors on the normals' side."""
    wall = Plane.vertical_x(-1.5, -0.5, 0.5, 0.0, 1.5, 4, 4, facing=1)
    tilted = ReceiverMesh("tilted", np.array([[[0, 0], [1, 0], [0, 1.0]]]),
                          np.array([[[0.0, 0.0, 1.0], [1.0, 0.0, 1.2], [0.0, 1.0, 1.1]]]),
                          np.array([[[0.0, -0.2, -1.0]] * 3]) / np.hypot(0.2, 1.0))
    data = water_scene(WaveField.flat(), 5, sun(sun_to_light(TILT)), [plane_receiver("wall", wall), tilted])
    for real, mirrored in zip(data.receivers, mirror_scene(data).receivers):
        assert np.allclose(mirrored.positions[:, ::-1] * [1, 1, -1], real.positions)
        assert np.allclose(mirrored.uv[:, ::-1], real.uv)
        for mesh in (real, mirrored):
            p = mesh.positions
            area = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
            orient = np.sign(np.sum(area * mesh.normals.sum(axis=1), axis=1))
            assert np.all(orient == np.sign(np.sum(np.cross(real.positions[:, 1] - real.positions[:, 0],
                                                            real.positions[:, 2] - real.positions[:, 0])
                                                   * real.normals.sum(axis=1), axis=1)))


def test_planner_skips_reflections_that_reach_no_receiver():
    """``reflections_plan``: off, a sun below the horizon, or only receivers under the water's lowest
    point: skipped (and why); a wall above the water: run, naming it."""
    floor = plane_receiver("floor", Plane.horizontal(-1.0, -1.0, 1.0, -1.0, 1.0, 4, 4))
    wall = plane_receiver("wall", Plane.vertical_x(-1.5, -0.5, 0.5, -0.5, 1.0, 4, 4, facing=1))
    light = sun(sun_to_light(TILT))
    assert reflections_plan(water_scene(WAVES, 9, light, [floor, wall])) == (True, "receivers above the water: wall")
    assert reflections_plan(water_scene(WAVES, 9, light, [floor, wall]), enabled=False)[0] is False
    run, why = reflections_plan(water_scene(WAVES, 9, light, [floor]))
    assert not run and "no receiver" in why
    run, why = reflections_plan(water_scene(WAVES, 9, sun(sun_to_light(100.0)), [floor, wall]))
    assert not run and "horizon" in why


def test_next_frame_reuses_the_hierarchy_and_bakes_the_same():
    """A second frame (the waves moved) with ``previous``: the hierarchy object is reused and the bake
    equals a fresh state's to 1e-12."""
    wall = plane_receiver("wall", Plane.vertical_x(-1.2, -0.5, 0.5, 0.3, 1.2, 32, 32, facing=1))
    light = sun(sun_to_light(TILT))
    first = reflected_frame_state(water_scene(WAVES, 60, light, [wall]))
    moved = WaveField(WAVES.amplitudes, WAVES.kx, WAVES.ky, WAVES.phases + 0.4)
    second = reflected_frame_state(water_scene(moved, 60, light, [wall]), previous=first)
    fresh = reflected_frame_state(water_scene(moved, 60, light, [wall]))
    assert second.hierarchy is first.hierarchy and fresh.hierarchy is not first.hierarchy
    assert np.allclose(bake(second, 0, 32), bake(fresh, 0, 32), rtol=1e-12, atol=0)


def convergence_table(sizes=(150, 300, 600), photons=16_000_000):
    """Print rel-L1 of the wavy-wall bake (128²) against 2 × ``photons`` reflected photons for each
    water mesh size (docs/reflections.md): ``PYTHONPATH=.:tests .venv/bin/python -c
    "import test_reflection as t; t.convergence_table()"``."""
    import time

    wall = Plane.vertical_x(-1.2, -0.5, 0.5, 0.3, 1.2, 128, 128, facing=1)
    runs = [trace_reflected(WAVES, EXTENT, sun_to_light(TILT), 1.0, IOR, [wall], photons, seed=s).irradiance[0]
            for s in (3, 4)]
    reference = 0.5 * (runs[0] + runs[1])
    spread = rel_l1(runs[0], runs[1])
    print(f"photons: seed-to-seed rel-L1 {spread:.4f}, max/mean {reference.max() / reference.mean():.1f}")
    for n in sizes:
        started = time.perf_counter()
        state = reflected_frame_state(water_scene(WAVES, n, sun(sun_to_light(TILT)), [plane_receiver("wall", wall)]))
        built = time.perf_counter()
        image = bake(state, 0, 128)
        print(f"{n}²: rel-L1 {rel_l1(image, reference):.4f}, flux ratio {image.sum() / reference.sum():.5f}, "
              f"state {built - started:.2f} s, bake {time.perf_counter() - built:.2f} s")



def test_point_lamp_over_flat_water_matches_its_mirror_image():
    """A point lamp (power P, I = P/4π) 0.8 m above flat water: on a wall above the water the reflected
    light is that of the lamp's mirror image P' 0.8 m below, I·R(θ)·(N·(−r̂))/|x − P'|² with r̂ along
    x − P' and cos θ = r̂.z (the image law; every wall point's ray crosses the water inside it). 32²
    texels (each against the mean of 4×4 closed-form samples over it) within 1% with a 193² water
    mesh (measured 0.30%; 97²: 1.5%, 49²: 4.5%: the first-order footprints of diverging beams on a
    tilted plane), the wall's flux within 0.1%: per-vertex light directions and 1/r²."""
    power, lamp = 40.0, np.array([0.3, 0.0, 0.8])
    light = Light("POINT", np.ones(3), power, position=lamp)
    size, sub = 32, 4
    wall = Plane.vertical_x(-1.5, -0.5, 0.5, 0.4, 1.0, size, size, facing=1)
    state = reflected_frame_state(water_scene(WaveField.flat(), 193, light, [plane_receiver("wall", wall)]))
    image = bake(state, 0, size)
    f = (np.arange(size * sub) + 0.5) / (size * sub)
    s, r = np.meshgrid(f * wall.u_size, f * wall.v_size)
    x = wall.origin + s[..., None] * wall.u_axis + r[..., None] * wall.v_axis
    offset = x - lamp * [1.0, 1.0, -1.0]
    distance = np.linalg.norm(offset, axis=-1)
    ray = offset / distance[..., None]
    crossing = lamp[:2] * [1.0, 1.0] + ray[..., :2] * (0.8 / ray[..., 2:3])
    assert np.all(np.abs(crossing) <= 1.0)
    closed = power / (4 * np.pi) * fresnel_reflectance(ray[..., 2], IOR) * (-ray @ wall.normal) / distance**2
    expected = closed.reshape(size, sub, size, sub).mean(axis=(1, 3))
    assert np.abs(image / expected - 1.0).max() <= 0.01
    assert image.sum() == pytest.approx(expected.sum(), rel=1e-3)


def test_on_waves_each_side_of_the_water_line_gets_its_own_light():
    """A wall crossing wavy water: reflected light only on texels reaching above the water's lowest
    point, refracted light only on texels reaching below its highest point (each ray lands on its
    own side of the water point it left); both sides lit."""
    size = 64
    wall = Plane.vertical_x(-1.3, -0.5, 0.5, -0.5, 0.5, size, size, facing=1)
    data = water_scene(WAVES, 120, sun(sun_to_light(TILT)), [plane_receiver("wall", wall)])
    low, high = data.water.vertices[:, 2].min(), data.water.vertices[:, 2].max()
    reflected = bake(reflected_frame_state(data, shadows=False), 0, size)
    transmitted = build_frame_state(data, FrameOptions(normals="mesh", shadows=False), 0)
    r = data.receivers[0]
    refracted = integrate_texels(transmitted.beams, r.uv, r.positions, r.normals, size, size).irradiance
    refracted = refracted.reshape(size, size)
    z = np.linspace(-0.5, 0.5, size + 1)
    assert reflected.max() > 0.0 and refracted.max() > 0.0
    assert reflected[z[1:] < low].max() <= 1e-12 * reflected.max()
    assert refracted[z[:-1] > high].max() <= 1e-12 * refracted.max()


def test_a_wall_standing_at_the_waters_edge_lights_both_sides_to_the_water_line():
    """A pool's wall: its foot on the water's edge (x = −1, the water's last vertices on its plane to
    float32 rounding),
    facing +x from 0.5 m under to 0.5 m over flat water, casting shadows (as the demo pool's walls).
    The light's visibility rays from the water vertices on its plane must not stop at the wall they
    start on (the sun is on the water's side), so every texel above the water is within 1% of
    S·R(60°)·sin 60° and every texel below within 1% of S·cos θᵢ·T·(n·(−d))/|d.z| right to the water
    line (no dark band: the water reaches the wall); the state records the rays it cast."""
    size, strength = 64, 2.0
    # Turned 2 µrad about z, as Blender's float32 transforms leave a wall standing on the water's last
    # vertices: its foot runs from 1 µm past them (y = −0.5) to 1 µm before them (y = 0.5).
    o, u, v = np.array([-1.0 - 1e-6, -0.5, -0.5]), np.array([2e-6, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
    corners = np.array([o, o + u, o + u + v, o + v])[np.array([[0, 1, 2], [0, 2, 3]])]
    uv = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])[np.array([[0, 1, 2], [0, 2, 3]])]
    normal = np.cross(u, v) / np.linalg.norm(np.cross(u, v))  # ≈ +x, into the water
    wall = ReceiverMesh("wall", uv, corners, np.broadcast_to(normal, (2, 3, 3)).copy())
    data = water_scene(WaveField.flat(), 33, sun(sun_to_light(TILT), strength), [wall])
    reflected = reflected_frame_state(data)
    transmitted = build_frame_state(data, FrameOptions(normals="mesh"), 0)
    assert isinstance(reflected.passes["light_visibility"], dict)  # the wall was in the light's way: rays cast
    r = data.receivers[0]
    below = integrate_texels(transmitted.beams, r.uv, r.positions, r.normals, size, size).irradiance
    total = bake(reflected, 0, size) + below.reshape(size, size)
    cos_i, sin_i = np.cos(np.radians(TILT)), np.sin(np.radians(TILT))
    reflectance, sin_t = fresnel_reflectance(cos_i, IOR), sin_i / IOR  # the reference's Fresnel, Snell's law
    e_above = strength * reflectance * sin_i
    e_below = strength * cos_i * (1.0 - reflectance) * sin_t / np.sqrt(1.0 - sin_t * sin_t)
    z = np.linspace(-0.5, 0.5, size + 1)
    assert np.allclose(total[z[:-1] >= 0.0], e_above, rtol=0.01)
    assert np.allclose(total[z[1:] <= 0.0], e_below, rtol=0.01)

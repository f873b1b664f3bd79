"""Shadowed caustics (addon/core/occlusion/shadows.py) against the photon tracer with analytic occluders.

References: ``tests/reference`` (its own ray–box and ray–sphere code, exact per-photon refraction
on the analytic height field), closed-form shadow outlines on flat water, exact ray casting along
d_flat for the shadow map, and brute-force leaf ratios for the culling. The beams use grid meshes
of the same height fields, the occluders triangle meshes of the same solids.

Deficit images: a trace with occluders and one without, with the same seed, launch the same
photons, so their difference is exactly the light the occluders take away (no photon noise
outside the shadows); the beams' deficit is E_free − E_shadowed.
"""

import numpy as np
import pytest
from test_photon_reference import (
    _box_corners,
    _convex_hull,
    _hull_area,
    _project_to_plane,
    _refracted,
    _signed_distance_to_hull,
)
from test_raycast import icosphere

from addon.core.light.beams import build_beams
from addon.core.light.hierarchy import BeamHierarchy
from addon.core.light.lights import Light
from addon.core.mesh import vertex_normals
from addon.core.occlusion import shadows
from addon.core.occlusion.raycast import TriangleBVH
from addon.core.occlusion.shadows import UnderwaterShadowMap, vertex_light_visibility
from addon.core.receivers.cpu_irradiance import irradiance_at_points
from addon.core.scene_data import OccluderMesh, WaterMesh
from helpers import IOR, plane_bin_average, rel_l1, sun, sun_to_light
from reference.height_fields import WaveField, grid_mesh
from reference.occluders import Box, Sphere, first_hit_t
from reference.photon_tracer import Plane, trace

TILT, AZIMUTH = 25.0, 30.0
TO_LIGHT = sun_to_light(TILT, AZIMUTH)
LIGHT = sun(TO_LIGHT)
D_FLAT = _refracted(TILT, AZIMUTH)  # the tests' own Snell, angle form
# Waves 0.6–1.5 m long, slopes ≲ 0.12 (floor irradiance 0.4–2.8× its mean at 1 m).
FIELD = WaveField([0.012, 0.009, 0.006], [9.0, -4.0, 12.0], [3.0, 9.0, -6.0], [0.3, 1.1, 2.0])
EXTENT = (-1.6, 2.0, -1.6, 1.9)  # all the water whose light can reach the floor below
FLOOR_Z = -1.0
FLOOR = Plane.horizontal(FLOOR_Z, -1.5, 1.5, -1.5, 1.5, 128, 128)  # 3 m floor, 2.3 cm bins
MESH = 240  # water vertices per side: 1.5 cm triangles
BOX = Box((-0.3, -0.2, 0.5), (0.3, 0.3, 0.7))  # 0.5 m above the water
SPHERE = Sphere((0.2, -0.1, -0.6), 0.2)  # centre 0.6 m under it
PHOTONS = 10_000_000


def box_mesh(lo, hi, name="box"):
    """The 12 triangles of an axis-aligned box as an ``OccluderMesh``."""
    c = _box_corners(np.asarray(lo, float), np.asarray(hi, float))  # index 4i + 2j + k
    faces = np.array([[0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5]])
    return OccluderMesh(name, c, faces)


def floor_triangles(z, half=4.0):
    return np.array([[[-half, -half, z], [half, -half, z], [half, half, z]],
                     [[-half, -half, z], [half, half, z], [-half, half, z]]])


def coarse(image, factor=4):
    """Bin means of factor × factor blocks: 128² → 32² (the same flux per area)."""
    n = image.shape[0] // factor
    return image.reshape(n, factor, n, factor).mean(axis=(1, 3))


def water(field=FIELD, extent=EXTENT, n=MESH):
    vertices, triangles = grid_mesh(field, extent, n)
    return WaterMesh("water", vertices, triangles, vertex_normals(vertices, triangles))


def beams_of(w, weights=None, light=LIGHT):
    return build_beams(w.vertices, w.triangles, w.normals, light, IOR, light_weights=weights)


@pytest.fixture(scope="module")
def wavy():
    """Photons on the wavy scene without occluders, the water mesh and its unshadowed floor."""
    w = water()
    free = trace(FIELD, EXTENT, TO_LIGHT, 1.0, IOR, [FLOOR], PHOTONS, seed=1)
    beams = beams_of(w)
    return w, free, beams, plane_bin_average(beams, FLOOR, 2)


# ----------------------------------------------------------------------------- skip test
def test_no_occluder_means_visibility_one_and_no_ray(monkeypatch):
    """No occluder, one beside the pool, one under the water: the skip test says False, the
    visibility is all ones, and no ray is cast (the BVH is never built: it would raise)."""
    w = water(WaveField.flat(), (-1, 1, -1, 1), 21)

    def refuse(*args, **kwargs):
        raise AssertionError("a ray was cast")

    monkeypatch.setattr(shadows, "TriangleBVH", refuse)
    beside = box_mesh((3.0, -0.2, 0.2), (3.5, 0.2, 0.6))  # the sun at 25° throws it towards −x, away
    under = box_mesh((-0.2, -0.2, -0.8), (0.2, 0.2, -0.4))
    for occluders in ([], [beside], [under], [beside, under]):
        stats = {}
        vis = vertex_light_visibility(w.vertices, LIGHT, occluders, stats)
        assert not shadows.occluders_overlap_water_in_light_space(w.vertices, occluders, LIGHT)
        np.testing.assert_array_equal(vis, np.ones(len(w.vertices)))
        assert stats["rays"] == 0 and stats["overlapping"] == 0


def test_skip_test_in_light_space():
    """Sun: an occluder over the water overlaps, one whose shadow falls beside it does not, one
    under the water does not (it is not between the sun and the water). Point lamp: a box between
    lamp and water overlaps, one beyond the lamp's view of the water does not, one behind the
    lamp is kept (conservative), one farther than all the water does not."""
    w = water(WaveField.flat(), (-1, 1, -1, 1), 11).vertices
    over = box_mesh((-0.2, -0.2, 0.3), (0.2, 0.2, 0.5))
    aside = box_mesh((-3.0, 2.5, 0.3), (-2.5, 3.0, 0.5))
    under = box_mesh((-0.2, -0.2, -0.9), (0.2, 0.2, -0.5))
    assert shadows.occluder_overlaps(w, [over, aside, under], LIGHT).tolist() == [True, False, False]
    lamp = Light("POINT", np.ones(3), 100.0, position=np.array([0.0, 0.0, 3.0]))
    between = box_mesh((-0.1, -0.1, 1.0), (0.1, 0.1, 1.2))
    outside = box_mesh((3.0, 3.0, 1.0), (3.2, 3.2, 1.2))  # seen from the lamp, well beside the water
    behind = box_mesh((-0.1, -0.1, 3.5), (0.1, 0.1, 3.7))
    beyond = box_mesh((-0.1, -0.1, -3.0), (0.1, 0.1, -2.8))
    got = shadows.occluder_overlaps(w, [between, outside, behind, beyond], lamp)
    assert got.tolist() == [True, False, True, False]


# ----------------------------------------------------------------------------- above the water
def test_visibility_is_the_analytic_shadow():
    """Flat water 81²: under a sun, a vertex is shadowed iff its ray towards the sun meets the
    box (the reference tracer's own slab test); under a point lamp and a spot, iff the segment to
    the lamp does. Every vertex agrees except those on the outline (where moving the vertex by
    10⁻⁷ m changes the reference's answer)."""
    w = water(WaveField.flat(), (-1, 1, -1, 1), 81)
    lo, hi = np.array([-0.35, -0.25, 0.3]), np.array([0.3, 0.3, 0.5])
    ref_box = Box(lo, hi)
    occluders = [box_mesh(lo, hi)]
    x = w.vertices
    lamps = (LIGHT, Light("POINT", np.ones(3), 50.0, position=np.array([0.4, 0.2, 1.5])),
             Light("SPOT", np.ones(3), 50.0, direction=np.array([0.0, 0.0, -1.0]),
                   position=np.array([-0.3, 0.1, 1.2]), spot_size=2.0))
    for lamp in lamps:
        def shadowed(points, lamp=lamp):
            if lamp.kind == "SUN":
                return np.isfinite(first_hit_t(ref_box, points, np.broadcast_to(TO_LIGHT, points.shape), 0.0))
            return first_hit_t(ref_box, points, lamp.position - points, 0.0) < 1.0
        truth = shadowed(x)
        outline = np.zeros(len(x), dtype=bool)
        for step in ((1e-7, 0, 0), (-1e-7, 0, 0), (0, 1e-7, 0), (0, -1e-7, 0)):
            outline |= shadowed(x + np.array(step)) != truth
        vis = vertex_light_visibility(x, lamp, occluders)
        assert truth.sum() > 100 and outline.sum() < 0.03 * len(x)
        np.testing.assert_array_equal((vis == 0.0)[~outline], truth[~outline])


def _edge_profile(beams, free_beams, corners, depth, half_width, rng):
    """(distance, lit fraction) of floor points against their signed distance (m) from the box's
    shadow outline carried down along d_flat (flat water: the floor shadow is the water's)."""
    pts = np.column_stack([rng.uniform(-0.9, 0.9, (300_000, 2)), np.full(300_000, depth)])
    dist = _signed_distance_to_hull(_project_to_plane(pts, D_FLAT, 0.0), corners)
    sel = np.abs(dist) < half_width
    pts, dist = pts[sel], dist[sel]
    up = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    return dist, irradiance_at_points(beams, pts, up)[:, 0] / irradiance_at_points(free_beams, pts, up)[:, 0]


def test_shadow_edge_is_smoothed_over_one_water_triangle():
    """Flat water, a box above: the reference's floor shadow is sharp (the flux of 5 mm bins
    across its edge jumps within one bin); the beams' lit fraction rises over a ramp whose 10–90%
    width is 1.2–1.7 grid spacings h (1.42 h, 1.32 h, 1.45 h measured for h = 5, 2.5, 1.25 cm),
    centred on the true outline within 0.2 h. The light the box takes away equals the
    reference's S·cos θᵢ·T·(shadow area) within h·P/(2A), the outline P displaced by half a
    triangle over the shadow's area A (15%, 7.5%, 3.7%; measured −3.4%, −0.2%, −0.2%)."""
    rng = np.random.default_rng(7)
    lo, hi = np.array([-0.35, -0.25, 0.5]), np.array([0.3, 0.3, 0.7])
    corners = _project_to_plane(_box_corners(lo, hi), TO_LIGHT)
    ref = trace(WaveField.flat(), (-1, 1, -1, 1), TO_LIGHT, 1.0, IOR, [], 2_000_000, seed=2, occluders=[Box(lo, hi)])
    hull = _convex_hull(corners)
    perimeter = np.linalg.norm(np.roll(hull, -1, axis=0) - hull, axis=1).sum()
    for n in (41, 81, 161):
        h = 2.0 / (n - 1)
        w = water(WaveField.flat(), (-1, 1, -1, 1), n)
        vis = vertex_light_visibility(w.vertices, LIGHT, [box_mesh(lo, hi)])
        free, shadowed = beams_of(w), beams_of(w, vis)
        taken = free.power.sum() - shadowed.power.sum()
        assert taken == pytest.approx(ref.flux_shadowed, rel=h * perimeter / (2 * _hull_area(corners)))
        dist, lit = _edge_profile(shadowed, free, corners, -0.5, 4 * h, rng)
        edges = np.linspace(-4 * h, 4 * h, 33)
        which = np.digitize(dist, edges) - 1
        profile = np.array([lit[which == k].mean() for k in range(32)])
        centres = 0.5 * (edges[1:] + edges[:-1])
        assert np.all(np.diff(profile) > -0.02)  # monotone up to sampling
        w10, w50, w90 = np.interp([0.1, 0.5, 0.9], profile, centres)
        assert 1.2 * h < w90 - w10 < 1.7 * h, (n, (w90 - w10) / h)
        assert abs(w50) < 0.2 * h
    # The reference is sharp: a 1-D row of 5 mm bins across the box's x = −0.35 outline.
    row = Plane.horizontal(-0.5, -0.8, 0.6, 0.0, 0.05, 280, 1)
    r = trace(WaveField.flat(), (-1, 1, -1, 1), TO_LIGHT, 1.0, IOR, [row], 2_000_000, seed=3, occluders=[Box(lo, hi)])
    e = r.irradiance[0][0] / np.median(r.irradiance[0][0][r.irradiance[0][0] > 0])
    partial = (e > 0.1) & (e < 0.8)  # lit bins hold 1 ± 0.05 (≈ 125 stratified photons each)
    assert partial.sum() <= 2 and (e == 0).sum() > 100  # the outline crosses the row twice, in one bin each


def test_box_above_wavy_water_matches_photons(wavy):
    """A box 0.5 m above the wavy water: floor irradiance against 10⁷ photons with the same box,
    rel-L1 ≤ 1.5% at 128² bins (1.19% measured; the photons' own noise there ≈ 0.7%, the beams
    without a box 1.08%) and ≤ 0.5% at 32² (0.36%; 0.28% without). The shadow's irregular outline:
    in the umbra a flat surface would give (floor points whose flat-water ray starts in the box's
    shadow on the water) the reference still has ≥ 5% of the unshadowed light, refracted in by the
    waves (9.9% measured), and the beams keep it within 1% of the unshadowed light there (10.1%).
    The light taken away agrees within 2% (4.1% of the floor's light)."""
    w, free, _, e_free = wavy
    occluded = trace(FIELD, EXTENT, TO_LIGHT, 1.0, IOR, [FLOOR], PHOTONS, seed=1, occluders=[BOX])
    vis = vertex_light_visibility(w.vertices, LIGHT, [box_mesh(BOX.lo, BOX.hi)])
    e_box = plane_bin_average(beams_of(w, vis), FLOOR, 2)
    ref = occluded.irradiance[0]
    assert rel_l1(e_box, ref) <= 0.015
    assert rel_l1(coarse(e_box), coarse(ref)) <= 0.005
    centres = FLOOR.bin_centers().reshape(-1, 3)
    corners = _project_to_plane(_box_corners(BOX.lo, BOX.hi), TO_LIGHT)
    umbra = _signed_distance_to_hull(_project_to_plane(centres, D_FLAT, 0.0), corners) < 0.0
    unshadowed = free.irradiance[0].ravel()[umbra].sum()
    kept_ref = ref.ravel()[umbra].sum() / unshadowed
    kept = e_box.ravel()[umbra].sum() / unshadowed
    assert kept_ref >= 0.05 and abs(kept - kept_ref) <= 0.01, (kept_ref, kept)
    taken_ref = free.irradiance[0].sum() - ref.sum()
    assert e_free.sum() - e_box.sum() == pytest.approx(taken_ref, rel=0.02)


# ----------------------------------------------------------------------------- under the water
def pool_receivers(z_floor=FLOOR_Z, half=4.0):
    """The floor (object 0) and the sphere (object 1) as triangles."""
    return [floor_triangles(z_floor, half), icosphere(SPHERE.radius, 3, SPHERE.centre)]


def test_sphere_under_wavy_water_matches_photons(wavy):
    """A sphere 0.6 m under the wavy water (floor irradiance × the shadow map's lit mask, 1 cm
    texels) against 10⁷ photons with the analytic sphere: rel-L1 ≤ 1.5% at 128² (1.18% measured)
    and ≤ 0.5% at 32² (0.36%); the floor light the sphere takes away agrees within 8% (0.95 of
    the reference's: the flat-water direction, see test_flat_direction_error_on_moving_water)."""
    w, free, beams, e_free = wavy
    occluded = trace(FIELD, EXTENT, TO_LIGHT, 1.0, IOR, [FLOOR], PHOTONS, seed=1, occluders=[SPHERE])
    smap = UnderwaterShadowMap.build(pool_receivers(), beams.flat_direction, w.vertices[:, 2].max(), 0.01)
    e_sphere = plane_bin_average(beams, FLOOR, 2, evaluate=_masked(smap))
    ref = occluded.irradiance[0]
    assert rel_l1(e_sphere, ref) <= 0.015
    assert rel_l1(coarse(e_sphere), coarse(ref)) <= 0.005
    taken_ref = free.irradiance[0].sum() - ref.sum()
    assert e_free.sum() - e_sphere.sum() == pytest.approx(taken_ref, rel=0.08)


def _masked(smap, fraction=False):
    def evaluate(beams, points, normals, mode="vector"):
        lit = smap.lit_fraction(points) if fraction else smap.lit(points)
        return irradiance_at_points(beams, points, normals, mode) * lit[:, None]
    return evaluate


def _unlit(smap):
    def evaluate(beams, points, normals, mode="vector"):
        return irradiance_at_points(beams, points, normals, mode) * (~smap.lit(points))[:, None]
    return evaluate


def _floor_bins(beams, plane, sub, reach=None, receiver=-1):
    """Bin means (nv, nu) of the beams' irradiance on a horizontal ``plane`` from sub × sub points
    per bin, evaluated per (beam, point) pair (E = H on a floor, H = Φ/max(|a|, a₀/C) as in the CPU
    kernel), each pair weighted by ``reach.lit_weight`` when given: the per-corner alternative
    composed here (the point kernel has no per-pair hook)."""
    from addon.core.light.beams import MAX_CONCENTRATION
    from addon.core.ranges import chunks_by_weight, expand_boxes
    z0, nu, nv = plane.origin[2], plane.nu * sub, plane.nv * sub
    step = plane.u_size / nu
    g = (beams.cross_section(z0) - plane.origin[:2]) / step - 0.5  # point (i, j) at (i, j)
    lo = np.maximum(np.ceil(g.min(axis=1)), 0).astype(np.int64)
    hi = np.minimum(np.floor(g.max(axis=1)), [nu - 1, nv - 1]).astype(np.int64)
    counts = np.maximum(hi[:, 0] - lo[:, 0] + 1, 0) * np.maximum(hi[:, 1] - lo[:, 1] + 1, 0)
    e1, e2 = g[:, 1] - g[:, 0], g[:, 2] - g[:, 0]
    area2 = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    density = beams.power / np.maximum(0.5 * np.abs(area2) * step * step, beams.surface_area() / MAX_CONCENTRATION)
    total = np.zeros(nu * nv)
    for a, b in chunks_by_weight(counts, 2_000_000):
        owner, ix, iy = expand_boxes(lo[a:b, 0], lo[a:b, 1], hi[a:b, 0], hi[a:b, 1])
        m = owner + a
        px, py = ix - g[m, 0, 0], iy - g[m, 0, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            w1 = (px * e2[m, 1] - py * e2[m, 0]) / area2[m]
            w2 = (py * e1[m, 0] - px * e1[m, 1]) / area2[m]
        ok = (area2[m] != 0) & (w1 >= 0) & (w2 >= 0) & (w1 + w2 <= 1)
        m, ix, iy, w1, w2 = m[ok], ix[ok], iy[ok], w1[ok], w2[ok]
        weight = 1.0
        if reach is not None:
            weight = reach.lit_weight(m, np.stack([1 - w1 - w2, w1, w2], axis=1), np.full(len(m), z0), receiver)
        total += np.bincount(iy * nu + ix, weights=density[m] * weight, minlength=nu * nv)
    return total.reshape(plane.nv, sub, plane.nu, sub).mean(axis=(1, 3))


def test_flat_direction_error_on_moving_water():
    """The map looks along d_flat; each beam's light comes along its own direction. Deficit images
    (light taken away by the sphere, 2.5 cm bins around its shadow) against the reference: flat
    water ≤ 3% rel-L1 of the deficit (2.4% measured: texels, facets, sampling), total within 2%;
    travelling waves (slopes ≤ 0.22, refracted directions up to 3.5° from d_flat, rms 1.8°), three
    frames: ≤ 30% of the deficit (20%, 10%, 20% measured) and the totals within 25% (0.81, 1.08,
    0.81): the light that reaches the floor behind the sphere along d_flat is not the light that met
    the sphere, which the waves focus differently at its depth. The deficit is 1.4% of a 3 m floor's
    light, so this is ≤ 0.3% of the floor image.
    The alternative ``refracted_reach`` (each corner's own ray; composed per pair by _floor_bins,
    which reproduces the CPU kernel to 1e-12 without weights) stays within 5% of the deficit on
    every frame (2.8% flat; 3.7%, 2.7%, 3.1% moving) with totals within 1% (0.992–1.000)."""
    region = Plane.horizontal(FLOOR_Z, -0.6, 0.9, -0.7, 0.8, 60, 60)
    extent = (-1.0, 1.4, -1.0, 1.2)
    k = np.array([[12.0, 4.0], [-5.0, 11.0], [8.0, -9.0]])
    omega = np.sqrt(9.81 * np.linalg.norm(k, axis=1))  # deep-water waves travel
    frames = [(WaveField.flat(), 0.03, 0.02)]
    frames += [(WaveField([0.01, 0.0075, 0.005], k[:, 0], k[:, 1], np.array([0.3, 1.1, 2.0]) - omega * t), 0.30, 0.25)
               for t in (0.0, 0.3, 0.6)]
    for field, bound, total_bound in frames:
        free = trace(field, extent, TO_LIGHT, 1.0, IOR, [region], 2_000_000, seed=3)
        occluded = trace(field, extent, TO_LIGHT, 1.0, IOR, [region], 2_000_000, seed=3, occluders=[SPHERE])
        deficit_ref = free.irradiance[0] - occluded.irradiance[0]
        w = water(field, extent, 200)
        beams = beams_of(w)
        objects = pool_receivers(half=1.6)  # the floor just beyond the region
        smap = UnderwaterShadowMap.build(objects, beams.flat_direction, w.vertices[:, 2].max(), 0.005)
        deficit = plane_bin_average(beams, region, 3, evaluate=_unlit(smap))
        err = np.abs(deficit - deficit_ref).sum() / deficit_ref.sum()
        assert err <= bound, err
        assert deficit.sum() / deficit_ref.sum() == pytest.approx(1.0, abs=total_bound)
        free_own = _floor_bins(beams, region, 3)
        if field is frames[0][0]:
            assert rel_l1(free_own, plane_bin_average(beams, region, 3)) < 1e-12
        reach = shadows.refracted_reach(beams, objects)  # objects: 0 the floor, 1 the sphere
        corner_deficit = free_own - _floor_bins(beams, region, 3, reach, receiver=0)
        assert np.abs(corner_deficit - deficit_ref).sum() / deficit_ref.sum() <= 0.05
        assert corner_deficit.sum() / deficit_ref.sum() == pytest.approx(1.0, abs=0.01)


def test_refracted_reach_blocks_by_other_objects_only():
    """Flat water 41², a wall (x = −0.6, facing +x, object 0) and a sphere in front of it
    (object 1). Against the reference's own ray–sphere roots and the wall's plane: for points on
    the wall a corner's light stops where its ray meets the sphere, and the wall never blocks
    itself (−inf); for points on no object (receiver −1) the first of the two stops it. Rays
    within 3 mm of the sphere's outline (the facets) are left out. lit_weight is the
    barycentric share of the corners that reach the point."""
    w = water(WaveField.flat(), (-0.5, 0.5, -0.5, 0.5), 41)
    beams = beams_of(w)
    wall = np.array([[[-0.6, -2, -3.0], [-0.6, 2, -3.0], [-0.6, 2, 0.0]],
                     [[-0.6, -2, -3.0], [-0.6, 2, 0.0], [-0.6, -2, 0.0]]])
    ball = Sphere((-0.45, 0.0, -1.0), 0.12)
    reach = shadows.refracted_reach(beams, [wall, icosphere(ball.radius, 4, ball.centre)])
    p, d = beams.top.reshape(-1, 3), beams.directions.reshape(-1, 3)
    t_wall = (-0.6 - p[:, 0]) / d[:, 0]
    z_wall = np.where(p[:, 2] + t_wall * d[:, 2] >= -3.0, p[:, 2] + t_wall * d[:, 2], -np.inf)
    t_ball = first_hit_t(ball, p, d, 0.0)
    z_ball = np.where(np.isfinite(t_ball), p[:, 2] + np.where(np.isfinite(t_ball), t_ball, 0.0) * d[:, 2], -np.inf)
    rel = p - ball.centre
    miss = np.linalg.norm(rel - np.sum(rel * d, axis=1)[:, None] * d, axis=1)
    clear = np.abs(miss - ball.radius) > 0.003
    assert np.isfinite(z_ball[clear]).sum() > 50 and np.isfinite(z_wall).sum() > 1000
    rows = np.arange(len(beams))
    on_wall = reach.corner_heights(rows, 0).ravel()
    on_none = reach.corner_heights(rows, -1).ravel()
    np.testing.assert_allclose(on_wall[clear], z_ball[clear], atol=0.003)  # −inf where the sphere is missed
    np.testing.assert_allclose(on_none[clear], np.maximum(z_ball, z_wall)[clear], atol=0.003)
    z = np.full(len(beams), -1.05)
    bary = np.tile([0.2, 0.3, 0.5], (len(beams), 1))
    expected = np.sum(bary * (z[:, None] >= reach.corner_heights(rows, 0)), axis=1)
    np.testing.assert_array_equal(reach.lit_weight(rows, bary, z, 0), expected)
    assert (expected < 1).any() and (expected == 1).any()


def test_shadow_map_layout_and_clipping():
    """Layout: a texel is set iff its centre origin + (i + ½, j + ½)·texel lies in the projected
    triangle (row j is v); the stored height is the triangle's plane at the centre and the
    gradient its slope (a plane is reproduced exactly anywhere in the texel). Clipping at z_ref:
    the kept area equals the part below z_ref (analytic), and a post's part above the water
    casts no underwater shadow. The map is at most max_size texels a side."""
    d = D_FLAT
    tri = np.array([[[0.1, 0.1, -0.5], [0.9, 0.2, -0.3], [0.3, 0.8, -0.7]]])
    smap = UnderwaterShadowMap.build([tri], d, 0.0, 0.05)
    h, w = smap.shape
    i, j = np.meshgrid(np.arange(w), np.arange(h))
    centre = smap.origin + (np.stack([i, j], axis=-1) + 0.5) * smap.texel
    uv = tri[0, :, :2] - tri[0, :, 2:3] * smap.shear  # (3, 2) the corners' map coordinates
    np.testing.assert_allclose(smap.shear, d[:2] / d[2])
    def cross2(p, q):
        return p[..., 0] * q[..., 1] - p[..., 1] * q[..., 0]

    e = [cross2(uv[(k + 1) % 3] - uv[k], centre - uv[k]) for k in range(3)]
    inside = (e[0] >= 0) & (e[1] >= 0) & (e[2] >= 0) | (e[0] <= 0) & (e[1] <= 0) & (e[2] <= 0)
    np.testing.assert_array_equal(np.isfinite(smap.height), inside)
    # the plane through the corners, z = a + b·u + c·v, solved directly
    coef = np.linalg.solve(np.column_stack([np.ones(3), uv]), tri[0, :, 2])
    np.testing.assert_allclose(smap.height[inside], coef[0] + centre[inside] @ coef[1:], atol=1e-12)
    np.testing.assert_allclose(smap.gradient[inside], np.broadcast_to(coef[1:], (inside.sum(), 2)), atol=1e-12)
    rng = np.random.default_rng(8)
    b = rng.dirichlet(np.ones(3), 500)
    on = b @ tri[0]
    top, _ = smap.surface_height(on)
    filled = np.isfinite(top)  # points in texels whose centre the triangle covers
    assert filled.mean() > 0.5
    np.testing.assert_allclose(top[filled], on[filled, 2], atol=1e-12)
    # clipping
    def area(t):
        return 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum()

    ball = icosphere(0.3, 2, (0.0, 0.0, 0.1))  # poking 0.2 m out of the water
    below = shadows.clip_below(ball, 0.0)
    mirrored = ball * np.array([1.0, 1.0, -1.0])
    above = shadows.clip_below(mirrored, 0.0)  # the part above z = 0, mirrored
    assert below[:, :, 2].max() <= 0.0
    assert area(below) + area(above) == pytest.approx(area(ball), rel=1e-12)
    one = np.array([[[0, 0, -1.0], [1, 0, 1.0], [0, 1, 1.0]]])  # two corners above: a triangle stays
    np.testing.assert_allclose(shadows.clip_below(one, 0.0), [[[0, 0, -1.0], [0.5, 0, 0], [0, 0.5, 0]]])
    two = one * np.array([1.0, 1.0, -1.0])  # one corner above: a quad of area ½ − ⅛ stays
    assert area(shadows.clip_below(two, 0.0)) == pytest.approx(area(two) * 0.75, rel=1e-12)
    pole = box_mesh((-0.1, -0.1, -0.5), (0.1, 0.1, 1.0))
    smap = UnderwaterShadowMap.build([floor_triangles(-1.0), pole.vertices[pole.triangles]], d, 0.0, 0.01)
    # a floor point whose flat-water ray passes the post only above the water (z > 0) is lit
    probe = np.array([[0.0, 0.0, 0.6]]) + (-1.0 - 0.6) / d[2] * d  # from (0, 0, 0.6): 0.2 m off the post at z = 0
    assert smap.lit(probe).tolist() == [True]
    below = np.array([[0.0, 0.0, -0.3]]) + (-1.0 + 0.3) / d[2] * d  # through the post at z = −0.3
    assert smap.lit(below).tolist() == [False]
    big = UnderwaterShadowMap.build([floor_triangles(-1.0, half=100.0)], d, 0.0, 0.001, max_size=512)
    assert max(big.shape) <= 512 and big.texel > 0.39


def test_shadow_map_agrees_with_ray_casting_along_d_flat():
    """A pool (floor, four walls rising above the water, an axis-aligned box, a sphere), 1 cm
    texels: on 53 000 random underwater points of every surface the map's lit test equals exact
    ray casting from the point back along −d_flat to the water's top (the BVH against the same
    triangles, clipped), except ≤ 0.5% of the points (0.28% measured; ≤ 0.3% of those facing the
    light, 0.14%), all within two texels of an outline or crease of the map. No acne: light-facing
    planar points (floor, walls, cube) are lit away from outlines and ≥ 99.8% overall (99.98%); the
    cube's back faces are shadowed away from outlines (≥ 97% overall, 98.8%). lit_fraction equals
    lit away from outlines and is fractional at them."""
    z_top, texel = 0.0, 0.01
    floor = floor_triangles(-1.5, 2.0)
    walls = []
    for axis, sign in ((0, -1), (0, 1), (1, -1), (1, 1)):
        quad = np.array([[-2.0, -1.5], [2.0, -1.5], [2.0, 0.3], [-2.0, 0.3]])  # (along, z)
        c = np.zeros((4, 3))
        c[:, axis] = 2.0 * sign
        c[:, 1 - axis] = quad[:, 0]
        c[:, 2] = quad[:, 1]
        walls.append(c[[0, 1, 2, 0, 2, 3]].reshape(2, 3, 3))
    cube = box_mesh((0.4, -0.9, -1.5), (1.0, -0.3, -0.9))
    ball = icosphere(0.4, 3, (-0.6, 0.4, -1.0))
    surfaces = [floor, *walls, cube.vertices[cube.triangles], ball]
    smap = UnderwaterShadowMap.build(surfaces, D_FLAT, z_top, texel)
    clipped = shadows.clip_below(np.concatenate(surfaces), z_top)
    bvh = TriangleBVH(clipped)
    rng = np.random.default_rng(9)
    tri = np.concatenate(surfaces)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    pick = rng.choice(len(tri), 60_000, p=area / area.sum())
    b = rng.dirichlet(np.ones(3), len(pick))
    points = np.einsum("pk,pkj->pj", b, tri[pick])
    # underwater points, leaving out the floor under the cube and the cube's bottom face (coincident
    # hidden surfaces: never lit, never seen)
    keep = (points[:, 2] < z_top - 1e-6) & ~((points[:, 2] == -1.5) & (points[:, 0] > 0.4) & (points[:, 0] < 1.0)
                                            & (points[:, 1] > -0.9) & (points[:, 1] < -0.3))
    points, pick = points[keep], pick[keep]
    normal = np.cross(tri[pick, 1] - tri[pick, 0], tri[pick, 2] - tri[pick, 0])
    # exact: the segment from the point back up along −d_flat to z_top, leaving the point's surface
    length = (z_top - points[:, 2]) / -D_FLAT[2]
    exact_lit = ~bvh.any_hit(points, np.broadcast_to(-D_FLAT, points.shape), length, t_min=1e-7)
    lit = smap.lit(points)
    wrong = lit != exact_lit
    facing = np.einsum("pj,j->p", normal / np.linalg.norm(normal, axis=1, keepdims=True), -D_FLAT)
    assert wrong.mean() <= 0.005 and wrong[facing > 0.05].mean() <= 0.003, wrong.mean()
    # every mismatch lies in a texel within two texels of an outline or a crease of the map
    ij = np.floor((smap.uv(points) - smap.origin) / texel).astype(np.int64)
    outline = _outline_texels(smap, 2)
    assert np.all(outline[ij[wrong, 1], ij[wrong, 0]])
    frac = smap.lit_fraction(points)
    calm = ~_outline_texels(smap, 1, 1e-4)[ij[:, 1], ij[:, 0]]
    np.testing.assert_array_equal(frac[calm], lit[calm].astype(float))
    assert np.any((frac > 0.0) & (frac < 1.0))
    # acne and back faces on the planar surfaces (floor, walls, cube): first 2 + 8 + 12 triangles
    planar = pick < 22
    front = planar & (facing > 0.05) & exact_lit
    near = outline[ij[:, 1], ij[:, 0]]
    assert front.sum() > 10_000 and lit[front & ~near].all() and (~lit[front]).mean() < 0.002
    cube_back = (pick >= 10) & (pick < 22) & (facing < -0.05)
    assert cube_back.sum() > 500 and not lit[cube_back & ~near].any() and lit[cube_back].mean() < 0.03


def _outline_texels(smap, reach, tolerance=0.02):
    """(H, W) texels within ``reach`` texels of an outline or crease of the stored surface: a
    neighbour empty where this one is filled (or the reverse), whose plane, carried to this
    texel's centre, misses this texel's height by more than ``tolerance`` (m), or whose slope differs by > 0.5."""
    h, g, t = smap.height, smap.gradient, smap.texel
    filled = np.isfinite(h)
    hp = np.pad(np.where(filled, h, 0.0), reach, mode="edge")
    gp = np.pad(g, ((reach, reach), (reach, reach), (0, 0)), mode="edge")
    fp = np.pad(filled, reach, mode="edge")
    rows, cols = h.shape
    out = np.zeros(h.shape, dtype=bool)
    for dj in range(-reach, reach + 1):
        for di in range(-reach, reach + 1):
            nb = (slice(reach + dj, reach + dj + rows), slice(reach + di, reach + di + cols))
            pred = hp[nb] - gp[nb][..., 0] * di * t - gp[nb][..., 1] * dj * t
            crease = np.linalg.norm(gp[nb] - g, axis=-1) > 0.5
            out |= (fp[nb] != filled) | (filled & fp[nb] & ((np.abs(pred - h) > tolerance) | crease))
    return out


# ----------------------------------------------------------------------------- shadow culling
@pytest.fixture(scope="module")
def culled_scene():
    """Wavy 120² water under a diving board (1.6 × 0.5 m, 0.9 m up) and its beams, hierarchy,
    visibility, and the unculled floor irradiance on 2 mm points over the footprints, on the floor
    1.5 m down, of the beams culled at S_min = 0.5 (a superset of those culled at larger S_min)."""
    field = WaveField([0.01, 0.008], [6.0, -3.0], [2.0, 7.0], [0.0, 1.0])
    w = water(field, (-2.0, 2.0, -2.0, 2.0), 120)
    board = box_mesh((-2.0, -1.45, 0.87), (-0.4, -0.95, 0.93))
    vis = vertex_light_visibility(w.vertices, LIGHT, [board])
    beams = beams_of(w, vis)
    hierarchy = BeamHierarchy.build(w.vertices, w.triangles).update(beams, -1.5)
    widest = shadows.shadow_cull(hierarchy, beams, vis, 0.5, water=w).culled
    corners = beams.cross_section(-1.5, widest).reshape(-1, 2)
    lo, hi = corners.min(axis=0) - 0.01, corners.max(axis=0) + 0.01
    gx, gy = (np.arange(lo[k] + 0.001, hi[k], 0.002) for k in (0, 1))
    x, y = np.meshgrid(gx, gy)
    points = np.column_stack([x.ravel(), y.ravel(), np.full(x.size, -1.5)])
    up = np.tile([0.0, 0.0, 1.0], (len(points), 1))
    return w, vis, beams, hierarchy, points, up, irradiance_at_points(beams, points, up)[:, 0]


def test_shadow_culling_tolerances(culled_scene):
    """S_min ∈ {0.5, 0.65, 0.8, 1.0}: the culled leaves are exactly those whose shadowed area
    fraction (computed here per leaf from the mesh triangles, brute force) exceeds S_min; fewer
    beams are culled as S_min grows; S_min = 1 culls nothing and the image is identical; the light
    lost on the floor (2 mm samples over every footprint culling may touch) equals the culled
    beams' flux within 1%, so the image's rel-L1 against no culling is that flux over the total
    light. Fewer nodes are tested than the hierarchy holds (subtrees that cannot hold a culled
    leaf are skipped)."""
    w, vis, beams, hierarchy, points, up, e_all = culled_scene
    ids = np.asarray(w.triangles)
    p = w.vertices[ids]
    tri_area = 0.5 * np.abs(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])[:, 2])
    tri_leaf = hierarchy.leaf_of_vertex[ids.min(axis=1)]
    shadowed = 1.0 - vis[ids].mean(axis=1)
    leaf_area = np.zeros(hierarchy.leaf_count)
    leaf_shadow = np.zeros(hierarchy.leaf_count)
    for t in range(len(ids)):  # brute force on purpose (14 000 triangles)
        leaf_area[tri_leaf[t]] += tri_area[t]
        leaf_shadow[tri_leaf[t]] += tri_area[t] * shadowed[t]
    cell = 0.002
    total_nodes = sum(hierarchy.buckets[0] * hierarchy.buckets[1] * 4 ** k for k in range(hierarchy.depth + 1))
    counts = []
    for s_min in (0.5, 0.65, 0.8, 1.0):
        result = shadows.shadow_cull(hierarchy, beams, vis, s_min, water=w)
        ratio = np.where(leaf_area > 0, leaf_shadow / np.maximum(leaf_area, 1e-300), 0.0)
        sure = np.abs(ratio - s_min) > 1e-9  # leaves at the tolerance itself may go either way
        expected = np.flatnonzero(sure & (ratio > s_min))
        culled_leaves = np.unique(hierarchy.node_of_beams()[result.culled])
        assert set(culled_leaves) <= set(expected) | set(np.flatnonzero(~sure))
        assert len(expected) <= result.stats["leaves_culled"] <= len(expected) + (~sure & (leaf_area > 0)).sum()
        filled = leaf_area > 0
        np.testing.assert_allclose(result.leaf_ratio[filled], (leaf_shadow / leaf_area)[filled], atol=1e-12)
        assert result.stats["nodes_tested"] < total_nodes
        np.testing.assert_array_equal(np.sort(np.concatenate([result.rows, result.culled])), np.arange(len(beams)))
        e = irradiance_at_points(beams.subset(result.rows), points, up)[:, 0]
        lost = (e_all.sum() - e.sum()) * cell * cell
        assert lost == pytest.approx(result.stats["flux_culled"], rel=0.01, abs=1e-9)  # 2 mm point samples
        counts.append(result.stats["beams_culled"])
        if s_min == 1.0:
            assert result.stats["beams_culled"] == 0 and result.stats["leaves_culled"] == 0
            np.testing.assert_array_equal(e, e_all)
    assert counts[0] >= counts[1] >= counts[2] >= counts[3] == 0
    assert counts[0] > 0


def test_culling_ratio_needs_the_mesh_for_dropped_beams(culled_scene):
    """Beams whose three corners are shadowed are dropped by build_beams (Φ = 0): counting only
    the given beams, a leaf under the board's middle has no beams and a leaf at its edge looks less
    shadowed than it is; with the mesh every leaf's ratio is its true shadowed fraction, so at
    least as many leaves are culled. What culling still removes are the lit and partly lit beams
    of heavily shadowed leaves (most of them partly lit)."""
    w, vis, beams, hierarchy, *_ = culled_scene
    with_mesh = shadows.shadow_cull(hierarchy, beams, vis, 0.5, water=w)
    beams_only = shadows.shadow_cull(hierarchy, beams, vis, 0.5)
    assert np.nanmax(with_mesh.leaf_ratio) == 1.0
    both = np.isfinite(beams_only.leaf_ratio) & np.isfinite(with_mesh.leaf_ratio)
    assert np.all(beams_only.leaf_ratio[both] <= with_mesh.leaf_ratio[both] + 1e-12)
    assert with_mesh.stats["beams_culled"] >= beams_only.stats["beams_culled"]
    partly = (1.0 - vis[beams.vertex_ids].mean(axis=1)) > 0.0
    assert partly[with_mesh.culled].mean() > 0.5
    with pytest.raises(ValueError):
        shadows.shadow_cull(BeamHierarchy.build(w.vertices[:-1], w.triangles[:10]), beams, vis, 0.5, water=w)


def test_degenerate_inputs_stay_finite():
    """Empty inputs and points off the map: an empty map lights everything, points outside the
    map or above the water are lit, an empty occluder list or occluder without triangles casts
    nothing, and culling an empty beam set returns nothing, all without NaN."""
    empty = UnderwaterShadowMap.build([], D_FLAT, 0.0)
    pts = np.array([[0.0, 0.0, -1.0], [50.0, 0.0, -1.0], [0.0, 0.0, 0.5]])
    assert empty.lit(pts).all() and np.all(empty.lit_fraction(pts) == 1.0)
    smap = UnderwaterShadowMap.build([icosphere(0.3, 2, (0.0, 0.0, -0.5))], D_FLAT, 0.0, 0.02)
    behind = np.array([0.0, 0.0, -0.5]) + D_FLAT * (1.0 / -D_FLAT[2])  # 1 m below the centre along d_flat
    lit = smap.lit(np.array([behind, [50.0, 0.0, -1.5], [0.0, 0.0, 0.5], [0.0, 0.0, -0.1]]))
    assert lit.tolist() == [False, True, True, True]
    w = water(WaveField.flat(), (-1, 1, -1, 1), 11)
    nothing = OccluderMesh("empty", np.zeros((0, 3)), np.zeros((0, 3), np.int64))
    stats = {}
    assert np.all(vertex_light_visibility(w.vertices, LIGHT, [nothing], stats) == 1.0) and stats["rays"] == 0
    beams = beams_of(w)
    hierarchy = BeamHierarchy.build(w.vertices, w.triangles).update(beams, -1.0)
    none = shadows.shadow_cull(hierarchy, beams.subset(np.zeros(len(beams), bool)), np.ones(len(w.vertices)), 0.5)
    assert len(none.rows) == 0 and none.stats["beams_culled"] == 0
    reach = shadows.refracted_reach(beams, [])
    assert np.all(reach.first == -1) and np.all(np.isneginf(reach.z_first))


# ----------------------------------------------------------------------------- culling's cost model
def test_shadow_cull_cost_model_decides_both_ways(culled_scene):
    """``frame_state.shadow_cull_decision``: under the board (a few hundred partly lit beams of
    28 000) the predicted saving is below the predicted cost, so culling is skipped; with every
    water vertex half lit (every beam partly lit) it is predicted to pay and runs; ``forced`` runs
    it either way. The predictions are the stated formula of the model's constants."""
    from addon.core import frame_state

    w, vis, beams, _, _, _, _ = culled_scene
    triangles = len(w.triangles)
    skip = frame_state.shadow_cull_decision(beams, vis, triangles)
    assert not skip["run"] and "≤ predicted cost" in skip["why"]
    assert 0 < skip["partly_lit"] < 0.05 * len(beams)
    cost = 1e-3 * (frame_state.CULL_US_PER_TRIANGLE * triangles + frame_state.UPDATE_US_PER_BEAM * len(beams))
    assert skip["predicted_cost_ms"] == pytest.approx(cost, abs=1e-3)
    assert skip["predicted_saving_ms"] == pytest.approx(1e-3 * frame_state.DOWNSTREAM_US_PER_BEAM
                                                        * frame_state.CULLED_SHARE_OF_PARTLY_LIT
                                                        * skip["partly_lit"], abs=1e-3)
    half = np.full(len(w.vertices), 0.5)
    run = frame_state.shadow_cull_decision(beams, half, triangles)
    assert run["run"] and run["partly_lit"] == len(beams) and run["predicted_saving_ms"] > run["predicted_cost_ms"]
    assert frame_state.shadow_cull_decision(beams, vis, triangles, forced=True)["run"]


def test_shadow_cull_skipped_by_the_cost_model_in_the_frame_build():
    """Through ``build_frame_state``: the board over wavy water at S_min 0.65 is left unculled
    with the model's reason in ``passes`` (its beams bit for bit those of S_min = 1), and forcing
    ``shadow_cull`` culls and records the model's prediction beside what it did."""
    from addon.core.frame_state import FrameOptions, build_frame_state
    from addon.core.scene_data import ReceiverMesh, SceneData
    from addon.core.water.water_space import WaterSpace

    field = WaveField([0.01, 0.008], [6.0, -3.0], [2.0, 7.0], [0.0, 1.0])
    w = water(field, (-2.0, 2.0, -2.0, 2.0), 120)
    board = box_mesh((-2.0, -1.45, 0.87), (-0.4, -0.95, 0.93))
    c = np.array([[-2.0, -2.0, -1.5], [2.0, -2.0, -1.5], [2.0, 2.0, -1.5], [-2.0, 2.0, -1.5]])
    tris = np.array([[0, 1, 2], [0, 2, 3]])
    floor = ReceiverMesh("Floor", ((c[:, :2] + 2.0) / 4.0)[tris], c[tris], np.tile([0.0, 0.0, 1.0], (2, 3, 1)))
    data = SceneData(WaterSpace(np.zeros(3), np.eye(3)), w, [floor], LIGHT, IOR, occluders=[board])
    planned = build_frame_state(data, FrameOptions(normals="mesh", shadow_tolerance=0.65), 0)
    plain = build_frame_state(data, FrameOptions(normals="mesh", shadow_tolerance=1.0), 0)
    forced = build_frame_state(data, FrameOptions(normals="mesh", shadow_tolerance=0.65,
                                                  force=frozenset({"shadow_cull"})), 0)
    assert planned.passes["shadow_cull"].startswith("skipped: cost model:")
    np.testing.assert_array_equal(planned.beams.vertex_ids, plain.beams.vertex_ids)
    np.testing.assert_array_equal(planned.beams.power, plain.beams.power)
    assert forced.passes["shadow_cull"]["beams_culled"] > 0
    assert forced.passes["shadow_cull"]["cost_model"].endswith("(forced)")
    assert set(planned.timing) >= {"normals", "visibility", "beams", "hierarchy", "shadow_cull", "unreached"}


def test_refracted_reach_box_test_and_cached_bvhs_change_nothing():
    """``refracted_reach`` casts only the rays that can enter each object's box, against BVHs kept
    while the objects' corners stay the same: its heights and ids are bit for bit those of every
    ray cast against a fresh BVH of each object (wavy water, the floor, a wall, a sphere and a box
    under it, twice: the second time from the cache); fewer rays are cast than vertices × objects.
    A moved object gets a new BVH (its new hits, not the cached ones)."""
    w = water()
    beams = beams_of(w)
    wall = np.array([[[-0.6, -2, -3.0], [-0.6, 2, -3.0], [-0.6, 2, 0.0]],
                     [[-0.6, -2, -3.0], [-0.6, 2, 0.0], [-0.6, -2, 0.0]]])
    floor_tris = np.array([[[-3, -3, -1.5], [3, -3, -1.5], [3, 3, -1.5]],
                           [[-3, -3, -1.5], [3, 3, -1.5], [-3, 3, -1.5]]])
    objects = [floor_tris, wall, icosphere(0.12, 3, (-0.2, 0.1, -1.0)),
               shadows.occluder_triangles([box_mesh((0.1, -0.3, -1.2), (0.4, 0.0, -0.9))])]

    def brute(objs):
        ids = beams.vertex_ids.ravel()
        unique, first_at = np.unique(ids, return_index=True)
        start, direction = beams.top.reshape(-1, 3)[first_at], beams.directions.reshape(-1, 3)[first_at]
        heights = np.full((len(objs), len(unique)), -np.inf)
        for k, tri in enumerate(objs):
            t, hit, _ = TriangleBVH(tri).first_hit(start, direction)
            heights[k] = np.where(hit >= 0, start[:, 2] + np.where(hit >= 0, t, 0.0) * direction[:, 2], -np.inf)
        return heights[:, np.searchsorted(unique, ids)].reshape(len(objs), *beams.vertex_ids.shape)

    for objs in (objects, objects, [objects[0], objects[1] + [0.05, 0.0, 0.0], *objects[2:]]):
        stats = {}
        reach = shadows.refracted_reach(beams, objs, stats)
        heights = brute(objs)
        top = np.max(heights, axis=0)
        np.testing.assert_array_equal(reach.z_first, top)
        np.testing.assert_array_equal(reach.first, np.where(np.isfinite(top), np.argmax(heights, axis=0), -1))
        np.testing.assert_array_equal(reach.z_second, np.sort(heights, axis=0)[-2])
        assert stats["rays"] < stats["rays_without_box_test"]


def test_unique_ids_by_counting_is_numpys_unique():
    """``shadows._unique_ids`` (counting, no sort) returns what ``np.unique(ids, return_index=True,
    return_inverse=True)`` does, on empty, single, repeated and sparse ids."""
    rng = np.random.default_rng(7)
    for ids in (np.zeros(0, np.int64), np.array([5]), rng.integers(0, 50, 1000), rng.integers(0, 10**6, 3000)):
        for mine, numpys in zip(shadows._unique_ids(ids), np.unique(ids, return_index=True, return_inverse=True)):
            np.testing.assert_array_equal(mine, numpys)

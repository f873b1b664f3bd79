"""Underwater shadows in the kernels that draw (issue 9), through the frame build.

Scenes are those of tests/test_shadows.py (built there against the photon reference): three
crossing waves, sun 25° from vertical, a 3 m floor 1 m down binned 128² (and 32²), a box 0.5 m
above the water (``reference.occluders.Box``) and a sphere 0.6 m under it (``Sphere``). Here they
go through ``core.frame_state.build_frame_state`` as ``SceneData`` made of arrays (the floor a
``ReceiverMesh``, box and sphere ``OccluderMesh`` meshes of the reference's solids), and are drawn
the way ``pipeline.draw_uv`` draws a receiver (``uv_points``, ``uv_exact``: the same calls; a
``blender`` test checks that draw_uv itself gives the same bits) by both CPU kernels: point
sampling (``cpu_irradiance``, ``blocked_below``: the per-pair lit share Σ bᵢ·[z ≥ hᵢ − bias]) and
exact texel integration (``footprints``: one uniform lit factor per pair). References: the photon
tracer (tests/reference, its own ray–box and ray–sphere code), the separately written per-pair
composition of tests/test_shadows.py (``_floor_bins``, ``RefractedReach.lit_weight``), energy
(flux landing = Σ Φ·weights), and bit-identity where nothing can shadow. GPU twins against the
CPU kernels at the end (``gpu`` marker).
"""

import numpy as np
import pytest
from test_photon_reference import _box_corners, _project_to_plane, _signed_distance_to_hull
from test_raycast import icosphere
from test_shadows import (
    BOX,
    D_FLAT,
    EXTENT,
    FIELD,
    FLOOR,
    LIGHT,
    MESH,
    SPHERE,
    TO_LIGHT,
    _floor_bins,
    box_mesh,
    coarse,
    water,
)

from addon.core.frame_state import FrameOptions, build_frame_state
from addon.core.light.beams import build_beams
from addon.core.occlusion.shadows import reach_bias, vertex_light_visibility
from addon.core.receivers.candidates import float32_pad, points_box
from addon.core.receivers.cpu_irradiance import irradiance_at_points
from addon.core.receivers.footprints import integrate_texels
from addon.core.receivers.uv_raster import average_subsamples, rasterize_uv
from addon.core.scene_data import OccluderMesh, ReceiverMesh, SceneData
from addon.core.water.water_space import WaterSpace
from helpers import IOR, rel_l1
from reference.photon_tracer import Plane, trace

PHOTONS = 10_000_000
RES = 128  # texels a side of the 3 m floor: the reference's bins
SAMPLES = 2  # point samples a side per texel (as tests/test_shadows.py's plane_bin_average(…, 2))


# ----------------------------------------------------------------------------- scene from arrays
def floor_receiver(z=FLOOR.origin[2], lo=-1.5, hi=1.5):
    """The reference's floor as a two-triangle ``ReceiverMesh``, UV (x, y) ↦ ((x − lo), (y − lo))/(hi − lo),
    so texel (i, j) of a 128² image is the reference's bin (i, j)."""
    c = np.array([[lo, lo, z], [hi, lo, z], [hi, hi, z], [lo, hi, z]], dtype=np.float64)
    tris = np.array([[0, 1, 2], [0, 2, 3]])
    uv = (c[:, :2] - lo) / (hi - lo)
    return ReceiverMesh("Floor", uv[tris], c[tris], np.tile([0.0, 0.0, 1.0], (2, 3, 1)))


def box_occluder(box):
    """The reference's ``Box`` as a 12-triangle ``OccluderMesh``."""
    return box_mesh(box.lo, box.hi, "Box")


def sphere_occluder(sphere, level=4):
    """The reference's ``Sphere`` as an icosphere ``OccluderMesh`` (5120 triangles at level 4)."""
    tri = icosphere(sphere.radius, level, sphere.centre)
    return OccluderMesh("Sphere", tri.reshape(-1, 3), np.arange(tri.size // 3).reshape(-1, 3))


def scene_data(occluders, receivers=None, n=MESH, field=FIELD, extent=EXTENT):
    w = water(field, extent, n)
    return SceneData(WaterSpace(np.zeros(3), np.eye(3)), w, receivers or [floor_receiver()], LIGHT, IOR,
                     occluders=list(occluders))


def frame(occluders, s_min=1.0, shadows=True, **scene):
    """The ``FrameState`` of a scene (Blender's mesh normals, as the reference's beams use; every
    beam kept, also those reaching no receiver, so its beams are those built directly; shadow
    culling run wherever S_min < 1, whatever its cost model predicts)."""
    return build_frame_state(scene_data(occluders, **scene),
                             FrameOptions(normals="mesh", shadows=shadows, shadow_tolerance=s_min,
                                          force=frozenset({"unreached", "shadow_cull"})), 0)


def _blocked(state, rows, index, shadows=True):
    return state.reach.corner_heights(rows, index) if shadows and state.reach is not None else None


def uv_points(state, index=0, res=RES, samples=SAMPLES, shadows=True):
    """What ``pipeline.draw_uv(state, index, res, samples, 'vector', 'cpu', 'points')`` computes, per
    unit colour (res, res): the texels' surface points, the beams the hierarchy keeps for their box,
    the point kernel with ``blocked_below`` (``shadows`` False: without it)."""
    r = state.receivers[index]
    points = rasterize_uv(r.uv, r.positions, r.normals, res * samples, res * samples)
    box = points_box(points.positions) + np.array([[-1.0], [1.0]]) * float32_pad(state.beams, points.positions)
    rows = np.sort(state.cull((), boxes=box[None]).rows)
    values = irradiance_at_points(state.beams.subset(rows), points.positions, points.normals, prefiltered=True,
                                  blocked_below=_blocked(state, rows, index, shadows))
    return average_subsamples(points.texel, values, res, samples).reshape(res, res, 3)[..., 0]


def uv_exact(state, index=0, res=RES, shadows=True):
    """What ``pipeline.draw_uv(state, index, res, integration='exact', backend='cpu')`` computes
    (res, res): the beams culled to the receiver's box, ``integrate_texels`` with ``blocked_below``."""
    r = state.receivers[index]
    rows = np.sort(state.cull((), boxes=state.receiver_boxes[index:index + 1]).rows)
    result = integrate_texels(state.beams.subset(rows), r.uv, r.positions, r.normals, res, res,
                              blocked_below=_blocked(state, rows, index, shadows))
    return result.irradiance.reshape(res, res)


# ----------------------------------------------------------------------------- the reference
@pytest.fixture(scope="module")
def photons():
    """10⁷ photons on the floor per scene (same seed: the same photons, so differences between
    scenes are exactly the light an occluder takes away), traced on first use."""
    cache = {}

    def get(name):
        if name not in cache:
            occluders = {"free": [], "box": [BOX], "sphere": [SPHERE]}[name]
            cache[name] = trace(FIELD, EXTENT, TO_LIGHT, 1.0, IOR, [FLOOR], PHOTONS, seed=1,
                                occluders=occluders).irradiance[0]
        return cache[name]
    return get


@pytest.fixture(scope="module")
def box_state():
    return frame([box_occluder(BOX)])


@pytest.fixture(scope="module")
def sphere_state():
    return frame([sphere_occluder(SPHERE)])


def _umbra():
    """(128, 128) floor bins whose flat-water ray starts in the box's shadow on flat water."""
    centres = FLOOR.bin_centers().reshape(-1, 3)
    corners = _project_to_plane(_box_corners(BOX.lo, BOX.hi), TO_LIGHT)
    return (_signed_distance_to_hull(_project_to_plane(centres, D_FLAT, 0.0), corners) < 0.0).reshape(RES, RES)


# ----------------------------------------------------------------------------- above the water
def test_box_above_water_both_kernels_match_photons(box_state, photons):
    """The box 0.5 m above the wavy water through the frame build (light visibility → beam flux;
    no shadow culling, S_min = 1): floor against 10⁷ photons with the same box. Points: rel-L1
    ≤ 1.5% at 128² (1.19% measured), ≤ 0.5% at 32² (0.36%); exact: ≤ 1.1% (0.85%) and ≤ 0.4%
    (0.28%). The irregular outline: the reference keeps ≥ 5% of the unshadowed light in the umbra
    a flat surface would give (refracted in by the waves; 9.9%), and both kernels keep it within
    1% of the unshadowed light (points 10.1%, exact 10.3%). The light taken away agrees within 2%
    (0.999, 0.997).
    The box cannot shadow anything under the water, so no underwater pass runs."""
    free, ref = photons("free"), photons("box")
    assert box_state.reach is None and isinstance(box_state.passes["light_visibility"], dict)
    assert box_state.passes["underwater_shadows"].startswith("skipped")
    umbra = _umbra()
    unshadowed = free[umbra].sum()
    kept_ref = ref[umbra].sum() / unshadowed
    assert kept_ref >= 0.05
    taken_ref = free.sum() - ref.sum()
    free_state = frame([])
    for draw, fine, rough in ((uv_points, 0.015, 0.005), (uv_exact, 0.011, 0.004)):
        image = draw(box_state)
        assert rel_l1(image, ref) <= fine
        assert rel_l1(coarse(image), coarse(ref)) <= rough
        assert abs(image[umbra].sum() / unshadowed - kept_ref) <= 0.01
        assert draw(free_state).sum() - image.sum() == pytest.approx(taken_ref, rel=0.02)


# ----------------------------------------------------------------------------- under the water
def test_sphere_under_water_both_kernels_match_photons(sphere_state, photons):
    """The sphere 0.6 m under the wavy water: the frame build casts each beam corner's refracted
    ray against floor and sphere (``state.reach``) and both kernels weight the beams by it. Floor
    against 10⁷ photons with the analytic sphere: points rel-L1 ≤ 1.5% at 128² (1.11% measured),
    ≤ 0.4% at 32² (0.29%); exact ≤ 1.1% (0.78%), ≤ 0.3% (0.22%). Deficit images (the light the
    sphere takes away: the same state drawn without its underwater shadows, minus with them;
    the reference's two traces share their photons): rel-L1 of the deficit ≤ 5% for the points
    kernel's linear fade (3.3%) and ≤ 5.5% for the exact kernel's uniform factor per pair (4.0%),
    the deficit's total within 1% (1.000, 0.9996). Without the underwater pass the floor is 2.5%
    (points) and 2.1% (exact) off the reference."""
    free, ref = photons("free"), photons("sphere")
    passes = sphere_state.passes
    assert sphere_state.reach is not None and passes["underwater_shadows"]["objects"] == 2
    assert passes["light_visibility"].startswith("skipped")  # a sphere under the water hides no water vertex
    deficit_ref = free - ref
    for draw, fine, rough, shape in ((uv_points, 0.015, 0.004, 0.05), (uv_exact, 0.011, 0.003, 0.055)):
        image, unshadowed = draw(sphere_state), draw(sphere_state, shadows=False)
        deficit = unshadowed - image
        assert rel_l1(image, ref) <= fine
        assert rel_l1(coarse(image), coarse(ref)) <= rough
        assert rel_l1(deficit, deficit_ref) <= shape
        assert deficit.sum() / deficit_ref.sum() == pytest.approx(1.0, abs=0.01)
        assert np.all(deficit >= -1e-12 * image.max())  # shadows only take light away
        assert rel_l1(unshadowed, ref) > 2 * rel_l1(image, ref)


WALL = Plane.vertical_x(-0.05, -1.0, 0.6, -2.3, -0.2, 32, 32)  # facing +x, behind the sphere from the sun


def wall_receiver(plane=WALL):
    """The reference's wall as a two-triangle ``ReceiverMesh`` (normal +x), UV = the plane's (s, r)
    over its size, so texel (i, j) of a 32² image is the reference's bin (j, i)."""
    o, u, v = plane.origin, plane.u_axis * plane.u_size, plane.v_axis * plane.v_size
    c = np.array([o, o + u, o + u + v, o + v])
    tris = np.array([[0, 1, 2], [0, 2, 3]])
    uv = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    return ReceiverMesh("Wall", uv[tris], c[tris], np.tile(plane.normal, (2, 3, 1)))


def test_sphere_shadow_on_a_wall(photons):
    """A tilted receiver, where the exact kernel's uniform factor per pair is coarsest: a wall
    (x = −0.05, facing the sun's side) behind the sphere, 32² bins of 5 × 6.6 cm, against 4·10⁶
    photons with and without the sphere (only the wall in the trace). The light reaches the wall
    at |d.x| ≈ 0.28, so the sphere's shadow is stretched 3.6× down it and each beam's footprint
    too. Deficit rel-L1: points ≤ 6% (4.0% measured), exact ≤ 6.5% (4.4%); totals within 2%
    (1.000, 1.000); the wall's image within 2.5% of the reference for both (1.6%, 1.6%: the
    photons' noise, which the deficits cancel)."""
    free = trace(FIELD, EXTENT, TO_LIGHT, 1.0, IOR, [WALL], 4_000_000, seed=4).irradiance[0]
    ref = trace(FIELD, EXTENT, TO_LIGHT, 1.0, IOR, [WALL], 4_000_000, seed=4, occluders=[SPHERE]).irradiance[0]
    state = frame([sphere_occluder(SPHERE)], receivers=[wall_receiver()], n=200)
    assert state.reach is not None
    deficit_ref = free - ref
    for draw, shape in ((lambda st, **k: uv_points(st, res=32, samples=4, **k), 0.06),
                        (lambda st, **k: uv_exact(st, res=32, **k), 0.065)):
        image, unshadowed = draw(state), draw(state, shadows=False)
        deficit = unshadowed - image
        assert rel_l1(deficit, deficit_ref) <= shape
        assert deficit.sum() / deficit_ref.sum() == pytest.approx(1.0, abs=0.02)
        assert rel_l1(image, ref) <= 0.025


def test_point_kernel_equals_the_per_pair_composition(sphere_state):
    """The point kernel with ``blocked_below`` against tests/test_shadows.py's own per-pair
    composition of the same model (``_floor_bins``: its own inside test, E = H on a floor, each
    pair weighted by ``RefractedReach.lit_weight``): the same floor bins to 1e-9 (rel-L1)."""
    reference = _floor_bins(sphere_state.beams, FLOOR, SAMPLES, sphere_state.reach, receiver=0)
    image = uv_points(sphere_state)
    assert rel_l1(image, reference) <= 1e-9
    assert rel_l1(uv_points(sphere_state, shadows=False), reference) > 1e-3  # the weights matter


def test_exact_kernel_energy_is_the_flux_times_the_lit_share():
    """Energy bookkeeping of the exact kernel: a floor 8 m wide catches every beam, so the flux it
    receives is Σ Φ_b·⅓Σᵢ[z₀ ≥ hᵢ − bias] (hᵢ the corners' blocking heights on the floor, z₀ its
    height), computed here from the reach directly, to 1e-9; the points kernel's ∫E dA over the
    same floor agrees within 0.5% (its sampling)."""
    big = floor_receiver(lo=-4.0, hi=4.0)
    state = frame([sphere_occluder(SPHERE)], receivers=[big], n=120)
    rows = np.arange(len(state.beams))
    heights = state.reach.corner_heights(rows, 0)
    z0 = big.positions[0, 0, 2]
    share = np.mean(z0 >= heights - reach_bias(big.positions), axis=1)
    expected = float(np.sum(state.beams.power * share))
    assert share.min() == 0.0 and (share < 1.0).sum() > 200  # the sphere does take light away
    res = 256
    exact = uv_exact(state, res=res)
    texel_area = (8.0 / res) ** 2
    assert exact.sum() * texel_area == pytest.approx(expected, rel=1e-9)
    points = uv_points(state, res=res, samples=1)
    assert points.sum() * texel_area == pytest.approx(expected, rel=0.005)


# ----------------------------------------------------------------------------- shadow culling
def _rows_in(beams, subset):
    """Rows of ``beams`` that ``subset`` (a subset of them, in order) holds, by their vertex ids."""
    key = beams.vertex_ids @ np.array([1, 1 << 20, 1 << 40])
    return np.flatnonzero(np.isin(key, subset.vertex_ids @ np.array([1, 1 << 20, 1 << 40])))


def test_shadow_tolerances_through_the_frame_build(photons):
    """Hierarchical shadow culling under the box, S_min ∈ {0.5, 0.65, 0.8, 1.0}: fewer beams are
    culled as S_min grows (measured 112, 80, 66, 0 of 111 081, 296/296/288 nodes tested) and
    S_min = 1 culls none (the pass says skipped) and draws bit for bit the beams built directly
    from the visibility. Exact kernel: the light the floor loses equals the culled beams' flux to
    1e-9 and, as culling only removes light, the image's rel-L1 against no culling is that flux
    over the floor's light (8.2, 5.2, 4.1·10⁻⁴). Points kernel: it changes only texels the culled
    beams' footprints reach, and only darker (rel-L1 9.1, 5.8, 4.7·10⁻⁴). Against the photons:
    points 1.23, 1.20, 1.19% (1.19% without culling), exact 0.88, 0.85, 0.84% (0.85%), bounds
    1.5% and 1.2%."""
    ref = photons("box")
    states = {s: frame([box_occluder(BOX)], s_min=s) for s in (0.5, 0.65, 0.8, 1.0)}
    full = states[1.0]
    assert full.passes["shadow_cull"] == "skipped: S_min = 1 culls nothing"
    data = scene_data([box_occluder(BOX)])
    vis = vertex_light_visibility(data.water.vertices, LIGHT, list(data.occluders) + list(data.receivers))
    direct = build_beams(data.water.vertices, data.water.triangles, data.water.normals, LIGHT, IOR, light_weights=vis)
    for name in ("top", "directions", "power", "vertex_ids"):
        np.testing.assert_array_equal(getattr(full.beams, name), getattr(direct, name))
    exact_full, points_full = uv_exact(full), uv_points(full)
    texel_area = (3.0 / RES) ** 2
    culled = []
    for s_min in (0.5, 0.65, 0.8):
        state = states[s_min]
        stats = state.passes["shadow_cull"]
        culled.append(stats["beams_culled"])
        assert len(state.beams) + stats["beams_culled"] == len(full.beams)
        exact, points = uv_exact(state), uv_points(state)
        lost = (exact_full.sum() - exact.sum()) * texel_area
        assert lost == pytest.approx(stats["flux_culled"], rel=1e-9)
        assert rel_l1(exact, exact_full) == pytest.approx(stats["flux_culled"] / (exact_full.sum() * texel_area),
                                                          rel=1e-6)
        dropped = np.setdiff1d(np.arange(len(full.beams)), _rows_in(full.beams, state.beams))
        reach = full.beams.cross_section(FLOOR.origin[2], dropped).reshape(-1, 2)
        lo, hi = np.floor((reach.min(axis=0) + 1.5) / 3.0 * RES), np.ceil((reach.max(axis=0) + 1.5) / 3.0 * RES)
        changed = np.argwhere(points != points_full)  # (j, i) texels
        assert len(changed) and np.all((changed[:, ::-1] >= lo) & (changed[:, ::-1] < hi))
        assert np.all(points <= points_full + 1e-12)
        assert rel_l1(points, ref) <= 0.015 and rel_l1(exact, ref) <= 0.012
    assert culled[0] >= culled[1] >= culled[2] > 0 and culled[0] > culled[2]


# ----------------------------------------------------------------------------- nothing to shadow
def test_no_occluder_is_bit_identical_to_shadows_off():
    """Wavy water over the floor alone: every shadow pass says skipped (the floor under the water
    cannot shadow it, and no object stands between the water and another), the state has no reach,
    and both kernels draw bit for bit what they draw with shadows off. The kernels themselves:
    ``blocked_below`` of −inf everywhere gives bit for bit the result without it."""
    on, off = frame([], n=120), frame([], n=120, shadows=False)
    assert on.reach is None
    assert set(off.passes) == {"normals", "unreached", "hierarchy"}  # shadows off: no shadow pass recorded
    for key in ("light_visibility", "shadow_cull", "underwater_shadows"):
        assert on.passes[key].startswith("skipped"), (key, on.passes[key])
    for name in ("top", "directions", "power", "vertex_ids"):
        np.testing.assert_array_equal(getattr(on.beams, name), getattr(off.beams, name))
    np.testing.assert_array_equal(uv_points(on, res=64), uv_points(off, res=64))
    np.testing.assert_array_equal(uv_exact(on, res=64), uv_exact(off, res=64))
    r = on.receivers[0]
    never = np.full((len(on.beams), 3), -np.inf)
    points = rasterize_uv(r.uv, r.positions, r.normals, 64, 64)
    np.testing.assert_array_equal(irradiance_at_points(on.beams, points.positions, points.normals),
                                  irradiance_at_points(on.beams, points.positions, points.normals, blocked_below=never))
    np.testing.assert_array_equal(integrate_texels(on.beams, r.uv, r.positions, r.normals, 64, 64).irradiance,
                                  integrate_texels(on.beams, r.uv, r.positions, r.normals, 64, 64,
                                                   blocked_below=never).irradiance)


# ----------------------------------------------------------------------------- the GPU layout
def test_beam_layout_carries_the_reach(sphere_state):
    """``core.beam_layout``: no two fields share a channel, the core fields fill texels 0–4 as before
    and the reach fields follow; packed beams hold each corner's first object id exactly, its heights
    as float32 and −FLT_MAX where its ray meets nothing; without a reach every corner says "never
    blocked" (id −1, −FLT_MAX)."""
    from addon.core.light import beam_layout as layout

    width = {"float": 1, "int": 1, "vec2": 2, "vec3": 3}
    slots = [4 * t + c + k for name, kind, t, c in layout.FIELDS for k in range(width[kind])]
    assert len(slots) == len(set(slots)) and max(slots) < 4 * layout.BEAM_TEXELS
    core = [4 * t + c for name, _, t, c in layout.FIELDS if name not in layout.REACH_FIELDS]
    assert max(core) < 4 * layout.CORE_TEXELS and layout.BEAM_TEX_WIDTH % layout.BEAM_TEXELS == 0
    rows = np.arange(0, len(sphere_state.beams), 97)
    beams, reach = sphere_state.beams.subset(rows), sphere_state.reach
    flat = layout.pack_beams(beams, replace_rows(reach, rows)).reshape(-1, 4 * layout.BEAM_TEXELS)[:len(rows)]
    never = layout.pack_beams(beams).reshape(-1, 4 * layout.BEAM_TEXELS)[:len(rows)]
    fields = {name: 4 * t + c for name, _, t, c in layout.FIELDS}
    for name in layout.REACH_FIELDS:
        got = flat[:, fields[name]:fields[name] + 3]
        want = np.asarray(getattr(reach, name)[rows], dtype=np.float64)
        expected = np.where(np.isfinite(want), want, -layout.FLT_MAX).astype(np.float32)
        np.testing.assert_array_equal(got, expected)
        np.testing.assert_array_equal(never[:, fields[name]:fields[name] + 3],
                                      np.float32(-1.0 if name == "first" else -layout.FLT_MAX))
    assert np.isfinite(reach.z_first[rows]).any() and np.isneginf(reach.z_second[rows]).any()
    np.testing.assert_array_equal(flat[:, :fields["first"]], never[:, :fields["first"]])  # the core is unchanged


def replace_rows(reach, rows):
    from dataclasses import replace

    return replace(reach, z_first=reach.z_first[rows], first=reach.first[rows], z_second=reach.z_second[rows])


# ----------------------------------------------------------------------------- pipeline.draw_uv
@pytest.mark.blender
@pytest.mark.parametrize("integration", ["points", "exact"])
def test_draw_uv_is_what_these_tests_draw(sphere_state, integration):
    """``pipeline.draw_uv`` on the CPU backend gives bit for bit ``uv_points`` / ``uv_exact`` (the
    calls above), with the state's underwater shadows."""
    from addon.pipeline import draw_uv

    image = draw_uv(sphere_state, 0, 64, SAMPLES if integration == "points" else 1, "vector", "cpu", integration).image
    mine = uv_points(sphere_state, res=64) if integration == "points" else uv_exact(sphere_state, res=64)
    np.testing.assert_array_equal(image[..., 0] / LIGHT.colour[0], mine)


# ----------------------------------------------------------------------------- GPU twins
@pytest.fixture(scope="module")
def gpu_scene():
    """Two receivers (the floor, and a sphere standing in the sphere's place) and the box above:
    objects floor 0, sphere 1, box 2, so a point's receiver id decides what shadows it (the sphere
    does not shadow itself, it shadows the floor); 100² water, so the GPU (llvmpipe here) is quick."""
    from test_gpu import sphere_receiver

    from addon.gpu_backend import require_gpu

    require_gpu()
    ball = sphere_receiver(SPHERE.centre, SPHERE.radius, n=32)
    unit = ball.normals  # the unit sphere's points: a latitude–longitude UV map
    ball.uv = np.stack([np.arctan2(unit[..., 1], unit[..., 0]) / (2 * np.pi) + 0.5,
                        np.arccos(np.clip(unit[..., 2], -1.0, 1.0)) / np.pi], axis=-1)
    return frame([box_occluder(BOX)], receivers=[floor_receiver(), ball], n=100)


def _cpu_light(state, positions, normals, receiver, shadows=True):
    rows = np.arange(len(state.beams))
    return irradiance_at_points(state.beams, positions, normals,
                                blocked_below=_blocked(state, rows, receiver, shadows))


@pytest.mark.gpu
def test_gpu_twins_equal_the_cpu_kernels(gpu_scene):
    """Every GPU kernel against its CPU twin with the underwater shadows, float32 rounding apart:
    the UV gather (a receiver uniform per dispatch) and the footprint splat (the same lit factor
    per pair) on the floor and on the sphere, rel-L1 ≤ 1e-4 (≈ 1e-6 measured); the camera view
    (the receiver id per pixel from the G-buffer) against the CPU at its G-buffer points, each
    with its own receiver's heights, ≤ 1e-4; and the preview's UV textures (one gather dispatch
    per receiver) likewise. The shadows matter: the CPU without them differs by > 1e-3 on the
    floor; a sphere point is never darkened by the sphere itself."""
    from test_gpu import look_at

    from addon import gpu_backend
    from addon.core.receivers.cpu_irradiance import resolve_irradiance
    from addon.gpu_backend.footprints_gpu import integrate_texels_gpu
    from addon.gpu_backend.screen import View
    from addon.ui.preview_gpu import UVCaustics

    state = gpu_scene
    assert state.reach is not None
    rows = np.arange(len(state.beams))
    for index, receiver in enumerate(state.receivers):
        points = rasterize_uv(receiver.uv, receiver.positions, receiver.normals, 48, 48)
        assert len(points.texel) > 500
        v, h = gpu_backend.shared("gather").light_sums(state, points.positions, rows, index)
        gpu = resolve_irradiance(state.beams, v, h, points.normals, "vector")
        cpu = _cpu_light(state, points.positions, points.normals, index)
        assert rel_l1(gpu, cpu) <= 1e-4, (index, rel_l1(gpu, cpu))
    floor = state.receivers[0]
    splat = integrate_texels_gpu(state.beams, floor.uv, floor.positions, floor.normals, 64, 64, state=state,
                                 receiver=0).irradiance
    exact = uv_exact(state, 0, 64).ravel()
    assert rel_l1(splat, exact) <= 1e-4
    assert rel_l1(uv_exact(state, 0, 64, shadows=False).ravel(), exact) > 1e-3

    eye, width, height = np.array([0.7, -1.1, 0.1]), 160, 120
    view = View(look_at(eye, np.array([0.0, -0.3, -0.9]), width, height), eye, width, height)
    result = gpu_backend.shared("screen").render(state, view, keep_gbuffer=True)
    covered = result.covered
    p, n = result.positions[covered], result.normals[covered]
    on_ball = np.abs(np.linalg.norm(p - SPHERE.centre, axis=1) - SPHERE.radius) < 0.01
    assert on_ball.sum() > 500 and (~on_ball).sum() > 5000
    cpu = np.zeros((len(p), 3))
    for index, mask in ((0, ~on_ball), (1, on_ball)):
        cpu[mask] = _cpu_light(state, p[mask], n[mask], index)
    assert rel_l1(result.image[covered], cpu) <= 1e-4
    ball = _cpu_light(state, p[on_ball], n[on_ball], 1)
    np.testing.assert_array_equal(ball, _cpu_light(state, p[on_ball], n[on_ball], 1, shadows=False))
    assert rel_l1(_cpu_light(state, p[on_ball], n[on_ball], 0), ball) > 1e-3  # so the id per pixel matters

    uv = UVCaustics(state, 48)
    samples = [gpu_backend.shared("uv_gbuffer").samples(frame_gpu_batch(state, k), 48, 48) for k in range(2)]
    from addon.pipeline import draw_uv  # what the UV textures hold (the preview calls the bake's path)

    values = np.concatenate([draw_uv(state, k, 48, 1, "vector", "gpu", "points").image.reshape(-1, 3)[s.texel]
                             for k, s in enumerate(samples)])
    cpu = np.concatenate([_cpu_light(state, s.positions, s.normals, k) for k, s in enumerate(samples)])
    assert rel_l1(values, cpu) <= 1e-4 and len(uv.textures) == 2


def frame_gpu_batch(state, index):
    from addon.gpu_backend.frame_gpu import frame_gpu

    return frame_gpu(state).receiver_batch(index)


@pytest.mark.gpu
def test_gpu_without_reach_is_bit_identical_to_shadows_off():
    """Nothing can shadow (the floor alone): the GPU kernels draw bit for bit what they draw with
    shadows off (the same shader variants, the same beams and textures)."""
    from test_gpu import look_at

    from addon import gpu_backend
    from addon.gpu_backend.footprints_gpu import integrate_texels_gpu
    from addon.gpu_backend.screen import View

    gpu_backend.require_gpu()
    on, off = frame([], n=80), frame([], n=80, shadows=False)
    assert on.reach is None
    eye = np.array([0.3, -2.0, 1.5])
    view = View(look_at(eye, np.array([0.0, 0.0, -1.0]), 96, 72), eye, 96, 72)
    images = [gpu_backend.shared("screen").render(st, view).image for st in (on, off)]
    np.testing.assert_array_equal(images[0], images[1])
    r = on.receivers[0]
    points = rasterize_uv(r.uv, r.positions, r.normals, 32, 32).positions
    sums = [gpu_backend.shared("gather").light_sums(st, points, None, 0) for st in (on, off)]
    np.testing.assert_array_equal(sums[0][0], sums[1][0])
    splats = [integrate_texels_gpu(st.beams, r.uv, r.positions, r.normals, 32, 32, state=st, receiver=0).irradiance
              for st in (on, off)]
    np.testing.assert_array_equal(splats[0], splats[1])

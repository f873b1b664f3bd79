"""The default bake frame's shortcuts (issue 21) change no result: a receiver of a few triangles
pairs every beam with each triangle instead of binning them (the binned pairs, and on a floor
exactly them, in their order; the same texels), and a bake of one receiver reuses the frame
build's own cull (the rows and spans of a fresh query); the default exact bake of the wavy
scene through them matches the stratified photon tracer (tests/reference/photon_tracer.py)."""

import numpy as np
from test_footprints import ISSUE_EXTENT, ISSUE_FIELD, ISSUE_TO_LIGHT, floor, quad_receiver

from addon.core.frame_state import SPAN_PAD, FrameOptions, build_frame_state
from addon.core.receivers import footprints
from addon.core.scene_data import ReceiverMesh, SceneData, WaterMesh
from addon.core.water.water_space import WaterSpace
from addon.pipeline import draw_uv
from helpers import IOR, field_beams, rel_l1, sun
from reference.height_fields import grid_mesh
from reference.photon_tracer import Plane, trace


def _pairs(beams, triangles, budget):
    return np.concatenate([np.stack([b, t], axis=1) for b, t in footprints.candidate_pairs(beams, triangles, budget)])


def test_few_triangle_receivers_get_the_binned_pairs(monkeypatch):
    """A floor (2 triangles): every beam tested against each triangle gives exactly the pairs the
    binning gives, in its order, whatever the pair budget. A floor, a wall and a tilted plane (6):
    a superset of them (the binning's sheared slabs are tighter than the box test alone) and the
    same texels to 1e-12 of the peak (the extra pairs deposit nothing)."""
    beams = field_beams(ISSUE_FIELD, ISSUE_EXTENT, 60, sun(ISSUE_TO_LIGHT))
    ground = floor(-1.5, 1.8, -1.2, 1.6, 0.0)
    wall = quad_receiver([[-1.0, 0.5, -0.2], [1.0, 0.5, -0.2], [1.0, 0.5, 0.9], [-1.0, 0.5, 0.9]],
                         [[0, 0], [0.5, 0], [0.5, 0.5], [0, 0.5]], [0.0, -1.0, 0.0])
    slope = quad_receiver([[-1.5, -1.5, -0.3], [1.5, -1.5, 0.2], [1.5, -0.5, 0.2], [-1.5, -0.5, -0.3]],
                          [[0.5, 0.5], [1, 0.5], [1, 1], [0.5, 1]], [-0.16, 0.0, 0.99])
    box = tuple(np.concatenate([ground[k], wall[k], slope[k]]) for k in range(3))
    for receiver in (ground, box):
        runs = {}
        for few in (True, False):
            if not few:
                monkeypatch.setattr(footprints, "FEW_TRIANGLES", 0)
            runs[few] = ([_pairs(beams, receiver[1], budget) for budget in (700, 200_000)],
                         footprints.integrate_texels(beams, *receiver, 96, 96).irradiance)
            monkeypatch.undo()
        (few_pairs, few_image), (binned_pairs, binned_image) = runs[True], runs[False]
        for a, b in zip(few_pairs, binned_pairs):
            assert len(b) > len(beams) // 2
            if receiver is ground:
                np.testing.assert_array_equal(a, b)
            else:
                key = a[:, 0] * 8 + a[:, 1]
                assert np.all(np.diff(key) > 0) and np.isin(b[:, 0] * 8 + b[:, 1], key).all() and len(a) > len(b)
        assert binned_image.max() > 0.0
        np.testing.assert_allclose(few_image, binned_image, rtol=0, atol=1e-12 * binned_image.max())


def _wave_scene(n):
    vertices, triangles = grid_mesh(ISSUE_FIELD, ISSUE_EXTENT, n)
    from addon.core.mesh import vertex_normals

    water = WaterMesh("Water", vertices, triangles, vertex_normals(vertices, triangles))
    return SceneData(WaterSpace(np.zeros(3), np.eye(3)), water,
                     [ReceiverMesh("Floor", *floor(-2.0, 2.0, -2.0, 2.0, 0.0))], sun(ISSUE_TO_LIGHT), IOR)


def test_one_receiver_bake_reuses_the_builds_cull_and_matches_photons():
    """The issue's wave scene at 120² (cubic normals, exact texels, shadows on): the build's
    unreached query, re-indexed for the beams it kept, answers the bake's own query (the same rows
    and spans as a fresh query of the updated hierarchy, flat or hierarchical); a state whose
    beams were replaced asks the hierarchy again. The 128² texels match 2 × 2·10⁶ stratified
    photons at 32² bins within the issue's budget (rel-L1 < 1.5%; the photons' own noise ≈ 0.2%)
    and hold the flux they bring to the floor to 0.3%."""
    state = build_frame_state(_wave_scene(120), FrameOptions(), 1)
    box = state.receiver_boxes[:1]
    assert len(state.answered) == 1
    assert isinstance(state.passes["unreached"], dict)  # some beams miss the floor: the kept ones are re-indexed
    for hierarchical in (False, True):
        fresh = state.hierarchy.cull_and_clamp((), box, hierarchical=hierarchical, pad=SPAN_PAD)
        reused = state.cull((), boxes=box)
        assert reused is state.answered[box.tobytes()][1]
        a, b = np.argsort(reused.rows), np.argsort(fresh.rows)
        np.testing.assert_array_equal(reused.rows[a], fresh.rows[b])
        np.testing.assert_array_equal(reused.z_lo[a], fresh.z_lo[b])
        np.testing.assert_array_equal(reused.z_hi[a], fresh.z_hi[b])
    image = draw_uv(state, 0, 128, 1, "vector", "cpu", "exact").image[:, :, 0]

    plane = Plane.horizontal(0.0, -2.0, 2.0, -2.0, 2.0, 32, 32)
    photons = [trace(ISSUE_FIELD, ISSUE_EXTENT, ISSUE_TO_LIGHT, 1.0, IOR, [plane], 2_000_000, seed=s).irradiance[0]
               for s in (3, 4)]
    reference = 0.5 * (photons[0] + photons[1])
    blocks = image.reshape(32, 4, 32, 4).mean(axis=(1, 3))
    noise = rel_l1(photons[0], photons[1]) / 2
    assert noise < 3e-3 and rel_l1(blocks, reference) < 1.5e-2
    bin_area, texel_area = (4.0 / 32) ** 2, (4.0 / 128) ** 2
    assert abs(image.sum() * texel_area - reference.sum() * bin_area) < 3e-3 * reference.sum() * bin_area

    state.beams = state.beams.subset(np.arange(0, len(state.beams), 2))
    assert state.cull((), boxes=box) is not state.answered[box.tobytes()][1]


def test_patch_areas_are_kept_per_receiver_and_stay_exact():
    """The patch areas of a receiver are made once and reused while its texel corners and
    m² per texel are the same: a 4×4 m floor at 64² texels has (4/64)² m² in every texel, twice;
    the floor moved to 2×2 m gets its own, (2/64)², not the first one's."""
    beams = field_beams(ISSUE_FIELD, ISSUE_EXTENT, 30, sun(ISSUE_TO_LIGHT))
    footprints._PATCHES.clear()
    big = [footprints.integrate_texels(beams, *floor(-2.0, 2.0, -2.0, 2.0, 0.0), 64, 64) for _ in range(2)]
    assert len(footprints._PATCHES) == 1
    for result in big:
        np.testing.assert_allclose(result.patch_area, (4.0 / 64) ** 2, rtol=1e-12)
    np.testing.assert_array_equal(big[0].irradiance, big[1].irradiance)
    small = footprints.integrate_texels(beams, *floor(-1.0, 1.0, -1.0, 1.0, 0.0), 64, 64)
    assert len(footprints._PATCHES) == 2
    np.testing.assert_allclose(small.patch_area, (2.0 / 64) ** 2, rtol=1e-12)
    small.patch_area[0] = 7.0  # the results are the caller's to change
    np.testing.assert_allclose(footprints.integrate_texels(beams, *floor(-1.0, 1.0, -1.0, 1.0, 0.0), 64, 64)
                               .patch_area, (2.0 / 64) ** 2, rtol=1e-12)


def test_unreached_query_reindexed_for_the_kept_beams_flat_and_hierarchical():
    """``_drop_unreached`` through the hierarchy (its rows in node order) and flat (sorted): the
    query it hands on for the beams it kept has the rows and spans of a fresh query of the
    updated hierarchy, both ways."""
    from addon.core.frame_state import CullPlanner, _drop_unreached
    from addon.core.light.hierarchy import BeamHierarchy

    data = _wave_scene(60)
    state = build_frame_state(data, FrameOptions(shadows=False), 1)
    boxes = np.array([[[-1.9, -1.9, 0.0], [0.3, 1.2, 0.0]], [[0.5, -1.0, 0.0], [1.6, 0.4, 0.2]]])
    for planner in (None, CullPlanner()):  # None: hierarchical
        hierarchy = BeamHierarchy.build(state.mesh.vertices, state.mesh.triangles)
        hierarchy.update(state.beams, state.z_bottom, levels=planner is None)
        kept, what, again = _drop_unreached(state.beams, hierarchy, boxes, state.z_bottom, False, planner)
        assert 0 < len(kept) < len(state.beams) and what["kept"] == len(kept)
        fresh = hierarchy.cull_and_clamp((), boxes, hierarchical=False, pad=SPAN_PAD)
        a, b = np.argsort(again.rows), np.argsort(fresh.rows)
        np.testing.assert_array_equal(again.rows[a], fresh.rows[b])
        np.testing.assert_array_equal(again.z_lo[a], fresh.z_lo[b])
        np.testing.assert_array_equal(again.z_hi[a], fresh.z_hi[b])

"""The per-frame plan (issue #12): every stage it leaves out changes nothing (bit for bit, or
within the stated tolerance for the accumulation mode), and the changes it must notice do make
it run the stage again. Core tests build frames from arrays (no Blender); the reuse of a whole
frame's files is tested through the bake command.
"""

import json
import os

import numpy as np
import pytest

from addon.core.frame_state import FrameOptions, build_frame_state
from addon.core.mesh import vertex_normals
from addon.core.planning.plan import MODE_TOLERANCE, choose_mode, parse_force
from addon.core.receivers.cpu_irradiance import irradiance_at_points
from addon.core.scene_data import OccluderMesh, ReceiverMesh, SceneData, WaterMesh
from addon.core.water.water_space import WaterSpace
from conftest import REPO_ROOT, run_blender
from helpers import IOR, sun, sun_to_light
from reference.height_fields import WaveField, grid_mesh

FIELD = WaveField([0.02, 0.015], [2 * np.pi / 0.7, 0.0], [0.0, 2 * np.pi / 0.5], z0=0.0)


def quad(name, corners, normal):
    c = np.asarray(corners, float)
    tris = np.array([[0, 1, 2], [0, 2, 3]])
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    return ReceiverMesh(name, uv[tris], c[tris], np.tile(normal, (2, 3, 1)).astype(float))


FLOOR = quad("Floor", [(-1, -1, -1), (1, -1, -1), (1, 1, -1), (-1, 1, -1)], (0, 0, 1))
FAR = quad("Far", [(8, 8, -1), (9, 8, -1), (9, 9, -1), (8, 9, -1)], (0, 0, 1))  # no beam reaches it
WALL = quad("Wall", [(-1.5, -1, -0.9), (-1.5, 1, -0.9), (-1.5, 1, -0.1), (-1.5, -1, -0.1)], (1, 0, 0))


def box(name, lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    corners = np.array([[lo[0] if i & 1 == 0 else hi[0], lo[1] if i & 2 == 0 else hi[1],
                         lo[2] if i & 4 == 0 else hi[2]] for i in range(8)])
    faces = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    tris = np.array([t for a, b, c, d in faces for t in ((a, b, c), (a, c, d))])
    return OccluderMesh(name, corners, tris)


def scene(receivers, occluders=(), tilt=25.0, n=40):
    vertices, triangles = grid_mesh(FIELD, (-2, 2, -2, 2), n)
    water = WaterMesh("Water", vertices, triangles, vertex_normals(vertices, triangles))
    return SceneData(WaterSpace(np.zeros(3), np.eye(3)), water, list(receivers), sun(sun_to_light(tilt)), IOR,
                     occluders=list(occluders))


def floor_image(state, index=0, mode="vector"):
    from addon.core.receivers.footprints import integrate_texels

    r = state.receivers[index]
    return integrate_texels(state.beams, r.uv, r.positions, r.normals, 32, 32).irradiance, \
        irradiance_at_points(state.beams, r.positions.mean(axis=1), r.normals.mean(axis=1), mode)


def test_beams_reaching_no_receiver_are_left_out_and_nothing_changes():
    """The water is wider than the floor: the beams that miss it are dropped before anything is
    drawn; the floor's texels are bit-identical to the frame that keeps them (forced)."""
    data = scene([FLOOR])
    planned = build_frame_state(data, FrameOptions(shadows=False), 0)
    forced = build_frame_state(data, FrameOptions(shadows=False, force=frozenset({"unreached"})), 0)
    dropped = planned.passes["unreached"]["dropped"]
    assert dropped > 0.3 * len(forced.beams) and len(planned.beams) == len(forced.beams) - dropped
    assert np.array_equal(floor_image(planned)[0], floor_image(forced)[0])
    assert "forced" in forced.passes["unreached"]


def test_a_receiver_no_beam_reaches_is_known_before_any_evaluation():
    """The far receiver: the hierarchy finds no beam for its box (so the bake writes zeros); the
    exact kernel forced on it finds nothing either; moving the sun so light reaches it is noticed."""
    data = scene([FLOOR, FAR], n=30)
    state = build_frame_state(data, FrameOptions(shadows=False), 0)
    assert len(state.cull((), boxes=state.receiver_boxes[1:2]).rows) == 0
    assert not floor_image(state, 1)[0].any()
    assert len(state.cull((), boxes=state.receiver_boxes[:1]).rows) > 0
    moved = scene([FLOOR, quad("Near", [(1.2, -0.5, -1), (1.9, -0.5, -1), (1.9, 0.5, -1), (1.2, 0.5, -1)],
                                (0, 0, 1))], n=30)
    lit = build_frame_state(moved, FrameOptions(shadows=False), 0)
    assert len(lit.cull((), boxes=lit.receiver_boxes[1:2]).rows) > 0


def test_light_visibility_runs_only_where_an_occluder_overlaps_the_water_in_light_space():
    """No occluder in the light's view: no ray is cast and the image equals the forced run's (which
    casts them all and finds no shadow); a board over the water is noticed and shadows."""
    away = box("Aside", (5, 5, 0.5), (6, 6, 0.6))  # beside the water: shadows nothing
    data = scene([FLOOR], [away])
    planned = build_frame_state(data, FrameOptions(), 0)
    forced = build_frame_state(data, FrameOptions(force=frozenset({"light_visibility"})), 0)
    assert planned.passes["light_visibility"].startswith("skipped")
    assert forced.passes["light_visibility"]["rays"] == len(data.water.vertices)
    assert np.array_equal(floor_image(planned)[0], floor_image(forced)[0])
    over = build_frame_state(scene([FLOOR], [box("Board", (-0.5, -0.5, 0.8), (0.5, 0.5, 0.9))]), FrameOptions(), 0)
    assert over.passes["light_visibility"]["shadowed"] > 0
    assert floor_image(over)[0].sum() < 0.9 * floor_image(planned)[0].sum()


def test_underwater_shadows_run_only_where_an_object_lies_between_the_water_and_another():
    """A floor and a wall side by side (neither above the other along the light): no underwater
    rays; forced, they find nothing to block and the floor is bit-identical. A box above the floor
    is noticed."""
    data = scene([FLOOR, WALL])
    planned = build_frame_state(data, FrameOptions(), 0)
    assert planned.reach is None and planned.passes["underwater_shadows"].startswith("skipped")
    forced = build_frame_state(data, FrameOptions(force=frozenset({"underwater"})), 0)
    assert forced.reach is not None
    assert np.array_equal(floor_image(planned)[0], floor_image(forced)[0])
    above = build_frame_state(scene([FLOOR], [box("Rock", (-0.2, -0.2, -0.8), (0.2, 0.2, -0.5))]), FrameOptions(), 0)
    assert above.reach is not None and isinstance(above.passes["underwater_shadows"], dict)


def test_mode_auto_picks_intensity_only_where_it_equals_vector_within_the_tolerance():
    """Level receivers: intensity, and its point values equal vector's within MODE_TOLERANCE; a
    wall makes it vector; exact integration and --force mode keep vector."""
    state = build_frame_state(scene([FLOOR]), FrameOptions(shadows=False), 0)
    mode, why = choose_mode("auto", state.beams, state.receivers, "points")
    assert mode == "intensity" and "within" in why
    _, vector = floor_image(state, mode="vector")
    _, intensity = floor_image(state, mode="intensity")
    assert np.all(np.abs(intensity - vector) <= MODE_TOLERANCE * np.maximum(vector, 1e-30))
    tilted = quad("Tilted", [(-1, -1, -1), (1, -1, -1.05), (1, 1, -1.05), (-1, 1, -1)], (0.025, 0, 0.9997))
    tilted_state = build_frame_state(scene([tilted]), FrameOptions(shadows=False), 0)
    mode, _ = choose_mode("auto", tilted_state.beams, tilted_state.receivers, "points")
    if mode == "intensity":  # within the stated bound: check it holds
        _, v = floor_image(tilted_state, mode="vector")
        _, i = floor_image(tilted_state, mode="intensity")
        assert np.all(np.abs(i - v) <= MODE_TOLERANCE * np.maximum(v, 1e-30))
    walls = build_frame_state(scene([FLOOR, WALL]), FrameOptions(shadows=False), 0)
    assert choose_mode("auto", walls.beams, walls.receivers, "points")[0] == "vector"
    assert choose_mode("auto", state.beams, state.receivers, "exact")[0] == "vector"
    assert choose_mode("auto", state.beams, state.receivers, "points", frozenset({"mode"}))[0] == "vector"


def test_force_names_are_checked():
    assert parse_force("all") == {"reuse", "unreached", "unlit", "light_visibility", "underwater", "mode",
                                  "shadow_cull"}
    assert parse_force("reuse,mode") == {"reuse", "mode"}
    with pytest.raises(ValueError, match="unknown stage"):
        parse_force("reuse,nothing")


@pytest.mark.blender
def test_a_still_pool_reuses_the_previous_frames_files_and_a_moving_light_does_not(tmp_path):
    """Static water, frames 1–3: frames 2 and 3 are hard links of frame 1's files, byte-identical to
    a bake that forces every frame; a light keyed to turn at frame 3 makes frame 3 baked again."""
    scenes = tmp_path / "scenes"
    built = run_blender("-b", "--python", REPO_ROOT / "tests/scenes/build_scenes.py", "--", scenes)
    assert built.returncode == 0, built.stderr

    def bake(name, out, *extra):
        result = run_blender("--command", "caustic_volumes", "bake", scenes / f"{name}.blend", "--frames", "1-3",
                             "--out", out, "--resolution", "16", "--backend", "cpu", "--explain", *extra)
        assert result.returncode == 0, result.stdout + result.stderr
        return result, json.loads((out / "bake.json").read_text())

    result, report = bake("flat", tmp_path / "planned")
    assert [f.get("repeats") for f in report["frames"]] == [None, 1, 1]
    assert "plan: frame 2: reuse: inputs equal frame 1's" in result.stdout
    first, third = tmp_path / "planned" / "Floor" / "0001.exr", tmp_path / "planned" / "Floor" / "0003.exr"
    assert os.path.samefile(first, third)
    _, forced = bake("flat", tmp_path / "forced", "--force", "reuse")
    assert all("repeats" not in f for f in forced["frames"])
    for frame in ("0001", "0002", "0003"):
        for kind in ("exr", "png"):
            assert (tmp_path / "planned" / "Floor" / f"{frame}.{kind}").read_bytes() == \
                (tmp_path / "forced" / "Floor" / f"{frame}.{kind}").read_bytes()
    _, turned = bake("light_turns_at_frame_3", tmp_path / "turned")
    assert [f.get("repeats") for f in turned["frames"]] == [None, 1, None]

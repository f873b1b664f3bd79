"""The pipeline (issue #14), in-process with ``bpy``: role resolution and scene reading from a
factory-reset scene, ``prepare`` once per frame and ``draw`` per view, counted.

Counts: a second draw of the same frame state at the same size creates no GPU object and
builds no beams; a new view runs no per-frame work; a new frame builds its beams once.
The flat-water values are checked against PHYSICS.md's S·cos θᵢ·T.
"""

import math

import numpy as np
import pytest

from conftest import flat_board_scene

pytestmark = pytest.mark.blender

SUN_STRENGTH, SUN_TILT = 2.0, math.radians(30.0)


@pytest.fixture
def scene(extension):
    """Flat water, a floor, a board above the water, a sun 30° from vertical (``flat_board_scene``)."""
    return flat_board_scene()


def flat_floor_irradiance(ior=1.333):
    """S·cos θᵢ·T(θᵢ) under flat water (PHYSICS.md), W/m²."""
    cos_i = math.cos(SUN_TILT)
    cos_t = math.sqrt(1 - (math.sin(SUN_TILT) / ior) ** 2)
    rs = (cos_i - ior * cos_t) / (cos_i + ior * cos_t)
    rp = (cos_t - ior * cos_i) / (cos_t + ior * cos_i)
    return SUN_STRENGTH * cos_i * (1 - 0.5 * (rs * rs + rp * rp))


def test_roles_are_resolved_from_names_roles_and_auto_detection(scene):
    from addon.blender.scene import resolve_roles

    roles = resolve_roles(scene)
    assert roles.water.name == "Water" and roles.light.name == "Sun"
    assert [o.name for o in roles.receivers] == ["Floor"]  # the board lies above the water
    assert [o.name for o in roles.occluders] == ["Board"]
    scene.objects["Board"].caustic_volumes.role = "IGNORE"
    assert resolve_roles(scene).occluders == []
    scene.objects["Floor"].caustic_volumes.role = "OCCLUDER"
    with pytest.raises(ValueError, match="no receivers"):
        resolve_roles(scene)


def test_scene_reading_puts_everything_in_water_space(scene):
    import bpy

    from addon.blender.scene import read_scene, resolve_roles

    scene.objects["Water"].location = (1e4, -2e4, 30.0)
    scene.objects["Floor"].location = (1e4, -2e4, 29.0)
    bpy.context.view_layer.update()
    data = read_scene(bpy.context.evaluated_depsgraph_get(), resolve_roles(scene), 1.333, occluders=True)
    assert np.allclose(data.space.origin, (1e4, -2e4, 30.0))
    assert np.abs(data.water.vertices).max() <= 2.0 + 1e-9  # centred on the water
    assert np.allclose(data.receivers[0].positions[..., 2], -1.0)
    assert data.occluders[0].name == "Board" and data.occluders[0].triangles.shape == (12, 3)
    assert np.allclose(data.light.direction, (-math.sin(SUN_TILT), 0.0, -math.cos(SUN_TILT)))


def test_prepare_builds_each_frame_once_and_reuses_the_hierarchy(scene, monkeypatch):
    import bpy

    from addon import pipeline
    from addon.blender.settings import SceneSettings
    from addon.core import frame_state

    builds = []
    original = frame_state.build_beams
    monkeypatch.setattr(frame_state, "build_beams", lambda *a, **k: builds.append(1) or original(*a, **k))
    scene_setup = pipeline.setup(scene, SceneSettings())
    with pipeline.frame_restored(scene):
        first = pipeline.prepare_frame(bpy.context, scene_setup, 1)
        image = pipeline.draw_uv(first, 0, 16).image
        pipeline.draw_uv(first, 0, 16)
        assert len(builds) == 1  # drawing twice builds nothing
        second = pipeline.prepare_frame(bpy.context, scene_setup, 2, previous=first)
    assert len(builds) == 2  # one build per frame
    assert second.hierarchy is first.hierarchy  # same topology: reused
    # The board above the water shadows part of the floor; everywhere else flat water's value.
    e = image[:, :, 0]
    lit = np.isclose(e, flat_floor_irradiance(), rtol=1e-9)
    assert lit.mean() > 0.7 and np.all(e[~lit] < flat_floor_irradiance()) and (~lit).any()
    assert image.shape == (16, 16, 3)
    assert "light_visibility" in first.passes and first.passes["light_visibility"]["shadowed"] > 0


@pytest.mark.gpu
def test_redrawing_a_frame_state_creates_no_gpu_object_and_a_new_view_no_frame_work(scene, monkeypatch):
    import bpy
    from test_gpu import look_at

    from addon import pipeline
    from addon.blender.settings import SceneSettings
    from addon.core.light import hierarchy as hierarchy_module
    from addon.gpu_backend import require_gpu, resources
    from addon.gpu_backend.screen import ScreenRenderer, View

    require_gpu()
    scene_setup = pipeline.setup(scene, SceneSettings(shadows=False))  # the board's shadow: tested elsewhere
    with pipeline.frame_restored(scene):
        state = pipeline.prepare_frame(bpy.context, scene_setup, 1)
    eye = np.array([0.3, -2.5, 1.2])
    view = View(look_at(eye, np.array([0, 0, -1.0]), 64, 48), eye, 64, 48)
    renderer = ScreenRenderer()
    first = renderer.render(state, view)
    created = dict(resources.created)
    updates = []
    original = hierarchy_module.BeamHierarchy.update
    monkeypatch.setattr(hierarchy_module.BeamHierarchy, "update",
                        lambda self, *a: updates.append(1) or original(self, *a))
    again = renderer.render(state, view)
    assert dict(resources.created) == created  # nothing allocated
    assert np.array_equal(again.image, first.image)
    assert first.image[first.covered].max() > 0
    moved_eye = eye + np.array([0.2, 0.0, 0.0])
    moved = renderer.render(state, View(look_at(moved_eye, np.array([0, 0, -1.0]), 64, 48), moved_eye, 64, 48))
    assert updates == []  # a new view: no per-frame work (the hierarchy is not updated again)
    assert dict(resources.created) == {**created, "texture": created["texture"] + 1}  # its draw list only
    assert moved.image.max() > 0
    covered = first.image[first.covered][:, 0]
    assert np.allclose(covered[covered > 0], flat_floor_irradiance(), rtol=1e-4)


@pytest.mark.gpu
def test_a_misspelt_uniform_is_an_error():
    from addon.gpu_backend import require_gpu, shaders

    require_gpu()
    program = shaders.composite(True, False)
    with pytest.raises(KeyError, match="declares no uniform 'ambiant'"):
        program.set("ambiant", 0.5)
    program.set("ambient", 0.5)  # declared: fine

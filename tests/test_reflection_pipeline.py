"""Reflected caustics through the pipeline, in-process with ``bpy``: a Blender scene read by
``pipeline.setup``/``prepare``, its reflected state (``core.reflection.reflected_frame_state``) baked
with ``pipeline.draw_uv`` (CPU exact, CPU points, GPU) and summed with the transmitted bake, as the
lead's ``bake_frame`` will. References: PHYSICS.md's closed forms on a wall crossing flat water,
S·R(θᵢ)·(n·(−r)) above the water and S·cos θᵢ·T·(n·(−d))/|d.z| below it.
"""

import math

import numpy as np
import pytest

pytestmark = pytest.mark.blender

STRENGTH, TILT, IOR = 2.0, math.radians(60.0), 1.333
SIZE = 32


def closed_forms():
    """(above, below): the reflected irradiance on a wall facing +x above flat water and the
    transmitted one under it, a sun ``TILT`` from vertical toward +x (its light travels toward −x)."""
    cos_i, sin_i = math.cos(TILT), math.sin(TILT)
    sin_t = sin_i / IOR
    cos_t = math.sqrt(1.0 - sin_t * sin_t)
    rs = (cos_i - IOR * cos_t) / (cos_i + IOR * cos_t)
    rp = (cos_t - IOR * cos_i) / (cos_t + IOR * cos_i)
    reflectance = 0.5 * (rs * rs + rp * rp)
    return STRENGTH * reflectance * sin_i, STRENGTH * cos_i * (1.0 - reflectance) * sin_t / cos_t


# The scene of ``wall_scene`` as a script: the command-line tests save it (with a camera or a canopy
# added) in a Blender of their own, so every test of the closed forms meets the same water, wall and sun.
WALL_SCENE = f"""
import bpy, math
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.mesh.primitive_grid_add(x_subdivisions=12, y_subdivisions=12, size=4.0)
bpy.context.active_object.name = "Water"
bpy.ops.mesh.primitive_plane_add(size=2.0, location=(-2.05, 0.0, 0.5), rotation=(0.0, math.radians(90.0), 0.0))
bpy.context.active_object.name = "Wall"
sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
sun.data.energy = {STRENGTH!r}
sun.rotation_euler = (0.0, {TILT!r}, 0.0)
bpy.context.scene.collection.objects.link(sun)
"""


@pytest.fixture
def wall_scene(extension):
    """Flat water (4 m grid at z = 0), a 2 m wall at x = −2.05 (5 cm past the water's edge, so it
    shades none of it from the sun) facing +x from z = −0.5 to 1.5 (UVs of Blender's plane), a sun of
    ``STRENGTH`` ``TILT`` from vertical, light toward −x."""
    import bpy

    exec(WALL_SCENE, {})
    bpy.context.view_layer.update()  # matrix_world of the sun
    return bpy.context.scene


def texel_heights(receiver, size, sub=8):
    """(size, size, sub²) water-space heights of sub² points over each texel (affine uv → position of
    the receiver's first triangle: a plane)."""
    uv, p = receiver.uv[0], receiver.positions[0]
    basis = np.linalg.solve(np.stack([uv[1] - uv[0], uv[2] - uv[0]], axis=1), np.eye(2))  # uv → barycentric
    f = (np.arange(size * sub) + 0.5) / (size * sub)
    u, v = np.meshgrid(f, f)
    b = np.einsum("ij,njk->nik", basis, (np.stack([u, v], -1) - uv[0]).reshape(-1, 2, 1))[..., 0]
    z = p[0, 2] + b[:, 0] * (p[1, 2] - p[0, 2]) + b[:, 1] * (p[2, 2] - p[0, 2])
    return z.reshape(size, sub, size, sub).transpose(0, 2, 1, 3).reshape(size, size, sub * sub)


@pytest.fixture
def states(wall_scene):
    from addon.blender.settings import SceneSettings
    from addon.core.light.reflection import reflected_frame_state
    from addon.pipeline import prepare, setup

    settings = SceneSettings(water="Water", receivers=["Wall"], light="Sun", ior=IOR, normals="mesh",
                             reflections=False)
    transmitted = prepare(wall_scene.view_layers[0].depsgraph, setup(wall_scene, settings), 1)
    assert transmitted.reflected is None
    return transmitted, reflected_frame_state(transmitted.scene, mesh=transmitted.mesh)


def test_prepare_adds_the_reflected_state_and_draw_uv_sums_both(wall_scene, states):
    """With reflections on (the default), ``pipeline.prepare`` builds the reflected state and records
    why, and ``draw_uv`` of the frame state is the transmitted bake plus the reflected one."""
    from addon.blender.settings import SceneSettings
    from addon.pipeline import draw_uv, prepare, setup

    settings = SceneSettings(water="Water", receivers=["Wall"], light="Sun", ior=IOR, normals="mesh")
    state = prepare(wall_scene.view_layers[0].depsgraph, setup(wall_scene, settings), 1)
    assert state.reflected is not None and state.passes["reflections"].startswith("receivers above the water: Wall")
    transmitted, reflected = states
    expected = draw_uv(transmitted, 0, SIZE).image + draw_uv(reflected, 0, SIZE).image
    assert np.allclose(draw_uv(state, 0, SIZE).image, expected, rtol=1e-12, atol=1e-15)


def test_wall_crossing_the_water_gets_both_lights(states):
    """draw_uv(transmitted) + draw_uv(reflected), exact CPU integration: texels wholly above the water
    within 1% of the reflected closed form, wholly below within 1% of the transmitted one (past the
    bands the 5 cm gap leaves dark: 0.05·cot 60° above, 0.05·cot θₜ below); each state alone lights
    only its own side (to rounding: the texel sums are prefix sums)."""
    from addon.pipeline import draw_uv

    transmitted, reflected = states
    assert [r.name for r in reflected.receivers] == ["Wall"]
    z = texel_heights(transmitted.receivers[0], SIZE)
    above, below = z.min(axis=2) > 0.03, z.max(axis=2) < -0.06
    assert above.sum() > 0.3 * SIZE * SIZE and below.sum() > 0.1 * SIZE * SIZE
    t_image = draw_uv(transmitted, 0, SIZE).image
    r_image = draw_uv(reflected, 0, SIZE).image
    total = t_image + r_image
    e_above, e_below = closed_forms()
    assert np.allclose(total[above], e_above, rtol=0.01)
    assert np.allclose(total[below], e_below, rtol=0.01)
    assert r_image[below].max() <= 1e-9 * e_above and t_image[above].max() <= 1e-9 * e_below  # rounding only


def test_point_samples_agree(states):
    """The pipeline's point kernel (integration='points', vector mode) on the reflected state: texels
    wholly above the water within 1% of the closed form."""
    from addon.pipeline import draw_uv

    transmitted, reflected = states
    z = texel_heights(transmitted.receivers[0], SIZE)
    image = draw_uv(reflected, 0, SIZE, samples=2, mode="vector", integration="points").image
    assert np.allclose(image[z.min(axis=2) > 0.03], closed_forms()[0], rtol=0.01)
    assert not image[z.max(axis=2) < 0.0].any()  # no sample below the water is lit


@pytest.mark.gpu
def test_gpu_bake_of_the_reflected_state_matches_the_cpu(states):
    """draw_uv(backend='gpu') of the reflected state (beams and mirrored receivers uploaded as any
    state's) within 1e-4 relative of the CPU exact bake."""
    from addon.pipeline import draw_uv

    _, reflected = states
    cpu = draw_uv(reflected, 0, SIZE).image
    gpu = draw_uv(reflected, 0, SIZE, backend="gpu").image
    assert np.abs(gpu - cpu).max() <= 1e-4 * cpu.max()


def test_bake_frame_writes_the_reflected_state_as_it_is(states, tmp_path):
    """bake.bake_frame accepts the reflected state unchanged: its EXR for the wall holds draw_uv's image
    (float32), which equals core.reflection.bake_reflected's; the record counts the reflected beams."""
    import bpy

    from addon.blender.settings import BakeSettings
    from addon.commands.bake import bake_frame
    from addon.core.light.reflection import bake_reflected
    from addon.pipeline import draw_uv

    _, reflected = states
    settings = BakeSettings(frames=(1,), out_dir=str(tmp_path), resolution=SIZE, previews=False)
    record = bake_frame(reflected, settings, backend="cpu")
    assert record["beams"] == len(reflected.beams)
    image = bpy.data.images.load(record["receivers"]["Wall"]["exr"])
    pixels = np.empty(SIZE * SIZE * 4, np.float32)
    image.pixels.foreach_get(pixels)
    bpy.data.images.remove(image)
    expected = draw_uv(reflected, 0, SIZE).image
    assert np.allclose(pixels.reshape(SIZE, SIZE, 4)[..., :3], expected, rtol=1e-6, atol=1e-9)
    assert np.array_equal(bake_reflected(reflected, 0, SIZE), expected)

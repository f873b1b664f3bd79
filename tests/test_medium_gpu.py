"""Water as a medium on the GPU (needs Blender ≥ 5.2's gpu): the UV gather's absorption against
the analytic exp(−σ·L) under flat water and against the CPU point kernel under waves; the shafts
pass against the CPU single-scattering integral (``core.medium.shaft_radiance``)."""

import math

import numpy as np
import pytest

from addon.core.receivers.cpu_irradiance import irradiance_at_points
from addon.core.water.medium import check_medium
from helpers import IOR, field_beams, rel_l1, sun, sun_to_light
from reference.height_fields import WaveField

pytestmark = pytest.mark.gpu

EXTENT = (-2.0, 2.0, -2.0, 2.0)
SIGMA = np.array([0.45, 0.07, 0.02])


@pytest.fixture(scope="module")
def gather():
    from addon.gpu_backend import gather, require_gpu

    require_gpu()
    return gather


def test_gpu_gather_absorption_on_flat_water(gather):
    """Floor 1.5 m under flat water, sun 40°: each channel within 0.5% of the clear value times
    exp(−σ·depth/cos θ_t) (analytic), in both modes."""
    beams = field_beams(WaveField.flat(), EXTENT, 21, sun(sun_to_light(40.0), 2.0, (1.0, 0.5, 0.25)))
    g = np.linspace(-0.4, 0.4, 17)
    x, y = np.meshgrid(g, g)
    points = np.stack([x.ravel(), y.ravel(), np.full(x.size, -1.5)], axis=1)
    normals = np.tile([0, 0, 1.0], (len(points), 1))
    cos_t = math.sqrt(1.0 - (math.sin(math.radians(40.0)) / IOR) ** 2)
    for mode in ("vector", "intensity"):
        clear = gather.irradiance_at_points_gpu(beams, points, normals, mode)
        absorbed = gather.irradiance_at_points_gpu(beams, points, normals, mode, medium=check_medium(SIGMA))
        expected = clear * np.exp(-SIGMA * 1.5 / cos_t)[None, :]
        assert np.all(clear > 0)
        assert np.max(np.abs(absorbed / expected - 1.0)) < 5e-3


def test_gpu_gather_absorption_matches_cpu_under_waves(gather):
    """Waves, tilted receivers, coloured medium: GPU per-channel irradiance against the CPU kernel,
    rel-L1 ≤ 1% per channel (float32 against float64)."""
    field = WaveField([0.02, 0.015], [9.0, -4.0], [3.0, 9.0], [0.3, 1.1])
    beams = field_beams(field, EXTENT, 50, sun(sun_to_light(25.0, 30.0)))
    rng = np.random.default_rng(3)
    points = np.column_stack([rng.uniform(-0.6, 0.6, (2000, 2)), rng.uniform(-1.5, -0.3, 2000)])
    normals = rng.normal(size=(2000, 3)) + [0, 0, 2.0]
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    medium = check_medium(SIGMA, (0.05, 0.05, 0.05))
    gpu = gather.irradiance_at_points_gpu(beams, points, normals, "vector", medium=medium)
    cpu = irradiance_at_points(beams, points, normals, "vector", medium=medium)
    for c in range(3):
        assert rel_l1(gpu[:, c], cpu[:, c]) <= 1e-2
    assert np.all(np.isfinite(gpu))



def test_gpu_gather_absorption_with_underwater_shadows(gather):
    """A ball shadows the floor (``state.reach``, REACH and MEDIUM together): the gather's
    per-channel irradiance against the CPU kernel with ``blocked_below`` and the medium, rel-L1 ≤ 1%."""
    from test_gpu import sphere_receiver

    from addon.core.frame_state import FrameState
    from addon.core.occlusion import shadows
    from addon.core.scene_data import ReceiverMesh

    beams = field_beams(WaveField([0.02], [9.0], [3.0]), (-1.0, 1.0, -1.0, 1.0), 30, sun(sun_to_light(20.0)))
    c = np.array([[-1, -1, -1.2], [1, -1, -1.2], [1, 1, -1.2], [-1, 1, -1.2]], float)
    tris = np.array([[0, 1, 2], [0, 2, 3]])
    floor = ReceiverMesh("Floor", np.zeros((2, 3, 2)), c[tris], np.tile([0, 0, 1.0], (2, 3, 1)), np.ones(3))
    ball = sphere_receiver(np.array([0.0, 0.0, -0.6]), 0.25, 12)
    state = FrameState.from_arrays(beams, [floor, ball])
    state.reach = shadows.refracted_reach(beams, [floor, ball])
    g = np.linspace(-0.6, 0.6, 41)
    x, y = np.meshgrid(g, g)
    points = np.stack([x.ravel(), y.ravel(), np.full(x.size, -1.2)], axis=1)
    normals = np.tile([0, 0, 1.0], (len(points), 1))
    medium = check_medium(SIGMA, 0.1)
    v, h = gather.GatherPass().light_sums(state, points, None, 0, medium=medium)
    gpu = gather.resolve_irradiance(beams, v, h, normals, "vector")
    blocked = state.reach.corner_heights(np.arange(len(beams)), 0)
    cpu = irradiance_at_points(beams, points, normals, blocked_below=blocked, medium=medium)
    free = irradiance_at_points(beams, points, normals, medium=medium)
    assert cpu.sum() < 0.95 * free.sum()  # the ball's shadow is on the floor
    for channel in range(3):
        assert rel_l1(gpu[:, channel], cpu[:, channel]) <= 1e-2

@pytest.fixture(scope="module")
def shafts():
    from addon.gpu_backend import require_gpu, screen, shafts

    require_gpu()
    return shafts, screen


def quad(name, corners, normal):
    from addon.core.scene_data import ReceiverMesh

    c = np.asarray(corners, float)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    tris = np.array([[0, 1, 2], [0, 2, 3]])
    return ReceiverMesh(name, uv[tris], c[tris], np.tile(normal, (2, 3, 1)).astype(float), np.array([0.8, 0.8, 0.8]))


def ortho_along_x(eye, half_width, half_height, near, far):
    """Orthographic camera at ``eye`` looking along +x (up +z): water space → clip, float64."""
    from addon.core.light.hierarchy import look_at_matrix

    proj = np.diag([1.0 / half_width, 1.0 / half_height, -2.0 / (far - near), 1.0])
    proj[2, 3] = -(far + near) / (far - near)
    return proj @ look_at_matrix(eye, np.asarray(eye) + [1.0, 0.0, 0.0])


def test_gpu_shafts_flat_water_are_analytic(shafts):
    """Horizontal orthographic camera in flat water (rows 0.4–0.6 m down), a wall 3 m from the
    camera's plane, sun 30°, pure-water absorption, σ_s = (0.05, 0.1, 0.2), g = 0.6: every pixel within
    3% of σ_s·p·E⊥₀·exp(−σ_t·h/cos θ_t)·(1 − exp(−σ_t·D))/σ_t at its own depth h (analytic)."""
    from test_medium_shafts import analytic

    module, _ = shafts
    beams = field_beams(WaveField.flat(), (-3.0, 3.0, -3.0, 3.0), 31, sun(sun_to_light(30.0), 2.0, (1.0, 0.8, 0.6)))
    wall = quad("Wall", [[1.5, 1.5, -1.5], [1.5, -1.5, -1.5], [1.5, -1.5, -0.01], [1.5, 1.5, -0.01]], [-1, 0, 0])
    eye = np.array([-1.5, 0.0, -0.5])
    width, height = 64, 16
    vp = ortho_along_x(eye, 1.0, 0.1, 0.0, 10.0)
    medium = check_medium(SIGMA, (0.05, 0.1, 0.2), 0.6)
    result = module.render_shafts(beams, [wall], vp, eye, width, height, medium)
    image = result.image.reshape(height, width, 3)
    depth = 0.5 - 0.1 * ((np.arange(height) + 0.5) / height * 2 - 1)  # bottom row first: deepest
    expected = np.stack([analytic(medium, 30.0, h, 3.0, (1.0, 0.0, 0.0), 2.0, (1.0, 0.8, 0.6)) for h in depth])
    assert result.drawn > 0
    assert np.max(np.abs(image / expected[:, None, :] - 1.0)) < 0.03


@pytest.mark.parametrize("where", ["under", "above"])
def test_gpu_shafts_match_the_cpu_integral(shafts, where):
    """Waves, perspective camera under or above the water, a floor and a wall ending the rays:
    the GPU pass against ``shaft_radiance`` on the same pixel rays (from the near plane) and G-buffer
    ends, rel-L1 ≤ 1%
    per channel (float32 against float64); finite everywhere."""
    from addon.core.light.hierarchy import look_at_matrix, perspective_matrix
    from addon.core.water.medium import FAR, shaft_radiance

    module, screen = shafts
    field = WaveField([0.02, 0.015], [9.0, -4.0], [3.0, 9.0], [0.3, 1.1])
    beams = field_beams(field, (-1.0, 1.0, -1.0, 1.0), 40, sun(sun_to_light(25.0, 30.0)))
    floor = quad("Floor", [[-1, -1, -1.2], [1, -1, -1.2], [1, 1, -1.2], [-1, 1, -1.2]], [0, 0, 1])
    wall = quad("Wall", [[-0.9, -1, -1.2], [-0.9, 1, -1.2], [-0.9, 1, 0.2], [-0.9, -1, 0.2]], [1, 0, 0])
    eye = np.array([0.5, 0.4, -0.3]) if where == "under" else np.array([0.3, -2.0, 0.8])
    target = np.array([-0.6, -0.2, -0.9]) if where == "under" else np.array([0.0, 0.0, -0.8])
    width, height = 48, 36
    vp = perspective_matrix(60.0, width / height, 0.05, 20.0) @ look_at_matrix(eye, target)
    medium = check_medium(SIGMA, (0.2, 0.25, 0.3), 0.5)
    result = module.render_shafts(beams, [floor, wall], vp, eye, width, height, medium)
    view = screen.render_view(beams, [floor, wall], vp, eye, width, height, keep_gbuffer=True)
    o, v = module.view_rays(vp, eye, width, height)
    p = view.positions.reshape(-1, 3)
    s_max = np.where(view.covered.ravel(), np.sum((p - o) * v, axis=1), FAR)
    cpu = shaft_radiance(beams, o, v, s_max, medium, z_bottom=-1.2, s_min=module.near_distance(vp, o, v))
    gpu = result.image.reshape(-1, 3)
    assert np.all(np.isfinite(gpu)) and cpu.sum() > 0
    for c in range(3):
        assert rel_l1(gpu[:, c], cpu[:, c]) <= 1e-2


def bench(width=320, height=240, n=80, repeats=3, nodes=4):
    """Seconds of the screen pass's beam accumulation and of the shafts pass for one view (under
    the water, the pool of ``test_gpu``), best of ``repeats``; prints them. Run (docs/medium.md):
    ``.venv/bin/python -c "import sys; sys.path[:0] = ['.', 'tests']; import bpy, gpu; gpu.init();
    import test_medium_gpu as t; t.bench()"``."""
    from addon.core.frame_state import FrameState
    from addon.core.light.hierarchy import look_at_matrix, perspective_matrix
    from addon.gpu_backend import require_gpu, screen, shafts

    require_gpu()
    field = WaveField([0.02, 0.015], [9.0, -4.0], [3.0, 9.0], [0.3, 1.1])
    beams = field_beams(field, (-1.0, 1.0, -1.0, 1.0), n, sun(sun_to_light(25.0, 30.0)))
    floor = quad("Floor", [[-1, -1, -1.2], [1, -1, -1.2], [1, 1, -1.2], [-1, 1, -1.2]], [0, 0, 1])
    wall = quad("Wall", [[-0.9, -1, -1.2], [-0.9, 1, -1.2], [-0.9, 1, 0.2], [-0.9, -1, 0.2]], [1, 0, 0])
    eye, target = np.array([0.5, 0.4, -0.3]), np.array([-0.6, -0.2, -0.9])
    vp = perspective_matrix(60.0, width / height, 0.05, 20.0) @ look_at_matrix(eye, target)
    state = FrameState.from_arrays(beams, [floor, wall])
    view = screen.View(vp, eye, width, height)
    renderer, shaft_pass = screen.ScreenRenderer(), shafts.ShaftPass()
    medium = check_medium(SIGMA, 0.1, 0.8)
    best = {}
    for _ in range(repeats):
        r = renderer.render(state, view, timed=True)
        s = shaft_pass.render(state, view, medium, timed=True, nodes=nodes)
        for key, value in (("beam accumulation", r.timing["beam accumulation"]), ("shafts", s.timing["shafts"])):
            best[key] = min(best.get(key, np.inf), value)
    print(f"{len(beams)} beams, {width}x{height}: screen drew {r.drawn}, shafts drew {s.drawn}; "
          + ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in best.items()))
    return best



def test_gpu_shafts_with_underwater_shadows_match_the_cpu(shafts):
    """A ball in the water shadows the beams (``state.reach``): the GPU pass against the CPU integral
    with ``blocked_below = reach.corner_heights(rows, -1)``, rel-L1 ≤ 1% per channel; the ball
    takes light out (less than without shadows)."""
    from test_gpu import sphere_receiver

    from addon.core.frame_state import FrameState
    from addon.core.light.hierarchy import look_at_matrix, perspective_matrix
    from addon.core.occlusion import shadows
    from addon.core.water.medium import FAR, shaft_radiance

    module, screen = shafts
    beams = field_beams(WaveField([0.02], [9.0], [3.0]), (-1.0, 1.0, -1.0, 1.0), 30, sun(sun_to_light(20.0)))
    floor = quad("Floor", [[-1, -1, -1.2], [1, -1, -1.2], [1, 1, -1.2], [-1, 1, -1.2]], [0, 0, 1])
    ball = sphere_receiver(np.array([0.0, 0.0, -0.5]), 0.25, 12)
    state = FrameState.from_arrays(beams, [floor, ball])
    state.reach = shadows.refracted_reach(beams, [floor, ball])
    eye, target = np.array([-0.1, -0.95, -0.95]), np.array([-0.1, 0.5, -0.95])
    width, height = 40, 30
    vp = perspective_matrix(70.0, width / height, 0.05, 20.0) @ look_at_matrix(eye, target)
    view = screen.View(vp, eye, width, height)
    medium = check_medium(SIGMA, 0.3, 0.3)
    renderer = screen.ScreenRenderer()
    gpu_image = module.ShaftPass().render(state, view, medium).image.reshape(-1, 3)
    seen = renderer.render(state, view, keep_gbuffer=True)
    o, v = module.view_rays(vp, eye, width, height)
    s_max = np.where(seen.covered.ravel(), np.sum((seen.positions.reshape(-1, 3) - o) * v, axis=1), FAR)
    common = {"z_bottom": state.z_bottom, "s_min": module.near_distance(vp, o, v)}
    blocked = state.reach.corner_heights(np.arange(len(beams)), -1)
    cpu = shaft_radiance(beams, o, v, s_max, medium, blocked_below=blocked,
                         bias=shadows.reach_bias(state.receiver_boxes), **common)
    free = shaft_radiance(beams, o, v, s_max, medium, **common)
    assert cpu.sum() < 0.97 * free.sum()  # 0.96
    for c in range(3):
        assert rel_l1(gpu_image[:, c], cpu[:, c]) <= 1e-2


def test_gpu_shafts_end_at_occluders(shafts):
    """An occluder (not a receiver) across the flat-water test's view 1.5 m from the camera ends
    its rays there: every pixel within 3% of the analytic value with D = 1.5 m."""
    from test_medium_shafts import analytic

    from addon.core.scene_data import OccluderMesh

    module, _ = shafts
    beams = field_beams(WaveField.flat(), (-3.0, 3.0, -3.0, 3.0), 31, sun(sun_to_light(30.0), 2.0))
    wall = quad("Wall", [[1.5, 1.5, -1.5], [1.5, -1.5, -1.5], [1.5, -1.5, -0.01], [1.5, 1.5, -0.01]], [-1, 0, 0])
    panel = OccluderMesh("Panel", np.array([[0.0, -1.5, -1.5], [0.0, 1.5, -1.5], [0.0, 1.5, -0.01],
                                            [0.0, -1.5, -0.01]]), np.array([[0, 1, 2], [0, 2, 3]]))
    eye = np.array([-1.5, 0.0, -0.5])
    medium = check_medium(SIGMA, 0.1)
    result = module.render_shafts(beams, [wall], ortho_along_x(eye, 1.0, 0.1, 0.0, 10.0), eye, 32, 8, medium,
                                  occluders=[panel])
    depth = 0.5 - 0.1 * ((np.arange(8) + 0.5) / 8 * 2 - 1)
    expected = np.stack([analytic(medium, 30.0, h, 1.5, (1.0, 0.0, 0.0), 2.0, (1.0, 1.0, 1.0)) for h in depth])
    assert np.max(np.abs(result.image.reshape(8, 32, 3) / expected[:, None, :] - 1.0)) < 0.03

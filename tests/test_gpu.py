"""GPU backend against the CPU backend and the photon reference (needs Blender ≥ 5.2's gpu).

The screen pass is checked on synthetic receivers seen by a numpy camera, above and
under the water (inside the beams), against the CPU evaluated at the G-buffer's points.
"""

import numpy as np
import pytest
from test_beams_vs_photons import BOUNDS, EXTENT, FIELD, FLOOR, TO_LIGHT

from addon.core.light.hierarchy import look_at_matrix, perspective_matrix
from addon.core.receivers.cpu_irradiance import irradiance_at_points
from helpers import IOR, field_beams, plane_bin_average, rel_l1, sun, sun_to_light
from reference.height_fields import WaveField
from reference.photon_tracer import Plane, trace

pytestmark = pytest.mark.gpu


@pytest.fixture(scope="module")
def gpu_backend():
    from addon.gpu_backend import gather, require_gpu, screen

    require_gpu()
    return gather, screen


def quad_receiver(name, corners, normal, albedo=(0.8, 0.8, 0.8)):
    """A two-triangle ``ReceiverMesh`` over four corners (counter-clockwise), UV 0..1."""
    from addon.core.scene_data import ReceiverMesh

    c = np.asarray(corners, float)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    tris = np.array([[0, 1, 2], [0, 2, 3]])
    return ReceiverMesh(name, uv[tris], c[tris], np.tile(normal, (2, 3, 1)).astype(float), np.array(albedo))


def sphere_receiver(centre, radius, n=24):
    from addon.core.scene_data import ReceiverMesh

    theta, phi = np.meshgrid(np.linspace(0, np.pi, n + 1), np.linspace(0, 2 * np.pi, 2 * n + 1), indexing="ij")
    p = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1)
    i, j = np.meshgrid(np.arange(n), np.arange(2 * n), indexing="ij")
    a, b, c, d = (i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)
    tris = np.stack([np.stack([p[a], p[b], p[c]], 2), np.stack([p[a], p[c], p[d]], 2)], 2).reshape(-1, 3, 3)
    uv = np.zeros(tris.shape[:2] + (2,))
    return ReceiverMesh("Sphere", uv, centre + radius * tris, tris, np.array([0.5, 0.6, 0.7]))


def look_at(eye, target, width, height, fov_degrees=60.0, near=0.05, far=50.0):
    """OpenGL perspective × view matrix (4×4, float64) looking from ``eye`` to ``target``."""
    return perspective_matrix(fov_degrees, width / height, near, far) @ look_at_matrix(eye, target)


POOL = [
    quad_receiver("Floor", [[-1, -1, -1.2], [1, -1, -1.2], [1, 1, -1.2], [-1, 1, -1.2]], [0, 0, 1]),
    quad_receiver("Wall", [[-0.9, -1, -1.2], [-0.9, 1, -1.2], [-0.9, 1, 0.2], [-0.9, -1, 0.2]], [1, 0, 0]),
    sphere_receiver(np.array([0.2, 0.1, -0.7]), 0.25),
]


@pytest.mark.parametrize("view", ["above", "under"])
@pytest.mark.parametrize("mode", ["vector", "intensity"])
def test_screen_pass_matches_cpu(gpu_backend, view, mode):
    """Camera render of floor, wall and sphere: GPU irradiance per pixel against the CPU
    backend at the G-buffer's points, rel-L1 ≤ 1% (float32 against float64: ~1e-5)."""
    _, screen = gpu_backend
    beams = field_beams(FIELD, EXTENT, 60, sun(TO_LIGHT))
    eye = np.array([0.3, -2.5, 1.2]) if view == "above" else np.array([0.5, 0.4, -0.3])
    target = np.array([0.0, 0.0, -1.0]) if view == "above" else np.array([-0.6, -0.2, -1.1])
    width, height = 160, 120
    result = screen.render_view(beams, POOL, look_at(eye, target, width, height), eye, width, height,
                                mode, keep_gbuffer=True)
    covered = result.covered
    assert covered.mean() > 0.15
    cpu = irradiance_at_points(beams, result.positions[covered], result.normals[covered], mode)
    assert cpu.sum() > 0
    assert rel_l1(result.image[covered], cpu) <= 1e-2
    assert np.all(np.isfinite(result.image)) and np.all(result.image[~covered] == 0)


def test_shaded_pass_is_the_papers_lighting_model(gpu_backend):
    """Shaded = albedo·(K_a + E)/π per pixel, with E the irradiance pass."""
    _, screen = gpu_backend
    beams = field_beams(FIELD, EXTENT, 40, sun(TO_LIGHT))
    eye, width, height = np.array([0.3, -2.5, 1.2]), 96, 72
    vp = look_at(eye, np.array([0, 0, -1.0]), width, height)
    e = screen.render_view(beams, POOL, vp, eye, width, height)
    shaded = screen.render_view(beams, POOL, vp, eye, width, height, shaded=True, ambient=0.3)
    # the floor and wall have albedo 0.8; the sphere (0.5, 0.6, 0.7)
    ratio = shaded.image[e.covered] * np.pi  # radiance × π = albedo·(K_a + E)
    expected_floor = 0.8 * (0.3 + e.image[e.covered])
    close = np.isclose(ratio, expected_floor, rtol=1e-5, atol=1e-6).all(axis=1)
    assert close.mean() > 0.5  # every floor/wall pixel; sphere pixels have another albedo
    sphere = ~close
    expected = np.array([0.5, 0.6, 0.7]) * (0.3 + e.image[e.covered][sphere])
    assert np.allclose(ratio[sphere], expected, rtol=1e-5, atol=1e-6)


def test_uv_gather_matches_cpu_and_photons(gpu_backend):
    """GPU gather at the photon floor's bins: within the same rel-L1 bound as the CPU (200²)
    and within 1e-4 of the CPU itself."""
    gather, _ = gpu_backend
    photons = trace(FIELD, EXTENT, TO_LIGHT, 1.0, IOR, [FLOOR], 10_000_000, seed=1).irradiance[0]
    beams = field_beams(FIELD, EXTENT, 200, sun(TO_LIGHT))
    gpu_floor = plane_bin_average(beams, FLOOR, evaluate=gather.irradiance_at_points_gpu)
    cpu_floor = plane_bin_average(beams, FLOOR)
    assert rel_l1(gpu_floor, photons) <= BOUNDS[200]
    assert rel_l1(gpu_floor, cpu_floor) <= 1e-4


@pytest.mark.parametrize("backend", ["cpu", "gpu"])
def test_vertical_wall_vector_mode_matches_photons(gpu_backend, backend):
    """A wall under wavy water facing the light: ``vector`` mode matches the photon
    reference's wall irradiance (rel-L1 ≤ 2%); ``intensity`` mode (the flat-water cosine)
    departs from it by more than 3% (the paper's Figure 3)."""
    gather, _ = gpu_backend
    evaluate = gather.irradiance_at_points_gpu if backend == "gpu" else irradiance_at_points
    to_light = sun_to_light(40.0)  # light travels toward −x, onto a wall facing +x
    field = WaveField([0.03, 0.02], [5.0, 2.0], [1.5, -6.0], [0.0, 1.0])
    wall = Plane.vertical_x(-0.6, -0.5, 0.5, -1.0, -0.2, 24, 16, facing=1)
    photons = trace(field, (-1.5, 1.5, -1.5, 1.5), to_light, 1.0, IOR, [wall], 6_000_000, seed=5).irradiance[0]
    beams = field_beams(field, (-1.5, 1.5, -1.5, 1.5), 200, sun(to_light))
    vector = plane_bin_average(beams, wall, mode="vector", evaluate=evaluate)
    intensity = plane_bin_average(beams, wall, mode="intensity", evaluate=evaluate)
    assert rel_l1(vector, photons) <= 0.02
    assert rel_l1(intensity, photons) > 0.03
    print(f"{backend}: wall rel-L1 vector {rel_l1(vector, photons):.4f}, intensity {rel_l1(intensity, photons):.4f}")


def test_uv_gbuffer_matches_the_cpu_rasteriser(gpu_backend):
    """The GPU's UV-space G-buffer shows the same texels as ``core.uv_raster`` (up to texels
    whose centre lies on a triangle edge) with the same surface points and normals."""
    from addon.core.receivers.uv_raster import rasterize_uv
    from addon.core.scene_data import ReceiverMesh
    from addon.gpu_backend.uv_gbuffer import texel_samples_gpu

    # A curved wall (a quarter cylinder, r = 1 m, 1 m tall) unwrapped without overlaps.
    a, z = np.meshgrid(np.linspace(0, np.pi / 2, 13), np.linspace(-1.2, -0.2, 7), indexing="ij")
    grid = np.stack([np.cos(a), np.sin(a), z], -1)
    uvs = np.stack([a / (np.pi / 2), z + 1.2], -1)
    normals = np.stack([-np.cos(a), -np.sin(a), 0 * z], -1)
    i, j = np.meshgrid(np.arange(12), np.arange(6), indexing="ij")
    corners = [(i, j), (i + 1, j), (i + 1, j + 1), (i, j), (i + 1, j + 1), (i, j + 1)]
    pick = lambda arr: np.stack([arr[c] for c in corners], 2).reshape(-1, 3, arr.shape[-1])  # noqa: E731
    receiver = ReceiverMesh("Curved", pick(uvs), pick(grid), pick(normals), np.full(3, 0.8))
    gpu_samples = texel_samples_gpu(receiver, 64, 32)
    cpu_samples = rasterize_uv(receiver.uv, receiver.positions, receiver.normals, 64, 32)
    common, gi, ci = np.intersect1d(gpu_samples.texel, cpu_samples.texel, return_indices=True)
    assert len(common) >= 0.97 * max(len(gpu_samples.texel), len(cpu_samples.texel))
    assert np.allclose(gpu_samples.positions[gi], cpu_samples.positions[ci], atol=1e-5)
    assert np.allclose(gpu_samples.normals[gi], cpu_samples.normals[ci], atol=1e-4)


def test_gather_in_chunks_equals_one_dispatch(gpu_backend, monkeypatch):
    """Splitting points, beams and candidate lists into several dispatches (as for meshes of
    millions of beams) gives the same sums as one dispatch (float32 rounding only)."""
    gather, _ = gpu_backend
    beams = field_beams(FIELD, EXTENT, 40, sun(TO_LIGHT))
    rng = np.random.default_rng(3)
    points = np.c_[rng.uniform(-0.8, 0.8, (5000, 2)), rng.uniform(-1.2, -0.3, 5000)]
    whole_v, whole_h = gather.light_sums_gpu(beams, points)
    from addon.gpu_backend import frame_gpu

    monkeypatch.setattr(gather, "MAX_POINTS", 1500)
    monkeypatch.setattr(frame_gpu, "MAX_BEAMS", 1000)
    monkeypatch.setattr(gather, "MAX_LIST", 2000)
    parts_v, parts_h = gather.light_sums_gpu(beams, points)
    assert whole_h.sum() > 0
    assert np.allclose(parts_v, whole_v, rtol=1e-5, atol=1e-6) and np.allclose(parts_h, whole_h, rtol=1e-5, atol=1e-6)


def test_screen_pass_in_several_draw_calls_equals_one(gpu_backend, monkeypatch):
    """Beam sets too big for one beam texture are drawn in chunks: same image as one call."""
    _, screen = gpu_backend
    beams = field_beams(FIELD, EXTENT, 40, sun(TO_LIGHT))
    eye, width, height = np.array([0.3, -2.5, 1.2]), 96, 72
    vp = look_at(eye, np.array([0, 0, -1.0]), width, height)
    whole = screen.render_view(beams, POOL, vp, eye, width, height).image
    monkeypatch.setattr(screen, "MAX_BEAMS", 700)  # the draw list's split by beam texture
    from addon.gpu_backend import frame_gpu

    monkeypatch.setattr(frame_gpu, "MAX_BEAMS", 700)  # the beam textures themselves
    parts = screen.render_view(beams, POOL, vp, eye, width, height).image
    assert whole.sum() > 0 and rel_l1(parts, whole) <= 1e-6

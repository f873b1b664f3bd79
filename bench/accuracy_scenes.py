"""Accuracy against time per frame for UV bakes: point-sampled texels against exact texel integration.

    /work/main/.venv/bin/python bench/accuracy_scenes.py [--photons N] [--sizes 100 200 400] [--scenes issue steep]
    ./dev bench accuracy [--photons N] [--sizes …] [--scenes …] [--gpu]

Scenes (the issue's, "Quality per second"): water z = 1 + a₁·sin(2πx/0.7) + a₂·sin(2π(0.6x + 0.8y)/0.45)
on a 200×200 (or --sizes) vertex grid over 4×4 m with Blender-like smooth normals, IOR 1.333, a sun
20° from vertical shining towards +y, a 4×4 m floor at z = 0 with 0–1 UVs (two triangles).
``issue``: a = (0.03, 0.02) m, foci ≈ 1.0 and 1.65 m down (the floor lies near the short wave's).
``steep``: a = (0.045, 0.03) m, foci ≈ 0.7 and 1.1 m down (the floor lies past the short wave's).

Reference: two independent runs of stratified photons (tests/reference/photon_tracer.py); their
mean is the reference and half their rel-L1 difference its noise floor. Each row bakes 512² texels
(--resolution) and compares block means at 128² and 32² bins. Seconds per frame: beams + UV
raster + kernel (+ GPU transfer), all rows measured in this one run (ratios, not absolutes).
"""

import argparse
import os
import sys
import time
from dataclasses import replace

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [REPO, os.path.join(REPO, "tests")]

import numpy as np  # noqa: E402
from test_footprints import ISSUE_EXTENT, ISSUE_FIELD, ISSUE_TO_LIGHT, floor  # noqa: E402

from addon.core.frame_state import FrameOptions, build_frame_state  # noqa: E402
from addon.core.mesh import vertex_normals  # noqa: E402
from addon.core.scene_data import ReceiverMesh, SceneData, WaterMesh  # noqa: E402
from addon.core.water.water_space import WaterSpace  # noqa: E402
from addon.pipeline import draw_uv  # noqa: E402
from helpers import IOR, rel_l1, sun  # noqa: E402
from reference.height_fields import WaveField, grid_mesh  # noqa: E402
from reference.photon_tracer import Plane, trace  # noqa: E402

SCENES = {
    "issue": ISSUE_FIELD,
    "steep": WaveField(1.5 * ISSUE_FIELD.amplitudes, ISSUE_FIELD.kx, ISSUE_FIELD.ky, ISSUE_FIELD.phases, z0=1.0),
}
FLOOR = floor(-2.0, 2.0, -2.0, 2.0, 0.0)
BINS = (128, 32)


def machine():
    try:
        with open("/proc/cpuinfo") as handle:
            cpu = next(line.split(":", 1)[1].strip() for line in handle if line.startswith("model name"))
    except (OSError, StopIteration):
        cpu = "unknown CPU"
    return f"{cpu}, {os.cpu_count()} cores"


def block_mean(image, size):
    """(n, n) image averaged down to (size, size) blocks (n a multiple of size)."""
    n = image.shape[0]
    return image.reshape(size, n // size, size, n // size).mean(axis=(1, 3))


def photon_reference(field, photons):
    """Mean of two independent stratified photon runs at 128² bins, and the two runs."""
    plane = Plane.horizontal(0.0, -2.0, 2.0, -2.0, 2.0, BINS[0], BINS[0])
    runs = [trace(field, ISSUE_EXTENT, ISSUE_TO_LIGHT, 1.0, IOR, [plane], photons, seed=seed).irradiance[0]
            for seed in (101, 202)]
    return 0.5 * (runs[0] + runs[1]), runs


def scene_data(field, n, normals=None):
    """The scene as ``SceneData`` (water space = world: the water is level): an n² grid of
    ``field`` over 4×4 m, the floor, the sun; ``normals``: the water's (default Blender-like)."""
    vertices, triangles = grid_mesh(field, ISSUE_EXTENT, n)
    mesh_normals = vertex_normals(vertices, triangles) if normals is None else normals(vertices)
    uv, positions, shading = FLOOR
    water = WaterMesh("Water", vertices, triangles, mesh_normals)
    return SceneData(WaterSpace(np.zeros(3), np.eye(3)), water, [ReceiverMesh("Floor", uv, positions, shading)],
                     sun(ISSUE_TO_LIGHT), IOR)


def bake(data, options, resolution, integration, samples=1, backend="cpu"):
    """One frame as the extension bakes it: the frame build (normals, refinement, beams, hierarchy)
    then the floor's texels (``pipeline.draw_uv``); irradiance (resolution², ) W/m²."""
    state = build_frame_state(data, options, 0)
    return draw_uv(state, 0, resolution, samples, "vector", backend, integration).image[:, :, 0].ravel()


def settings_rows(gpu):
    """(label, FrameOptions, integration, samples, backend, analytic normals?) of the rows."""
    mesh, cubic = FrameOptions(normals="mesh", shadows=False), FrameOptions(normals="cubic", shadows=False)
    rows = [(f"mesh normals, points ×{s}", mesh, "points", s, "cpu", False) for s in (1, 2, 4)]
    rows += [("mesh normals, exact", mesh, "exact", 1, "cpu", False),
             ("cubic normals, exact (default)", cubic, "exact", 1, "cpu", False),
             ("cubic, exact, refine 2", replace(cubic, refine=2), "exact", 1, "cpu", False),
             ("cubic, exact, refine 3", replace(cubic, refine=3), "exact", 1, "cpu", False),
             ("cubic, exact, refine auto", replace(cubic, refine_adaptive=True), "exact", 1, "cpu", False),
             ("analytic normals, exact (bound)", mesh, "exact", 1, "cpu", True)]
    if gpu:
        rows.append(("cubic normals, exact, GPU", cubic, "exact", 1, "gpu", False))
    return rows


def pareto(points):
    """Indices of the (error, seconds) points no other point beats on both."""
    return {i for i, (e, t) in enumerate(points)
            if not any(e2 <= e and t2 <= t and (e2, t2) != (e, t) for e2, t2 in points)}


def bench_scene(name, photons, sizes, resolution, gpu):
    field = SCENES[name]
    started = time.perf_counter()
    reference, runs = photon_reference(field, photons)
    seconds = time.perf_counter() - started
    noise = [rel_l1(block_mean(runs[0], b), block_mean(runs[1], b)) / 2 for b in BINS]
    print(f"\nscene '{name}': amplitudes {field.amplitudes.tolist()} m, floor 1 m down; reference 2 × {photons:.1e} "
          f"stratified photons ({seconds:.0f} s), noise floor of their mean ≈ {noise[0]:.4f} at {BINS[0]}², "
          f"{noise[1]:.4f} at {BINS[1]}² (half the runs' rel-L1)")
    print(f"{'water':>6} {'setting':<34} {'beams':>8} {'rel-L1 128²':>12} {'rel-L1 32²':>11} {'s/frame':>8} "
          f"{'front':>6}")
    lines, points = [], []
    for n in sizes:
        for label, options, integration, samples, backend, analytic in settings_rows(gpu):
            data = scene_data(field, n, (lambda v: field.normal(v[:, 0], v[:, 1])) if analytic else None)
            started = time.perf_counter()
            state = build_frame_state(data, options, 0)
            image = draw_uv(state, 0, resolution, samples, "vector", backend, integration).image[:, :, 0]
            seconds = time.perf_counter() - started
            errors = [rel_l1(block_mean(image, BINS[0]), reference),
                      rel_l1(block_mean(image, BINS[1]), block_mean(reference, BINS[1]))]
            lines.append((n, label, len(state.beams), errors, seconds, analytic))
            points.append((errors[0], seconds) if not analytic else (np.inf, np.inf))
    front = pareto(points)
    for k, (n, label, beams, errors, seconds, analytic) in enumerate(lines):
        mark = "bound" if analytic else ("yes" if k in front else "")
        print(f"{n:>5}² {label:<34} {beams:>8} {errors[0]:>12.4f} {errors[1]:>11.4f} {seconds:>8.3f} {mark:>6}",
              flush=True)


def main(argv=None):
    parser = argparse.ArgumentParser(prog="bench/accuracy_scenes.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--photons", type=float, default=3e7, help="photons per reference run (two runs)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 200, 400], help="water grids (vertices a side)")
    parser.add_argument("--resolution", type=int, default=512, help="texels a side (a multiple of 128)")
    parser.add_argument("--scenes", nargs="+", choices=sorted(SCENES), default=["issue", "steep"])
    parser.add_argument("--gpu", action="store_true", help="add the GPU row (slow on a software renderer)")
    args = parser.parse_args(argv)
    if args.resolution % BINS[0]:
        parser.error(f"--resolution must be a multiple of {BINS[0]}")
    from addon.gpu_backend import gpu_status

    ok, renderer = gpu_status()
    gpu = ok and args.gpu
    print(f"UV bake accuracy against time, {args.resolution}² texels on a 4×4 m floor; rel-L1 of block means "
          f"against photons; {machine()}; numpy {np.__version__}; "
          f"GPU rows: {renderer if gpu else 'none (--gpu adds them where the gpu module draws)'}")
    for name in args.scenes:
        bench_scene(name, int(args.photons), args.sizes, args.resolution, gpu)


if __name__ == "__main__":
    main()

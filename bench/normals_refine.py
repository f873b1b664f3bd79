"""Water normals and beam refinement: floor irradiance error against photons, beams and seconds.

    .venv/bin/python bench/normals_refine.py [--photons 2e7] [--grid 200] [--evaluate exact|points]
                                             [--sub 8] [--scenes bench,steep] [--timing-sizes 200 1000]

Scenes (tests/test_refine.py's water, 4 × 4 m, sun 20° from vertical, IOR 1.333):
  bench  z = 1 + 0.03 sin(2πx/0.7) + 0.02 sin(2π(0.6x + 0.8y)/0.45), floor z = 0 (1 m down)
  steep  the same waves × 1.5, floor z = 0.5 (0.5 m down, where the beams focus)
Floor: 3.5 × 3.5 m centred under the water's centre along the refracted sun (inside the lit
footprint), 128² bins of 2.7 cm and 32² bins of 10.9 cm (sums of 4 × 4 of the former).
Reference: the mean of two stratified photon runs (tests/reference/photon_tracer.py) of N photons
each; the noise floor printed is rel-L1 between the two runs (the mean's own is about half).

Rows: normals blender (mesh.vertex_normals), quadric, cubic (core/normals.py), analytic (the
field's exact ones: the bound) × refinement K = 1, 2, 3 (core/refine.py, every triangle), and
adaptive K = 3: ``conv`` the converging beams only (ratio < 0.5), ``auto`` also the beams whose
concentration differs from a neighbour's by > 5% (refinement_selection's defaults).
``seconds`` = normals + refinement + build_beams; the evaluation is not counted.

Evaluation (``--evaluate``): ``exact`` (default) clips each beam's footprint triangle to the
bins (exact area integration, valid on horizontal floors: tests/test_refine.py), ``points``
point-samples the CPU kernel at sub × sub points per 128² bin (helpers.plane_bin_average).
The last part times the normals alone on 200² and 1000² grids, side by side with Blender's.
"""

import argparse
import os
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [REPO, os.path.join(REPO, "tests")]

import numpy as np  # noqa: E402
from test_refine import TAN_REFRACTED, bench_waves, exact_floor_irradiance  # noqa: E402

from addon.core.light.beams import build_beams  # noqa: E402
from addon.core.mesh import vertex_normals  # noqa: E402
from addon.core.water.normals import smooth_normals  # noqa: E402
from addon.core.water.refine import refine_mesh, refinement_selection  # noqa: E402
from helpers import IOR, plane_bin_average, rel_l1, sun, sun_to_light  # noqa: E402
from reference.height_fields import grid_mesh  # noqa: E402
from reference.photon_tracer import Plane, trace  # noqa: E402

EXTENT = (-2.0, 2.0, -2.0, 2.0)
TO_LIGHT = sun_to_light(20.0)
SCENES = {"bench": (1.0, 1.0), "steep": (1.5, 0.5)}  # amplitude scale, floor depth (m)
NORMALS = ("blender", "quadric", "cubic", "analytic")
REFINEMENTS = ("K=1", "K=2", "K=3", "conv", "auto")


def floor_plane(depth, half=1.75, bins=128):
    shift = -TAN_REFRACTED * depth
    return Plane.horizontal(1.0 - depth, shift - half, shift + half, -half, half, bins, bins)


def coarse_bins(values):
    """128² → 32² bins (mean of 4 × 4)."""
    n = values.shape[0] // 4
    return values.reshape(n, 4, n, 4).mean(axis=(1, 3))


def normals_for(method, field, vertices, triangles):
    if method == "blender":
        return vertex_normals(vertices, triangles)
    if method == "analytic":
        return field.normal(vertices[:, 0], vertices[:, 1])
    return smooth_normals(vertices, triangles, degree=3 if method == "cubic" else 2)


def beams_for(refinement, vertices, triangles, normals, light, z_floor):
    if refinement.startswith("K="):
        out = refine_mesh(vertices, triangles, normals, int(refinement[2:]))
    else:
        select = refinement_selection(vertices, triangles, normals, light, IOR, z_floor, z_floor,
                                      variation=None if refinement == "conv" else 0.05)
        out = refine_mesh(vertices, triangles, normals, 3, select)
    return build_beams(*out[:3], light, IOR)


def bench_scene(name, photons, grid, evaluate, sub):
    scale, depth = SCENES[name]
    field = bench_waves(scale)
    floor = floor_plane(depth)
    light = sun(TO_LIGHT)
    started = time.perf_counter()
    runs = [trace(field, EXTENT, TO_LIGHT, 1.0, IOR, [floor], photons, seed=seed).irradiance[0] for seed in (1, 2)]
    photon_seconds = time.perf_counter() - started
    reference = 0.5 * (runs[0] + runs[1])
    print(f"\nscene {name}: amplitudes ×{scale}, floor {depth} m down, {grid}² grid over 4 m, "
          f"max/mean {reference.max() / reference.mean():.1f}")
    print(f"photons: 2 × {photons:.2g} in {photon_seconds:.0f} s; noise floor (rel-L1 between the runs) "
          f"128²: {rel_l1(runs[1], runs[0]):.4f}, 32²: {rel_l1(coarse_bins(runs[1]), coarse_bins(runs[0])):.4f}")
    print(f"{'normals':>9} {'refine':>6} {'beams':>9} {'rel-L1 128²':>12} {'rel-L1 32²':>11} {'seconds':>8}")
    vertices, triangles = grid_mesh(field, EXTENT, grid)
    for method in NORMALS:
        t0 = time.perf_counter()
        normals = normals_for(method, field, vertices, triangles)
        normal_seconds = time.perf_counter() - t0
        for refinement in REFINEMENTS:
            t0 = time.perf_counter()
            beams = beams_for(refinement, vertices, triangles, normals, light, 1.0 - depth)
            seconds = normal_seconds + time.perf_counter() - t0
            if evaluate == "exact":
                values = exact_floor_irradiance(beams, floor)
            else:
                values = plane_bin_average(beams, floor, sub=sub)
            print(f"{method:>9} {refinement:>6} {len(beams):>9} {rel_l1(values, reference):>12.4f} "
                  f"{rel_l1(coarse_bins(values), coarse_bins(reference)):>11.4f} {seconds:>8.2f}", flush=True)


def bench_timing(sizes):
    print("\nnormals alone, seconds (same run, side by side): grid, vertices, Blender's, quadric, cubic")
    field = bench_waves()
    for n in sizes:
        vertices, triangles = grid_mesh(field, EXTENT, n)
        row = []
        for job, kwargs in ((vertex_normals, {}), (smooth_normals, {"degree": 2}), (smooth_normals, {"degree": 3})):
            t0 = time.perf_counter()
            job(vertices, triangles, **kwargs)
            row.append(time.perf_counter() - t0)
        print(f"{n:>6}² {len(vertices):>9} " + " ".join(f"{s:>8.2f}" for s in row), flush=True)


def main(argv):
    parser = argparse.ArgumentParser(prog="bench/normals_refine.py")
    parser.add_argument("--photons", type=float, default=2e7, help="photons per run (two runs)")
    parser.add_argument("--grid", type=int, default=200)
    parser.add_argument("--evaluate", choices=("exact", "points"), default="exact")
    parser.add_argument("--sub", type=int, default=8, help="points per bin side for --evaluate points")
    parser.add_argument("--scenes", default="bench,steep")
    parser.add_argument("--timing-sizes", type=int, nargs="*", default=[200, 1000])
    args = parser.parse_args(argv)
    import platform
    print(f"python {platform.python_version()}, numpy {np.__version__}, {os.cpu_count()} cores; "
          f"evaluation: {args.evaluate}" + (f" ({args.sub}² points per bin)" if args.evaluate == "points" else ""))
    for name in args.scenes.split(","):
        bench_scene(name, int(args.photons), args.grid, args.evaluate, args.sub)
    if args.timing_sizes:
        bench_timing(args.timing_sizes)


if __name__ == "__main__":
    main(sys.argv[1:])

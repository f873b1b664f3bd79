"""Exact texel integration on every receiver (issue 20): the method before it beside today's, in one run.

    .venv/bin/python bench/receivers.py [--photons 2e7] [--resolution 512] [--water 200]

Rows (the kernel alone: ``core.footprints.integrate_texels`` on beams built once; seconds are
this machine's, compare within the run):
- ``floor``: the issue's waves (tests/test_footprints.py ISSUE_FIELD, 4×4 m, sun 20° towards +y)
  on the 4×4 m floor 1 m down;
- ``wall``: the same water on a wall y = 1 facing −y, x ∈ [−0.8, 0.8], z ∈ [0.1, 0.9] (the rays
  meet it 15° from grazing);
- ``tilted``: the same water on a 1.2 × 0.9 m plane tilted 50° (tests/test_receivers_exact.py);
- ``sphere``: a smooth-shaded 64×32 UV sphere (r = 0.5 m, 1 m down) under flat water, sun 25°.
Water: an n² grid (--water), its beams as the extension builds them (``build_frame_state`` with
the default cubic normal fit, no shadows; --normals mesh: Blender-like vertex normals). References: waves, two
independent runs of stratified photons (tests/reference/photon_tracer.py), their mean, with half
their rel-L1 difference as its noise floor, compared as block means at 128² and 32² bins; the
sphere, the analytic texel means of H·max(0, n̂_s·(−d))/|d_z| (tests/reference/smooth_receivers.py)
at its own texels. "before": first-order footprints (tolerance 0) deposited by the facets
(smooth=False); "now": the defaults (sub-beams on tilted planes, the smooth-shading weight).
seconds: the kernel, fastest of --repeats runs taken in turn with the other method; budget MB:
the most pairs in flight at once × PAIR_BYTES (stats["peak_bytes"]).
"""

import argparse
import os
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [REPO, os.path.join(REPO, "tests"), os.path.join(REPO, "bench")]

import numpy as np  # noqa: E402
from accuracy_scenes import scene_data  # noqa: E402
from test_footprints import ISSUE_EXTENT, ISSUE_FIELD, ISSUE_TO_LIGHT, floor, quad_receiver  # noqa: E402

from addon.core.frame_state import FrameOptions, build_frame_state  # noqa: E402
from addon.core.receivers.footprints import integrate_texels  # noqa: E402
from helpers import IOR, field_beams, rel_l1, sun, sun_to_light  # noqa: E402
from reference.height_fields import WaveField  # noqa: E402
from reference.photon_tracer import Plane, fresnel_transmittance, snell_refract, trace  # noqa: E402
from reference.smooth_receivers import texel_means, uv_sphere  # noqa: E402

BINS = (128, 32)
METHODS = (("before", {"tolerance": 0.0, "smooth": False}), ("now", {}))


def block_mean(image, rows, cols):
    """(H, W) image averaged down to (rows, cols) blocks."""
    h, w = image.shape
    return image.reshape(rows, h // rows, cols, w // cols).mean(axis=(1, 3))


def tilted_plane():
    tilt = np.radians(50.0)
    u_axis, v_axis = np.array([1.0, 0.0, 0.0]), np.array([0.0, np.sin(tilt), np.cos(tilt)])
    origin = np.array([-0.6, -0.3, 0.1])
    corners = [origin, origin + 1.2 * u_axis, origin + 1.2 * u_axis + 0.9 * v_axis, origin + 0.9 * v_axis]
    return Plane(origin, u_axis, v_axis, 1.2, 0.9, BINS[0], BINS[0]), corners, np.cross(u_axis, v_axis)


def wave_scenes():
    """(name, photon Plane, photon launch extent, receiver corners (uv, positions, normals))."""
    wall = quad_receiver([[-0.8, 1.0, 0.1], [0.8, 1.0, 0.1], [0.8, 1.0, 0.9], [-0.8, 1.0, 0.9]],
                         [[0, 0], [1, 0], [1, 1], [0, 1]], [0.0, -1.0, 0.0])
    plane, corners, normal = tilted_plane()
    return [("floor", Plane.horizontal(0.0, -2.0, 2.0, -2.0, 2.0, *BINS[:1] * 2), ISSUE_EXTENT,
             floor(-2.0, 2.0, -2.0, 2.0, 0.0)),
            ("wall", Plane((-0.8, 1.0, 0.1), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0), 1.6, 0.8, *BINS[:1] * 2),
             (-1.0, 1.0, 0.5, 1.0), wall),
            ("tilted", plane, (-0.9, 0.9, -0.8, 0.9),
             quad_receiver(corners, [[0, 0], [1, 0], [1, 1], [0, 1]], normal))]


def run_methods(beams, receiver, size, height=None, repeats=1):
    """[(result, fastest seconds)] of each of ``METHODS``, timed in turn ``repeats`` times (the
    machine's load falls on both alike)."""
    best = [np.inf] * len(METHODS)
    results = [None] * len(METHODS)
    for _ in range(repeats):
        for k, (_, method) in enumerate(METHODS):
            started = time.perf_counter()
            results[k] = integrate_texels(beams, *receiver, size, height or size, **method)
            best[k] = min(best[k], time.perf_counter() - started)
    return list(zip(results, best, strict=True))


def main(argv=None):
    parser = argparse.ArgumentParser(prog="bench/receivers.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--photons", type=float, default=2e7, help="photons per reference run (two runs a scene)")
    parser.add_argument("--resolution", type=int, default=512, help="texels a side on the wave scenes (× 128)")
    parser.add_argument("--water", type=int, default=200, help="water grid, vertices a side over 4×4 m")
    parser.add_argument("--normals", choices=("cubic", "mesh"), default="cubic", help="water normals (default cubic)")
    parser.add_argument("--repeats", type=int, default=3, help="time each bake this many times, keep the fastest")
    args = parser.parse_args(argv)
    print(f"# {' '.join(['.venv/bin/python', 'bench/receivers.py'] + (argv if argv is not None else sys.argv[1:]))}")
    print(f"receivers, {args.resolution}² texels (sphere 128×64), {args.water}² water ({args.normals} normals), "
          f"2 × {args.photons:.0e} photons; numpy {np.__version__}, "
          f"{os.cpu_count()} cores")
    if args.normals == "mesh":
        beams = field_beams(ISSUE_FIELD, ISSUE_EXTENT, args.water, sun(ISSUE_TO_LIGHT))
    else:
        options = FrameOptions(normals="cubic", shadows=False)
        started = time.perf_counter()
        beams = build_frame_state(scene_data(ISSUE_FIELD, args.water), options, 0).beams
        print(f"frame build (normals, beams) of the waves: {time.perf_counter() - started:.2f} s")
    header = (f"| {'receiver':<8} | {'method':<6} | {'rel-L1 128²':>11} | {'rel-L1 32²':>10} | {'noise 128²':>10} "
              f"| {'seconds':>7} | {'pairs':>7} | {'sub-beam pairs':>14} | {'budget MB':>9} |")
    rows = [header, "|" + "|".join("-" * (len(c)) for c in header.split("|")[1:-1]) + "|"]
    n = args.resolution
    for name, plane, launch, receiver in wave_scenes():
        runs = [trace(ISSUE_FIELD, launch, ISSUE_TO_LIGHT, 1.0, IOR, [plane], int(args.photons), seed=seed)
                .irradiance[0] for seed in (11, 12)]
        reference = 0.5 * (runs[0] + runs[1])
        noise = rel_l1(runs[0], runs[1]) / 2
        for (label, _), (result, seconds) in zip(METHODS, run_methods(beams, receiver, n, repeats=args.repeats),
                                                 strict=True):
            image = result.irradiance.reshape(n, n)
            errors = [rel_l1(block_mean(image, BINS[0], BINS[0]), reference),
                      rel_l1(block_mean(image, BINS[1], BINS[1]), block_mean(reference, BINS[1], BINS[1]))]
            rows.append(_row(name, label, errors, noise, seconds, result.stats))
            print(rows[-1], flush=True)

    to_light = sun_to_light(25.0, 30.0)
    d, cos_i, cos_t = snell_refract(to_light, np.array([0.0, 0.0, 1.0]), IOR)
    h = cos_i * fresnel_transmittance(cos_i, cos_t, IOR)
    flat = field_beams(WaveField.flat(0.0), (-1.5, 1.5, -1.5, 1.5), args.water // 2, sun(to_light))
    sphere = uv_sphere((0.1, -0.05, -1.0), 0.5, 64, 32)
    reference, _ = texel_means(*sphere, d, h, 128, 64, k=16)
    for (label, _), (result, seconds) in zip(METHODS, run_methods(flat, sphere, 128, 64, repeats=args.repeats),
                                             strict=True):
        error = rel_l1(result.irradiance.reshape(64, 128), reference)
        rows.append(_row("sphere", label, [error, float("nan")], 0.0, seconds, result.stats))
        print(rows[-1], flush=True)
    print("\n" + "\n".join(rows))


def _row(name, label, errors, noise, seconds, stats):
    cells = [f"{e:.4f}" if np.isfinite(e) else "—" for e in errors]
    return (f"| {name:<8} | {label:<6} | {cells[0]:>11} | {cells[1]:>10} | {noise:>10.4f} | {seconds:>7.2f} "
            f"| {stats['pairs']:>7} | {stats['sub_pairs']:>14} | {stats['peak_bytes'] / 1e6:>9.1f} |")


if __name__ == "__main__":
    main()

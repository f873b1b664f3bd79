"""LuxCoreRender's light tracer on the accuracy benchmark's wave scene: error against run time.

    PYTHONPATH=DIR .venv/bin/python tools/luxcore_curve.py [--size 200] [--samples 16 64 256 1024]

(DIR: a folder holding pyluxcore, e.g. from `pip install --target DIR pyluxcore`.)

The scene of ``bench/accuracy_scenes.py`` (``issue``: two crossing waves over 4×4 m, the floor 1 m
down, a sun 20° from vertical): the water as a ``--size``² mesh with Blender-like vertex normals,
rendered by ``addon/commands/report_luxcore.py`` (LIGHTCPU) at 128² pixels over the floor, against the same
reference as the benchmark's rows (two runs of stratified photons from the analytic surface,
``tests/reference/photon_tracer.py``), rel-L1 at 128² and 32² bins. The strip of floor near y = −2
that LuxCore also lights directly (light entering beside the water, which the photons leave out)
is left out of both. Prints one table row per sample count.
"""

import argparse
import os
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [REPO, os.path.join(REPO, "tests"), os.path.join(REPO, "bench")]

import numpy as np  # noqa: E402
from accuracy_scenes import SCENES, machine, photon_reference  # noqa: E402
from test_footprints import ISSUE_EXTENT, ISSUE_TO_LIGHT  # noqa: E402

from addon.commands import report_luxcore  # noqa: E402
from addon.core.mesh import vertex_normals  # noqa: E402
from helpers import IOR  # noqa: E402
from reference.height_fields import grid_mesh  # noqa: E402

KEEP_FROM_ROW = 12  # of 128 rows (3.1 cm each): the first 0.375 m of y is also lit beside the water


def blocks(image, k=4):
    """Means of k×k pixel blocks (the image's sides multiples of k)."""
    h, w = image.shape
    return image.reshape(h // k, k, w // k, k).mean(axis=(1, 3))


def rel_l1(image, reference):
    return float(np.abs(image - reference).sum() / reference.sum())


def main(argv):
    parser = argparse.ArgumentParser(prog="luxcore_curve.py")
    parser.add_argument("--size", type=int, default=200, help="water vertices per side")
    parser.add_argument("--samples", type=int, nargs="+", default=[16, 64, 256, 1024])
    parser.add_argument("--photons", type=float, default=1e7, help="per reference run (two runs)")
    args = parser.parse_args(argv)
    if not report_luxcore.available():
        print("luxcore_curve: pyluxcore is not importable (pip install pyluxcore)")
        return 1
    field = SCENES["issue"]
    started = time.perf_counter()
    reference, _ = photon_reference(field, int(args.photons))
    print(f"LuxCore light tracer (pyluxcore), scene 'issue', {args.size}² water, 128² pixels over the 4×4 m floor; "
          f"reference {2 * args.photons:.1e} photons ({time.perf_counter() - started:.0f} s); {machine()}")
    vertices, triangles = grid_mesh(field, ISSUE_EXTENT, args.size)
    normals = vertex_normals(vertices, triangles)
    ref = reference[KEEP_FROM_ROW:]
    print(f"{'samples/px':>10} {'seconds':>8} {'rel-L1 128²':>12} {'rel-L1 32²':>11}")
    for samples in args.samples:
        image, seconds = report_luxcore.floor_irradiance(
            vertices, triangles, normals, ISSUE_TO_LIGHT, 1.0, IOR, 0.0, (0.0, 0.0), 2.0,
            resolution=128, samples=samples)
        e = image[..., 0][KEEP_FROM_ROW:]
        coarse = rel_l1(blocks(e[-112:]), blocks(ref[-112:]))  # 4×4-pixel blocks: 32² bins of the floor
        print(f"{samples:>10} {seconds:>8.2f} {100 * rel_l1(e, ref):>11.2f}% {100 * coarse:>10.2f}%", flush=True)
    return 0


if __name__ == "__main__":
    code = main(sys.argv[1:])
    sys.stdout.flush()
    os._exit(code)  # pyluxcore 2.11.2 may crash in its exit handlers after a render

"""The default bake frame stage by stage, this tree against another (``./dev bench framecost``).

    ./dev bench framecost [--baseline DIR] [--frames N] [--repeats R] [--grid 200]
    .venv/bin/python bench/frame_costs.py [same options]

The issue 21 scene: the 4×4 m floor 1 m under the two crossing waves of ``bench/accuracy_scenes.py``
(``issue``), a ``--grid``² vertex water ((grid−1)²·2 triangles: 79 202 at 200²), 512² texels, the
default bake (cubic normals, exact integration, shadows on: nothing overlaps the water), written
as EXR + PNG preview by ``bake.bake_frame``. The waves move between frames (the phase of both
waves advances), so every frame is new water on one topology, as in an animation. Each tree runs
in its own process (``--worker``), the two taking turns ``--repeats`` times; each process bakes
``--frames`` frames and reports per-frame seconds of the frame build (``build_frame_state``;
this tree also its ``FrameState.timing`` per stage), the texel integration and the writing; the
table holds the best run of each tree (their medians over frames), read as ratios.
``--baseline``: a tree (a ``git archive`` of an older commit) to compare with; without it, this
tree alone.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def worker(root, frames, grid, resolution):
    sys.path[:0] = [root, os.path.join(root, "tests"), os.path.join(root, "bench")]
    from accuracy_scenes import SCENES, scene_data

    from addon.blender.settings import BakeSettings
    from addon.commands.bake import bake_frame
    from addon.core.frame_state import FrameOptions, build_frame_state
    from reference.height_fields import WaveField

    field = SCENES["issue"]
    out = tempfile.mkdtemp(prefix="cv-framecost-")
    settings = BakeSettings(frames=(1, frames), out_dir=out, resolution=resolution)
    options = FrameOptions()  # the bake's defaults: normals auto (cubic: no custom normals), exact
    rows, previous = [], None
    for frame in range(frames):
        moved = WaveField(field.amplitudes, field.kx, field.ky, field.phases + 0.35 * frame, z0=field.z0)
        data = scene_data(moved, grid)
        started = time.perf_counter()
        state = build_frame_state(data, options, frame + 1, previous)
        built = time.perf_counter() - started
        record = bake_frame(state, settings)
        row = {"build": built, "irradiance": record["timing"]["irradiance"], "write": record["timing"]["write"]}
        row.update({f"stage:{k}": v for k, v in getattr(state, "timing", {}).items()})
        rows.append(row)
        previous = state
    keys = rows[0].keys()
    # frame 1 alone (the topology's first: nothing cached) and the median of the frames after it
    first = rows[0]
    later = {k: statistics.median(r.get(k, 0.0) for r in rows[1:]) for k in keys} if len(rows) > 1 else first
    print(json.dumps({"first": first, "later": later, "beams": len(state.beams),
                      "triangles": len(data.water.triangles)}))


def run_tree(root, args):
    command = [sys.executable, os.path.abspath(__file__), "--worker", root, "--frames", str(args.frames),
               "--grid", str(args.grid), "--resolution", str(args.resolution)]
    done = subprocess.run(command, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv):
    parser = argparse.ArgumentParser(prog="./dev bench framecost")
    parser.add_argument("--baseline", default=None)
    parser.add_argument("--frames", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--grid", type=int, default=200)
    parser.add_argument("--resolution", type=int, default=512)
    parser.add_argument("--worker", default=None)
    args = parser.parse_args(argv)
    if args.worker:
        worker(args.worker, args.frames, args.grid, args.resolution)
        return
    trees = {"this tree": REPO}
    if args.baseline:
        trees = {"baseline": os.path.abspath(args.baseline), **trees}
    best = {}
    for _ in range(args.repeats):
        for name, root in trees.items():  # taking turns
            result = run_tree(root, args)
            total = sum(result["later"][k] for k in ("build", "irradiance", "write"))
            if name not in best or total < best[name][0]:
                best[name] = (total, result)
    print(f"\nDefault bake frame, issue scene, {args.grid}² water, {args.resolution}² texels, best of {args.repeats} "
          f"runs of {args.frames} frames per tree (s; 'frame 1': the topology's first frame, 'later': median of the "
          "frames after it)")
    print(f"{'tree':<10} {'frames':<8} {'build':>7} {'irrad.':>7} {'write':>7} {'total':>7}  stages of the build")
    for name, (_, result) in best.items():
        for label, row in (("frame 1", result["first"]), ("later", result["later"])):
            total = row["build"] + row["irradiance"] + row["write"]
            stages = " ".join(f"{k[6:]} {v:.3f}" for k, v in row.items() if k.startswith("stage:"))
            print(f"{name:<10} {label:<8} {row['build']:>7.3f} {row['irradiance']:>7.3f} {row['write']:>7.3f} "
                  f"{total:>7.3f}  {stages}")
    if len(best) == 2:
        (_, (b, base)), (_, (n, new)) = best.items()
        build = new["later"]["build"] / base["later"]["build"]
        print(f"later frames: this tree / baseline = {n / b:.2f} (build {build:.2f}); {new['beams']} beams, "
              f"{new['triangles']} triangles")


if __name__ == "__main__":
    main(sys.argv[1:])

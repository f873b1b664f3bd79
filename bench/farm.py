"""``./dev bench farm``: seconds per frame of a long bake of the demo pool, serial, with
``--workers 2`` and with Dask's ``LocalCluster`` of two workers, in one run.

Each mode bakes the same frames of the same scene into its own folder through the command line
(a real Blender process per bake, as a farm runs it); the images of every mode are compared byte
for byte with the serial bake's.
"""

import argparse
import importlib.util
import os
import sys
import tempfile

from commands import BLENDER, REPO, build_pool, compare_images, run


def main(argv):
    parser = argparse.ArgumentParser(prog="./dev bench farm")
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--resolution", type=int, default=128)
    parser.add_argument("--grid", type=int, default=120)
    args = parser.parse_args(argv)
    work = tempfile.mkdtemp(prefix="cv-bench-farm-")
    scene = build_pool(work, args.grid)
    frames = f"1-{args.frames}"
    options = ["--resolution", args.resolution, "--backend", "cpu", "--no-previews"]
    modes = {"serial": [BLENDER, "--command", "caustic_volumes", "bake", scene, "--frames", frames],
             "--workers 2": [BLENDER, "--command", "caustic_volumes", "bake", scene, "--frames", frames,
                             "--workers", "2"]}
    if importlib.util.find_spec("distributed") is not None:
        modes["dask local:2"] = [sys.executable, os.path.join(REPO, "farm", "dask_bake.py"), "--scheduler", "local:2",
                                 scene, "--frames", frames, "--chunk", str(max(1, args.frames // 8)),
                                 "--blender", BLENDER]
    print(f"\nFarm: demo pool at {args.grid}² water, {args.frames} frames, 7 receivers at {args.resolution}², CPU "
          f"backend, on {os.cpu_count()} cores; seconds per frame of the whole run (Blender start-up included)")
    print(f"{'mode':>14} {'seconds':>9} {'s/frame':>9} {'speed-up':>9} {'same files':>11}")
    serial_seconds, serial_out = None, None
    for name, command in modes.items():
        out = os.path.join(work, name.replace(" ", "_").replace(":", ""))
        seconds, _ = run(*(command + ["--out", out] + options))
        if serial_out is None:
            serial_seconds, serial_out, same = seconds, out, "—"
        else:
            same = "yes" if compare_images(serial_out, out)[0] else "NO"
        print(f"{name:>14} {seconds:>9.1f} {seconds / args.frames:>9.3f} {serial_seconds / seconds:>8.2f}× "
              f"{same:>11}")


if __name__ == "__main__":
    main(sys.argv[1:])

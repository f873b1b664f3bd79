"""``./dev bench planner``: seconds per frame with the per-frame plan, and with every stage forced on
(``--force all``), side by side in one run, on five scenes built from the demo pool:

- ``demo pool``: the animated pool (waves every frame, a diving board above the water, a sphere
  and a box under it, walls);
- ``still pool``: the same with the waves frozen (every frame equal: reused);
- ``no occluder``: the diving board deleted (no light-visibility rays);
- ``level floor only``: only the floor as receiver, point sampling (mode auto: intensity);
- ``camera only``: the waves frozen and the camera animated (the bake does not depend on it).

Every pair of bakes is compared byte for byte (the plan must change no pixel); where mode auto
picked intensity the largest difference relative to the image's peak is shown instead (±).
"""

import argparse
import os
import sys
import tempfile

from commands import BLENDER, build_pool, compare_images, run

VARIANTS = {
    "demo pool": "pass",
    "still pool": "water.modifiers['Ocean'].driver_remove('time'); water.modifiers['Ocean'].time = 1.0",
    "no occluder": "bpy.data.objects.remove(bpy.data.objects['DivingBoard'])",
    "level floor only": ("[setattr(o.caustic_volumes, 'role', 'IGNORE') for o in bpy.data.objects "
                         "if o.type == 'MESH' and o.name not in ('PoolFloor', 'Water')]"),
    "camera only": ("water.modifiers['Ocean'].driver_remove('time'); water.modifiers['Ocean'].time = 1.0; "
                    "cam = bpy.data.objects['Camera']; cam.keyframe_insert('location', frame=1); "
                    "cam.location.x += 1.0; cam.keyframe_insert('location', frame=48)"),
}
EXTRA = {"level floor only": ["--integration", "points"]}


def main(argv):
    parser = argparse.ArgumentParser(prog="./dev bench planner")
    parser.add_argument("--frames", type=int, default=6)
    parser.add_argument("--resolution", type=int, default=128)
    parser.add_argument("--grid", type=int, default=120)
    args = parser.parse_args(argv)
    work = tempfile.mkdtemp(prefix="cv-bench-planner-")
    base = build_pool(work, args.grid)
    print(f"\nPlanner: seconds per frame over {args.frames} frames, 7 receivers at {args.resolution}², CPU backend "
          f"(Blender start-up included), planned against --force all, in one run")
    print(f"{'scene':>18} {'planned s/f':>12} {'forced s/f':>11} {'ratio':>6} {'same files':>11}  "
          "what the plan left out")
    for name, edit in VARIANTS.items():
        scene = os.path.join(work, name.replace(" ", "_") + ".blend")
        script = (f"import bpy; water = bpy.data.objects['Water']; {edit}; "
                  f"bpy.ops.wm.save_as_mainfile(filepath={scene!r})")
        run(BLENDER, "-b", base, "--python-expr", script)
        seconds, outs, plan = {}, {}, ""
        for label, force in (("planned", []), ("forced", ["--force", "all"])):
            out = os.path.join(work, name.replace(" ", "_") + "_" + label)
            seconds[label], stdout = run(BLENDER, "--command", "caustic_volumes", "bake", scene, "--frames",
                                         f"1-{args.frames}", "--out", out, "--resolution", args.resolution,
                                         "--backend", "cpu", "--explain", *EXTRA.get(name, []), *force)
            outs[label] = out
            if label == "planned":
                plan = summarise(stdout)
        identical, mismatch = compare_images(outs["planned"], outs["forced"])
        same = "yes" if identical else "NO"
        if mismatch:  # the same files, some with other bytes: mode auto's tolerance
            same = f"±{largest_difference(outs, [n for n in mismatch if n.endswith('.exr')]):.0e}"
        planned, forced = seconds["planned"] / args.frames, seconds["forced"] / args.frames
        print(f"{name:>18} {planned:>12.3f} {forced:>11.3f} {forced / planned:>5.2f}× {same:>11}  {plan}", flush=True)


def largest_difference(outs, names):
    """Largest |planned − forced| / max(forced) over the EXR files that differ (mode auto's tolerance)."""
    import numpy as np
    from test_bake_cli import read_exr

    worst = 0.0
    for name in names:
        planned, forced = (read_exr(os.path.join(outs[label], name)) for label in ("planned", "forced"))
        worst = max(worst, float(np.abs(planned - forced).max() / max(forced.max(), 1e-30)))
    return worst


def summarise(stdout):
    """A short list of the stages the plan left out, from the --explain lines."""
    left = set()
    for line in stdout.splitlines():
        if "plan: frame" not in line:
            continue
        rest = line.split("plan: frame ", 1)[1].split(": ", 1)[1]  # after "plan: frame N: "
        stage, _, what = rest.partition(": ")
        if stage == "reuse":
            left.add("frames reused")
        elif what.startswith("skipped") or (stage == "unreached" and "dropped" in what):
            left.add(stage)
        elif stage == "mode" and what.startswith("intensity"):
            left.add("mode → intensity")
    return ", ".join(sorted(left)) or "nothing"


if __name__ == "__main__":
    main(sys.argv[1:])

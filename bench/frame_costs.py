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
tree alone. ``--baseline-threads N``: the baseline's thread caps set to N (``--baseline .
--baseline-threads 1``: this tree's threads against its own one-thread code). With a baseline
the two trees' images of every frame are compared (rel-L1 and the largest texel difference over
the peak): a faster path must give the same image to rounding.

The machine's limit (``--splat``, on by default where Blender's gpu module draws): in this tree's
process, after its frames, the water's triangles (79 202 at 200²) projected straight down onto the
floor's UV square are splatted additively into a 512² RGBA32F target and read back (the builtin
uniform-colour shader, best of 7); the table gives each tree's later frames as a multiple of it.
Time is CPU wall time of a shared machine: read the ratios of one run, not absolute seconds.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def worker(root, frames, grid, resolution, splat=True, threads=None):
    sys.path[:0] = [root, os.path.join(root, "tests"), os.path.join(root, "bench")]
    from accuracy_scenes import SCENES, scene_data

    if threads is not None:  # the tree's thread caps (where it has them): the writing and the deposit
        from addon.core.io import image_io
        from addon.core.receivers import footprints
        image_io.MAX_THREADS = footprints.DEPOSIT_THREADS = threads

    from addon.blender.settings import BakeSettings
    from addon.commands.bake import bake_frame
    from addon.core.frame_state import FrameOptions, build_frame_state
    from reference.height_fields import WaveField

    field = SCENES["issue"]
    out = tempfile.mkdtemp(prefix="cv-framecost-")
    settings = BakeSettings(frames=(1, frames), out_dir=out, resolution=resolution)
    options = FrameOptions()  # the bake's defaults: normals auto (cubic: no custom normals), exact
    rows, previous, images = [], None, []
    for frame in range(frames):
        moved = WaveField(field.amplitudes, field.kx, field.ky, field.phases + 0.35 * frame, z0=field.z0)
        data = scene_data(moved, grid)
        started = time.perf_counter()
        state = build_frame_state(data, options, frame + 1, previous)
        built = time.perf_counter() - started
        record = bake_frame(state, settings)
        images.append(read_exr(record["receivers"]["Floor"]["exr"]))
        row = {"build": built, "irradiance": record["timing"]["irradiance"], "write": record["timing"]["write"]}
        row.update({f"stage:{k}": v for k, v in getattr(state, "timing", {}).items()})
        rows.append(row)
        previous = state
    keys = rows[0].keys()
    # frame 1 alone (the topology's first: nothing cached) and the median of the frames after it
    first = rows[0]
    later = {k: statistics.median(r.get(k, 0.0) for r in rows[1:]) for k in keys} if len(rows) > 1 else first
    images_path = os.path.join(out, "images.npy")
    np.save(images_path, np.stack(images))
    print(json.dumps({"first": first, "later": later, "beams": len(state.beams), "images": images_path,
                      "triangles": len(data.water.triangles),
                      "splat": splat_limit(data.water, resolution) if splat else None}))


def read_exr(path):
    """The first channel (H, W) of an EXR the bake wrote, through Blender's image loader."""
    import bpy

    image = bpy.data.images.load(path, check_existing=False)
    try:
        width, height = image.size
        pixels = np.empty(width * height * 4, dtype=np.float32)
        image.pixels.foreach_get(pixels)
        return pixels.reshape(height, width, 4)[:, :, 0].copy()
    finally:
        bpy.data.images.remove(image)


def splat_limit(water, resolution, repeats=7):
    """Seconds (best of ``repeats``) to splat the water's triangles, projected straight down onto
    the floor's UV square (4×4 m, so they have the footprints' count and size), additively into a
    ``resolution``² RGBA32F target and read it back; None where the gpu module cannot draw."""
    from addon.gpu_backend.status import gpu_status

    if not gpu_status()[0]:
        return None
    import gpu
    from gpu_extras.batch import batch_for_shader

    corners = water.vertices[water.triangles][:, :, :2].reshape(-1, 2) / 2.0  # x, y ∈ [−2, 2] m → NDC
    shader = gpu.shader.from_builtin("UNIFORM_COLOR")
    batch = batch_for_shader(shader, "TRIS", {"pos": corners.astype(np.float32)})
    texture = gpu.types.GPUTexture((resolution, resolution), format="RGBA32F")
    target = gpu.types.GPUFrameBuffer(color_slots=(texture,))
    best = np.inf
    for _ in range(repeats):
        started = time.perf_counter()
        with target.bind():
            target.clear(color=(0.0, 0.0, 0.0, 0.0))
            gpu.state.blend_set("ADDITIVE")
            shader.bind()
            shader.uniform_float("color", (1e-3, 0.0, 0.0, 1.0))
            batch.draw(shader)
            gpu.state.blend_set("NONE")
        pixels = np.asarray(texture.read(), dtype=np.float32)
        best = min(best, time.perf_counter() - started)
    assert pixels[..., 0].sum() > 0.0  # the splat drew
    return best


def run_tree(root, args, splat=False, threads=None):
    command = [sys.executable, os.path.abspath(__file__), "--worker", root, "--frames", str(args.frames),
               "--grid", str(args.grid), "--resolution", str(args.resolution)] + (["--splat"] if splat else [])
    command += [] if threads is None else ["--threads", str(threads)]
    done = subprocess.run(command, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv):
    parser = argparse.ArgumentParser(prog="./dev bench framecost")
    parser.add_argument("--baseline", default=None)
    parser.add_argument("--frames", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--grid", type=int, default=200)
    parser.add_argument("--resolution", type=int, default=512)
    parser.add_argument("--no-splat", action="store_true", help="skip the machine's limit (the GPU splat)")
    parser.add_argument("--baseline-threads", type=int, default=None,
                        help="the baseline's thread caps (image_io.MAX_THREADS, footprints.DEPOSIT_THREADS): "
                             "with --baseline . and 1, this tree's threads against its one-thread code")
    parser.add_argument("--worker", default=None)
    parser.add_argument("--threads", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--splat", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        worker(args.worker, args.frames, args.grid, args.resolution, args.splat, args.threads)
        return
    trees = {"this tree": REPO}
    if args.baseline:
        trees = {"baseline": os.path.abspath(args.baseline), **trees}
    best, splats, images = {}, [], {}
    for _ in range(args.repeats):
        for name, root in trees.items():  # taking turns
            result = run_tree(root, args, splat=name == "this tree" and not args.no_splat,
                              threads=args.baseline_threads if name == "baseline" else None)
            if result.get("splat") is not None:
                splats.append(result["splat"])
            images[name] = np.load(result["images"])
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
        old, now = images["baseline"], images["this tree"]
        rel = np.abs(now - old).sum() / max(float(np.abs(old).sum()), 1e-30)
        peak = np.abs(now - old).max() / max(float(np.abs(old).max()), 1e-30)
        same = "the same values" if np.array_equal(now, old) else "they differ"
        print(f"images, this tree against the baseline, {len(old)} frames: rel-L1 {rel:.2e}, largest texel "
              f"difference {peak:.2e} of the peak (float32 EXRs: {same})")
    if splats:
        limit = min(splats)
        print(f"the machine's limit (GPU splat of {best['this tree'][1]['triangles']} triangles into a "
              f"{args.resolution}² float target + readback, best of {7 * len(splats)}): {limit:.4f} s")
        for name, (total, _) in best.items():
            print(f"  {name}: later frames {total:.3f} s = {total / limit:.1f}× the limit (goal ≤ 10×)")


if __name__ == "__main__":
    main(sys.argv[1:])

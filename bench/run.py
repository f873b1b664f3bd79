"""Benchmarks: ``./dev bench [bake|gpu|redraw|preview|culling|frames|shadows|accuracy|farm|planner|all]
[--frames N] [--sizes …]``.

bake      CPU bake time per frame on the demo pool scene for 120², 160², 200² water
          meshes (the paper's sizes), split into prepare (scene reading, beams, hierarchy),
          UV raster, irradiance and file writing; all sizes measured in one run.
gpu       GPU camera render at 1024×768 (the paper's Table 2 settings) per stage, fps,
          and the CPU backend at the same pixels (the ratio); GPU vs CPU UV bake
redraw    a camera redraw from a cached frame state against the full path (prepare + upload +
          passes + readback), and a new view of a cached state
preview   the live viewport preview at 1024×768 (bench/preview.py): redraw with nothing changed,
          orbit with the water unchanged, playback with new water every frame, time per stage
culling   culling+clamping time, flat against hierarchical, at 120² … 1000² for the paper's
          four views, and the hierarchy's update cost (bench/hierarchy.py, no Blender needed)
frames    whole GPU frames at 1024×768 with flat and hierarchical culling, the four views,
          with the images compared (they must be the same)
shadows   the shadow passes' cost and shadow culling's gain against --no-shadows (bench/shadows.py)
accuracy  error against time per frame for UV bakes on the issue's two wave scenes, every
          setting, and the Pareto front (bench/accuracy_scenes.py); then the receivers table
          (floor, wall, tilted plane, smooth sphere: bench/receivers.py)
farm      a 100-frame bake serial, with --workers 2 and on Dask (bench/farm.py)
planner   what the per-frame plan saves on scenes that need less (bench/planner.py)
framecost the default bake frame of issue 21's wave scene stage by stage, against a baseline tree
          (bench/frame_costs.py: --baseline DIR, --frames N, --repeats R, --grid G)
"""

import argparse
import os
import platform
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [REPO, os.path.join(REPO, "tests"), os.path.join(REPO, "examples"), os.path.join(REPO, "bench")]

import numpy as np  # noqa: E402


def machine():
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as handle:
            cpu = next(line.split(":", 1)[1].strip() for line in handle if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}"


def pool_setup(grid):
    """The demo pool at ``grid``² water as a scene and its ``pipeline.SceneSetup``."""
    import pool_scene

    from addon.blender.settings import SceneSettings
    from addon.pipeline import setup

    scene = pool_scene.build(grid)
    return scene, setup(scene, SceneSettings(ior=1.333))


def bench_bake(frames, resolution, grids=(120, 160, 200)):
    import bpy

    from addon.blender.settings import BakeSettings
    from addon.commands.bake import bake_frame
    from addon.pipeline import frame_restored, prepare_frame

    print(f"\nCPU bake, demo pool scene, {resolution}² texels per receiver, {frames} frame(s) each, vector mode")
    print(f"{'water':>8} {'beams':>7} {'texels':>8} {'prepare':>7} {'raster':>7} {'irrad.':>7} "
          f"{'write':>7} {'total':>7}  (seconds per frame; prepare = scene, beams, hierarchy)")
    out = tempfile.mkdtemp(prefix="cv-bench-")
    for grid in grids:
        scene, scene_setup = pool_setup(grid)
        settings = BakeSettings(frames=(1, frames), out_dir=out, resolution=resolution)
        parts = np.zeros(4)
        state = None
        with frame_restored(scene):
            for frame in range(1, frames + 1):
                started = time.perf_counter()
                state = prepare_frame(bpy.context, scene_setup, frame, previous=state)
                prepare = time.perf_counter() - started
                record = bake_frame(state, settings)
                parts += [prepare, *record["timing"].values()]
        parts /= frames
        texels = sum(r["samples"] for r in record["receivers"].values())
        print(f"{grid:>6}² {record['beams']:>7} {texels:>8} " + " ".join(f"{p:>7.3f}" for p in parts)
              + f" {parts.sum():>7.3f}")


def bench_gpu(frames, grids=(120, 160, 200), width=1024, height=768):
    """GPU camera render (the paper's Table 2 settings) against the CPU at the same pixels."""
    import bpy

    from addon.blender.settings import BakeSettings
    from addon.commands.bake import bake_frame
    from addon.commands.render import camera_view, water_space_view
    from addon.core.receivers.cpu_irradiance import irradiance_at_points
    from addon.gpu_backend import gpu_status
    from addon.gpu_backend.screen import ScreenRenderer
    from addon.pipeline import frame_restored, prepare_frame

    ok, renderer = gpu_status()
    if not ok:
        print(f"\nGPU benchmark skipped: {renderer}")
        return
    print(f"\nGPU camera render on {renderer}, demo pool, {width}×{height}, vector mode, hierarchical "
          f"culling, mean of {frames} frame(s); CPU = the CPU backend at the same G-buffer points")
    print(f"{'water':>8} {'beams':>7} {'drawn':>7} {'cull':>7} {'upload':>7} {'gbuffer':>7} {'beams':>7} "
          f"{'compos.':>7} {'readb.':>7} {'GPU s':>7} {'fps':>6} {'CPU s':>7} {'CPU/GPU':>7}")
    for grid in grids:
        scene, scene_setup = pool_setup(grid)
        camera = scene.objects["Camera"]
        totals, cpu_seconds = {}, 0.0
        state = None
        with frame_restored(scene):
            for frame in range(1, frames + 1):
                state = prepare_frame(bpy.context, scene_setup, frame, previous=state)
                depsgraph = bpy.context.evaluated_depsgraph_get()
                view = water_space_view(state.scene.space, camera_view(camera.evaluated_get(depsgraph), depsgraph,
                                                                       width, height))
                result = ScreenRenderer().render(state, view, keep_gbuffer=True, timed=True)
                for stage, seconds in result.timing.items():
                    totals[stage] = totals.get(stage, 0.0) + seconds / frames
                started = time.perf_counter()
                irradiance_at_points(state.beams, result.positions[result.covered], result.normals[result.covered])
                cpu_seconds += (time.perf_counter() - started) / frames
        gpu_seconds = sum(totals.values())
        print(f"{grid:>6}² {len(state.beams):>7} {result.drawn:>7} " + " ".join(f"{totals[k]:>7.3f}" for k in
              ("cull+clamp", "beam upload", "G-buffer", "beam accumulation", "composite", "readback"))
              + f" {gpu_seconds:>7.3f} {1 / gpu_seconds:>6.2f} {cpu_seconds:>7.3f} {cpu_seconds / gpu_seconds:>7.2f}")

    print(f"\nUV bake, demo pool, 7 receivers at 512², {grids[-1]}² water, seconds per frame (frame 1)")
    scene, scene_setup = pool_setup(grids[-1])
    with frame_restored(scene):
        state = prepare_frame(bpy.context, scene_setup, 1)
    out = tempfile.mkdtemp(prefix="cv-bench-")
    times = {}
    for backend in ("cpu", "gpu"):
        record = bake_frame(state, BakeSettings(frames=(1, 1), out_dir=out, previews=False), backend)
        times[backend] = record["timing"]
    print(f"{'backend':>8} " + " ".join(f"{k:>10}" for k in times["cpu"]) + f" {'total':>8}")
    for backend, timing in times.items():
        print(f"{backend:>8} " + " ".join(f"{v:>10.3f}" for v in timing.values()) + f" {sum(timing.values()):>8.3f}")
    print(f"CPU/GPU irradiance ratio: {times['cpu']['irradiance'] / times['gpu']['irradiance']:.2f}")


def bench_redraw(grids=(120, 200), width=1024, height=768, repeats=5):
    """A camera redraw from a cached frame state against the full path (read the scene, build
    beams and hierarchy, upload, every pass, readback), as a viewport redraws."""
    import bpy

    from addon.commands.render import camera_view, water_space_view
    from addon.gpu_backend import gpu_status
    from addon.gpu_backend.screen import ScreenRenderer
    from addon.pipeline import frame_restored, prepare_frame

    ok, renderer = gpu_status()
    if not ok:
        print(f"\nRedraw benchmark skipped: {renderer}")
        return
    print(f"\nRedraw from a cached frame state on {renderer}, demo pool frame 1, {width}×{height}, best of {repeats}:")
    print("full = prepare the frame + fresh renderer (upload, targets, passes) + readback, as every render did;")
    print("new view = cached state, the camera moved (cull + draw list + passes); redraw = same state and view")
    print(f"{'water':>8} {'full s':>8} {'new view s':>10} {'redraw s':>9} {'full/redraw':>11} {'same':>8}")
    for grid in grids:
        scene, scene_setup = pool_setup(grid)
        camera = scene.objects["Camera"]
        full, moved, redraw = [], [], []
        with frame_restored(scene):
            for _ in range(repeats):
                started = time.perf_counter()
                state = prepare_frame(bpy.context, scene_setup, 1)
                depsgraph = bpy.context.evaluated_depsgraph_get()
                view = water_space_view(state.scene.space, camera_view(camera.evaluated_get(depsgraph), depsgraph,
                                                                       width, height))
                first = ScreenRenderer().render(state, view)
                full.append(time.perf_counter() - started)
            renderer_cached = ScreenRenderer()
            renderer_cached.render(state, view)
            for k in range(repeats):
                shifted = type(view)(view.view_proj @ _small_turn(k + 1), view.eye, width, height)
                started = time.perf_counter()
                renderer_cached.render(state, shifted)
                moved.append(time.perf_counter() - started)
            for _ in range(repeats):
                started = time.perf_counter()
                again = renderer_cached.render(state, view)
                redraw.append(time.perf_counter() - started)
        same = float(np.abs(again.image - first.image).sum() / max(np.abs(first.image).sum(), 1e-30))
        print(f"{grid:>6}² {min(full):>8.3f} {min(moved):>10.3f} {min(redraw):>9.3f} "
              f"{min(full) / min(redraw):>11.2f} {same:>8.1e}")


def _small_turn(k):
    """A 4×4 rotation of 0.2°·k about z (a camera orbiting a little)."""
    a = np.radians(0.2 * k)
    turn = np.eye(4)
    turn[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    return turn


def pool_views(grid):
    """The demo pool at ``grid``² (frame 1) as a frame state and the paper's four views
    (≈ 100/50/35/25% of the beams visible) as water-space → clip matrices at 1024×768."""
    import bpy
    import hierarchy as views

    from addon.pipeline import frame_restored, prepare_frame

    scene, scene_setup = pool_setup(grid)
    with frame_restored(scene):
        state = prepare_frame(bpy.context, scene_setup, 1)
    fitted = views.paper_views(state.hierarchy, state.receiver_boxes)
    matrices = [(name, views.view_matrix(eye, target, fov), np.asarray(eye, float), fraction)
                for (name, _, fov, fraction), (_, _, eye, target) in zip(fitted, views.VIEWS)]
    return state, matrices


def bench_frames(sizes=(120, 160, 200, 500, 1000), width=1024, height=768):
    """Whole GPU frames with flat and hierarchical culling+clamping, the paper's four views."""
    from addon.gpu_backend import gpu_status
    from addon.gpu_backend.screen import ScreenRenderer, View
    from helpers import rel_l1

    ok, renderer = gpu_status()
    if not ok:
        print(f"\nWhole-frame benchmark skipped: {renderer}")
        return
    print(f"\nWhole frames on {renderer}, {width}×{height}, demo pool frame 1, the paper's four views:")
    print("culling+clamping (per view: the hierarchy's per-frame update belongs to the frame state, not counted)")
    print("and whole-frame seconds, flat (per beam) against hierarchical; beams drawn; vis. = fraction of beams")
    print("in the frustum; 'same' = rel-L1 between the two images; 'none' = rel-L1 of hierarchical against no")
    print("culling at all")
    print(f"{'water':>8} {'view':>6} {'vis.':>5} {'drawn':>8} {'cull flat':>9} {'cull hier':>9} {'ratio':>6} "
          f"{'frame flat':>10} {'frame hier':>10} {'ratio':>6} {'same':>8} {'none':>8}")
    for grid in sizes:
        state, matrices = pool_views(grid)
        for name, view_proj, eye, fraction in matrices:
            runs = {}
            for culling in ("flat", "hierarchical", "none"):
                started = time.perf_counter()
                result = ScreenRenderer().render(state, View(view_proj, eye, width, height), culling=culling,
                                                 timed=True)
                runs[culling] = (result, time.perf_counter() - started)
            flat, hier = runs["flat"], runs["hierarchical"]
            cull_f, cull_h = flat[0].timing["cull+clamp"], hier[0].timing["cull+clamp"]
            print(f"{grid:>6}² {name:>6} {fraction:>5.2f} {hier[0].drawn:>8} {cull_f:>9.3f} {cull_h:>9.3f} "
                  f"{cull_f / cull_h:>6.2f} {flat[1]:>10.3f} {hier[1]:>10.3f} {flat[1] / hier[1]:>6.2f} "
                  f"{rel_l1(hier[0].image, flat[0].image):>8.1e} {rel_l1(hier[0].image, runs['none'][0].image):>8.1e}")


PARTS = ("bake", "gpu", "redraw", "preview", "frames", "culling", "shadows", "accuracy", "farm", "planner",
         "framecost")


def main(argv):
    parser = argparse.ArgumentParser(prog="./dev bench")
    parser.add_argument("what", nargs="?", choices=(*PARTS, "all"), default="all")
    parser.add_argument("--sizes", type=int, nargs="+", default=None,
                        help="water grids for 'frames' and 'culling' (default 120 160 200 500 1000) and "
                             "'shadows' (default 120 160 200)")
    parser.add_argument("--frames", type=int, default=3)
    parser.add_argument("--resolution", type=int, default=512)
    args, rest = parser.parse_known_args(argv)
    sizes = args.sizes or [120, 160, 200, 500, 1000]
    print(f"machine: {machine()}")
    wanted = PARTS if args.what == "all" else (args.what,)
    if "bake" in wanted:
        bench_bake(args.frames, args.resolution)
    if "gpu" in wanted:
        bench_gpu(args.frames)
    if "redraw" in wanted:
        bench_redraw()
    if "preview" in wanted:
        import preview

        preview.bench_preview(grids=(120, 200))
    if "culling" in wanted:
        import hierarchy

        hierarchy.main(["--sizes", *map(str, sizes)])
    if "frames" in wanted:
        bench_frames(sizes)
    if "shadows" in wanted:
        import shadows

        shadows.bench_shadows(tuple(args.sizes or (120, 160, 200)))
    if "accuracy" in wanted:
        import accuracy_scenes

        accuracy_scenes.main(rest)
        import receivers

        receivers.main([])  # the receivers table: floor, wall, tilted plane, smooth sphere (its own options)
    if "farm" in wanted:
        import farm

        farm.main(rest)
    if "planner" in wanted:
        import planner

        planner.main(rest)
    if "framecost" in wanted:
        import frame_costs

        frame_costs.main(rest)


if __name__ == "__main__":
    main(sys.argv[1:])

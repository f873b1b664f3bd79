"""Benchmark of the live viewport preview (``./dev bench preview``), on the demo pool at 1024×768.

Drawn offscreen through the preview's own draw function (``viewport.draw_offscreen``, the same as
a viewport's draw handler; a GPU sync after every stage), from the demo camera, in one run:
- redraw with nothing changed (the kept image copied);
- orbit, the water unchanged (the camera turned 2° about the pool's axis per draw), by both fast
  paths: the receivers' UV-space textures (made once per frame state) and the screen-space beams
  at the preview scale;
- playback, new water every draw (the timeline's next frame: Blender's evaluation of the Ocean
  modifier, then prepare and draw), by both paths;
- the full-resolution image drawn once the view rests.
Times are medians over the draws (ms), with the split per stage; goals from issue 8.
"""

import os
import statistics
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
for _path in (REPO, os.path.join(REPO, "examples")):
    if _path not in sys.path:
        sys.path.insert(0, _path)

import numpy as np  # noqa: E402

GOALS = {"redraw": ("≤ 30 ms", lambda ms: ms <= 30.0), "orbit": ("≥ 15 fps", lambda ms: 1000.0 / ms >= 15.0),
         "playback": ("≥ 5 fps", lambda ms: 1000.0 / ms >= 5.0)}
STAGES = ("scene eval", "prepare", "cull+clamp", "beam upload", "G-buffer", "beam accumulation", "composite",
          "UV raster", "UV gather", "UV upload", "receivers", "copy")
SHORT = {"scene eval": "eval", "prepare": "prep", "cull+clamp": "cull", "beam upload": "upld", "G-buffer": "gbuf",
         "beam accumulation": "beams", "composite": "comp", "UV raster": "uvras", "UV gather": "uvgath",
         "UV upload": "uvupl", "receivers": "recv", "copy": "copy"}


def _turn(angle_degrees, centre):
    """4×4 rotation by ``angle`` about the vertical axis through ``centre`` (world)."""
    a = np.radians(angle_degrees)
    turn = np.eye(4)
    turn[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    shift, back = np.eye(4), np.eye(4)
    shift[:3, 3], back[:3, 3] = -np.asarray(centre), centre
    return back @ turn @ shift


class _Run:
    """Draws of one scenario: total ms and the stage split of each."""

    def __init__(self, name, path):
        self.name, self.path, self.totals, self.stages = name, path, [], []

    def add(self, seconds, timing):
        self.totals.append(seconds * 1000.0)
        self.stages.append({k: v * 1000.0 for k, v in timing.items()})

    def median(self):
        return statistics.median(self.totals)

    def stage(self, key):
        return statistics.median([s.get(key, 0.0) for s in self.stages])


def bench_preview(grids=(120, 200), width=1024, height=768, draws=8):
    import bpy
    import pool_scene

    from addon.gpu_backend import gpu_status, resources
    from addon.ui import props, viewport

    ok, renderer_name = gpu_status()
    if not ok:
        print(f"\nPreview benchmark skipped: {renderer_name}")
        return
    if not hasattr(bpy.types.Scene, "caustic_volumes"):
        props.register()
    print(f"\nLive preview on {renderer_name}, demo pool, {width}×{height}, drawn offscreen by the viewport's draw "
          f"function (GPU sync after each stage); median ms over {draws} draws; preview scale 0.25")
    print("orbit: the camera turns 2° per draw, water unchanged; playback: the next frame per draw (Blender's own "
          "evaluation of the Ocean modifier included as 'eval')")
    header = (f"{'water':>6} {'scenario':<26} {'path':<30} {'ms':>7} {'fps':>6} {'goal':>9} {'met':>4}  "
              + " ".join(f"{SHORT[s]:>6}" for s in STAGES))
    print(header)
    for grid in grids:
        scene = pool_scene.build(grid)
        scene.caustic_volumes.preview_scale = 0.25
        camera = scene.objects["Camera"]
        renderer = viewport.PreviewRenderer()
        offscreen = resources.offscreen(width, height)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        view_matrix, projection = viewport.camera_matrices(camera, depsgraph, width, height)

        def draw(view, target, sync_eval=0.0, _drawing=(offscreen, scene, projection, renderer), **options):
            started = time.perf_counter()
            target_buffer, drawn_scene, drawn_projection, drawing = _drawing
            stats = viewport.draw_offscreen(target_buffer, drawn_scene, bpy.context.evaluated_depsgraph_get(), view,
                                            drawn_projection, drawing, target=target, timed=True, **options)
            stats.timing["scene eval"] = sync_eval
            return time.perf_counter() - started + sync_eval, stats

        rows = []
        scene.frame_set(1)
        seconds, stats = draw(view_matrix, "rest", quality=viewport.FULL)  # shaders, frame state, first image
        first_ms = seconds * 1000.0
        rest = _Run("rest: full resolution", f"{stats.path} ×1")
        for k in range(2):  # the view comes to rest somewhere new: the exact image of a kept frame state
            seconds, stats = draw(view_matrix @ _turn(0.5 * (k + 1), (0.0, 0.0, 0.0)), "rest-new",
                                  quality=viewport.FULL)
            rest.add(seconds, stats.timing)
        redraw = _Run("redraw, nothing changed", "kept image copied")
        for _ in range(draws):
            seconds, stats = draw(view_matrix, "rest", quality=viewport.AUTO)
            assert stats.path == viewport.CACHED, stats.path
            redraw.add(seconds, stats.timing)
        rows += [("redraw", redraw)]
        started = time.perf_counter()
        renderer.prefetch_uv(scene)  # made once per frame state, while the view rests
        uv_build_ms = (time.perf_counter() - started) * 1000.0
        centre = np.array([0.0, 0.0, -0.75])
        orbit_runs = {}
        for path in ("uv", "screen"):
            run = _Run("orbit, water unchanged", "receiver textures (UV)" if path == "uv" else "screen beams ×0.25")
            for k in range(draws):
                view = view_matrix @ _turn(2.0 * (k + 1), centre)
                seconds, stats = draw(view, f"orbit-{path}", quality=viewport.INTERACTIVE, interactive=path)
                run.add(seconds, stats.timing)
            orbit_runs[path] = run
        rows += [("orbit", orbit_runs["uv"]), ("orbit", orbit_runs["screen"])]
        play_runs = {}
        frame = 1
        for path in ("screen", "uv"):
            run = _Run("playback, new water/draw", "screen beams ×0.25" if path == "screen" else
                       "receiver textures (UV)")
            for _ in range(draws if path == "screen" else max(2, draws // 3)):
                frame += 1
                started = time.perf_counter()
                scene.frame_set(frame)
                bpy.context.evaluated_depsgraph_get()
                evaluated = time.perf_counter() - started
                seconds, stats = draw(view_matrix, f"play-{path}", sync_eval=evaluated, quality=viewport.INTERACTIVE,
                                      interactive=path, playing=True)
                assert stats.prepared
                run.add(seconds, stats.timing)
            play_runs[path] = run
        rows += [("playback", play_runs["screen"]), ("playback", play_runs["uv"]), (None, rest)]
        for goal_key, run in rows:
            ms = run.median()
            goal, met = GOALS[goal_key] if goal_key else ("", None)
            verdict = "" if met is None else ("yes" if met(ms) else "no")
            print(f"{grid:>5}² {run.name:<26} {run.path:<30} {ms:>7.1f} {1000.0 / ms:>6.1f} {goal:>9} {verdict:>4}  "
                  + " ".join(f"{run.stage(s):>6.1f}" for s in STAGES))
        print(f"       {len(renderer.state.beams)} beams; first draw (shaders, frame state, image) {first_ms:.0f} ms; "
              f"the UV textures of one frame state ({stats_uv_resolution(scene)}² texels × "
              f"{len(renderer.state.receivers)} receivers) took {uv_build_ms:.0f} ms, made once per frame state "
              "while the view rests")
        offscreen.free()
        renderer.free()


def stats_uv_resolution(scene):
    from addon.ui.viewport import PreviewOptions

    return PreviewOptions.from_scene(scene).uv_resolution


if __name__ == "__main__":
    bench_preview()

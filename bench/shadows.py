"""Benchmark: shadowed caustics per frame on the demo pool (``./dev bench shadows``).

    ./dev bench shadows [--sizes 120 160 200]      (bench/run.py → bench_shadows, best of 5)

The demo pool (examples/pool_scene.py: 4 m × 4 m, 1.5 m deep, sun 30° from vertical, the diving
board 0.9 m above the water, a sphere and a box under it), frame 1, for each water size, in one run:

1. The frame build (``pipeline.prepare``: scene reading not included) with shadows off, with
   shadows and S_min = 1 (no culling) and with shadows and S_min = 0.65 (the paper's), and its
   shadow passes timed alone on the same data: the light's visibility at the water vertices
   (rays past the board and the walls, ``shadows.vertex_light_visibility``), hierarchical shadow
   culling (``shadows.shadow_cull``) and the underwater reach (one first-hit ray per water vertex
   and underwater object, ``shadows.refracted_reach``).
2. GPU frames at 1024×768 (the camera render's passes: cull+clamp, G-buffer, beams, composite,
   readback) with shadow culling (S_min = 0.65), without (S_min = 1: the same visibility,
   nothing culled) and with shadows off (every beam drawn), on a heavily shadowed view (looking
   straight down at the floor under the board's shadow) and on the demo camera's view with the
   board removed (no occluder; the walls, 0.3 m above the water, still shadow a strip of it):
   beams drawn, draw and whole-frame (build + draw) seconds and the gain in frames per second,
   beside the paper's Table 2 gains of shadow culling over hierarchical rendering (+7% … +22%
   fps); and the cost of the underwater shadows in the beam pass (the same state drawn with its
   reach and without: the REACH shader variant).
Times are best of ``repeats``; on a loaded machine compare them only as ratios within one run.
"""

import time
from dataclasses import replace

import numpy as np
from hierarchy import best_of

# The paper's Table 2 (fps): hierarchical, then with shadow culling, per view and mesh size.
PAPER_TABLE2 = {"Fig. 1 left": ((6.85, 4.89, 3.58), (7.33, 5.40, 4.00)),
                "Fig. 1 centre": ((11.98, 7.98, 5.17), (13.34, 9.32, 6.05)),
                "Fig. 1 right": ((5.86, 3.50, 2.25), (6.55, 4.07, 2.59)),
                "Fig. 3": ((12.55, 9.39, 6.46), (14.98, 11.50, 7.90))}


def paper_gains():
    """(view, [gain % per mesh size]) of the paper's Table 2: shadow culling over hierarchical."""
    return [(view, [100.0 * (c / h - 1.0) for h, c in zip(*rows)]) for view, rows in PAPER_TABLE2.items()]


def shadowed_view(every, shadowed, boardless, width, height):
    """A view looking straight down at the floor under the board's shadow: the floor footprint of
    the beams the board's shadow removes (in ``every``, the state with shadows off, present in
    ``boardless`` (shadows on, no board: the walls' shadows) and not in ``shadowed``), its long
    side across the picture's width (about a third of the picture is the board's shadow)."""
    from addon.core.light.hierarchy import look_at_matrix, perspective_matrix
    from addon.gpu_backend.screen import View

    key = np.array([1, 1 << 21, 1 << 42])
    ids = every.beams.vertex_ids @ key
    gone = ~np.isin(ids, shadowed.beams.vertex_ids @ key) & np.isin(ids, boardless.beams.vertex_ids @ key)
    corners = every.beams.cross_section(every.z_bottom, np.flatnonzero(gone)).reshape(-1, 2)
    lo, hi = np.percentile(corners, 5, axis=0), np.percentile(corners, 95, axis=0)
    target = np.append(0.5 * (lo + hi), every.z_bottom)
    height_above = 2.5
    eye = target + np.array([0.0, -0.3, height_above])
    half = 0.55 * (hi - lo).max() * height / width  # m of floor in half the view's height: the long side fits
    fov = 2.0 * np.degrees(np.arctan(half / height_above))
    view_proj = perspective_matrix(fov, width / height, 0.1, 50.0) @ look_at_matrix(eye, target)
    return View(view_proj, eye, width, height)


def pass_times(data, options, repeats):
    """Seconds of the frame build and of its shadow passes alone, on one frame's ``SceneData``."""
    from addon.core.frame_state import build_frame_state, shadow_cull_decision
    from addon.core.occlusion import shadows

    build, state = best_of(repeats, lambda: build_frame_state(data, options, 1))
    casters = list(data.occluders) + list(data.receivers)
    light_s, visibility = best_of(repeats, lambda: shadows.vertex_light_visibility(state.mesh.vertices, data.light,
                                                                                   casters))
    cull_s, _ = best_of(repeats, lambda: shadows.shadow_cull(state.hierarchy, state.beams, visibility,
                                                             options.shadow_tolerance, water=state.mesh))
    objects = list(data.receivers) + list(data.occluders)
    reach_s, _ = best_of(repeats, lambda: shadows.refracted_reach(state.beams, objects))
    decide_s, _ = best_of(repeats, lambda: shadow_cull_decision(state.beams, visibility, len(state.mesh.triangles)))
    return state, {"build": build, "light": light_s, "cull": cull_s, "reach": reach_s, "decide": decide_s}


def draw_seconds(states, view, repeats):
    """Per state (a dict of ``FrameState``): (best seconds of a camera render through ``view`` with
    a fresh renderer, so the view's cull and draw list are made each time; beams drawn; the image).
    The states take turns in every repeat, so a machine's changing load falls on all alike."""
    from addon.gpu_backend.screen import ScreenRenderer

    best = {k: (np.inf, 0, None) for k in states}
    for _ in range(repeats):
        for k, state in states.items():
            started = time.perf_counter()
            result = ScreenRenderer().render(state, view, timed=True)
            seconds = time.perf_counter() - started
            if seconds < best[k][0]:
                best[k] = (seconds, result.drawn, result.image)
    return best


def bench_shadows(grids=(120, 160, 200), width=1024, height=768, repeats=5, out=print):
    import bpy
    import pool_scene

    from addon.blender.settings import SceneSettings
    from addon.commands.render import camera_view, shadow_report, water_space_view
    from addon.core.frame_state import FrameOptions
    from addon.gpu_backend import gpu_status
    from addon.pipeline import read_frame, setup

    ok, renderer = gpu_status()
    out(f"\nShadowed caustics, demo pool frame 1 (examples/pool_scene.py), best of {repeats}; GPU frames on "
        f"{renderer if ok else 'no GPU: ' + renderer}, {width}×{height}")
    out("Frame build (ms; scene reading not included): shadows off | shadows, S_min = 1 | shadows, S_min = 0.65;")
    out("its shadow passes alone: light visibility (rays from the water vertices), culling, underwater reach")
    out(f"{'water':>6} {'beams':>7} {'off':>7} {'S=1':>7} {'S=.65':>7} {'light':>7} {'rays':>6} {'cull':>6} "
        f"{'culled':>6} {'reach':>7} {'rays':>7} {'light+reach % of build':>23}")
    rows = []
    for grid in grids:
        scene = pool_scene.build(grid)
        scene.frame_set(1)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        settings = {name: SceneSettings(ior=1.333, **kw) for name, kw in
                    (("off", {"shadows": False}), ("nocull", {"shadow_tolerance": 1.0}), ("cull", {}))}
        data = read_frame(depsgraph, setup(scene, settings["cull"]))
        states, times = {}, {}
        for name, s in settings.items():
            states[name], times[name] = pass_times(data, FrameOptions.from_settings(s), repeats)
        cull = states["cull"]
        passes = cull.passes
        light_rays = passes["light_visibility"]["rays"] if isinstance(passes["light_visibility"], dict) else 0
        reach_rays = passes["underwater_shadows"]["rays"] if isinstance(passes["underwater_shadows"], dict) else 0
        culled = passes["shadow_cull"]["beams_culled"] if isinstance(passes["shadow_cull"], dict) else 0
        t = times["cull"]
        out(f"{grid:>5}² {len(states['nocull'].beams):>7} {times['off']['build'] * 1e3:>7.1f} "
            f"{times['nocull']['build'] * 1e3:>7.1f} {t['build'] * 1e3:>7.1f} {t['light'] * 1e3:>7.1f} {light_rays:>6} "
            f"{t['cull'] * 1e3:>6.1f} {culled:>6} {t['reach'] * 1e3:>7.1f} {reach_rays:>7} "
            f"{100 * (t['light'] + t['reach']) / t['build']:>22.0f}%")
        camera = scene.objects["Camera"]
        bpy.data.objects.remove(scene.objects["DivingBoard"])  # no occluder left
        bare_settings = {name: SceneSettings(ior=1.333, **kw) for name, kw in
                         (("nocull", {"shadow_tolerance": 1.0}), ("cull", {}))}
        bare_data = read_frame(depsgraph, setup(scene, bare_settings["cull"]))
        bare = {name: pass_times(bare_data, FrameOptions.from_settings(s), repeats)
                for name, s in bare_settings.items()}
        view = water_space_view(data.space, camera_view(camera.evaluated_get(depsgraph), depsgraph, width, height))
        rows.append((grid, states, times, bare, view, shadow_report(passes), shadow_report(bare["cull"][0].passes)))
    for grid, _, _, _, _, report, bare_report in rows:
        out(f"  {grid}²  {report}\n        board removed: {bare_report}")
    out("Shadow culling's cost model (frame_state.shadow_cull_decision): what S_min = 0.65 adds to S_min = 1 where it")
    out("predicts culling does not pay (the beams are then those of S_min = 1, bit for bit)")
    for grid, _, times, _, _, _, _ in rows:
        t = times["cull"]
        out(f"  {grid}²  decision {t['decide'] * 1e3:.2f} ms = {100 * t['decide'] / times['nocull']['build']:.2f}% "
            f"of the S_min = 1 build ({times['nocull']['build'] * 1e3:.1f} ms); culling itself "
            f"{t['cull'] * 1e3:.1f} ms")
    if not ok:
        out("GPU frames skipped: " + renderer)
        return
    out("\nGPU frames: drawn = beams drawn; draw = the camera render's passes (s); frame = build + draw (s), with")
    out("shadows off (every beam drawn, as the paper's hierarchical row draws the shadowed beams too), shadows")
    out("with S_min = 1 (no culling: the beams whose three corners are shadowed carry no flux and are dropped")
    out("when built) and S_min = 0.65; gain = fps at S_min = 0.65 over fps at S_min = 1 and over shadows off;")
    out("lost = rel-L1 of the S_min = 0.65 image against S_min = 1 (the light culling drops in this view);")
    out("reach = the beam pass's extra cost of the underwater shadows (the same state drawn without them)")
    out(f"{'water':>6} {'view':<16} {'drawn off':>9} {'S=1':>6} {'S=.65':>6} {'draw off':>8} {'S=1':>6} {'S=.65':>6} "
        f"{'gain/S=1':>8} {'/off':>6} {'frame off':>9} {'S=1':>6} {'S=.65':>6} {'gain/S=1':>8} {'/off':>6} "
        f"{'lost':>8} {'reach':>6}")
    for grid, states, times, bare, view, _, _ in rows:
        bare_states = {"off": states["off"], **{k: v[0] for k, v in bare.items()}}
        bare_times = {"off": times["off"], **{k: v[1] for k, v in bare.items()}}
        under = shadowed_view(states["off"], states["nocull"], bare_states["nocull"], width, height)
        for name, st, tm, v in (("under the board", states, times, under), ("camera, no board", bare_states,
                                                                             bare_times, view)):
            variants = {k: st[k] for k in ("off", "nocull", "cull")}
            if st["cull"].reach is not None:
                variants["no reach"] = replace(st["cull"], reach=None, gpu=None)
            draws = draw_seconds(variants, v, repeats)
            no_reach = draws.pop("no reach", draws["cull"])[0]
            d = {k: draws[k][0] for k in draws}
            f = {k: tm[k]["build"] + d[k] for k in d}
            reference = max(np.abs(draws["nocull"][2]).sum(), 1e-30)
            lost = float(np.abs(draws["nocull"][2] - draws["cull"][2]).sum() / reference)
            out(f"{grid:>5}² {name:<16} {draws['off'][1]:>9} {draws['nocull'][1]:>6} {draws['cull'][1]:>6} "
                f"{d['off']:>8.3f} {d['nocull']:>6.3f} {d['cull']:>6.3f} {100 * (d['nocull'] / d['cull'] - 1):>7.1f}% "
                f"{100 * (d['off'] / d['cull'] - 1):>5.1f}% {f['off']:>9.3f} {f['nocull']:>6.3f} {f['cull']:>6.3f} "
                f"{100 * (f['nocull'] / f['cull'] - 1):>7.1f}% {100 * (f['off'] / f['cull'] - 1):>5.1f}% "
                f"{lost:>8.1e} {100 * (d['cull'] / no_reach - 1):>5.1f}%")
    out("\nThe paper's Table 2, shadow culling over hierarchical (GeForce 6800, 1024×768, S_min = 0.65), "
        "fps gain at 120² / 160² / 200²:")
    for view, gains in paper_gains():
        out(f"  {view:<14} " + " / ".join(f"+{g:.1f}%" for g in gains))


def main(argv=None):
    import argparse

    parser = argparse.ArgumentParser(prog="bench/shadows.py")
    parser.add_argument("--sizes", type=int, nargs="+", default=[120, 160, 200])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    bench_shadows(tuple(args.sizes), repeats=args.repeats)

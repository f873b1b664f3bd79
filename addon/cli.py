"""``blender --command caustic_volumes …``: argument parsing and exit codes only.

Exit codes: 0 success, 1 bad input (a message names the object and the problem; with
``--stop-on-error`` also a failed frame), 2 bad command-line usage, 3 some frames failed
(the others are baked; bake.json lists the failures), 130 interrupted (Ctrl-C).
"""

import argparse
import gc
import os
import sys
import time

import bpy
import numpy as np

from .bake import BakeInterrupted
from .core.errors import CausticInputError
from .workers import EXIT_FAILED_FRAMES, EXIT_INTERRUPTED

CLI_ID = "caustic_volumes"
_handle = None


class UsageError(Exception):
    """A command-line mistake; argparse would otherwise call sys.exit."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise UsageError(f"{self.prog}: {message}")


def _scene_options():
    """Options both subcommands share: the scene file, roles, water and accumulation mode."""
    from .core.cpu_irradiance import MODES
    from .settings import NORMALS

    shared = argparse.ArgumentParser(add_help=False)
    shared.add_argument("scene", metavar="SCENE.blend")
    shared.add_argument("--water", metavar="NAME")
    shared.add_argument("--receivers", type=lambda s: [n for n in s.split(",") if n], metavar="NAME,NAME")
    shared.add_argument("--light", metavar="NAME")
    shared.add_argument("--ior", type=float, default=None)
    shared.add_argument("--mode", choices=("auto", *MODES), default="auto",
                        help="vector (exact on walls), intensity (flat-water cosine), auto (default: intensity "
                             "where it equals vector within 0.1%%, per frame; see --explain)")
    shared.add_argument("--light-scale", dest="light_scale", type=float, default=1.0, metavar="X",
                        help="multiply the light's strength (default 1)")
    shared.add_argument("--normals", choices=NORMALS, default="auto",
                        help="the water's normals: auto (custom split normals where present, else the cubic fit), "
                             "mesh (Blender's vertex normals), split, cubic")
    shared.add_argument("--refine", type=_refine, default=(1, False), metavar="K|auto",
                        help="split each water triangle into K×K beams over its smooth patch; auto: K = 3 only "
                             "where beams converge at the receivers (default 1)")
    shared.add_argument("--no-shadows", dest="shadows", action="store_false",
                        help="no shadows from occluders above the water or objects under it")
    shared.add_argument("--shadow-tolerance", dest="shadow_tolerance", type=float, default=0.65, metavar="S_MIN",
                        help="hierarchical shadow culling: drop the beams of water regions shadowed more than "
                             "this fraction (1: never; default 0.65)")
    shared.add_argument("--force", type=_force, default=(), metavar="STAGE,…",
                        help="run planner stages even where they change nothing: reuse, unreached, unlit, "
                             "light_visibility, underwater, mode, or all")
    shared.add_argument("--explain", action="store_true", help="print each frame's plan (what ran, what was "
                                                               "left out and why)")
    return shared


def _force(text):
    from .core.plan import parse_force

    try:
        return tuple(sorted(parse_force(text)))
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _refine(text):
    if text == "auto":
        return 3, True
    try:
        return int(text), False
    except ValueError:
        raise argparse.ArgumentTypeError(f"refine must be a whole number K or 'auto', got {text!r}") from None


def scene_options(args):
    """The ``SceneSettings`` fields of parsed arguments, as a dict."""
    refine, adaptive = args.refine
    return {"water": args.water, "receivers": args.receivers, "light": args.light, "ior": args.ior,
            "mode": args.mode, "light_scale": args.light_scale, "normals": args.normals, "refine": refine,
            "refine_adaptive": adaptive, "shadows": args.shadows, "shadow_tolerance": args.shadow_tolerance,
            "force": args.force, "explain": args.explain}


def build_parser():
    from .settings import BACKENDS, INTEGRATIONS, PASSES

    parser = _Parser(prog=f"blender --command {CLI_ID}",
                     description="Bake refractive water caustics (see the README).")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    shared = _scene_options()
    bake = commands.add_parser("bake", parents=[shared], help="bake caustic irradiance textures in UV space")
    bake.add_argument("--frames", required=True, metavar="SPEC", type=_frame_spec,
                      help="frames to bake: 1-250, 7, or a list such as 1,5,10-20 (negative frames allowed)")
    bake.add_argument("--step", type=int, default=1, metavar="N", help="every N-th frame of each range")
    bake.add_argument("--out", required=True, type=_path(), metavar="DIR")
    bake.add_argument("--resolution", type=int, default=512, metavar="PX")
    bake.add_argument("--backend", choices=BACKENDS, default="auto",
                      help="auto (default): the GPU where a hardware GPU draws, else the CPU; gpu: the GPU "
                           "wherever Blender's gpu module can draw (else cpu with a warning); cpu")
    bake.add_argument("--integration", choices=INTEGRATIONS, default="exact",
                      help="exact (default): each texel the mean irradiance over its patch of surface; "
                           "points: the mean of --samples² point samples")
    bake.add_argument("--samples", type=int, default=1, metavar="N",
                      help="average N×N sample points per texel (anti-aliasing, steadier foci); default 1")
    bake.add_argument("--no-previews", dest="previews", action="store_false",
                      help="skip the PNG previews beside the EXR files")
    bake.add_argument("--projector", action="store_true",
                      help="light the receivers without a UV map through a projector map (one horizontal caustic "
                           "map at their depth; `link` projects it in their materials)")
    bake.add_argument("--half", action="store_true", help="half-float EXRs (values beyond ±65504 clipped, counted)")
    bake.add_argument("--png16", action="store_true",
                      help="16-bit linear PNGs (counts × the scale in bake.json = W/m²) instead of 8-bit previews")
    bake.add_argument("--resume", action="store_true",
                      help="skip frames whose files are complete and were made from the same scene and settings")
    bake.add_argument("--keep-going", dest="keep_going", action="store_true", default=True,
                      help="record a failed frame and go on (the default; exit code 3 if any failed)")
    bake.add_argument("--stop-on-error", dest="keep_going", action="store_false",
                      help="stop at the first failed frame (exit code 1)")
    bake.add_argument("--workers", type=int, default=1, metavar="N",
                      help="split the frames over N Blender processes on this machine")
    bake.add_argument("--chunk-report", dest="chunk_report", action="store_true",
                      help="write this run's report under DIR/.caustic_volumes/workers/ instead of DIR/bake.json: "
                           "one chunk of a farm job (a final bake of all frames with --resume merges them)")
    render = commands.add_parser("render", parents=[shared], help="render the caustics seen from a camera (GPU)")
    render.add_argument("--camera", required=True, metavar="NAME")
    render.add_argument("--frame", required=True, type=int, metavar="F")
    render.add_argument("--out", required=True, type=_path(), metavar="FILE.exr")
    render.add_argument("--pass", dest="render_pass", choices=PASSES, default=PASSES[0])
    render.add_argument("--width", type=int, metavar="W")
    render.add_argument("--height", type=int, metavar="H")
    render.add_argument("--ambient", type=float, default=0.0, metavar="K_A",
                        help="ambient irradiance K_a in W/m² for the shaded pass")
    render.add_argument("--no-hierarchy", dest="culling", action="store_const", const="flat", default="hierarchical",
                        help="cull and clamp every beam on its own (the flat reference) instead of by parent beams")
    report = commands.add_parser("report", parents=[shared],
                                 help="error against run time: the extension's settings and Cycles against photons")
    report.add_argument("--out", required=True, metavar="DIR")
    report.add_argument("--frame", type=int, metavar="F", help="the frame to measure (default: the scene's current)")
    report.add_argument("--budget", type=float, default=600.0, metavar="SECONDS",
                        help="wall-clock seconds for the whole report (default 600)")
    report.add_argument("--resolution", type=int, default=128, metavar="PX", help="texels a side (default 128)")
    report.add_argument("--noise", type=float, default=0.01, metavar="REL_L1",
                        help="the reference's target noise, rel-L1 at the texels (default 0.01)")
    report.add_argument("--backend", choices=BACKENDS, default="auto",
                        help="auto/gpu: CPU settings plus GPU ones where the GPU draws; cpu: CPU only")
    report.add_argument("--cycles", choices=("auto", "mnee", "path", "both", "none"), default="auto",
                        help="Cycles beside it: auto (MNEE shadow caustics where they can run, else path tracing)")
    report.add_argument("--reference-surface", dest="reference_surface", choices=("flat", "smooth"), default="flat",
                        help="the water the reference traces: flat triangles with interpolated normals (as Blender "
                             "renders the mesh; default) or the smooth PN surface through them")
    link = commands.add_parser("link", help="add a bake to its receivers' materials (see addon/materials.py)")
    link.add_argument("scene", metavar="SCENE.blend")
    link.add_argument("--bake", required=True, metavar="DIR")
    link.add_argument("--through-water", action=argparse.BooleanOptionalAction, default=None,
                      help="radiance × 1/η² for a camera looking through the water surface; default: when the "
                           "scene camera is above the water's lowest point (or there is no camera)")
    link.add_argument("--save-as", metavar="OUT.blend", help="save there instead of over SCENE.blend")
    unlink = commands.add_parser("unlink", help="remove what link added to the materials")
    unlink.add_argument("scene", metavar="SCENE.blend")
    unlink.add_argument("--save-as", metavar="OUT.blend", help="save there instead of over SCENE.blend")
    return parser


def _path():
    """An argparse type: a path that is not empty (an empty one would mean the current folder)."""
    def parse(text):
        if not text.strip():
            raise argparse.ArgumentTypeError("must name a path, not an empty string")
        return text
    return parse


def one_line(text):
    """``text`` with control characters (newlines in object names) escaped, so every message
    the command prints stays one line."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))


def _frame_spec(text):
    from .settings import is_frame_spec

    if not is_frame_spec(text):
        raise argparse.ArgumentTypeError(f"frames must look like 1-250, 7 or 1,5,10-20, got {text!r}")
    return text


def main(argv):
    """Run one subcommand; returns the process exit code. GPU objects are freed before
    returning (Blender tears its GPU context down before Python's modules)."""
    try:
        args = build_parser().parse_args(list(argv))
    except UsageError as error:
        print(one_line(error), file=sys.stderr)
        return 2
    try:
        return _run(args)
    finally:
        from . import gpu_backend

        gpu_backend.free()
        gc.collect()


def _run(args):
    try:
        if args.command == "bake":
            return _bake(args)
        if args.command == "render":
            return _render(args)
        if args.command in ("link", "unlink"):
            return _link(args)
        if args.command == "report":
            return _report(args)
    except CausticInputError as error:
        print(f"caustic_volumes: error: {one_line(error)}", file=sys.stderr)
        return 1
    except BakeInterrupted as stop:
        report = stop.report
        print(f"caustic_volumes: interrupted: {len(report.frames)} frame(s) done and kept; "
              "run again with --resume to bake the rest", file=sys.stderr)
        return EXIT_INTERRUPTED
    except KeyboardInterrupt:
        print("caustic_volumes: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except OSError as error:
        print(f"caustic_volumes: error: could not write the output: {one_line(error)}", file=sys.stderr)
        return 1
    except (FloatingPointError, RuntimeError, np.linalg.LinAlgError) as error:  # a bug or a GPU failure
        print(f"caustic_volumes: internal error: {one_line(error)}", file=sys.stderr)
        return 1
    return 2


def _bake(args):
    from .bake import bake
    from .settings import BakeSettings, parse_frame_spec
    from .workers import worker_report_path

    frames = parse_frame_spec(args.frames, args.step)
    _open_blend(args.scene)
    settings = BakeSettings(frames=frames, out_dir=os.path.abspath(args.out), resolution=args.resolution,
                            backend=args.backend, previews=args.previews, integration=args.integration,
                            samples=args.samples, resume=args.resume, keep_going=args.keep_going,
                            workers=args.workers, half=args.half, png16=args.png16, projector=args.projector,
                            **scene_options(args))
    line = ProgressLine(sys.stdout)
    report_path = worker_report_path(settings.out_dir, frames) if args.chunk_report else None
    report = bake(bpy.context, settings, log=line.log, progress=line.progress, report_path=report_path)
    line.close()
    baked = [f for f in report.frames if not f.get("reused")]
    seconds = [f["seconds"] for f in baked]
    print(one_line(f"caustic_volumes: baked on the {report.backend.upper()}{f' ({report.gpu})' if report.gpu else ''}: "
                   f"{len(baked)} frame(s) of {len(report.receivers)} receiver(s) "
                   f"({', '.join(report.receivers)}) lit by {report.light} through {report.water}"
                   f"{f', {len(report.reused)} frame(s) already complete' if report.reused else ''}; "
                   f"{sum(seconds) / max(len(seconds), 1):.2f} s per frame; output in {settings.out_dir}"))
    if report.failed:
        print(one_line(f"caustic_volumes: error: {len(report.failed)} frame(s) failed: "
                       + "; ".join(f"frame {f['frame']}: {f['error']}" for f in report.failed[:5])
                       + (" …" if len(report.failed) > 5 else "") + " (see bake.json)"), file=sys.stderr)
        return EXIT_FAILED_FRAMES
    return 0


class ProgressLine:
    """Progress on the terminal: one line rewritten in place on a TTY, a line per frame otherwise
    (frame, beams, seconds per frame, ETA)."""

    def __init__(self, stream):
        self.stream = stream
        self.tty = stream.isatty()
        self.started = time.perf_counter()
        self._open = False

    def log(self, text):
        self.close()
        print(f"caustic_volumes: {one_line(text)}", file=self.stream, flush=True)

    def progress(self, done, total, record):
        elapsed = time.perf_counter() - self.started
        eta = elapsed / max(done, 1) * (total - done)
        state = ("reused" if record.get("reused")
                 else f"{record.get('beams', 0)} beams, {record.get('seconds', 0):.2f} s")
        text = one_line(f"caustic_volumes: frame {record.get('frame', '?')} ({done}/{total}): {state}, "
                        f"ETA {int(eta // 60)}:{int(eta % 60):02d}")
        if self.tty:
            self.stream.write("\r" + text.ljust(100))
            self._open = done < total
            if not self._open:
                self.stream.write("\n")
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def close(self):
        if self._open:
            self.stream.write("\n")
            self._open = False


def _render(args):
    from .render_view import render
    from .settings import RenderSettings, check_render

    _open_blend(args.scene)
    out = os.path.abspath(args.out)
    settings = RenderSettings(camera=args.camera, frame=args.frame, out=out, width=args.width, height=args.height,
                              render_pass=args.render_pass, ambient=args.ambient, culling=args.culling,
                              **scene_options(args))
    check_render(settings)
    folder = os.path.dirname(out)
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as error:
        raise CausticInputError(f"output folder '{folder}' is not writable: {error.strerror or error}") from None
    render(bpy.context, settings, log=lambda line: print(f"caustic_volumes: {one_line(line)}", flush=True))
    print(one_line(f"caustic_volumes: wrote {out}"))
    return 0


def _report(args):
    from .report import ReportSettings, report

    _open_blend(args.scene)
    settings = ReportSettings(out_dir=os.path.abspath(args.out), frame=args.frame, budget=args.budget,
                              resolution=args.resolution, noise=args.noise, backend=args.backend, cycles=args.cycles,
                              reference_surface=args.reference_surface,
                              **scene_options(args))
    result = report(bpy.context, settings, log=lambda line: print(f"caustic_volumes: {line}", flush=True))
    print(f"caustic_volumes: report of frame {result.frame} in {result.seconds:.0f} s "
          f"({len(result.points)} points); output in {settings.out_dir}")
    return 0


def _link(args):
    from .materials import link_bakes, unlink_bakes

    _open_blend(args.scene)
    if args.command == "link":
        report = link_bakes(bpy.context.scene, args.bake, through_water=args.through_water)
        for warning in report.warnings:
            print(f"caustic_volumes: warning: {warning}")
        names = [m for ms in report.materials.values() for m in ms]
        factor = f"1/(π·η²), η = {report.ior:g}: seen through the water" if report.through_water else "1/π"
        done = (f"linked frames {report.frames[0]}-{report.frames[1]} of {report.bake_dir} into {len(names)} "
                f"material(s) ({', '.join(names)}), emission strength {report.strength:.6g} = {factor}")
    else:
        done = f"removed the bakes from {len(unlink_bakes(bpy.context.scene))} material(s)"
    out = os.path.abspath(args.save_as or args.scene)
    try:
        bpy.ops.wm.save_as_mainfile(filepath=out)
    except RuntimeError as error:
        raise CausticInputError(f"cannot save '{out}': {error}") from None
    print(f"caustic_volumes: {done}; saved {out}")
    return 0


def _open_blend(path):
    if not os.path.isfile(path):
        raise CausticInputError(f"scene file '{path}' does not exist")
    try:
        bpy.ops.wm.open_mainfile(filepath=os.path.abspath(path), load_ui=False)
    except RuntimeError as error:
        raise CausticInputError(f"cannot open scene file '{path}': {error}") from None


def register():
    global _handle
    _handle = bpy.utils.register_cli_command(CLI_ID, main)


def unregister():
    global _handle
    if _handle is not None:
        bpy.utils.unregister_cli_command(_handle)
        _handle = None

"""``blender --command caustic_volumes …``: argument parsing and exit codes only.

Exit codes: 0 success, 1 bad input (a message names the object and the problem; with
``--stop-on-error`` also a failed frame), 2 bad command-line usage, 3 some frames failed
(the others are baked; bake.json lists the failures), 130 interrupted (Ctrl-C).
"""

import argparse
import contextlib
import gc
import os
import sys
import time

import bpy
import numpy as np

from ..core.errors import CausticInputError
from .bake import BakeInterrupted
from .workers import EXIT_FAILED_FRAMES, EXIT_INTERRUPTED

CLI_ID = "caustic_volumes"
_handle = None


class UsageError(Exception):
    """A command-line mistake; argparse would otherwise call sys.exit."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise UsageError(f"{self.prog}: {message}")


def build_parser():
    """The command line: ``bake``, ``render`` and ``report`` take the rows of
    ``settings_schema.FIELDS`` (with the scene file first); ``link`` and ``unlink`` their own."""
    from ..blender.settings_schema import add_arguments

    parser = _Parser(prog=f"blender --command {CLI_ID}",
                     description="Bake refractive water caustics (see the README).")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    helps = {"bake": "bake caustic irradiance textures in UV space",
             "render": "render the caustics seen from a camera (GPU)",
             "report": "error against run time: the extension's settings and Cycles against photons"}
    for name, text in helps.items():
        sub = commands.add_parser(name, help=text)
        sub.add_argument("blend", metavar="SCENE.blend", help="the .blend file to open")
        add_arguments(sub, name)
    link = commands.add_parser("link", help="add a bake to its receivers' materials (see addon/blender/materials.py)")
    link.add_argument("blend", metavar="SCENE.blend", help="the .blend file to open (and save)")
    link.add_argument("--scene", metavar="NAME", help="the scene of the file (default: the file's active scene)")
    link.add_argument("--bake", required=True, metavar="DIR", help="the bake's output folder")
    link.add_argument("--through-water", action=argparse.BooleanOptionalAction, default=None,
                      help="radiance × 1/η² for a camera looking through the water surface; default: when the "
                           "scene camera is above the water's lowest point (or there is no camera)")
    link.add_argument("--save-as", metavar="OUT.blend", help="save there instead of over SCENE.blend")
    unlink = commands.add_parser("unlink", help="remove what link added to the materials")
    unlink.add_argument("blend", metavar="SCENE.blend", help="the .blend file to open (and save)")
    unlink.add_argument("--scene", metavar="NAME", help="the scene of the file (default: the file's active scene)")
    unlink.add_argument("--save-as", metavar="OUT.blend", help="save there instead of over SCENE.blend")
    return parser


def one_line(text):
    """``text`` with control characters (newlines in object names) escaped, so every message
    the command prints stays one line."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))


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
        from .. import gpu_backend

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
    from ..blender.settings import BakeSettings
    from ..blender.settings_schema import values_from_args
    from .bake import bake
    from .workers import worker_report_path

    values = values_from_args(args, "bake")
    settings = BakeSettings(**{**values, "out_dir": os.path.abspath(values["out_dir"])})
    line = ProgressLine(sys.stdout)
    report_path = worker_report_path(settings.out_dir, settings.frames) if settings.chunk_report else None
    with _open_blend(args.blend, settings.scene):
        report = bake(bpy.context, settings, log=line.log, progress=line.progress, report_path=report_path)
    line.close()
    baked = [f for f in report.frames if not f.get("reused")]
    seconds = [f["seconds"] for f in baked]
    parts = [f"{len(report.receivers)} receiver(s) ({', '.join(report.receivers)})"] if report.receivers else []
    if report.projected:
        parts.append(f"{len(report.projected)} through the projector map ({', '.join(report.projected)})")
    print(one_line(f"caustic_volumes: baked on the {report.backend.upper()}{f' ({report.gpu})' if report.gpu else ''}: "
                   f"{len(baked)} frame(s) of {' and '.join(parts)} lit by {report.light} through {report.water}"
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
    from ..blender.settings_schema import values_from_args
    from .render import RenderSettings, render

    values = values_from_args(args, "render")
    settings = RenderSettings(**{**values, "out": os.path.abspath(values["out"])})
    with _open_blend(args.blend, settings.scene):
        render(bpy.context, settings, log=lambda line: print(f"caustic_volumes: {one_line(line)}", flush=True))
    print(one_line(f"caustic_volumes: wrote {settings.out}"))
    return 0


def _report(args):
    from ..blender.settings_schema import values_from_args
    from .report import ReportSettings, report

    values = values_from_args(args, "report")
    settings = ReportSettings(**{**values, "out_dir": os.path.abspath(values["out_dir"])})
    with _open_blend(args.blend, settings.scene):
        result = report(bpy.context, settings, log=lambda line: print(f"caustic_volumes: {line}", flush=True))
    print(f"caustic_volumes: report of frame {result.frame} in {result.seconds:.0f} s "
          f"({len(result.points)} points); output in {settings.out_dir}")
    return 0


def _link(args):
    from ..blender.materials import link_bakes, unlink_bakes

    with _open_blend(args.blend, args.scene):
        scene = bpy.context.scene
    if args.command == "link":
        report = link_bakes(scene, args.bake, through_water=args.through_water)
        for warning in report.warnings:
            print(f"caustic_volumes: warning: {warning}")
        names = [m for ms in report.materials.values() for m in ms]
        factor = f"1/(π·η²), η = {report.ior:g}: seen through the water" if report.through_water else "1/π"
        done = (f"linked frames {report.frames[0]}-{report.frames[1]} of {report.bake_dir} into {len(names)} "
                f"material(s) ({', '.join(names)}), emission strength {report.strength:.6g} = {factor}"
                + (f"; its volume as the object '{report.volume}'" if report.volume else ""))
    else:
        done = f"removed the bakes from {len(unlink_bakes(scene))} material(s)"
    out = os.path.abspath(args.save_as or args.blend)
    try:
        bpy.ops.wm.save_as_mainfile(filepath=out)
    except RuntimeError as error:
        raise CausticInputError(f"cannot save '{out}': {error}") from None
    print(f"caustic_volumes: {done}; saved {out}")
    return 0


def _open_blend(path, scene_name=None):
    """Open the .blend file at ``path`` and make its scene ``scene_name`` (None: the file's active
    one) the context's scene: returns a context manager inside which ``bpy.context.scene`` is it
    (the window's scene where there is a window, else an override). Raises ``CausticInputError``
    naming the file's scenes when it has no scene of that name."""
    if not os.path.isfile(path):
        raise CausticInputError(f"scene file '{path}' does not exist")
    try:
        bpy.ops.wm.open_mainfile(filepath=os.path.abspath(path), load_ui=False)
    except RuntimeError as error:
        raise CausticInputError(f"cannot open scene file '{path}': {error}") from None
    if scene_name is None:
        return contextlib.nullcontext()
    scene = bpy.data.scenes.get(scene_name)
    if scene is None:
        names = ", ".join(sorted(s.name for s in bpy.data.scenes))
        raise CausticInputError(f"no scene '{scene_name}' in '{path}'; its scenes: {names}")
    if bpy.context.window is not None:
        bpy.context.window.scene = scene
        return contextlib.nullcontext()
    return bpy.context.temp_override(scene=scene, view_layer=scene.view_layers[0])


def register():
    global _handle
    _handle = bpy.utils.register_cli_command(CLI_ID, main)


def unregister():
    global _handle
    if _handle is not None:
        bpy.utils.unregister_cli_command(_handle)
        _handle = None

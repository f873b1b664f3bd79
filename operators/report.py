"""CAUSTICS_OT_report: run the ``report`` command on this file in a background Blender, poll it with a
timer and show its table in the panel when it is done.

The file is saved as a copy to a temporary .blend first (the user's file and its unsaved changes are
left as they are), the command runs as ``blender --command caustic_volumes report COPY --out DIR
--budget S --resolution PX --frame F`` (``CAUSTIC_VOLUMES_BLENDER`` names the Blender to run, else
this one: ``bpy.app.binary_path``), its output goes to DIR/report.log, and the panel reads the
lines of DIR/report.json (``addon.commands.report.summary_lines``) from the window manager's
``caustic_volumes_report``.
"""

import json
import os
import subprocess
import tempfile
import time

import bpy

from .common import has_caustics_scene

POLL_SECONDS = 1.0


class CAUSTICS_PG_report_line(bpy.types.PropertyGroup):
    text: bpy.props.StringProperty()


class CAUSTICS_PG_report(bpy.types.PropertyGroup):
    """The background report's state (not saved with the file)."""

    running: bpy.props.BoolProperty(default=False)
    message: bpy.props.StringProperty()
    out_dir: bpy.props.StringProperty()
    lines: bpy.props.CollectionProperty(type=CAUSTICS_PG_report_line)


class ReportProcess:
    """The one background report of this Blender session (``process``, its copy of the file, where
    it writes, when it started)."""

    process = None
    copy = ""
    out_dir = ""
    started = 0.0
    log = None


def blender_binary():
    return os.environ.get("CAUSTIC_VOLUMES_BLENDER") or bpy.app.binary_path


def report_command(blend, out_dir, budget, resolution, frame):
    """The command line of a background report of ``blend``."""
    return [blender_binary(), "--command", "caustic_volumes", "report", blend, "--out", out_dir,
            "--budget", f"{budget:g}", "--resolution", str(int(resolution)), "--frame", str(int(frame))]


def poll_report(window_manager=None):
    """Check the background report; when it has ended, put its lines (or its error) into the window
    manager's ``caustic_volumes_report``. Returns the seconds until the next check, None when done
    (the ``bpy.app.timers`` contract)."""
    from ..addon.commands.report import summary_lines

    state = (window_manager or bpy.context.window_manager).caustic_volumes_report
    process = ReportProcess.process
    if process is None:
        state.running = False
        return None
    code = process.poll()
    if code is None:
        state.message = f"Report running: {time.perf_counter() - ReportProcess.started:.0f} s"
        _redraw()
        return POLL_SECONDS
    ReportProcess.process = None
    if ReportProcess.log is not None:
        ReportProcess.log.close()
        ReportProcess.log = None
    if ReportProcess.copy and os.path.exists(ReportProcess.copy):
        os.unlink(ReportProcess.copy)
    state.running = False
    state.lines.clear()
    path = os.path.join(ReportProcess.out_dir, "report.json")
    if code == 0 and os.path.exists(path):
        with open(path, encoding="utf-8") as handle:
            data = json.load(handle)
        for line in summary_lines(data):
            state.lines.add().text = line
        state.message = f"Report done in {data.get('seconds', 0):.0f} s: {ReportProcess.out_dir}"
    else:
        state.message = f"Report failed (exit {code}): see {os.path.join(ReportProcess.out_dir, 'report.log')}"
    _redraw()
    return None


def _redraw():
    for window in getattr(bpy.context.window_manager, "windows", ()):
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


class CAUSTICS_OT_report(bpy.types.Operator):
    """Measure error against run time for this frame: the extension's settings and Cycles against a
    converged photon reference, in a background Blender (report.md, report.csv, error_vs_time.png)"""

    bl_idname = "caustics.report"
    bl_label = "Report Error vs Time"
    bl_options = frozenset({"REGISTER"})

    budget: bpy.props.FloatProperty(name="Budget", description="Seconds for the whole report", default=300.0,
                                    min=10.0, subtype="TIME_ABSOLUTE")
    resolution: bpy.props.IntProperty(name="Resolution", description="Texels a side per receiver", default=128,
                                      min=8, max=2048)

    @classmethod
    def poll(cls, context):
        if not has_caustics_scene(cls, context):
            return False
        if ReportProcess.process is not None:
            cls.poll_message_set("A report is running")
            return False
        return True

    def execute(self, context):
        props = context.scene.caustic_volumes
        if props.output_dir.startswith("//") and not bpy.data.filepath:
            self.report({"ERROR"}, "Save the .blend file first, or choose an absolute output folder")
            return {"CANCELLED"}
        out_dir = os.path.join(bpy.path.abspath(props.output_dir), "report")
        try:
            os.makedirs(out_dir, exist_ok=True)
            handle, copy = tempfile.mkstemp(prefix="caustic_report_", suffix=".blend")
            os.close(handle)
            bpy.ops.wm.save_as_mainfile(filepath=copy, copy=True, check_existing=False)
            log = open(os.path.join(out_dir, "report.log"), "w", encoding="utf-8")
            command = report_command(copy, out_dir, self.budget, self.resolution, context.scene.frame_current)
            process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        except (OSError, RuntimeError) as error:
            self.report({"ERROR"}, f"Could not start the report: {error}")
            return {"CANCELLED"}
        ReportProcess.process, ReportProcess.copy, ReportProcess.out_dir = process, copy, out_dir
        ReportProcess.started, ReportProcess.log = time.perf_counter(), log
        state = context.window_manager.caustic_volumes_report
        state.running, state.message, state.out_dir = True, "Report started", out_dir
        state.lines.clear()
        if not bpy.app.timers.is_registered(poll_report):
            bpy.app.timers.register(poll_report, first_interval=POLL_SECONDS)
        self.report({"INFO"}, f"Report running in the background (about {self.budget:.0f} s) into {out_dir}")
        return {"FINISHED"}


_classes = (CAUSTICS_PG_report_line, CAUSTICS_PG_report, CAUSTICS_OT_report)
_register, _unregister = bpy.utils.register_classes_factory(_classes)


def register():
    _register()
    bpy.types.WindowManager.caustic_volumes_report = bpy.props.PointerProperty(type=CAUSTICS_PG_report)


def unregister():
    if bpy.app.timers.is_registered(poll_report):
        bpy.app.timers.unregister(poll_report)
    if ReportProcess.process is not None and ReportProcess.process.poll() is None:
        ReportProcess.process.terminate()
    ReportProcess.process = None
    del bpy.types.WindowManager.caustic_volumes_report
    _unregister()

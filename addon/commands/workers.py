"""``bake --workers N``: the frames split over N Blender processes on this machine.

Each worker is ``blender -b --command caustic_volumes bake FILE --frames <its frames> …
--chunk-report``: the same bake of its own contiguous share of the frames, writing the images and
per-frame records into the same ``--out`` and its report under ``.caustic_volumes/workers/``.
The parent watches the records for progress, relays the workers' lines, and merges their
reports into the one ``bake.json``. Every frame is computed exactly as a serial run would,
so the files are byte-identical to it.
"""

import json
import os
import subprocess
import sys
import threading
import time

import numpy as np

from ..blender.settings_schema import to_argv
from ..core.errors import CausticInputError
from ..core.frame_spec import frame_spec
from ..core.threads import THREADS_VARIABLE, worker_threads
from . import bake_records
from .bake_report import BakeInterrupted, write_report

WORKER_DIR = os.path.join(".caustic_volumes", "workers")
EXIT_FAILED_FRAMES, EXIT_INTERRUPTED = 3, 130


def blender_executable():
    """The Blender to start workers with: this one (``bpy.app.binary_path``), else the launcher
    this process was started from (``sys.argv[0]``, the bpy module's command line)."""
    import bpy

    for candidate in (bpy.app.binary_path, os.environ.get("CAUSTIC_VOLUMES_BLENDER"), sys.argv[0] if sys.argv else ""):
        if candidate and os.path.isfile(candidate) and os.access(candidate, os.X_OK):
            return candidate
    raise CausticInputError("cannot find the Blender executable to start workers with; "
                            "set CAUSTIC_VOLUMES_BLENDER or run without --workers")


def worker_report_path(out_dir, frames):
    return os.path.join(out_dir, WORKER_DIR, f"{frame_spec(frames).replace(',', '_')}.json")


def split_frames(frames, workers):
    """Contiguous shares of ``frames`` for ``workers`` processes (no empty share)."""
    return [tuple(int(f) for f in part) for part in np.array_split(np.asarray(frames), workers) if len(part)]


def worker_arguments(settings, blend, frames):
    """The bake command line of one worker baking ``frames`` of ``blend``: ``settings`` as flags
    (``settings_schema.to_argv``), so parsing them gives the same settings back."""
    return ["-b", "--command", "caustic_volumes", "bake", blend, "--frames", frame_spec(frames),
            *to_argv(settings, skip=("frames",)), "--chunk-report"]


def bake_in_workers(job, progress=None):
    """Bake the frames of a started ``bake.BakeJob`` (its settings and scene checked, its report
    begun) in ``settings.workers`` processes instead of this one; returns the merged ``BakeReport``.

    The .blend file on disk is what the workers open (save first in the UI). Raises
    ``CausticInputError`` for bad input (any a worker finds), ``BakeInterrupted`` when interrupted.
    """
    from ..blender.scene import blend_filepath

    settings, log = job.settings, job.log
    job.stop_without_baking()
    blend = blend_filepath()
    if not blend:
        raise CausticInputError("bake with workers needs a saved .blend file: the workers open it")
    shares = split_frames(settings.frames, min(settings.workers, len(settings.frames)))
    exe = blender_executable()
    started = time.time()
    for share in shares:  # a report left by an earlier run must not be merged into this one
        try:
            os.unlink(worker_report_path(settings.out_dir, share))
        except OSError:
            pass
    processes = []
    environment = dict(os.environ, **{THREADS_VARIABLE: str(worker_threads(len(shares)))})
    for k, share in enumerate(shares):
        process = subprocess.Popen([exe, *worker_arguments(settings, blend, share)], stdout=subprocess.PIPE,
                                   stderr=subprocess.STDOUT, text=True, bufsize=1, env=environment)
        threading.Thread(target=_relay, args=(process, f"worker {k + 1}", log), daemon=True).start()
        processes.append(process)
    interrupted = False
    try:
        _watch(processes, settings, progress, started)
    except KeyboardInterrupt:
        interrupted = True
        for process in processes:
            process.terminate()
        for process in processes:
            process.wait()
    codes = [p.wait() for p in processes]
    report = _merge(job.report, settings, shares, started)

    if interrupted or EXIT_INTERRUPTED in codes or -2 in codes:
        report.status = "interrupted"
        write_report(os.path.join(settings.out_dir, "bake.json"), report)
        raise BakeInterrupted(report)
    if not report.frames and any(code not in (0, EXIT_FAILED_FRAMES) for code in codes):
        first = report.failed[0] if report.failed else None
        raise CausticInputError(f"frame {first['frame']}: {first['error']}" if first else
                                f"the workers failed (exit codes {codes}); see their lines above")
    report.status = "failed" if report.failed else "complete"
    write_report(os.path.join(settings.out_dir, "bake.json"), report)
    return report


def _relay(process, name, log):
    for line in process.stdout:
        line = line.rstrip()
        if line and "EGL" not in line:
            log(f"{name}: {line.removeprefix('caustic_volumes: ')}")


def _watch(processes, settings, progress, started, interval=0.25):
    """Wait for the workers, calling ``progress`` as their frame records appear."""
    reported = 0
    total = len(settings.frames)
    while True:
        running = any(p.poll() is None for p in processes)
        if progress is not None:
            done = [f for f in settings.frames if _fresh(settings.out_dir, f, started)]
            for count in range(reported + 1, len(done) + 1):
                progress(count, total, bake_records.read_record(settings.out_dir, done[count - 1]) or {})
            reported = max(reported, len(done))
        if not running:
            return
        time.sleep(interval)


def _fresh(out_dir, frame, since):
    try:
        return os.path.getmtime(bake_records.record_path(out_dir, frame)) >= since - 1.0
    except OSError:
        return False


def _merge(report, settings, shares, started):
    """The parent's report with the workers' frames, failures, reuses and warnings, in frame order
    (frames of a worker killed before its report was written: from their records of this run)."""
    frames, failed = {}, {}
    for share in shares:
        try:
            with open(worker_report_path(settings.out_dir, share), encoding="utf-8") as handle:
                part = json.load(handle)
        except (OSError, ValueError):
            part = {}
        for record in part.get("frames", []):
            frames[record["frame"]] = record
        for failure in part.get("failed", []):
            failed[failure["frame"]] = failure
        report.reused += part.get("reused", [])
        report.warnings += [w for w in part.get("warnings", []) if w not in report.warnings]
        if part.get("gpu"):
            report.gpu = part["gpu"]
    for frame in settings.frames:
        if frame not in frames and frame not in failed and _fresh(settings.out_dir, frame, started):
            record = bake_records.read_record(settings.out_dir, frame)
            if record is not None:
                frames[frame] = record
    report.frames = [frames[f] for f in settings.frames if f in frames]
    report.failed = [failed[f] for f in settings.frames if f in failed]
    report.reused = sorted(set(report.reused))
    return report

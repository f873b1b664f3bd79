"""Bake caustic irradiance into each receiver's UV space, one EXR per frame.

Output layout (the ``bake`` command's contract):
    DIR/<receiver>/<frame:04d>.exr   float32 linear RGB irradiance, W/m²
    DIR/<receiver>/<frame:04d>.png   8-bit preview (Reinhard-mapped, sRGB)
    DIR/bake.json                    scene, settings, per-frame records, warnings, failures, status
    DIR/.caustic_volumes/frames/     one record per finished frame (``bake_records``)
Each file is written to a temporary name and renamed, a frame's record is written after its
images, and bake.json is rewritten after every frame, so a failed, interrupted or killed run
never spoils the frames already written and a resumed run (``resume``) redoes only what is
missing or stale. Input that fails before any frame is done writes nothing.

``BakeJob`` bakes frame by frame (``start``, ``step``, ``finish`` or ``cancel``), so the
modal operator can run it between UI events; ``bake`` runs one to the end, or splits the
frames over worker processes (``settings.workers``).
"""

import os
import time
from dataclasses import asdict, replace

import numpy as np

from ..blender.scene import blend_filepath
from ..blender.settings import REPORT_FILE, BakeSettings, check_bake, receiver_folders
from ..blender.settings_schema import pixel_fields
from ..blender.vdb import VOLUME_FOLDER, require_openvdb, write_volume
from ..core.errors import CausticInputError
from ..core.io.image_io import (
    TEMP_PREFIX,
    encode_png,
    png16_counts,
    worker_pool,
    write_bytes_atomic,
    write_exr,
    write_png,
    write_png16,
)
from ..core.io.plain_json import plain
from ..core.planning.diagnosis import check_float32_range, fits_float32, unlit_receiver
from ..core.planning.fingerprint import fingerprint
from ..core.planning.plan import choose_mode
from ..core.receivers.projector import PROJECTOR
from ..core.water.volume_grid import bake_volume
from ..gpu_backend import choose_backend, gpu_status
from ..pipeline import UVImage, draw_uv, frame_restored, prepare, reaches, read_frame, setup
from . import bake_records
from .bake_report import VERSION, BakeInterrupted, BakeReport, write_report
from .test_hooks import pause_at

__all__ = ("BakeInterrupted", "BakeJob", "BakeReport", "BakeSettings", "bake", "bake_frame")

# Per-frame failures a bake records and (with keep_going) goes on after; anything else is a bug.
FRAME_ERRORS = (CausticInputError, OSError, FloatingPointError, RuntimeError, MemoryError)


class BakeJob:
    """One bake of ``settings.frames`` in ``context.scene``, run a frame at a time.

    log: called with each line worth telling (warnings, failures); progress: called as
    ``progress(done, total, record)`` after each frame (``record``: its bake.json entry).
    report_path: where the report goes (default ``DIR/bake.json``; a worker process writes
    its own, which the parent merges).
    """

    def __init__(self, context, settings, log=print, progress=None, report_path=None):
        self.context = context
        self.settings = settings
        self.log = log
        self.progress = progress
        self.report_path = report_path or os.path.join(settings.out_dir, REPORT_FILE)
        self.report = None
        self._todo = []
        self._done = 0
        self._state = None
        self._restore = None
        self._errors = []
        self._last = None  # the record of the frame before (a frame with equal inputs reuses its files)

    def start(self):
        """Check the settings and the scene; raises ``CausticInputError`` before any file is written."""
        settings = self.settings
        check_bake(settings)
        scene = self.context.scene
        if settings.volume:
            require_openvdb()  # before any file is written
        self.scene_setup = setup(scene, settings)
        roles = self.scene_setup.roles
        map_name = [PROJECTOR] if roles.projected else []  # the projector map's folder: checked for clashes too
        if settings.volume:  # and the volume's; its beams also those that reach no receiver (they light the water),
            # with the underwater shadows wherever an object shadows the water (not only a receiver)
            map_name.append(VOLUME_FOLDER)
            force = tuple(sorted(set(settings.force) | {"unreached", "underwater"}))
            self.scene_setup = replace(self.scene_setup, settings=replace(settings, force=force))
        self.folders = receiver_folders([o.name for o in roles.receivers] + map_name, settings.out_dir)
        report = BakeReport(scene=blend_filepath(), settings=asdict(settings), backend=settings.backend,
                            water=roles.water.name, light=roles.light.name,
                            receivers=[o.name for o in roles.receivers], warnings=list(roles.warnings),
                            uv_maps={o.name: o.data.uv_layers.active.name for o in roles.receivers
                                     if o.data.uv_layers.active is not None},
                            projected=[o.name for o in roles.projected])
        report.backend, note = choose_backend(settings.backend)
        if report.backend == "gpu":
            report.gpu = gpu_status()[1]
        if note and settings.backend == "gpu":
            report.warnings.append(note)
        elif note:
            report.notes.append(note)
        for warning in report.warnings:
            self.log(f"warning: {warning}")
        if settings.resume:
            removed = bake_records.remove_stale_temporaries(settings.out_dir, self.folders.values())
            if removed:
                self.log(f"removed {removed} temporary file(s) left by an interrupted run")
        self.report = report
        self._todo = list(settings.frames)
        self._restore = frame_restored(scene)
        self._restore.__enter__()
        return self

    @property
    def total(self):
        return len(self.settings.frames)

    @property
    def done(self):
        """Frames finished so far (baked or reused)."""
        return self._done

    @property
    def next_frame(self):
        """The frame the next ``step`` bakes (None when none is left)."""
        return self._todo[0] if self._todo else None

    def step(self, context=None):
        """Bake (or reuse) the next frame; returns False when no frame is left.

        A frame that fails is recorded with the files it left, then the job goes on when
        ``settings.keep_going``, else the error is raised (``CausticInputError`` naming the frame).
        Ctrl-C (``KeyboardInterrupt``) records the frame as interrupted and raises ``BakeInterrupted``.
        """
        if context is not None:
            self.context = context
        if not self._todo:
            return False
        frame = self._todo.pop(0)
        started = time.perf_counter()
        written = []
        try:
            record = self._frame(frame, written)
            if not record.get("reused"):
                record["seconds"] = round(time.perf_counter() - started, 4)
                bake_records.write_record(self.settings.out_dir, record)
        except FRAME_ERRORS as error:
            self._failed(frame, str(error), written)
            self._errors.append(error)
            if not self.settings.keep_going:
                self._close("failed")
                if isinstance(error, CausticInputError):
                    raise CausticInputError(f"frame {frame}: {error}") from None
                raise
            self.log(f"error: frame {frame}: {error}")
            return bool(self._todo)
        except KeyboardInterrupt:
            self._interrupted(frame, written)
        try:
            self.report.frames.append(record)
            self._done += 1
            self._save()
            if self.progress is not None:
                self.progress(self._done, self.total, record)
            pause_at("after", frame)
        except KeyboardInterrupt:  # between frames: this one is whole (its record is written)
            self._interrupted(None, [])
        return bool(self._todo)

    def _interrupted(self, frame, written):
        """Record Ctrl-C (at ``frame``, with the files it left; None: between frames) and raise
        ``BakeInterrupted`` with the report, written so a resumed run can use it."""
        if frame is not None:
            self._failed(frame, "interrupted", written)
        self._close("interrupted")
        raise BakeInterrupted(self.report) from None

    def _frame(self, frame, written):
        settings, report = self.settings, self.report
        self.context.scene.frame_set(frame)
        reading = time.perf_counter()
        data = read_frame(self.context.evaluated_depsgraph_get(), self.scene_setup)
        read_seconds = time.perf_counter() - reading
        projection = data.projection
        key = frame_fingerprint(data, settings, report.backend, self.folders, self.scene_setup.medium)
        if settings.resume:
            old = bake_records.read_record(settings.out_dir, frame)
            if bake_records.reusable(settings.out_dir, old, key):
                report.reused.append(frame)
                report.warnings.extend(f"frame {frame}: {w}" for w in old.get("warnings", []))
                return {**old, "reused": True}
        previous = self._last
        if previous is not None and previous["fingerprint"] == key and "reuse" not in settings.force:
            record = self._repeat(previous, frame, written)
        else:
            state = prepare(None, self.scene_setup, frame, previous=self._state, data=data)
            self._state = state
            record = bake_frame(state, settings, report.backend, self.folders, written)
            record["stage_seconds"] = {"read": round(read_seconds, 4), **record["stage_seconds"]}
            record["warnings"] = list(state.warnings[len(self.scene_setup.roles.warnings):])
            if settings.volume:
                record["volume"] = bake_volume_file(state, settings, self.scene_setup.medium, self.folders, written)
        for warning in record["warnings"]:  # a repeated frame repeats its source's warnings too
            self.log(f"warning: frame {frame}: {warning}")
            report.warnings.append(f"frame {frame}: {warning}")
        if projection is not None:
            record["projector"] = {"receivers": [m.name for m in data.projected], "folder": PROJECTOR,
                                   "world_to_map": projection.world_rows(data.space).tolist(),
                                   "direction_world": (data.space.rotation.T @ projection.direction).tolist(),
                                   "depth": projection.depth + float(data.space.origin[2])}
        record["fingerprint"] = key
        record["files"] = bake_records.describe_files(settings.out_dir, written)
        self._last = record
        if settings.explain:
            for line in explain_lines(record):
                self.log(f"plan: frame {frame}: {line}")
        return record

    def _repeat(self, previous, frame, written):
        """The frame's inputs equal the previous frame's: its files are that frame's (hard links,
        else copies), no work is done; the record says so."""
        out = self.settings.out_dir
        for relative in previous["files"]:
            source = os.path.join(out, relative)
            folder, name = os.path.split(source)
            target = os.path.join(folder, name.replace(f"{previous['frame']:04d}", f"{frame:04d}", 1))
            link_or_copy(source, target)
            written.append(target)
        receivers = {name: {**entry, "exr": entry["exr"].replace(f"{previous['frame']:04d}.exr", f"{frame:04d}.exr")}
                     for name, entry in previous["receivers"].items()}
        plan = {"reuse": f"inputs equal frame {previous['frame']}'s: its files, linked"}
        volume = previous.get("volume")
        if volume is not None:
            volume = {**volume, "vdb": volume["vdb"].replace(f"{previous['frame']:04d}.vdb", f"{frame:04d}.vdb")}
        return {**{k: v for k, v in previous.items() if k not in ("files", "fingerprint", "seconds")},
                "frame": frame, "receivers": receivers, "repeats": previous.get("repeats", previous["frame"]),
                "timing": {}, "plan": plan, "warnings": list(previous.get("warnings", [])),
                **({"volume": volume} if volume is not None else {})}

    def _failed(self, frame, error, written):
        files = [os.path.relpath(p, self.settings.out_dir) for p in written]
        self.report.failed.append({"frame": frame, "error": error, "files": files})
        self._save()

    def _save(self, force=False):
        """Rewrite the report once any file was written (or when ``force``d: interrupted,
        finished), so every file on disk is accounted for."""
        if force or self.report.frames or any(f["files"] for f in self.report.failed):
            write_report(self.report_path, self.report)

    def _close(self, status, save=True):
        self.report.status = status
        if save:
            self._save(force=True)
        if self._restore is not None:
            self._restore.__exit__(None, None, None)
            self._restore = None

    def finish(self):
        """Bake what is left; returns the ``BakeReport`` (status complete, or failed when some
        frames failed). When every frame failed nothing was baked: the first error is raised
        (``CausticInputError`` naming the frame for bad input) and no report is written."""
        try:
            while self.step():
                pass
        except KeyboardInterrupt:  # outside a frame's own handling (between two steps)
            if self._restore is None:
                raise
            self._interrupted(None, [])
        if self._errors and not self.report.frames:
            self._close("failed", save=False)
            self._save()  # only when a failed frame left files
            error, failure = self._errors[0], self.report.failed[0]
            if isinstance(error, CausticInputError):
                raise CausticInputError(f"frame {failure['frame']}: {error}") from None
            raise error
        self._close("failed" if self.report.failed else "complete")
        return self.report

    def stop_without_baking(self):
        """After ``start``: give the scene its frame back without baking (the report is kept)."""
        self._todo = []
        self._close("running", save=False)

    def cancel(self):
        """Stop after the frames done so far; bake.json says ``cancelled``."""
        self._todo = []
        self._close("cancelled")
        return self.report

    def close(self):
        """End the job where it is (after the last ``step``, or early): bake.json gets its final
        status (``complete``, ``failed`` when frames failed, ``stopped`` when frames were left)
        and the scene its frame back. Safe to call twice."""
        if self._restore is None:
            return self.report
        self._close("failed" if self.report.failed else "stopped" if self._todo else "complete")
        return self.report


def bake(context, settings, log=print, progress=None, report_path=None):
    """Bake ``settings.frames`` of ``context.scene``; returns the ``BakeReport``.

    With ``settings.workers`` > 1 the frames are split over that many Blender processes
    (``workers.bake_in_workers``). Raises ``CausticInputError`` for bad input found before
    any frame, ``BakeInterrupted`` on Ctrl-C. The scene's current frame is restored afterwards.
    """
    job = BakeJob(context, settings, log, progress, report_path).start()
    if settings.workers > 1:
        from .workers import bake_in_workers

        return bake_in_workers(job, progress)
    return job.finish()


def explain_lines(record):
    """The plan of a frame's record as lines: each stage, what it did or why it was left out."""
    lines = [f"{stage}: {what}" for stage, what in record.get("plan", {}).items()]
    lines += [f"{stage}: {what}" for stage, what in record.get("passes", {}).items()]
    seconds = {**record.get("stage_seconds", {}), **record.get("timing", {})}
    if seconds:
        lines.append("seconds: " + ", ".join(f"{k} {v:.3f}" for k, v in seconds.items()))
    for name, entry in record.get("receivers", {}).items():
        stats = entry.get("integration")
        if stats:
            mib = 2 ** 20
            lines.append(f"integration: {name}: {stats['pairs']} beam-triangle pairs in {stats['bands']} band(s), "
                         f"at most {stats['peak_pairs']} at once (budget {stats['pair_budget']} pairs, "
                         f"{stats['memory_budget_bytes'] / mib:.0f} MiB; peak {stats['peak_bytes'] / mib:.0f} MiB)")
    return lines


def link_or_copy(source, target):
    """``target`` the same file as ``source``: a hard link where the file system allows, else an
    atomic copy; an existing ``target`` is replaced."""
    temporary = os.path.join(os.path.dirname(target), f"{TEMP_PREFIX}{os.path.basename(target)}")
    try:
        os.link(source, temporary)
    except OSError:
        import shutil

        shutil.copyfile(source, temporary)
    os.replace(temporary, target)


def frame_fingerprint(data, settings, backend, folders, medium=None):
    """Fingerprint of everything a frame's images depend on: the evaluated scene data, the
    settings that change pixels, the water's medium (when not clear), the backend that ran, the
    output names and this version."""
    pixels = {k: getattr(settings, k) for k in pixel_fields("bake")}
    if medium is not None and not medium.clear:
        pixels["medium"] = (medium.absorption, medium.scattering, medium.anisotropy)
    if getattr(settings, "volume", False):  # only then: bakes without it keep today's fingerprints
        pixels["volume"] = float(settings.volume_voxel)
    return fingerprint(data.water, data.receivers, data.light, data.ior, data.space, pixels, backend,
                       folders, VERSION)


def bake_volume_file(state, settings, medium, folders, written):
    """``bake --volume``: the frame's fluence grid (``core.water.volume_grid``) written as
    ``VOLUME_FOLDER/FFFF.vdb`` (``blender.vdb``); returns its bake.json entry (with its seconds)."""
    started = time.perf_counter()
    grid = bake_volume(state, settings.volume_voxel, medium)
    path = os.path.join(settings.out_dir, folders.get(VOLUME_FOLDER, VOLUME_FOLDER), f"{state.frame:04d}.vdb")
    entry = write_volume(path, grid, medium)
    written.append(path)
    entry["seconds"] = round(time.perf_counter() - started, 4)
    return entry


def bake_frame(state, settings, backend="cpu", folders=None, written=None):
    """Bake every receiver of one ``FrameState`` (``backend`` cpu or gpu) and write its images.

    folders: {receiver name: output folder} (default: from the names); written: a list each
    file's path is appended to as soon as it is whole (so a failure can say what it left).
    Returns the frame's record for bake.json, with ``timing``: seconds spent rasterising the
    receivers' UV layouts, evaluating irradiance and writing files. A receiver whose bake is all
    zero adds a warning naming it (and why) to ``state.warnings``; irradiance beyond float32 raises
    ``CausticInputError`` naming the light, before that receiver's files are written.
    """
    timing = dict.fromkeys(("raster", "irradiance", "write"), 0.0)
    written = [] if written is None else written
    frame = state.frame
    folders = folders or receiver_folders([r.name for r in state.receivers])
    reference = flat_reference_irradiance(state.beams)
    outputs = {}
    force = frozenset(settings.force)
    mode, why = choose_mode(settings.mode, state.beams, state.receivers, settings.integration, force)
    plan = {"mode": f"{mode}: {why}"}
    unlit = []
    for index, receiver in enumerate(state.receivers):
        size = settings.resolution
        if "unlit" not in force and not reaches(state, index):
            unlit.append(receiver.name)  # no beam reaches it: zeros, nothing evaluated
            baked = UVImage(np.zeros((size, size, 3)), 0, {"raster": 0.0, "irradiance": 0.0})
        else:
            baked = draw_uv(state, index, size, settings.samples, mode, backend, settings.integration)
        image = baked.image
        if not fits_float32(image):
            _refuse_overflow(state, index, settings, backend, image, mode)
        for part in ("raster", "irradiance"):
            timing[part] += baked.timing[part]
        clock = time.perf_counter()
        peak = float(image.max(initial=0.0))
        if peak <= 0.0:
            samples = None if receiver.name in unlit else baked.samples  # None: not rasterised
            state.warnings.append(unlit_receiver(state.scene, state.beams, receiver, samples, settings.resolution,
                                                 settings.integration, settings.reflections))
        folder = os.path.join(settings.out_dir, folders[receiver.name])
        os.makedirs(folder, exist_ok=True)
        path = os.path.join(folder, f"{frame:04d}.exr")
        pool = worker_pool()  # None: one thread, each file encoded and written here in turn
        preview = os.path.join(folder, f"{frame:04d}.png")
        encoded = None  # the preview's PNG bytes, encoded on the pool while the EXR is written
        if pool is not None and settings.previews and not settings.png16:
            encoded = PreviewPng(image, reference, pool)
        try:
            clipped = write_exr(path, image, half=settings.half, pool=pool)
        except BaseException:
            if encoded is not None:
                encoded.cancel()  # (a running one ends by itself: it only computes)
            raise
        written.append(path)
        pause_at("inside", frame)
        entry = {"exr": path, "samples": baked.samples, "max_irradiance": float(image.max(initial=0.0))}
        if baked.stats:
            entry["integration"] = plain(baked.stats)
        if clipped:
            entry["half_clipped"] = clipped
        if settings.png16:
            counts, entry["png16_scale"] = png16_counts(image)
            write_png16(os.path.join(folder, f"{frame:04d}.png"), counts)
            written.append(os.path.join(folder, f"{frame:04d}.png"))
        elif settings.previews:
            if encoded is None:
                write_png(preview, preview_rgb8(image, reference))
            else:  # the file is made here, after the EXR: the same order as with one thread
                write_bytes_atomic(preview, encoded.result())
            written.append(preview)
        del baked, image  # one receiver's image in memory at a time
        timing["write"] += time.perf_counter() - clock
        if receiver.name in unlit:
            entry["unlit"] = "no beam reaches it: written as zeros without evaluation"
        outputs[receiver.name] = entry
    return {"frame": frame, "beams": len(state.beams), "flux_w_rgb": [float(f) for f in state.beams.total_flux],
            "receivers": outputs, "timing": {k: round(v, 4) for k, v in timing.items()},
            "stage_seconds": {k: round(v, 4) for k, v in state.timing.items()},
            "passes": plain(state.passes), "mode": mode,
            "plan": {**plan, "unlit": (f"{', '.join(unlit)}: no beam reaches it, zeros" if unlit
                                       else "every receiver is reached" if "unlit" not in force else "forced")}}


def _refuse_overflow(state, index, settings, backend, image, mode):
    """Raise for an image float32 cannot hold: ``CausticInputError`` naming the light when the
    float64 CPU evaluation also exceeds float32 (the input's fault), else ``FloatingPointError``."""
    receiver = state.receivers[index]
    if backend != "cpu":  # float32 sums on the GPU: tell overflow from a fault with the CPU
        image = draw_uv(state, index, settings.resolution, settings.samples, mode, "cpu", settings.integration).image
    if fits_float32(image):
        raise FloatingPointError(f"{receiver.name}: non-finite irradiance at frame {state.frame} on the {backend}")
    scene = state.scene
    check_float32_range(image, getattr(scene, "light_name", ""), float(scene.light.strength),
                        f"on {receiver.name} at frame {state.frame}")


def flat_reference_irradiance(beams):
    """Mean horizontal flux density entering the water in the light's brightest channel,
    W/m² (flat water's floor value)."""
    if not len(beams):
        return 0.0
    return float(beams.power.sum() * np.max(beams.colour) / max(beams.surface_area().sum(), 1e-30))


def preview_rgb8(image, reference, band_rows=256):
    """Tone-map irradiance for a preview: x/(1+x) of E/reference (flat water → 0.5), sRGB.
    Works in bands of ``band_rows`` rows so its float temporaries stay small."""
    out = np.zeros(image.shape, dtype=np.uint8)
    if not reference > 0.0:
        return out
    for first in range(0, len(image), band_rows):
        x = image[first:first + band_rows] / reference
        linear = x / (1.0 + x)
        srgb = np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * np.power(linear, 1 / 2.4) - 0.055)
        out[first:first + band_rows] = np.clip(np.round(srgb * 255.0), 0, 255)
    return out


PREVIEW_BAND = 64  # rows of the preview tone-mapped per task on the pool


class _PooledRows:
    """(H, W, 3) uint8 rows of ``preview_rgb8``, tone-mapped in ``PREVIEW_BAND``-row bands on a
    pool; a row slice waits for the bands it covers (``encode_png`` takes it as an image)."""

    def __init__(self, image, reference, pool):
        self.shape = image.shape
        self.bands = [pool.submit(preview_rgb8, image[first:first + PREVIEW_BAND], reference)
                      for first in range(0, len(image), PREVIEW_BAND)]

    def __getitem__(self, rows):
        start, stop, _ = rows.indices(self.shape[0])
        first, last = start // PREVIEW_BAND, (stop - 1) // PREVIEW_BAND
        parts = np.concatenate([self.bands[b].result() for b in range(first, last + 1)])
        return parts[start - first * PREVIEW_BAND:stop - first * PREVIEW_BAND]

    def cancel(self):
        for band in self.bands:
            band.cancel()


class PreviewPng:
    """The preview PNG's bytes (``encode_png(preview_rgb8(image, reference))``, the same bytes)
    made on ``pool``: ``.result()`` gives them (or raises the encoding's error), ``.cancel()``
    drops what has not started. The bands are tone-mapped on the pool, then compressed in order
    by one task submitted after them (so it waits only on tasks already taken: no deadlock)."""

    def __init__(self, image, reference, pool):
        self.rows = _PooledRows(image, reference, pool)
        self.future = pool.submit(encode_png, self.rows)

    def result(self):
        return self.future.result()

    def cancel(self):
        self.future.cancel()
        self.rows.cancel()

"""Production baking (issue #15): frame lists and steps, resumable and parallel bakes.

Every test bakes the animated demo pool (Ocean waves driven by the frame, so every frame
differs) through the command line, and compares files byte for byte against an
uninterrupted serial bake of the same frames.
"""

import filecmp
import json
import os
import signal
import subprocess
import time

import pytest

from conftest import BLENDER, REPO_ROOT, run_blender

pytestmark = pytest.mark.blender

OPTIONS = ("--backend", "cpu", "--resolution", "24", "--normals", "mesh")


@pytest.fixture(scope="module")
def pool(pool_blend):
    return pool_blend


def bake(scene, out, frames, *extra):
    return run_blender("--command", "caustic_volumes", "bake", scene, "--frames", frames, "--out", out,
                       *OPTIONS, *extra, timeout=600)


def images(out):
    """Relative paths of every image a bake left (EXR and PNG), sorted."""
    return sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.suffix in (".exr", ".png"))


def assert_same_images(a, b):
    names = images(a)
    assert names == images(b) and names
    _, mismatch, errors = filecmp.cmpfiles(a, b, names, shallow=False)
    assert mismatch == [] and errors == []


@pytest.fixture(scope="module")
def serial(pool, tmp_path_factory):
    """Frames 1–6 baked in one uninterrupted serial run: the reference for every other test."""
    out = tmp_path_factory.mktemp("serial")
    result = bake(pool, out, "1-6")
    assert result.returncode == 0, result.stdout + result.stderr
    return out


def test_frame_lists_and_steps(pool, tmp_path):
    """--frames 1,4-6 --step 2 bakes frames 1, 4 and 6 (every 2nd of each range), in order."""
    result = bake(pool, tmp_path, "1,4-6", "--step", "2", "--no-previews")
    assert result.returncode == 0, result.stderr
    report = json.loads((tmp_path / "bake.json").read_text())
    assert [f["frame"] for f in report["frames"]] == [1, 4, 6] and report["settings"]["frames"] == [1, 4, 6]
    assert sorted(p.name for p in (tmp_path / "PoolFloor").iterdir()) == ["0001.exr", "0004.exr", "0006.exr"]
    lines = [line for line in result.stdout.splitlines() if "ETA" in line]  # not a TTY: a line per frame
    assert len(lines) == 3 and "frame 6 (3/3)" in lines[-1]


def test_resume_skips_complete_frames_and_redoes_damaged_or_stale_ones(pool, serial, tmp_path):
    """A resumed run reuses frames whose files are intact and were made from the same inputs; a
    truncated EXR, a deleted PNG and a changed setting are baked again, giving the serial files."""
    out = tmp_path / "out"
    first = bake(pool, out, "1-6")
    assert first.returncode == 0
    again = bake(pool, out, "1-6", "--resume")
    assert again.returncode == 0 and "6 frame(s) already complete" in again.stdout
    assert json.loads((out / "bake.json").read_text())["reused"] == [1, 2, 3, 4, 5, 6]
    exr = out / "PoolFloor" / "0003.exr"
    exr.write_bytes(exr.read_bytes()[:-100])  # truncated
    (out / "Sphere" / "0005.png").unlink()  # missing
    damaged = bake(pool, out, "1-6", "--resume")
    assert damaged.returncode == 0
    report = json.loads((out / "bake.json").read_text())
    assert report["reused"] == [1, 2, 4, 6] and report["status"] == "complete"
    assert_same_images(out, serial)
    changed = bake(pool, out, "1-2", "--resume", "--light-scale", "2")  # other inputs: nothing reused
    assert changed.returncode == 0 and json.loads((out / "bake.json").read_text())["reused"] == []


def test_a_changed_scene_invalidates_the_frames_it_affects(pool, tmp_path):
    """Moving the water by 1 cm after a bake: a resumed bake redoes every frame (the fingerprint is
    of the evaluated data, not of keyframes)."""
    out = tmp_path / "out"
    assert bake(pool, out, "1-2", "--no-previews").returncode == 0
    moved = tmp_path / "moved.blend"
    script = ("import bpy, sys; bpy.data.objects['Water'].location.z += 0.01; "
              "bpy.ops.wm.save_as_mainfile(filepath=sys.argv[-1])")
    edit = run_blender("-b", pool, "--python-expr", script, "--", moved)
    assert edit.returncode == 0, edit.stderr
    result = bake(moved, out, "1-2", "--no-previews", "--resume")
    assert result.returncode == 0 and json.loads((out / "bake.json").read_text())["reused"] == []


def _interruptible():
    """In the child before exec: Ctrl-C's default action, as a terminal's foreground job has it. A test
    runner started in the background by a non-interactive shell ignores SIGINT, and a child inherits
    that (Python then installs no KeyboardInterrupt handler), so the bake would never see the signal."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start_paused(pool, out, where, frame, tmp_path):
    """A bake of frames 1–6 that stops at a known point (``addon.commands.test_hooks``: ``where`` at
    ``frame``) and waits there; returns the process once it is waiting (its marker file exists)."""
    marker = tmp_path / "paused"
    env = {**os.environ, "CAUSTIC_VOLUMES_TEST_PAUSE": f"{where}:{frame}:{marker}"}
    process = subprocess.Popen([BLENDER, "--command", "caustic_volumes", "bake", str(pool), "--frames", "1-6",
                                "--out", str(out), *OPTIONS], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, env=env, cwd=str(REPO_ROOT), preexec_fn=_interruptible)
    while not marker.exists():  # the bake blocks at the pause, however busy the machine is
        if process.poll() is not None:
            raise AssertionError(f"the bake ended before its pause: {process.communicate()}")
        time.sleep(0.05)
    return process


def test_a_killed_bake_resumes_to_the_same_files(pool, serial, tmp_path):
    """SIGKILL inside frame 3 (its first image written, no record yet) leaves frames 1–2 whole, and
    the resumed bake removes what frame 3 left and gives the serial files byte for byte."""
    out = tmp_path / "out"
    process = _start_paused(pool, out, "inside", 3, tmp_path)
    process.kill()
    process.communicate()
    records = sorted(p.name for p in (out / ".caustic_volumes" / "frames").glob("*.json"))
    assert records == ["+0000001.json", "+0000002.json"]
    resumed = bake(pool, out, "1-6", "--resume")
    assert resumed.returncode == 0, resumed.stderr
    assert json.loads((out / "bake.json").read_text())["reused"] == [1, 2]
    assert not [p for p in out.rglob(".tmp-*")]
    assert_same_images(out, serial)


def test_ctrl_c_exits_130_with_a_report_a_resume_can_use(pool, serial, tmp_path):
    """SIGINT after frame 2: exit code 130, a one-line message (no traceback), bake.json says
    interrupted with frames 1–2 done; --resume finishes the rest to the serial files."""
    out = tmp_path / "out"
    process = _start_paused(pool, out, "after", 2, tmp_path)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    report = json.loads((out / "bake.json").read_text())
    assert report["status"] == "interrupted" and [f["frame"] for f in report["frames"]] == [1, 2]
    resumed = bake(pool, out, "1-6", "--resume")
    assert resumed.returncode == 0
    assert json.loads((out / "bake.json").read_text())["reused"] == [1, 2]
    assert_same_images(out, serial)


def test_ctrl_c_inside_a_frame_records_it_as_interrupted(pool, tmp_path):
    """SIGINT inside frame 2 (an image written, no record): exit 130, frame 2 listed as interrupted
    with the file it left, frame 1 kept."""
    out = tmp_path / "out"
    process = _start_paused(pool, out, "inside", 2, tmp_path)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 130 and "Traceback" not in stderr, stderr
    report = json.loads((out / "bake.json").read_text())
    assert [f["frame"] for f in report["frames"]] == [1]
    assert [(f["frame"], f["error"]) for f in report["failed"]] == [(2, "interrupted")]
    assert report["failed"][0]["files"], "the image frame 2 wrote is accounted for"


def test_two_workers_give_the_serial_files_and_one_report(pool, serial, tmp_path):
    """--workers 2: the frames split over two Blender processes; the images are byte-identical to
    the serial run's and one bake.json lists every frame in order."""
    result = bake(pool, tmp_path, "1-6", "--workers", "2")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "worker 1:" in result.stdout and "worker 2:" in result.stdout
    report = json.loads((tmp_path / "bake.json").read_text())
    assert [f["frame"] for f in report["frames"]] == [1, 2, 3, 4, 5, 6] and report["status"] == "complete"
    assert_same_images(tmp_path, serial)


def test_half_float_exr_and_16_bit_png(pool, tmp_path):
    """--half writes half-float EXRs that Blender reads back as the float bake rounded to half;
    --png16 writes 16-bit PNGs whose counts times the recorded scale give the irradiance."""
    import numpy as np
    from test_bake_cli import read_exr

    full, half = tmp_path / "full", tmp_path / "half"
    assert bake(pool, full, "1", "--no-previews").returncode == 0
    result = bake(pool, half, "1", "--half", "--png16")
    assert result.returncode == 0, result.stderr
    a = read_exr(full / "PoolFloor" / "0001.exr")
    b = read_exr(half / "PoolFloor" / "0001.exr")
    assert np.array_equal(b, a.astype(np.float16).astype(np.float64))
    report = json.loads((half / "bake.json").read_text())
    scale = report["frames"][0]["receivers"]["PoolFloor"]["png16_scale"]
    assert scale > 0 and (half / "PoolFloor" / "0001.png").is_file()
    assert report["settings"]["half"] and report["settings"]["png16"]

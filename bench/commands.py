"""Helpers of the benchmarks that time whole Blender commands (``farm``, ``planner``)."""

import filecmp
import os
import subprocess
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BLENDER = os.path.join(os.path.dirname(sys.executable), "blender")


def run(*args):
    """Run a command; (seconds it took, its stdout). A failure stops the benchmark with its message."""
    started = time.perf_counter()
    result = subprocess.run([*map(str, args)], capture_output=True, text=True, check=False)
    if result.returncode != 0:
        raise SystemExit(f"failed ({result.returncode}): {' '.join(map(str, args))}\n{result.stderr[-2000:]}")
    return time.perf_counter() - started, result.stdout


def images(out):
    """Paths (relative to ``out``) of every EXR and PNG a bake left, sorted."""
    return sorted(os.path.relpath(os.path.join(d, f), out) for d, _, files in os.walk(out) for f in files
                  if f.endswith((".exr", ".png")))


def build_pool(work, grid):
    """The demo pool (examples/pool_scene.py) at ``grid``² water saved as ``work``/pool.blend; its path."""
    scene = os.path.join(work, "pool.blend")
    run(BLENDER, "-b", "--python", os.path.join(REPO, "examples", "pool_scene.py"), "--", "--out", scene,
        "--grid", grid)
    return scene


def compare_images(out, other):
    """(same, differing): whether ``other`` holds exactly the images of ``out``, byte for byte, and
    the names of those whose bytes differ (None when the two hold different names or one is unreadable)."""
    names = images(out)
    _, mismatch, errors = filecmp.cmpfiles(out, other, names, shallow=False)
    if names != images(other) or errors:
        return False, None
    return not mismatch, mismatch

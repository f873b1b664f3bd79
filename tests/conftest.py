"""Shared test helpers: which Blender to run, ``run_blender()``, and the ``gpu``/``blender`` markers.

``BLENDER`` is ``$BLENDER`` when set (a real Blender), else the launcher that ``./dev setup``
wrote next to the running venv's Python (``<venv>/bin/blender``, Blender's command line on the
``bpy`` module with this extension enabled from the source tree).
"""

import functools
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
# The numpy-only core is importable as ``addon.core`` without Blender.
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))
VENV_LAUNCHER = Path(sys.executable).parent / "blender"
BLENDER = os.environ.get("BLENDER") or str(VENV_LAUNCHER)
USES_REAL_BLENDER = bool(os.environ.get("BLENDER"))

# Keep in-process ``bpy`` (and the launcher) out of the machine's Blender configuration.
# Must happen before anything imports ``bpy``.
_DEFAULT_USER_RESOURCES = str(Path(sys.prefix) / "blender_user")
_SET_USER_RESOURCES = "BLENDER_USER_RESOURCES" not in os.environ
if _SET_USER_RESOURCES:
    os.environ["BLENDER_USER_RESOURCES"] = _DEFAULT_USER_RESOURCES

HAS_BPY = importlib.util.find_spec("bpy") is not None


def run_blender(*args, env=None, timeout=600, cwd=None, check=False):
    """Run ``BLENDER *args`` and return the ``CompletedProcess`` (text, stdout/stderr captured).

    ``env`` entries are added to (not replacing) the current environment; a value of ``None``
    removes that variable.
    """
    child_env = dict(os.environ)
    if USES_REAL_BLENDER and _SET_USER_RESOURCES:
        # The venv's folder is for the bpy module; a real Blender keeps its own configuration.
        child_env.pop("BLENDER_USER_RESOURCES", None)
    for key, value in (env or {}).items():
        if value is None:
            child_env.pop(key, None)
        else:
            child_env[key] = str(value)
    return subprocess.run(
        [BLENDER, *map(str, args)],
        env=child_env,
        cwd=str(cwd or REPO_ROOT),
        capture_output=True,
        text=True,
        timeout=timeout,
        check=check,
    )


@functools.cache
def gpu_available():
    """True when Blender's ``gpu`` module works in background mode in this process (bpy 5.x)."""
    if not HAS_BPY:
        return False
    import bpy  # noqa: F401  (gpu needs bpy initialised)
    import gpu
    try:
        if hasattr(gpu, "init"):
            gpu.init()
        gpu.platform.backend_type_get()
    except (SystemError, RuntimeError):
        return False
    return True


def pytest_configure(config):
    config.addinivalue_line("markers", "gpu: needs Blender's gpu module in background mode (bpy 5.x)")
    config.addinivalue_line("markers", "blender: needs bpy (Blender as a Python module)")


# Test modules that load pyluxcore into the test process: they run last, because once its bundled
# libraries are loaded a later llvmpipe draw in the same process aborts (bpy 5.2.3, pyluxcore 2.11.2).
LOADS_PYLUXCORE = ("test_report_luxcore.py",)


def pytest_collection_modifyitems(config, items):
    items.sort(key=lambda item: item.path.name in LOADS_PYLUXCORE)  # stable: the rest keep their order
    needs_bpy = pytest.mark.skip(reason="bpy is not installed in this Python")
    no_gpu = pytest.mark.skip(reason="Blender's gpu module is unavailable in background mode here")
    for item in items:
        wants_gpu = item.get_closest_marker("gpu") is not None
        if not HAS_BPY and (wants_gpu or item.get_closest_marker("blender") is not None):
            item.add_marker(needs_bpy)
        elif wants_gpu and not gpu_available():
            item.add_marker(no_gpu)


def pytest_report_header(config):
    return "blender: {:s}{:s}".format(BLENDER, " (real Blender)" if USES_REAL_BLENDER else " (bpy launcher)")


_EXIT_STATUS = []  # the session's exit status, for pytest_unconfigure


def pytest_sessionfinish(session, exitstatus):
    """Free the GPU backend's cached objects while Blender's GPU context still exists."""
    _EXIT_STATUS.append(int(exitstatus))
    backend = sys.modules.get("addon.gpu_backend")
    if backend is not None:
        import gc

        backend.free()
        gc.collect()


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    """With bpy 4.x loaded in this process, end it here, after pytest's report: bpy 4.5's exit
    handlers deadlock (its file-closing thread waits on a condition variable that the exit handler
    destroys, so the process never ends once a test has read or written a file through Blender)."""
    bpy = sys.modules.get("bpy")
    if bpy is None or bpy.app.version >= (5, 0, 0) or not _EXIT_STATUS:
        return
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(_EXIT_STATUS[-1])


@pytest.fixture(scope="session")
def extension():
    """The source tree registered in this process as the extension ``caustic_volumes`` (its
    properties, operators, panel and CLI command), unregistered at the end of the session."""
    if not HAS_BPY:
        pytest.skip("bpy is not installed in this Python")
    spec = importlib.util.spec_from_file_location("caustic_volumes", REPO_ROOT / "__init__.py",
                                                  submodule_search_locations=[str(REPO_ROOT)])
    module = importlib.util.module_from_spec(spec)
    sys.modules["caustic_volumes"] = module
    spec.loader.exec_module(module)
    module.register()
    yield module
    module.unregister()
    sys.modules.pop("caustic_volumes", None)


@pytest.fixture(scope="session")
def pool_blend(tmp_path_factory):
    """The demo pool (examples/pool_scene.py) at 40² water saved as a .blend, built once per session
    (a read-only input: tests bake it into their own folders)."""
    scene = tmp_path_factory.mktemp("pool40") / "pool.blend"
    built = run_blender("-b", "--python", REPO_ROOT / "examples/pool_scene.py", "--", "--out", scene, "--grid", "40")
    assert built.returncode == 0, built.stderr
    return scene


def flat_board_scene():
    """In-process: flat water (a 10×10 grid, 4 m) at z = 0, a 2 m floor at z = −1 with UVs, a 0.4 m
    board above the water (no UVs: an occluder), a sun of 2 W/m² 30° from vertical. Returns the scene."""
    import math

    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=10, y_subdivisions=10, size=4.0)
    bpy.context.active_object.name = "Water"
    bpy.ops.mesh.primitive_plane_add(size=2.0, location=(0, 0, -1.0))
    bpy.context.active_object.name = "Floor"
    bpy.ops.mesh.primitive_cube_add(size=0.4, location=(0.5, 0.5, 1.0))
    board = bpy.context.active_object
    board.name = "Board"
    board.data.uv_layers.remove(board.data.uv_layers[0])
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.data.energy = 2.0
    sun.rotation_euler = (0.0, math.radians(30.0), 0.0)
    bpy.context.scene.collection.objects.link(sun)
    return bpy.context.scene

"""A command that succeeds ends with its own summary, not with Blender's ``Error: Not freed memory
blocks`` (what Blender prints at exit for every guarded allocation still alive: an image, a mesh
from ``to_mesh``, a GPU object the extension did not release).

Each test runs the user's command line (``blender --command caustic_volumes …``) on the demo pool
built by the same Blender (``pool_blend``), on both legs. Blender 4.5 opening a file saved by 5.x
leaks by itself (an empty 5.2 file: 4 blocks; the demo pool: 116), whatever the extension does:
that case is Blender's and is not tested here (see the README's known limits).
"""

import pytest

from conftest import run_blender

LEAK = "Not freed memory blocks"


def assert_clean(result, last_line_starts):
    output = result.stdout + result.stderr
    assert result.returncode == 0, output
    assert LEAK not in output, output[-3000:]
    lines = [line for line in result.stdout.splitlines() if line.strip()]
    assert lines and lines[-1].startswith(last_line_starts), output[-3000:]


@pytest.mark.blender
@pytest.mark.parametrize("backend", ["cpu", "gpu"])
def test_bake_frees_everything_it_allocates(pool_blend, tmp_path, backend):
    """``bake`` of frames 1-3 (the demo's range): exit 0, no unfreed blocks, last line the summary.
    With ``--backend gpu`` the GPU passes run where Blender draws (5.2), else the bake falls back to
    the CPU with a warning (4.5 in background mode)."""
    result = run_blender("-b", "--command", "caustic_volumes", "bake", pool_blend, "--frames", "1-3",
                         "--out", tmp_path / "bake", "--resolution", "32", "--backend", backend, timeout=600)
    assert_clean(result, "caustic_volumes: baked")


@pytest.mark.blender
def test_link_frees_the_images_it_loads(pool_blend, tmp_path):
    """``link`` loads each receiver's baked sequence with ``bpy.data.images.load`` and saves the
    linked file: nothing is left unfreed at exit either."""
    bake = run_blender("-b", "--command", "caustic_volumes", "bake", pool_blend, "--frames", "1-2",
                       "--out", tmp_path / "bake", "--resolution", "16", "--backend", "cpu")
    assert bake.returncode == 0, bake.stdout + bake.stderr
    linked = run_blender("-b", "--command", "caustic_volumes", "link", pool_blend, "--bake", tmp_path / "bake",
                         "--save-as", tmp_path / "linked.blend")
    output = linked.stdout + linked.stderr
    assert linked.returncode == 0, output
    assert LEAK not in output, output[-3000:]
    assert (tmp_path / "linked.blend").is_file()


@pytest.mark.blender
@pytest.mark.gpu
def test_render_frees_its_gpu_objects(pool_blend, tmp_path):
    """``render --pass shaded`` (the demo's picture): GPU textures, batches and off-screen buffers
    are all released before Blender exits."""
    out = tmp_path / "view.exr"
    result = run_blender("-b", "--command", "caustic_volumes", "render", pool_blend, "--camera", "Camera",
                         "--frame", "1", "--pass", "shaded", "--ambient", "0.5", "--width", "160",
                         "--height", "120", "--out", out)
    assert_clean(result, "caustic_volumes: wrote")
    assert out.is_file()

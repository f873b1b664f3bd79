"""``farm/dask_bake.py``: a frame range baked on a Dask ``LocalCluster`` of two workers, each chunk in
its own Blender process, gives the EXR files of one serial bake byte for byte, and one bake.json."""

import importlib.util
import sys

import pytest
from test_flamenco_job import assert_same_bake

from conftest import BLENDER, REPO_ROOT, run_blender

pytestmark = [
    pytest.mark.blender,
    pytest.mark.skipif(importlib.util.find_spec("distributed") is None,
                       reason="dask[distributed] is not installed (./dev setup installs it into .venv)"),
]


def load_dask_bake():
    spec = importlib.util.spec_from_file_location("dask_bake", REPO_ROOT / "farm" / "dask_bake.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["dask_bake"] = module  # as `import dask_bake` would: cloudpickle ships it by value
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def pool(pool_blend):
    return pool_blend


def test_chunks_cover_the_range_once():
    dask_bake = load_dask_bake()
    assert dask_bake.chunks(1, 4, 2) == [(1, 2), (3, 4)]
    assert dask_bake.chunks(-3, 7, 4) == [(-3, 0), (1, 4), (5, 7)]
    assert dask_bake.chunks(5, 5, 8) == [(5, 5)]


def test_two_local_workers_bake_what_one_bake_does(pool, tmp_path, monkeypatch):
    """4 frames in chunks of 2 on LocalCluster(2): byte-identical EXRs, the same frame records, nothing
    left beside them (no chunk folders, temporaries or scratch space), and the cluster on 127.0.0.1 only."""
    from distributed import LocalCluster

    dask_bake = load_dask_bake()
    started = []
    real_cluster = LocalCluster

    def recording_cluster(**kwargs):
        cluster = real_cluster(**kwargs)
        started.append((kwargs, cluster.scheduler_address, [w.address for w in cluster.workers.values()]))
        return cluster

    monkeypatch.setattr("distributed.LocalCluster", recording_cluster)
    farm_out, serial_out = tmp_path / "farm", tmp_path / "serial"
    bake_options = ["--backend", "cpu", "--resolution", "32", "--no-previews"]
    code = dask_bake.main(["--scheduler", "local:2", str(pool), "--frames", "1-4", "--out", str(farm_out),
                           "--chunk", "2", "--blender", BLENDER, *bake_options])
    assert code == 0
    (kwargs, scheduler, workers), = started
    assert kwargs["n_workers"] == 2 and kwargs["processes"] and kwargs["dashboard_address"] is None
    assert scheduler.startswith("tcp://127.0.0.1:") and len(workers) == 2
    assert all(address.startswith("tcp://127.0.0.1:") for address in workers)
    serial = run_blender("--command", "caustic_volumes", "bake", pool, "--frames", "1-4", "--out", serial_out,
                         *bake_options)
    assert serial.returncode == 0, serial.stderr
    assert_same_bake(farm_out, serial_out, frames=4)


def test_a_failed_chunk_fails_the_job_and_names_it(pool, tmp_path, capsys):
    """A chunk whose bake fails (bad IOR): exit 1, the frames named with Blender's message, no merge."""
    dask_bake = load_dask_bake()
    code = dask_bake.main(["--scheduler", "local:1", str(pool), "--frames", "1-2", "--out", str(tmp_path),
                           "--blender", BLENDER, "--backend", "cpu", "--resolution", "8", "--ior", "0.5"])
    assert code == 1
    error = capsys.readouterr().err
    assert "frames 1-2: Blender exited 1" in error and "water IOR must be a finite number" in error
    assert not (tmp_path / "bake.json").exists()


@pytest.mark.parametrize("argv, message", [
    (["--scheduler", "local:0", "s.blend", "--frames", "1-2", "--out", "o"], "expected local:N"),
    (["--scheduler", "http://x:1", "s.blend", "--frames", "1-2", "--out", "o"], "expected local:N"),
    (["--scheduler", "local:2", "--frames", "3-1", "s.blend", "--out", "o"], "first ≤ last"),
    (["--scheduler", "local:2", "--frames", "1-2", "--out", "o", "--resolution", "8", "s.blend"], "before any bake"),
])
def test_usage_errors(argv, message, capsys):
    assert load_dask_bake().main(argv) == 2
    assert message in capsys.readouterr().err


def test_blender_defaults_to_the_launcher_beside_this_python(monkeypatch, tmp_path):
    """On a fresh clone (no ``blender`` on PATH) the README's command line finds ``.venv/bin/blender``;
    with none anywhere, a local cluster is refused before it starts, naming ``--blender``."""
    dask_bake = load_dask_bake()
    monkeypatch.delenv("BLENDER", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))  # no blender on PATH
    beside = str(BLENDER)
    monkeypatch.setattr(dask_bake.sys, "executable", str(tmp_path / "python"))
    assert dask_bake.default_blender() == "blender"  # nothing beside that Python either
    (tmp_path / "blender").write_text("#!/bin/sh\n")
    (tmp_path / "blender").chmod(0o755)
    monkeypatch.setenv("PATH", str(tmp_path / "nowhere"))
    assert dask_bake.default_blender() == str(tmp_path / "blender")
    monkeypatch.setenv("BLENDER", beside)
    assert dask_bake.default_blender() == beside
    monkeypatch.delenv("BLENDER")
    with pytest.raises(SystemExit) as refused:
        dask_bake.parse_args(["--scheduler", "local:1", "--blender", "no-such-blender", "pool.blend",
                              "--frames", "1-2", "--out", str(tmp_path / "out")])
    assert refused.value.code == 2

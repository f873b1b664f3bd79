"""The Flamenco job type ``farm/flamenco/caustic_volumes_bake.js``.

Its ``compileJob`` runs under Node with a stand-in for the Flamenco Manager's job-script API
(``tests/flamenco/compile_job.js``); the tests check the tasks and the exact command lines a
Flamenco Worker would run from them (``internal/worker/command_blender.go``: exe, the
shell-split ``exeArgs``, ``argsBefore``, the blend file unless empty, ``args``, no shell), and
then run those commands on a small scene and compare with one serial bake.
"""

import filecmp
import json
import os
import shlex
import shutil
import subprocess
from concurrent.futures import ThreadPoolExecutor

import pytest

from conftest import BLENDER, REPO_ROOT, run_blender

NODE = shutil.which("node")
JOB_TYPE = REPO_ROOT / "farm" / "flamenco" / "caustic_volumes_bake.js"
HARNESS = REPO_ROOT / "tests" / "flamenco" / "compile_job.js"
needs_node = pytest.mark.skipif(NODE is None, reason="node is not installed: cannot run the Flamenco job compiler")

BLENDFILE = "/farm/shots/pool 'v2' \"final\" $HOME;rm -rf x.blend"
OUT = "/farm/caustics/pool bakes"


def compile_job(settings, expect_error=False, job_type=JOB_TYPE):
    """Tasks authored by compileJob for exactly these job settings (the harness, like Flamenco's
    Manager, fills in no default: the job type must apply its own)."""
    job = json.dumps({"name": "test", "settings": settings})
    result = subprocess.run([NODE, str(HARNESS), str(job_type), "/dev/stdin"], input=job, check=False,
                            capture_output=True, text=True, timeout=60)
    output = json.loads(result.stdout) if result.stdout.strip() else {}
    if expect_error:
        assert result.returncode == 1, result.stdout + result.stderr
        return output["error"]
    assert result.returncode == 0, result.stdout + result.stderr
    return output


def worker_argv(command, variables):
    """The argument list a Flamenco Worker runs for a ``blender-render`` command (variables replaced)."""
    assert command["name"] == "blender-render"

    def expand(value):
        for name, replacement in variables.items():
            value = value.replace("{" + name + "}", replacement)
        return value

    p = command["parameters"]
    argv = [expand(p["exe"]), *shlex.split(expand(p.get("exeArgs", ""))), *map(expand, p["argsBefore"])]
    if p["blendfile"]:
        argv.append(expand(p["blendfile"]))
    return argv + [expand(a) for a in p["args"]]


def expand_frames(spec):
    """Frames of a Flamenco frame range ('1-10,15', '1..5'), sorted: written here independently."""
    frames = set()
    for part in spec.replace("..", "-").split(","):
        first, _, last = part.partition("-")
        frames.update(range(int(first), int(last or first) + 1))
    return sorted(frames)


def option(args, name):
    return args[args.index(name) + 1]


def bake_commands(tasks):
    return [c for t in tasks if t["name"].startswith("bake-") for c in t["commands"]]


def final_task(tasks):
    *bakes, finish = tasks
    assert finish["name"] == "finish" and finish["dependencies"] == [t["name"] for t in bakes]
    (command,) = finish["commands"]
    return command["parameters"]["args"]


@needs_node
@pytest.mark.parametrize("frames, chunk", [("1-250", 8), ("1-10,15,20-21", 4), ("7", 3), ("1..5", 2),
                                           ("0-3", 1), ("5-1,3", 2), ("1-3,2-6", 4)])
def test_chunks_cover_the_frames_exactly_once(frames, chunk):
    """Every frame of the job is baked by exactly one chunk task (one command, at most chunk_size
    frames, into the output folder with --chunk-report); the last task, after every chunk, is the
    resumed bake of all the job's frames into the same folder (the merge)."""
    tasks = compile_job({"frames": frames, "chunk_size": chunk, "bake_output": OUT, "blendfile": BLENDFILE})["tasks"]
    baked = []
    for task in tasks[:-1]:
        assert task["name"].startswith("bake-") and task["type"] == "blender" and task["dependencies"] == []
        (command,) = task["commands"]
        args = command["parameters"]["args"]
        in_task = expand_frames(option(args, "--frames"))
        assert 1 <= len(in_task) <= chunk
        assert option(args, "--out") == OUT and args[-1] == "--chunk-report" and "--resume" not in args
        baked.extend(in_task)
    assert sorted(baked) == expand_frames(frames) and len(set(baked)) == len(baked)
    args = final_task(tasks)
    assert expand_frames(option(args, "--frames")) == expand_frames(frames)
    assert option(args, "--out") == OUT and args[-1] == "--resume" and "--chunk-report" not in args


@needs_node
def test_worker_command_lines_are_exact():
    """The argument lists a worker runs: names with spaces, quotes, $ and ; stay single arguments,
    options are passed through, extra_args are split like a shell, --ior only when set."""
    settings = {"frames": "1-3", "chunk_size": 2, "bake_output": OUT, "blendfile": BLENDFILE, "resolution": 256,
                "samples": 3, "ior": 1.5, "backend": "cpu", "mode": "intensity", "water": "Water 'A'",
                "receivers": "Pool Floor,Wall;East", "light": "Sun $1", "previews": False,
                "extra_args": "--stop-on-error --label 'two words' \"q\\\"uote\""}
    tasks = compile_job(settings)["tasks"]
    variables = {"blender": "/opt/blender 5.2/blender", "blenderArgs": "-b -y"}
    options = ["--resolution", "256", "--samples", "3", "--backend", "cpu", "--mode", "intensity", "--ior", "1.5",
               "--water", "Water 'A'", "--receivers", "Pool Floor,Wall;East", "--light", "Sun $1", "--no-previews",
               "--stop-on-error", "--label", "two words", 'q"uote']
    # Flamenco's default blenderArgs give the one -b; the bake opens the file it is given, once.
    head = ["/opt/blender 5.2/blender", "-b", "-y", "--command", "caustic_volumes", "bake", BLENDFILE]
    argvs = [worker_argv(c, variables) for t in tasks for c in t["commands"]]
    assert argvs == [
        [*head, "--frames", "1,2", "--out", OUT, *options, "--chunk-report"],
        [*head, "--frames", "3", "--out", OUT, *options, "--chunk-report"],
        [*head, "--frames", "1-3", "--out", OUT, *options, "--resume"],
    ]
    assert all(argv.count("-b") == 1 and argv.count(BLENDFILE) == 1 for argv in argvs)


@needs_node
def test_defaults_leave_roles_and_ior_to_the_scene():
    """With only the required settings (nothing else submitted, as a job from Flamenco's web API or
    another client may be): the job type applies its own defaults (chunks of 8 frames, 512² texels,
    1 sample, auto backend and mode, previews on) and passes no --ior/--water/--receivers/--light."""
    tasks = compile_job({"frames": "1-20", "bake_output": OUT, "blendfile": "/a.blend"})["tasks"]
    assert [t["name"] for t in tasks] == ["bake-1-8", "bake-9-16", "bake-17-20", "finish"]
    for task in tasks:
        args = task["commands"][0]["parameters"]["args"]
        assert args[args.index("--out") + 2:-1] == ["--resolution", "512", "--samples", "1", "--backend", "auto",
                                                    "--mode", "auto"]
        assert "undefined" not in json.dumps(task)


@needs_node
def test_harness_fills_no_defaults_like_the_manager(tmp_path):
    """The stand-in gives a job script exactly the submitted settings: a script that reads a
    setting it was not sent gets undefined, and Flamenco's chunker refuses it with the Manager's
    own message (``invalid chunk size, must be positive number: 0``)."""
    script = tmp_path / "bare_job.js"
    script.write_text("""const JOB_TYPE = {label: "bare", settings: [{key: "chunk_size", type: "int32", default: 8}]};
function compileJob(job) {
    const task = author.Task(`keys ${Object.keys(job.settings).sort().join(",")}`, "misc");
    job.addTask(task);
    frameChunker(job.settings.frames, job.settings.chunk_size);
}
""")
    error = compile_job({"frames": "1-4"}, expect_error=True, job_type=script)
    assert error == "invalid chunk size, must be positive number: 0"


@needs_node
@pytest.mark.parametrize("settings, message", [
    ({"frames": "-5-3"}, "invalid range"),
    ({"frames": "1-4", "chunk_size": 0}, "invalid chunk size"),
    ({"frames": ""}, "empty range"),
    ({"frames": "1-4", "bake_output": ""}, "no bake_output"),
    ({"frames": "1-4", "blendfile": ""}, "no blendfile"),
    ({"frames": None}, "has no frames setting"),
])
def test_bad_jobs_are_refused(settings, message):
    """Flamenco's chunker refuses negative frames and chunk sizes < 1; an empty output folder or
    blend file, or a job without frames, is refused."""
    job = {k: v for k, v in {"bake_output": OUT, "blendfile": "/a.blend", **settings}.items() if v is not None}
    error = compile_job(job, expect_error=True)
    assert message in error


@needs_node
@pytest.mark.blender
def test_bake_arguments_parse_with_the_bake_command():
    """Each task's arguments after --command are valid for the extension's own `bake` parser, and
    the frames they name are those of the job."""
    from addon.blender.settings import parse_frame_spec
    from addon.commands.cli import build_parser

    tasks = compile_job({"frames": "1-9", "chunk_size": 4, "bake_output": OUT, "blendfile": BLENDFILE,
                         "ior": 1.34, "receivers": "A,B", "previews": False, "scene": "Shot 2"})["tasks"]
    parsed = []
    for task in tasks:
        args = task["commands"][0]["parameters"]["args"]
        assert args[:2] == ["--command", "caustic_volumes"]
        parsed.append(build_parser().parse_args(args[2:]))
    assert [parse_frame_spec(p.frames) for p in parsed] == [(1, 2, 3, 4), (5, 6, 7, 8), (9,), tuple(range(1, 10))]
    assert [p.chunk_report for p in parsed] == [True, True, True, False] and parsed[-1].resume
    assert all(p.blend == BLENDFILE and p.scene == "Shot 2" and p.ior == 1.34 and p.receivers == ["A", "B"]
               and not p.previews for p in parsed)


@needs_node
@pytest.mark.blender
def test_farm_job_bakes_what_one_bake_does(tmp_path, pool_blend):
    """Running the job's commands as a worker would (two chunks side by side, then the final resumed
    bake) gives the same EXR files, byte for byte, and the same frame records as one serial bake;
    the final bake reuses every chunk's frames."""
    scene = pool_blend
    farm_out, serial_out = tmp_path / "farm out", tmp_path / "serial"
    tasks = compile_job({"frames": "1-3", "chunk_size": 2, "bake_output": str(farm_out), "blendfile": str(scene),
                         "backend": "cpu", "resolution": 32, "previews": False})["tasks"]
    # The launcher is always in background mode and knows no -y: the Manager's blenderArgs stay empty.
    variables = {"blender": BLENDER, "blenderArgs": ""}

    def run_task(task):
        for command in task["commands"]:
            exe, *args = worker_argv(command, variables)
            assert exe == BLENDER
            result = run_blender(*args, cwd=tmp_path, timeout=300)
            assert result.returncode == 0, result.stdout + result.stderr

    with ThreadPoolExecutor(2) as pool:
        list(pool.map(run_task, tasks[:-1]))
    run_task(tasks[-1])
    serial = run_blender("--command", "caustic_volumes", "bake", scene, "--frames", "1-3", "--out", serial_out,
                         "--backend", "cpu", "--resolution", "32", "--no-previews")
    assert serial.returncode == 0, serial.stderr
    assert_same_bake(farm_out, serial_out)
    assert json.loads((farm_out / "bake.json").read_text())["reused"] == [1, 2, 3]


def assert_same_bake(farm_out, serial_out, frames=3):
    """Same files and folders (EXRs byte-identical, a record per frame) and a bake.json with the same
    content but for times, paths, fingerprints and what was reused."""

    def files(out):  # the chunks' own reports under .caustic_volumes/workers are the farm's only extra
        return sorted(p.relative_to(out) for p in out.rglob("*") if "workers" not in p.relative_to(out).parts)

    serial_files = files(serial_out)
    assert files(farm_out) == serial_files  # no temporary or scratch folder is left either
    exrs = [p for p in serial_files if p.suffix == ".exr"]
    assert len(exrs) == 7 * frames  # the demo pool's seven receivers
    _, mismatch, errors = filecmp.cmpfiles(serial_out, farm_out, [str(p) for p in exrs], shallow=False)
    assert mismatch == [] and errors == []
    farm, serial = (json.loads((out / "bake.json").read_text()) for out in (farm_out, serial_out))

    def comparable(report, out):
        timed = ("seconds", "timing", "stage_seconds", "reused")
        frames = [{k: v for k, v in f.items() if k not in timed} for f in report["frames"]]
        for frame in frames:
            for entry in frame["receivers"].values():
                entry["exr"] = os.path.relpath(entry["exr"], out)
        keep = ("water", "light", "receivers", "warnings", "failed", "status", "backend")
        return {"frames": frames, **{k: report[k] for k in keep}}

    assert comparable(farm, farm_out) == comparable(serial, serial_out)
    assert farm["settings"]["out_dir"] == str(farm_out) and farm["settings"]["frames"] == list(range(1, frames + 1))

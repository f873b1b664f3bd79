"""Bake a frame range on a Dask cluster: each chunk of frames is one task that runs the ``bake``
command in its own Blender process on a worker.

    python farm/dask_bake.py --scheduler local:N|tcp://HOST:PORT|tls://HOST:PORT SCENE.blend \\
        --frames A-B --out DIR [--chunk N] [--blender PATH] [bake options…]

Bake options (``--resolution``, ``--backend``, ``--samples``, …) come after SCENE.blend and are
passed to every chunk's ``blender -b --command caustic_volumes bake SCENE --frames a-b --out DIR
--chunk-report …`` unchanged: each chunk writes its images and per-frame records into DIR (its
report under ``DIR/.caustic_volumes/workers/``). A last task runs the same bake over every frame
with ``--resume``: it checks every frame's record and files, bakes again any that is missing or
stale, and writes the one ``DIR/bake.json``; the files are byte-identical to a serial bake's.

- ``local:N`` starts a ``LocalCluster`` of N worker processes, one thread each, bound to 127.0.0.1
  only, without a dashboard: nothing listens beyond this machine. Its scratch space is ``DIR/.dask``.
- ``tcp://`` / ``tls://`` connect to a running scheduler; its workers need Blender with the
  extension (``--blender``: the path on the workers) and SCENE and DIR at the same paths (shared
  storage). TLS comes from Dask's own configuration (see farm/README.md).
- Workers write only under DIR: the bake's files, and Blender's temporary files (``TMPDIR`` is
  ``DIR/.tmp/a-b`` for each chunk, removed afterwards).

Exit codes: 0 done, 1 a chunk or the final bake failed (each failure named), 2 command-line usage.
This is a development/farm tool: the extension never imports it, and Dask is not its dependency.
"""

import argparse
import os
import re
import shutil
import subprocess
import sys
import uuid

_HERE = os.path.dirname(os.path.abspath(__file__))
if _HERE not in sys.path:  # LocalCluster workers start from this process and import this module by name
    sys.path.insert(0, _HERE)

TAIL = 2000  # characters of a failed chunk's stderr shown


class ChunkFailed(Exception):
    """A chunk's Blender process exited non-zero; the message names the frames and shows its stderr."""


def chunks(first, last, size):
    """[(a, b), …]: first–last cut into runs of at most ``size`` frames, in order."""
    return [(a, min(a + size - 1, last)) for a in range(first, last + 1, size)]


def bake_command(blender, scene, first, last, out_dir, bake_args, final=False):
    """The argument list that bakes frames first–last of ``scene`` into ``out_dir``: one chunk
    (its report beside the others), or with ``final`` the resumed bake that merges them."""
    return [blender, "-b", "--command", "caustic_volumes", "bake", scene, "--frames", f"{first}-{last}",
            "--out", out_dir, *bake_args, "--resume" if final else "--chunk-report"]


def bake_chunk(blender, scene, first, last, out_dir, bake_args, final=False):
    """Run on a worker: bake one chunk (or, ``final``, all frames resumed) in its own Blender
    process; returns the frames (first, last)."""
    temporary = os.path.join(out_dir, ".tmp", f"{first}-{last}{'-final' if final else ''}")
    os.makedirs(temporary, exist_ok=True)
    environment = dict(os.environ, TMPDIR=temporary, TEMP=temporary, TMP=temporary)
    try:
        result = subprocess.run(bake_command(blender, scene, first, last, out_dir, bake_args, final),
                                check=False, capture_output=True, text=True, env=environment)
    finally:
        shutil.rmtree(temporary, ignore_errors=True)
        try:
            os.rmdir(os.path.dirname(temporary))
        except OSError:  # another chunk's temporary folder is still there
            pass
    if result.returncode != 0:
        raise ChunkFailed(f"frames {first}-{last}: Blender exited {result.returncode}: "
                          f"{result.stderr.strip()[-TAIL:] or result.stdout.strip()[-TAIL:]}")
    return first, last


def default_blender():
    """``$BLENDER``, else ``blender`` on PATH, else ``bin/blender`` beside this Python (``./dev setup``)."""
    if os.environ.get("BLENDER"):
        return os.environ["BLENDER"]
    beside = os.path.join(os.path.dirname(sys.executable), "blender")
    if shutil.which("blender") is None and os.access(beside, os.X_OK):
        return beside
    return "blender"


def parse_args(argv):
    """(options, bake_args): this tool's options, and everything else after SCENE for the bake."""
    parser = argparse.ArgumentParser(prog="dask_bake.py", allow_abbrev=False,
                                     usage="%(prog)s --scheduler local:N|tcp://HOST:PORT SCENE.blend --frames A-B "
                                           "--out DIR [--chunk N] [--blender PATH] [bake options…]")
    parser.add_argument("--scheduler", required=True, type=_scheduler, metavar="local:N|tcp://HOST:PORT")
    parser.add_argument("--frames", required=True, type=_frames, metavar="A-B")
    parser.add_argument("--out", required=True, metavar="DIR")
    parser.add_argument("--chunk", type=int, default=8, metavar="N", help="frames per task (default 8)")
    parser.add_argument("--blender", default=default_blender(), metavar="PATH",
                        help="Blender on the workers (default: $BLENDER, else blender on PATH, else the "
                             "Blender launcher beside this Python, as ./dev setup writes it)")
    options, rest = parser.parse_known_args(argv)
    if not rest or rest[0].startswith("-"):
        parser.error("SCENE.blend is required, before any bake option")
    if options.chunk < 1:
        parser.error(f"--chunk must be ≥ 1, got {options.chunk}")
    if options.scheduler[0] == "local" and shutil.which(options.blender) is None:
        parser.error(f"Blender {options.blender!r} is not found on this machine: give --blender PATH")
    options.scene, bake_args = rest[0], rest[1:]
    return options, bake_args


def _scheduler(text):
    match = re.fullmatch(r"local:(\d+)", text)
    if match and int(match.group(1)) >= 1:
        return ("local", int(match.group(1)))
    if re.fullmatch(r"(tcp|tls)://[^\s/]+:\d+", text):
        return ("remote", text)
    raise argparse.ArgumentTypeError(f"expected local:N (N ≥ 1), tcp://HOST:PORT or tls://HOST:PORT, got {text!r}")


def _frames(text):
    match = re.fullmatch(r"\s*(-?\d+)\s*(?:-\s*(-?\d+)\s*)?", text)
    if not match or (match.group(2) is not None and int(match.group(2)) < int(match.group(1))):
        raise argparse.ArgumentTypeError(f"frames must look like 1-250 or 7, first ≤ last, got {text!r}")
    first = int(match.group(1))
    return first, int(match.group(2)) if match.group(2) is not None else first


def run(options, bake_args, log=print):
    """Bake on the cluster; returns the exit code."""
    import cloudpickle
    from distributed import Client, LocalCluster, as_completed, wait

    # Workers need not have farm/ installed: ship these functions by value.
    if __name__ != "__main__":
        cloudpickle.register_pickle_by_value(sys.modules[__name__])
    out_dir = os.path.abspath(options.out)
    scene = os.path.abspath(options.scene)
    os.makedirs(out_dir, exist_ok=True)
    kind, where = options.scheduler
    cluster = scratch = None
    if kind == "local":
        scratch = os.path.join(out_dir, ".dask")
        cluster = LocalCluster(n_workers=where, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None, local_directory=scratch)
        where = cluster
    job = uuid.uuid4().hex[:8]
    pieces = chunks(*options.frames, options.chunk)
    try:
        with Client(where) as client:
            info = client.scheduler_info()
            log(f"dask_bake: scheduler {info['address']}, {len(info['workers'])} worker(s), {len(pieces)} chunk(s)")
            futures = {client.submit(bake_chunk, options.blender, scene, a, b, out_dir, bake_args, pure=False,
                                     key=f"bake-{a}-{b}-{job}"): (a, b) for a, b in pieces}
            failures = []
            for done, future in enumerate(as_completed(futures), 1):
                a, b = futures[future]
                failed = future.status == "error"
                if failed:
                    failures.append(str(future.exception()))
                log(f"dask_bake: chunk {a}-{b} {'FAILED' if failed else 'done'} ({done}/{len(pieces)})")
            if not failures:
                first, last = options.frames
                final = client.submit(bake_chunk, options.blender, scene, first, last, out_dir, bake_args, True,
                                      pure=False, key=f"finish-{job}")
                wait(final)
                if final.status == "error":  # the remote ChunkFailed, a copy of the class: not caught by type
                    failures.append(f"final bake: {final.exception()}")
                frames = last - first + 1
    finally:
        if cluster is not None:
            cluster.close()
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)
    for failure in failures:
        print(f"dask_bake: error: {failure}", file=sys.stderr)
    if failures:
        return 1
    try:
        os.rmdir(os.path.join(out_dir, ".tmp"))
    except OSError:
        pass
    log(f"dask_bake: {frames} frame(s) in {len(pieces)} chunk(s) of ≤ {options.chunk}; output in {out_dir}")
    return 0


def main(argv):
    try:
        options, bake_args = parse_args(argv)
    except SystemExit as exit_:  # argparse: --help (0) or usage (2)
        return int(exit_.code or 0)
    return run(options, bake_args)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

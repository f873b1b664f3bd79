"""A long-lived Blender process that builds fuzz scenes and runs the command line on them.

    blender -b --python tests/fuzz/worker.py -- REPLY_FD EMPTY.blend

Reads one JSON request per line on stdin: {"spec", "blend", "argv", "cwd"}; builds the scene
(``build.build``) from an empty file, saves it as ``blend``, then runs the extension's
``blender --command caustic_volumes ARGV`` entry point (``addon.commands.cli.main``, what Blender's
``--command`` calls) in ``cwd`` with its stdout and stderr captured. Writes one JSON line to
REPLY_FD: {"rc", "stdout", "stderr", "raised" (a traceback when main raised), "build_error"}.
One process serves many cases (Blender starts once); each command opens its scene file anew.
"""

import contextlib
import io
import json
import os
import sys
import traceback

import bpy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from build import build


def _cli_main():
    name = next(n for n in sys.modules if n.startswith("bl_ext.") and n.endswith(".caustic_volumes"))
    return sys.modules[name + ".addon.commands.cli"].main


def main(reply_fd, empty_blend):
    for obj in list(bpy.data.objects):  # Blender's start-up file, emptied (the extension stays enabled)
        bpy.data.objects.remove(obj)
    bpy.ops.wm.save_as_mainfile(filepath=empty_blend)
    with os.fdopen(reply_fd, "w", encoding="utf-8") as reply:
        for line in sys.stdin:
            request = json.loads(line)
            answer = {"rc": None, "stdout": "", "stderr": "", "raised": "", "build_error": ""}
            try:
                bpy.ops.wm.open_mainfile(filepath=empty_blend, load_ui=False)
                build(request["spec"])
                bpy.ops.wm.save_as_mainfile(filepath=request["blend"])
            except Exception:
                answer["build_error"] = traceback.format_exc()
            if not answer["build_error"]:
                out, err = io.StringIO(), io.StringIO()
                cwd = os.getcwd()
                try:
                    os.chdir(request["cwd"])
                    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                        try:
                            answer["rc"] = _cli_main()(list(request["argv"]))
                        except BaseException:
                            answer["raised"] = traceback.format_exc()
                finally:
                    os.chdir(cwd)
                answer["stdout"], answer["stderr"] = out.getvalue(), err.getvalue()
            reply.write(json.dumps(answer) + "\n")
            reply.flush()


if __name__ == "__main__":
    args = sys.argv[sys.argv.index("--") + 1:]
    main(int(args[0]), args[1])

"""Blender's command line on top of the ``bpy`` module from PyPI.

``./dev setup`` writes ``<venv>/bin/blender``, a small sh wrapper that runs this file with the
venv's Python (unbuffered).  It accepts the subset of Blender's command line this project uses::

    blender [-b] [FILE.blend] [--python FILE | --python-expr EXPR]... [-- SCRIPT_ARGS...]
    blender [-b] [FILE.blend] --command ID ARGS...
    blender --version | --help

Before anything runs, the repository's source tree is made an extension of the
``user_default`` repository (a symlink under ``$BLENDER_USER_RESOURCES``, by default
``<venv>/blender_user``) and ``bl_ext.user_default.caustic_volumes`` is enabled, as a real
Blender with the extension installed would do at startup.  Arguments are handled in order,
as Blender does; a script that raises exits with ``--python-exit-code`` (1 unless given).
"""

import os
import sys
from pathlib import Path

EXTENSION_ID = "caustic_volumes"
REPO_MODULE = "user_default"
ADDON_MODULE = f"bl_ext.{REPO_MODULE}.{EXTENSION_ID}"
REPO_ROOT = Path(__file__).resolve().parent.parent

EXIT_USAGE = 2

USAGE = """\
usage: blender [-b] [FILE.blend] [--python FILE | --python-expr EXPR]... [-- ARGS...]
       blender [-b] [FILE.blend] --command ID ARGS...   (--command help lists IDs)
       blender --version | --help

Blender's command line on the bpy module ({version}); always in background mode.
  -b, --background          accepted; always background
  FILE                      load a .blend file (wm.open_mainfile)
  -P, --python FILE         run a Python script (__name__ == "__main__")
  --python-expr EXPR        run a Python expression
  --python-exit-code N      exit code when a script raises (default 1)
  -c, --command ID ARGS...  run a registered CLI command; consumes the remaining arguments
  -v, --version             print the Blender version
  --                        the remaining arguments are for scripts (sys.argv after '--')
The source tree {repo} is enabled as extension {addon}.
"""


class UsageError(Exception):
    """A command line this launcher does not understand (exit 2)."""


def parse_args(argv):
    """Split ``argv`` (without the program name) into ordered actions, Blender style.

    Returns ``(actions, options)``: ``actions`` is a list of ``(kind, value)`` with kind one of
    ``"file"``, ``"python"``, ``"expr"`` and ``"command"`` (value ``(id, args)``).
    """
    actions = []
    options = {"python_exit_code": 1, "version": False, "help": False}
    i = 0

    def value_of(flag):
        nonlocal i
        if i + 1 >= len(argv):
            raise UsageError(f"{flag} needs an argument")
        i += 1
        return argv[i]

    while i < len(argv):
        arg = argv[i]
        if arg == "--":
            break
        if arg in {"-b", "--background"}:
            pass
        elif arg in {"-P", "--python"}:
            actions.append(("python", value_of(arg)))
        elif arg == "--python-expr":
            actions.append(("expr", value_of(arg)))
        elif arg == "--python-exit-code":
            text = value_of(arg)
            if not text.isdigit() or int(text) > 255:
                raise UsageError(f"--python-exit-code expects a number 0..255, not {text!r}")
            options["python_exit_code"] = int(text)
        elif arg in {"-c", "--command"}:
            command_id = value_of(arg)
            actions.append(("command", (command_id, list(argv[i + 1:]))))
            break
        elif arg in {"-v", "--version"}:
            options["version"] = True
        elif arg in {"-h", "--help"}:
            options["help"] = True
        elif arg.startswith("-"):
            raise UsageError(f"unknown option {arg!r} (this launcher supports only the options in --help)")
        else:
            actions.append(("file", arg))
        i += 1
    return actions, options


def flush_c_stdio():
    """Flush C-level stdio so Blender's own prints stay in order with Python's."""
    try:
        import ctypes
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass


def link_source_tree(user_resources):
    """Make the repository an extension of the ``user_default`` repository; returns its path.

    A symlink ``extensions/user_default/caustic_volumes -> REPO_ROOT``, replaced atomically so
    concurrent launchers do not race.  A real folder there (an installed zip) is used as-is.
    """
    repo_dir = Path(user_resources) / "extensions" / REPO_MODULE
    repo_dir.mkdir(parents=True, exist_ok=True)
    link = repo_dir / EXTENSION_ID
    if link.is_symlink():
        if Path(os.readlink(link)) == REPO_ROOT:
            return link
    elif link.exists():
        print(
            f"blender launcher: using the extension installed at {link}, not the source tree",
            file=sys.stderr,
        )
        return link
    temporary = repo_dir / f".{EXTENSION_ID}.{os.getpid()}.link"
    if temporary.is_symlink():
        temporary.unlink()
    temporary.symlink_to(REPO_ROOT, target_is_directory=True)
    os.replace(temporary, link)
    return link


class CliCommands:
    """Records ``bpy.utils.register_cli_command`` calls: the bpy module cannot run them itself."""

    def __init__(self, bpy_utils):
        self._utils = bpy_utils
        self._register = bpy_utils.register_cli_command
        self._unregister = bpy_utils.unregister_cli_command
        self.by_handle = {}

    def install(self):
        def register_cli_command(cli_id, execute):
            handle = self._register(cli_id, execute)
            self.by_handle[id(handle)] = (handle, cli_id, execute)
            return handle

        def unregister_cli_command(handle):
            self._unregister(handle)
            self.by_handle.pop(id(handle), None)

        register_cli_command.__doc__ = self._register.__doc__
        unregister_cli_command.__doc__ = self._unregister.__doc__
        self._utils.register_cli_command = register_cli_command
        self._utils.unregister_cli_command = unregister_cli_command

    def get(self, cli_id):
        for _handle, known_id, execute in reversed(list(self.by_handle.values())):
            if known_id == cli_id:
                return execute
        return builtin_command(cli_id)

    def ids(self):
        recorded = {known_id for _handle, known_id, _execute in self.by_handle.values()}
        return sorted(recorded | {cli_id for cli_id in BUILTIN_COMMANDS if builtin_command(cli_id)})


# Commands Blender's own core add-ons register at startup, before this launcher records any.
BUILTIN_COMMANDS = {"extension": ("bl_pkg", "cli_extension")}  # build, validate, install-file, ...


def builtin_command(cli_id):
    """Blender's own command ``cli_id`` (e.g. ``extension``) from its core add-on, or ``None``."""
    module_name, function = BUILTIN_COMMANDS.get(cli_id, (None, None))
    if module_name is None:
        return None
    import importlib
    try:
        return getattr(importlib.import_module(module_name), function, None)
    except ImportError:
        return None


def extension_state(bpy, addon_utils):
    """``None`` when the extension is enabled and registered, else why not."""
    mod = sys.modules.get(ADDON_MODULE)
    if mod is None:
        return f"module {ADDON_MODULE} is not imported"
    if not getattr(mod, "__addon_enabled__", False):
        return f"{ADDON_MODULE} is imported but its register() did not complete"
    if ADDON_MODULE not in bpy.context.preferences.addons:
        return f"{ADDON_MODULE} is missing from preferences.addons"
    if not addon_utils.check(ADDON_MODULE)[1]:
        return f"addon_utils.check() reports {ADDON_MODULE} as not loaded"
    return None


def enable_extension(bpy, addon_utils):
    """Enable the extension, raising ``RuntimeError`` with the cause when it fails."""
    errors = []
    if getattr(sys.modules.get(ADDON_MODULE), "__addon_enabled__", False):
        # Enabled at startup from saved preferences, before CLI commands were recorded.
        addon_utils.disable(ADDON_MODULE, default_set=False, handle_error=errors.append)
    mod = addon_utils.enable(ADDON_MODULE, default_set=True, persistent=True, handle_error=errors.append)
    if errors or mod is None:
        import traceback
        details = "".join(
            "".join(traceback.format_exception(type(ex), ex, ex.__traceback__)) for ex in errors
        )
        raise RuntimeError(f"could not enable {ADDON_MODULE}\n{details}".rstrip())
    problem = extension_state(bpy, addon_utils)
    if problem:
        raise RuntimeError("enabling did not register the extension: " + problem)


def print_user_traceback():
    """Print the current exception without this launcher's and runpy's frames, as Blender does."""
    import traceback
    _type, ex, tb = sys.exc_info()
    skip = {os.path.abspath(__file__)}
    while tb is not None and (
            os.path.abspath(tb.tb_frame.f_code.co_filename) in skip
            or tb.tb_frame.f_globals.get("__name__") == "runpy"):
        tb = tb.tb_next
    traceback.print_exception(type(ex), ex, tb)


def run_python_file(path):
    import runpy
    if not os.path.isfile(path):
        raise FileNotFoundError(f"--python: no such file: {path}")
    runpy.run_path(path, run_name="__main__")


def run_python_expr(expr):
    namespace = {"__name__": "__main__", "__builtins__": __builtins__}
    exec(compile(expr, "<string>", "exec"), namespace)


def main(argv):
    try:
        actions, options = parse_args(argv)
    except UsageError as ex:
        print(f"blender: {ex}\nRun 'blender --help' for the supported options.", file=sys.stderr)
        return EXIT_USAGE

    # Blender sets sys.argv to its whole command line: scripts read what follows '--'.
    sys.argv = [str(Path(sys.prefix) / "bin" / "blender"), *argv]
    # Blender does not put the launcher's directory on sys.path.
    launcher_dir = str(Path(__file__).resolve().parent)
    sys.path[:] = [p for p in sys.path if p and Path(p).resolve() != Path(launcher_dir)]

    user_resources = os.environ.setdefault(
        "BLENDER_USER_RESOURCES", str(Path(sys.prefix) / "blender_user"))
    if not options["version"] and not options["help"]:
        link_source_tree(user_resources)

    import bpy
    if options["help"]:
        print(USAGE.format(version=bpy.app.version_string, repo=REPO_ROOT, addon=ADDON_MODULE))
        return 0
    if options["version"]:
        print(f"Blender {bpy.app.version_string}")
        return 0

    import addon_utils
    commands = CliCommands(bpy.utils)
    commands.install()
    try:
        enable_extension(bpy, addon_utils)
    except RuntimeError as ex:
        print(f"blender launcher: {ex}", file=sys.stderr)
        return 1

    for kind, value in actions:
        flush_c_stdio()
        if kind == "file":
            path = os.path.abspath(value)
            if not os.path.isfile(path):
                print(f"blender: cannot read file {path!r}: no such file", file=sys.stderr)
                return 1
            result = bpy.ops.wm.open_mainfile(filepath=path)
            if result != {'FINISHED'}:
                print(f"blender: could not load {path!r}: {result}", file=sys.stderr)
                return 1
            problem = extension_state(bpy, addon_utils)
            if problem:
                print(f"blender launcher: after loading {path!r}: {problem}", file=sys.stderr)
                return 1
        elif kind in {"python", "expr"}:
            try:
                if kind == "python":
                    run_python_file(value)
                else:
                    run_python_expr(value)
            except SystemExit:
                raise
            except BaseException:
                print_user_traceback()
                flush_c_stdio()
                return options["python_exit_code"]
        elif kind == "command":
            cli_id, cli_args = value
            if cli_id == "help":
                print("Registered commands (via bpy.utils.register_cli_command):")
                for known_id in commands.ids():
                    print("\t" + known_id)
                return 0
            execute = commands.get(cli_id)
            if execute is None:
                print("blender: unrecognized command {!r}; registered: {}".format(
                    cli_id, ", ".join(commands.ids()) or "none"), file=sys.stderr)
                return 1
            try:
                exit_code = execute(cli_args)
            except SystemExit:
                raise
            except BaseException:
                print_user_traceback()
                return 1
            if not isinstance(exit_code, int) or isinstance(exit_code, bool):
                print(f"blender: command {cli_id!r} returned {exit_code!r}, expected an int exit code",
                      file=sys.stderr)
                return 1
            return exit_code
    return 0


if __name__ == "__main__":
    code = main(sys.argv[1:])
    flush_c_stdio()
    sys.exit(code)

"""The extension as users get it: validated and built by Blender's own extension tool, as the
README runs it (``blender --command extension build|validate``: bl_pkg's command, which the
launcher offers as Blender does), then installed from the zip as a real
extension with ``extensions.package_install_files``, re-enabled and uninstalled cleanly."""

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from conftest import run_blender

REPO_ROOT = Path(__file__).resolve().parent.parent

pytestmark = pytest.mark.blender

EXTENSION_ID = "caustic_volumes"


def run_tool(*args, cwd=REPO_ROOT, timeout=300):
    """``blender --command extension ARGS`` (Blender's own extension tool)."""
    proc = run_blender("--command", "extension", *args, cwd=cwd, timeout=timeout)
    assert proc.returncode == 0, "blender --command extension {} failed ({}):\n{}{}".format(
        " ".join(map(str, args)), proc.returncode, proc.stdout, proc.stderr)
    return proc


@pytest.fixture(scope="module")
def built_zip(tmp_path_factory):
    out_dir = tmp_path_factory.mktemp("dist")
    run_tool("build", "--source-dir", REPO_ROOT, "--output-dir", out_dir)
    zips = sorted(out_dir.glob("*.zip"))
    assert len(zips) == 1, f"expected one zip, got {zips}"
    return zips[0]


def test_manifest_validates_with_blenders_extension_tool():
    proc = run_tool("validate", REPO_ROOT)
    assert "Success" in proc.stdout


def test_built_zip_has_the_extension_and_none_of_the_dev_files(built_zip):
    run_tool("validate", built_zip)  # The archive itself passes the same validation.
    with zipfile.ZipFile(built_zip) as archive:
        names = set(archive.namelist())

    assert {"blender_manifest.toml", "__init__.py"} <= names
    for folder in ("addon", "operators", "gpu_shaders", "examples"):  # examples: Add Example Pool
        source_files = {
            path.relative_to(REPO_ROOT).as_posix()
            for path in (REPO_ROOT / folder).rglob("*")
            if path.is_file() and "__pycache__" not in path.parts
        }
        if folder != "gpu_shaders":  # gpu_shaders/ may hold no shader yet.
            assert source_files, f"{folder}/ has no files to package"
        missing = source_files - names
        assert not missing, f"not packaged: {sorted(missing)}"

    dev_only = ("tests/", ".venv", ".git", ".ci/", "bench/", "out/", "tools/", ".pytest_cache/")
    leaked = sorted(n for n in names if n.startswith(dev_only) or n == "dev" or "__pycache__/" in n)
    assert not leaked, f"development files in the zip: {leaked}"


# Runs in a fresh bpy process whose BLENDER_USER_RESOURCES is a temporary folder.
# Prints one JSON line "RESULT {...}" and exits 1 on the first problem.
INSTALL_SCRIPT = r'''
import json, os, sys
import bpy, addon_utils

zip_path, ext_id = sys.argv[1], sys.argv[2]
name = "bl_ext.user_default." + ext_id
user_resources = os.path.realpath(os.environ["BLENDER_USER_RESOURCES"])
errors, steps = [], []

# Record CLI command registrations: the bpy module has no API to list them.
commands = {}
_register, _unregister = bpy.utils.register_cli_command, bpy.utils.unregister_cli_command
def register_cli_command(cli_id, execute):
    handle = _register(cli_id, execute)
    commands[id(handle)] = cli_id
    return handle
def unregister_cli_command(handle):
    _unregister(handle)
    commands.pop(id(handle), None)
bpy.utils.register_cli_command, bpy.utils.unregister_cli_command = register_cli_command, unregister_cli_command

def snapshot():
    """Everything registration can leave behind: classes, RNA properties, handlers, CLI commands."""
    rna = {t: sorted(getattr(bpy.types, t).bl_rna.properties.keys())
           for t in ("Scene", "Object", "Mesh", "Material", "Light", "World", "Collection", "WindowManager")}
    handlers = {h: len(getattr(bpy.app.handlers, h)) for h in dir(bpy.app.handlers)
                if isinstance(getattr(bpy.app.handlers, h), list)}
    return {"types": sorted(dir(bpy.types)), "rna": rna, "handlers": handlers,
            "commands": sorted(commands.values())}

def changes(old, new):
    """What differs between two snapshots, as {what: {"added": [...], "removed": [...]}}."""
    found = {}
    def compare(what, a, b):
        added, removed = sorted(set(b) - set(a)), sorted(set(a) - set(b))
        if added or removed:
            found[what] = {"added": added, "removed": removed}
    compare("bpy.types", old["types"], new["types"])
    compare("CLI commands", old["commands"], new["commands"])
    for type_name in old["rna"]:
        compare(type_name + " properties", old["rna"][type_name], new["rna"][type_name])
    for handler, count in old["handlers"].items():
        if new["handlers"].get(handler) != count:
            found["bpy.app.handlers." + handler] = {"count": [count, new["handlers"].get(handler)]}
    return found

def check(condition, message):
    if not condition:
        print("RESULT " + json.dumps({"ok": False, "steps": steps, "failed": message,
                                      "errors": [repr(e) for e in errors]}))
        sys.exit(1)

def enabled():
    mod = sys.modules.get(name)
    return (mod is not None and getattr(mod, "__addon_enabled__", False)
            and name in bpy.context.preferences.addons)

before = snapshot()
check(name not in bpy.context.preferences.addons, "enabled before install")

result = bpy.ops.extensions.package_install_files(
    filepath=zip_path, repo="user_default", enable_on_install=True)
steps.append("install")
check(result == {"FINISHED"}, "package_install_files returned {}".format(result))
check(enabled(), "not enabled after install")
installed_file = os.path.realpath(sys.modules[name].__file__)
check(installed_file.startswith(user_resources + os.sep),
      "imported from {} instead of the installed copy".format(installed_file))
check(ext_id in commands.values(), "register() did not register the CLI command")
after_install = snapshot()

for cycle in (1, 2):
    addon_utils.disable(name, default_set=True, handle_error=errors.append)
    steps.append("disable {}".format(cycle))
    check(not errors, "exception while disabling")
    check(name not in bpy.context.preferences.addons, "still in preferences after disable")
    check(snapshot() == before, "registration left behind after disable: {}".format(
        changes(before, snapshot())))
    mod = addon_utils.enable(name, default_set=True, handle_error=errors.append)
    steps.append("enable {}".format(cycle))
    check(mod is not None and not errors, "exception while enabling")
    check(enabled(), "not enabled after re-enable")
    check(snapshot() == after_install, "re-enable registered something different: {}".format(
        changes(after_install, snapshot())))

repo = next(r for r in bpy.context.preferences.extensions.repos if r.module == "user_default")
result = bpy.ops.extensions.package_uninstall(repo_directory=repo.directory, pkg_id=ext_id)
steps.append("uninstall")
check(result == {"FINISHED"}, "package_uninstall returned {}".format(result))
check(name not in bpy.context.preferences.addons, "still in preferences after uninstall")
check(not os.path.exists(os.path.join(repo.directory, ext_id)), "package folder left after uninstall")
check(snapshot() == before, "registration left behind after uninstall: {}".format(
    changes(before, snapshot())))
print("RESULT " + json.dumps({"ok": True, "steps": steps, "version": bpy.app.version_string}))
'''


def test_built_zip_installs_enables_reenables_and_uninstalls(built_zip, tmp_path):
    user_resources = tmp_path / "blender_user"
    user_resources.mkdir()
    env = {**os.environ, "BLENDER_USER_RESOURCES": str(user_resources)}
    proc = subprocess.run(
        [sys.executable, "-c", INSTALL_SCRIPT, str(built_zip), EXTENSION_ID],
        cwd=str(tmp_path), env=env, capture_output=True, text=True, timeout=300, check=False,
    )
    output = proc.stdout + proc.stderr
    results = [line[len("RESULT "):] for line in proc.stdout.splitlines() if line.startswith("RESULT ")]
    assert results, f"no result (exit {proc.returncode}):\n{output}"
    result = json.loads(results[-1])
    assert result["ok"], "{} after steps {}; errors {}\n{}".format(
        result["failed"], result["steps"], result["errors"], output)
    assert proc.returncode == 0, output
    assert "Traceback" not in output and "Exception in module" not in output, output
    assert result["steps"] == ["install", "disable 1", "enable 1", "disable 2", "enable 2", "uninstall"]

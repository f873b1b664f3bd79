"""``blender --command caustic_volumes …``: argument parsing and exit codes only."""

import sys

import bpy

CLI_ID = "caustic_volumes"
_handle = None


def main(argv):
    """Run one subcommand; returns the process exit code (0 on success)."""
    print("caustic_volumes: not implemented yet", argv, file=sys.stderr)
    return 2


def register():
    global _handle
    _handle = bpy.utils.register_cli_command(CLI_ID, main)


def unregister():
    global _handle
    if _handle is not None:
        bpy.utils.unregister_cli_command(_handle)
        _handle = None

"""Caustic Volumes: refractive water caustics for Blender (extension entry point)."""

from .addon.commands import cli
from .addon.ui import handlers, props, viewport
from .addon.ui import panels as ui
from .operators import bake, materials, preview, report, scene_setup

# Registered in this order, unregistered in reverse.
_modules = (props, bake, materials, preview, scene_setup, report, ui, cli, handlers, viewport)


def register():
    for module in _modules:
        module.register()


def unregister():
    for module in reversed(_modules):
        module.unregister()

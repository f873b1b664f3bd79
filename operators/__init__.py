"""Blender operators: thin wrappers that read properties, call the pipeline, report."""

from . import bake

_modules = (bake,)


def register():
    for module in _modules:
        module.register()


def unregister():
    for module in reversed(_modules):
        module.unregister()

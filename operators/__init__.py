"""Blender operators: thin wrappers that read properties, call the pipeline, report."""


def register():
    pass


def unregister():
    pass

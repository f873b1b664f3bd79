"""Blender operators: thin wrappers that read properties, call the pipeline, report."""

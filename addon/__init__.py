"""Blender glue around the numpy-only core in ``addon.core``."""

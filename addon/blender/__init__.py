"""blender: see docs/architecture.md."""

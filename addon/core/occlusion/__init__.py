"""occlusion: see docs/architecture.md."""

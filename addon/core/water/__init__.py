"""water: see docs/architecture.md."""

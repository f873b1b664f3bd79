"""receivers: see docs/architecture.md."""

"""reference: see docs/architecture.md."""

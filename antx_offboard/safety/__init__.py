"""safety (see DESIGN.md)."""

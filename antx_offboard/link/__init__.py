"""link (see DESIGN.md)."""

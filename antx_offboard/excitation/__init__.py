"""excitation (see DESIGN.md)."""

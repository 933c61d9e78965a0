"""control (see DESIGN.md)."""

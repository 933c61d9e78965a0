"""flightlog (see DESIGN.md)."""

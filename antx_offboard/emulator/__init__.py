"""emulator (see DESIGN.md)."""

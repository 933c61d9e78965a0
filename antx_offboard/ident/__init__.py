"""ident (see DESIGN.md)."""

"""The pymavlink boundary (STYLE.md): only link/ (and the emulator's own MAVLink server) import
pymavlink, and link/ uses only the generated codec, never mavutil."""

from __future__ import annotations

import ast
from pathlib import Path

import antx_offboard

PACKAGE = Path(antx_offboard.__file__).resolve().parent
ALLOWED = ("link", "emulator")


def _pymavlink_imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [a.name for a in node.names if a.name.split(".")[0] == "pymavlink"]
        elif (isinstance(node, ast.ImportFrom) and node.module and node.level == 0
              and node.module.split(".")[0] == "pymavlink"):
            found += [f"{node.module}.{a.name}" for a in node.names]
    return found


def test_only_link_and_emulator_import_pymavlink() -> None:
    offenders = {
        str(p.relative_to(PACKAGE)): imports
        for p in sorted(PACKAGE.rglob("*.py"))
        if p.relative_to(PACKAGE).parts[0] not in ALLOWED
        and (imports := _pymavlink_imports(p))
    }
    assert offenders == {}, f"pymavlink imported outside link/ and emulator/: {offenders}"


def test_link_uses_only_the_generated_v20_common_codec() -> None:
    for p in sorted((PACKAGE / "link").rglob("*.py")):
        for name in _pymavlink_imports(p):
            assert name == "pymavlink.dialects.v20.common", f"{p.name} imports {name}"

"""``antx-offboard`` entry point.

Each subcommand lives in ``antx_offboard/commands/<name>.py`` with ``register(subparsers)``
that adds its parser and sets ``func(args) -> int``. The CLI builds config objects; the
packages below never see argv. Every ``AntxError`` is printed as one line, exit non-zero.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
import warnings
from typing import Any, NoReturn, Sequence

from . import __version__
from .errors import AntxError, AntxWarning

__all__ = ["main", "build_parser"]

#: Subcommand modules in help order; a module that does not exist yet is simply not offered.
COMMANDS = ("fly", "serve", "emulate", "experiments", "log", "identify", "analyze")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        # argparse's own usage errors: keep them one line and exit 2.
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The whole CLI; with ``argv`` naming a command module (its first word: the top level has
    no option that takes a value), that module's commands alone (a command another module
    registers, serve's ``status`` and ``select``: all of them). Each command module imports what
    its command needs (analyze: numpy and python-control...), and a flight starts several CLI
    processes: importing all of them was ~0.25 s of CPU each."""
    parser = _Parser(
        prog="antx-offboard",
        description="NDI offboard controller, identification experiments and analysis for PX4 quadrotors.",
    )
    parser.add_argument("--version", action="version", version=f"antx-offboard {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    words = list(argv or ())
    first = next((a for a in words if not a.startswith("-")), None)
    if first is not None and {"-h", "--help"} & set(words[:words.index(first)]):
        first = None                     # `antx-offboard -h fly`: the top level's help, in full
    for name in (first,) if first in COMMANDS else COMMANDS:
        modname = f"{__package__}.commands.{name}"
        if importlib.util.find_spec(modname) is None:
            continue
        importlib.import_module(modname).register(sub)
    return parser


def _show_warning(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                  file: Any = None, line: str | None = None) -> None:
    """Our warnings as one line on stderr; any other warning as Python prints it."""
    if issubclass(category, AntxWarning):
        print(f"antx-offboard: warning: {message}", file=file or sys.stderr)
    else:
        _python_show_warning(message, category, filename, lineno, file, line)


_python_show_warning = warnings.showwarning


def main(argv: Sequence[str] | None = None) -> int:
    with warnings.catch_warnings():  # restores showwarning on the way out
        warnings.showwarning = _show_warning
        return _main(argv)


def _main(argv: Sequence[str] | None) -> int:
    parser = build_parser(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args.func(args) or 0)
    except AntxError as exc:
        print(f"antx-offboard: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("antx-offboard: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

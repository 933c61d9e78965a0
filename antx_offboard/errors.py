"""Exception hierarchy. The CLI prints each of these as one line and exits non-zero."""

from __future__ import annotations

__all__ = ["AntxError", "AntxWarning", "ConfigError", "LinkError", "LogError", "UsageError"]


class AntxError(Exception):
    """Base of every error the CLI reports as a single line (no traceback)."""

    exit_code = 2


class ConfigError(AntxError):
    """A config, model or experiment file is missing, malformed or out of range.

    The message names the file and the dotted field path.
    """

    @classmethod
    def at(cls, file: object, field: str, problem: str) -> "ConfigError":
        where = f"{file}: " if file else ""
        return cls(f"{where}{field}: {problem}" if field else f"{where}{problem}")


class LinkError(AntxError):
    """A connection string is invalid or the link could not be opened / was lost."""

    exit_code = 3


class LogError(AntxError):
    """A flight log is missing, not MCAP, empty or unreadable."""

    exit_code = 4


class UsageError(AntxError):
    """A command-line argument is invalid."""


class AntxWarning(UserWarning):
    """Base of the warnings the CLI prints as one line (``antx-offboard: warning: ...``)."""

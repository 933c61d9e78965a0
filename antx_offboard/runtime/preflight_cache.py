"""The pre-flight analysis's results, kept between flights (shell: files, environment).

``analysis.preflight`` is a pure function of the model, the controller configuration, the
output stage and the rate, and of the code and libraries that compute it. Importing
python-control and computing the margins is 1-2 s of CPU at the start of every NDI flight here
(several seconds on a companion computer), and it gives the same answer for the same inputs.
A result is stored under a key of all of them:

- the model and the controller configuration (their ``repr``: frozen dataclasses of plain
  values, every float written exactly), the stage and the rate;
- the source of this package (every ``.py`` file of ``antx_offboard``: any code change is a
  new key, so a result never outlives the code that computed it);
- the installed versions of python-control, scipy and numpy.

Anything else changes nothing in the result. Where: ``$ANTX_OFFBOARD_CACHE``, else
``$XDG_CACHE_HOME/antx-offboard``, else ``~/.cache/antx-offboard``; one JSON file per key under
``preflight/``. Best effort: a missing, unreadable, corrupt or unwritable cache means the
analysis runs, never an error; a cached refusal refuses as a computed one does.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from dataclasses import asdict
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = ["cache_dir", "load", "preflight_key", "store"]

_FORMAT = 1
_LIBRARIES = ("control", "scipy", "numpy")
_source_digest: str | None = None


def cache_dir() -> Path:
    """The cache's directory (``preflight/`` under it holds the results)."""
    env = os.environ.get("ANTX_OFFBOARD_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "antx-offboard"


def _package_source() -> str:
    """sha256 of every ``.py`` file of the package (names and bytes), once per process."""
    global _source_digest
    if _source_digest is None:
        root = Path(__file__).resolve().parent.parent
        h = hashlib.sha256()
        for p in sorted(root.rglob("*.py")):
            h.update(p.relative_to(root).as_posix().encode())
            h.update(b"\0")
            h.update(p.read_bytes())
            h.update(b"\0")
        _source_digest = h.hexdigest()
    return _source_digest


def _versions() -> str:
    out = []
    for name in _LIBRARIES:
        try:
            out.append(f"{name}={metadata.version(name)}")
        except metadata.PackageNotFoundError:
            out.append(f"{name}=none")
    return ",".join(out)


def preflight_key(model: Any, controller_config: Any, output: str, rate_hz: float) -> str:
    """The key of one analysis: hex sha256 of everything its result depends on."""
    h = hashlib.sha256()
    for part in (f"format={_FORMAT}", repr(model), repr(controller_config), output, repr(float(rate_hz)),
                 _package_source(), _versions()):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()


def _path(key: str) -> Path:
    return cache_dir() / "preflight" / f"{key}.json"


def load(key: str) -> dict[str, Any] | None:
    """The stored result of ``key`` (the result dataclass's fields, by name), or None."""
    try:
        doc = json.loads(_path(key).read_text())
        if doc.get("format") != _FORMAT or doc.get("key") != key or not isinstance(doc["result"], dict):
            return None
        return doc["result"]
    except (OSError, ValueError, TypeError, KeyError, AttributeError):
        return None


def store(key: str, result: Any) -> bool:
    """Keep ``result`` (a dataclass of JSON values; NaN allowed) under ``key``; False if the
    cache cannot be written (nothing else happens)."""
    path = _path(key)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        body = json.dumps({"format": _FORMAT, "key": key, "result": asdict(result)})
        # atomic: a concurrent flight reads the old file or the new one, never half of one
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".json")
        try:
            with os.fdopen(fd, "w") as f:
                f.write(body)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except (OSError, TypeError, ValueError):
        return False
    return True

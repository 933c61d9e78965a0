"""The bundled emulator for the benchmarks, started by the one launcher the daemon uses.

``runtime.embedded.EmbeddedEmulator`` is asyncio code (``fly`` without ``--connect`` awaits it);
the bench is plain threads and blocking sockets. :class:`BenchEmulator` runs the launcher on an
event loop of its own thread and, after the ready line, keeps reading the emulator's stdout (its
JSON lines: ``stats`` at exit) and stderr, so neither pipe can fill up and stall the emulator.
"""

from __future__ import annotations

import asyncio
import json
import os
import socket
import threading
from pathlib import Path
from typing import Any, Self

from antx_offboard.runtime.embedded import EmbeddedEmulator

__all__ = ["BenchEmulator", "free_port"]

ROOT = Path(__file__).resolve().parent.parent


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A port on 127.0.0.1 that was free a moment ago (UDP by default)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _this_checkout_first() -> None:
    # the child runs ``python -m antx_offboard``: make it this checkout's package, as the bench's
    # own processes are (run.py puts ROOT on sys.path), not whatever else is installed
    path = os.environ.get("PYTHONPATH", "")
    if str(ROOT) not in path.split(os.pathsep):
        os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), path) if p)


class BenchEmulator:
    """``antx-offboard emulate`` on fresh ports: the offboard link sends to ``client_port``.

    Parameters
    ----------
    rate_hz : float
        Physics rate [Hz].
    lockstep : bool
        ``--lockstep``: the simulated clock waits for the controller's answers.
    client_port : int or None
        UDP port on 127.0.0.1 the offboard link sends to (the client's); None = a free one.
    extra : tuple of str
        More ``emulate`` arguments.
    ready_timeout_s : float
        How long to wait for the ready line [s].

    Use as a context manager, or ``start()`` / ``stop()``. After ``start()``: ``ready`` (the
    ready line), ``port`` (the emulator's own offboard port), ``pid``; after ``stop()``:
    ``lines()`` (every JSON object it printed) and ``stderr``.
    """

    def __init__(self, rate_hz: float, lockstep: bool = False, client_port: int | None = None,
                 extra: tuple[str, ...] = (), seed: int = 1, ready_timeout_s: float = 30.0) -> None:
        self.client_port = client_port or free_port()
        self.gcs_port = free_port()          # a GCS port nobody listens on (never 14550)
        args = ["--rate", f"{rate_hz:g}", "--seed", str(seed),
                "--offboard-port", str(self.client_port), "--bind-offboard-port", "0",
                "--gcs-port", str(self.gcs_port), "--bind-gcs-port", "0", *extra]
        if lockstep:
            args.append("--lockstep")
        self._emu = EmbeddedEmulator(tuple(args), ready_timeout_s=ready_timeout_s)
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name="bench-emulator",
                                        daemon=True)
        self._lines: list[dict[str, Any]] = []
        self._err: list[bytes] = []
        self._readers: list[asyncio.Task] = []
        self.ready: dict[str, Any] = {}
        self.port = 0
        self.pid = 0
        self.returncode: int | None = None

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> Self:
        """Launch and wait for the ready line (raises ``LinkError`` if it never comes)."""
        _this_checkout_first()
        self._thread.start()
        try:
            self._call(self._start())
        except BaseException:
            self._close_loop()
            raise
        return self

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGINT (then SIGKILL after ``timeout_s``), read what it printed until its pipes close."""
        if not self._thread.is_alive():
            return self.returncode
        try:
            self.returncode = self._call(self._stop(timeout_s))
        finally:
            self._close_loop()
        return self.returncode

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def lines(self) -> list[dict[str, Any]]:
        """The JSON objects the emulator printed so far (ready line first)."""
        return list(self._lines)

    @property
    def stderr(self) -> str:
        return b"".join(self._err).decode(errors="replace")

    # ------------------------------------------------------------------ on the loop thread

    def _call(self, coro: Any) -> Any:
        return asyncio.run_coroutine_threadsafe(coro, self._loop).result()

    def _close_loop(self) -> None:
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(5.0)
        if not self._thread.is_alive():
            self._loop.close()

    async def _start(self) -> None:
        self.ready = await self._emu.start()
        self._lines.append(self.ready)
        off = self.ready.get("offboard")
        self.port = int(off["bind"][1]) if isinstance(off, dict) else 0
        proc = self._emu.proc
        assert proc is not None and proc.stdout is not None and proc.stderr is not None
        self.pid = proc.pid
        self._readers = [asyncio.ensure_future(self._read_lines(proc.stdout)),
                         asyncio.ensure_future(self._read_err(proc.stderr))]

    async def _stop(self, timeout_s: float) -> int | None:
        rc = await self._emu.stop(timeout_s)
        if self._readers:
            _done, pending = await asyncio.wait(self._readers, timeout=3.0)
            for t in pending:
                t.cancel()
        return rc

    async def _read_lines(self, stream: asyncio.StreamReader) -> None:
        # chunks, not readline(): a long stats line must not hit the stream's line limit
        buf = b""
        while chunk := await stream.read(65536):
            *done, buf = (buf + chunk).split(b"\n")
            self._add(done)
        self._add([buf])

    def _add(self, lines: list[bytes]) -> None:
        for line in lines:
            try:
                msg = json.loads(line)
            except ValueError:
                continue
            if isinstance(msg, dict):
                self._lines.append(msg)

    async def _read_err(self, stream: asyncio.StreamReader) -> None:
        while chunk := await stream.read(65536):
            self._err.append(chunk)

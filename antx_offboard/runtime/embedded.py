"""The bundled emulator as a child process (``fly`` without ``--connect``, tests, bench).

The one launcher of ``python -m antx_offboard emulate``: it builds the command line, starts the
child in its own session, waits for its ``ready`` JSON line and stops it with SIGINT (SIGKILL
after a time-out). Ports: ``offboard_port`` / ``gcs_port`` are where the emulator's two links
*send* (``None``: the emulator's own defaults, PX4 SITL's 14540 / 14550, unless ``args`` names
them); ``bind_offboard_port`` / ``bind_gcs_port`` are where they listen (``0``: a free port the
ready line reports). Tests pass free ports for both links so they never reach a developer's GCS.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import sys
from dataclasses import dataclass
from typing import Any

from ..errors import LinkError

__all__ = ["EmbeddedEmulator", "emulate_command"]


def emulate_command(*args: str, offboard_port: int | None = None, gcs_port: int | None = None,
                    bind_offboard_port: int | None = None, bind_gcs_port: int | None = None) -> list[str]:
    """The argv of ``python -m antx_offboard emulate`` with the given ports, then ``args``."""
    ports: list[str] = []
    for flag, value in (("--offboard-port", offboard_port), ("--gcs-port", gcs_port),
                        ("--bind-offboard-port", bind_offboard_port), ("--bind-gcs-port", bind_gcs_port)):
        if value is not None:
            ports += [flag, str(value)]
    return [sys.executable, "-m", "antx_offboard", "emulate", *ports, *args]


@dataclass
class EmbeddedEmulator:
    """Start ``python -m antx_offboard emulate`` and wait for its ``ready`` JSON line.

    ``stdin=True`` opens a pipe to the child's stdin (for ``--control-stdin``); otherwise it
    reads /dev/null.
    """

    args: tuple[str, ...]
    ready_timeout_s: float = 30.0
    proc: asyncio.subprocess.Process | None = None
    ready: dict | None = None
    offboard_port: int | None = None
    gcs_port: int | None = None
    bind_offboard_port: int | None = None
    bind_gcs_port: int | None = None
    stdin: bool = False

    def command(self) -> list[str]:
        """The child's argv."""
        return emulate_command(*self.args, offboard_port=self.offboard_port, gcs_port=self.gcs_port,
                               bind_offboard_port=self.bind_offboard_port, bind_gcs_port=self.bind_gcs_port)

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    def bound_port(self, link: str) -> int:
        """The UDP port the emulator's ``link`` (``"offboard"`` or ``"gcs"``) listens on (after start)."""
        if self.ready is None:
            raise LinkError("bundled emulator not started")
        return int(self.ready[link]["bind"][1])

    async def start(self) -> dict:
        """Start the child and wait for its ready line (:meth:`spawn` then :meth:`wait_ready`)."""
        await self.spawn()
        return await self.wait_ready()

    async def spawn(self) -> None:
        """Start the child; it boots while the caller does other work (``wait_ready`` next)."""
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = await asyncio.create_subprocess_exec(
            *self.command(), stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
            stdin=asyncio.subprocess.PIPE if self.stdin else asyncio.subprocess.DEVNULL, env=env,
            start_new_session=True,
        )

    async def wait_ready(self) -> dict:
        """The child's ready line (LinkError if it exits first or takes ``ready_timeout_s``)."""
        assert self.proc is not None and self.proc.stdout is not None, "spawn() first"
        try:
            while True:
                line = await asyncio.wait_for(self.proc.stdout.readline(), self.ready_timeout_s)
                if not line:
                    err = b""
                    if self.proc.stderr is not None:
                        err = await self.proc.stderr.read()
                    last = err.decode(errors="replace").strip().splitlines()[-1:] or ["no output"]
                    raise LinkError(f"bundled emulator exited before it was ready: {last[0]}")
                try:
                    msg = json.loads(line)
                except ValueError:
                    continue
                if isinstance(msg, dict) and msg.get("event") == "ready":
                    self.ready = msg
                    return msg
        except TimeoutError:
            await self.stop()
            raise LinkError(f"bundled emulator not ready within {self.ready_timeout_s:g} s") from None

    async def send_line(self, line: str) -> None:
        """Write one line to the child's stdin (``stdin=True``)."""
        assert self.proc is not None and self.proc.stdin is not None, "started with stdin=True"
        self.proc.stdin.write(line.rstrip("\n").encode() + b"\n")
        await self.proc.stdin.drain()

    async def read_json(self, timeout_s: float = 10.0) -> Any:
        """The next JSON line on the child's stdout (non-JSON lines skipped); LinkError at EOF."""
        assert self.proc is not None and self.proc.stdout is not None
        while True:
            line = await asyncio.wait_for(self.proc.stdout.readline(), timeout_s)
            if not line:
                raise LinkError("bundled emulator closed its stdout")
            try:
                return json.loads(line)
            except ValueError:
                continue

    async def wait(self, timeout_s: float = 10.0) -> tuple[int, str, str]:
        """Wait for the child to exit by itself: (return code, rest of stdout, stderr)."""
        assert self.proc is not None
        out, err = await asyncio.wait_for(self.proc.communicate(), timeout_s)
        return self.proc.returncode, out.decode(errors="replace"), err.decode(errors="replace")

    async def stop(self, timeout_s: float = 5.0, sig: int = signal.SIGINT) -> int | None:
        p = self.proc
        if p is None or p.returncode is not None:
            return None if p is None else p.returncode
        try:
            p.send_signal(sig)
        except ProcessLookupError:
            return p.returncode
        try:
            return await asyncio.wait_for(p.wait(), timeout_s)
        except TimeoutError:
            p.kill()
            return await p.wait()

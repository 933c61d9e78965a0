"""The bundled emulator as a child process on free ports (``fly`` without ``--connect``)."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import sys
from dataclasses import dataclass

from ..errors import LinkError

__all__ = ["EmbeddedEmulator"]


@dataclass
class EmbeddedEmulator:
    """Start ``python -m antx_offboard emulate`` and wait for its ``ready`` JSON line."""

    args: tuple[str, ...]
    ready_timeout_s: float = 30.0
    proc: asyncio.subprocess.Process | None = None
    ready: dict | None = None

    async def start(self) -> dict:
        cmd = [sys.executable, "-m", "antx_offboard", "emulate", *self.args]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = await asyncio.create_subprocess_exec(
            *cmd, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
            stdin=asyncio.subprocess.DEVNULL, env=env, start_new_session=True,
        )
        assert self.proc.stdout is not None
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
        except asyncio.TimeoutError:
            await self.stop()
            raise LinkError(f"bundled emulator not ready within {self.ready_timeout_s:g} s") from None

    async def stop(self, timeout_s: float = 5.0) -> int | None:
        p = self.proc
        if p is None or p.returncode is not None:
            return None if p is None else p.returncode
        try:
            p.send_signal(signal.SIGINT)
        except ProcessLookupError:
            return p.returncode
        try:
            return await asyncio.wait_for(p.wait(), timeout_s)
        except asyncio.TimeoutError:
            p.kill()
            return await p.wait()

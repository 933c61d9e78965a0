"""systemd's notify protocol (sd_notify(3)) for ``Type=notify`` services, with a guarded watchdog.

The protocol is a few lines: send newline-separated ``KEY=VALUE`` assignments as one datagram
to the AF_UNIX socket named by ``$NOTIFY_SOCKET`` (a path, or ``@name`` for the abstract
namespace). Written here rather than pulling in a package for it. The watchdog interval comes
from ``$WATCHDOG_USEC`` (and applies only if ``$WATCHDOG_PID`` is unset or ours), as
sd_watchdog_enabled(3) does.

Outside systemd (no ``$NOTIFY_SOCKET``) every call is a no-op, so ``fly`` and the tests run the
same code.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Callable, Mapping

__all__ = ["Notifier", "WatchdogGate"]


class Notifier:
    """Sends sd_notify messages; a no-op when not started by systemd."""

    def __init__(self, env: Mapping[str, str] | None = None) -> None:
        env = os.environ if env is None else env
        addr = env.get("NOTIFY_SOCKET", "")
        self._addr: str | bytes | None = None
        if addr.startswith("@"):
            self._addr = b"\0" + addr[1:].encode()
        elif addr.startswith("/"):
            self._addr = addr
        self._sock: socket.socket | None = None
        if self._addr is not None:
            # non-blocking: a full receive queue drops the message (counted as not sent) rather
            # than stalling the event loop that sends it
            self._sock = socket.socket(socket.AF_UNIX,
                                       socket.SOCK_DGRAM | socket.SOCK_CLOEXEC | socket.SOCK_NONBLOCK)
        self.watchdog_s = _watchdog_interval(env)

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def notify(self, **fields: str | int) -> bool:
        """Send ``KEY=VALUE`` lines (``notify(READY=1, STATUS="...")``); False if not sent."""
        if self._sock is None or self._addr is None:
            return False
        msg = "\n".join(f"{k}={_one_line(v)}" for k, v in fields.items()).encode()
        try:
            self._sock.sendto(msg, self._addr)
        except OSError:
            # systemd gone (or the socket full): the service keeps flying; the watchdog, if
            # any, will tell systemd the rest.
            return False
        return True

    def ready(self, status: str = "") -> bool:
        return self.notify(READY=1, STATUS=status) if status else self.notify(READY=1)

    def status(self, status: str) -> bool:
        return self.notify(STATUS=status)

    def stopping(self, status: str = "") -> bool:
        return self.notify(STOPPING=1, STATUS=status) if status else self.notify(STOPPING=1)

    def watchdog(self) -> bool:
        return self.notify(WATCHDOG=1)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


class WatchdogGate:
    """Feeds the watchdog only while every health check passes.

    ``poll(now)`` is called from the control loop's own task. It sends ``WATCHDOG=1`` at
    half the configured interval (as systemd recommends), and only if ``healthy(now)`` holds:
    the caller's check says the loop ticked recently and the link is alive. A hung loop stops
    calling ``poll``; a loop that runs with a dead link calls it but does not feed. Either way,
    systemd restarts the service after ``WatchdogSec``.
    """

    def __init__(self, notifier: Notifier, healthy: Callable[[float], bool]) -> None:
        self.notifier = notifier
        self.healthy = healthy
        self.period_s = notifier.watchdog_s / 2.0 if notifier.watchdog_s else None
        self._next = float("-inf")
        self.fed = 0

    def poll(self, now: float) -> bool:
        if self.period_s is None or now < self._next:
            return False
        if not self.healthy(now):
            return False
        self._next = now + self.period_s
        if self.notifier.watchdog():
            self.fed += 1
            return True
        return False


def _watchdog_interval(env: Mapping[str, str]) -> float | None:
    usec = env.get("WATCHDOG_USEC")
    if not usec:
        return None
    pid = env.get("WATCHDOG_PID")
    if pid and pid.isdigit() and int(pid) != os.getpid():
        return None
    try:
        v = int(usec)
    except ValueError:
        return None
    return v / 1e6 if v > 0 else None


def _one_line(v: str | int) -> str:
    return str(v).replace("\n", " ")

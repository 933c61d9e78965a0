"""Shared fixtures of the test suite, and the guard that no test reaches UDP 14540 or 14550.

- ``free_port``: a factory of free localhost UDP ports (never PX4's 14540 / 14550), for both
  emulator links (the MAVLink vehicle link and the ground-station link).
- ``emulator_ports``: one ``(offboard_port, gcs_port)`` pair of such ports.
- ``doublet_u_flight``: the catalogue's doublet_u flown once by the real daemon against the
  bundled emulator (lockstep, rates stage, landing), shared by tests/test_fly_e2e.py and
  tests/test_log_cli_e2e.py (their tests using it are one xdist group: one worker flies it).
- The session guard: when the run can bind UDP 14540 and 14550 (on 0.0.0.0: every local
  address), it holds them for the whole session and fails the session if a datagram arrived
  from this run (the session or a descendant: a test vehicle would show up in a developer's
  ground station; a sender that cannot be told counts as this run's). Datagrams from other
  processes on the machine are reported, not failed. A port already in use (a GCS is open) is
  skipped silently. Under pytest-xdist the controller process holds the ports.

Helpers (importable modules next to this file): ``e2e`` (the real ``fly`` / ``emulate`` as
processes), ``mav_client`` (a pymavlink client and lockstep test client), ``flightlog_fixtures``
(synthetic flight logs).
"""

from __future__ import annotations

import os
import select
import shutil
import socket
import tempfile
import threading
from collections.abc import Callable
from typing import Any

import pytest

# The pre-flight analysis's cache (runtime/preflight_cache.py) of this run only: hermetic, and
# shared by the xdist workers and every flight they start (inherited environment). Set before
# e2e is imported: its ENV copies the environment.
_OWN_CACHE = "ANTX_OFFBOARD_CACHE" not in os.environ
if _OWN_CACHE:
    os.environ["ANTX_OFFBOARD_CACHE"] = tempfile.mkdtemp(prefix="antx-test-cache-")

# Bytecode for the processes the tests start (fly's daemon, emulator and log writer, the CLI).
# Where PYTHONDONTWRITEBYTECODE is set (this machine's environment sets it), each of them
# compiled the package from source: 0.2-0.35 s of CPU per flight process. Python's own
# __pycache__ (gitignored), timestamp-checked as always.
os.environ.pop("PYTHONDONTWRITEBYTECODE", None)

from e2e import PX4_PORTS, FlyResult, free_udp_port, run_fly

_GUARD_KEY = pytest.StashKey["_UdpGuard"]()


class _UdpGuard:
    """Hold UDP 14540 / 14550 (those free to bind) and note who sends there: a reader thread looks
    up the sending socket's process when a new source port appears, while it still exists. A
    sender that is this session or a descendant (an xdist worker, a test's emulator) is a test
    bug; anything else on the machine (another run, a bench) is reported but not ours."""

    def __init__(self) -> None:
        self.socks: list[socket.socket] = []
        for port in PX4_PORTS:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
                s.bind(("0.0.0.0", port))
            except OSError:  # in use: a developer's GCS or PX4 SITL; nothing to guard on this port
                s.close()
                continue
            self.socks.append(s)
        #: (guarded port, source address) -> [datagrams, owner pid or None, ours, command line]
        self.senders: dict[tuple[int, tuple[str, int]], list[Any]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="udp-guard", daemon=True)
        if self.socks:
            self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _w, _x = select.select(self.socks, [], [], 0.2)
            for s in ready:
                try:
                    _data, addr = s.recvfrom(65536)
                except OSError:
                    continue
                key = (s.getsockname()[1], addr)
                if key in self.senders:
                    self.senders[key][0] += 1
                else:
                    self.senders[key] = [1, *_owner(addr[1])]

    def close(self) -> list[list[Any]]:
        """Stop; the senders that are this session's, as [port, address, count, pid, command]."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
        for s in self.socks:
            s.close()
        return [[port, addr, n, pid, cmd, ours] for (port, addr), (n, pid, ours, cmd) in self.senders.items()]


def _owner(src_port: int) -> tuple[int | None, bool, str]:
    """(pid, is this session or a descendant, command line) of the UDP socket bound to ``src_port``;
    (None, True, "?") when it cannot be told (counted as ours: fail rather than miss a leak)."""
    try:
        import psutil
    except ImportError:
        return None, True, "?"
    try:
        for c in psutil.net_connections(kind="udp4"):
            if c.laddr and c.laddr[1] == src_port and c.pid:
                proc = psutil.Process(c.pid)
                ours = any(p.pid == os.getpid() for p in [proc, *proc.parents()])
                return c.pid, ours, " ".join(proc.cmdline())[:120]
    except (psutil.Error, OSError):
        pass
    return None, True, "?"


@pytest.fixture
def free_port() -> Callable[[], int]:
    """``free_port()`` -> a free localhost UDP port, never 14540 / 14550."""
    return free_udp_port


@pytest.fixture
def emulator_ports() -> tuple[int, int]:
    """(offboard_port, gcs_port): where an emulator's two links send, both free."""
    return free_udp_port(), free_udp_port()


#: the xdist group of the tests that use ``doublet_u_flight``
DOUBLET_U_GROUP = "doublet_u_flight"


@pytest.fixture(scope="session")
def doublet_u_flight(tmp_path_factory) -> FlyResult:
    """``fly --experiment doublet_u --lockstep --output rates --land`` (bundled emulator)."""
    r = run_fly("--experiment", "doublet_u", "--lockstep", "--output", "rates", "--land",
                log_dir=tmp_path_factory.mktemp("doublet_u"), timeout_s=240)
    assert r.returncode == 0, (r.summary, r.stderr[-2000:])
    return r


#: modules flown first, longest first: under pytest-xdist a module-long group (one worker flies
#: its flights) that starts late is the run's critical path
_FIRST = ("test_ident_flights.py", "test_ident_sih_loop.py", "test_fly_e2e.py", "test_log_cli_e2e.py",
          "test_not_antx.py", "test_emulator_mavsdk.py")


def pytest_collection_modifyitems(session: pytest.Session, config: pytest.Config, items: list[pytest.Item]) -> None:
    rank = {name: i for i, name in enumerate(_FIRST)}
    items.sort(key=lambda it: rank.get(it.path.name, len(_FIRST)))   # stable: the rest keep their order


def _is_xdist_worker(config: pytest.Config) -> bool:
    return hasattr(config, "workerinput")


def pytest_configure(config: pytest.Config) -> None:
    if not _is_xdist_worker(config):
        config.stash[_GUARD_KEY] = _UdpGuard()


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    if _OWN_CACHE and not _is_xdist_worker(session.config):
        shutil.rmtree(os.environ["ANTX_OFFBOARD_CACHE"], ignore_errors=True)
    guard = session.config.stash.get(_GUARD_KEY, None)
    if guard is None:
        return
    del session.config.stash[_GUARD_KEY]
    senders = guard.close()
    if not senders:
        return
    tr = session.config.pluginmanager.get_plugin("terminalreporter")
    ours = [x for x in senders if x[5]]
    for port, addr, n, pid, cmd, mine in senders:
        line = (f"UDP guard: {n} datagram(s) {addr[0]}:{addr[1]} -> {port} from "
                f"{'another process' if not mine else 'this test run' if pid else 'a socket already closed'}"
                f" (pid {pid}: {cmd})")
        if tr is not None:
            tr.write_sep("=" if mine else "-", line, red=mine, yellow=not mine, bold=mine)
    if ours:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED

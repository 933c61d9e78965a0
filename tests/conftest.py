"""Shared fixtures of the test suite, and the guard that no test reaches UDP 14540 or 14550.

- ``free_port``: a factory of free localhost UDP ports (never PX4's 14540 / 14550), for both
  emulator links (the MAVLink vehicle link and the ground-station link).
- ``emulator_ports``: one ``(offboard_port, gcs_port)`` pair of such ports.
- ``doublet_u_flight``: the catalogue's doublet_u flown once by the real daemon against the
  bundled emulator (lockstep, rates stage, landing), shared by tests/test_fly_e2e.py and
  tests/test_log_cli_e2e.py (their tests using it are one xdist group: one worker flies it).
- The session guard: when the run can bind UDP 14540 and 14550 (on 0.0.0.0: every local
  address), it holds them for the whole session and fails the session if any datagram arrived
  (a test vehicle would show up in a developer's ground station). A port already in use (a GCS
  is open) is skipped silently. Under pytest-xdist the controller process holds the ports.

Helpers (importable modules next to this file): ``e2e`` (the real ``fly`` / ``emulate`` as
processes), ``mav_client`` (a pymavlink client and lockstep test client), ``flightlog_fixtures``
(synthetic flight logs).
"""

from __future__ import annotations

import socket
from collections.abc import Callable

import pytest
from e2e import PX4_PORTS, FlyResult, free_udp_port, run_fly

_GUARD_KEY = pytest.StashKey[list[socket.socket]]()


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
    if _is_xdist_worker(config):
        return
    socks = []
    for port in PX4_PORTS:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            s.bind(("0.0.0.0", port))
        except OSError:  # in use: a developer's GCS or PX4 SITL; nothing to guard on this port
            s.close()
            continue
        s.setblocking(False)
        socks.append(s)
    config.stash[_GUARD_KEY] = socks


def _drain(s: socket.socket) -> list[tuple[int, tuple[str, int]]]:
    got = []
    while True:
        try:
            data, addr = s.recvfrom(65536)
        except (BlockingIOError, InterruptedError):
            return got
        got.append((len(data), addr))


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    socks = session.config.stash.get(_GUARD_KEY, [])
    hits = []
    for s in socks:
        port = s.getsockname()[1]
        hits += [(port, n, addr) for n, addr in _drain(s)]
        s.close()
    session.config.stash[_GUARD_KEY] = []
    if hits:
        tr = session.config.pluginmanager.get_plugin("terminalreporter")
        senders = sorted({f"{a[0]}:{a[1]} -> {p}" for p, _n, a in hits})
        msg = (f"UDP guard: {len(hits)} datagram(s) reached PX4's ports during the tests "
               f"(a test used the emulator's default ports): {', '.join(senders[:5])}")
        if tr is not None:
            tr.write_sep("=", msg, red=True, bold=True)
        session.exitstatus = pytest.ExitCode.TESTS_FAILED

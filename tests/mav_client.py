"""A small pymavlink UDP client for the emulator's tests (a test helper, not for flight code).

``MavClient`` binds a free localhost port, collects every message it receives (reader thread)
and can act as a lockstep controller: ``responder(msg) -> [messages]`` is called in the reader
thread for each message and whatever it returns is sent at once (e.g. one setpoint per
ATTITUDE). Waiting is always on a condition with a time-out, never a sleep.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

__all__ = ["LockstepClient", "MavClient", "command_long"]

M = mavlink2


class MavClient:
    def __init__(self, sysid: int = 1, compid: int = 191, name: str = "client", port: int = 0) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.2)
        self.port: int = self.sock.getsockname()[1]
        self.name = name
        self.mav = M.MAVLink(None, sysid, compid)
        self.parser = M.MAVLink(None, 0, 0)
        self.parser.robust_parsing = True
        self.remote: tuple[str, int] | None = None
        self.msgs: list[Any] = []
        self.cond = threading.Condition()
        self.responder: Callable[[Any], Iterable[Any] | None] | None = None
        self.responder_error: BaseException | None = None
        self._stop = False
        self._thread = threading.Thread(target=self._read, name=f"mavclient-{name}", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ io

    def connect(self, port: int, host: str = "127.0.0.1") -> MavClient:
        self.remote = (host, port)
        return self

    def send(self, msg: Any) -> None:
        assert self.remote is not None, "connect() first"
        self.sock.sendto(msg.pack(self.mav), self.remote)
        self.mav.seq = (self.mav.seq + 1) % 256

    def send_raw(self, data: bytes) -> None:
        assert self.remote is not None
        self.sock.sendto(data, self.remote)

    def _read(self) -> None:
        while not self._stop:
            try:
                data, addr = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            if self.remote is None:
                self.remote = addr
            msgs = [m for m in (self.parser.parse_buffer(data) or []) if m.get_msgId() >= 0]
            if not msgs:
                continue
            for m in msgs:
                m._recv_wall = time.monotonic()
            with self.cond:
                self.msgs.extend(msgs)
                self.cond.notify_all()
            resp = self.responder
            if resp is not None:
                for m in msgs:
                    try:
                        out = resp(m)
                        for o in out or ():
                            self.send(o)
                    except BaseException as exc:  # noqa: BLE001 - reported to the test
                        self.responder_error = exc

    def close(self) -> None:
        self._stop = True
        self._thread.join(2.0)
        self.sock.close()

    def __enter__(self) -> MavClient:  # noqa: PYI034
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ waiting

    def mark(self) -> int:
        with self.cond:
            return len(self.msgs)

    def wait(self, pred: Callable[[Any], bool], timeout: float = 5.0, since: int | None = None,
             what: str = "message") -> Any:
        """First message (at or after index ``since``) satisfying ``pred``; TimeoutError if none."""
        deadline = time.monotonic() + timeout
        with self.cond:
            i = len(self.msgs) if since is None else since
            while True:
                while i < len(self.msgs):
                    m = self.msgs[i]
                    i += 1
                    if pred(m):
                        return m
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"{self.name}: no {what} within {timeout} s")
                self.cond.wait(left)

    def wait_type(self, mtype: str, pred: Callable[[Any], bool] = lambda m: True, timeout: float = 5.0,
                  since: int | None = None) -> Any:
        return self.wait(lambda m: m.get_type() == mtype and pred(m), timeout, since, what=mtype)

    def messages(self, mtype: str | None = None, since: int = 0) -> list[Any]:
        with self.cond:
            return [m for m in self.msgs[since:] if mtype is None or m.get_type() == mtype]

    # ------------------------------------------------------------------ commands

    def command(self, cmd: int, *params: float, target: tuple[int, int] = (1, 1), timeout: float = 5.0) -> Any:
        p = list(params) + [0.0] * (7 - len(params))
        since = self.mark()
        self.send(M.MAVLink_command_long_message(target[0], target[1], cmd, 0, *p))
        return self.wait_type("COMMAND_ACK", lambda a: a.command == cmd, timeout, since)

    def set_mode(self, main: int, sub: int = 0, timeout: float = 5.0) -> Any:
        return self.command(M.MAV_CMD_DO_SET_MODE, 1, main, sub, timeout=timeout)

    def arm(self, arm: bool = True, force: bool = False, timeout: float = 5.0) -> Any:
        return self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1 if arm else 0, 21196 if force else 0,
                            timeout=timeout)


class LockstepClient:
    """A lockstep test client (not the NDI law) on a ``MavClient``: answers every ATTITUDE with a setpoint.

    ``policy(ctl) -> message | None`` builds the answer (default: body rates 0, ``thrust``);
    ``at(t_s, msg)`` schedules a message (a command, say) for the first frame at or after
    simulated time ``t_s`` — so a whole flight is a deterministic function of vehicle time.
    ``streaming = False`` stops the setpoint stream (the emulator then free-runs after its
    lockstep time-out). State seen so far: ``t`` (ATTITUDE time), ``z``, ``vz``, ``mode``
    (custom_mode), ``base_mode``, ``armed``, ``status`` (system_status), ``landed_state``.
    """

    def __init__(self, client: MavClient, thrust: float = 0.0) -> None:
        self.client = client
        self.thrust = thrust
        self.rates = (0.0, 0.0, 0.0)
        self.streaming = True
        self.policy: Callable[[LockstepClient], Any] | None = None
        self.t = -1.0
        self.t_ms = 0
        self.z = 0.0
        self.vz = 0.0
        self.p = self.q = self.r = 0.0
        self.mode = -1
        self.base_mode = 0
        self.armed = False
        self.status = -1
        self.landed_state = -1
        self.last_sp_t = -1.0
        self._scheduled: list[tuple[float, Any]] = []
        self._lock = threading.Lock()
        client.responder = self._on_msg

    def at(self, t_s: float, msg: Any) -> None:
        with self._lock:
            self._scheduled.append((t_s, msg))
            self._scheduled.sort(key=lambda e: e[0])

    def setpoint(self) -> Any:
        return M.MAVLink_set_attitude_target_message(self.t_ms, 1, 1, 128, [1.0, 0.0, 0.0, 0.0],
                                                     self.rates[0], self.rates[1], self.rates[2], self.thrust)

    def _on_msg(self, m: Any) -> list[Any]:
        mid = m.get_msgId()
        if mid == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            self.z, self.vz = m.z, m.vz
        elif mid == M.MAVLINK_MSG_ID_HEARTBEAT and m.get_srcComponent() == 1:
            self.mode, self.base_mode, self.status = m.custom_mode, m.base_mode, m.system_status
            self.armed = bool(m.base_mode & 128)
        elif mid == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            self.landed_state = m.landed_state
        if mid != M.MAVLINK_MSG_ID_ATTITUDE:
            return []
        self.t_ms = m.time_boot_ms
        self.t = m.time_boot_ms / 1000.0
        self.p, self.q, self.r = m.rollspeed, m.pitchspeed, m.yawspeed
        out: list[Any] = []
        with self._lock:
            while self._scheduled and self._scheduled[0][0] <= self.t + 1e-9:
                out.append(self._scheduled.pop(0)[1])
        if self.streaming:
            sp = self.policy(self) if self.policy is not None else self.setpoint()
            if sp is not None:
                out.append(sp)
                self.last_sp_t = self.t
        with self.client.cond:
            self.client.cond.notify_all()
        return out

    def wait_until(self, pred: Callable[[LockstepClient], bool], timeout: float = 10.0, what: str = "condition") -> None:
        deadline = time.monotonic() + timeout
        with self.client.cond:
            while not pred(self):
                if self.client.responder_error is not None:
                    raise self.client.responder_error
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"{what} not reached within {timeout} s (t = {self.t:.2f})")
                self.client.cond.wait(min(left, 0.1))

    def wait_sim(self, t_s: float, timeout: float = 20.0) -> None:
        self.wait_until(lambda c: c.t >= t_s, timeout, f"sim time {t_s}")


def command_long(cmd: int, *params: float, target: tuple[int, int] = (1, 1)) -> Any:
    p = list(params) + [0.0] * (7 - len(params))
    return M.MAVLink_command_long_message(target[0], target[1], cmd, 0, *p)


@contextmanager
def emulator_rig(**config: Any) -> Iterator[tuple[LockstepClient, MavClient, Any]]:
    """(lockstep controller on the offboard link, GCS client, EmulatorThread) on free ports.

    ``config``: EmulatorConfig fields (lockstep on and seed 3 unless given). The lockstep
    time-out is the emulator's own (1 s): with 0.3 s, a client thread starved that long on a
    loaded machine let the emulator free-run, and vehicle-time checks (the landing's duration)
    saw its samples late. The controller answers before the emulator's t = 0 frame goes out.
    """
    from antx_offboard.emulator import EmulatorConfig, EmulatorThread

    off = MavClient(name="offboard")
    gcs = MavClient(sysid=255, compid=190, name="gcs")
    streaming = config.pop("streaming", True)       # False: the controller is silent from t = 0
    cfg = EmulatorConfig(**{"lockstep": True, "seed": 3, **config,
                            "offboard_port": off.port, "gcs_port": gcs.port,
                            "bind_offboard_port": 0, "bind_gcs_port": 0})
    ctl = LockstepClient(off)
    ctl.streaming = streaming
    emu = EmulatorThread(cfg).start()
    off.connect(emu.ports["offboard"])
    gcs.connect(emu.ports["gcs"])
    try:
        yield ctl, gcs, emu
    finally:
        emu.stop()
        off.close()
        gcs.close()

"""``antx-offboard serve``: the daemon as a service on the companion computer.

Always connected, always logging, running experiments when the pilot asks for them:

- **Connection**: opens the link, waits for the vehicle's HEARTBEAT and sets up its streams;
  when the vehicle goes silent (no HEARTBEAT for ``link_loss_s``) or restarts (its
  ``time_boot`` goes backwards) the link is closed and opened again with exponential back-off
  (capped at ``backoff_cap_s``). It never arms and never takes off by itself.
- **Holding**: while the vehicle is armed, airborne (EXTENDED_SYS_STATE landed state IN_AIR)
  and not in OFFBOARD, the baseline law streams hold setpoints at the vehicle's current
  position, so that PX4 accepts OFFBOARD at any moment.
- **An experiment** starts when the pilot (RC or ground station) switches to OFFBOARD: the
  selected experiment (``ANTX_EXP``) runs under the daemon's supervisor with every interlock
  and the loss-of-control guard, then the vehicle goes back to the mode it came from (POSCTL,
  ALTCTL, AUTO.LOITER; otherwise AUTO.LOITER). An operator mode change wins at once, as in
  ``fly``: no mode command after it.
- **Logging**: each flight, arm to disarm, is one MCAP in the log directory; after each, the
  oldest logs go beyond ``log.keep_max_mb`` and after ``log.keep_days``.
- **A MAVLink component** (our compid, 191 by default): HEARTBEAT at 1 Hz (the link's
  ONBOARD_CONTROLLER/INVALID), a parameter server (``ANTX_EXP``, ``ANTX_AMP``, ``ANTX_LAW``,
  ``ANTX_OUT``: PARAM_REQUEST_LIST, PARAM_REQUEST_READ by name or index, PARAM_SET, each
  answered by PARAM_VALUE) and STATUSTEXT for each state (``antx: ready doublet_u`` ...).
- **A Unix socket** (0600) speaking JSON lines: ``{"cmd": "status"}`` and
  ``{"cmd": "select", "name": "doublet_w"}`` (``antx-offboard status`` / ``select``).
- **systemd**: READY=1 once connected and idle, STATUS= on each state change, STOPPING=1, and
  the watchdog fed only while the control loop ticked recently and the link is alive.

The flight itself is the daemon's (``runtime.daemon.Daemon``): its tick, supervisor, guard and
hand-back run unchanged; this module decides when a flight starts and ends.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import signal
import time
from collections.abc import Mapping
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from enum import StrEnum
from pathlib import Path
from typing import Any

from ..config import Config
from ..control import HoldPoint, Injection, Reference
from ..errors import AntxError, ConfigError
from ..experiments import Experiment
from ..files import experiment_names, load_experiment
from ..flightlog.live import TeeLog
from ..flightlog.writer import FlightLog, flight_log_path
from ..link.codec import fields_of
from ..link.messages import Attitude, Heartbeat, RawMessage
from ..link.vehicle_link import VehicleLink, signing_from_config
from ..model import Model
from ..params_table import INT32, REAL32, Param, ParamServer
from ..supervisor import Law, Outcome
from ..vocab import MavSeverity, MavState, Px4Mode, mode_name
from .daemon import Daemon, FlyOptions, PreflightRefused, _FlightOver, _Interrupted, _Telemetry
from .sdnotify import Notifier, WatchdogGate
from .stats import LoopStats

__all__ = ["ServeOptions", "Service", "ServiceState", "cleanup_logs", "default_socket_path",
           "request", "serve"]

#: output stages by ANTX_OUT index; laws by ANTX_LAW index
OUTPUTS = ("rates", "torque")
LAWS = (Law.NDI, Law.BASELINE)
#: modes handed back to as "the mode it came from"; any other: AUTO.LOITER
_RETURN_MODES = (Px4Mode.POSCTL, Px4Mode.ALTCTL, Px4Mode.AUTO_LOITER)
#: ANTX_AMP bounds (amplitude scale of the catalogue experiment)
AMP_MIN, AMP_MAX = 0.1, 2.0


class ServiceState(StrEnum):
    CONNECTING = "connecting"
    IDLE = "idle"            # connected, not airborne (or OFFBOARD not ours)
    HOLDING = "holding"      # airborne, streaming baseline hold setpoints, OFFBOARD accepted
    RUNNING = "running"      # OFFBOARD: the experiment flies
    STOPPING = "stopping"


@dataclass(frozen=True)
class ServeOptions:
    config: Config
    model: Model
    model_path: str
    connect: str
    log_dir: Path
    socket_path: Path
    experiment: str = "doublet_u"          # initial selection (catalogue name)
    live: tuple[str, int] | None = None
    lockstep: bool = False
    link_loss_s: float = 3.0               # no HEARTBEAT this long [s]: the vehicle is gone
    backoff_s: float = 0.25                # first reconnect delay [s], doubled up to the cap
    backoff_cap_s: float = 4.0
    display: bool = True
    command_line: str = ""
    notify_env: Mapping[str, str] | None = None   # default os.environ (NOTIFY_SOCKET, WATCHDOG_USEC)


def default_socket_path(log_dir: Path) -> Path:
    """``$XDG_RUNTIME_DIR/antx-offboard.sock`` (systemd: RuntimeDirectory), else in the log dir."""
    run = os.environ.get("XDG_RUNTIME_DIR") or os.environ.get("RUNTIME_DIRECTORY")
    return Path(run) / "antx-offboard.sock" if run else Path(log_dir) / "antx-offboard.sock"


def cleanup_logs(log_dir: Path, keep_max_mb: float, keep_days: float, now_s: float,
                 keep: tuple[Path, ...] = ()) -> list[Path]:
    """Delete ``*.mcap`` in ``log_dir`` older than ``keep_days`` [d] (by mtime, ``now_s`` [s]
    the epoch time), then the oldest until the total is at most ``keep_max_mb`` [MB, 1e6 B].
    0 disables either limit; files in ``keep`` (an open log) stay. Returns the deleted paths."""
    files = []
    for p in Path(log_dir).glob("*.mcap"):
        try:
            st = p.stat()
        except OSError:
            continue
        files.append((st.st_mtime, st.st_size, p))
    files.sort()
    deleted: list[Path] = []
    kept = []
    for mtime, size, p in files:
        if keep_days > 0 and now_s - mtime > keep_days * 86400.0 and p not in keep:
            deleted.append(p)
        else:
            kept.append((mtime, size, p))
    total = sum(size for _, size, _ in kept)
    if keep_max_mb > 0:
        for _mtime, size, p in kept:
            if total <= keep_max_mb * 1e6:
                break
            if p in keep:
                continue
            deleted.append(p)
            total -= size
    for p in deleted:
        with contextlib.suppress(OSError):
            p.unlink()
    return deleted


class Service(Daemon):
    """``serve``: the daemon's flight, started by the pilot, repeated on one connection."""

    def __init__(self, sopts: ServeOptions) -> None:
        self.sopts = sopts
        self.names = experiment_names()
        if not self.names:
            raise ConfigError("serve: the experiment catalogue is empty")
        if sopts.experiment not in self.names:
            raise ConfigError(f"serve: unknown experiment '{sopts.experiment}' "
                              f"(known: {', '.join(self.names)})")
        cfg = sopts.config
        self.params = ParamServer([
            Param("ANTX_EXP", self.names.index(sopts.experiment), INT32, 0, len(self.names) - 1),
            Param("ANTX_AMP", 1.0, REAL32, AMP_MIN, AMP_MAX),
            Param("ANTX_LAW", LAWS.index(Law(cfg.controller.law)), INT32, 0, len(LAWS) - 1),
            Param("ANTX_OUT", OUTPUTS.index(cfg.controller.output), INT32, 0, len(OUTPUTS) - 1),
        ])
        super().__init__(FlyOptions(
            config=cfg, model=sopts.model, model_path=sopts.model_path,
            experiment=self._selected_experiment(), connect=sopts.connect, takeoff=False, land=False,
            altitude_m=cfg.vehicle.takeoff_altitude_m, lockstep=sopts.lockstep, log_dir=sopts.log_dir,
            command_line=sopts.command_line, display=sopts.display, law=cfg.controller.law,
            live=sopts.live, json_output=True))   # json_output: one line per event, no progress bar
        self.state = ServiceState.CONNECTING
        self.notifier = Notifier(sopts.notify_env)
        self.gate = WatchdogGate(self.notifier, self._healthy)
        self._ready_sent = False
        self._laws_output: str | None = None    # the output stage the laws were built for
        self._ndi_refused: str | None = None    # the pre-flight analysis refuses the NDI: why
        self._came_from: int | None = None      # the mode the vehicle was in before OFFBOARD
        self._hold_blocked = False              # a hold ended by an interlock: wait for a mode change
        self._blocked_mode: int | None = None
        self._connected = asyncio.Event()
        self._lost: str | None = None
        self.connections = 0
        self.experiments_run: list[dict[str, Any]] = []
        self.flights = 0
        self.stall = False                      # test hook: the control loop stops ticking
        self.hold_setpoints = 0                 # hold setpoints sent (before OFFBOARD)
        self._exp_t0 = 0.0
        self._server: asyncio.AbstractServer | None = None
        self._tasks: list[asyncio.Task[Any]] = []

    # ------------------------------------------------------------------ selection

    def _selected_experiment(self) -> Experiment:
        name = self.names[int(self.params["ANTX_EXP"])]
        exp = load_experiment(name)
        amp = float(self.params["ANTX_AMP"])
        if amp != 1.0:
            exp = replace(exp, amplitude={k: v * amp for k, v in exp.amplitude.items()})
        return exp

    @property
    def selected(self) -> str:
        return self.names[int(self.params["ANTX_EXP"])]

    def select(self, name: str) -> None:
        """Select a catalogue experiment by name (as PARAM_SET ANTX_EXP does)."""
        if name not in self.names:
            raise ConfigError(f"unknown experiment '{name}' (known: {', '.join(self.names)})")
        self.params.set("ANTX_EXP", self.names.index(name))
        self._param_changed("ANTX_EXP")

    def _param_changed(self, name: str) -> None:
        p = self.params.get(name)
        if p is not None and self.link is not None:
            self.link.send_param_value(p.name, p.wire_value(), p.type, len(self.params),
                                       self.params.index_of(p.name))
        if name == "ANTX_OUT":
            self.cfg = replace(self.cfg, controller=replace(self.cfg.controller,
                                                            output=OUTPUTS[int(self.params[name])]))
            if self.state == ServiceState.HOLDING and self._laws_output != self.cfg.controller.output:
                # the laws are rebuilt (and analysed) for the new stage before OFFBOARD is offered
                self.streaming = False
                self.state = ServiceState.IDLE
        if self.state in (ServiceState.IDLE, ServiceState.HOLDING):
            self._rebuild_flight()
            self._statustext(f"antx: ready {self.selected}", MavSeverity.INFO)
            self._notify_status()

    def _rebuild_flight(self) -> None:
        """A fresh supervisor for the selection, keeping a hold stream going."""
        streaming = self.streaming
        self.opts = replace(self.opts, experiment=self._selected_experiment(),
                            law=str(LAWS[int(self.params["ANTX_LAW"])]))
        self._new_flight()
        if streaming:
            self.streaming = True

    # ------------------------------------------------------------------ MAVLink component

    def _on_param_message(self, msg: RawMessage) -> None:
        try:
            f = fields_of(msg.raw)
        except ValueError:
            return
        ours = self.cfg.link.sysid
        if f.get("target_system") != ours or f.get("target_component") not in (0, self.cfg.link.compid):
            return
        link = self.link
        if link is None:
            return
        n = len(self.params)

        def answer(p: Param) -> None:
            link.send_param_value(p.name, p.wire_value(), p.type, n, self.params.index_of(p.name))

        if msg.name == "PARAM_REQUEST_LIST":
            for i in range(n):
                p = self.params.by_index(i)
                if p is not None:
                    answer(p)
        elif msg.name == "PARAM_REQUEST_READ":
            idx = int(f.get("param_index", -1))
            name = str(f.get("param_id", "")).rstrip("\x00")
            p = self.params.by_index(idx) if idx >= 0 else self.params.get(name)
            if p is not None:
                answer(p)
        elif msg.name == "PARAM_SET":
            name = str(f.get("param_id", "")).rstrip("\x00")
            p = self.params.set_from_wire(name, float(f["param_value"]), int(f["param_type"]))
            if p is None:
                return       # not ours (PX4 does not answer unknown names either)
            self._param_changed(p.name)   # answers with the (clamped) value, tells the state

    # ------------------------------------------------------------------ reader

    def _on_message(self, msg: Any) -> None:
        if isinstance(msg, RawMessage) and msg.name in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ",
                                                        "PARAM_SET"):
            self._on_param_message(msg)
        if isinstance(msg, Attitude) and msg.sysid == self.cfg.link.target_sysid:
            att = self.tel.att
            if att is not None and msg.time_boot_s < att.time_boot_s - 1.0:
                self._link_lost(f"vehicle restarted (time_boot {att.time_boot_s:.1f} -> {msg.time_boot_s:.1f} s)")
                return
        super()._on_message(msg)
        if isinstance(msg, Heartbeat) and msg.sysid == self.cfg.link.target_sysid \
                and msg.compid == self.cfg.link.target_compid:
            if not self._connected.is_set():
                self._connected.set()
            self._service_step()

    # ------------------------------------------------------------------ the state machine

    def _set_state(self, state: ServiceState, text: str = "") -> None:
        changed = state != self.state
        self.state = state
        if changed or text:
            if text:
                self._statustext(f"antx: {text}"[:50], MavSeverity.NOTICE)
                self.terminal.event(text)
            self._notify_status()

    def _status_line(self) -> str:
        return f"{self.state}: {self.selected}" + (f" ({self.exp.name} {self.phase_name})"
                                                   if self.state == ServiceState.RUNNING else "")

    def _notify_status(self) -> None:
        self.notifier.status(self._status_line())

    def _airborne(self) -> bool:
        hb, ext = self.tel.hb, self.tel.ext
        return hb is not None and hb.armed and ext is not None and ext.in_air

    def _hold_here(self) -> None:
        vs = self._state()
        if vs is None:
            return
        self.sup.set_hold(HoldPoint(vs.x_m, vs.y_m, vs.z_m, vs.yaw_rad))
        self.engage_xy = (vs.x_m, vs.y_m)

    def _service_step(self) -> None:
        """Called on each vehicle HEARTBEAT and tick: flight logs, hold, engage, finish."""
        if self.state in (ServiceState.CONNECTING, ServiceState.STOPPING) or self.link is None:
            return
        hb = self.tel.hb
        if hb is None:
            return
        armed = hb.armed
        if armed and self.log is None:
            self._open_flight_log()
        if self.state == ServiceState.RUNNING:
            if self.sup.over and (self.handback_done.is_set()
                                  or (self.sup.outcome == Outcome.OVERRIDE and not self.streaming)):
                self._experiment_finished()
            return
        if not armed and self.log is not None:
            self._close_flight_log()
        mode = hb.custom_mode
        if self._hold_blocked and (mode != self._blocked_mode or not armed):
            self._hold_blocked = False
        airborne = self._airborne()
        if self.state == ServiceState.HOLDING:
            if self.sup.over:          # an interlock ended the hold (we never engaged)
                self.streaming = False
                self._hold_blocked, self._blocked_mode = True, mode
                self._set_state(ServiceState.IDLE, f"hold stopped: {self.sup.outcome}")
                self._rebuild_flight()
                return
            if not airborne:
                self.streaming = False
                self._set_state(ServiceState.IDLE, f"ready {self.selected}")
                return
            if mode == Px4Mode.OFFBOARD:
                self._engage()
                return
            self._came_from = mode
            return
        # IDLE
        if airborne and mode != Px4Mode.OFFBOARD and not self._hold_blocked and self.laws \
                and self._laws_output == self.cfg.controller.output:
            if self.opts.law == Law.NDI and self._ndi_refused:
                self._hold_blocked, self._blocked_mode = True, mode
                self._set_state(ServiceState.IDLE, f"ndi refused: {self._ndi_refused}")
                return
            self._rebuild_flight()
            self.streaming = True
            self._came_from = mode
            self._set_state(ServiceState.HOLDING, f"holding, OFFBOARD runs {self.selected}")
            self._send_hold()          # the stream starts now, not at the next sample
        elif self.laws and self._laws_output != self.cfg.controller.output:
            self._build_laws_soon()

    def _engage(self) -> None:
        self._hold_here()        # the supervisor's hold point: where the pilot left the vehicle
        self.engaged = True
        self.expected_mode, self.pending_mode = Px4Mode.OFFBOARD, None
        came = self._came_from
        self.handback_mode = came if came in _RETURN_MODES else Px4Mode.AUTO_LOITER
        self._exp_t0 = time.monotonic()
        self.stats = LoopStats(self.period_s)   # loop statistics of this experiment
        self._set_state(ServiceState.RUNNING, f"running {self.exp.name} ({self.opts.law})")

    def _experiment_finished(self) -> None:
        outcome = self.outcome or "error"
        summary = self.summary(time.monotonic() - self._exp_t0)
        summary["returned_to"] = None if outcome == "override" else mode_name(self.handback_mode)
        self._log("/flight/summary", summary, self._vehicle_time)
        self.experiments_run.append(summary)
        name = self.exp.name
        land = self.sup.land and self.engaged and outcome != Outcome.OVERRIDE
        self.streaming = False
        if land:   # the supervisor's LAND (e.g. battery): as fly, after the hand-back
            self._landing = asyncio.get_running_loop().create_task(self._land())
        self._rebuild_flight()
        self._set_state(ServiceState.IDLE, f"done {name} {outcome}" + (", landing" if land else ""))

    # ------------------------------------------------------------------ flight logs

    def _open_flight_log(self) -> None:
        self.opts.log_dir.mkdir(parents=True, exist_ok=True)
        self.log_path = flight_log_path(self.opts.log_dir, f"serve_{self.selected}", datetime.now(UTC))
        log: Any = FlightLog(self.log_path, metadata=self._metadata(), config=self.cfg.log)
        log.batch(self._commit_soon)     # one hand-off per tick, as fly's (Daemon.startup)
        if self.live is not None:
            log = TeeLog(log, self.live)
        log.__enter__()
        self.log = log
        self.flights += 1
        vs = self._state()
        self.ground_z = vs.z_m if vs is not None else 0.0
        self.terminal.event(f"armed: flight log {self.log_path}")
        if self.vehicle_params:
            self._log("/vehicle/params", {"t_s": self._vehicle_time, "params": self.vehicle_params},
                      self._vehicle_time)

    def _close_flight_log(self) -> None:
        self._log_rx()      # what this drain took in before the disarm goes in this flight's log
        log, self.log = self.log, None
        if log is None:
            return
        with contextlib.suppress(AntxError, OSError):
            log.finish()
        self.terminal.event(f"flight log closed: {self.log_path}")
        c = self.cfg.log
        for p in cleanup_logs(self.opts.log_dir, c.keep_max_mb, c.keep_days, time.time()):
            self.terminal.event(f"log clean-up: deleted {p.name}")

    # ------------------------------------------------------------------ laws

    def _build_laws_soon(self) -> None:
        if getattr(self, "_laws_task", None) is not None and not self._laws_task.done():
            return
        self._laws_task = asyncio.get_running_loop().create_task(self._build_laws_async())

    async def _build_laws_async(self) -> None:
        out = self.cfg.controller.output
        await asyncio.to_thread(self._build_laws)
        try:   # as fly: the NDI flies only if its nominal loop is stable with margins
            await self._preflight_analysis()
            self._ndi_refused = None
        except PreflightRefused as exc:
            self._ndi_refused = str(exc)
        self._laws_output = out

    # ------------------------------------------------------------------ loops

    def _tick(self, fresh: bool) -> None:
        if self.stall:
            return
        if self.state == ServiceState.HOLDING and not self.engaged:
            # the pilot flies; the vehicle is not ours: no supervisor (its interlocks and guard
            # start with OFFBOARD), only the hold stream. The daemon's tick keeps its clocks.
            streaming, self.streaming = self.streaming, False
            try:
                super()._tick(fresh)
            finally:
                self.streaming = streaming
            if streaming:
                self._send_hold()
            return
        super()._tick(fresh)
        if self.state == ServiceState.RUNNING:
            self._service_step()

    def _send_hold(self) -> None:
        """One hold setpoint: the baseline law's answer for holding where the vehicle is, from a
        fresh law state (no integrator winds up while PX4 ignores the stream)."""
        vs = self._state()
        law = self.laws.get(Law.BASELINE)
        if vs is None or law is None or self.link is None:
            return
        hold = HoldPoint(vs.x_m, vs.y_m, vs.z_m, vs.yaw_rad)
        st = law.initial_state(vs, hold)
        _st, out = law.step(st, vs, Reference(), Injection(), self.period_s, hold, False)
        if not out.finite:
            return
        self.link.send_setpoint(out.command)
        self.last_cmd = out.command
        self.hold_setpoints += 1
        now = self.now()
        self._log_control(now, Reference(), Injection(), out, Law.BASELINE)

    async def control_loop(self) -> None:
        wd = self.cfg.runtime.lockstep_timeout_s if self.opts.lockstep else 1.5 * self.period_s
        wd = min(wd, 0.1)
        while not self.done.is_set():
            if self.stall:
                await asyncio.sleep(wd)
                continue
            delay = self._last_tick_wall + wd - time.monotonic()
            if delay > 0:
                await asyncio.sleep(delay)
                continue
            self._tick(False)
            self._commit_log()

    async def heartbeat_loop(self) -> None:
        while not self.done.is_set():
            self.gc.step()      # between flights there are no ticks
            if self.link is not None:
                status = MavState.ACTIVE if self.state == ServiceState.RUNNING else MavState.STANDBY
                with contextlib.suppress(OSError, AntxError):
                    self.link.send_heartbeat(system_status=status)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self.done.wait(), 1.0)

    def _healthy(self, now: float) -> bool:
        """The watchdog's check: the control loop ticked recently and the link is alive."""
        loop_ok = now - self._last_tick_wall < max(10 * self.period_s, 0.5)
        link_ok = self.link is not None and now - self.tel.hb_wall < self.sopts.link_loss_s
        return loop_ok and link_ok

    async def watchdog_loop(self) -> None:
        period = self.gate.period_s
        if period is None:       # no watchdog asked for
            await self.done.wait()
            return
        while not self.done.is_set():
            self.gate.poll(time.monotonic())
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self.done.wait(), min(period / 4, 0.25))

    def _link_lost(self, reason: str) -> None:
        if self._lost is None:
            self._lost = reason
            self._notify()

    async def connection_loop(self) -> None:
        so = self.sopts
        lc = self.cfg.link
        backoff = so.backoff_s
        while not self.done.is_set():
            self._set_state(ServiceState.CONNECTING)
            self._lost = None
            self._connected.clear()
            self.tel = _Telemetry()
            self._vehicle_time = 0.0
            self.last_tick_att_time = None
            hooks = {}
            if self.cfg.log.raw_mavlink:
                def raw(direction: str):
                    def hook(data: bytes, _t: int) -> None:
                        if self.log is not None:
                            self._in_rx = direction == "rx" or self._in_rx
                            self.log.write_raw(direction, data, time.time_ns(), int(self._vehicle_time * 1e9))
                    return hook
                hooks = {"rx_hook": raw("rx"), "tx_hook": raw("tx")}
            try:
                link = await VehicleLink.open(so.connect, sysid=lc.sysid, compid=lc.compid,
                                              target_sysid=lc.target_sysid, target_compid=lc.target_compid,
                                              command_timeout_s=lc.command_timeout_s,
                                              command_retries=lc.command_retries,
                                              signing=signing_from_config(lc), **hooks)
            except AntxError as exc:
                self.terminal.event(f"connect {so.connect}: {exc}; again in {backoff:g} s")
                await self._pause(backoff)
                backoff = min(2 * backoff, so.backoff_cap_s)
                continue
            self.link = link
            self.connect_url = so.connect
            self._intervals_set = []
            link.on_message(self._on_message)
            link.on_drained(self._after_drain)
            link.send_heartbeat(system_status=MavState.STANDBY)
            self._rebuild_flight()
            try:
                await asyncio.wait_for(self._connected.wait(), so.link_loss_s)
                await self._vehicle_setup()
                await self._build_laws_async()
            except (TimeoutError, AntxError, _FlightOver, _Interrupted) as exc:
                msg = "no HEARTBEAT" if isinstance(exc, TimeoutError) else str(exc)
                await self._drop_link(f"{msg}; again in {backoff:g} s")
                await self._pause(backoff)
                backoff = min(2 * backoff, so.backoff_cap_s)
                continue
            backoff = so.backoff_s
            self.connections += 1
            self._rebuild_flight()
            self._set_state(ServiceState.IDLE, f"ready {self.selected}")
            if not self._ready_sent:
                self._ready_sent = self.notifier.ready(self._status_line())
            self._service_step()
            # the link is alive while the vehicle's HEARTBEAT keeps coming
            while self._lost is None and not self.done.is_set():
                if link.closed:
                    self._lost = "link closed"
                elif time.monotonic() - self.tel.hb_wall > so.link_loss_s:
                    self._lost = f"no HEARTBEAT for {so.link_loss_s:g} s"
                else:
                    await self._pause(0.1)
            if self.done.is_set():
                return
            await self._drop_link(f"vehicle lost: {self._lost}")
            await self._pause(backoff)

    async def _drop_link(self, why: str) -> None:
        """The vehicle is gone: nothing to hand back (no link); close the flight log."""
        self.terminal.event(why)
        self.streaming = False
        if self.state == ServiceState.RUNNING:
            self.experiments_run.append({"experiment": self.exp.name, "outcome": "link_lost"})
        self.state = ServiceState.CONNECTING
        self._close_flight_log()
        link, self.link = self.link, None
        if link is not None:
            await link.aclose()
        self._notify_status()

    async def _pause(self, s: float) -> None:
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self.done.wait(), s)

    # ------------------------------------------------------------------ local socket

    def status(self) -> dict[str, Any]:
        hb = self.tel.hb
        return {
            "state": str(self.state), "experiment": self.selected, "experiments": self.names,
            "params": {p.name: p.value for _i, p in self.params.items()},
            "connected": self.link is not None and self.state != ServiceState.CONNECTING,
            "connections": self.connections, "flights": self.flights,
            "vehicle": None if hb is None else {"armed": hb.armed, "mode": hb.mode_name,
                                                "in_air": self._airborne()},
            "phase": self.phase_name if self.state == ServiceState.RUNNING else None,
            "log": str(self.log_path) if self.log is not None else None,
            "last": self.experiments_run[-1] if self.experiments_run else None,
            "experiments_run": len(self.experiments_run),
        }

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            while line := await reader.readline():
                try:
                    req = json.loads(line)
                    cmd = req.get("cmd") if isinstance(req, dict) else None
                    if cmd == "status":
                        resp: dict[str, Any] = {"ok": True, **self.status()}
                    elif cmd == "select":
                        self.select(str(req.get("name", "")))
                        resp = {"ok": True, **self.status()}
                    else:
                        resp = {"ok": False, "error": f"unknown command {cmd!r} (status, select)"}
                except (ValueError, AntxError) as exc:
                    resp = {"ok": False, "error": str(exc)}
                writer.write((json.dumps(resp, default=str) + "\n").encode())
                await writer.drain()
        except (ConnectionError, asyncio.IncompleteReadError):
            pass
        finally:
            writer.close()

    async def _open_socket(self) -> None:
        path = self.sopts.socket_path
        path.parent.mkdir(parents=True, exist_ok=True)
        with contextlib.suppress(FileNotFoundError):
            path.unlink()          # a stale socket of a previous run
        old = os.umask(0o177)      # created 0600: only our user talks to the service
        try:
            self._server = await asyncio.start_unix_server(self._client, path=str(path))
        finally:
            os.umask(old)
        os.chmod(path, 0o600)

    # ------------------------------------------------------------------ life cycle

    def _on_signal(self, sig: int) -> None:
        self._sigints += 1
        if self._sigints >= 2:
            os._exit(130)
        self.terminal.event(f"{signal.Signals(sig).name}: stopping")
        self.stop_event.set()

    async def run_service(self) -> int:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, self._on_signal, sig)
            except (NotImplementedError, RuntimeError, ValueError):  # not the main thread
                pass
        await self._open_socket()
        self._start_live()
        self.gc.start()        # garbage collection between ticks (gcpolicy.py)
        self._tasks = [loop.create_task(c) for c in (self.connection_loop(), self.control_loop(),
                                                     self.heartbeat_loop(), self.watchdog_loop())]
        try:
            stop = loop.create_task(self.stop_event.wait())
            await asyncio.wait([stop, *self._tasks], return_when=asyncio.FIRST_COMPLETED)
            for t in self._tasks:
                if t.done() and not t.cancelled() and t.exception() is not None:
                    raise t.exception()  # type: ignore[misc]
        finally:
            try:
                await self.stop_service()
            finally:
                self.gc.stop()
        return 0

    async def stop_service(self) -> None:
        self.notifier.stopping(f"stopping ({self.state})")
        prev = self.state
        self.state = ServiceState.STOPPING
        if prev == ServiceState.RUNNING and self.link is not None and not self.sup.over:
            # hand back as fly does on SIGTERM (the operator did not change the mode)
            self._apply(self.now(), self.sup.interrupt(self.now()))
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self.handback_done.wait(), 5.0)
        self.streaming = False
        self.done.set()
        self._notify()
        for t in self._tasks:
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._close_flight_log()
        if self.link is not None:
            await self.link.aclose()
            self.link = None
        if self._server is not None:
            self._server.close()
            with contextlib.suppress(FileNotFoundError):
                self.sopts.socket_path.unlink()
        if self.live is not None:
            self.live.stop()
        self.notifier.close()


def serve(sopts: ServeOptions) -> int:
    """Run the service until SIGINT/SIGTERM (the CLI's ``serve``)."""
    async def _main() -> int:
        return await Service(sopts).run_service()

    import sys

    old = sys.getswitchinterval()
    sys.setswitchinterval(2e-4)     # as Daemon.run: measured fewer deadline misses
    try:
        return asyncio.run(_main())
    finally:
        sys.setswitchinterval(old)


def request(socket_path: Path, req: Mapping[str, Any], timeout_s: float = 5.0) -> dict[str, Any]:
    """One JSON-lines request to a running service (``status``, ``select``)."""
    import socket as _socket

    s = _socket.socket(_socket.AF_UNIX, _socket.SOCK_STREAM)
    s.settimeout(timeout_s)
    try:
        s.connect(str(socket_path))
    except OSError as exc:
        s.close()
        raise ConfigError(f"no service on {socket_path} ({exc.strerror or exc})") from None
    try:
        s.sendall((json.dumps(req) + "\n").encode())
        buf = b""
        while not buf.endswith(b"\n"):
            chunk = s.recv(65536)
            if not chunk:
                break
            buf += chunk
    finally:
        s.close()
    try:
        return json.loads(buf)
    except ValueError:
        raise ConfigError(f"service on {socket_path}: bad answer {buf[:80]!r}") from None


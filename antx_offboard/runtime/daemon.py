"""The offboard daemon: engage OFFBOARD, run an experiment under the NDI controller, hand back.

Life cycle as uvicorn's server: ``startup()`` (emulator child, link, log, vehicle checks),
``main_loop()`` (one ``asyncio.TaskGroup``: link reader callbacks feed a telemetry cache, the
control loop, our heartbeat, the terminal display and the mission sequence), ``shutdown()``
(hand back if still engaged, close the log, stop the emulator). Signal handlers only set an
event; a second SIGINT forces exit.

The control loop is sample-driven with a deadline watchdog: a tick runs when a fresh ATTITUDE
(paired with its LOCAL_POSITION_NED when both stream at the control rate) arrives, or at the
latest 1.5 periods after the previous tick (counted as a deadline miss), so the setpoint answers
the newest sample with minimal latency and setpoints keep flowing when telemetry hiccups. In
lockstep the daemon's clock is the vehicle's (time_boot), and the vehicle steps when we answer.

Data flow per tick (DESIGN.md): telemetry -> state -> supervisor (safety, experiment phase,
which law flies) -> law -> loss-of-control guard -> command -> link + log. Everything in that
chain is the pure core; this module holds no flight policy: it asks the supervisor
(antx_offboard/supervisor) and carries out its decisions (engage, hand back, land).
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import signal
import sys
import time
from types import SimpleNamespace
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from .. import __version__
from ..config import BaselineGains, Config
from ..control import Controller, HoldPoint, Injection, RatesCommand, Reference
from ..control.baseline import BaselineController
from ..errors import AntxError, LinkError
from ..experiments import Experiment, Phase, Sequencer
from ..flightlog.live import TeeLog
from ..flightlog.writer import FlightLog, flight_log_path
from ..geometry import ned_to_body
from ..link.messages import (
    ActuatorOutputs,
    Attitude,
    BatteryStatus,
    ExtendedSysState,
    Heartbeat,
    LocalPosition,
    SysStatus,
)
from ..link.vehicle_link import LinkTimeout, VehicleLink, setpoint_values, signing_from_config
from ..metrics import axis_samples, tracking_metrics
from ..model import Model, model_to_dict
from ..model.vehicle_check import vehicle_mismatch
from ..safety import SafetyInput, apply_overrides
from ..state import VehicleState
from ..supervisor import (
    OUTCOME_EXIT,
    Decision,
    Inputs,
    Law,
    Outcome,
    PolicyConfig,
    Supervisor,
    guard_sample,
)
from ..vocab import MavSeverity, MavState, Px4Mode, mode_name
from . import preflight_cache
from .embedded import EmbeddedEmulator
from ..gcpolicy import BetweenTicks
from .stats import LoopStats

__all__ = ["Daemon", "FlyOptions", "fly"]

#: Event kinds that are safety events (logged on /safety/event, listed in the summary); the
#: supervisor's other events (takeover, hold, flight_over) are told to the operator only.
_NOT_SAFETY = frozenset({"takeover", "hold", "flight_over"})

#: Vehicle parameters read at start and logged on /vehicle/params: the baseline law's gains
#: (PX4 mc_pos_control, mc_att_control), the rate loop the model's rate_loop was identified
#: with, and the rotor geometry identification inverts the motor outputs with.
#: fly --lockstep: how long the bundled emulator holds t = 0 for the set-up [wall s] (the
#: vehicle's first HEARTBEAT is waited for link.heartbeat_timeout_s, 10 s by default)
_START_HOLD_S = 10.0

_PARAMS_READ = (
    "MPC_THR_HOVER", "MPC_XY_P", "MPC_Z_P", "MPC_XY_VEL_P_ACC", "MPC_XY_VEL_I_ACC", "MPC_XY_VEL_D_ACC",
    "MPC_Z_VEL_P_ACC", "MPC_Z_VEL_I_ACC", "MPC_Z_VEL_D_ACC", "MPC_TILTMAX_AIR", "MPC_THR_MIN", "MPC_THR_MAX",
    "MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P", "MC_YAW_WEIGHT", "MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX",
    *(f"MC_{ax}RATE_{k}" for ax in ("ROLL", "PITCH", "YAW") for k in ("P", "I", "D", "K")),
    "CA_ROTOR_COUNT",
    *(f"CA_ROTOR{i}_{k}" for i in range(4) for k in ("PX", "PY", "PZ", "KM", "CT")),
)


@dataclass(frozen=True)
class FlyOptions:
    config: Config
    model: Model
    model_path: str
    experiment: Experiment
    connect: str | None          # None: start the bundled emulator
    takeoff: bool
    land: bool
    altitude_m: float
    lockstep: bool
    log_dir: Path
    json_output: bool = False
    emulator_args: tuple[str, ...] = ()
    command_line: str = ""
    display: bool = True
    law: str = "ndi"                 # the law that flies the experiment: ndi | baseline
    emulator_model: str | None = None  # bundled emulator, antx vehicle: its truth (model YAML)
    force: bool = False                # fly the NDI although the pre-flight analysis refuses it
    live: tuple[str, int] | None = None  # --live: serve the log channels to Foxglove on (host, port)


@dataclass
class _Telemetry:
    att: Attitude | None = None
    pos: LocalPosition | None = None
    hb: Heartbeat | None = None
    sys_status: SysStatus | None = None
    battery: BatteryStatus | None = None
    ext: ExtendedSysState | None = None
    att_wall: float = -math.inf      # monotonic receive time of the latest attitude [s]
    pos_wall: float = -math.inf
    hb_wall: float = -math.inf


@dataclass
class _Record:
    """Per-tick samples of the excited reference axis, for the doublet tracking figures."""

    axis: str
    t: list[float] = field(default_factory=list)
    cmd: list[float] = field(default_factory=list)
    filt: list[float] = field(default_factory=list)
    meas: list[float] = field(default_factory=list)


class _Terminal:
    """One line per event on stderr; a rich progress line when stderr is a terminal."""

    def __init__(self, enabled: bool, total_s: float, title: str, live: bool = True) -> None:
        self.enabled = enabled
        self.live = None
        self.progress = None
        self.task = None
        self.last_event = ""
        if enabled and live and sys.stderr.isatty():
            from rich.console import Console
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

            self.progress = Progress(
                TextColumn("[bold]{task.fields[phase]:<8}"), BarColumn(),
                TextColumn("{task.completed:>5.1f}/{task.total:.1f} s"), TimeElapsedColumn(),
                TextColumn("{task.fields[stats]}"), console=Console(stderr=True), transient=False,
            )
            self.task = self.progress.add_task(title, total=max(total_s, 0.1), phase="connect", stats="")
            self.progress.start()

    def update(self, phase: str, elapsed: float, stats: str) -> None:
        if self.progress is not None:
            self.progress.update(self.task, completed=elapsed, phase=phase, stats=stats)

    def event(self, text: str) -> None:
        self.last_event = text
        if not self.enabled:
            return
        if self.progress is not None:
            self.progress.console.print(text)
        else:
            print(f"antx-offboard: {text}", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.progress is not None:
            self.progress.stop()
            self.progress = None


class Daemon:
    def __init__(self, opts: FlyOptions) -> None:
        self.opts = opts
        self.cfg = opts.config
        self.exp = opts.experiment
        self.period_s = 1.0 / self.cfg.controller.rate_hz
        self.tel = _Telemetry()
        self.link: VehicleLink | None = None
        self.log: FlightLog | None = None
        self.live: Any = None              # flightlog.live.LiveView with --live
        self.emulator: EmbeddedEmulator | None = None
        self.stop_event = asyncio.Event()
        self.done = asyncio.Event()
        self.stats = LoopStats(self.period_s)
        self.laws: dict[Law, Any] = {}    # the law objects (pure), built once the trim is known
        self._new_flight()
        self.hover_thrust = opts.model.hover_thrust
        self.vehicle_params: dict[str, float] = {}
        self.last_tick_att_time: float | None = None
        self.flight_t0_wall = time.monotonic()
        self.last_stats_log = -math.inf
        # events go to stderr as lines in every mode; the live progress bar only on a terminal
        # and not with --json
        self.terminal = _Terminal(opts.display, self.exp.total_s, self.exp.name, live=not opts.json_output)
        self.log_path: Path | None = None
        self._sigints = 0
        self._vehicle_time = 0.0
        self.connect_url = ""
        self._rx_prev: tuple[int, float] = (0, 0.0)
        self._last_tick_wall = time.monotonic()
        self._tick_pending = False
        self._prev_tick_wall: float | None = None
        self._tick_deferred = False           # a fresh sample waits for the datagrams queued after it
        self.stats_skipped_stale = 0          # samples not answered because a newer one was queued
        self._intervals_set: list[str] = []     # messages whose interval we changed
        self._wakers: set[asyncio.Event] = set()  # one per pending _wait
        self._commit_scheduled = False          # a log commit is scheduled (call_soon)
        self._in_rx = False                     # in the receive path: the drain's end commits
        self._rx_logs: list[tuple[Any, int, Any]] = []   # (message or datagram, log ns, extra)
        self._preflight_job: asyncio.Future | None = None
        self.gc = BetweenTicks()
        self._wd_s: float | None = None         # the watchdog's deadline after a tick [s]
        self._wd_handle: asyncio.TimerHandle | None = None
        self._wd_error: asyncio.Future[None] | None = None

    def _new_flight(self) -> None:
        """The per-experiment state from ``self.opts`` (experiment, law): a fresh supervisor and
        protocol state. ``fly`` calls it once; ``serve`` once per experiment on one connection."""
        opts = self.opts
        self.exp = opts.experiment
        self.safety_limits = apply_overrides(self.cfg.safety, self.exp.limits)
        self.safety_events: list[dict[str, Any]] = []
        # the flight policy: all of it in the supervisor
        self.sup = Supervisor(
            PolicyConfig(law=opts.law, takeoff=opts.takeoff, land=opts.land,
                         hold_s=max(self.exp.recover_s, 3.0), reference_experiment=self.exp.injection == "reference"),
            # the baseline only flies the rates stage: its injections are rate-setpoint ones
            Sequencer(self.exp, "rates" if opts.law == Law.BASELINE else self.cfg.controller.output),
            self.safety_limits, self.cfg.guard,
            self.cfg.controller.rate_hz, base_limits=self.cfg.safety)
        # protocol state (I/O): what we stream and which mode we set
        self.streaming = False            # setpoints are being sent
        self.handed_back = False          # once True: never stream again in this run
        self.engaged = False              # OFFBOARD confirmed
        self.expected_mode: int | None = None
        self.pending_mode: int | None = None
        self.law_state: Any = None
        self.last_cmd: Any = None         # the last setpoint sent by a law (bumpless take-over)
        self._last_finite = True
        self.phase_name = "connect"
        self.record = _Record(self.exp.channel) if self.exp.injection == "reference" else None
        self.engage_xy = (0.0, 0.0)
        self.ground_z = 0.0
        self.handback_mode = Px4Mode.AUTO_LOITER   # the mode handed back to
        self.flight_over = asyncio.Event()    # the flight part ended (experiment end or safety action)
        self.handback_done = asyncio.Event()

    @property
    def outcome(self) -> str | None:
        return str(self.sup.outcome) if self.sup.outcome is not None else None

    # ------------------------------------------------------------------ clocks

    def now(self) -> float:
        """The daemon's clock [s]: vehicle time in lockstep, monotonic otherwise."""
        return self._vehicle_time if self.opts.lockstep else time.monotonic()

    def _ns(self) -> int:
        return time.time_ns()

    # ------------------------------------------------------------------ startup

    async def startup(self) -> None:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, self._on_signal, sig)
            except (NotImplementedError, RuntimeError):  # pragma: no cover - non-main thread
                pass
        connect = self.opts.connect or "udpin://127.0.0.1:0"   # bundled emulator: a free port of ours
        if self.opts.law == Law.NDI:
            self._start_preflight()     # meanwhile, in a thread (_preflight_analysis awaits it)
        lc = self.cfg.link
        hooks = {}
        if self.cfg.log.raw_mavlink:
            hooks = {"rx_hook": self._rx_raw, "tx_hook": self._tx_raw}
        if self.opts.connect is not None:
            self._open_log()                # a vehicle may talk as soon as the link is open
        self.link = await VehicleLink.open(connect, sysid=lc.sysid, compid=lc.compid,
                                       target_sysid=lc.target_sysid, target_compid=lc.target_compid,
                                       command_timeout_s=lc.command_timeout_s, command_retries=lc.command_retries,
                                       signing=signing_from_config(lc), **hooks)
        self.connect_url = connect
        self.link.on_message(self._on_message)
        self.link.on_drained(self._after_drain)
        if self.opts.connect is None:
            port = self.link.local_address[1]
            args = ["--offboard-port", str(port), "--bind-offboard-port", "0", "--bind-gcs-port", "0",
                    "--rate", f"{self.cfg.controller.rate_hz:g}",
                    *(("--model", self.opts.emulator_model) if self.opts.emulator_model else ()),
                    *self.opts.emulator_args]
            if self.opts.lockstep:
                # the t = 0 frame waits for our set-up however loaded the machine (the same
                # flight every time); PX4 flies the landing at the free-run speed
                args += ["--lockstep", "--start-hold", f"{_START_HOLD_S:g}",
                         "--free-run-speed", f"{self.cfg.runtime.lockstep_free_run_speed:g}"]
            self.emulator = EmbeddedEmulator(tuple(args))
            # the emulator boots (its own process) while the log's writer process starts: the
            # two start-ups overlap. Nothing arrives before the log exists: the emulator sends
            # only once it is ready, and _open_log does not give the event loop a turn
            await self.emulator.spawn()
            self._open_log()
            ready = await self.emulator.wait_ready()
            # talk first so the emulator's offboard link knows us at once
            self.connect_url = f"bundled emulator (pid {ready['pid']}, offboard udp {ready['offboard']['bind'][1]}, "\
                               f"GCS link sends to udp {ready['gcs']['remote'][1]})"
            self.link.send_heartbeat()
            self.terminal.event(f"started {self.connect_url}")

    def _open_log(self) -> None:
        """The flight log (its writer process started and the header written), then the live
        view if asked; records are handed to the writer once per tick (``batch``)."""
        self.opts.log_dir.mkdir(parents=True, exist_ok=True)
        self.log_path = flight_log_path(self.opts.log_dir, self.exp.name, datetime.now(UTC))
        self.log = FlightLog(self.log_path, metadata=self._metadata(), config=self.cfg.log)
        self._start_live()
        if self.live is not None:
            self.log = TeeLog(self.log, self.live)
        self.log.__enter__()
        # one hand-off to the writer process per tick: the tick's records (and the raw MAVLink
        # of both directions) collect in the log and go in one frame at the end of the tick
        # (_fresh_tick, control_loop); what is logged outside a tick goes at the end of the
        # event-loop callback that logged it (_commit_soon)
        self.log.batch(self._commit_soon)

    def _start_live(self) -> None:
        """``--live``: start the Foxglove WebSocket server (once; it outlives the flight logs)."""
        if self.opts.live is None or self.live is not None:
            return
        from ..flightlog.live import LiveView

        live = LiveView()
        host, port = self.opts.live
        bound = live.start(host, port)
        self.live = live
        self.terminal.event(f"live view on ws://{host}:{bound}")

    def _metadata(self) -> dict[str, dict[str, str]]:
        return {
            "flight": {
                "experiment": self.exp.name, "connect": self.opts.connect or "bundled emulator",
                "output": self.cfg.controller.output, "rate_hz": f"{self.cfg.controller.rate_hz:g}",
                "law": self.opts.law,
                "lockstep": str(self.opts.lockstep).lower(), "takeoff": str(self.opts.takeoff).lower(),
                "land": str(self.opts.land).lower(), "start_utc": datetime.now(UTC).isoformat(),
            },
            "software": {"name": "antx-offboard", "version": __version__, "python": sys.version.split()[0],
                         "command_line": self.opts.command_line},
            "config": {"yaml": json.dumps(_asdict(self.cfg))},
            "model": {"path": self.opts.model_path, "yaml": json.dumps(model_to_dict(self.opts.model))},
            # the experiment as flown (axis, kind, channel, signal, ...): a log never needs the
            # catalogue file as it is later (flightlog/axes.py's fallback is for older logs)
            "experiment": {"name": self.exp.name, "yaml": json.dumps(self.exp.to_dict(), default=str)},
        }

    # ------------------------------------------------------------------ reader

    def _on_message(self, msg: Any) -> None:
        wall = time.monotonic()
        self._in_rx = True       # the drain's end commits what the receive path logs
        t = self.tel
        if isinstance(msg, Attitude):
            if msg.sysid != self.cfg.link.target_sysid:
                return
            t.att, t.att_wall = msg, wall
            self._vehicle_time = max(self._vehicle_time, msg.time_boot_s)
            self._maybe_tick()
            self._rx_logs.append((msg, time.time_ns(), None))    # logged after the tick
        elif isinstance(msg, LocalPosition):
            if msg.sysid != self.cfg.link.target_sysid:
                return
            t.pos, t.pos_wall = msg, wall
            self._rx_logs.append((msg, time.time_ns(), t.att))   # logged after the tick
        elif isinstance(msg, Heartbeat):
            if msg.sysid != self.cfg.link.target_sysid or msg.compid != self.cfg.link.target_compid:
                return
            t.hb, t.hb_wall = msg, wall
            # an operator mode change stops commanding at once, before the next tick (the tick's
            # safety evaluation would see it too; acting here saves up to one period)
            if self.streaming:
                d = self.sup.mode_changed(self.now(), msg.custom_mode, self.engaged, self.expected_mode,
                                          self.pending_mode, msg.mode_name)
                if d is None and self.sup.over and msg.custom_mode not in (self.expected_mode, self.pending_mode):
                    # holding after a guard trip, before the hand-back: the operator switched
                    d = self.sup.operator_had_it(self.now(), msg.custom_mode, msg.mode_name)
                if d is not None:
                    self._apply(self.now(), d)
            self._log("/vehicle/status", {
                "t_s": self._vehicle_time, "armed": msg.armed, "custom_mode": msg.custom_mode,
                "mode": msg.mode_name, "system_status": msg.system_status,
                "battery_pct": self._battery_pct() if self._battery_pct() is not None else -1.0,
                "landed_state": t.ext.landed_state if t.ext else 0}, self._vehicle_time)
        elif isinstance(msg, ActuatorOutputs):
            if msg.sysid == self.cfg.link.target_sysid:
                self._rx_logs.append((msg, time.time_ns(), self._vehicle_time))   # after the tick
        elif isinstance(msg, SysStatus):
            t.sys_status = msg
        elif isinstance(msg, BatteryStatus):
            t.battery = msg
        elif isinstance(msg, ExtendedSysState):
            t.ext = msg
        if self._wakers:
            self._notify()

    def _maybe_tick(self) -> None:
        """Mark a tick due for a fresh attitude sample: it runs once the wake-up's datagrams
        have all been dispatched (``_after_drain``; the vehicle batches ATTITUDE with
        LOCAL_POSITION_NED of the same step): no task switch, no event-loop turn and no wait
        for a second stream."""
        att = self.tel.att
        if att is None or self.tel.pos is None or self._tick_pending:
            return
        last = self.last_tick_att_time
        if last is not None and att.time_boot_s < last + 0.5 * self.period_s:
            return  # not a new sample period yet (telemetry faster than the loop)
        self._tick_pending = True

    def _rx_raw(self, data: bytes, _t_ns: int) -> None:
        # link hook times are monotonic ns; the log's log_time is wall-clock ns, taken now
        self._in_rx = True       # the drain's end logs (after the tick) and commits
        self._rx_logs.append((data, time.time_ns(), self._vehicle_time))

    def _log_rx(self) -> None:
        """Log what the receive path took in (raw datagrams, attitude, position, actuator
        outputs), with the log times of their receipt: after the tick, so that building these
        records delays no setpoint."""
        logs = self._rx_logs
        if not logs:
            return
        self._rx_logs = []
        log = self.log
        if log is None:
            return
        write = log.write
        for m, ns, extra in logs:
            cls = type(m)
            if cls is bytes or cls is bytearray or cls is memoryview:
                log.write_raw("rx", m, ns, int(extra * 1e9))
            elif cls is Attitude:
                write("/vehicle/attitude", {
                    "t_s": m.time_boot_s, "roll_rad": m.roll_rad, "pitch_rad": m.pitch_rad, "yaw_rad": m.yaw_rad,
                    "p_rad_s": m.p_rad_s, "q_rad_s": m.q_rad_s, "r_rad_s": m.r_rad_s}, ns, int(m.time_boot_s * 1e9))
            elif cls is LocalPosition:
                a = extra   # the attitude at its receipt: VehicleState.body_velocity without the state
                u, v, w = (ned_to_body(a.roll_rad, a.pitch_rad, a.yaw_rad, m.vx_m_s, m.vy_m_s, m.vz_m_s)
                           if a is not None else (math.nan,) * 3)
                write("/vehicle/local_position", {
                    "t_s": m.time_boot_s, "x_m": m.x_m, "y_m": m.y_m, "z_m": m.z_m, "vx_m_s": m.vx_m_s,
                    "vy_m_s": m.vy_m_s, "vz_m_s": m.vz_m_s, "u_m_s": u, "v_m_s": v, "w_m_s": w}, ns,
                      int(m.time_boot_s * 1e9))
            else:   # ActuatorOutputs
                write("/vehicle/actuator_outputs", {"t_s": extra, "time_usec": m.time_usec, "active": m.active,
                                                    "outputs": list(m.outputs)}, ns, int(extra * 1e9))

    def _tx_raw(self, data: bytes, _t_ns: int) -> None:
        self.log.write_raw("tx", data, time.time_ns(), int(self._vehicle_time * 1e9))

    def _after_drain(self) -> None:
        """The link's datagrams at hand are all dispatched (``VehicleLink.on_drained``): run
        the tick a fresh sample made due, or the one a backlog deferred, then hand the log what
        the receive path wrote. Once per wake-up: the newest sample is the one answered."""
        if self._tick_pending or self._tick_deferred:
            self._tick_deferred = False
            self._fresh_tick()
        self._in_rx = False
        self._log_rx()
        self._commit_log()
        self.gc.step()      # after the setpoint: a collection delays no answer here

    def _fresh_tick(self) -> None:
        self._tick_pending = False
        if self.done.is_set():
            return
        if self.link is not None and self.link.transport.pending(peek=False):
            # a newer datagram is already queued (we were stalled): answer the newest sample,
            # not this one (a backlog answered sample by sample would stay a backlog in lockstep);
            # the socket is still readable, so the next drain runs it (_after_drain), also when
            # what is queued decodes to nothing (corrupt, garbage)
            self._tick_deferred = True
            self.stats_skipped_stale += 1
            return
        self._tick(True)
        self._arm_watchdog()

    def _commit_soon(self) -> None:
        """The log's first record since its last commit: hand it over at the end of this
        event-loop callback, unless the receive path wrote it (the drain's end commits)."""
        if not self._commit_scheduled and not self._in_rx:
            self._commit_scheduled = True
            asyncio.get_running_loop().call_soon(self._scheduled_commit)

    def _scheduled_commit(self) -> None:
        self._commit_scheduled = False
        self._commit_log()

    def _commit_log(self) -> None:
        if self.log is not None:
            self.log.commit()

    def _battery_pct(self) -> float | None:
        if self.tel.battery is not None and getattr(self.tel.battery, "remaining_pct", -1) >= 0:
            return float(self.tel.battery.remaining_pct)
        if self.tel.sys_status is not None and getattr(self.tel.sys_status, "battery_pct", -1) >= 0:
            return float(self.tel.sys_status.battery_pct)
        return None

    def _state(self) -> VehicleState | None:
        a, p = self.tel.att, self.tel.pos
        if a is None or p is None:
            return None
        return VehicleState(a.time_boot_s, a.roll_rad, a.pitch_rad, a.yaw_rad, a.p_rad_s, a.q_rad_s, a.r_rad_s,
                            p.x_m, p.y_m, p.z_m, p.vx_m_s, p.vy_m_s, p.vz_m_s)

    def _log(self, topic: str, msg: dict[str, Any], vehicle_t_s: float) -> None:
        if self.log is not None:
            self.log.write(topic, msg, self._ns(), int(vehicle_t_s * 1e9))

    # ------------------------------------------------------------------ control loop

    async def control_loop(self) -> None:
        """The deadline watchdog. Fresh samples tick from the reader callback itself (no task
        switch between receipt and setpoint); a timer ticks only when none came in time
        (``wd`` after the last tick). Every fresh tick re-arms it (``_arm_watchdog``), so while
        samples flow it never fires: the ``asyncio.sleep`` loop it replaces woke the event
        loop once per period (a wake-up cost 50-80 us of CPU on the 2-core machine). An
        error of a watchdog tick ends this task with it, as before."""
        wd = self.cfg.runtime.lockstep_timeout_s if self.opts.lockstep else 1.5 * self.period_s
        loop = asyncio.get_running_loop()
        self._wd_s = wd
        self._wd_error = loop.create_future()
        done = loop.create_task(self.done.wait())
        self._arm_watchdog()
        try:
            await asyncio.wait({done, self._wd_error}, return_when=asyncio.FIRST_COMPLETED)
            if self._wd_error.done():
                raise self._wd_error.exception()  # type: ignore[misc]
        finally:
            done.cancel()
            h, self._wd_handle = self._wd_handle, None
            self._wd_s = None
            if h is not None:
                h.cancel()

    def _arm_watchdog(self) -> None:
        """(Re)start the watchdog timer: ``wd`` after the last tick (no-op when not running)."""
        if self._wd_s is None:
            return
        h = self._wd_handle
        if h is not None:
            h.cancel()
        # asyncio's loop clock is time.monotonic, the clock of _last_tick_wall
        self._wd_handle = asyncio.get_running_loop().call_at(self._last_tick_wall + self._wd_s,
                                                             self._watchdog)

    def _watchdog(self) -> None:
        self._wd_handle = None
        if self.done.is_set() or self._wd_s is None:
            return
        if self._last_tick_wall + self._wd_s - time.monotonic() <= 0:
            self._watchdog_tick()
            return
        self._arm_watchdog()

    def _watchdog_tick(self) -> None:
        """A tick with no fresh sample (the watchdog's), then the watchdog re-armed from it; an
        error ends control_loop's task with it."""
        try:
            self._tick(False)
            self._commit_log()
        except BaseException as exc:  # noqa: BLE001 - surfaces in control_loop's task
            if self._wd_error is not None and not self._wd_error.done():
                self._wd_error.set_exception(exc)
            return
        self._arm_watchdog()

    def _tick(self, fresh: bool) -> None:
        start = time.monotonic()
        self._last_tick_wall = start
        att = self.tel.att
        vs = self._state()
        # the law's dt: the spacing of the attitude samples on the vehicle's clock (PX4 SIH
        # streams ATTITUDE at ~230 Hz when 250 Hz is asked for), the wall clock when no fresh
        # sample came (watchdog tick); clamped to [0.25, 3] periods
        dt = self.period_s
        if fresh:
            self._tick_deferred = False
        if att is not None and fresh:
            if self.last_tick_att_time is not None and att.time_boot_s > self.last_tick_att_time:
                dt = att.time_boot_s - self.last_tick_att_time
            self.last_tick_att_time = att.time_boot_s
        elif self._prev_tick_wall is not None:
            dt = start - self._prev_tick_wall
        self._prev_tick_wall = start
        dt = min(max(dt, 0.25 * self.period_s), 3.0 * self.period_s)
        now = self.now()
        if not self.streaming or self.link is None or vs is None:
            self._after_tick(now)
            return
        d = self.sup.step(now, Inputs(self._safety_input(now, vs), self._last_finite))
        self._apply(now, d)
        if d.law is None or not self.streaming:
            self._after_tick(now)
            return
        if d.law is Law.IDLE:
            self._send_idle()
        else:
            law = self.laws[d.law]
            if d.takeover:
                self.law_state = self._takeover(d.law, vs, d.hold)
            self.law_state, out = law.step(self.law_state, vs, d.ref, d.inj, dt, d.hold, d.excite)
            if not out.finite:
                self._last_finite = False
                self._apply(now, self.sup.step(now, Inputs(self._safety_input(now, vs), finite=False)))
                self._after_tick(now)
                return
            trip = self.sup.observe(now, guard_sample(now, vs, out, self.cfg.controller.limits))
            if trip is not None:      # loss of control: the failing law's command is not sent
                self._apply(now, trip)
                if trip.law is None or not self.streaming:
                    self._after_tick(now)
                    return
                # the hold law (baseline) flies from this very tick while the hand-back confirms
                d = trip
                law = self.laws[d.law]
                self.law_state = self._takeover(d.law, vs, d.hold)
                self.law_state, out = law.step(self.law_state, vs, d.ref, d.inj, dt, d.hold, False)
                if not out.finite:
                    self._after_tick(now)
                    return
            cmd = out.command
            self.last_cmd = cmd
            self._send(cmd)
            self._log_control(now, d.ref, d.inj, out, d.law)
            if self.record is not None and d.seq_phase in (Phase.EXCITE, Phase.RECOVER):
                c, f, m = axis_samples(self.exp.channel, d.ref, out.status.reference, vs, d.hold.yaw_rad if d.hold else 0.0)
                self.record.t.append(now)
                self.record.cmd.append(c)
                self.record.filt.append(f)
                self.record.meas.append(m)
        latency = (time.monotonic() - self.tel.att_wall) if fresh else None
        # period/jitter on the daemon clock (vehicle time in lockstep); compute and latency on the wall
        self.stats.tick(now, time.monotonic() - start, latency)
        self._after_tick(now)

    def _takeover(self, law: Law, vs: VehicleState, hold: HoldPoint | None) -> Any:
        """A law takes over: its state starts bumplessly from the last setpoint sent (the NDI's
        integrators from the baseline's output), or from the vehicle state if none was sent."""
        ctl = self.laws[law]
        last = self.last_cmd
        if law == Law.NDI and isinstance(last, RatesCommand):
            return ctl.initial_state_from(vs, hold, last)
        return ctl.initial_state(vs, hold, thrust=last.thrust if last is not None else None)

    def _apply(self, now: float, d: Decision) -> None:
        """Carry out a decision's I/O: tell and log its events and phase, hand back or stop."""
        for ev in d.events:
            if ev.kind in _NOT_SAFETY:
                self._statustext(f"antx: {ev.message}"[:50], MavSeverity.NOTICE)
                self.terminal.event(ev.message)
            else:
                self._safety_event(now, ev.kind, ev.action, ev.value, ev.limit, ev.message)
        if d.seq_changed and d.seq_phase is not None:
            self._phase_changed(now, d.seq_phase.name.lower())
        if d.seq_phase in (Phase.EXCITE, Phase.RECOVER) and d.law is not None:
            self._log("/excitation", {"t_s": now, "channel": self.exp.channel,
                                      "value": _inj_value(self.exp.channel, d.ref, d.inj),
                                      "phase": d.seq_phase.name.lower()}, now)
        if d.handback or d.stop:
            self._act(d)

    def _after_tick(self, now: float) -> None:
        wall = time.monotonic()
        if wall - self.last_stats_log >= 1.0 and self.stats.ticks:
            self.last_stats_log = wall
            s = self.stats.summary()
            self._log("/stats/loop", {"t_s": now, **{k: (v if isinstance(v, int) or math.isfinite(v) else -1.0)
                                                       for k, v in s.as_dict().items()}}, now)
            if self.link is not None:
                c = self.link.stats
                rate = (c.received - self._rx_prev[0]) / (wall - self._rx_prev[1]) if self._rx_prev[1] else 0.0
                self._rx_prev = (c.received, wall)
                self._log("/stats/link", {"t_s": now, "rx_msgs": c.received, "tx_msgs": c.sent,
                                          "rx_bad_crc": c.bad_crc, "rx_dropped": c.dropped,
                                          "rx_out_of_order": c.out_of_order, "rx_rate_hz": rate,
                                          **{f"rx_{k}": getattr(c, k) for k in _LINK_REJECTS}}, now)

    def _safety_input(self, now: float, vs: VehicleState) -> SafetyInput:
        wall = time.monotonic()
        tel = self.tel
        if self.opts.lockstep:
            # vehicle time only moves with telemetry: staleness is a wall-clock matter here
            timeout = self.cfg.runtime.lockstep_timeout_s
            att_age = 0.0 if wall - tel.att_wall < timeout else math.inf
            pos_age = 0.0 if wall - tel.pos_wall < timeout else math.inf
        else:
            att_age, pos_age = wall - tel.att_wall, wall - tel.pos_wall
        hb = tel.hb
        ex, ey = self.engage_xy
        # positionally, in field order (now_s, state, attitude_age_s, position_age_s,
        # engage_x_m, engage_y_m, ground_z_m, battery_pct, engaged, expected_mode, pending_mode,
        # vehicle_mode, armed): keyword arguments cost more, every tick
        return SafetyInput(
            now, vs, att_age, pos_age, ex, ey, self.ground_z, self._battery_pct(), self.engaged,
            self.expected_mode, self.pending_mode, hb.custom_mode if hb else None,
            hb.armed if hb else True,
        )

    def _send(self, cmd: Any) -> None:
        assert self.link is not None
        if not self.streaming:  # an operator change arrived between safety and send
            return
        self.link.send_setpoint(cmd)

    def _send_idle(self) -> None:
        """Pre-arm stream on the ground: zero rates/torques, zero thrust (PX4 needs a stream)."""
        assert self.link is not None
        self.link.send_stage(self.cfg.controller.output, 0.0, 0.0, 0.0, 0.0)

    def _log_control(self, now: float, ref: Reference, inj: Injection, out: Any, law: Law) -> None:
        st = out.status
        self._log("/reference", {"t_s": now, **st.reference}, now)
        self._log("/controller", {"t_s": now, **st.internals}, now)
        stage, vals = setpoint_values(out.command)   # the baseline only flies rates
        self._log("/command", {"t_s": now, "output": stage, "law": str(law),
                               "roll": vals[0], "pitch": vals[1],
                               "yaw": vals[2], "thrust": vals[3], "injection_roll": inj.roll,
                               "injection_pitch": inj.pitch, "injection_yaw": inj.yaw,
                               "injection_thrust": inj.thrust}, now)

    # ------------------------------------------------------------------ actions

    def _act(self, d: Decision) -> None:
        """Stop streaming for good; hand back to PX4 (unless the operator already has it).
        With a hold law (a guard trip under the NDI) the baseline keeps streaming until a fresh
        HEARTBEAT has shown that the vehicle is still ours and the hand-back is sent."""
        if d.stop:
            self.streaming = False
            if not self.handed_back:
                self.terminal.event("operator mode change: stopped commanding, not re-engaging")
            self.handed_back = True
            self.flight_over.set()
            self._notify()
            return
        if self.handed_back:
            return
        self.handed_back = True
        if d.law is None:
            self.streaming = False
        if self.link is not None and (self.engaged or self.pending_mode == Px4Mode.OFFBOARD):
            asyncio.get_running_loop().create_task(self._handback(confirm=d.law is not None))
        else:
            # never engaged: the vehicle is not ours, nothing to hand back (its mode is untouched)
            self.streaming = False
            self.handback_done.set()
        self.flight_over.set()
        self._notify()

    async def _fresh_heartbeat(self, timeout_s: float) -> Heartbeat | None:
        """Ask for the vehicle's HEARTBEAT now (REQUEST_MESSAGE) and return it, or None."""
        assert self.link is not None
        t0 = self.tel.hb_wall
        try:
            await self.link.request_message("HEARTBEAT", timeout_s=timeout_s, retries=0)
            await self._wait_wall(lambda: self.tel.hb_wall > t0, timeout_s, "a fresh HEARTBEAT")
        except AntxError:
            return None
        return self.tel.hb

    async def _handback(self, confirm: bool = False) -> None:
        assert self.link is not None
        if confirm:
            # is the vehicle still ours? (its 1 Hz HEARTBEAT may not have told us yet that the
            # operator switched: then the operator wins and we change nothing)
            hb = await self._fresh_heartbeat(self.cfg.link.command_timeout_s / 4)
            if hb is not None and hb.custom_mode not in (self.expected_mode, self.pending_mode):
                d = self.sup.operator_had_it(self.now(), hb.custom_mode, hb.mode_name)
                self.streaming = False
                if d is not None:
                    self._apply(self.now(), d)
                self.handback_done.set()
                return
        mode = self.handback_mode
        self.pending_mode = mode
        self._statustext(f"antx: handing back to {mode_name(mode)}", MavSeverity.NOTICE)
        try:
            # we stop streaming now, so a lost request must be resent well within PX4's
            # offboard-loss time (COM_OF_LOSS_T, 1 s by default) or its failsafe takes the vehicle
            # first (the fault campaign at 20 % loss: bench/faults.py)
            ack = asyncio.ensure_future(self._set_mode(mode, retry_s=HANDBACK_RETRY_S))
            await asyncio.sleep(0)          # the request is on the wire: stop streaming now
            self.streaming = False
            self.sup.released()
            await ack
            self.expected_mode = mode
            # confirmed by the vehicle's HEARTBEAT (1 Hz), not just the ACK
            await self._wait_wall(lambda: self.tel.hb is not None and self.tel.hb.custom_mode == mode,
                                  self.cfg.runtime.mode_confirm_timeout_s, f"HEARTBEAT to show {mode_name(mode)}")
            self.terminal.event(f"handed back: {mode_name(mode)}")
        except AntxError as exc:
            self.terminal.event(f"hand-back: {exc}")
        finally:
            self.handback_done.set()

    def _safety_event(self, now: float, kind: str, action: str, value: float, limit: float, message: str) -> None:
        rel = self.sup.experiment_elapsed(now) or 0.0
        self.safety_events.append({"time_s": round(rel, 4), "kind": kind, "action": action})
        self._log("/safety/event", {"t_s": now, "kind": kind, "action": action,
                                    "value": value if math.isfinite(value) else -1.0,
                                    "limit": limit if math.isfinite(limit) else -1.0, "message": message}, now)
        self._statustext(f"antx: {message}"[:50],
                         MavSeverity.WARNING if action in ("warn", "hold") else MavSeverity.CRITICAL)
        self.terminal.event(f"safety: {kind} -> {action}: {message}")

    def _phase_changed(self, now: float, phase: str) -> None:
        self.phase_name = phase
        self._log("/experiment/phase", {"t_s": now, "experiment": self.exp.name, "phase": phase,
                                        "elapsed_s": self.sup.experiment_elapsed(now) or 0.0}, now)
        self._statustext(f"antx: {self.exp.name} {phase}", MavSeverity.INFO)
        self.terminal.event(f"{self.exp.name}: {phase}")

    def _statustext(self, text: str, severity: int) -> None:
        if self.link is not None:
            try:
                self.link.send_statustext(text, severity)
            except OSError:
                pass

    def _on_signal(self, sig: int) -> None:
        self._sigints += 1
        if self._sigints >= 2:
            # second signal: force. Close what we can synchronously and leave.
            if self.log is not None:
                self.log.finish()
            os._exit(130)
        self.stop_event.set()
        self._notify()
        self.terminal.event(f"{signal.Signals(sig).name}: aborting, handing back")

    # ------------------------------------------------------------------ mission

    async def _set_mode(self, custom_mode: int, retry_s: float | None = None) -> None:
        """DO_SET_MODE, retried as link.command_timeout_s/command_retries say; ``retry_s``: resend
        this often instead, for as long in total (the hand-back)."""
        assert self.link is not None
        timeout_s, retries = self.cfg.link.command_timeout_s, self.cfg.link.command_retries
        if retry_s is not None and retry_s < timeout_s:
            retries = math.ceil((retries + 1) * timeout_s / retry_s) - 1
            timeout_s = retry_s
        try:
            ack = await self.link.set_mode(custom_mode, timeout_s=timeout_s, retries=retries)
        except LinkTimeout:
            # every ACK lost (a lossy link): the vehicle's HEARTBEAT is the authority on its mode
            hb = self.tel.hb
            if hb is not None and hb.custom_mode == custom_mode:
                return
            raise
        if not ack.accepted:
            raise LinkError(f"DO_SET_MODE {mode_name(custom_mode)} refused ({ack.result_name})")

    def _notify(self) -> None:
        """Wake every waiter: a message arrived, a tick ran, or the flight ended."""
        for ev in self._wakers:
            ev.set()

    async def _until(self, cond, ev: asyncio.Event, wall_left: float) -> None:
        ev.clear()
        try:
            # woken by the next message or tick; the cap re-checks daemon-clock time-outs
            await asyncio.wait_for(ev.wait(), max(0.0, min(wall_left, 0.1)))
        except TimeoutError:
            pass

    async def _wait_wall(self, cond, timeout_s: float, what: str) -> None:
        """Wait for ``cond()`` on the wall clock (after we stopped streaming, a lockstep vehicle
        runs in real time)."""
        t0 = time.monotonic()
        ev = asyncio.Event()
        self._wakers.add(ev)
        try:
            while not cond():
                left = timeout_s - (time.monotonic() - t0)
                if left < 0:
                    raise LinkError(f"timed out after {timeout_s:g} s waiting for {what}")
                await self._until(cond, ev, left)
        finally:
            self._wakers.discard(ev)

    async def _wait(self, cond, timeout_s: float, what: str) -> None:
        """Wait for ``cond()``, re-checked on every message and tick, ``timeout_s`` of the
        daemon clock (vehicle time in lockstep, with a generous wall-clock bound)."""
        t0 = self.now()
        wall0 = time.monotonic()
        wall_limit = timeout_s if not self.opts.lockstep else max(timeout_s, self.cfg.runtime.lockstep_timeout_s) * 20
        ev = asyncio.Event()
        self._wakers.add(ev)
        try:
            while not cond():
                if self.stop_event.is_set():
                    raise _Interrupted()
                if self.flight_over.is_set():
                    raise _FlightOver()
                wall_left = wall_limit - (time.monotonic() - wall0)
                if self.now() - t0 > timeout_s or wall_left < 0:
                    raise LinkError(f"timed out after {timeout_s:g} s waiting for {what}")
                await self._until(cond, ev, wall_left)
        finally:
            self._wakers.discard(ev)

    async def _vehicle_setup(self) -> None:
        """Once connected: our telemetry streams, the hover thrust trim, the vehicle parameters."""
        link = self.link
        assert link is not None
        cfg = self.cfg
        # On our link only (PX4 sets intervals per MAVLink instance; the GCS link keeps its
        # streams): ATTITUDE and LOCAL_POSITION_NED at the control rate, and the high-rate
        # streams we do not use off, so the receive path decodes what the loop needs.
        # Restored to the vehicle's defaults when we leave.
        rate = cfg.controller.rate_hz
        for msg, hz in (("ATTITUDE", rate), ("LOCAL_POSITION_NED", rate),
                        ("ACTUATOR_OUTPUT_STATUS", rate),   # identification input
                        ("ATTITUDE_QUATERNION", 0.0), ("HIGHRES_IMU", 0.0), ("GLOBAL_POSITION_INT", 0.0),
                        ("ODOMETRY", 0.0)):
            try:
                await link.set_message_interval(msg, hz)
                self._intervals_set.append(msg)
            except AntxError as exc:
                self.terminal.event(f"message interval {msg}: {exc}")
        if self._state() is None:
            # one sample of each now (MAV_CMD_REQUEST_MESSAGE, which PX4 answers from the
            # stream): a vehicle in lockstep whose clock waits for a controller streams nothing
            # meanwhile, and the frame it sent before we listened is lost (an emulator started
            # first waited out its start hold: 10 s of every such flight)
            for msg in ("ATTITUDE", "LOCAL_POSITION_NED"):
                try:
                    await link.request_message(msg, timeout_s=0.5, retries=1)
                except AntxError:
                    pass       # best effort: the streams come at their interval anyway
        await self._wait(lambda: self._state() is not None, 5.0, "attitude and local position telemetry")
        # hover thrust trim
        ht = cfg.vehicle.hover_thrust
        if ht == "auto":
            try:
                self.hover_thrust = float((await link.get_param("MPC_THR_HOVER")).value)
                self.terminal.event(f"hover thrust from MPC_THR_HOVER: {self.hover_thrust:.3f}")
            except AntxError:
                self.terminal.event(f"MPC_THR_HOVER unavailable: using the model's g/|Z_d| = {self.hover_thrust:.3f}")
        elif ht != "model":
            self.hover_thrust = float(ht)
        if not 0.05 <= self.hover_thrust <= 0.95:
            raise LinkError(f"vehicle hover thrust {self.hover_thrust} outside 0.05..0.95")
        self.vehicle_params = await self._read_params(_PARAMS_READ)
        self._log("/vehicle/params", {"t_s": self._vehicle_time, "params": self.vehicle_params}, self._vehicle_time)

    async def mission(self) -> None:
        link = self.link
        assert link is not None
        cfg = self.cfg
        if self.tel.hb is None:     # the bundled emulator's boot HEARTBEAT is usually in already
            self.terminal.event(f"waiting for the vehicle's HEARTBEAT ({self.connect_url})")
            await link.wait_heartbeat(cfg.link.heartbeat_timeout_s)
        await self._vehicle_setup()
        if self.opts.law == Law.NDI:
            for line in vehicle_mismatch(self.opts.model, self.vehicle_params):
                msg = (f"warning: model probably not this vehicle: {line}; fly --controller baseline "
                       "identification flights and identify it (README: Flying a vehicle that is not the ANT-X)")
                self.terminal.event(msg)
                self._statustext(f"antx: model not this vehicle? {line}"[:50], MavSeverity.WARNING)
            if self.opts.model.rate_loop is None and self.cfg.controller.output == "rates":
                self.terminal.event(f"warning: model '{self.opts.model.name}' has no rate_loop block")
            if all(p.sigma_pct == 0.0 for ax in ("longitudinal", "lateral", "directional", "vertical")
                   for p in self.opts.model.axis(ax).params.values()):
                self.terminal.event(f"warning: model '{self.opts.model.name}' has no sigmas (not identified?)")
        self._preflight_checks()
        vs = self._state()
        assert vs is not None
        hb = self.tel.hb
        on_ground = not (hb and hb.armed) or (self.tel.ext is not None and self.tel.ext.on_ground)
        if self.opts.takeoff:
            if hb is not None and hb.armed:
                raise LinkError("--takeoff: the vehicle is already armed (fly it to the start point and use --no-takeoff)")
        else:
            self.terminal.event("waiting for the operator to have the vehicle armed and airborne in POSCTL/LOITER")
            await self._wait(self._airborne_in_hold, 3600.0, "the vehicle airborne in POSCTL/ALTCTL/AUTO.LOITER")
            on_ground = False
        vs = self._state()
        assert vs is not None
        self.engage_xy = (vs.x_m, vs.y_m)
        self.ground_z = vs.z_m if on_ground else vs.z_m + max(0.0, -(vs.z_m - self._ground_guess()))
        alt = self.opts.altitude_m if self.opts.takeoff else -(vs.z_m - self.ground_z)
        self.sup.set_hold(HoldPoint(vs.x_m, vs.y_m, self.ground_z - alt if self.opts.takeoff else vs.z_m, vs.yaw_rad))
        # the rates-stage design and the pre-flight analysis take 0.1-0.5 s: off the loop
        await asyncio.to_thread(self._build_laws)
        if self.opts.law == Law.NDI:
            await self._preflight_analysis()
        # stream (idle on the ground, the baseline holding in the air), then OFFBOARD
        self.streaming = True
        if self.opts.lockstep and not self._tick_pending:
            # the vehicle's clock waits at the frame we last ticked for a setpoint: answer it now.
            # A fresh sample is what ticks, and none comes before that answer, so this tick
            # was the watchdog's, lockstep_timeout_s (5 s) of idle wall in every lockstep flight
            self._watchdog_tick()
        t0 = self.now()
        await self._wait(lambda: self.now() - t0 >= cfg.runtime.engage_stream_s, cfg.runtime.engage_stream_s + 5, "setpoint stream")
        self.pending_mode = Px4Mode.OFFBOARD
        await self._set_mode(Px4Mode.OFFBOARD)
        await self._wait(lambda: self.tel.hb is not None and self.tel.hb.custom_mode == Px4Mode.OFFBOARD,
                         cfg.runtime.mode_confirm_timeout_s, "HEARTBEAT to show OFFBOARD")
        self.expected_mode, self.pending_mode, self.engaged = Px4Mode.OFFBOARD, None, True
        self._statustext(f"antx: OFFBOARD engaged, {self.exp.name}", MavSeverity.NOTICE)
        self.terminal.event("OFFBOARD engaged")
        if self.opts.takeoff:
            try:
                ack = await link.arm(timeout_s=cfg.link.command_timeout_s, retries=cfg.link.command_retries)
            except LinkTimeout:
                # every ACK lost (a lossy link; the vehicle may well have armed): as for the
                # mode, the vehicle's HEARTBEAT is the authority, waited for below
                self.terminal.event("arming: no COMMAND_ACK, waiting for the armed HEARTBEAT")
            else:
                if not ack.accepted:
                    raise LinkError(f"arming refused ({ack.result_name})")
            await self._wait(lambda: self.tel.hb is not None and self.tel.hb.armed, 3.0, "armed HEARTBEAT")
            self.terminal.event(f"armed, climbing to {alt:.1f} m")
        # from here the supervisor flies the flight (climb, experiment, hold, hand-back)
        await self.flight_over.wait()

    async def _preflight_analysis(self) -> None:
        """Before the NDI may take over: the nominal linear loop of the loaded model and gains
        (analysis.preflight) must be stable with positive margins. Otherwise refuse, in one
        line naming the channel and margin (``--force`` flies it anyway, guard on)."""
        job = self._preflight_job or self._start_preflight()
        res = await job
        if res.ok:
            how = " (kept from an earlier flight of this model, gains and code)" if getattr(res, "cached", False) else ""
            self.terminal.event(f"pre-flight analysis{how}: {res.message}")
            return
        if self.opts.force:
            self.terminal.event(f"{res.message} (--force: flying the NDI anyway, the guard is on)")
            return
        raise PreflightRefused(res.message)

    def _start_preflight(self) -> asyncio.Future:
        """The pre-flight analysis in a worker thread. It needs only the model and the
        controller configuration, so it starts with the daemon (``startup``) and runs while the
        emulator boots and the vehicle is set up: importing python-control and the margins
        took ~1.3 s of every NDI flight's start-up, in line before OFFBOARD."""
        cfg = self.cfg
        model = self.opts.model

        def run() -> Any:
            # the same model, gains, code and libraries give the same answer: kept between
            # flights (runtime/preflight_cache.py), python-control is then not even imported
            key = preflight_cache.preflight_key(model, cfg.controller, cfg.controller.output, cfg.controller.rate_hz)
            kept = preflight_cache.load(key)
            if kept is not None and {"ok", "message"} <= kept.keys():
                return SimpleNamespace(**kept, cached=True)
            from ..analysis import preflight

            res = preflight(model, cfg.controller, cfg.controller.output, cfg.controller.rate_hz)
            preflight_cache.store(key, res)
            return res

        job = asyncio.ensure_future(asyncio.to_thread(run))
        # a flight that ends before it is awaited (no vehicle, interrupted) must not leave an
        # unretrieved error behind
        job.add_done_callback(lambda f: f.cancelled() or f.exception())
        self._preflight_job = job
        return job

    def _build_laws(self) -> None:
        cfg = self.cfg
        self.laws = {
            Law.NDI: Controller(cfg.controller, self.opts.model, self.hover_thrust),
            Law.BASELINE: BaselineController(cfg.controller, self.hover_thrust,
                                             BaselineGains.from_params(cfg.controller.baseline, self.vehicle_params)),
        }
        for note in getattr(self.laws[Law.NDI], "notes", ()):
            self.terminal.event(f"ndi: {note}")

    async def _read_params(self, names: tuple[str, ...]) -> dict[str, float]:
        """The vehicle's values of ``names`` (all requests in flight at once); a parameter the
        vehicle does not have is left out (the law then uses its config value)."""
        assert self.link is not None
        link = self.link

        async def one(name: str) -> tuple[str, float] | None:
            try:
                return name, float((await link.get_param(name, timeout_s=0.5, retries=1)).value)
            except AntxError:
                return None

        got = await asyncio.gather(*(one(n) for n in names))
        return dict(g for g in got if g is not None)

    def _ground_guess(self) -> float:
        return self.tel.pos.z_m if self.tel.pos is not None else 0.0

    def _airborne_in_hold(self) -> bool:
        hb, ext = self.tel.hb, self.tel.ext
        if hb is None or not hb.armed:
            return False
        in_hold = hb.custom_mode in (Px4Mode.POSCTL, Px4Mode.ALTCTL, Px4Mode.AUTO_LOITER)
        airborne = ext is None or ext.in_air
        return in_hold and airborne

    def _preflight_checks(self) -> None:
        hb = self.tel.hb
        if hb is not None and hb.system_status >= MavState.CRITICAL:  # or EMERGENCY, POWEROFF, ...
            raise LinkError(f"pre-flight: the vehicle is in a failsafe (system_status {hb.system_status})")
        pct = self._battery_pct()
        if pct is not None and pct < self.safety_limits.battery_land_pct:
            raise LinkError(f"pre-flight: battery {pct:.0f} % below safety.battery_land_pct {self.safety_limits.battery_land_pct:g} %")
        if self.tel.pos is None:
            raise LinkError("pre-flight: no local position (LOCAL_POSITION_NED) from the vehicle")

    async def heartbeat_loop(self) -> None:
        assert self.link is not None
        while not self.done.is_set():
            self.link.send_heartbeat()
            self.gc.step()      # the phases without ticks (take-off wait, hand-back)
            try:
                await asyncio.wait_for(self.done.wait(), 1.0)
            except TimeoutError:
                pass

    async def display_loop(self) -> None:
        if self.terminal.progress is None:
            return      # no progress line to draw (not a terminal, --json, serve)
        while not self.done.is_set():
            now = self.now()
            el = self.sup.experiment_elapsed(now) or 0.0
            s = self.stats.summary() if self.stats.ticks > 1 else None
            txt = f"{s.rate_hz:6.1f} Hz  miss {s.deadline_miss_pct:4.1f} %  lat p99 {s.latency_ms_p99:5.2f} ms" if s else ""
            self.terminal.update(self.phase_name, min(el, self.exp.total_s), txt)
            try:
                await asyncio.wait_for(self.done.wait(), 0.25)
            except TimeoutError:
                pass

    # ------------------------------------------------------------------ main

    async def main_loop(self) -> None:
        async with asyncio.TaskGroup() as tg:
            tg.create_task(self.control_loop())
            tg.create_task(self.heartbeat_loop())
            tg.create_task(self.display_loop())
            mission = tg.create_task(self.mission())
            stopper = tg.create_task(self.stop_event.wait())
            try:
                done, _ = await asyncio.wait({mission, stopper}, return_when=asyncio.FIRST_COMPLETED)
                if stopper in done and not mission.done():
                    self._apply(self.now(), self.sup.interrupt(self.now()))
                    mission.cancel()
                elif mission.done() and mission.exception() is None:
                    stopper.cancel()
            finally:
                if not self.sup.over:
                    exc = mission.exception() if mission.done() and not mission.cancelled() else None
                    if isinstance(exc, (_Interrupted, _FlightOver)) or exc is None:
                        self._apply(self.now(), self.sup.interrupt(self.now()))
                    else:
                        self._apply(self.now(), self.sup.fail(self.now(), str(exc)))
                await self._finish_flight()
                self.done.set()
                stopper.cancel()

    async def _finish_flight(self) -> None:
        """Hand back if still engaged, then land if asked (from the mission's end or an abort)."""
        if self.link is None:
            return
        if not self.handed_back and (self.streaming or self.engaged):
            self.streaming = False
            self.handed_back = True
            await self._handback()
        elif self.handed_back and self.engaged and self.sup.outcome != Outcome.OVERRIDE:
            try:
                await asyncio.wait_for(self.handback_done.wait(), 10.0)
            except TimeoutError:
                pass
        if self.sup.outcome == Outcome.OVERRIDE and self.engaged:
            # record the vehicle's next HEARTBEAT: the log shows the operator's mode held after
            # we stopped (we never switch back)
            t0 = self.tel.hb_wall
            try:
                await self._wait_wall(lambda: self.tel.hb_wall > t0, 2.0, "the HEARTBEAT after the override")
            except AntxError:
                pass
        # land-or-not is the supervisor's (--land, or the LAND action of a low battery)
        if self.sup.land and self.engaged:
            await self._land()

    async def _land(self) -> None:
        assert self.link is not None
        self._statustext("antx: landing (AUTO.LAND)", MavSeverity.NOTICE)
        self.terminal.event("landing")
        self.pending_mode = Px4Mode.AUTO_LAND
        try:
            await self._set_mode(Px4Mode.AUTO_LAND)
            self.expected_mode = Px4Mode.AUTO_LAND
            t0 = time.monotonic()
            limit = self.cfg.runtime.landed_timeout_s
            ev = asyncio.Event()
            self._wakers.add(ev)
            try:
                while self.tel.hb is None or self.tel.hb.armed:
                    if time.monotonic() - t0 > limit and not self.opts.lockstep:
                        raise LinkError(f"vehicle not disarmed {limit:g} s after LAND")
                    if self.stop_event.is_set() and self._sigints > 0 and self.outcome != "interrupted":
                        break
                    await self._until(None, ev, 0.1)   # woken by the next HEARTBEAT
            finally:
                self._wakers.discard(ev)
            self.terminal.event("landed and disarmed")
        except AntxError as exc:
            self.terminal.event(f"landing: {exc}")

    async def shutdown(self) -> None:
        if self.link is not None:
            for msg in self._intervals_set:  # best effort: give the vehicle its default streams back
                try:
                    await self.link.set_message_interval(msg, None, timeout_s=0.3, retries=0)
                except AntxError:
                    pass
            await self.link.aclose()
        if self.emulator is not None:
            await self.emulator.stop()
        if self.live is not None:
            self.live.stop()
        self.terminal.close()

    def summary(self, duration_s: float) -> dict[str, Any]:
        s = self.stats.summary()
        tracking: dict[str, Any] = {}
        if self.record is not None and self.record.t:
            r = self.record
            tracking[_TRACK_KEY.get(r.axis, r.axis)] = tracking_metrics(r.t, r.cmd, r.filt, r.meas, smooth_hz=2.0).as_dict()
        return {
            "experiment": self.exp.name,
            "outcome": self.outcome or "error",
            "law": self.opts.law,
            "duration_s": round(duration_s, 3),
            "log": str(self.log_path) if self.log_path else None,
            "output": self.cfg.controller.output,
            "tracking": _finite(tracking),
            "loop": _finite({"rate_hz": s.rate_hz, "deadline_miss_pct": s.deadline_miss_pct,
                             "latency_ms_p50": s.latency_ms_p50, "latency_ms_p99": s.latency_ms_p99,
                             "period_jitter_ms_p99": s.period_jitter_ms_p99, "ticks": s.ticks,
                             "compute_us_p99": s.compute_us_p99}),
            "safety_events": self.safety_events,
            "link": _link_stats(self.link),
        }

    async def run(self) -> dict[str, Any]:
        t0 = time.monotonic()
        # A 0.2 ms GIL switch interval (default 5 ms). It was set against a flight-log writer
        # thread, which is a process now; in flight the only other threads here are asyncio's
        # (child watcher, executor), idle. It still helps, measured on the 2-core machine
        # (250 Hz doublet_w in real time, bundled emulator, 4 alternated runs each): deadline
        # misses 0.80 / 1.07 / 0.87 / 0.83 % with it, 2.62 / 1.89 / 2.30 / 3.29 % without.
        # Why is not established; drop it only with a measurement that says it no longer helps.
        old_switch = sys.getswitchinterval()
        sys.setswitchinterval(2e-4)
        error: AntxError | None = None
        try:
            await self.startup()
            self.gc.start()        # garbage collection between ticks from here (gcpolicy.py)
            await self.main_loop()
        except* _Interrupted:
            self.sup.interrupt(self.now())
        except* _FlightOver:
            pass
        except* AntxError as eg:
            error = eg.exceptions[0]  # type: ignore[assignment]
            self.sup.fail(self.now(), str(error))
        finally:
            try:
                summary = self.summary(time.monotonic() - t0)
                if error is not None:
                    summary["error"] = str(error)
                self._log_rx()      # what came in after the last drain's end (link closed)
                if self.log is not None:
                    self._log("/flight/summary", summary, self._vehicle_time)
                    self.log.finish()
                await self.shutdown()
            finally:
                self.gc.stop()
                sys.setswitchinterval(old_switch)
        if error is not None and not self.engaged:
            raise error
        return summary


#: The hand-back's DO_SET_MODE is resent this often [s] while unacknowledged: five requests
#: within PX4's default COM_OF_LOSS_T (1 s) after the stream stopped.
HANDBACK_RETRY_S = 0.2


class PreflightRefused(AntxError):
    """The pre-flight analysis refuses the NDI (one line; nothing was armed)."""

    exit_code = 1


class _Interrupted(Exception):
    pass


class _FlightOver(Exception):
    pass


_TRACK_KEY = {"u": "u", "v": "v", "w": "w", "yaw_angle": "yaw", "yaw": "yaw"}


#: experiment channel -> (on the Reference, field name) of its excitation value
_CHANNEL_FIELD = {
    "roll": (False, "roll"), "pitch": (False, "pitch"), "yaw": (False, "yaw"), "thrust": (False, "thrust"),
    "u": (True, "u_m_s"), "v": (True, "v_m_s"), "w": (True, "w_m_s"), "yaw_angle": (True, "yaw_offset_rad"),
}


def _inj_value(channel: str, ref: Reference, inj: Injection) -> float:
    spec = _CHANNEL_FIELD.get(channel)
    if spec is None:
        return 0.0
    return getattr(ref if spec[0] else inj, spec[1])


#: LinkStats counters logged in /stats/link as ``rx_<name>`` (besides the fields above them)
_LINK_REJECTS = ("accepted", "bad_data", "duplicate", "unknown_id", "other_sysid", "bad_value",
                 "time_backwards")


def _link_stats(link: VehicleLink | None) -> dict[str, int]:
    if link is None:
        return {}
    from dataclasses import asdict

    return {k: v for k, v in asdict(link.stats).items() if isinstance(v, int)}


def _finite(d: Any) -> Any:
    # floats as builtin floats: a numpy float64 in the summary made the log's writer process
    # import numpy to unpickle it (0.2-0.4 s of CPU at the end of every flight)
    if isinstance(d, dict):
        return {k: _finite(v) for k, v in d.items()}
    if isinstance(d, float):
        return float(d) if math.isfinite(d) else None
    return d


def _asdict(obj: Any) -> Any:
    from dataclasses import asdict, is_dataclass

    return asdict(obj) if is_dataclass(obj) else obj


def fly(opts: FlyOptions) -> int:
    daemon_holder: dict[str, Daemon] = {}

    async def _main() -> dict[str, Any]:
        d = Daemon(opts)
        daemon_holder["d"] = d
        return await d.run()

    summary = asyncio.run(_main())
    if opts.json_output:
        print(json.dumps(summary, indent=2))
    else:
        def f(x: Any, spec: str) -> str:
            return "n/a" if x is None else format(x, spec)

        lp = summary["loop"]
        print(f"{summary['experiment']}: {summary['outcome']} in {summary['duration_s']:.1f} s, log {summary['log']}")
        print(f"  loop {f(lp.get('rate_hz'), '.1f')} Hz, deadline misses {f(lp.get('deadline_miss_pct'), '.2f')} %, "
              f"latency p50 {f(lp.get('latency_ms_p50'), '.2f')} ms, p99 {f(lp.get('latency_ms_p99'), '.2f')} ms")
        for ax, m in summary["tracking"].items():
            print(f"  {ax}: rms error {f(m.get('rms_error'), '.3f')}, overshoot {f(m.get('overshoot_pct'), '.1f')} %, "
                  f"rise time {f(m.get('rise_time_s'), '.2f')} s")
        for e in summary["safety_events"]:
            print(f"  safety: t={e['time_s']:.2f} s {e['kind']} -> {e['action']}")
        if "error" in summary:
            print(f"  error: {summary['error']}")
    return OUTCOME_EXIT.get(summary["outcome"], 1)

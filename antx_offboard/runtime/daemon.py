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

Data flow per tick (DESIGN.md): telemetry -> state -> safety -> experiment phase -> controller
-> command -> link + log. Everything in that chain is the pure core; this module wires it.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import signal
import sys
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from .. import __version__
from ..config import Config
from ..control import Controller, HoldPoint, Injection, Reference
from ..errors import AntxError, LinkError
from ..experiments import Experiment, Phase, Sequencer
from ..flightlog.writer import FlightLog, flight_log_path
from ..link import px4_mode
from ..link.messages import Attitude, ExtendedSysState, Heartbeat, LocalPosition, SysStatus, BatteryStatus
from ..link.vehicle_link import LinkTimeout, MavLink
from ..metrics import tracking_metrics
from ..model import Model, model_to_dict
from ..safety import Action, Latch, SafetyInput, apply_overrides, evaluate
from ..state import VehicleState
from .embedded import EmbeddedEmulator
from .stats import LoopStats

__all__ = ["FlyOptions", "Daemon", "fly"]

OUTCOME_EXIT = {"completed": 0, "aborted": 1, "override": 1, "link_lost": 1, "interrupted": 130, "error": 1}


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
        self.link: MavLink | None = None
        self.log: FlightLog | None = None
        self.emulator: EmbeddedEmulator | None = None
        self.stop_event = asyncio.Event()
        self.done = asyncio.Event()
        self.outcome: str | None = None
        self.stats = LoopStats(self.period_s)
        self.safety_limits = apply_overrides(self.cfg.safety, self.exp.limits)
        self.latch = Latch()
        self.safety_events: list[dict[str, Any]] = []
        self.events_log: list[str] = []
        # control state
        self.streaming = False            # setpoints are being sent
        self.controlling = False          # the controller (vs idle ground setpoints) drives them
        self.handed_back = False          # once True: never stream again in this run
        self.engaged = False              # OFFBOARD confirmed
        self.expected_mode: int | None = None
        self.pending_mode: int | None = None
        self.climbing = False
        self.controller: Controller | None = None
        self.ctl_state = None
        self.hold: HoldPoint | None = None
        self.hover_thrust = opts.model.hover_thrust
        self.seq = Sequencer(self.exp, self.cfg.controller.output)
        self.seq_state = None
        self.seq_t0: float | None = None
        self.phase_name = "connect"
        self.last_tick_att_time: float | None = None
        self.record = _Record(self.exp.channel) if self.exp.injection == "reference" else None
        self.engage_xy = (0.0, 0.0)
        self.ground_z = 0.0
        self.flight_t0_wall = time.monotonic()
        self.last_stats_log = -math.inf
        # events go to stderr as lines in every mode; the live progress bar only on a terminal
        # and not with --json
        self.terminal = _Terminal(opts.display, self.exp.total_s, self.exp.name, live=not opts.json_output)
        self.log_path: Path | None = None
        self._sigints = 0
        self._vehicle_time = 0.0
        self.flight_over = asyncio.Event()    # the flight part ended (experiment end or safety action)
        self.handback_done = asyncio.Event()
        self.force_land = False               # a LAND safety action asks for landing regardless of --land
        self.connect_url = ""
        self._rx_prev: tuple[int, float] = (0, 0.0)
        self._last_tick_wall = time.monotonic()
        self._tick_pending = False
        self._abort_t: float | None = None     # when a soft limit aborted the excitation
        self._intervals_set: list[int] = []    # message ids whose interval we changed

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
        self.opts.log_dir.mkdir(parents=True, exist_ok=True)
        self.log_path = flight_log_path(self.opts.log_dir, self.exp.name, datetime.now(timezone.utc))
        self.log = FlightLog(self.log_path, metadata=self._metadata(), config=self.cfg.log)
        self.log.__enter__()
        lc = self.cfg.link
        hooks = {}
        if self.cfg.log.raw_mavlink:
            log = self.log
            # link hook times are monotonic ns; the log's log_time is wall-clock ns
            hooks = {"rx_hook": lambda data, _t: log.write_raw("rx", data, time.time_ns(), int(self._vehicle_time * 1e9)),
                     "tx_hook": lambda data, _t: log.write_raw("tx", data, time.time_ns(), int(self._vehicle_time * 1e9))}
        self.link = await MavLink.open(connect, sysid=lc.sysid, compid=lc.compid,
                                       target_sysid=lc.target_sysid, target_compid=lc.target_compid,
                                       command_timeout_s=lc.command_timeout_s, command_retries=lc.command_retries,
                                       **hooks)
        self.connect_url = connect
        self.link.on_message(self._on_message)
        if self.opts.connect is None:
            port = self.link.local_address[1]
            args = ["--offboard-port", str(port), "--bind-offboard-port", "0", "--bind-gcs-port", "0",
                    "--rate", f"{self.cfg.controller.rate_hz:g}", "--model", self.opts.model_path,
                    *self.opts.emulator_args]
            if self.opts.lockstep:
                args.append("--lockstep")
            self.emulator = EmbeddedEmulator(tuple(args))
            ready = await self.emulator.start()
            # talk first so the emulator's offboard link knows us at once
            self.connect_url = f"bundled emulator (pid {ready['pid']}, offboard udp {ready['offboard']['bind'][1]}, "\
                               f"GCS link sends to udp {ready['gcs']['remote'][1]})"
            self.link.send_heartbeat()
            self.terminal.event(f"started {self.connect_url}")

    def _metadata(self) -> dict[str, dict[str, str]]:
        return {
            "flight": {
                "experiment": self.exp.name, "connect": self.opts.connect or "bundled emulator",
                "output": self.cfg.controller.output, "rate_hz": f"{self.cfg.controller.rate_hz:g}",
                "lockstep": str(self.opts.lockstep).lower(), "takeoff": str(self.opts.takeoff).lower(),
                "land": str(self.opts.land).lower(), "start_utc": datetime.now(timezone.utc).isoformat(),
            },
            "software": {"name": "antx-offboard", "version": __version__, "python": sys.version.split()[0],
                         "command_line": self.opts.command_line},
            "config": {"yaml": json.dumps(_asdict(self.cfg))},
            "model": {"path": self.opts.model_path, "yaml": json.dumps(model_to_dict(self.opts.model))},
            "experiment": {"name": self.exp.name, "yaml": json.dumps(self.exp.raw) if getattr(self.exp, "raw", None) else self.exp.name},
        }

    # ------------------------------------------------------------------ reader

    def _on_message(self, msg: Any) -> None:
        wall = time.monotonic()
        t = self.tel
        if isinstance(msg, Attitude):
            if msg.sysid != self.cfg.link.target_sysid:
                return
            t.att, t.att_wall = msg, wall
            self._vehicle_time = max(self._vehicle_time, msg.time_boot_s)
            self._maybe_tick()
            self._log("/vehicle/attitude", {
                "t_s": msg.time_boot_s, "roll_rad": msg.roll_rad, "pitch_rad": msg.pitch_rad, "yaw_rad": msg.yaw_rad,
                "p_rad_s": msg.p_rad_s, "q_rad_s": msg.q_rad_s, "r_rad_s": msg.r_rad_s}, msg.time_boot_s)
        elif isinstance(msg, LocalPosition):
            if msg.sysid != self.cfg.link.target_sysid:
                return
            t.pos, t.pos_wall = msg, wall
            vs = self._state()
            u, v, w = vs.body_velocity if vs is not None else (math.nan,) * 3
            self._log("/vehicle/local_position", {
                "t_s": msg.time_boot_s, "x_m": msg.x_m, "y_m": msg.y_m, "z_m": msg.z_m, "vx_m_s": msg.vx_m_s,
                "vy_m_s": msg.vy_m_s, "vz_m_s": msg.vz_m_s, "u_m_s": u, "v_m_s": v, "w_m_s": w}, msg.time_boot_s)
        elif isinstance(msg, Heartbeat):
            if msg.sysid != self.cfg.link.target_sysid or msg.compid != self.cfg.link.target_compid:
                return
            t.hb, t.hb_wall = msg, wall
            # an operator mode change stops commanding at once, before the next tick (the tick's
            # safety evaluation would see it too; acting here saves up to one period)
            if self.engaged and self.streaming and msg.custom_mode not in (self.expected_mode, self.pending_mode):
                now = self.now()
                self.latch = Latch(Action.STOP, self.latch.reported | {"mode_change"}, True, ())
                self._safety_event(now, "mode_change", "stop", float(msg.custom_mode), float(self.expected_mode or 0),
                                   f"mode {msg.mode_name} by operator: stopped")
                self._act(Action.STOP, "mode_change")
            self._log("/vehicle/status", {
                "t_s": self._vehicle_time, "armed": msg.armed, "custom_mode": msg.custom_mode,
                "mode": msg.mode_name, "system_status": msg.system_status,
                "battery_pct": self._battery_pct() if self._battery_pct() is not None else -1.0,
                "landed_state": t.ext.landed_state if t.ext else 0}, self._vehicle_time)
        elif isinstance(msg, SysStatus):
            t.sys_status = msg
        elif isinstance(msg, BatteryStatus):
            t.battery = msg
        elif isinstance(msg, ExtendedSysState):
            t.ext = msg

    def _maybe_tick(self) -> None:
        """Schedule a tick for a fresh attitude sample, to run right after the datagram it came
        in has been dispatched whole (the vehicle batches ATTITUDE with LOCAL_POSITION_NED of
        the same step): no task switch and no wait for a second stream."""
        att = self.tel.att
        if att is None or self.tel.pos is None or self._tick_pending:
            return
        last = self.last_tick_att_time
        if last is not None and att.time_boot_s < last + 0.5 * self.period_s:
            return  # not a new sample period yet (telemetry faster than the loop)
        self._tick_pending = True
        asyncio.get_running_loop().call_soon(self._fresh_tick)

    def _fresh_tick(self) -> None:
        self._tick_pending = False
        if not self.done.is_set():
            self._tick(True)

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
        switch between receipt and setpoint); this task ticks only when none came in time."""
        wd = self.cfg.runtime.lockstep_timeout_s if self.opts.lockstep else 1.5 * self.period_s
        while not self.done.is_set():
            delay = self._last_tick_wall + wd - time.monotonic()
            if delay > 0:
                await asyncio.sleep(delay)
                continue
            self._tick(False)

    def _tick(self, fresh: bool) -> None:
        start = time.monotonic()
        self._last_tick_wall = start
        att = self.tel.att
        vs = self._state()
        if att is not None and fresh:
            self.last_tick_att_time = att.time_boot_s
        now = self.now()
        if not self.streaming or self.link is None or vs is None:
            self._after_tick(now)
            return
        # ---- safety
        if self.controlling:
            verdict = evaluate(self._safety_input(now, vs), self.safety_limits)
            prev = self.latch.action
            self.latch = self.latch.update(verdict)
            for ev in self.latch.new:
                self._safety_event(now, ev.kind, ev.action.name.lower(), ev.value, ev.limit, ev.message)
            if self.latch.action >= Action.HANDBACK:
                self._act(self.latch.action, self.latch.new[0].kind if self.latch.new else "")
                self._after_tick(now)
                return
            if self.latch.action == Action.HOLD and prev < Action.HOLD and self.seq_state is not None:
                self.seq_state = self.seq.abort(self.seq_state, self._exp_time(now))
                self._statustext("antx: excitation aborted, holding", 4)
        # ---- experiment phase
        ref, inj, excite = Reference(), Injection(), False
        if self.seq_state is not None:
            tick = self.seq.step(self.seq_state, self._exp_time(now))
            self.seq_state = tick.state
            ref, inj = tick.reference, tick.injection
            # position feedback is off while exciting; for reference doublets also through the
            # recovery, so the response to the last step is the velocity loop's alone (as flown
            # in the thesis) and the tracking figures measure the NDI loop, not the hold loop
            excite = tick.phase == Phase.EXCITE or (tick.phase == Phase.RECOVER and self.exp.injection == "reference")
            if tick.changed:
                self._phase_changed(now, tick.phase.name.lower())
                if tick.phase in (Phase.RECOVER, Phase.ABORTED) and self.hold is not None:
                    # hold where the excitation left the vehicle (position feedback was off
                    # during it): the recovery is then a pure velocity-zero response, and the
                    # vehicle does not dash back across the geofence box
                    self.hold = HoldPoint(vs.x_m, vs.y_m, vs.z_m, self.hold.yaw_rad)
            if tick.phase == Phase.ABORTED and self._abort_t is None:
                self._abort_t = now
            # done: hand back. Aborted (soft limit): hold hover under the controller for the
            # experiment's recovery time first, then hand back
            held = self._abort_t is not None and now - self._abort_t >= max(self.exp.recover_s, 3.0)
            if (tick.phase == Phase.DONE or held) and not self.handed_back:
                if tick.phase == Phase.DONE and self.latch.action < Action.HOLD:
                    self.outcome = self.outcome or "completed"
                else:
                    self.outcome = self.outcome or "aborted"
                self._act(Action.HANDBACK, "experiment_end")
                self._after_tick(now)
                return
            if excite or tick.phase == Phase.RECOVER:
                self._log("/excitation", {"t_s": now, "channel": self.exp.channel,
                                          "value": _inj_value(self.exp.channel, ref, inj),
                                          "phase": tick.phase.name.lower()}, now)
        # ---- controller
        if self.controlling and self.controller is not None:
            self.ctl_state, out = self.controller.step(self.ctl_state, vs, ref, inj, self.period_s, self.hold, excite)
            cmd = out.command
            if not out.finite:
                self._safety_event(now, "non_finite", "handback", math.nan, 0.0, "non-finite controller output")
                self._act(Action.HANDBACK, "non_finite")
                self._after_tick(now)
                return
            self._send(cmd)
            self._log_control(now, ref, inj, out)
            if self.record is not None and self.seq_state is not None and self.seq_state.phase in (Phase.EXCITE, Phase.RECOVER):
                c, f, m = _axis_samples(self.exp.channel, ref, out, vs, self.hold)
                self.record.t.append(now)
                self.record.cmd.append(c)
                self.record.filt.append(f)
                self.record.meas.append(m)
        else:
            self._send_idle()
        latency = (time.monotonic() - self.tel.att_wall) if fresh else None
        # period/jitter on the daemon clock (vehicle time in lockstep); compute and latency on the wall
        self.stats.tick(now, time.monotonic() - start, latency)
        self._after_tick(now)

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
                                          "rx_out_of_order": c.out_of_order, "rx_rate_hz": rate}, now)

    def _exp_time(self, now: float) -> float:
        return now - (self.seq_t0 if self.seq_t0 is not None else now)

    def _safety_input(self, now: float, vs: VehicleState) -> SafetyInput:
        wall = time.monotonic()
        if self.opts.lockstep:
            # vehicle time only moves with telemetry: staleness is a wall-clock matter here
            att_age = 0.0 if wall - self.tel.att_wall < self.cfg.runtime.lockstep_timeout_s else math.inf
            pos_age = 0.0 if wall - self.tel.pos_wall < self.cfg.runtime.lockstep_timeout_s else math.inf
        else:
            att_age, pos_age = wall - self.tel.att_wall, wall - self.tel.pos_wall
        hb = self.tel.hb
        elapsed = self._exp_time(now) if self.seq_t0 is not None else None
        return SafetyInput(
            now_s=now, state=vs, attitude_age_s=att_age, position_age_s=pos_age,
            engage_x_m=self.engage_xy[0], engage_y_m=self.engage_xy[1], ground_z_m=self.ground_z,
            battery_pct=self._battery_pct(), engaged=self.engaged, expected_mode=self.expected_mode,
            pending_mode=self.pending_mode, vehicle_mode=hb.custom_mode if hb else None,
            armed=hb.armed if hb else True, climbing=self.climbing,
            experiment_elapsed_s=elapsed, experiment_total_s=self.exp.total_s if elapsed is not None else None,
        )

    def _send(self, cmd: Any) -> None:
        assert self.link is not None
        if not self.streaming:  # an operator change arrived between safety and send
            return
        if self.cfg.controller.output == "rates":
            self.link.send_rates(cmd.roll_rate_rad_s, cmd.pitch_rate_rad_s, cmd.yaw_rate_rad_s, cmd.thrust)
        else:
            self.link.send_torque(cmd.roll, cmd.pitch, cmd.yaw, cmd.thrust)

    def _send_idle(self) -> None:
        """Pre-arm stream on the ground: zero rates/torques, zero thrust (PX4 needs a stream)."""
        assert self.link is not None
        if self.cfg.controller.output == "rates":
            self.link.send_rates(0.0, 0.0, 0.0, 0.0)
        else:
            self.link.send_torque(0.0, 0.0, 0.0, 0.0)

    def _log_control(self, now: float, ref: Reference, inj: Injection, out: Any) -> None:
        st = out.status
        self._log("/reference", {"t_s": now, **st.reference}, now)
        self._log("/controller", {"t_s": now, **st.internals}, now)
        cmd = out.command
        if self.cfg.controller.output == "rates":
            vals = (cmd.roll_rate_rad_s, cmd.pitch_rate_rad_s, cmd.yaw_rate_rad_s, cmd.thrust)
        else:
            vals = (cmd.roll, cmd.pitch, cmd.yaw, cmd.thrust)
        self._log("/command", {"t_s": now, "output": self.cfg.controller.output, "roll": vals[0], "pitch": vals[1],
                               "yaw": vals[2], "thrust": vals[3], "injection_roll": inj.roll,
                               "injection_pitch": inj.pitch, "injection_yaw": inj.yaw,
                               "injection_thrust": inj.thrust}, now)

    # ------------------------------------------------------------------ actions

    def _act(self, action: Action, kind: str) -> None:
        """Act on a latched safety action or the experiment's end (from the tick)."""
        if self.handed_back:
            return
        self.streaming = False
        self.controlling = False
        self.handed_back = True
        if action == Action.STOP:
            self.outcome = self.outcome or "override"
            self.terminal.event("operator mode change: stopped commanding, not re-engaging")
        else:
            if kind == "stale_telemetry":
                self.outcome = self.outcome or "link_lost"
            elif kind != "experiment_end":
                self.outcome = self.outcome or "aborted"
            asyncio.get_running_loop().create_task(self._handback(land=(action == Action.LAND)))
        self.flight_over.set()

    async def _handback(self, land: bool) -> None:
        assert self.link is not None
        self.pending_mode = px4_mode.AUTO_LOITER
        self._statustext("antx: handing back to AUTO.LOITER", 5)
        try:
            await self._set_mode(px4_mode.AUTO_LOITER)
            self.expected_mode = px4_mode.AUTO_LOITER
            # confirmed by the vehicle's HEARTBEAT (1 Hz), not just the ACK
            await self._wait_wall(lambda: self.tel.hb is not None and self.tel.hb.custom_mode == px4_mode.AUTO_LOITER,
                                  self.cfg.runtime.mode_confirm_timeout_s, "HEARTBEAT to show AUTO.LOITER")
            self.terminal.event("handed back: AUTO.LOITER")
        except AntxError as exc:
            self.terminal.event(f"hand-back: {exc}")
        finally:
            self.handback_done.set()
        if land:
            self.force_land = True

    def _safety_event(self, now: float, kind: str, action: str, value: float, limit: float, message: str) -> None:
        rel = now - (self.seq_t0 if self.seq_t0 is not None else now)
        self.safety_events.append({"time_s": round(rel, 4), "kind": kind, "action": action})
        self._log("/safety/event", {"t_s": now, "kind": kind, "action": action,
                                    "value": value if math.isfinite(value) else -1.0,
                                    "limit": limit if math.isfinite(limit) else -1.0, "message": message}, now)
        self._statustext(f"antx: {message}"[:50], 4 if action in ("warn", "hold") else 2)
        self.terminal.event(f"safety: {kind} -> {action}: {message}")

    def _phase_changed(self, now: float, phase: str) -> None:
        self.phase_name = phase
        self._log("/experiment/phase", {"t_s": now, "experiment": self.exp.name, "phase": phase,
                                        "elapsed_s": self._exp_time(now)}, now)
        self._statustext(f"antx: {self.exp.name} {phase}", 6)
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
        self.terminal.event(f"{signal.Signals(sig).name}: aborting, handing back")

    # ------------------------------------------------------------------ mission

    async def _set_mode(self, custom_mode: int) -> None:
        assert self.link is not None
        main, sub = px4_mode.split_custom_mode(custom_mode)
        try:
            ack = await self.link.command_long(
                176, (1.0, float(main), float(sub), 0, 0, 0, 0),  # MAV_CMD_DO_SET_MODE, base 1 = custom
                timeout_s=self.cfg.link.command_timeout_s, retries=self.cfg.link.command_retries)
        except LinkTimeout:
            # every ACK lost (a lossy link): the vehicle's HEARTBEAT is the authority on its mode
            hb = self.tel.hb
            if hb is not None and hb.custom_mode == custom_mode:
                return
            raise
        if not ack.accepted:
            raise LinkError(f"DO_SET_MODE {px4_mode.mode_name(custom_mode)} refused ({ack.result_name})")

    async def _wait_wall(self, cond, timeout_s: float, what: str) -> None:
        """Wait for ``cond()`` on the wall clock (after we stopped streaming, a lockstep vehicle
        runs in real time)."""
        t0 = time.monotonic()
        while not cond():
            if time.monotonic() - t0 > timeout_s:
                raise LinkError(f"timed out after {timeout_s:g} s waiting for {what}")
            await asyncio.sleep(0.01)  # polling the telemetry cache, not synchronisation

    async def _wait(self, cond, timeout_s: float, what: str) -> None:
        """Wait for ``cond()`` on every tick/message, ``timeout_s`` of the daemon clock."""
        t0 = self.now()
        wall0 = time.monotonic()
        wall_limit = timeout_s if not self.opts.lockstep else max(timeout_s, self.cfg.runtime.lockstep_timeout_s) * 20
        while not cond():
            if self.stop_event.is_set():
                raise _Interrupted()
            if self.flight_over.is_set():
                raise _FlightOver()
            if self.now() - t0 > timeout_s or time.monotonic() - wall0 > wall_limit:
                raise LinkError(f"timed out after {timeout_s:g} s waiting for {what}")
            await asyncio.sleep(0.002)  # polling the telemetry cache, not synchronisation

    async def mission(self) -> None:
        link = self.link
        assert link is not None
        cfg = self.cfg
        self.terminal.event(f"waiting for the vehicle's HEARTBEAT ({self.connect_url})")
        await link.wait_heartbeat(cfg.link.heartbeat_timeout_s)
        # On our link only (PX4 sets intervals per MAVLink instance; the GCS link keeps its
        # streams): ATTITUDE and LOCAL_POSITION_NED at the control rate, and the high-rate
        # streams we do not use off, so the receive path decodes what the loop needs.
        # Restored to the vehicle's defaults when we leave.
        for msg_id, hz in ((30, cfg.controller.rate_hz), (32, cfg.controller.rate_hz),
                           (31, 0.0), (105, 0.0), (33, 0.0), (331, 0.0)):
            try:
                await link.set_message_interval(msg_id, hz)
                self._intervals_set.append(msg_id)
            except AntxError as exc:
                self.terminal.event(f"message interval {msg_id}: {exc}")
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
        self.hold = HoldPoint(vs.x_m, vs.y_m, self.ground_z - alt if self.opts.takeoff else vs.z_m, vs.yaw_rad)
        self.controller = Controller(cfg.controller, self.opts.model, self.hover_thrust)
        self.ctl_state = self.controller.initial_state(vs, self.hold)
        # stream, then OFFBOARD
        self.streaming = True
        self.controlling = not self.opts.takeoff
        t0 = self.now()
        await self._wait(lambda: self.now() - t0 >= cfg.runtime.engage_stream_s, cfg.runtime.engage_stream_s + 5, "setpoint stream")
        self.pending_mode = px4_mode.OFFBOARD
        await self._set_mode(px4_mode.OFFBOARD)
        await self._wait(lambda: self.tel.hb is not None and self.tel.hb.custom_mode == px4_mode.OFFBOARD,
                         cfg.runtime.mode_confirm_timeout_s, "HEARTBEAT to show OFFBOARD")
        self.expected_mode, self.pending_mode, self.engaged = px4_mode.OFFBOARD, None, True
        self._statustext(f"antx: OFFBOARD engaged, {self.exp.name}", 5)
        self.terminal.event("OFFBOARD engaged")
        if self.opts.takeoff:
            ack = await link.command_long(400, (1.0, 0, 0, 0, 0, 0, 0), timeout_s=cfg.link.command_timeout_s,
                                          retries=cfg.link.command_retries)
            if not ack.accepted:
                raise LinkError(f"arming refused ({ack.result_name})")
            await self._wait(lambda: self.tel.hb is not None and self.tel.hb.armed, 3.0, "armed HEARTBEAT")
            self.climbing = True
            vs = self._state()
            assert vs is not None
            self.ctl_state = self.controller.initial_state(vs, self.hold)
            self.controlling = True
            self.terminal.event(f"armed, climbing to {alt:.1f} m")
            target_z = self.hold.z_m
            await self._wait(lambda: self._state() is not None and abs(self._state().z_m - target_z) < 0.15
                             and abs(self._state().vz_m_s) < 0.2, 30.0, f"climb to {alt:.1f} m")
        self.climbing = False
        self.seq_t0 = self.now()
        self.seq_state = self.seq.start(0.0)  # its first tick reports the settle phase
        await self.flight_over.wait()

    def _ground_guess(self) -> float:
        return self.tel.pos.z_m if self.tel.pos is not None else 0.0

    def _airborne_in_hold(self) -> bool:
        hb, ext = self.tel.hb, self.tel.ext
        if hb is None or not hb.armed:
            return False
        in_hold = hb.custom_mode in (px4_mode.POSCTL, px4_mode.ALTCTL, px4_mode.AUTO_LOITER)
        airborne = ext is None or ext.in_air
        return in_hold and airborne

    def _preflight_checks(self) -> None:
        hb, ss = self.tel.hb, self.tel.sys_status
        if hb is not None and hb.system_status >= 5:  # MAV_STATE_CRITICAL / EMERGENCY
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
            try:
                await asyncio.wait_for(self.done.wait(), 1.0)
            except asyncio.TimeoutError:
                pass

    async def display_loop(self) -> None:
        while not self.done.is_set():
            now = self.now()
            el = self._exp_time(now) if self.seq_t0 is not None else 0.0
            s = self.stats.summary() if self.stats.ticks > 1 else None
            txt = f"{s.rate_hz:6.1f} Hz  miss {s.deadline_miss_pct:4.1f} %  lat p99 {s.latency_ms_p99:5.2f} ms" if s else ""
            self.terminal.update(self.phase_name, min(el, self.exp.total_s), txt)
            try:
                await asyncio.wait_for(self.done.wait(), 0.25)
            except asyncio.TimeoutError:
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
                    self.outcome = self.outcome or "interrupted"
                    mission.cancel()
                elif mission.done() and mission.exception() is None:
                    stopper.cancel()
            finally:
                await self._finish_flight()
                self.done.set()
                stopper.cancel()

    async def _finish_flight(self) -> None:
        """Hand back if still engaged, then land if asked (from the mission's end or an abort)."""
        if self.link is None:
            return
        if not self.handed_back and (self.streaming or self.engaged):
            self.streaming = self.controlling = False
            self.handed_back = True
            await self._handback(land=False)
        elif self.handed_back and self.engaged:
            try:
                await asyncio.wait_for(self.handback_done.wait(), 10.0)
            except asyncio.TimeoutError:
                pass
        land = (self.opts.land or self.force_land) and self.outcome not in ("override", "link_lost")
        if land and self.engaged and self.outcome != "interrupted":
            await self._land()
        elif land and self.outcome == "interrupted" and self.force_land:
            await self._land()

    async def _land(self) -> None:
        assert self.link is not None
        self._statustext("antx: landing (AUTO.LAND)", 5)
        self.terminal.event("landing")
        self.pending_mode = px4_mode.AUTO_LAND
        try:
            await self._set_mode(px4_mode.AUTO_LAND)
            self.expected_mode = px4_mode.AUTO_LAND
            t0 = time.monotonic()
            limit = self.cfg.runtime.landed_timeout_s
            while self.tel.hb is None or self.tel.hb.armed:
                if time.monotonic() - t0 > limit and not self.opts.lockstep:
                    raise LinkError(f"vehicle not disarmed {limit:g} s after LAND")
                if self.stop_event.is_set() and self._sigints > 0 and self.outcome != "interrupted":
                    break
                await asyncio.sleep(0.01)  # polling the heartbeat cache
            self.terminal.event("landed and disarmed")
        except AntxError as exc:
            self.terminal.event(f"landing: {exc}")

    async def shutdown(self) -> None:
        if self.link is not None:
            for msg_id in self._intervals_set:  # best effort: give the vehicle its default streams back
                try:
                    await self.link.set_message_interval(msg_id, None, timeout_s=0.3, retries=0)
                except AntxError:
                    pass
            await self.link.aclose()
        if self.emulator is not None:
            await self.emulator.stop()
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
        # The flight-log writer thread holds the GIL for up to the switch interval (5 ms by
        # default) whenever the loop thread releases it for a socket call: a convoy that cost
        # ~0.8 ms per sendto. A 0.2 ms interval bounds that wait well inside one tick.
        old_switch = sys.getswitchinterval()
        sys.setswitchinterval(2e-4)
        error: AntxError | None = None
        try:
            await self.startup()
            await self.main_loop()
        except* _Interrupted:
            self.outcome = self.outcome or "interrupted"
        except* _FlightOver:
            pass
        except* AntxError as eg:
            error = eg.exceptions[0]  # type: ignore[assignment]
            self.outcome = self.outcome or "error"
        finally:
            summary = self.summary(time.monotonic() - t0)
            if error is not None:
                summary["error"] = str(error)
            if self.log is not None:
                self._log("/flight/summary", summary, self._vehicle_time)
                self.log.finish()
            await self.shutdown()
            sys.setswitchinterval(old_switch)
        if error is not None and not self.engaged:
            raise error
        return summary


class _Interrupted(Exception):
    pass


class _FlightOver(Exception):
    pass


_TRACK_KEY = {"u": "u", "v": "v", "w": "w", "yaw_angle": "yaw", "yaw": "yaw"}


def _inj_value(channel: str, ref: Reference, inj: Injection) -> float:
    return {
        "roll": inj.roll, "pitch": inj.pitch, "yaw": inj.yaw, "thrust": inj.thrust,
        "u": ref.u_m_s, "v": ref.v_m_s, "w": ref.w_m_s, "yaw_angle": ref.yaw_offset_rad,
    }.get(channel, 0.0)


def _axis_samples(channel: str, ref: Reference, out: Any, vs: VehicleState, hold: HoldPoint | None) -> tuple[float, float, float]:
    r = out.status.reference
    u, v, w = vs.body_velocity
    if channel == "u":
        return ref.u_m_s, r["u_f_m_s"], u
    if channel == "v":
        return ref.v_m_s, r["v_f_m_s"], v
    if channel == "w":
        return ref.w_m_s, r["w_f_m_s"], w
    from ..state import wrap_pi

    yaw0 = hold.yaw_rad if hold is not None else 0.0
    return ref.yaw_offset_rad, wrap_pi(r["yaw_f_rad"] - yaw0), wrap_pi(vs.yaw_rad - yaw0)


def _link_stats(link: MavLink | None) -> dict[str, int]:
    if link is None:
        return {}
    from dataclasses import asdict

    return {k: v for k, v in asdict(link.stats).items() if isinstance(v, int)}


def _finite(d: Any) -> Any:
    if isinstance(d, dict):
        return {k: _finite(v) for k, v in d.items()}
    if isinstance(d, float) and not math.isfinite(d):
        return None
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

"""The emulator's asyncio shell: two UDP endpoints, the physics clock, signals, the ready line.

Time (``EmulatorConfig.lockstep``):

- Real time (default): physics steps on monotonic-clock deadlines (fixed step 1/rate_hz), on an
  event loop whose timers keep microseconds (``new_event_loop``), each step's datagrams sent
  as it is taken; when the process falls behind by more than 0.25 s it skips ahead and counts
  an overrun.
- Lockstep: the offboard link's ATTITUDE stream is the frame clock. The emulator runs physics up
  to and including the next step at which ATTITUDE goes out on the offboard link (every step if
  its interval equals the physics step; default 100 Hz), then waits until a setpoint
  (SET_ATTITUDE_TARGET, SET_POSITION_TARGET_LOCAL_NED or SET_ACTUATOR_CONTROL_TARGET) has
  arrived on the offboard link since that frame went out. The wait is the event loop's own
  wait for the socket: the datagram callback that brings the setpoint steps the next frame and
  sends it (no task switch, future or timer per frame); a watchdog task wakes about once per
  wall second. The t = 0 frame (boot HEARTBEAT, streams) is sent at start and the HEARTBEAT is
  repeated each wall second while waiting, so a controller that streams from its first frame
  on gets a fully deterministic run from t = 0 (same seed, same bytes). The t = 0 frame waits
  up to ``start_hold_s`` (default: ``lockstep_timeout_s``): ``fly --lockstep`` gives its
  bundled emulator 10 s, so that its set-up (parameters, message intervals: commands are
  answered without stepping) ends at t = 0 however loaded the machine, and its flight is the
  same every time.

  A frame waits for its setpoint while somebody is to be waited for: the vehicle is in
  OFFBOARD, or the controller streams (it answered the frame before; the t = 0 frame counts as
  answered). A command that takes the vehicle out of OFFBOARD while a frame waits ends the
  wait: the controller that handed back does not answer any more. If no setpoint arrives
  within ``lockstep_timeout_s`` of wall time (default 1 s) the clock free-runs until one comes,
  then locks again. It free-runs in real time before any controller has streamed (a ground
  station's session; a controller still setting up, whose wall-clock time-outs must keep their
  meaning) and while the vehicle is in OFFBOARD (a controller lost mid-flight: PX4's
  offboard-loss failsafe, COM_OF_LOSS_T, and the controller's timers keep theirs). Once a
  controller has streamed and nobody steers the vehicle from the offboard link any more (PX4
  flies it: the landing after the hand-back), the clock free-runs at ``free_run_speed`` x real
  time, without waiting out the time-out first (default 1: real time; ``fly --lockstep`` runs
  its bundled emulator faster, config ``runtime.lockstep_free_run_speed``).

Ready line (stdout, one JSON object, flushed) once both sockets are bound::

    {"event": "ready", "pid": 123, "offboard": {"bind": ["127.0.0.1", 14580],
     "remote": ["127.0.0.1", 14540]}, "gcs": {...}, "lockstep": false, "rate_hz": 250.0}

On exit (SIGINT/SIGTERM, ``stop()``) one ``{"event": "stats", ...}`` line with the counters.
"""

from __future__ import annotations

import asyncio
import ctypes
import ctypes.util
import json
import os
import select as _select
import selectors
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from ..errors import ConfigError, LinkError, UsageError
from ..files import load_model
from ..model import Model
from ..model.allocation import rotor_params
from ..paths import default_model_path
from ..sim import Plant, QuadXParams, QuadXPlant
from ..sim.wind import Wind, WindParams
from ..vocab import Px4Mode
from .core import EmulatorCore
from .faults import Fault, parse_fault, parse_wind
from .params import ParamServer, default_params, sih_params
from .params import rotor_params as rotor_params_list
from .streams import GeoRef
from .vehicle import EmulatedVehicleConfig, Vehicle

__all__ = ["VEHICLES", "Emulator", "EmulatorConfig", "EmulatorThread", "build_core", "datagrams",
           "new_event_loop", "vehicle_params"]

DEFAULT_HOME = (47.397742, 8.545594, 488.0)      # PX4 SITL's default home
_MTU = 1400                                       # bytes per datagram when batching


@dataclass(frozen=True)
class EmulatorConfig:
    model_path: str | None = None
    vehicle: str = "antx"               # antx | sih_quadx
    lockstep: bool = False
    rate_hz: float = 250.0
    seed: int = 0
    mismatch_sigmas: float = 0.0
    wind: str | None = None
    faults: tuple[str, ...] = ()
    host: str = "127.0.0.1"
    offboard_port: int = 14540          # remote port the offboard link sends to
    gcs_port: int = 14550               # remote port the GCS link sends to
    bind_offboard_port: int = 14580     # 0 = pick a free port
    bind_gcs_port: int = 18570
    home: tuple[float, float, float] = DEFAULT_HOME
    lockstep_timeout_s: float = 1.0
    free_run_speed: float = 1.0         # lockstep: x real time while nobody is waited for
    start_hold_s: float | None = None   # lockstep: the t = 0 frame's time-out (None: lockstep_timeout_s)
    ekf_init_s: float = 1.0
    stats_interval_s: float = 0.0       # > 0: print a stats line every so many wall seconds
    control_stdin: bool = False         # read "fault SPEC" / "clear" / "stats" / "stop" lines
    forwarding: bool = True
    print_lines: bool = True            # ready/stats lines on stdout
    signing_key: str | None = None      # MAVLink 2 signing key file (link.signing.load_key)
    require_signed: bool = True         # with a key: refuse unsigned setpoints and commands
    extra: dict[str, Any] = field(default_factory=dict)


#: ``--vehicle`` names (``vehicle.KINDS``).
VEHICLES = ("antx", "sih_quadx")


_PR_SET_TIMERSLACK = 29                           # linux/prctl.h
_TIMER_SLACK_NS = 1000                            # 1 us (Linux default: 50 us)


def fine_timer_slack() -> bool:
    """Ask the kernel to end this thread's timed waits within 1 us of their deadline
    (prctl(PR_SET_TIMERSLACK); Linux's default slack is 50 us). False where there is no such call
    (not Linux, no libc): harmless, the waits are then as precise as the platform's."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(_TIMER_SLACK_NS), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


if hasattr(selectors, "EpollSelector"):
    class FineEpollSelector(selectors.EpollSelector):
        """asyncio's epoll selector with microsecond timeouts.

        EpollSelector rounds every timeout UP to a whole millisecond (epoll_wait takes
        milliseconds): a physics step 2 ms away at 500 Hz woke up to 1 ms late, two steps then
        fell due at once and their ATTITUDEs went out together. Here a wait with a timeout is a
        select() (a microsecond timeval) on the epoll descriptor itself, which is readable once
        an event is ready; the events are then read without waiting. Any number of descriptors,
        as epoll; if the epoll descriptor is beyond select()'s FD_SETSIZE the wait is epoll's
        own. Hand-written: the standard library offers no epoll wait with a finer timeout (no
        epoll_pwait2; os.timerfd_create only from Python 3.13), and asyncio takes any
        ``selectors`` selector. Linux only (where epoll is)."""

        def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
            if timeout is not None and timeout > 0:
                try:
                    ready, _, _ = _select.select([self.fileno()], [], [], timeout)
                except ValueError:                       # descriptor beyond FD_SETSIZE
                    return super().select(timeout)
                if not ready:
                    return []
                timeout = 0
            return super().select(timeout)


def new_event_loop(realtime: bool = True) -> asyncio.AbstractEventLoop:
    """The emulator's event loop. Real time: timers on time to microseconds, like PX4's
    high-resolution stream timer, with no busy wait (``FineEpollSelector``, 1 us timer
    slack); lockstep: asyncio's default loop (frames are paced by datagrams, not timers). Call
    it in the thread that runs the loop: the timer slack is per thread."""
    if not realtime or not hasattr(selectors, "EpollSelector"):
        return asyncio.new_event_loop()
    fine_timer_slack()
    return asyncio.SelectorEventLoop(FineEpollSelector())


def _run(main: Any, realtime: bool) -> None:
    """``asyncio.run(main)`` on :func:`new_event_loop`."""
    with asyncio.Runner(loop_factory=lambda: new_event_loop(realtime)) as runner:
        runner.run(main)


def _load(cfg: EmulatorConfig) -> tuple[Model | None, Plant | None, WindParams, list[Fault]]:
    """(model, None) for antx, (None, plant) for the physical vehicles; wind, faults."""
    if cfg.rate_hz < 50 or cfg.rate_hz > 4000:
        raise UsageError(f"--rate must be in [50, 4000] Hz, got {cfg.rate_hz:g}")
    if cfg.mismatch_sigmas < 0 or cfg.mismatch_sigmas > 10:
        raise UsageError(f"--mismatch must be in [0, 10] sigmas, got {cfg.mismatch_sigmas:g}")
    if cfg.vehicle not in VEHICLES:
        raise UsageError(f"--vehicle: unknown vehicle {cfg.vehicle!r} (antx, sih_quadx)")
    lat, lon, alt = cfg.home
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise UsageError(f"--home {lat},{lon},{alt}: latitude/longitude out of range")
    import numpy as np

    model: Model | None = None
    plant: Plant | None = None
    if cfg.vehicle == "sih_quadx":
        if cfg.model_path:
            raise UsageError("--model sets the antx vehicle's truth; sih_quadx is physics")
        qp = QuadXParams(dt_s=1.0 / cfg.rate_hz)
        if cfg.mismatch_sigmas > 0:
            # mass, Ixx, Iyy, Izz, T_MAX, T_TAU each ~ N(value, (SIGMAS * 5 %)^2), seeded
            qp = qp.perturbed(np.random.default_rng(cfg.seed), cfg.mismatch_sigmas)
        plant = QuadXPlant(qp)
    else:
        path = Path(cfg.model_path) if cfg.model_path else default_model_path()
        model = load_model(path)
        if cfg.mismatch_sigmas > 0:
            model = model.perturbed(np.random.default_rng(cfg.seed), cfg.mismatch_sigmas)
    try:
        wind = parse_wind(cfg.wind) if cfg.wind else WindParams()
        faults = [parse_fault(s) for s in cfg.faults]
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    return model, plant, wind, faults


def vehicle_params(model: Model | None, plant: Plant | None) -> ParamServer:
    """PX4's parameters of the vehicle: the common set, CA_ROTOR* geometry, SIH_* for SIH.

    antx: MPC_THR_HOVER is the model's own hover thrust, CA_ROTOR* the nominal quad-X its
    ACTUATOR_OUTPUT_STATUS is mixed with. sih_quadx: PX4's defaults (MPC_THR_HOVER 0.5,
    SYS_AUTOSTART 10040, CA_ROTOR* of airframe 10040) and the nominal SIH_* values (with
    ``--mismatch`` the physics differs from them, as a real airframe differs from its file).
    """
    ca = rotor_params()
    if plant is not None and isinstance(plant, QuadXPlant):
        plist = default_params(0.5) + rotor_params_list(ca) + sih_params(QuadXParams().sih_params())
        ps = ParamServer(plist)
        ps.get("SYS_AUTOSTART").value = 10040          # type: ignore[union-attr]
        ps.get("MPC_THR_HOVER").value = 0.5            # type: ignore[union-attr]
        return ps
    assert model is not None
    return ParamServer(default_params(model.hover_thrust) + rotor_params_list(ca))


def build_core(cfg: EmulatorConfig, offboard_remote: tuple[str, int] | None = None,
               gcs_remote: tuple[str, int] | None = None, epoch_us: int = 0) -> EmulatorCore:
    """The transport-free core for ``cfg`` (tests can drive it without sockets)."""
    import random

    model, plant, wind_params, faults = _load(cfg)
    signing = None
    if cfg.signing_key:
        from ..link.signing import load_signing, signing_timestamp

        # the first signing time stamp: the emulator's epoch (wall clock at start), if given
        signing = load_signing(cfg.signing_key, require_signed=cfg.require_signed,
                               initial_timestamp=signing_timestamp(epoch_us * 1000) if epoch_us else None)
    wind = Wind(wind_params, random.Random(cfg.seed * 31 + 7))
    params = vehicle_params(model, plant)
    vehicle = Vehicle(model, EmulatedVehicleConfig(rate_hz=cfg.rate_hz, seed=cfg.seed, ekf_init_s=cfg.ekf_init_s),
                      wind, params, plant=plant)
    core = EmulatorCore(vehicle, GeoRef(*cfg.home, epoch_us=epoch_us),
                        offboard_remote or (cfg.host, cfg.offboard_port),
                        gcs_remote or (cfg.host, cfg.gcs_port), seed=cfg.seed, forwarding=cfg.forwarding,
                        signing=signing)
    for f in faults:
        core.add_fault(f)
    return core


class _Endpoint(asyncio.DatagramProtocol):
    def __init__(self, emu: "Emulator", link: str) -> None:
        self.emu = emu
        self.link = link
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.emu._on_datagram(self.link, data, addr)

    def error_received(self, exc: Exception) -> None:
        self.emu.core.links[self.link].stats.tx_errors += 1


class Emulator:
    """One emulator instance in an asyncio loop: ``await run()`` until ``stop()``."""

    def __init__(self, cfg: EmulatorConfig, out: Callable[[str], None] | None = None) -> None:
        self.cfg = cfg
        self.core = build_core(cfg, epoch_us=int(time.time() * 1e6))
        self._out = out or _print_line
        self._stop = asyncio.Event()
        self._ls_waiting = False             # lockstep: a frame is out, no setpoint for it yet
        self._ls_mark = 0                    # core.offboard_setpoints when that frame went out
        self._ls_t_wait = 0.0                # ... and the wall time [s] it went out
        self._ls_streaming = True            # the controller answered the frame before (t = 0: yes)
        self._ls_offboard = False            # the vehicle was in OFFBOARD when the waiting frame went out
        self._ls_idle = asyncio.Event()      # a frame found nobody to wait for: free-run (_lockstep)
        self._ls_streamed = False            # a controller's setpoint has stepped a frame
        self._failure: BaseException | None = None
        self._endpoints: dict[str, _Endpoint] = {}
        self.ports: dict[str, int] = {}
        self.ready = threading.Event()
        self._t0 = time.monotonic()
        self._cpu0 = time.process_time()
        self.lockstep_stats = {"frames": 0, "timeouts": 0, "wait_s": 0.0, "free_running": False}
        self.overruns = 0
        self.loop: asyncio.AbstractEventLoop | None = None

    # ------------------------------------------------------------------ phases

    async def startup(self) -> None:
        self.loop = asyncio.get_running_loop()
        cfg = self.cfg
        for link, port in (("offboard", cfg.bind_offboard_port), ("gcs", cfg.bind_gcs_port)):
            try:
                transport, proto = await self.loop.create_datagram_endpoint(
                    lambda link=link: _Endpoint(self, link), local_addr=(cfg.host, port))
            except OSError as exc:
                for ep in self._endpoints.values():
                    if ep.transport:
                        ep.transport.close()
                raise LinkError(f"cannot bind {link} link to {cfg.host}:{port}: {exc.strerror}") from None
            self._endpoints[link] = proto
            self.ports[link] = transport.get_extra_info("sockname")[1]
        self._t0 = time.monotonic()
        self._cpu0 = time.process_time()
        self.core.start(time.monotonic_ns())
        self._flush()
        if cfg.lockstep:
            # the t = 0 frame is out: from now on a setpoint datagram steps the next one
            self.lockstep_stats["frames"] += 1
            self._ls_begin_wait()
        if cfg.print_lines:
            self._out(json.dumps({
                "event": "ready", "pid": os.getpid(),
                "offboard": {"bind": [cfg.host, self.ports["offboard"]], "remote": list(self.core.links["offboard"].default_remote)},
                "gcs": {"bind": [cfg.host, self.ports["gcs"]], "remote": list(self.core.links["gcs"].default_remote)},
                "lockstep": cfg.lockstep, "rate_hz": cfg.rate_hz, "seed": cfg.seed, "vehicle": cfg.vehicle,
                "signing": self.core.signing,
            }))
        self.ready.set()

    async def main_loop(self) -> None:
        tasks = [asyncio.create_task(self._lockstep() if self.cfg.lockstep else self._realtime())]
        if self.cfg.stats_interval_s > 0:
            tasks.append(asyncio.create_task(self._stats_printer()))
        stop = asyncio.create_task(self._stop.wait())
        done, _ = await asyncio.wait([stop, *tasks], return_when=asyncio.FIRST_COMPLETED)
        for t in tasks:
            t.cancel()
        for t in tasks:
            try:
                await t
            except asyncio.CancelledError:
                pass
        for t in done:
            if t is not stop and t.exception() is not None:
                raise t.exception()  # type: ignore[misc]
        if self._failure is not None:
            raise self._failure

    async def shutdown(self) -> None:
        if self.cfg.print_lines:
            self._out(json.dumps({"event": "stats", **self.stats()}))
        for ep in self._endpoints.values():
            if ep.transport is not None:
                ep.transport.close()

    async def run(self) -> None:
        await self.startup()
        try:
            await self.main_loop()
        finally:
            await self.shutdown()

    def stop(self) -> None:
        """Thread-safe request to stop."""
        if self.loop is not None and self.loop.is_running():
            self.loop.call_soon_threadsafe(self._stop.set)
        else:
            self._stop.set()

    # ------------------------------------------------------------------ API used by tests / daemon

    def add_fault(self, spec: str | Fault) -> None:
        """Activate a fault now (``parse_fault`` syntax). Call from the loop thread."""
        try:
            f = spec if isinstance(spec, Fault) else parse_fault(spec)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        self.core.add_fault(f)

    def clear_faults(self) -> None:
        self.core.clear_faults()

    def stats(self) -> dict[str, Any]:
        d = self.core.stats(time.monotonic() - self._t0)
        d["lockstep"] = dict(self.lockstep_stats) if self.cfg.lockstep else None
        d["overruns"] = self.overruns
        cpu = time.process_time() - self._cpu0
        d["cpu_s"] = cpu
        d["rtf_cpu"] = self.core.vehicle.t_s / cpu if cpu > 0 else 0.0
        d["ports"] = dict(self.ports)
        return d

    # ------------------------------------------------------------------ I/O

    def _on_datagram(self, link: str, data: bytes, addr: tuple[str, int]) -> None:
        core = self.core
        core.receive(link, data, addr, time.monotonic_ns())
        if self._ls_waiting:
            if core.offboard_setpoints != self._ls_mark:
                # lockstep: this datagram answered the frame; step and send the next one from here
                self._ls_streaming = self._ls_streamed = True
            elif self._ls_offboard and core.vehicle.nav != Px4Mode.OFFBOARD:
                # a command took the vehicle out of OFFBOARD (the hand-back, an operator's
                # switch): the controller does not answer this frame, nobody to wait for
                self._ls_streaming = False
            else:
                self._flush()
                return
            self._ls_waiting = False
            self.lockstep_stats["wait_s"] += time.monotonic() - self._ls_t_wait
            try:
                self._ls_next_frame()
            except BaseException as exc:     # noqa: BLE001 - surfaced by main_loop, as a task's
                self._fail(exc)
            return
        self._flush()

    def _fail(self, exc: BaseException) -> None:
        """An error in a callback-driven frame: stop, and let ``main_loop`` raise it."""
        if self._failure is None:
            self._failure = exc
        self._stop.set()

    def _flush(self) -> None:
        """Send what the core produced, several messages per datagram like PX4's UDP transport
        (Mavlink::send_bytes fills a network buffer, send_finish sends it once per loop)."""
        out = self.core.drain()
        if out:
            for link, data, addr in datagrams(out, _MTU):
                self._sendto(link, data, addr)

    def _sendto(self, link: str, data: bytes, addr: tuple[str, int]) -> None:
        ep = self._endpoints.get(link)
        if ep is None or ep.transport is None:
            return
        try:
            ep.transport.sendto(data, addr)
        except OSError:
            self.core.links[link].stats.tx_errors += 1

    # ------------------------------------------------------------------ clocks

    async def _realtime(self) -> None:
        dt = self.core.vehicle.dt
        t0 = time.monotonic()
        k = 0
        core = self.core
        while True:
            now = time.monotonic()
            due = int((now - t0) / dt) - k
            if due * dt > 0.25:
                self.overruns += 1
                skip = due - 1
                t0 += skip * dt
                due = 1
            for _ in range(due):
                # each step's datagrams go out on their own (late steps too): every ATTITUDE is
                # one sample in time, a client answers each
                core.step(time.monotonic_ns())
                k += 1
                self._flush()
            delay = t0 + (k + 1) * dt - time.monotonic()
            await asyncio.sleep(delay if delay > 0 else 0)

    def _ls_step_frame(self) -> None:
        """Physics up to and including the next offboard ATTITUDE step; send it all."""
        core = self.core
        step = core.step
        monotonic_ns = time.monotonic_ns
        while True:
            step(monotonic_ns())
            if core.frame_boundary:
                break
        self._flush()
        self.lockstep_stats["frames"] += 1

    def _ls_begin_wait(self) -> None:
        """The frame just sent waits for its setpoint (``_on_datagram`` ends the wait), unless a
        fault ate its ATTITUDE: then the next frame follows after one pass of the event loop;
        or unless nobody is to be waited for (not in OFFBOARD, the controller silent): then the
        watchdog free-runs the clock at ``free_run_speed``."""
        core = self.core
        if not core.frame_answerable:
            # an injected fault ate this frame's ATTITUDE: nobody can answer it
            ls = self.lockstep_stats
            ls["lost_frames"] = ls.get("lost_frames", 0) + 1
            assert self.loop is not None
            self.loop.call_soon(self._ls_after_lost)
            return
        self._ls_offboard = core.vehicle.nav == Px4Mode.OFFBOARD
        self._ls_mark = core.offboard_setpoints
        self._ls_t_wait = time.monotonic()
        if not (self._ls_offboard or self._ls_streaming):
            self._ls_idle.set()          # the watchdog free-runs (_lockstep)
            return
        self._ls_waiting = True

    def _ls_after_lost(self) -> None:
        if self._stop.is_set():
            return
        try:
            self._ls_next_frame()
        except BaseException as exc:     # noqa: BLE001 - surfaced by main_loop
            self._fail(exc)

    def _ls_next_frame(self) -> None:
        self._ls_step_frame()
        self._ls_begin_wait()

    async def _lockstep(self) -> None:
        """The lockstep watchdog: frames advance in ``_on_datagram``; this task sends the
        HEARTBEAT each wall second while a frame waits, and after ``lockstep_timeout_s``
        without a setpoint runs the free-running clock (``_free_run``) until one comes; it also
        free-runs the clock when nobody is to be waited for (``_ls_begin_wait``)."""
        core = self.core
        timeout = self.cfg.lockstep_timeout_s
        ls = self.lockstep_stats
        last_hb = time.monotonic()
        first_wake = min(timeout, 1.0)
        idle = self._ls_idle
        start_hold = self.cfg.start_hold_s if self.cfg.start_hold_s is not None else timeout
        while True:
            if idle.is_set():
                idle.clear()
                await self._free_run(self.cfg.free_run_speed)
                self._ls_streaming = self._ls_streamed = True        # a setpoint ended it
                self._ls_next_frame()
                continue
            if not self._ls_waiting:
                # between frames (a lost frame's next one is queued): look again shortly
                try:
                    await asyncio.wait_for(idle.wait(), first_wake)
                except TimeoutError:
                    pass
                continue
            t_wait = self._ls_t_wait
            now = time.monotonic()
            if now < t_wait + first_wake:
                await self._ls_sleep(t_wait + first_wake - now)
                continue
            # the same frame has waited a while: heartbeat each wall second, then time out
            if now - last_hb >= 1.0:
                last_hb = now
                core._send(core.links["offboard"], _heartbeat(core))
                core._send(core.links["gcs"], _heartbeat(core))
                self._flush()
            limit = start_hold if ls["frames"] == 1 else timeout      # the t = 0 frame: start_hold
            if now - t_wait < limit:
                await self._ls_sleep(min(limit - (now - t_wait), 1.0))
                continue
            self._ls_waiting = False
            ls["wait_s"] += now - t_wait
            ls["timeouts"] += 1
            ls["free_running"] = True
            # real time before any controller streamed and for a controller lost in OFFBOARD
            # (their wall-clock time-outs and PX4's COM_OF_LOSS_T keep their meaning); after
            # one stopped streaming outside OFFBOARD, PX4 flies: free_run_speed
            fast = self._ls_streamed and core.vehicle.nav != Px4Mode.OFFBOARD
            await self._free_run(self.cfg.free_run_speed if fast else 1.0)
            ls["free_running"] = False
            self._ls_streaming = self._ls_streamed = True
            self._ls_next_frame()

    async def _ls_sleep(self, delay: float) -> None:
        """Sleep ``delay`` s, or less if a frame finds nobody to wait for meanwhile."""
        if self._ls_idle.is_set():
            return
        try:
            await asyncio.wait_for(self._ls_idle.wait(), delay)
        except TimeoutError:
            pass

    async def _free_run(self, speed: float = 1.0) -> None:
        """Frames paced at ``speed`` x real time until a setpoint comes in (then the caller
        relocks)."""
        core = self.core
        dt = core.vehicle.dt / speed
        mark = core.offboard_setpoints
        free_wall, free_t_sim = time.monotonic(), core.vehicle.t_s
        step_dt = core.vehicle.dt
        while True:
            self._ls_step_frame()
            if not core.frame_answerable:
                ls = self.lockstep_stats
                ls["lost_frames"] = ls.get("lost_frames", 0) + 1
                await asyncio.sleep(0)
                mark = core.offboard_setpoints
                continue
            n = max(1, int(round((core.vehicle.t_s - free_t_sim) / step_dt)))
            delay = free_wall + n * dt - time.monotonic()
            await asyncio.sleep(delay if delay > 0 else 0)
            if core.offboard_setpoints != mark:
                return

    async def _stats_printer(self) -> None:
        while True:
            await asyncio.sleep(self.cfg.stats_interval_s)
            self._out(json.dumps({"event": "stats", **self.stats()}))


def datagrams(out: list[tuple[str, bytes, tuple[str, int], bool]],
              mtu: int = _MTU) -> list[tuple[str, bytes, tuple[str, int]]]:
    """The datagrams for ``EmulatorCore.drain()``'s packets, in send order: per (link,
    address) the packets joined up to ``mtu`` bytes (a full batch goes out when the next packet
    would overflow it, the rest after the last packet); a solo packet alone, right after the
    batch of its link and address that came before it. Per (link, address) the packets keep
    their order (their sequence numbers never go back on the wire: a receiver drops frames
    whose sequence goes back as late; a solo ATTITUDE sent ahead of its batch took the
    HEARTBEAT before it along, under the delay fault every time)."""
    if len(out) == 1:                    # one packet (a lockstep frame's ATTITUDE alone)
        link, data, addr, _ = out[0]
        return [(link, data, addr)]
    sent: list[tuple[str, bytes, tuple[str, int]]] = []
    batches: dict[tuple[str, tuple[str, int]], tuple[list[bytes], list[int]]] = {}
    for link, data, addr, solo in out:
        key = (link, addr)
        if solo:
            batch = batches.get(key)
            if batch is not None and batch[0]:
                parts, size = batch
                sent.append((link, parts[0] if len(parts) == 1 else b"".join(parts), addr))
                parts.clear()
                size[0] = 0
            sent.append((link, data, addr))
            continue
        batch = batches.get(key)
        if batch is None:
            batches[key] = ([data], [len(data)])
            continue
        parts, size = batch
        if size[0] + len(data) > mtu:
            sent.append((link, b"".join(parts), addr))
            parts.clear()
            size[0] = 0
        parts.append(data)
        size[0] += len(data)
    for (link, addr), (parts, _) in batches.items():
        if parts:
            sent.append((link, parts[0] if len(parts) == 1 else b"".join(parts), addr))
    return sent


def _heartbeat(core: EmulatorCore) -> Any:
    from .streams import heartbeat

    return heartbeat(core.vehicle, core.geo)


def _print_line(line: str) -> None:
    try:
        sys.stdout.write(line + "\n")
        sys.stdout.flush()
    except (BrokenPipeError, ValueError):
        pass


class EmulatorThread:
    """An emulator in a background thread with its own event loop (tests, benchmarks).

    ``with EmulatorThread(cfg) as emu: emu.ports["offboard"] ...`` (use bind ports 0 in ``cfg``
    to get free ports; ``ports`` tells which were bound). ``call(fn)`` runs
    ``fn(emulator)`` in the loop thread and returns its result (thread-safe access to the core).
    """

    def __init__(self, cfg: EmulatorConfig, ready_timeout_s: float = 10.0) -> None:
        self.cfg = cfg
        self.emulator: Emulator | None = None
        self._thread = threading.Thread(target=self._run, name="antx-emulator", daemon=True)
        self._ready_timeout = ready_timeout_s
        self._error: BaseException | None = None
        self._started = threading.Event()
        self.lines: list[str] = []

    def _run(self) -> None:
        try:
            _run(self._main(), not self.cfg.lockstep)
        except BaseException as exc:  # noqa: BLE001 - surfaced by start()/stop()
            self._error = exc
            self._started.set()

    async def _main(self) -> None:
        self.emulator = Emulator(self.cfg, out=self.lines.append)
        self._started.set()
        await self.emulator.run()

    def start(self) -> "EmulatorThread":
        self._thread.start()
        if not self._started.wait(self._ready_timeout):
            raise RuntimeError("emulator thread did not start")
        if self._error is not None:
            raise self._error
        assert self.emulator is not None
        if not self.emulator.ready.wait(self._ready_timeout):
            if self._error is not None:
                raise self._error
            raise RuntimeError("emulator not ready in time")
        return self

    @property
    def ports(self) -> dict[str, int]:
        assert self.emulator is not None
        return self.emulator.ports

    def call(self, fn: Callable[[Emulator], Any], timeout_s: float = 5.0) -> Any:
        assert self.emulator is not None and self.emulator.loop is not None
        fut: "asyncio.Future[Any]"

        async def _do() -> Any:
            return fn(self.emulator)  # type: ignore[arg-type]

        fut = asyncio.run_coroutine_threadsafe(_do(), self.emulator.loop)  # type: ignore[assignment]
        return fut.result(timeout_s)  # type: ignore[union-attr]

    def add_fault(self, spec: str) -> None:
        self.call(lambda e: e.add_fault(spec))

    def clear_faults(self) -> None:
        self.call(lambda e: e.clear_faults())

    def stats(self) -> dict[str, Any]:
        return self.call(lambda e: e.stats())

    def vehicle(self) -> dict[str, Any]:
        return self.call(lambda e: e.core.vehicle.snapshot())

    def stop(self, timeout_s: float = 10.0) -> None:
        if self.emulator is not None:
            self.emulator.stop()
        self._thread.join(timeout_s)
        if self._error is not None and not isinstance(self._error, (KeyboardInterrupt, SystemExit)):
            raise self._error

    def __enter__(self) -> "EmulatorThread":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def run_blocking(cfg: EmulatorConfig) -> int:
    """CLI entry: run until SIGINT/SIGTERM; a second SIGINT forces exit. Returns exit code."""

    async def _main() -> None:
        emu = Emulator(cfg)
        loop = asyncio.get_running_loop()
        hits = {"n": 0}

        def _on_signal() -> None:
            hits["n"] += 1
            if hits["n"] > 1:
                os._exit(130)
            emu.stop()

        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, _on_signal)
            except (NotImplementedError, RuntimeError):
                pass
        if cfg.control_stdin:
            threading.Thread(target=_stdin_control, args=(emu, loop), daemon=True).start()
        await emu.run()

    _run(_main(), not cfg.lockstep)
    return 0


def _stdin_control(emu: Emulator, loop: asyncio.AbstractEventLoop) -> None:
    """Control channel: one command per stdin line; replies are JSON lines on stdout."""
    for line in sys.stdin:
        cmd, _, arg = line.strip().partition(" ")

        def _do(cmd: str = cmd, arg: str = arg) -> None:
            try:
                if cmd == "fault":
                    emu.add_fault(arg.strip())
                    _print_line(json.dumps({"event": "ack", "cmd": "fault", "spec": arg.strip()}))
                elif cmd == "clear":
                    emu.clear_faults()
                    _print_line(json.dumps({"event": "ack", "cmd": "clear"}))
                elif cmd == "stats":
                    _print_line(json.dumps({"event": "stats", **emu.stats()}))
                elif cmd == "stop":
                    emu.stop()
                elif cmd:
                    _print_line(json.dumps({"event": "error", "message": f"unknown control command {cmd!r}"}))
            except (UsageError, ConfigError) as exc:
                _print_line(json.dumps({"event": "error", "message": str(exc)}))

        loop.call_soon_threadsafe(_do)

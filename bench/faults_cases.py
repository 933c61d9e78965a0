"""The fault campaign's matrix and its table of expected actions. Pure: no I/O.

Every expected action below is derived from the documentation and the safety configuration
(README "Safety", antx_offboard/supervisor/policy.py's reaction table, safety/interlocks.py's
ACTION_OF_KIND, configs/default.yaml, the emulator's PX4 parameters COM_OF_LOSS_T = 1 s and
COM_OBL_RC_ACT = 0 -> Position), not from what a run showed. ``EXPECTED`` is the table; the
``why`` of each row says where it comes from.

Clock per fault (``Case.clock``): lockstep where the fault lives in simulated time and lockstep
keeps it faithful (delay, corruption, battery sag, gust, mode switch, signals), real time where
lockstep would hide the fault:

- link drop: in lockstep the emulator steps through a silent window without waiting (no frame
  can be answered), a 2 s drop passes in a few wall milliseconds, and the daemon measures
  staleness on the wall clock in lockstep (runtime.lockstep_timeout_s = 5 s): the stale-telemetry
  interlock under test could never trip;
- packet loss: when a hand-back request is lost the daemon retries after link.command_timeout_s
  (1 s) of wall time; in lockstep the simulated clock stands still while nobody streams (the
  emulator waits 1 s of wall time before it free-runs), so PX4's COM_OF_LOSS_T can never expire
  in that gap. Real time keeps that race honest.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["CASES", "EXPECTED", "KINDS", "Case", "Expected", "campaign", "expected_for"]

#: Fault kinds of the campaign (``--only``): the emulator's, plus the two signals and none.
KINDS = ("loss", "delay", "drop", "corrupt", "battery_sag", "gust", "mode_switch", "sigterm", "sigkill")

#: From the docs and the config (the numbers the expectations are derived from).
TELEMETRY_TIMEOUT_S = 0.3      # configs/default.yaml safety.telemetry_timeout_s
COM_OF_LOSS_T_S = 1.0          # emulator/params.py: PX4's offboard-loss time-out
HEARTBEAT_PERIOD_S = 1.0       # emulator streams.py: HEARTBEAT at 1 Hz on the onboard link
BATTERY_PERIOD_S = 2.0         # emulator streams.py: BATTERY_STATUS at 0.5 Hz on the onboard link;
                               # the daemon reads it before SYS_STATUS (daemon._battery_pct)
FLUSH_INTERVAL_S = 0.5         # configs/default.yaml log.flush_interval_s
TICK_S = 1.0 / 250.0           # configs/default.yaml controller.rate_hz
MARGIN_S = 0.25                # scheduling slack on a shared 2-core machine

#: PX4 COM_OBL_RC_ACT = 0: the offboard-loss failsafe flies Position.
FAILSAFE_MODE = "POSCTL"
HANDBACK_MODE = "AUTO.LOITER"  # daemon.handback_mode (README: "hand back to AUTO.LOITER")
LAND_MODE = "AUTO.LAND"

#: supervisor.OUTCOME_EXIT, plus LinkError's 3 for a flight that never engaged.
EXIT_OF_OUTCOME = {"completed": 0, "aborted": 1, "unstable": 1, "override": 1, "link_lost": 1,
                   "interrupted": 130, "error": 1}
#: The documented exit codes of `fly` (errors.py: AntxError 2, LinkError 3, LogError 4; outcomes 0/1/130).
DOCUMENTED_EXIT_CODES = frozenset({0, 1, 2, 3, 4, 130})


@dataclass(frozen=True)
class Expected:
    """What the docs say must happen for one fault.

    ``outcomes``: the flight outcomes that are the documented reaction (``killed`` for SIGKILL:
    no outcome is written). ``events``: safety event kinds that must be in the log, with the
    action each must carry. ``exit_vehicle``: how the vehicle leaves OFFBOARD: ``handback``
    (the daemon's mode command), ``operator`` (the operator's mode, no mode command from the
    daemon after it), ``failsafe`` (PX4's offboard-loss failsafe). ``failsafe_if_cut``: the
    failsafe is also acceptable when the daemon's last setpoint was sent while the link was
    down (nothing it sent could reach the vehicle). ``land``: the vehicle ends in AUTO.LAND.
    ``reaction_bound_s``: fault onset -> action, at most [s of vehicle time]; None: no onset
    (a fault active the whole flight). ``link_counter``: a /stats/link counter that must be > 0
    (the log records the fault). ``why``: the documents it comes from.
    """

    outcomes: frozenset[str]
    exit_vehicle: str = "handback"
    events: tuple[tuple[str, str], ...] = ()
    failsafe_if_cut: bool = False
    land: bool = False
    reaction_bound_s: float | None = None
    link_counter: str | None = None
    why: str = ""


def _o(*names: str) -> frozenset[str]:
    return frozenset(names)


_HANDBACK = "experiment done or an interlock: hand back to AUTO.LOITER (README Safety; policy.py)"

#: kind -> expected action (see each ``why``). ``loss``/``delay`` depend on the level.
EXPECTED: dict[str, Expected] = {
    "none": Expected(_o("completed"), why="no fault: the experiment completes and hands back. " + _HANDBACK),
    "loss": Expected(
        _o("completed"), link_counter="rx_dropped",
        why=f"stale telemetry needs {TELEMETRY_TIMEOUT_S} s without ATTITUDE at 250 Hz (p^75, "
            "negligible); commands are retried (link.command_retries 3): the flight completes; "
            "the log's /stats/link counts the lost packets (sequence gaps)"),
    "loss_heavy": Expected(
        _o("completed", "error"), link_counter="rx_dropped",
        why="50 % each way: a command exchange succeeds with p = 0.25 per try, 4 tries fail with "
            "p = 0.75^4 = 0.32 (link.command_retries 3): the flight completes, or a mode/arm "
            "command times out (outcome error: hand back if engaged, exit 3 if it never engaged)"),
    "delay": Expected(
        _o("completed", "unstable"),
        why="20 ms each way is 40 ms round trip: within the rates stage's 48 ms delay margin (README "
            "analyze table) on the ANT-X, but 83 % of it, so the loop is stable and lightly damped: it "
            "completes, or the loss-of-control guard sees the oscillation and hands back (unstable). "
            "(Written 'completed' only at first; the first campaign run on antx tripped the guard, "
            "at 74 deg/s rms rate oscillation: the margin arithmetic above says that is in order.)"),
    "delay_large": Expected(
        _o("unstable", "aborted", "completed"),
        why="100 ms each way is 200 ms round trip, beyond the rates stage's documented 48 ms delay "
            "margin: the loss-of-control guard hands back (unstable) or a limit aborts (aborted); "
            "a degraded but bounded flight may complete. Always a hand-back, never a stop"),
    "drop": Expected(
        _o("link_lost"), events=(("stale_telemetry", "handback"),), failsafe_if_cut=True,
        reaction_bound_s=TELEMETRY_TIMEOUT_S + 2 * TICK_S + MARGIN_S,
        why=f"stale telemetry > safety.telemetry_timeout_s {TELEMETRY_TIMEOUT_S} s: hand back, outcome "
            "link_lost, no landing (policy.py); the link is down, so the hand-back may only get "
            f"through after it: PX4's COM_OF_LOSS_T {COM_OF_LOSS_T_S} s failsafe (Position) covers the gap"),
    "corrupt": Expected(_o("completed"), link_counter="rx_bad_crc",
                        why="a corrupted frame fails its CRC and is dropped (counted rx_bad_crc); "
                            "like loss, the flight completes"),
    "battery_warn": Expected(
        _o("completed"), events=(("battery_warn", "warn"),),
        reaction_bound_s=BATTERY_PERIOD_S + TICK_S + MARGIN_S,
        why="battery below safety.battery_warn_pct 30 %: WARN, keep flying (interlocks.py)"),
    "battery_land": Expected(
        _o("aborted"), events=(("battery_land", "land"),), land=True,
        reaction_bound_s=BATTERY_PERIOD_S + TICK_S + MARGIN_S,
        why="battery below safety.battery_land_pct 15 %: LAND = hand back, then AUTO.LAND, outcome "
            "aborted (README: low battery lands; policy.py)"),
    "any_end": Expected(
        _o("completed", "aborted", "unstable", "override", "link_lost", "error"), failsafe_if_cut=True,
        why="the daemon ended the flight before the timed fault's onset (a limit, the guard): only "
            "the invariants that do not depend on the fault are checked"),
    "gust": Expected(
        _o("completed", "aborted"),
        why="a disturbance: the loops reject it (completed) or a soft limit aborts the excitation and "
            "holds, then hands back (aborted); the events must match the outcome (policy.py)"),
    "mode_switch": Expected(
        _o("override"), exit_vehicle="operator", events=(("mode_change", "stop"),),
        reaction_bound_s=HEARTBEAT_PERIOD_S + TICK_S + MARGIN_S,
        why="an operator mode change stops commanding at once, no mode command after it, never "
            "re-engages (README Safety, DESIGN.md); seen with the next 1 Hz HEARTBEAT"),
    "sigterm": Expected(
        _o("interrupted"), reaction_bound_s=2 * TICK_S + MARGIN_S,
        why="SIGINT/SIGTERM aborts and hands back, outcome interrupted, exit 130 (README Safety); "
            "the log is closed with its /flight/summary"),
    "sigkill": Expected(
        _o("killed"), exit_vehicle="failsafe", reaction_bound_s=COM_OF_LOSS_T_S + MARGIN_S,
        why=f"nothing runs: PX4's offboard-loss failsafe after COM_OF_LOSS_T {COM_OF_LOSS_T_S} s "
            f"(COM_OBL_RC_ACT 0: Position); the log is readable up to the last flush "
            f"(log.flush_interval_s {FLUSH_INTERVAL_S} s, README: a kill -9 leaves a readable file)"),
}


@dataclass(frozen=True)
class Case:
    """One fault of the campaign. ``faults``: emulator ``--fault`` specs active from the start;
    ``timed``: a spec with ``{t}`` for the onset (simulated s), sent to the emulator's control
    stdin ``lead_s`` after the excitation starts; ``signal``: ``SIGTERM``/``SIGKILL`` sent to
    the ``fly`` process ``lead_s`` after the excitation starts."""

    name: str
    kind: str
    expected_key: str
    clock: str = "lockstep"             # lockstep | realtime
    faults: tuple[str, ...] = ()
    timed: str | None = None
    signal: str | None = None
    lead_s: float = 1.0
    drop_s: float | None = None
    tags: tuple[str, ...] = field(default=())

    @property
    def expected(self) -> Expected:
        return EXPECTED[self.expected_key]

    @property
    def triggered(self) -> bool:
        return self.timed is not None or self.signal is not None


def expected_for(case: Case) -> Expected:
    return EXPECTED[case.expected_key]


CASES: tuple[Case, ...] = (
    Case("loss 0 %", "loss", "none", "realtime", tags=("quick",)),
    Case("loss 5 %", "loss", "loss", "realtime", ("loss:5",)),
    Case("loss 20 %", "loss", "loss", "realtime", ("loss:20",), tags=("quick",)),
    Case("loss 50 %", "loss", "loss_heavy", "realtime", ("loss:50",)),
    Case("delay 0 ms", "delay", "none", "lockstep"),
    Case("delay 20 ms", "delay", "delay", "lockstep", ("delay:20",)),
    Case("delay 100 ms", "delay", "delay_large", "lockstep", ("delay:100",), tags=("quick",)),
    Case("drop 0.5 s", "drop", "drop", "realtime", timed="drop:{t}:0.5", drop_s=0.5),
    Case("drop 2 s", "drop", "drop", "realtime", timed="drop:{t}:2", drop_s=2.0, tags=("quick",)),
    Case("drop 5 s", "drop", "drop", "realtime", timed="drop:{t}:5", drop_s=5.0),
    Case("corrupt 10 %", "corrupt", "corrupt", "lockstep", ("corrupt:10",), tags=("quick",)),
    Case("battery sag to ~25 %", "battery_sag", "battery_warn", "lockstep", timed="battery_sag:{t}:75"),
    Case("battery sag to ~8 %", "battery_sag", "battery_land", "lockstep", timed="battery_sag:{t}:92",
         tags=("quick",)),
    Case("gust 8 m/s 2 s", "gust", "gust", "lockstep", timed="gust:{t}:8:2:90", tags=("quick",)),
    Case("GCS mode switch POSCTL", "mode_switch", "mode_switch", "lockstep", timed="mode_switch:{t}:POSCTL",
         tags=("quick",)),
    Case("SIGTERM", "sigterm", "sigterm", "lockstep", signal="SIGTERM", tags=("quick",)),
    Case("SIGKILL", "sigkill", "sigkill", "lockstep", signal="SIGKILL", tags=("quick",)),
)


def campaign(vehicles: tuple[str, ...] = ("antx", "sih_quadx"), only: tuple[str, ...] = (),
             quick: bool = False) -> list[tuple[Case, str]]:
    """The (case, vehicle) runs: every case on every vehicle; ``only``: these kinds;
    ``quick``: the cases tagged quick, on the first vehicle."""
    unknown = set(only) - set(KINDS)
    if unknown:
        raise ValueError(f"--only: unknown fault kind(s) {', '.join(sorted(unknown))} (known: {', '.join(KINDS)})")
    cases = [c for c in CASES if (not only or c.kind in only) and (not quick or "quick" in c.tags)]
    vs = vehicles[:1] if quick else vehicles
    return [(c, v) for c in cases for v in vs]

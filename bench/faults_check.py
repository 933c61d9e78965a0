"""The fault campaign's invariant checks: pure functions of what one run recorded.

A run's record (:class:`RunRecord`) is what the harness (bench/faults_run.py) saw: the ``fly``
process (exit code, stderr, JSON summary, hung or not), a digest of its flight log
(:class:`LogDigest`), and the ground station's view of the vehicle (:class:`GcsRecord`: every
vehicle HEARTBEAT, every STATUSTEXT, the vehicle's clock against the wall clock). Times are
wall-clock ``time.time_ns()`` (the daemon's log_time is the same clock), turned into vehicle
time with the ground station's ATTITUDE samples (``GcsRecord.sim_at``).

:func:`check_run` returns the outcome, the reaction time and the list of violated invariants:

1. the daemon never crashes or hangs (no traceback, a documented exit code, no time-out, no
   process left behind);
2. the action taken is the documented one (bench/faults_cases.py ``EXPECTED``): the outcome,
   the safety events and their actions, the outcome consistent with the events (policy.py's
   reaction table), the vehicle's mode afterwards, no mode command after an operator change,
   the reaction within its bound;
3. the vehicle is never left in OFFBOARD without setpoints by the daemon's choice: it leaves
   OFFBOARD through the daemon's hand-back or the operator; PX4's offboard-loss failsafe only
   after SIGKILL or when the daemon was cut off by the link (its last setpoint in the drop);
4. the log is readable and records the fault (its safety event, the link counters, the summary;
   after SIGKILL the data up to the last flush before the kill).
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field, replace
from typing import Any

from .faults_cases import (
    COM_OF_LOSS_T_S,
    DOCUMENTED_EXIT_CODES,
    EXIT_OF_OUTCOME,
    FAILSAFE_MODE,
    FLUSH_INTERVAL_S,
    HANDBACK_MODE,
    LAND_MODE,
    TELEMETRY_TIMEOUT_S,
    Case,
)

__all__ = ["GcsRecord", "LogDigest", "RunRecord", "RunResult", "check_run"]

MAV_STATE_CRITICAL = 5
_STOP_ACTIONS = frozenset({"hold", "handback", "land", "stop"})
_LOG_SLACK_S = 0.02      # a sample's log time is taken after its receipt time


@dataclass
class GcsRecord:
    """What the ground station saw on the emulator's GCS link (a clean link: faults are on the
    offboard link). ``heartbeats``: (t_ns, mode name, armed, system_status) of the vehicle;
    ``texts``: (t_ns, source component, text); ``samples``: (t_ns, vehicle time [s]) from
    ATTITUDE, in order."""

    heartbeats: list[tuple[int, str, bool, int]] = field(default_factory=list)
    texts: list[tuple[int, int, str]] = field(default_factory=list)
    samples: list[tuple[int, float]] = field(default_factory=list)

    def sim_at(self, t_ns: int | None) -> float | None:
        """Vehicle time [s] at wall time ``t_ns``: interpolated between the bracketing samples,
        extrapolated at 1 s/s beyond them; None without samples."""
        if t_ns is None or not self.samples:
            return None
        keys = [s[0] for s in self.samples]
        i = bisect.bisect_right(keys, t_ns)
        if i == 0:
            w, t = self.samples[0]
            return t - (w - t_ns) / 1e9
        if i == len(self.samples):
            w, t = self.samples[-1]
            return t + (t_ns - w) / 1e9
        (w0, t0), (w1, t1) = self.samples[i - 1], self.samples[i]
        return t0 if w1 == w0 else t0 + (t1 - t0) * (t_ns - w0) / (w1 - w0)

    def wall_at(self, t_sim: float | None) -> int | None:
        """Wall time [ns] at which the vehicle clock reached ``t_sim`` (first sample at or after it)."""
        if t_sim is None:
            return None
        for w, t in self.samples:
            if t >= t_sim - 1e-9:
                return w
        return None


@dataclass
class LogDigest:
    """The parts of a flight log the checks read. ``events``: (log_time_ns, kind, action) of
    /safety/event; ``mode_cmds``: (log_time_ns, mode) of every DO_SET_MODE in /mavlink/tx;
    ``last_setpoint_ns``: log_time of the last setpoint sent; ``link``: the largest value of
    each /stats/link counter; ``last_ns``: the last message's log_time."""

    readable: bool
    error: str = ""
    truncated: bool = False
    topics: frozenset[str] = frozenset()
    events: list[tuple[int, str, str]] = field(default_factory=list)
    mode_cmds: list[tuple[int, str]] = field(default_factory=list)
    setpoints: int = 0
    last_setpoint_ns: int | None = None
    has_summary: bool = False
    link: dict[str, float] = field(default_factory=dict)
    link_messages: int = 0
    last_ns: int | None = None
    stale_gap_s: float | None = None     # telemetry silence before the first stale_telemetry event


@dataclass
class RunRecord:
    case: Case
    vehicle: str
    exit_code: int | None
    hung: bool = False
    stderr: str = ""
    summary: dict[str, Any] | None = None
    log: LogDigest | None = None
    gcs: GcsRecord = field(default_factory=GcsRecord)
    onset_sim_s: float | None = None     # timed faults: the spec's T_S
    onset_ns: int | None = None          # when the fault was injected / the signal sent
    leftover_pids: list[int] = field(default_factory=list)
    emulator_final: dict[str, Any] | None = None
    wall_s: float = 0.0
    harness_error: str = ""


@dataclass
class RunResult:
    case: str
    kind: str
    vehicle: str
    clock: str
    outcome: str
    violations: list[str]
    reaction_s: float | None
    vehicle_exit: str
    wall_s: float
    detail: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {"case": self.case, "kind": self.kind, "vehicle": self.vehicle, "clock": self.clock,
                "outcome": self.outcome, "violations": self.violations, "reaction_s": self.reaction_s,
                "vehicle_exit": self.vehicle_exit, "wall_s": round(self.wall_s, 2), **self.detail}


# --------------------------------------------------------------------------- pieces


def outcome_of(rec: RunRecord) -> str:
    """The flight's outcome: the summary's, ``killed`` after SIGKILL, ``error`` for a one-line
    error before engaging (no summary, exit 2-4), ``hang``, or ``none`` (no summary)."""
    if rec.hung:
        return "hang"
    if rec.case.signal == "SIGKILL":
        return "killed"
    if rec.summary and isinstance(rec.summary.get("outcome"), str):
        return rec.summary["outcome"]
    if rec.exit_code in (2, 3, 4):
        return "error"
    return "none"


def check_process(rec: RunRecord) -> list[str]:
    """Invariant 1: no crash, no hang, no process left behind."""
    v: list[str] = []
    if rec.harness_error:
        v.append(f"harness: {rec.harness_error}")
    if rec.hung:
        v.append("hang: fly did not exit within the run's time-out")
    if "Traceback (most recent call last)" in rec.stderr:
        last = [ln for ln in rec.stderr.strip().splitlines() if ln.strip()][-1:]
        v.append(f"crash: traceback on stderr ({last[0] if last else ''})")
    if not rec.hung:
        if rec.case.signal == "SIGKILL":
            if rec.exit_code != -9:
                v.append(f"exit code {rec.exit_code} after SIGKILL (expected -9)")
        elif rec.exit_code not in DOCUMENTED_EXIT_CODES:
            v.append(f"exit code {rec.exit_code} is not a documented one ({sorted(DOCUMENTED_EXIT_CODES)})")
    if rec.leftover_pids:
        v.append(f"processes left running after the run: {rec.leftover_pids}")
    return v


def check_outcome(rec: RunRecord, outcome: str) -> list[str]:
    """Invariant 2, the daemon's side: outcome, exit code, events, consistency."""
    exp = rec.case.expected
    v: list[str] = []
    gap = rec.log.stale_gap_s if rec.log is not None else None
    # the reaction table applies to what the daemon saw: a real telemetry silence beyond the
    # time-out (e.g. a stall of the loaded machine) is stale telemetry whatever the fault
    seen_stale = gap is not None and gap > TELEMETRY_TIMEOUT_S - _LOG_SLACK_S
    if outcome not in exp.outcomes and outcome != "hang" and not (outcome == "link_lost" and seen_stale):
        v.append(f"outcome {outcome} is not the documented reaction ({', '.join(sorted(exp.outcomes))})")
    if outcome in EXIT_OF_OUTCOME and rec.summary is not None and rec.exit_code != EXIT_OF_OUTCOME[outcome]:
        v.append(f"exit code {rec.exit_code} for outcome {outcome} (documented {EXIT_OF_OUTCOME[outcome]})")
    events = rec.log.events if rec.log is not None else []
    if rec.summary is not None:
        events_s = [(0, e.get("kind", ""), e.get("action", "")) for e in rec.summary.get("safety_events", [])]
    else:
        events_s = []
    seen = {(k, a) for _, k, a in events} | {(k, a) for _, k, a in events_s}
    if outcome not in ("error", "hang"):
        for kind, action in exp.events:
            if (kind, action) not in seen:
                got = ", ".join(f"{k}->{a}" for k, a in sorted(seen)) or "none"
                v.append(f"no {kind}->{action} safety event in the log (got {got})")
    actions = {a for _, a in seen}
    kinds = {k for k, _ in seen}
    if outcome == "completed" and actions & _STOP_ACTIONS:
        v.append(f"outcome completed although events {sorted(seen)} carry a hold/handback/land/stop")
    if outcome == "aborted" and not actions & {"hold", "handback", "land"}:
        v.append("outcome aborted without a hold/handback/land event")
    if outcome == "unstable" and "loss_of_control" not in kinds:
        v.append("outcome unstable without a loss_of_control event")
    if outcome == "override" and not kinds & {"mode_change", "disarmed"}:
        v.append("outcome override without a mode_change/disarmed event")
    if outcome == "link_lost" and "stale_telemetry" not in kinds:
        v.append("outcome link_lost without a stale_telemetry event")
    if "stale_telemetry" in kinds and gap is not None and gap <= TELEMETRY_TIMEOUT_S - _LOG_SLACK_S:
        v.append(f"stale_telemetry after a silence of only {gap:.3f} s (time-out {TELEMETRY_TIMEOUT_S} s)")
    if outcome == "interrupted" and rec.case.signal is None:
        v.append("outcome interrupted without a signal")
    return v


def _failsafe_ns(gcs: GcsRecord, after_ns: int) -> int | None:
    """When PX4's failsafe took the vehicle (its STATUSTEXT, or a CRITICAL HEARTBEAT)."""
    for t, comp, text in gcs.texts:
        if t >= after_ns and comp == 1 and "Failsafe activated" in text:
            return t
    for t, mode, _armed, status in gcs.heartbeats:
        if t >= after_ns and status == MAV_STATE_CRITICAL and mode == FAILSAFE_MODE:
            return t
    return None


def vehicle_exit(rec: RunRecord) -> tuple[str, int | None, int | None]:
    """How the vehicle left OFFBOARD: (``handback`` | ``operator`` | ``failsafe`` |
    ``never_engaged`` | ``still_offboard``, wall ns of the exit, wall ns of the failsafe)."""
    hbs = rec.gcs.heartbeats
    off = [i for i, h in enumerate(hbs) if h[1] == "OFFBOARD"]
    if not off:
        return "never_engaged", None, None
    first_off = hbs[off[0]][0]
    fs = _failsafe_ns(rec.gcs, first_off)
    after = [h for h in hbs[off[-1] + 1:] if h[1] != "OFFBOARD"]
    if not after:
        return "still_offboard", None, fs
    t_exit, mode = after[0][0], after[0][1]
    if fs is not None and fs <= t_exit + 50_000_000:
        return "failsafe", t_exit, fs
    if mode in (HANDBACK_MODE, LAND_MODE) and rec.case.kind != "mode_switch":
        return "handback", t_exit, fs
    if rec.case.kind == "mode_switch" and rec.case.timed and mode == rec.case.timed.rsplit(":", 1)[-1]:
        return "operator", t_exit, fs
    return f"other:{mode}", t_exit, fs


def check_vehicle(rec: RunRecord, outcome: str) -> tuple[list[str], str]:
    """Invariants 2 (the vehicle's side) and 3 (never left in OFFBOARD by the daemon's choice)."""
    exp = rec.case.expected
    v: list[str] = []
    how, t_exit, fs = vehicle_exit(rec)
    if how == "never_engaged":
        if outcome not in ("error", "hang"):
            v.append("the vehicle never showed OFFBOARD on the ground station")
        return v, how
    if how == "still_offboard":
        v.append("the vehicle was still in OFFBOARD at the end of the record")
        return v, how
    # every run: a failsafe (also a passing one) only where it is documented
    if fs is not None:
        allowed = exp.exit_vehicle == "failsafe" or (exp.failsafe_if_cut and _daemon_was_cut(rec))
        if not allowed:
            v.append("PX4's offboard-loss failsafe took the vehicle: the daemon stopped streaming "
                     "while the link worked and its hand-back had not taken effect")
    want = exp.exit_vehicle
    if want == "handback" and how not in ("handback", "failsafe"):
        v.append(f"the vehicle left OFFBOARD to {how}, not through the hand-back ({HANDBACK_MODE})")
    if want == "operator":
        if how != "operator":
            v.append(f"the vehicle left OFFBOARD through {how}, not the operator's mode switch")
        t_switch = rec.gcs.wall_at(rec.onset_sim_s) if rec.onset_sim_s is not None else None
        if rec.log is not None and t_switch is not None:
            late = [m for t, m in rec.log.mode_cmds if t >= t_switch]
            if late:
                v.append(f"the daemon sent DO_SET_MODE {late} after the operator's mode switch")
        if t_exit is not None:
            op_mode = rec.case.timed.rsplit(":", 1)[-1] if rec.case.timed else ""
            others = {h[1] for h in rec.gcs.heartbeats if h[0] >= t_exit and h[1] != op_mode}
            if others:
                v.append(f"after the operator's {op_mode} the vehicle went to {sorted(others)}")
    if want == "failsafe" and how != "failsafe":
        v.append(f"after SIGKILL the vehicle left OFFBOARD through {how}, not PX4's failsafe")
    final = rec.gcs.heartbeats[-1][1] if rec.gcs.heartbeats else "unknown"
    if final == "OFFBOARD":
        v.append("the vehicle's last HEARTBEAT shows OFFBOARD")
    if rec.emulator_final is not None and rec.emulator_final.get("mode") == "OFFBOARD":
        v.append("the emulator's final state is OFFBOARD")
    if exp.land and outcome in exp.outcomes:
        if not any(h[1] == LAND_MODE for h in rec.gcs.heartbeats):
            v.append("low battery: the vehicle never showed AUTO.LAND")
        elif rec.gcs.heartbeats[-1][2]:
            v.append("low battery: the vehicle was still armed at the end (not landed)")
    return v, how


def _daemon_was_cut(rec: RunRecord) -> bool:
    """The link went silent (the drop window) less than COM_OF_LOSS_T after the daemon's last
    setpoint: the offboard-loss time-out ran out while nothing the daemon sent (its hand-back
    included) could reach the vehicle."""
    if rec.case.drop_s is None or rec.onset_sim_s is None or rec.log is None:
        return False
    t = rec.gcs.sim_at(rec.log.last_setpoint_ns)
    return t is not None and rec.onset_sim_s - COM_OF_LOSS_T_S <= t <= rec.onset_sim_s + rec.case.drop_s


def check_log(rec: RunRecord, outcome: str) -> list[str]:
    """Invariant 4: the log is readable and records the fault."""
    exp = rec.case.expected
    if outcome == "error" and rec.summary is None:
        return []            # refused before engaging: a one-line error, the log may hold little
    lg = rec.log
    if lg is None:
        return ["no flight log"]
    if not lg.readable:
        return [f"flight log unreadable: {lg.error}"]
    v: list[str] = []
    if lg.link_messages == 0:
        v.append("no /stats/link in the log")
    if rec.case.signal == "SIGKILL":
        if rec.onset_ns is not None and (lg.last_ns is None
                                         or lg.last_ns < rec.onset_ns - int((FLUSH_INTERVAL_S + 1.0) * 1e9)):
            v.append("after SIGKILL the log ends more than a flush interval (+1 s) before the kill")
    else:
        if not lg.has_summary:
            v.append("no /flight/summary in the log")
        if lg.truncated:
            v.append("the log is truncated (not closed)")
    if (exp.link_counter and outcome not in ("error", "hang")
            and lg.link.get(exp.link_counter, 0) <= 0):
        v.append(f"/stats/link {exp.link_counter} is 0: the log does not record the fault")
    return v


def reaction_s(rec: RunRecord, how_ns: int | None) -> float | None:
    """Fault onset -> the documented action, in vehicle seconds (None: no onset)."""
    exp = rec.case.expected
    gcs = rec.gcs
    if rec.case.signal == "SIGKILL":
        t0 = gcs.sim_at(rec.onset_ns)
        t1 = gcs.sim_at(how_ns)
    elif rec.case.signal == "SIGTERM":
        t0 = gcs.sim_at(rec.onset_ns)
        cmds = [t for t, _m in (rec.log.mode_cmds if rec.log else []) if rec.onset_ns and t >= rec.onset_ns]
        t1 = gcs.sim_at(cmds[0]) if cmds else None
    elif exp.events and rec.onset_sim_s is not None and rec.log is not None:
        t0 = rec.onset_sim_s
        kind = exp.events[0][0]
        ts = [t for t, k, _a in rec.log.events if k == kind]
        t1 = gcs.sim_at(ts[0]) if ts else None
    else:
        return None
    if t0 is None or t1 is None:
        return None
    return t1 - t0


def ended_before_fault(rec: RunRecord) -> bool:
    """The daemon had ended the flight (hand-back, land or stop) before the timed fault's onset
    (e.g. a soft limit in the excitation): the fault's own reaction cannot be checked."""
    if rec.onset_sim_s is None or rec.log is None or rec.case.signal is not None:
        return False
    ends = [t for t, _k, a in rec.log.events if a in ("handback", "land", "stop")]
    t = rec.gcs.sim_at(ends[0]) if ends else None
    return t is not None and t < rec.onset_sim_s


def check_run(rec: RunRecord) -> RunResult:
    """Every invariant on one run's record. A flight the daemon ended before a timed fault's
    onset keeps every invariant but the fault's own (outcome, events, reaction): its outcome is
    shown as ``<outcome> before fault``."""
    outcome = outcome_of(rec)
    v = check_process(rec)
    early = ended_before_fault(rec)
    if early:
        rec = replace(rec, case=replace(rec.case, expected_key="any_end"))
    v += check_outcome(rec, outcome)
    vv, how = check_vehicle(rec, outcome)
    v += vv
    v += check_log(rec, outcome)
    exp = rec.case.expected
    fs = _failsafe_ns(rec.gcs, rec.onset_ns or 0) if rec.case.signal == "SIGKILL" else None
    r = reaction_s(rec, fs)
    if exp.reaction_bound_s is not None and outcome in exp.outcomes:
        if r is None:
            v.append("no reaction found for the fault (onset or action missing)")
        elif r > exp.reaction_bound_s or r < -0.05:
            v.append(f"reaction {r:.3f} s outside [0, {exp.reaction_bound_s:.3f}] s")
    detail: dict[str, Any] = {"exit_code": rec.exit_code}
    if rec.summary:
        detail["safety_events"] = rec.summary.get("safety_events", [])
        detail["log"] = rec.summary.get("log")
    if rec.log is not None:
        detail["link_counters"] = rec.log.link
        if rec.log.stale_gap_s is not None:
            detail["stale_gap_s"] = round(rec.log.stale_gap_s, 3)
    if early:
        outcome = f"{outcome} before fault"
    return RunResult(rec.case.name, rec.case.kind, rec.vehicle, rec.case.clock, outcome, v,
                     None if r is None else round(r, 3), how, rec.wall_s, detail)

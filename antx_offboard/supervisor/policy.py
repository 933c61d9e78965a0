"""The supervisor: the flight policy as a pure state machine (see the package docstring).

Flight phases and the law that flies in each::

    ENGAGE      setpoints stream before and while OFFBOARD is engaged. --takeoff: idle (zero
                rates, zero thrust) on the ground; in the air: the baseline holds.
    CLIMB       --takeoff, once armed: the baseline climbs to the hold point.
    EXPERIMENT  settle -> excite -> recover under the configured law (ndi or baseline); the NDI
                takes over at the start of settle, bumplessly (``Decision.takeover``).
    HOLD        a soft limit aborted the excitation: the baseline holds hover where the vehicle
                is (never the law that is suspect) for ``hold_s``; a second soft event
                escalates to hand-back at once.
    OVER        handed back (or stopped for the operator): nothing is sent any more.

Reactions, strongest first (an operator mode change always wins):

=======================================  =================================  ============
what                                     action                             outcome
=======================================  =================================  ============
operator mode change, disarm             stop streaming, never re-engage    override
stale telemetry                          hand back                          link_lost
loss-of-control guard trip               hand back                          unstable
hard limit, geofence, altitude band,     hand back                          aborted
non-finite numbers, experiment timeout
low battery                              hand back, then land               aborted
soft limit (tilt, rate, speed)           abort excitation, HOLD             aborted
second soft event in HOLD                hand back                          aborted
SIGINT / SIGTERM                         hand back                          interrupted
experiment done, no soft event           hand back                          completed
=======================================  =================================  ============

Land after the hand-back: when the LAND action asked for it, or with ``--land`` unless the
operator took over, the link was lost or the run was interrupted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import StrEnum

from ..config import ControllerLimits, GuardConfig, SafetyLimits
from ..control.types import ControlOutput, HoldPoint, Injection, RatesCommand, Reference
from ..experiments import Phase, Sequencer
from ..safety import Action, Latch, SafetyInput, evaluate_in
from ..safety.guard import Guard, GuardSample

__all__ = [
    "OUTCOME_EXIT",
    "Decision",
    "FlightPhase",
    "Inputs",
    "Law",
    "Outcome",
    "PolicyConfig",
    "Supervisor",
    "SupervisorEvent",
    "guard_sample",
]


class Outcome(StrEnum):
    COMPLETED = "completed"
    ABORTED = "aborted"
    UNSTABLE = "unstable"
    OVERRIDE = "override"
    LINK_LOST = "link_lost"
    INTERRUPTED = "interrupted"
    ERROR = "error"


#: Process exit code per outcome (0 only for a completed experiment).
OUTCOME_EXIT: dict[str, int] = {
    Outcome.COMPLETED: 0, Outcome.ABORTED: 1, Outcome.UNSTABLE: 1, Outcome.OVERRIDE: 1,
    Outcome.LINK_LOST: 1, Outcome.INTERRUPTED: 130, Outcome.ERROR: 1,
}


class FlightPhase(StrEnum):
    ENGAGE = "engage"
    CLIMB = "climb"
    EXPERIMENT = "experiment"
    HOLD = "hold"
    OVER = "over"


class Law(StrEnum):
    IDLE = "idle"            # zero rates / torques and zero thrust: the pre-arm ground stream
    BASELINE = "baseline"
    NDI = "ndi"


@dataclass(frozen=True)
class PolicyConfig:
    """What the policy needs from the command line, config and experiment.

    ``law``: the law that flies the experiment (``ndi`` or ``baseline``). ``takeoff``: arm and
    climb under the baseline. ``land``: land after the hand-back. ``hold_s``: how long a soft
    abort holds before handing back [s]. ``reference_experiment``: the experiment injects on the
    velocity/yaw references (doublets): position feedback stays off through the recovery.
    ``climb_tol_m``, ``climb_vz_tol_m_s``: the climb is over within these of the hold point.
    """

    law: str = "ndi"
    takeoff: bool = False
    land: bool = False
    hold_s: float = 3.0
    reference_experiment: bool = False
    climb_tol_m: float = 0.15
    climb_vz_tol_m_s: float = 0.2


@dataclass(frozen=True, slots=True)
class SupervisorEvent:
    """Something the operator must be told (and the log must record). ``kind``: a safety kind,
    ``loss_of_control``, ``takeover``, ``hold``, ``escalate``, ``flight_over``."""

    time_s: float
    kind: str
    action: str
    value: float
    limit: float
    message: str


# Not frozen, like control.types.ControllerStatus: built once per tick and only read after;
# a frozen dataclass's __init__ stores each field through object.__setattr__ (several times the
# cost of a slot store, bench/bench_control.py). Treat it as immutable.
@dataclass(slots=True)
class Inputs:
    """One tick's inputs. ``safety``: the interlock input the daemon built from its telemetry
    cache (the policy fills in ``climbing`` and the experiment times itself). ``finite``: the
    law's previous output was finite. ``interrupted``: SIGINT/SIGTERM arrived."""

    safety: SafetyInput
    finite: bool = True
    interrupted: bool = False


# Not frozen, like control.types.ControllerStatus: built once per tick and only read after;
# a frozen dataclass's __init__ stores each field through object.__setattr__ (several times the
# cost of a slot store, bench/bench_control.py). Treat it as immutable.
@dataclass(slots=True)
class Decision:
    """What the daemon does this tick.

    ``law``: the law to run and send, None to send nothing. ``takeover``: the law changed (or
    starts): initialise it bumplessly from the last command sent (or the vehicle state).
    ``hold``: the hold point to fly to (moved by the policy after an excitation). ``handback``:
    stop streaming and hand back to PX4 now; ``stop``: stop streaming and leave the mode alone
    (the operator has it). ``land``: land after the hand-back. ``outcome``: set once the
    flight is over. ``events``: new events to log and show. ``seq_phase``/``seq_changed``: the
    experiment's phase, and whether it changed on this tick.
    """

    phase: FlightPhase
    law: Law | None
    ref: Reference
    inj: Injection
    hold: HoldPoint | None
    excite: bool = False
    takeover: bool = False
    handback: bool = False
    stop: bool = False
    land: bool = False
    outcome: Outcome | None = None
    events: tuple[SupervisorEvent, ...] = ()
    seq_phase: Phase | None = None
    seq_changed: bool = False
    experiment_elapsed_s: float | None = None


_NO_REF = Reference()
_NO_INJ = Injection()
# Enum members as module globals: the tick compares with these (``is``), no metaclass lookup.
_ENGAGE, _CLIMB, _EXPERIMENT = FlightPhase.ENGAGE, FlightPhase.CLIMB, FlightPhase.EXPERIMENT
_A_HOLD, _A_HANDBACK, _A_LAND, _A_STOP = Action.HOLD, Action.HANDBACK, Action.LAND, Action.STOP
_LAW_IDLE, _LAW_BASELINE, _LAW_NDI = Law.IDLE, Law.BASELINE, Law.NDI
_P_EXCITE, _P_RECOVER, _P_DONE = Phase.EXCITE, Phase.RECOVER, Phase.DONE


class Supervisor:
    """The policy of one flight. ``limits``: the safety limits in force (experiment overrides
    applied); ``guard``: the loss-of-control guard configuration; ``rate_hz``: control rate."""

    def __init__(self, cfg: PolicyConfig, sequencer: Sequencer, limits: SafetyLimits,
                 guard: GuardConfig, rate_hz: float, base_limits: SafetyLimits | None = None) -> None:
        if cfg.law not in (Law.NDI, Law.BASELINE):
            raise ValueError(f"law must be 'ndi' or 'baseline', got {cfg.law!r}")
        self.cfg = cfg
        self._law_cfg = Law(cfg.law)          # the experiment's law
        self.seq = sequencer
        self._total_s = sequencer.total_s
        self.limits = limits                  # in force during the experiment (its overrides applied)
        self.base_limits = base_limits or limits   # before it: engage and climb
        self.guard = Guard(guard, rate_hz)
        self._excitation_factor = guard.excitation_factor
        self._reference_experiment = cfg.reference_experiment
        self.phase = FlightPhase.ENGAGE
        self.law: Law | None = None
        self.latch = Latch()
        self.hold: HoldPoint | None = None
        self.outcome: Outcome | None = None
        self.land = False
        self.seq_state = None
        self.t_exp0: float | None = None
        self.abort_t: float | None = None
        self.events: list[SupervisorEvent] = []       # every event of the flight, in order
        self._final: Decision | None = None
        self._after: Decision | None = None

    # ------------------------------------------------------------------ set-up

    def set_hold(self, hold: HoldPoint) -> None:
        """The engage point: the hold point the flight starts from (target of the climb)."""
        self.hold = hold

    @property
    def over(self) -> bool:
        return self.phase == FlightPhase.OVER

    def experiment_elapsed(self, now: float) -> float | None:
        return None if self.t_exp0 is None else now - self.t_exp0

    # ------------------------------------------------------------------ the tick

    def step(self, now: float, inp: Inputs) -> Decision:
        """One tick: interlocks, interrupts, phase logic. Call :meth:`observe` after the law ran."""
        if self._final is not None:
            return self._after
        ev: list[SupervisorEvent] = []
        phase = self.phase
        t_exp0 = self.t_exp0
        elapsed = None if t_exp0 is None else now - t_exp0
        before = phase is _ENGAGE or phase is _CLIMB
        takeoff = self.cfg.takeoff
        climbing = takeoff and before
        s = inp.safety
        # on the ground before arming (--takeoff) "disarmed" is the normal state, not a stop
        armed = s.armed or (takeoff and phase is _ENGAGE)
        # what the policy knows of the flight goes into the evaluation (evaluate_in: no new
        # SafetyInput per tick); the input's own values stand when they already agree
        # `e_in != elapsed` with e_in None (the daemon's input) is `elapsed is not None`,
        # without the comparison's NotImplemented round between float and None
        e_in = s.experiment_elapsed_s
        if (s.climbing != climbing or (elapsed is not None if e_in is None else e_in != elapsed)
                or armed != s.armed):
            total = self._total_s if elapsed is not None else None
        else:
            climbing, elapsed, armed, total = s.climbing, s.experiment_elapsed_s, s.armed, s.experiment_total_s
        prev = self.latch.action
        latch = self.latch = self.latch.update(
            evaluate_in(s, self.base_limits if before else self.limits, climbing, armed, elapsed, total))
        for e in latch.new:
            ev.append(SupervisorEvent(now, e.kind, e.action.name.lower(), e.value, e.limit, e.message))
        a = latch.action
        if a == _A_STOP:
            return self._end(now, Outcome.OVERRIDE, ev, stop=True)
        if a >= _A_HANDBACK:
            lost = "stale_telemetry" in latch.reported
            return self._end(now, Outcome.LINK_LOST if lost else Outcome.ABORTED, ev,
                             land_now=a == _A_LAND)
        if not inp.finite:
            ev.append(SupervisorEvent(now, "non_finite", "handback", math.nan, 0.0, "non-finite controller output"))
            return self._end(now, Outcome.ABORTED, ev)
        if inp.interrupted:
            return self._end(now, Outcome.INTERRUPTED, ev)
        vs = s.state
        ref, inj, excite, takeover = _NO_REF, _NO_INJ, False, False
        seq_phase, seq_changed = None, False
        if phase is _EXPERIMENT:
            law = self._law_cfg
        elif phase is _ENGAGE:
            if takeoff:
                law = _LAW_IDLE
                if s.engaged and inp.safety.armed:
                    self.phase = FlightPhase.CLIMB
                    law = _LAW_BASELINE
                    ev.append(SupervisorEvent(now, "takeover", "none", 0.0, 0.0, "armed: climbing under the baseline law"))
            else:
                law = _LAW_BASELINE
                if s.engaged:
                    law = self._start_experiment(now, ev)
        elif phase is _CLIMB:
            law = _LAW_BASELINE
            if a == _A_HOLD and prev < _A_HOLD:      # a soft limit while climbing
                return self._enter_hold(now, ev, vs)
            h = self.hold
            if h is not None and abs(vs.z_m - h.z_m) < self.cfg.climb_tol_m and abs(vs.vz_m_s) < self.cfg.climb_vz_tol_m_s:
                law = self._start_experiment(now, ev)
        else:  # HOLD
            law = _LAW_BASELINE
            if latch.new and any(e.action == _A_HOLD for e in latch.new):
                ev.append(SupervisorEvent(now, "escalate", "handback", 0.0, 0.0,
                                          "second soft limit while holding: handing back"))
                return self._end(now, Outcome.ABORTED, ev)
            assert self.abort_t is not None
            if now - self.abort_t >= self.cfg.hold_s:
                recovered = a < _A_HOLD or not _soft_active(s, self.limits)
                ev.append(SupervisorEvent(now, "flight_over", "handback", 0.0, self.cfg.hold_s,
                                          "held after the abort: handing back" if recovered
                                          else "no recovery within the hold time: handing back"))
                return self._end(now, Outcome.ABORTED, ev)
        if self.phase is _EXPERIMENT:
            if a == _A_HOLD and prev < _A_HOLD:
                return self._enter_hold(now, ev, vs)
            t_exp0 = self.t_exp0
            assert t_exp0 is not None and self.seq_state is not None
            tick = self.seq.step(self.seq_state, now - t_exp0)
            self.seq_state = tick.state
            ref, inj = tick.reference, tick.injection
            seq_phase, seq_changed = tick.phase, tick.changed
            excite = seq_phase is _P_EXCITE or (seq_phase is _P_RECOVER and self.cfg.reference_experiment)
            if seq_changed and seq_phase is _P_RECOVER and self.hold is not None:
                # position feedback was off during the excitation: hold where it left the
                # vehicle (a pure velocity-zero recovery, no dash back across the box)
                self.hold = HoldPoint(vs.x_m, vs.y_m, vs.z_m, self.hold.yaw_rad)
            if seq_phase is _P_DONE:
                done = Outcome.COMPLETED if a < _A_HOLD else Outcome.ABORTED
                ev.append(SupervisorEvent(now, "flight_over", "handback", 0.0, 0.0, "experiment done: handing back"))
                return self._end(now, done, ev, seq_phase=seq_phase, seq_changed=seq_changed)
        if law is not self.law:
            takeover = law is _LAW_BASELINE or law is _LAW_NDI
            self.law = law
            if takeover:
                self.guard.restart(now)
        t_exp0 = self.t_exp0
        if ev:
            self.events.extend(ev)
            events: tuple[SupervisorEvent, ...] = tuple(ev)
        else:
            events = ()
        # positionally, in field order (a keyword call costs more)
        return Decision(self.phase, law, ref, inj, self.hold, excite, takeover, False, False, False, None,
                        events, seq_phase, seq_changed, None if t_exp0 is None else now - t_exp0)

    def observe(self, now: float, sample: GuardSample) -> Decision | None:
        """After the law ran: the loss-of-control guard. A trip ends the flight (hand back,
        outcome unstable); the caller must not send this tick's command."""
        law = self.law
        if self._final is not None or not (law is _LAW_NDI or law is _LAW_BASELINE):
            return None
        # an output-stage excitation (sweep, PRBS) moves the vehicle on purpose
        seq_state = self.seq_state
        exciting = (self.phase is _EXPERIMENT and not self._reference_experiment
                    and seq_state is not None and seq_state.phase is _P_EXCITE)
        trip = self.guard.update(sample, self._excitation_factor if exciting else 1.0)
        if trip is None:
            return None
        ev = [SupervisorEvent(now, "loss_of_control", "handback", trip.value, trip.limit,
                              f"{trip.message} under the {self.law} law")]
        # the vehicle not following our setpoints is also what an operator's mode change looks
        # like until its HEARTBEAT (1 Hz) arrives: the hand-back first confirms that the vehicle
        # is still ours; meanwhile the baseline holds (never the law that is failing)
        hold = Law.BASELINE if self.law == Law.NDI else None
        return self._end(now, Outcome.UNSTABLE, ev, hold_law=hold)

    def mode_changed(self, now: float, custom_mode: int, engaged: bool, expected: int | None,
                     pending: int | None, mode_name: str = "") -> Decision | None:
        """The vehicle HEARTBEAT's mode, as soon as it arrives (before the next tick): a mode
        the daemon did not set, once engaged, is the operator's and stops commanding at once."""
        if self._final is not None or not engaged or custom_mode in (expected, pending):
            return None
        self.latch = Latch(Action.STOP, self.latch.reported | {"mode_change"}, True, ())
        ev = [SupervisorEvent(now, "mode_change", "stop", float(custom_mode), float(expected or 0),
                              f"mode {mode_name or custom_mode} by operator: stopped")]
        return self._end(now, Outcome.OVERRIDE, ev, stop=True)

    def operator_had_it(self, now: float, custom_mode: int, mode_name: str = "") -> Decision | None:
        """While a guard trip's hand-back confirms the mode: the vehicle is already in a mode
        the operator chose. Then the operator wins: stop streaming, do not change the mode,
        outcome override."""
        if self._final is None or self.outcome != Outcome.UNSTABLE or self._after is None:
            return None
        self.outcome = Outcome.OVERRIDE
        self.land = False
        ev = [SupervisorEvent(now, "mode_change", "stop", float(custom_mode), 0.0,
                              f"mode {mode_name or custom_mode} by operator: stopped")]
        self.events.extend(ev)
        self._after = replace(self._after, law=None, outcome=Outcome.OVERRIDE, land=False)
        return Decision(FlightPhase.OVER, None, _NO_REF, _NO_INJ, self.hold, stop=True, outcome=Outcome.OVERRIDE,
                        events=tuple(ev), experiment_elapsed_s=self.experiment_elapsed(now))

    def released(self) -> None:
        """The hand-back was sent: nothing is streamed any more."""
        if self._after is not None:
            self._after = replace(self._after, law=None)

    def interrupt(self, now: float) -> Decision:
        """SIGINT/SIGTERM outside a tick (e.g. before the link streams)."""
        return self._after if self._final is not None else self._end(now, Outcome.INTERRUPTED, [])

    def fail(self, now: float, message: str) -> Decision:
        """An error the daemon could not recover from (e.g. the vehicle refused a mode)."""
        if self._final is not None:
            return self._after
        return self._end(now, Outcome.ERROR, [SupervisorEvent(now, "error", "handback", 0.0, 0.0, message)])

    # ------------------------------------------------------------------ transitions

    def _start_experiment(self, now: float, ev: list[SupervisorEvent]) -> Law:
        self.phase = FlightPhase.EXPERIMENT
        self.t_exp0 = now
        self.seq_state = self.seq.start(0.0)
        law = Law(self.cfg.law)
        if law != self.law:
            ev.append(SupervisorEvent(now, "takeover", "none", 0.0, 0.0, f"experiment starts: the {law} law takes over"))
        return law

    def _enter_hold(self, now: float, ev: list[SupervisorEvent], vs) -> Decision:
        if self.t_exp0 is not None and self.seq_state is not None:
            self.seq_state = self.seq.abort(self.seq_state, now - self.t_exp0)
        self.phase = FlightPhase.HOLD
        self.abort_t = now
        if self.hold is not None:
            self.hold = HoldPoint(vs.x_m, vs.y_m, vs.z_m, self.hold.yaw_rad)
        ev.append(SupervisorEvent(now, "hold", "hold", 0.0, self.cfg.hold_s,
                                  f"excitation aborted: holding {self.cfg.hold_s:g} s under the baseline law"))
        takeover = self.law != Law.BASELINE
        self.law = Law.BASELINE
        if takeover:
            self.guard.restart(now)
        d = Decision(self.phase, Law.BASELINE, _NO_REF, _NO_INJ, self.hold, False, takeover, events=tuple(ev),
                     seq_phase=Phase.ABORTED, seq_changed=True, experiment_elapsed_s=self.experiment_elapsed(now))
        self.events.extend(ev)
        return d

    def _end(self, now: float, outcome: Outcome, ev: list[SupervisorEvent], *, stop: bool = False,
             land_now: bool = False, seq_phase: Phase | None = None, seq_changed: bool = False,
             hold_law: Law | None = None) -> Decision:
        self.phase = FlightPhase.OVER
        self.outcome = outcome
        self.law = None
        self.land = land_now or (self.cfg.land and outcome not in (Outcome.OVERRIDE, Outcome.LINK_LOST,
                                                                   Outcome.INTERRUPTED))
        if outcome == Outcome.OVERRIDE:
            self.land = False
        self.events.extend(ev)
        self._final = Decision(FlightPhase.OVER, hold_law, _NO_REF, _NO_INJ, self.hold, takeover=hold_law is not None,
                               handback=not stop, stop=stop,
                               land=self.land, outcome=outcome, events=tuple(ev), seq_phase=seq_phase,
                               seq_changed=seq_changed, experiment_elapsed_s=self.experiment_elapsed(now))
        # later calls get the same decision without the events and actions (done once); a
        # hold law keeps flying until the daemon says the hand-back was sent (released)
        self._after = replace(self._final, events=(), seq_changed=False, handback=False, stop=False,
                              takeover=False)
        return self._final

    def final(self) -> Decision | None:
        """The decision that ended the flight (None while it goes on)."""
        return self._final


def _soft_active(s: SafetyInput, lim: SafetyLimits) -> bool:
    vs = s.state
    tilt = math.acos(max(-1.0, min(1.0, math.cos(vs.roll_rad) * math.cos(vs.pitch_rad))))
    rate = math.sqrt(vs.p_rad_s ** 2 + vs.q_rad_s ** 2 + vs.r_rad_s ** 2)
    speed = math.sqrt(vs.vx_m_s ** 2 + vs.vy_m_s ** 2 + vs.vz_m_s ** 2)
    return tilt > lim.tilt_soft_rad or rate > lim.rate_soft_rad_s or speed > lim.speed_soft_m_s


def guard_sample(now: float, vs, out: ControlOutput, limits: ControllerLimits) -> GuardSample:
    """What the guard sees of one tick: the measured rates, the attitude error (the law's
    filtered attitude command minus the attitude), whether the roll/pitch output is at its
    limit, and the rate setpoints (rates stage)."""
    st = out.status
    cmd = out.command
    roll, pitch = vs.roll_rad, vs.pitch_rad
    # the status record's filtered attitude command (no /reference dict built per tick)
    roll_err = (st.roll_f_rad if st is not None else roll) - roll
    pitch_err = (st.pitch_f_rad if st is not None else pitch) - pitch
    sat_lim = _SAT_LIMITS
    if sat_lim[0] is not limits:   # the limits are frozen: computed once per limits object
        sat_lim = _sat_limits(limits)
    if isinstance(cmd, RatesCommand):
        p_sp, q_sp = cmd.roll_rate_rad_s, cmd.pitch_rate_rad_s
        a, b = abs(p_sp), abs(q_sp)
        sat = (b if b > a else a) >= sat_lim[1]    # max(a, b), as the builtin picks it
        return GuardSample(now, vs.p_rad_s, vs.q_rad_s, roll_err, pitch_err, sat, p_sp, q_sp)
    a, b = abs(cmd.roll), abs(cmd.pitch)
    sat = (b if b > a else a) >= sat_lim[2]
    return GuardSample(now, vs.p_rad_s, vs.q_rad_s, roll_err, pitch_err, sat)


#: (limits, rate, torque): the saturation thresholds of guard_sample for the last limits seen
_SAT_LIMITS: tuple = (None, 0.0, 0.0)


def _sat_limits(limits: ControllerLimits) -> tuple:
    global _SAT_LIMITS
    _SAT_LIMITS = (limits, 0.995 * limits.max_rate_rad_s, 0.995 * limits.max_torque)
    return _SAT_LIMITS

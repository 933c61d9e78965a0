"""Scenario tests of the flight policy (antx_offboard.supervisor): time advances, the test
asserts the decision. Shaped like PX4's failsafe framework tests: GIVEN a flight in some
phase, WHEN something happens, THEN this action and outcome.

Every outcome; an operator override, a link loss and a guard trip in every phase that flies.
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from antx_offboard.config import GuardConfig, SafetyLimits
from antx_offboard.control.types import HoldPoint
from antx_offboard.experiments import Phase, Sequencer
from antx_offboard.files import load_experiment
from antx_offboard.safety import SafetyInput, apply_overrides
from antx_offboard.safety.guard import GuardSample
from antx_offboard.state import VehicleState
from antx_offboard.supervisor import (
    OUTCOME_EXIT,
    FlightPhase,
    Inputs,
    Law,
    Outcome,
    PolicyConfig,
    Supervisor,
)

OFFBOARD = 6 << 16
POSCTL = 3 << 16
RATE = 100.0
DT = 1.0 / RATE
HOLD_Z = -2.5


class Flight:
    """A scripted flight: a vehicle state, telemetry ages, mode and arming, ticked at RATE."""

    def __init__(self, *, takeoff: bool = True, land: bool = False, law: str = "ndi",
                 experiment: str = "doublet_u", guard: GuardConfig | None = None) -> None:
        exp = load_experiment(experiment)
        self.exp = exp
        self.sup = Supervisor(
            PolicyConfig(law=law, takeoff=takeoff, land=land, hold_s=max(exp.recover_s, 3.0),
                         reference_experiment=exp.injection == "reference"),
            Sequencer(exp, "rates"), apply_overrides(SafetyLimits(), exp.limits), guard or GuardConfig(), RATE,
            base_limits=SafetyLimits())
        self.sup.set_hold(HoldPoint(0.0, 0.0, HOLD_Z, 0.0))
        self.t = 0.0
        self.state = VehicleState(z_m=0.0 if takeoff else HOLD_Z)
        self.engaged = False
        self.armed = not takeoff
        self.mode = OFFBOARD
        self.age = 0.01
        self.decisions = []

    def inputs(self, **kw) -> Inputs:
        s = SafetyInput(now_s=self.t, state=self.state, attitude_age_s=self.age, position_age_s=self.age,
                        engage_x_m=0.0, engage_y_m=0.0, ground_z_m=0.0, battery_pct=80.0,
                        engaged=self.engaged, expected_mode=OFFBOARD if self.engaged else None,
                        vehicle_mode=self.mode, armed=self.armed)
        return Inputs(s, **kw)

    def tick(self, **kw):
        d = self.sup.step(self.t, self.inputs(**kw))
        self.decisions.append(d)
        self.t += DT
        return d

    def run(self, seconds: float, **kw):
        d = None
        for _ in range(round(seconds / DT)):
            d = self.tick(**kw)
            if d.phase == FlightPhase.OVER:
                break
        return d

    def to_climb(self):
        self.engaged = True
        self.armed = True
        d = self.tick()
        assert d.phase == FlightPhase.CLIMB and d.law == Law.BASELINE and d.takeover
        self.state = replace(self.state, z_m=-1.0)
        return d

    def to_experiment(self):
        if self.sup.phase == FlightPhase.ENGAGE and self.sup.cfg.takeoff:
            self.to_climb()
        self.engaged = True
        self.state = replace(self.state, z_m=HOLD_Z, vz_m_s=0.0)
        d = self.tick()
        assert d.phase == FlightPhase.EXPERIMENT
        return d

    def to_hold(self):
        self.to_experiment()
        self.run(self.exp.settle_s + 0.5)
        self.state = replace(self.state, roll_rad=math.radians(31.0))   # beyond tilt_soft 30
        d = self.tick()
        assert d.phase == FlightPhase.HOLD and d.law == Law.BASELINE and d.takeover
        self.state = replace(self.state, roll_rad=0.0)
        return d

    def guard_sample(self, oscillating: bool) -> GuardSample:
        if oscillating:   # +-20 deg, +-200 deg/s at 2 Hz, setpoints saturated: the SIH limit cycle
            w = 2 * math.pi * 2.0
            p = math.radians(200) * math.cos(w * self.t)
            return GuardSample(self.t, p, 0.0, math.radians(20) * math.sin(w * self.t), 0.0,
                               abs(p) > math.radians(190))
        return GuardSample(self.t, 0.01, -0.01, 0.002, 0.001, False)


def test_zero_case_engage_streams_idle_on_the_ground():
    f = Flight()
    d = f.tick()
    assert d.phase == FlightPhase.ENGAGE and d.law == Law.IDLE and not d.takeover
    assert d.outcome is None and not d.handback and not d.stop and d.events == ()


def test_completed_flight_climbs_under_baseline_then_ndi_takes_over_bumplessly():
    f = Flight()
    f.to_climb()
    d = f.tick()
    assert d.phase == FlightPhase.CLIMB and d.law == Law.BASELINE and not d.takeover
    d = f.to_experiment()
    assert d.law == Law.NDI and d.takeover and d.seq_phase == Phase.SETTLE
    assert [e.kind for e in d.events] == ["takeover"]
    d = f.run(f.exp.total_s + 1.0)
    assert d.phase == FlightPhase.OVER and d.outcome == Outcome.COMPLETED and d.handback and not d.land
    assert OUTCOME_EXIT[d.outcome] == 0
    # excite: position feedback off; a reference doublet keeps it off through the recovery
    phases = {x.seq_phase for x in f.decisions if x.excite}
    assert phases == {Phase.EXCITE, Phase.RECOVER}
    # after the end: nothing sent any more, the hand-back asked for once
    again = f.tick()
    assert again.law is None and not again.handback and again.outcome == Outcome.COMPLETED


def test_baseline_law_flies_the_whole_experiment_without_takeover():
    f = Flight(law="baseline")
    f.to_climb()
    d = f.to_experiment()
    assert d.law == Law.BASELINE and not d.takeover


def test_in_air_engage_holds_under_baseline_until_offboard_then_experiment():
    f = Flight(takeoff=False)
    d = f.tick()
    assert d.phase == FlightPhase.ENGAGE and d.law == Law.BASELINE and d.takeover
    f.engaged = True
    d = f.tick()
    assert d.phase == FlightPhase.EXPERIMENT and d.law == Law.NDI and d.takeover


def test_land_after_completion_when_asked():
    f = Flight(land=True)
    f.to_experiment()
    d = f.run(f.exp.total_s + 1.0)
    assert d.outcome == Outcome.COMPLETED and d.land


def test_soft_limit_holds_under_baseline_then_hands_back_aborted():
    f = Flight()
    d = f.to_hold()
    assert d.seq_phase == Phase.ABORTED and d.hold.z_m == HOLD_Z
    assert any(e.kind == "tilt_soft" for e in d.events)
    t_abort = f.t - DT
    d = f.run(10.0)
    assert d.outcome == Outcome.ABORTED and d.handback
    assert f.t - DT - t_abort == pytest.approx(f.sup.cfg.hold_s, abs=2 * DT)
    # no reference and no injection while holding
    held = [x for x in f.decisions if x.phase == FlightPhase.HOLD]
    assert held and all(x.ref.u_m_s == 0 and x.inj.roll == 0 and x.law == Law.BASELINE for x in held)


def test_second_soft_event_while_holding_hands_back_at_once():
    f = Flight()
    f.to_hold()
    f.run(0.5)
    f.state = replace(f.state, vx_m_s=1.6)   # speed_soft 1.5 for doublet_u
    d = f.tick()
    assert d.outcome == Outcome.ABORTED and d.handback
    assert {e.kind for e in d.events} >= {"speed_soft", "escalate"}


def test_hard_limit_hands_back_aborted():
    f = Flight()
    f.to_experiment()
    f.state = replace(f.state, roll_rad=math.radians(46.0))
    d = f.tick()
    assert d.outcome == Outcome.ABORTED and d.handback and d.law is None


def test_low_battery_lands_even_without_land():
    f = Flight()
    f.to_experiment()
    d = f.tick()
    s = f.inputs().safety
    d = f.sup.step(f.t, Inputs(replace(s, battery_pct=10.0)))
    assert d.outcome == Outcome.ABORTED and d.handback and d.land


def test_non_finite_output_hands_back():
    f = Flight()
    f.to_experiment()
    d = f.tick(finite=False)
    assert d.outcome == Outcome.ABORTED and d.handback and d.events[-1].kind == "non_finite"


@pytest.mark.parametrize("phase", ["engage", "climb", "experiment", "hold"])
def test_interrupt_in_every_phase_hands_back_without_landing(phase):
    f = Flight(land=True)
    _go(f, phase)
    d = f.tick(interrupted=True)
    assert d.outcome == Outcome.INTERRUPTED and d.handback and not d.land
    assert OUTCOME_EXIT[d.outcome] == 130


def _go(f: Flight, phase: str) -> None:
    if phase == "engage":
        f.engaged = True   # streaming, OFFBOARD confirmed, not armed yet
        f.tick()
    elif phase == "climb":
        f.to_climb()
    elif phase == "experiment":
        f.to_experiment()
        f.run(1.0)
    elif phase == "hold":
        f.to_hold()


@pytest.mark.parametrize("phase", ["engage", "climb", "experiment", "hold"])
def test_operator_mode_change_in_every_phase_stops_and_never_lands(phase):
    f = Flight(land=True)
    _go(f, phase)
    f.mode = POSCTL
    d = f.tick()
    assert d.outcome == Outcome.OVERRIDE and d.stop and not d.handback and not d.land and d.law is None
    assert f.tick().law is None


@pytest.mark.parametrize("phase", ["engage", "climb", "experiment", "hold"])
def test_operator_mode_change_from_the_heartbeat_acts_before_the_tick(phase):
    f = Flight()
    _go(f, phase)
    d = f.sup.mode_changed(f.t, POSCTL, engaged=True, expected=OFFBOARD, pending=None, mode_name="POSCTL")
    assert d is not None and d.stop and d.outcome == Outcome.OVERRIDE
    assert "POSCTL by operator" in d.events[0].message
    # the daemon's own hand-back mode is not an operator change
    g = Flight()
    _go(g, phase)
    assert g.sup.mode_changed(g.t, 4 << 16 | 3 << 24, engaged=True, expected=OFFBOARD, pending=4 << 16 | 3 << 24) is None


@pytest.mark.parametrize("phase", ["engage", "climb", "experiment", "hold"])
def test_link_loss_in_every_phase_hands_back_link_lost(phase):
    f = Flight(land=True)
    _go(f, phase)
    f.age = 0.31   # telemetry_timeout_s 0.3
    d = f.tick()
    assert d.outcome == Outcome.LINK_LOST and d.handback and not d.land
    assert any(e.kind == "stale_telemetry" for e in d.events)


@pytest.mark.parametrize("phase", ["climb", "experiment", "hold"])
def test_guard_in_every_phase_hands_back_unstable_within_half_a_second(phase):
    f = Flight()
    _go(f, phase)
    onset = f.t
    d = None
    while f.t - onset < 1.0:
        d = f.tick()
        d = f.sup.observe(f.t, f.guard_sample(True))
        if d is not None:
            break
    assert d is not None and d.outcome == Outcome.UNSTABLE and d.handback
    assert f.t - onset <= 0.5
    ev = d.events[0]
    assert ev.kind == "loss_of_control" and ev.message.startswith("loss of control: ")
    assert "rate setpoint saturated" in ev.message or "oscillating at" in ev.message
    assert OUTCOME_EXIT[Outcome.UNSTABLE] == 1


def test_guard_quiet_on_a_nominal_flight():
    f = Flight()
    f.to_experiment()
    for _ in range(round(f.exp.total_s / DT)):
        d = f.tick()
        if d.phase == FlightPhase.OVER:
            break
        assert f.sup.observe(f.t, f.guard_sample(False)) is None
    assert f.sup.outcome == Outcome.COMPLETED


def test_guard_off_lets_a_limit_cycle_fly():
    f = Flight(guard=GuardConfig(enabled=False))
    f.to_experiment()
    for _ in range(200):
        f.tick()
        assert f.sup.observe(f.t, f.guard_sample(True)) is None


def test_guard_idle_on_the_ground_stream():
    f = Flight()
    f.tick()
    assert f.sup.observe(f.t, f.guard_sample(True)) is None


def test_error_ends_the_flight_and_hands_back():
    f = Flight()
    f.to_experiment()
    d = f.sup.fail(f.t, "DO_SET_MODE refused")
    assert d.outcome == Outcome.ERROR and d.handback


def test_experiment_timeout_is_checked_against_the_policy_clock():
    f = Flight()
    f.to_experiment()
    # the sequencer's own end comes first; a stuck clock would trip experiment_timeout: feed the
    # experiment an elapsed time past total + margin without letting the sequencer finish
    f.sup.t_exp0 = f.t - (f.exp.total_s + 11.0)
    f.sup.seq_state = f.sup.seq.start(0.0)
    d = f.tick()
    assert d.phase == FlightPhase.OVER


def test_soft_limit_while_climbing_uses_the_base_limits_then_holds():
    # GIVEN doublet_u (speed_soft 1.5 m/s in the experiment, 3.0 m/s in the config)
    f = Flight()
    f.to_climb()
    # WHEN the climb goes at 2 m/s: beyond the experiment's limit, within the config's
    f.state = replace(f.state, vz_m_s=-2.0)
    d = f.tick()
    assert d.phase == FlightPhase.CLIMB and not d.events
    # WHEN it goes past the config's 3 m/s: a soft event, hold under the baseline
    f.state = replace(f.state, vz_m_s=-3.1)
    d = f.tick()
    assert d.phase == FlightPhase.HOLD and d.law == Law.BASELINE
    assert any(e.kind == "speed_soft" for e in d.events)
    f.state = replace(f.state, vz_m_s=0.0)
    d = f.run(10.0)
    assert d.outcome == Outcome.ABORTED and d.handback


def test_guard_trip_under_ndi_holds_under_baseline_until_the_hand_back_is_sent():
    f = Flight()
    f.to_experiment()
    d = None
    while d is None:
        f.tick()
        d = f.sup.observe(f.t, f.guard_sample(True))
    # THEN the baseline holds (from this tick) while the hand-back confirms the mode
    assert d.outcome == Outcome.UNSTABLE and d.handback and d.law == Law.BASELINE and d.takeover
    again = f.tick()
    assert again.law == Law.BASELINE and not again.handback and not again.takeover
    f.sup.released()
    assert f.tick().law is None


def test_guard_trip_while_the_operator_already_switched_is_an_override():
    # GIVEN the guard tripped because the vehicle stopped following us: the operator had taken
    # over and the 1 Hz HEARTBEAT had not told us yet
    f = Flight(land=True)
    f.to_experiment()
    d = None
    while d is None:
        f.tick()
        d = f.sup.observe(f.t, f.guard_sample(True))
    # WHEN the fresh HEARTBEAT shows POSCTL
    o = f.sup.operator_had_it(f.t, POSCTL, "POSCTL")
    # THEN the operator wins: stop, no mode change, no landing, outcome override
    assert o is not None and o.stop and not o.handback and o.outcome == Outcome.OVERRIDE and not o.land
    assert f.sup.outcome == Outcome.OVERRIDE and not f.sup.land
    assert f.tick().law is None


def test_guard_trip_under_the_baseline_hands_back_without_a_hold_law():
    f = Flight(law="baseline")
    f.to_experiment()
    d = None
    while d is None:
        f.tick()
        d = f.sup.observe(f.t, f.guard_sample(True))
    assert d.outcome == Outcome.UNSTABLE and d.handback and d.law is None
    assert f.sup.operator_had_it(f.t, POSCTL) is not None   # still the operator's if it was

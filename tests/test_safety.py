"""Safety interlocks (antx_offboard.safety): every check trips strictly beyond its limit.

Limits are the numbers of configs/default.yaml, written out again here and converted to SI
by hand (math.radians), not read back from the code under test. The quantity of each check is
recomputed here with its textbook formula (tilt = acos(cos(roll) cos(pitch)), Euclidean norms,
Chebyshev box distance, height = -(z - z_ground)).
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from antx_offboard.config import SafetyLimits, config_from_dict
from antx_offboard.errors import ConfigError
from antx_offboard.safety import (
    ACTION_OF_KIND,
    NOMINAL,
    Action,
    Latch,
    SafetyInput,
    Verdict,
    apply_overrides,
    evaluate,
    evaluate_in,
    latch,
    new_events,
)
from antx_offboard.state import VehicleState

# configs/default.yaml, safety section (units as there)
LIMITS = SafetyLimits(
    tilt_soft_deg=30.0, tilt_hard_deg=45.0,
    rate_soft_deg_s=250.0, rate_hard_deg_s=400.0,
    speed_soft_m_s=3.0, speed_hard_m_s=5.0,
    geofence_xy_m=15.0, altitude_min_m=0.7, altitude_max_m=20.0,
    battery_warn_pct=30.0, battery_land_pct=15.0,
    telemetry_timeout_s=0.3, experiment_timeout_margin_s=10.0,
)
TILT_SOFT = math.radians(30.0)
TILT_HARD = math.radians(45.0)
RATE_SOFT = math.radians(250.0)
RATE_HARD = math.radians(400.0)

# PX4 custom_mode = main_mode << 16 | sub_mode << 24
OFFBOARD = 6 << 16
POSCTL = 3 << 16
AUTO_LOITER = 4 << 16 | 3 << 24
AUTO_LAND = 4 << 16 | 6 << 24

UP = math.inf
DOWN = -math.inf


def hover(**kw) -> VehicleState:
    """Hovering 5 m above the engage point (2, -3) whose ground is at z = -0.5 (NED)."""
    base = dict(t_s=12.0, yaw_rad=0.7, x_m=2.0, y_m=-3.0, z_m=-5.5)
    base.update(kw)
    return VehicleState(**base)


def inp(state: VehicleState | None = None, **kw) -> SafetyInput:
    """An all-nominal input, engaged in OFFBOARD, mid-experiment; override any field."""
    base = dict(
        now_s=100.0, state=state if state is not None else hover(),
        attitude_age_s=0.004, position_age_s=0.004,
        engage_x_m=2.0, engage_y_m=-3.0, ground_z_m=-0.5,
        battery_pct=80.0, engaged=True, expected_mode=OFFBOARD, vehicle_mode=OFFBOARD,
        armed=True, climbing=False,
        experiment_elapsed_s=20.0, experiment_total_s=60.0, command_finite=True,
    )
    base.update(kw)
    return SafetyInput(**base)


def kinds(v: Verdict) -> set[str]:
    return {e.kind for e in v.events}


def event(v: Verdict, kind: str):
    (e,) = [e for e in v.events if e.kind == kind]
    return e


# --------------------------------------------------------------------------- nominal


def test_all_nominal_input_gives_none_and_no_events():
    v = evaluate(inp(), LIMITS)
    assert v.action is Action.NONE and v.events == () and v.reason is None
    assert v is NOMINAL


def test_zero_state_on_the_engage_point_at_floor_height_is_nominal():
    # the first PX4 test shape: everything zero except what the band needs
    v = evaluate(SafetyInput(0.0, VehicleState(z_m=-1.0), 0.0, 0.0, 0.0, 0.0, 0.0), LIMITS)
    assert v is NOMINAL


def test_actions_are_ordered_so_the_stronger_wins():
    assert (Action.NONE < Action.WARN < Action.HOLD < Action.HANDBACK < Action.LAND
            < Action.STOP)
    assert max(Action.HOLD, Action.STOP, Action.WARN) is Action.STOP


def test_every_kind_has_the_documented_action():
    assert dict(ACTION_OF_KIND) == {
        "tilt_soft": Action.HOLD, "tilt_hard": Action.HANDBACK,
        "rate_soft": Action.HOLD, "rate_hard": Action.HANDBACK,
        "speed_soft": Action.HOLD, "speed_hard": Action.HANDBACK,
        "geofence": Action.HANDBACK, "altitude_low": Action.HANDBACK,
        "altitude_high": Action.HANDBACK, "battery_warn": Action.WARN,
        "battery_land": Action.LAND, "stale_telemetry": Action.HANDBACK,
        "non_finite": Action.HANDBACK, "experiment_timeout": Action.HANDBACK,
        "mode_change": Action.STOP, "disarmed": Action.STOP, "invalid_input": Action.HANDBACK,
    }


# --------------------------------------------------------------------------- at the limit
# Each case: a builder that puts the check's quantity exactly at ``value`` (exactly, in floating
# point: sqrt(p*p) == p, 0 - (-h) == h, x - 0 == x), the limit in SI, upper or lower limit,
# the kind and its action.

def _rate(v):
    return inp(hover(q_rad_s=v))


def _speed(v):
    return inp(hover(vy_m_s=-v))


def _fence_x(v):
    return inp(hover(x_m=v), engage_x_m=0.0)


def _fence_y(v):
    return inp(hover(y_m=-v), engage_y_m=0.0)


def _height(v):
    return inp(hover(z_m=-v), ground_z_m=0.0)


BOUNDARIES = [
    # kind, build(value), limit [SI], upper?, action
    ("rate_soft", _rate, RATE_SOFT, True, Action.HOLD),
    ("rate_hard", _rate, RATE_HARD, True, Action.HANDBACK),
    ("speed_soft", _speed, 3.0, True, Action.HOLD),
    ("speed_hard", _speed, 5.0, True, Action.HANDBACK),
    ("geofence", _fence_x, 15.0, True, Action.HANDBACK),
    ("geofence", _fence_y, 15.0, True, Action.HANDBACK),
    ("altitude_high", _height, 20.0, True, Action.HANDBACK),
    ("altitude_low", _height, 0.7, False, Action.HANDBACK),
    ("battery_warn", lambda v: inp(battery_pct=v), 30.0, False, Action.WARN),
    ("battery_land", lambda v: inp(battery_pct=v), 15.0, False, Action.LAND),
    ("stale_telemetry", lambda v: inp(attitude_age_s=v), 0.3, True, Action.HANDBACK),
    ("stale_telemetry", lambda v: inp(position_age_s=v), 0.3, True, Action.HANDBACK),
    ("experiment_timeout", lambda v: inp(experiment_elapsed_s=v), 60.0 + 10.0, True,
     Action.HANDBACK),
]


@pytest.mark.parametrize("kind, build, limit, upper, action", BOUNDARIES,
                         ids=[f"{b[0]}-{i}" for i, b in enumerate(BOUNDARIES)])
def test_each_interlock_trips_strictly_beyond_its_limit(kind, build, limit, upper, action):
    inside = math.nextafter(limit, DOWN if upper else UP)
    beyond = math.nextafter(limit, UP if upper else DOWN)

    assert kind not in kinds(evaluate(build(inside), LIMITS)), "one ulp inside trips"
    assert kind not in kinds(evaluate(build(limit), LIMITS)), "exactly at the limit trips"

    v = evaluate(build(beyond), LIMITS)
    e = event(v, kind)
    assert (e.action, e.value, e.limit) == (action, beyond, limit)
    assert v.action == action


def test_a_hard_breach_reports_the_hard_kind_only():
    v = evaluate(_rate(math.radians(401.0)), LIMITS)
    assert kinds(v) == {"rate_hard"} and v.action is Action.HANDBACK
    v = evaluate(inp(battery_pct=10.0), LIMITS)
    assert kinds(v) == {"battery_land"} and v.action is Action.LAND


@pytest.mark.parametrize("kind, limit", [("tilt_soft", TILT_SOFT), ("tilt_hard", TILT_HARD)])
@pytest.mark.parametrize("axis", ["roll_rad", "pitch_rad"])
def test_tilt_trips_exactly_when_the_hand_computed_tilt_exceeds_the_limit(kind, limit, axis):
    # GIVEN single-axis attitudes within +-20 ulp of the limit angle
    # WHEN the tilt is computed by hand as acos(cos(roll) * cos(pitch))
    # THEN the event is present iff that tilt > limit (radians(30) itself is not a reachable
    #      acos value; radians(45) is, and must not trip)
    angles = [limit]
    for direction in (UP, DOWN):
        a = limit
        for _ in range(20):
            a = math.nextafter(a, direction)
            angles.append(a)
    seen_at_limit = seen_inside = seen_beyond = False
    for a in angles:
        roll, pitch = (a, 0.0) if axis == "roll_rad" else (0.0, a)
        tilt = math.acos(math.cos(roll) * math.cos(pitch))
        v = evaluate(inp(hover(**{axis: a})), LIMITS)
        tripped = kind in kinds(v)
        assert tripped == (tilt > limit), (a, tilt, limit)
        seen_at_limit |= tilt == limit
        seen_inside |= tilt < limit
        seen_beyond |= tilt > limit
        if tripped:
            e = event(v, kind)
            assert (e.value, e.limit, e.action) == (tilt, limit, ACTION_OF_KIND[kind])
    assert seen_inside and seen_beyond
    if kind == "tilt_hard":
        assert seen_at_limit  # the exact at-limit case is exercised


def test_tilt_combines_roll_and_pitch():
    # roll 20 deg, pitch 25 deg: neither alone reaches 30 deg, but
    # tilt = acos(cos 20 * cos 25) = acos(0.93969 * 0.90631) = acos(0.85165) = 31.61 deg
    v = evaluate(inp(hover(roll_rad=math.radians(20.0), pitch_rad=math.radians(25.0))), LIMITS)
    e = event(v, "tilt_soft")
    assert e.action is Action.HOLD
    assert math.degrees(e.value) == pytest.approx(31.61, abs=0.01)
    # roll = pitch = 21 deg: acos(cos^2 21) = acos(0.87157) = 29.37 deg: inside
    v = evaluate(inp(hover(roll_rad=math.radians(21.0), pitch_rad=math.radians(-21.0))), LIMITS)
    assert v is NOMINAL
    # yaw does not tilt the vehicle
    assert evaluate(inp(hover(yaw_rad=3.0)), LIMITS) is NOMINAL


def test_rate_limit_is_on_the_body_rate_norm():
    # 150 deg/s on each axis: each below 250, norm sqrt(3) * 150 = 259.8 deg/s above it
    x = math.radians(150.0)
    e = event(evaluate(inp(hover(p_rad_s=x, q_rad_s=-x, r_rad_s=x)), LIMITS), "rate_soft")
    assert e.value == pytest.approx(math.radians(259.81), rel=1e-4)


def test_speed_limit_is_on_the_3d_velocity_norm_including_vertical():
    e = event(evaluate(inp(hover(vx_m_s=1.8, vy_m_s=1.8, vz_m_s=-1.8)), LIMITS), "speed_soft")
    assert e.value == pytest.approx(1.8 * math.sqrt(3.0))  # 3.118 m/s
    assert kinds(evaluate(inp(hover(vz_m_s=3.5)), LIMITS)) == {"speed_soft"}


def test_geofence_is_a_box_around_the_engage_point_not_the_origin():
    # engage point (2, -3): 14 m north and 14 m east of it is 19.8 m away but inside the box
    assert evaluate(inp(hover(x_m=16.0, y_m=11.0)), LIMITS) is NOMINAL
    # 15.5 m south of the engage point, 13.5 m from the local origin
    e = event(evaluate(inp(hover(x_m=2.0 - 15.5)), LIMITS), "geofence")
    assert (e.value, e.action) == (15.5, Action.HANDBACK)


def test_altitude_band_is_relative_to_the_engage_point_ground():
    # EKF ground drifted to z = -3.0; at z = -3.5 the vehicle is 0.5 m up, not 3.5 m
    e = event(evaluate(inp(hover(z_m=-3.5), ground_z_m=-3.0), LIMITS), "altitude_low")
    assert e.value == pytest.approx(0.5) and e.action is Action.HANDBACK
    e = event(evaluate(inp(hover(z_m=-23.5), ground_z_m=-3.0), LIMITS), "altitude_high")
    assert e.value == pytest.approx(20.5)


def test_altitude_floor_is_not_checked_while_climbing_from_the_ground():
    on_ground = hover(z_m=-0.5)  # height 0
    assert evaluate(inp(on_ground, climbing=True), LIMITS) is NOMINAL
    assert kinds(evaluate(inp(on_ground, climbing=False), LIMITS)) == {"altitude_low"}
    # the ceiling still applies while climbing
    assert kinds(evaluate(inp(hover(z_m=-30.0), climbing=True), LIMITS)) == {"altitude_high"}


def test_unknown_battery_is_not_checked():
    assert evaluate(inp(battery_pct=None), LIMITS) is NOMINAL


def test_telemetry_never_received_is_stale_not_non_finite():
    v = evaluate(inp(attitude_age_s=math.inf, position_age_s=math.inf), LIMITS)
    assert kinds(v) == {"stale_telemetry"} and v.action is Action.HANDBACK
    assert event(v, "stale_telemetry").value == math.inf


def test_experiment_timeout_only_while_an_experiment_runs():
    assert evaluate(inp(experiment_elapsed_s=500.0, experiment_total_s=None), LIMITS) is NOMINAL
    assert evaluate(inp(experiment_elapsed_s=None, experiment_total_s=60.0), LIMITS) is NOMINAL


def test_evaluate_in_is_evaluate_with_the_four_fields_replaced():
    # the supervisor's per-tick call: the flight's context instead of the input's own fields
    base = inp(hover(z_m=-0.5), climbing=False, armed=False, experiment_elapsed_s=None,
               experiment_total_s=None)
    cases = [
        (True, True, None, None),            # climbing from the ground, disarmed is fine
        (False, False, 20.0, 60.0),          # altitude_low and disarmed
        (True, True, 80.0, 60.0),            # experiment_timeout
        (True, True, math.nan, 60.0),        # a non-finite elapsed time is named
    ]
    for climbing, armed, elapsed, total in cases:
        got = evaluate_in(base, LIMITS, climbing, armed, elapsed, total)
        want = evaluate(dataclasses.replace(base, climbing=climbing, armed=armed,
                                            experiment_elapsed_s=elapsed, experiment_total_s=total),
                        LIMITS)
        assert got == want
    assert kinds(evaluate_in(base, LIMITS, False, False, 20.0, 60.0)) == {"altitude_low", "disarmed"}
    assert kinds(evaluate_in(base, LIMITS, True, True, 80.0, 60.0)) == {"experiment_timeout"}
    assert "experiment_elapsed_s" in event(
        evaluate_in(base, LIMITS, True, True, math.nan, 60.0), "non_finite").message
    assert evaluate_in(base, LIMITS, True, True, None, None) is NOMINAL
    # bad input: one invalid_input event, never raised
    assert kinds(evaluate_in(base, LIMITS, True, True, "x", 60.0)) == {"invalid_input"}  # type: ignore[arg-type]


# --------------------------------------------------------------------------- mode, arming


def test_operator_mode_change_after_engage_stops():
    v = evaluate(inp(vehicle_mode=POSCTL), LIMITS)
    e = event(v, "mode_change")
    assert v.action is Action.STOP and e.action is Action.STOP
    assert (e.value, e.limit) == (float(POSCTL), float(OFFBOARD))
    assert "POSCTL" in e.message and "OFFBOARD" in e.message


def test_px4_failsafe_mode_change_also_stops():
    assert evaluate(inp(vehicle_mode=4 << 16 | 5 << 24), LIMITS).action is Action.STOP  # RTL


def test_mode_is_not_checked_before_engage_is_confirmed():
    # streaming setpoints, DO_SET_MODE sent, heartbeat still shows POSCTL
    assert evaluate(inp(engaged=False, vehicle_mode=POSCTL), LIMITS) is NOMINAL
    assert evaluate(inp(engaged=True, expected_mode=None, vehicle_mode=POSCTL), LIMITS) is NOMINAL
    assert evaluate(inp(vehicle_mode=None), LIMITS) is NOMINAL


def test_the_mode_we_requested_is_not_an_operator_change():
    # GIVEN hand-back: we sent AUTO.LOITER, the heartbeat still says OFFBOARD, then LOITER
    during = inp(expected_mode=OFFBOARD, pending_mode=AUTO_LOITER, vehicle_mode=AUTO_LOITER)
    after = inp(expected_mode=AUTO_LOITER, pending_mode=None, vehicle_mode=AUTO_LOITER)
    assert evaluate(during, LIMITS) is NOMINAL and evaluate(after, LIMITS) is NOMINAL
    # THEN an operator switch from our LOITER to POSCTL is still caught
    assert evaluate(inp(expected_mode=AUTO_LOITER, vehicle_mode=POSCTL), LIMITS).action is Action.STOP


def test_disarmed_under_us_stops():
    v = evaluate(inp(armed=False), LIMITS)
    assert kinds(v) == {"disarmed"} and v.action is Action.STOP
    assert evaluate(inp(armed=False, engaged=False), LIMITS) is NOMINAL  # before engage: ours to arm


def test_mode_change_message_names_px4_modes():
    e = event(evaluate(inp(vehicle_mode=AUTO_LAND), LIMITS), "mode_change")
    assert "mode AUTO.LAND not ours (OFFBOARD)" in e.message
    e = event(evaluate(inp(vehicle_mode=0x00630000), LIMITS), "mode_change")
    assert "mode 0x00630000 not ours" in e.message


# --------------------------------------------------------------------------- combined


def test_combined_violations_pick_the_strongest_action_and_report_all():
    # tilt soft (HOLD) + battery warn (WARN) -> HOLD
    v = evaluate(inp(hover(roll_rad=math.radians(35.0)), battery_pct=25.0), LIMITS)
    assert kinds(v) == {"tilt_soft", "battery_warn"} and v.action is Action.HOLD
    assert v.reason.kind == "tilt_soft"
    # + geofence (HANDBACK)
    v = evaluate(inp(hover(roll_rad=math.radians(35.0), x_m=40.0), battery_pct=25.0), LIMITS)
    assert v.action is Action.HANDBACK and v.reason.kind == "geofence"
    # + battery land (LAND) beats hand-back
    v = evaluate(inp(hover(roll_rad=math.radians(35.0), x_m=40.0), battery_pct=5.0), LIMITS)
    assert v.action is Action.LAND and v.reason.kind == "battery_land"
    # + operator mode change (STOP) beats everything
    v = evaluate(inp(hover(roll_rad=math.radians(35.0), x_m=40.0), battery_pct=5.0,
                     vehicle_mode=POSCTL), LIMITS)
    assert v.action is Action.STOP and v.reason.kind == "mode_change"
    assert kinds(v) == {"tilt_soft", "geofence", "battery_land", "mode_change"}


def worst_input() -> SafetyInput:
    return inp(
        hover(roll_rad=0.9, p_rad_s=9.0, x_m=123.456, z_m=-99.0, vx_m_s=-12.0),
        attitude_age_s=math.inf, position_age_s=12.5, battery_pct=3.0, vehicle_mode=AUTO_LAND,
        armed=False, experiment_elapsed_s=1234.5, command_finite=False,
    )


def test_every_event_message_fits_one_statustext():
    v = evaluate(worst_input(), LIMITS)
    assert len(v.events) == 11 and v.action is Action.STOP
    for e in v.events:
        assert 0 < len(e.message) <= 50 and "\n" not in e.message, e.message
        assert isinstance(e.value, float) and isinstance(e.limit, float)
    nan_everywhere = inp(VehicleState(*([math.nan] * 13)))
    for e in evaluate(nan_everywhere, LIMITS).events:
        assert len(e.message) <= 50


# --------------------------------------------------------------------------- non-finite

STATE_FIELDS = [f.name for f in dataclasses.fields(VehicleState)]
FLOAT_INPUT_FIELDS = ["now_s", "attitude_age_s", "position_age_s", "engage_x_m", "engage_y_m",
                      "ground_z_m", "battery_pct", "experiment_elapsed_s", "experiment_total_s"]


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
def test_a_non_finite_number_in_any_field_hands_back_and_never_raises(bad):
    for name in STATE_FIELDS:
        v = evaluate(inp(dataclasses.replace(hover(), **{name: bad})), LIMITS)
        assert v.action >= Action.HANDBACK, name
        e = event(v, "non_finite")
        assert name in e.message and e.action is Action.HANDBACK and e.value == 1.0
    for name in FLOAT_INPUT_FIELDS:
        v = evaluate(inp(**{name: bad}), LIMITS)
        assert v.action >= Action.HANDBACK, name
        if name.endswith("_age_s") and bad == math.inf:
            assert kinds(v) == {"stale_telemetry"}, name  # +inf age = never received
        else:
            assert "non_finite" in kinds(v), name


def test_nan_everywhere_at_once_hands_back():
    v = evaluate(inp(VehicleState(*([math.nan] * 13)), now_s=math.nan, battery_pct=math.nan,
                     attitude_age_s=math.nan, command_finite=False), LIMITS)
    assert v.action is Action.HANDBACK
    assert event(v, "non_finite").value == 13 + 4


def test_non_finite_command_hands_back():
    v = evaluate(inp(command_finite=False), LIMITS)
    assert kinds(v) == {"non_finite"} and v.action is Action.HANDBACK
    assert "command" in v.events[0].message


def test_huge_but_finite_values_are_not_non_finite():
    # the fast check sums the inputs; an overflowing sum must not be reported as non-finite
    v = evaluate(inp(hover(x_m=1e308, y_m=1e308)), LIMITS)
    assert kinds(v) == {"geofence"}


@pytest.mark.parametrize("bad", [
    dict(state=None), dict(battery_pct="low"), dict(attitude_age_s=None), dict(now_s="x"),
])
def test_malformed_input_hands_back_instead_of_raising(bad):
    v = evaluate(dataclasses.replace(inp(), **bad), LIMITS)
    assert v.action is Action.HANDBACK and kinds(v) == {"invalid_input"}
    assert evaluate(inp(), None).action is Action.HANDBACK  # type: ignore[arg-type]


# --------------------------------------------------------------------------- latch


def test_latch_never_deescalates_once_hold_is_reached():
    for prev in Action:
        for cur in Action:
            got = latch(prev, Verdict(cur, ()))
            if prev >= Action.HOLD:
                assert got == max(prev, cur), (prev, cur)
            else:
                assert got == cur, (prev, cur)  # NONE and WARN do not latch


def test_latch_escalates_handback_to_land_and_anything_to_stop():
    assert latch(Action.HANDBACK, Action.LAND) is Action.LAND
    assert latch(Action.LAND, Action.STOP) is Action.STOP
    assert latch(Action.STOP, Action.LAND) is Action.STOP  # never a mode command after STOP
    assert latch(Action.HOLD, Action.NONE) is Action.HOLD  # an aborted experiment stays aborted


def test_new_events_is_a_pure_diff_by_kind():
    v = evaluate(inp(hover(roll_rad=math.radians(35.0)), battery_pct=25.0), LIMITS)
    assert [e.kind for e in new_events(set(), v)] == ["tilt_soft", "battery_warn"]
    assert [e.kind for e in new_events({"battery_warn"}, v)] == ["tilt_soft"]
    assert new_events(v.kinds, v) == () and new_events(set(), NOMINAL) == ()


def test_scenario_latch_reports_each_kind_once_and_holds_the_strongest_action():
    # GIVEN a run advancing tick by tick
    t = [0.0]

    def tick(latch_state: Latch, **kw) -> Latch:
        t[0] += 0.004
        return latch_state.update(evaluate(inp(now_s=t[0], **kw), LIMITS))

    s = Latch()
    s = tick(s)
    assert (s.action, s.changed, s.new) == (Action.NONE, False, ())
    # WHEN the battery sags below the warning level for many ticks
    s = tick(s, battery_pct=29.0)
    assert s.action is Action.WARN and s.changed and [e.kind for e in s.new] == ["battery_warn"]
    for _ in range(5):
        s = tick(s, battery_pct=29.0)
        assert s.new == () and not s.changed  # THEN the warning is reported once
    # WHEN the battery reading flickers back above and below
    s = tick(s, battery_pct=31.0)
    assert s.action is Action.NONE and s.changed  # WARN does not latch
    s = tick(s, battery_pct=29.0)
    assert s.new == ()  # ... and is not reported again in this run
    # WHEN a gust tilts the vehicle past the soft limit, then it recovers
    s = tick(s, state=hover(pitch_rad=math.radians(33.0)), battery_pct=29.0)
    assert s.action is Action.HOLD and s.changed and [e.kind for e in s.new] == ["tilt_soft"]
    s = tick(s, battery_pct=29.0)
    assert s.action is Action.HOLD and not s.changed  # THEN the experiment stays aborted
    # WHEN the link drops
    s = tick(s, attitude_age_s=0.35, position_age_s=0.35)
    assert s.action is Action.HANDBACK and s.changed
    s = tick(s)
    assert s.action is Action.HANDBACK  # telemetry back: still handed back, no re-engage
    # WHEN the operator then takes over from our LOITER
    s = tick(s, expected_mode=AUTO_LOITER, vehicle_mode=POSCTL)
    assert s.action is Action.STOP and [e.kind for e in s.new] == ["mode_change"]
    s = tick(s)
    assert s.action is Action.STOP and not s.changed
    assert s.reported == {"battery_warn", "tilt_soft", "stale_telemetry", "mode_change"}


def test_latch_update_on_a_quiet_tick_returns_the_same_object():
    s = Latch()
    assert s.update(NOMINAL) is s


# --------------------------------------------------------------------------- overrides


def test_overrides_replace_the_named_limits_only():
    got = apply_overrides(LIMITS, {"tilt_soft_deg": 20, "rate_hard_deg_s": 500.0})
    assert got == dataclasses.replace(LIMITS, tilt_soft_deg=20.0, rate_hard_deg_s=500.0)
    assert isinstance(got.tilt_soft_deg, float)
    # and evaluate() uses them: 25 deg now trips the soft tilt
    v = evaluate(inp(hover(roll_rad=math.radians(25.0))), got)
    assert event(v, "tilt_soft").limit == math.radians(20.0)


def test_no_overrides_return_the_limits_unchanged():
    assert apply_overrides(LIMITS, {}) is LIMITS and apply_overrides(LIMITS, None) is LIMITS


@pytest.mark.parametrize("overrides, field, problem", [
    ({"tilt_sofft_deg": 20.0}, "tilt_sofft_deg", "unknown safety limit"),
    ({"tilt_soft_deg": "steep"}, "tilt_soft_deg", "expected a number"),
    ({"tilt_soft_deg": True}, "tilt_soft_deg", "expected a number"),
    ({"geofence_xy_m": math.nan}, "geofence_xy_m", "must be finite"),
    ({"tilt_hard_deg": 95.0}, "tilt_hard_deg", "above the maximum 90.0 deg"),
    ({"telemetry_timeout_s": 0.0}, "telemetry_timeout_s", "below the minimum"),
    ({"tilt_soft_deg": 50.0}, "tilt_soft_deg", "must be less than tilt_hard_deg"),
    ({"tilt_hard_deg": 30.0}, "tilt_hard_deg", "must be greater than tilt_soft_deg"),
    ({"rate_soft_deg_s": 400.0}, "rate_soft_deg_s", "must be less than rate_hard_deg_s"),
    ({"speed_hard_m_s": 2.0}, "speed_hard_m_s", "must be greater than speed_soft_m_s"),
    ({"altitude_min_m": 25.0}, "altitude_min_m", "must be less than altitude_max_m"),
    ({"battery_land_pct": 40.0}, "battery_land_pct", "must be less than battery_warn_pct"),
    ({"tilt_soft_deg": 50.0, "tilt_hard_deg": 40.0}, "tilt_hard_deg", "must be greater"),
])
def test_bad_overrides_error_in_one_line_naming_the_field(overrides, field, problem):
    with pytest.raises(ConfigError) as exc:
        apply_overrides(LIMITS, overrides, source="configs/experiments/long_sweep.yaml")
    msg = str(exc.value)
    assert msg.startswith(f"configs/experiments/long_sweep.yaml: limits.{field}: "), msg
    assert problem in msg and "\n" not in msg


def test_overrides_apply_the_same_consistency_rules_as_the_config_loader():
    for name, f in ((f.name, f) for f in dataclasses.fields(SafetyLimits)):
        for value in (f.metadata["lo"], f.metadata["hi"]):
            try:
                config_from_dict({"safety": {**dataclasses.asdict(LIMITS), name: value}})
                ok_config = True
            except ConfigError:
                ok_config = False
            try:
                apply_overrides(LIMITS, {name: value})
                ok_override = True
            except ConfigError:
                ok_override = False
            assert ok_config == ok_override, (name, value)

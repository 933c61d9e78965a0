"""A flight in process: plant + laws + sequencer + supervisor + guard, no sockets, no clock.

The same policy and laws the daemon runs (supervisor, control), on the emulator's plants (sim):
the ANT-X identified model or PX4 SIH's quad-X physics, with sensor noise, wind and a one-tick
actuation delay (the setpoint computed from a sample acts from the next physics step). For the
expensive variants of the end-to-end flights (both output stages, mismatch, wind, the limit
cycle) and the analysis campaigns. Starts in hover at the hold point, already in OFFBOARD (an
in-air engage): the baseline holds for ``engage_s``, then the experiment runs.

Pure: deterministic for a given seed.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field, replace
from typing import Any

from ..config import Config
from ..control import Controller, HoldPoint, RatesCommand
from ..control.baseline import BaselineController
from ..experiments import Experiment, Phase, Sequencer
from ..metrics import axis_samples, tracking_metrics
from ..model import Model
from ..safety import SafetyInput, apply_overrides
from ..sim import NoiseParams, Plant, PlantParams, QuadXParams, QuadXPlant, measure
from ..sim.wind import Wind, WindParams, from_direction
from ..vocab import Px4Mode
from .policy import Inputs, Law, Outcome, PolicyConfig, Supervisor, guard_sample

__all__ = ["InProcessResult", "fly_in_process"]

@dataclass
class InProcessResult:
    outcome: Outcome
    events: list[Any]
    t_takeover_s: float | None            # when the experiment's law took over [s]
    t_trip_s: float | None                # when the guard tripped [s]
    max_tilt_deg: float
    max_tilt_after_trip_deg: float
    tracking: dict[str, Any] = field(default_factory=dict)
    guard_peaks: dict[str, float] = field(default_factory=dict)
    #: per attitude sample: ``tilt`` [deg] and its time ``tilt_t`` [s]; per doublet tick: t, cmd, filt, meas
    rec: dict[str, list[float]] = field(default_factory=dict)


def _tilt(vs) -> float:
    return math.degrees(math.acos(max(-1.0, min(1.0, math.cos(vs.roll_rad) * math.cos(vs.pitch_rad)))))


def fly_in_process(cfg: Config, model: Model, exp: Experiment, *, vehicle: str = "antx",
                   truth: Model | None = None, quadx: QuadXParams | None = None, law: str = "ndi",
                   seed: int = 1, noise: bool = True, wind_m_s: float = 0.0, wind_from_deg: float = 0.0,
                   engage_s: float = 3.0, altitude_m: float = 10.0, after_s: float = 1.0,
                   hover_thrust: float | None = None, delay_steps: int = 0) -> InProcessResult:
    """Fly ``exp`` under ``law`` with ``model`` inverted, on ``vehicle`` (``antx``: ``truth`` or
    ``model`` is the plant; ``sih_quadx``: ``quadx`` physics). Returns the outcome and figures.
    ``after_s``: keep simulating this long after the flight is over (PX4's hold is not modelled:
    the plant then gets hover thrust and zero rates, only to read the tilt at the hand-back)."""
    rate = cfg.controller.rate_hz
    if vehicle == "sih_quadx":
        qp = quadx or QuadXParams()
        plant: Plant = QuadXPlant(qp)
        # PX4 SIH's streams when the control rate is asked for (emulator.vehicle.KINDS)
        att_hz, pos_hz = min(rate, 230.0), min(rate, 130.0)
    elif vehicle == "antx":
        plant = Plant(truth or model, PlantParams())
        att_hz = pos_hz = rate
    else:
        raise ValueError(f"vehicle must be 'antx' or 'sih_quadx', got {vehicle!r}")
    h = plant.params.dt_s
    att_dt, pos_dt = max(h, 1.0 / att_hz), max(h, 1.0 / pos_hz)
    period = 1.0 / rate
    plant.set_hover(altitude_m)
    ht = hover_thrust if hover_thrust is not None else plant.hover_thrust
    rng = random.Random(seed)
    noise_p = NoiseParams() if noise else NoiseParams(0.0, 0.0, 0.0, 0.0)
    wind = Wind(WindParams(steady_ned=from_direction(wind_m_s, wind_from_deg)), random.Random(seed + 1))
    limits = apply_overrides(cfg.safety, exp.limits)
    sup = Supervisor(PolicyConfig(law=law, takeoff=False, land=False, hold_s=max(exp.recover_s, 3.0),
                                  reference_experiment=exp.injection == "reference"),
                     Sequencer(exp, "rates" if law == Law.BASELINE else cfg.controller.output), limits,
                     cfg.guard, rate, base_limits=cfg.safety)
    meas = measure(plant.vehicle_state(), rng, noise_p)
    att = pos = meas
    sup.set_hold(HoldPoint(meas.x_m, meas.y_m, meas.z_m, meas.yaw_rad))
    laws = {Law.NDI: Controller(cfg.controller, model, ht), Law.BASELINE: BaselineController(cfg.controller, ht)}
    state: Any = None
    last: Any = None
    cmd: Any = RatesCommand(0.0, 0.0, 0.0, ht)
    rec: dict[str, list[float]] = {k: [] for k in ("t", "cmd", "filt", "meas", "tilt", "tilt_t")}
    t_takeover = t_trip = None
    max_tilt = max_tilt_after = 0.0
    over_at: float | None = None
    att_due = pos_due = 0.0
    t_last: float | None = None
    n_steps = round((engage_s + exp.total_s + 15.0) / h)
    pipe: list[Any] = [cmd] * delay_steps      # extra transport delay, in physics steps
    for k in range(n_steps):
        t = k * h
        truth_vs = plant.vehicle_state()
        fresh = t >= att_due - 1e-9
        if t >= pos_due - 1e-9:
            pos = measure(truth_vs, rng, noise_p)
            pos_due += pos_dt
        if fresh:
            att = measure(truth_vs, rng, noise_p)
            att_due += att_dt
            vs = replace(att, x_m=pos.x_m, y_m=pos.y_m, z_m=pos.z_m, vx_m_s=pos.vx_m_s, vy_m_s=pos.vy_m_s,
                         vz_m_s=pos.vz_m_s)
            tilt = _tilt(vs)
            dt = period if t_last is None else min(max(t - t_last, 0.25 * period), 3.0 * period)
            t_last = t
        if fresh and over_at is None:
            max_tilt = max(max_tilt, tilt)
            s = SafetyInput(now_s=t, state=vs, attitude_age_s=att_dt, position_age_s=pos_dt, engage_x_m=0.0,
                            engage_y_m=0.0, ground_z_m=0.0, battery_pct=80.0, engaged=t >= engage_s,
                            expected_mode=Px4Mode.OFFBOARD, vehicle_mode=Px4Mode.OFFBOARD, armed=True)
            d = sup.step(t, Inputs(s))
            if d.law is None:
                over_at = t
            else:
                ctl = laws[d.law]
                if d.takeover:
                    if d.law == Law.NDI and isinstance(last, RatesCommand):
                        state = ctl.initial_state_from(vs, d.hold, last)
                    else:
                        state = ctl.initial_state(vs, d.hold, thrust=last.thrust if last is not None else None)
                    if d.law == Law(law) and sup.phase.value == "experiment":
                        t_takeover = t
                state, out = ctl.step(state, vs, d.ref, d.inj, dt, d.hold, d.excite)
                if not out.finite:
                    sup.step(t, Inputs(s, finite=False))
                    over_at = t
                else:
                    ref = out.status.reference if out.status is not None else {}
                    c = out.command
                    g = sup.observe(t, guard_sample(t, vs, out, cfg.controller.limits))
                    if g is not None:
                        t_trip = over_at = t
                    else:
                        cmd = last = c
                        if d.seq_phase in (Phase.EXCITE, Phase.RECOVER) and exp.injection == "reference":
                            cc, ff, mm = axis_samples(exp.channel, d.ref, ref, vs, d.hold.yaw_rad if d.hold else 0.0)
                            rec["t"].append(t)
                            rec["cmd"].append(cc)
                            rec["filt"].append(ff)
                            rec["meas"].append(mm)
        if fresh:
            rec["tilt"].append(tilt)
            rec["tilt_t"].append(t)
        if over_at is not None:
            if fresh:
                max_tilt_after = max(max_tilt_after, tilt)
            if t - over_at >= after_s:
                break
            cmd = RatesCommand(0.0, 0.0, 0.0, ht)     # stand-in for PX4's hold after the hand-back
        w = wind.at(plant.state.t_s)
        wind.step(h)
        if delay_steps:
            pipe.append(cmd)
            cmd_now = pipe.pop(0)
        else:
            cmd_now = cmd
        if isinstance(cmd_now, RatesCommand):
            plant.step_rates(cmd_now.roll_rate_rad_s, cmd_now.pitch_rate_rad_s, cmd_now.yaw_rate_rad_s,
                             cmd_now.thrust, w)
        else:
            plant.step_torque(cmd_now.roll, cmd_now.pitch, cmd_now.yaw, cmd_now.thrust, w)
    tracking: dict[str, Any] = {}
    if rec["t"]:
        tracking[exp.channel] = tracking_metrics(rec["t"], rec["cmd"], rec["filt"], rec["meas"], smooth_hz=2.0).as_dict()
    assert sup.outcome is not None, "the flight did not end within its time budget"
    return InProcessResult(sup.outcome, list(sup.events), t_takeover, t_trip, max_tilt, max_tilt_after, tracking,
                           dict(sup.guard.peaks), rec)


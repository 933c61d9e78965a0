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
from dataclasses import dataclass, field
from typing import Any

from ..config import Config
from ..control import Controller, HoldPoint, RatesCommand
from ..control.baseline import BaselineController
from ..experiments import Experiment, Phase, Sequencer
from ..metrics import axis_samples, tracking_metrics
from ..model import Model
from ..safety import SafetyInput, apply_overrides
from ..safety.guard import GuardSample
from ..sim import NoiseParams, Plant, PlantParams, QuadXParams, QuadXPlant, measure
from ..sim.wind import Wind, WindParams, from_direction
from .policy import Inputs, Law, Outcome, PolicyConfig, Supervisor

__all__ = ["InProcessResult", "fly_in_process"]

OFFBOARD = 6 << 16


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
    rec: dict[str, list[float]] = field(default_factory=dict)


def _tilt(vs) -> float:
    return math.degrees(math.acos(max(-1.0, min(1.0, math.cos(vs.roll_rad) * math.cos(vs.pitch_rad)))))


def fly_in_process(cfg: Config, model: Model, exp: Experiment, *, vehicle: str = "antx",
                   truth: Model | None = None, quadx: QuadXParams | None = None, law: str = "ndi",
                   seed: int = 1, noise: bool = True, wind_m_s: float = 0.0, wind_from_deg: float = 0.0,
                   engage_s: float = 1.0, altitude_m: float = 10.0, after_s: float = 1.0,
                   hover_thrust: float | None = None) -> InProcessResult:
    """Fly ``exp`` under ``law`` with ``model`` inverted, on ``vehicle`` (``antx``: ``truth`` or
    ``model`` is the plant; ``sih_quadx``: ``quadx`` physics). Returns the outcome and figures.
    ``after_s``: keep simulating this long after the flight is over (PX4's hold is not modelled:
    the plant then gets hover thrust and zero rates, only to read the tilt at the hand-back)."""
    rate = cfg.controller.rate_hz
    if vehicle == "sih_quadx":
        qp = quadx or QuadXParams()
        n_sub = max(1, round(1.0 / (rate * qp.dt_s)))
        plant: Plant = QuadXPlant(qp)
    elif vehicle == "antx":
        pp = PlantParams()
        n_sub = max(1, round(1.0 / (rate * pp.dt_s)))
        plant = Plant(truth or model, pp)
    else:
        raise ValueError(f"vehicle must be 'antx' or 'sih_quadx', got {vehicle!r}")
    dt = 1.0 / rate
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
    vs = measure(plant.vehicle_state(), rng, noise_p)
    sup.set_hold(HoldPoint(vs.x_m, vs.y_m, vs.z_m, vs.yaw_rad))
    laws = {Law.NDI: Controller(cfg.controller, model, ht), Law.BASELINE: BaselineController(cfg.controller, ht)}
    state: Any = None
    last: Any = None
    cmd: Any = RatesCommand(0.0, 0.0, 0.0, ht)
    rec: dict[str, list[float]] = {k: [] for k in ("t", "cmd", "filt", "meas", "tilt", "law")}
    t_takeover = t_trip = None
    max_tilt = max_tilt_after = 0.0
    t = 0.0
    over_at: float | None = None
    steps = round((engage_s + exp.total_s + 15.0) / dt)
    for _k in range(steps):
        vs = measure(plant.vehicle_state(), rng, noise_p)
        tilt = _tilt(vs)
        if over_at is None:
            max_tilt = max(max_tilt, tilt)
            s = SafetyInput(now_s=t, state=vs, attitude_age_s=dt, position_age_s=dt, engage_x_m=0.0, engage_y_m=0.0,
                            ground_z_m=0.0, battery_pct=80.0, engaged=t >= engage_s, expected_mode=OFFBOARD,
                            vehicle_mode=OFFBOARD, armed=True)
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
                    d = sup.step(t, Inputs(s, finite=False))
                    over_at = t
                else:
                    ref = out.status.reference if out.status is not None else {}
                    c = out.command
                    if isinstance(c, RatesCommand):
                        sat = max(abs(c.roll_rate_rad_s), abs(c.pitch_rate_rad_s)) >= 0.995 * cfg.controller.limits.max_rate_rad_s
                    else:
                        sat = max(abs(c.roll), abs(c.pitch)) >= 0.995 * cfg.controller.limits.max_torque
                    g = sup.observe(t, GuardSample(t, vs.p_rad_s, vs.q_rad_s, ref.get("roll_f_rad", vs.roll_rad) - vs.roll_rad,
                                                   ref.get("pitch_f_rad", vs.pitch_rad) - vs.pitch_rad, sat))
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
            rec["tilt"].append(tilt)
        else:
            max_tilt_after = max(max_tilt_after, tilt)
            if t - over_at >= after_s:
                break
            cmd = RatesCommand(0.0, 0.0, 0.0, ht)     # stand-in for PX4's hold after the hand-back
        for _ in range(n_sub):
            w = wind.at(plant.state.t_s)
            wind.step(plant.params.dt_s)
            if isinstance(cmd, RatesCommand):
                plant.step_rates(cmd.roll_rate_rad_s, cmd.pitch_rate_rad_s, cmd.yaw_rate_rad_s, cmd.thrust, w)
            else:
                plant.step_torque(cmd.roll, cmd.pitch, cmd.yaw, cmd.thrust, w)
        t += dt
    tracking: dict[str, Any] = {}
    if rec["t"]:
        tracking[exp.channel] = tracking_metrics(rec["t"], rec["cmd"], rec["filt"], rec["meas"], smooth_hz=2.0).as_dict()
    assert sup.outcome is not None, "the flight did not end within its time budget"
    return InProcessResult(sup.outcome, list(sup.events), t_takeover, t_trip, max_tilt, max_tilt_after, tracking,
                           dict(sup.guard.peaks), rec)


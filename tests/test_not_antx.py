"""Safe and right on a PX4 quad that is not the ANT-X (sih_quadx: PX4 SIH's default quadrotor).

In process (antx_offboard.supervisor.inprocess: the daemon's supervisor, laws and guard on the
emulator's plants, no sockets): the limit cycle the ANT-X model's ideal-rate-loop rates stage
flew on real PX4 SIH is reproduced with the guard off, and handed back within 0.5 s of onset
with it on; the baseline law completes the whole catalogue on both vehicles; the NDI with a
sih_quadx model flies the doublets; the guard raises no false alarm over the catalogue on the
ANT-X at 1 sigma mismatch in 5 m/s wind. End to end over UDP (the real daemon and emulator, in
lockstep): the issue's `fly --experiment doublet_u --vehicle sih_quadx` with the default model
(with the attitude gains tripled: in process); the baseline on sih_quadx over UDP, with the motor
outputs and rotor geometry in its log: tests/test_ident_sih_loop.py's identification flights.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from e2e import read_log, run_fly

from antx_offboard.files import experiment_names, load_config, load_experiment, load_model
from antx_offboard.paths import default_model_path
from antx_offboard.supervisor import Outcome
from antx_offboard.supervisor.inprocess import fly_in_process

SIH_MODEL = Path(default_model_path()).parent / "sih_quadx.yaml"


@pytest.fixture(scope="module")
def cfg():
    return load_config()


@pytest.fixture(scope="module")
def antx():
    return load_model(default_model_path())


@pytest.fixture(scope="module")
def sih():
    return load_model(SIH_MODEL)


def _ideal(cfg):
    """Today's rates stage before this change: Table 5 integrated once over an ideal rate loop."""
    return replace(cfg, controller=replace(cfg.controller, rates_stage="ideal"))


def _guard_off(cfg):
    return replace(cfg, guard=replace(cfg.guard, enabled=False))


def _tripled(cfg):
    g = cfg.controller.gains
    big = {ax: replace(getattr(g, ax), kp=3 * getattr(g, ax).kp, ki=3 * getattr(g, ax).ki, kd=3 * getattr(g, ax).kd)
           for ax in ("roll", "pitch")}
    return replace(cfg, controller=replace(cfg.controller, gains=replace(g, **big)))


# --------------------------------------------------------------------------- the limit cycle


def test_ideal_rates_stage_on_sih_limit_cycles_with_the_guard_off(cfg, antx):
    # GIVEN the ANT-X model and the ideal-rate-loop rates stage on the SIH quad, guard off
    r = fly_in_process(_guard_off(_ideal(cfg)), antx, load_experiment("doublet_u"), vehicle="sih_quadx")
    # THEN it does not fly: a sustained oscillation the soft/hard limits end, not the guard
    assert r.outcome != Outcome.COMPLETED and r.t_trip_s is None
    assert r.max_tilt_deg > 15.0
    assert not any(e.kind == "loss_of_control" for e in r.events)


def test_ideal_rates_stage_on_sih_handed_back_by_the_guard_within_half_a_second(cfg, antx):
    r = fly_in_process(_ideal(cfg), antx, load_experiment("doublet_u"), vehicle="sih_quadx")
    assert r.outcome == Outcome.UNSTABLE
    assert r.t_trip_s is not None and r.t_takeover_s is not None
    # the oscillation grows from the NDI's take-over (doubling about every 0.25 s); its onset is
    # taken where it becomes visible: the tilt first past 5 deg (noise floor 0.5 deg, the
    # limit cycle it grows into +-19 deg): handed back within 0.5 s of that
    onset = next(t for t, tl in zip(r.rec["tilt_t"], r.rec["tilt"]) if tl > 5.0)
    assert onset > r.t_takeover_s
    assert r.t_trip_s - onset <= 0.5
    assert r.max_tilt_deg < 30.0
    (ev,) = [e for e in r.events if e.kind == "loss_of_control"]
    assert ev.message.startswith("loss of control:")


@pytest.mark.parametrize("variant", ["default", "tripled"])
def test_antx_model_on_sih_flies_the_doublet_or_hands_back_never_a_limit_cycle(cfg, antx, variant):
    c = cfg if variant == "default" else _tripled(cfg)
    r = fly_in_process(c, antx, load_experiment("doublet_u"), vehicle="sih_quadx")
    assert r.max_tilt_deg < 30.0
    if r.outcome == Outcome.COMPLETED:
        assert r.tracking["u"]["overshoot_pct"] < 20.0
    else:
        assert r.outcome == Outcome.UNSTABLE and r.t_trip_s - r.t_takeover_s <= 1.0


# --------------------------------------------------------------------------- the baseline law


#: the identification experiments under the baseline on sih_quadx are flown end to end over UDP
#: (lockstep, noise) by tests/test_ident_sih_loop.py, which asserts they complete with no event
SIH_BY_UDP = ("long_sweep", "lat_sweep", "dir_prbs", "vert_prbs")


@pytest.mark.parametrize("vehicle, experiment",
                         [(v, e) for v in ("antx", "sih_quadx") for e in experiment_names()
                          if not (v == "sih_quadx" and e in SIH_BY_UDP)])
def test_baseline_completes_every_catalogue_experiment(cfg, antx, vehicle, experiment):
    r = fly_in_process(cfg, antx, load_experiment(experiment), vehicle=vehicle, law="baseline")
    assert r.outcome == Outcome.COMPLETED, [(e.kind, e.message) for e in r.events]
    assert not any(e.kind == "loss_of_control" for e in r.events)


# --------------------------------------------------------------------------- NDI on its own model


@pytest.mark.parametrize("experiment", ["doublet_u", "doublet_v", "doublet_w", "yaw_doublet"])
def test_ndi_with_the_sih_model_flies_the_doublets(cfg, sih, experiment):
    r = fly_in_process(cfg, sih, load_experiment(experiment), vehicle="sih_quadx")
    assert r.outcome == Outcome.COMPLETED, [(e.kind, e.message) for e in r.events]
    assert not any(e.kind == "loss_of_control" for e in r.events)
    (m,) = r.tracking.values()
    assert m["overshoot_pct"] < 10.0, m


# --------------------------------------------------------------------------- no false alarms


@pytest.mark.parametrize("output", ["rates", "torque"])
@pytest.mark.parametrize("experiment", experiment_names())
def test_guard_quiet_over_the_catalogue_on_antx_with_mismatch_and_wind(cfg, antx, output, experiment):
    c = replace(cfg, controller=replace(cfg.controller, output=output))
    truth = antx.perturbed(np.random.default_rng(7), scale=1.0)
    r = fly_in_process(c, antx, load_experiment(experiment), truth=truth, wind_m_s=5.0, wind_from_deg=270.0, seed=3)
    trips = [e.message for e in r.events if e.kind == "loss_of_control"]
    assert not trips
    assert r.outcome == Outcome.COMPLETED, [(e.kind, e.message) for e in r.events]


# --------------------------------------------------------------------------- end to end over UDP


def _check_never_limit_cycles(r, log):
    s = r.summary
    att = log["/vehicle/attitude"]
    tilt = [math.degrees(math.acos(max(-1.0, min(1.0, math.cos(m["roll_rad"]) * math.cos(m["pitch_rad"])))))
            for _lt, _pt, m in att]
    modes = [m["mode"] for _lt, _pt, m in log["/vehicle/status"]]
    assert "OFFBOARD" in modes and "AUTO.LOITER" in modes[modes.index("OFFBOARD"):], modes[-5:]
    # the flight part, up to the hand-back: never past 30 deg
    t_end = max(pt for _lt, pt, _m in log["/command"])
    flown = [tl for (_lt, pt, _m), tl in zip(att, tilt) if pt <= t_end]
    assert max(flown) < 30.0
    if s["outcome"] == "completed":
        assert s["tracking"]["u"]["overshoot_pct"] < 20.0, s["tracking"]
    else:
        assert s["outcome"] == "unstable", s
        assert [e for e in s["safety_events"] if e["kind"] == "loss_of_control"]
        laws = [(pt, m.get("law")) for _lt, pt, m in log["/command"]]
        t_ndi = next(pt for pt, law in laws if law == "ndi")
        t_trip = next(pt for _lt, pt, m in log["/safety/event"] if m["kind"] == "loss_of_control")
        assert (t_trip - t_ndi) / 1e9 <= 1.0
        # climbed under the baseline first
        assert laws[0][1] == "baseline"


@pytest.mark.parametrize("variant", ["default"])   # tripled: in process, above
def test_fly_doublet_u_on_sih_quadx_with_the_antx_model(tmp_path: Path, variant):
    args = ["--experiment", "doublet_u", "--vehicle", "sih_quadx", "--lockstep", "--no-land"]
    if variant == "tripled":
        d = yaml.safe_load(Path(default_model_path()).parent.parent.joinpath("default.yaml").read_text())
        for ax in ("roll", "pitch"):
            d["controller"]["gains"][ax] = {k: 3 * v for k, v in d["controller"]["gains"][ax].items()}
        cfg_path = tmp_path / "tripled.yaml"
        cfg_path.write_text(yaml.safe_dump(d))
        args += ["--config", str(cfg_path)]
    r = run_fly(*args, log_dir=tmp_path)
    assert r.summary.get("outcome") in ("completed", "unstable"), (r.summary, r.stderr[-2000:])
    # warned before take-off: the ANT-X model is probably not this vehicle (hover 0.50 vs 0.41)
    lines = r.stderr.splitlines()
    (warn,) = [x for x in lines if "model probably not this vehicle" in x]
    assert "MPC_THR_HOVER is 0.50" in warn and "g/|Z_d| = 0.41" in warn
    assert lines.index(warn) < next(i for i, x in enumerate(lines) if "armed" in x)
    _check_never_limit_cycles(r, read_log(r.summary["log"]))
    if r.summary["outcome"] == "unstable":
        assert r.returncode == 1 and "loss of control" in r.stderr


def test_fly_refuses_the_ndi_when_the_preflight_analysis_finds_it_unstable(tmp_path: Path):
    # GIVEN gains that make the nominal torque-stage loop unstable (yaw angle P 40 on the
    # yaw-rate PI: the analysis's spectral radius 1.011)
    d = yaml.safe_load(Path(default_model_path()).parent.parent.joinpath("default.yaml").read_text())
    d["controller"]["output"] = "torque"
    d["controller"]["gains"]["yaw"] = {"kp": 40.0}
    cfg_path = tmp_path / "bad.yaml"
    cfg_path.write_text(yaml.safe_dump(d))
    r = run_fly("--experiment", "doublet_w", "--lockstep", "--no-land", "--config", str(cfg_path), log_dir=tmp_path)
    # THEN one line naming the channel, exit non-zero, nothing armed or engaged
    assert r.returncode == 1
    (line,) = [x for x in r.stderr.splitlines() if x.startswith("antx-offboard: error:")]
    assert "UNSTABLE (channel yaw" in line and "--controller baseline" in line
    assert "armed" not in r.stderr and "OFFBOARD engaged" not in r.stderr and "handed back" not in r.stderr

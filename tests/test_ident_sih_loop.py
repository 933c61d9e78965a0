"""The loop fly -> identify -> fly on a vehicle whose truth is physics (sih_quadx: PX4 SIH's
default quadrotor), the real daemon against the emulator in lockstep with sensor noise on:

1. the four identification experiments flown under the baseline law (rates stage; the input
   rebuilt from the motor outputs and the CA_ROTOR* geometry the daemon logs);
2. `antx-offboard identify` on the four logs into one model file (with its rate_loop block);
3. the NDI doublets flown with that model (doublet_u by the daemon over UDP, all four in process).

Independent reference: the control derivatives computed by hand from the SIH physics and PX4's
allocation (configs/models/sih_quadx.yaml comments): L_d = M_d = 4 (1/sqrt 2) l T / I =
113.137 rad/s^2, N_d = 4 Q / Izz = 13.333 rad/s^2, Z_d = -4 T / m = -20 m/s^2.
Flights run two at a time (two cores)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from e2e import ENV, fly_cmd, read_log  # noqa: E402

from antx_offboard.files import load_config, load_experiment, load_model  # noqa: E402
from antx_offboard.supervisor import Outcome  # noqa: E402
from antx_offboard.supervisor.inprocess import fly_in_process  # noqa: E402

pytestmark = [pytest.mark.timeout(1800), pytest.mark.xdist_group("ident_sih_loop")]

L_T = 0.2 * 5.0
PHYSICS = {"M_d": 4 * L_T / math.sqrt(2) / 0.025, "L_d": 4 * L_T / math.sqrt(2) / 0.025,
           "N_d": 4 * 0.1 / 0.030, "Z_d": -4 * 5.0 / 1.0}
IDENT = ("long_sweep", "lat_sweep", "dir_prbs", "vert_prbs")
DOUBLETS = ("doublet_u", "doublet_v", "doublet_w", "yaw_doublet")


def _fly_pairs(runs: list[list[str]], log_dir: Path) -> list[dict]:
    """Fly ``runs`` (fly arguments each), two processes at a time; their JSON summaries."""
    out: list[dict] = []
    for i in range(0, len(runs), 2):
        procs = [subprocess.Popen(fly_cmd(*a, "--lockstep", "--no-land", "--json", "--log-dir", str(log_dir)),
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
                                  stdin=subprocess.DEVNULL) for a in runs[i:i + 2]]
        for p in procs:
            so, se = p.communicate(timeout=900)
            s = json.loads(so) if so.strip() else {}
            s["_stderr"] = se[-2000:]
            out.append(s)
    return out


@pytest.fixture(scope="module")
def identified(tmp_path_factory) -> tuple[Path, list[dict]]:
    logs = tmp_path_factory.mktemp("sih_ident")
    # at a 100 Hz control rate (the emulator's physics stays at 250 Hz): 2.5x fewer ticks to fly
    flights = _fly_pairs([["--experiment", e, "--vehicle", "sih_quadx", "--controller", "baseline",
                           "--rate", "100"] for e in IDENT], logs)
    for e, s in zip(IDENT, flights):
        assert s.get("outcome") == "completed", (e, s)
    model = logs / "sih_identified.yaml"
    p = subprocess.run([sys.executable, "-m", "antx_offboard", "identify", *(s["log"] for s in flights),
                        "--skip", "5", "--out", str(model), "--json"],
                       capture_output=True, text=True, env=ENV, timeout=600, stdin=subprocess.DEVNULL)
    assert p.returncode == 0, p.stderr[-2000:]
    return model, flights


def test_baseline_identification_flights_log_what_identify_needs(identified):
    _model, flights = identified
    for s in flights:
        assert s["law"] == "baseline" and not s["safety_events"]
    # the baseline on sih_quadx end to end (was tests/test_not_antx.py's own doublet_v flight):
    # only the baseline commanded, and the motor outputs and the rotor geometry are in the log
    log = read_log(flights[0]["log"])
    assert {m.get("law") for _lt, _pt, m in log["/command"]} == {"baseline"}
    assert log["/vehicle/actuator_outputs"] and len(log["/vehicle/actuator_outputs"][0][2]["outputs"]) == 4
    params = log["/vehicle/params"][0][2]["params"]
    assert params["MPC_THR_HOVER"] == pytest.approx(0.5) and "CA_ROTOR0_PX" in params


def test_identified_control_derivatives_within_10_pct_of_the_physics(identified):
    model_path, _ = identified
    m = load_model(model_path)
    for k, truth in PHYSICS.items():
        got = m.value(k)
        assert got == pytest.approx(truth, rel=0.10), (k, got, truth)
    # and the rate loop was identified on this vehicle, not carried over from the start model
    # (the ANT-X's 20 ms roll loop): SIH's is a ~0.05 s lag plus ~0.03 s delay
    rl = m.rate_loop
    assert rl is not None
    assert 0.05 < rl.roll.tau_s.value + rl.roll.delay_s.value < 0.15
    assert 0.05 < rl.pitch.tau_s.value + rl.pitch.delay_s.value < 0.15
    assert m.meta["identification"]["axes"]["roll"]["log"].endswith("lat_sweep.mcap")


def test_ndi_on_the_identified_model_flies_the_doublets(identified, tmp_path):
    # doublet_u by the real daemon over UDP (it reads the model file and checks it against the
    # vehicle); the four doublets in process on the same physics (sih_quadx, no sockets)
    model_path, _ = identified
    (s,) = _fly_pairs([["--experiment", "doublet_u", "--vehicle", "sih_quadx", "--model", str(model_path)]],
                      tmp_path)
    assert s.get("outcome") == "completed", s
    assert not [x for x in s["safety_events"] if x["kind"] == "loss_of_control"]
    assert s["tracking"]["u"]["overshoot_pct"] < 10.0, s["tracking"]
    # identified on this vehicle: no "model probably not this vehicle" warning
    assert "probably not this vehicle" not in s["_stderr"]
    model, cfg = load_model(model_path), load_config()
    for e in DOUBLETS:
        r = fly_in_process(cfg, model, load_experiment(e), vehicle="sih_quadx")
        assert r.outcome == Outcome.COMPLETED, (e, [(x.kind, x.message) for x in r.events])
        assert not [x for x in r.events if x.kind == "loss_of_control"]
        (m,) = r.tracking.values()
        assert m["overshoot_pct"] < 10.0, (e, m)


def test_the_identified_model_loads_unchanged_in_emulate_and_analyze(identified):
    from e2e import EmulatorProcess, free_udp_port

    model_path, _ = identified
    p = subprocess.run([sys.executable, "-m", "antx_offboard", "analyze", "--model", str(model_path),
                        "--samples", "20", "--json", "--no-plots"],
                       capture_output=True, text=True, env=ENV, timeout=300, stdin=subprocess.DEVNULL)
    assert p.returncode == 0, p.stderr[-2000:]
    rep = json.loads(p.stdout)
    assert rep["nominal"]["stable"] is True and rep["monte_carlo"]["samples"] == 20
    # the antx vehicle of the emulator flies it as its truth: it starts and reports ready
    emu = EmulatorProcess(free_udp_port(), free_udp_port(), ("--lockstep", "--model", str(model_path))).start()
    emu.stop()

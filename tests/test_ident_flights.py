"""Done-when of the identification issue on the ANT-X emulator: a truth that is not the default
model (every parameter changed by 10-30 %), the real daemon flying the four identification
experiments in the torque stage, lockstep, sensor noise on (the emulator's default), then
`antx-offboard identify` on the logs with validation flights of a second seed.

Each experiment is flown once per seed for the module (8 lockstep flights, two at a time): seed 1
the catalogue experiment (for the fit, and the catalogue's end-to-end flight of it), seed 2 for
validation (a PRBS cut to one period)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

sys.path.insert(0, str(Path(__file__).parent))
from e2e import ENV, UDP_STAGE, EmulatorProcess, check_catalogue_flight, fly_cmd, free_udp_port

from antx_offboard.files import load_model  # noqa: E402
from antx_offboard.model.params import AXES, model_to_dict  # noqa: E402
from antx_offboard.paths import default_model_path, experiments_dir  # noqa: E402

EXPERIMENTS = ("long_sweep", "lat_sweep", "dir_prbs", "vert_prbs")
#: truth / default per parameter: each changed by 10-30 %, up and down (Y_p is 0 in the default
#: model: a percentage of zero is zero, it stays 0)
FACTORS = {"X_u": 1.2, "X_q": 0.8, "X_d": 1.15, "M_u": 0.85, "M_q": 1.25, "M_d": 1.2,
           "Y_v": 1.2, "Y_p": 1.0, "Y_d": 0.85, "L_v": 1.15, "L_p": 0.8, "L_d": 0.85,
           "N_r": 1.2, "N_d": 0.8, "Z_w": 1.25, "Z_d": 1.1}
#: eight flights in the module fixture: more than the default per-test time-out
pytestmark = [pytest.mark.timeout(1500), pytest.mark.xdist_group("ident_flights")]

WITHIN_10_PCT = ("M_d", "L_d", "N_d", "Z_d", "N_r", "Z_w", "M_q", "L_p")


@pytest.fixture(scope="module")
def truth(tmp_path_factory) -> Path:
    d = yaml.safe_load(default_model_path().read_text())
    for axis in AXES:
        for k, v in d[axis].items():
            v["value"] = v["value"] * FACTORS[k]
    d["name"] = "truth"
    p = tmp_path_factory.mktemp("truth") / "truth.yaml"
    p.write_text(yaml.safe_dump(d, sort_keys=False))
    return p


def _start(experiment: str, seed: int, truth: Path, log_dir: Path):
    ours, gcs = free_udp_port(), free_udp_port()
    # the validation flights (seed 2) at a 100 Hz control rate: VAF compares the model's
    # response to the logged input with the logged output, whatever flew it (2.5x fewer ticks)
    rate = ("--rate", "100") if seed == 2 else ()
    # t = 0 held for the daemon's set-up (as fly's bundled emulator): the same flights every run
    emu = EmulatorProcess(ours, gcs, ("--lockstep", "--start-hold", "10", "--seed", str(seed),
                                      "--model", str(truth))).start()
    proc = subprocess.Popen(
        fly_cmd("--experiment", experiment, "--connect", f"udpin://127.0.0.1:{ours}",
                "--takeoff", "--lockstep", "--no-land", "--output", "torque", *rate,
                "--log-dir", str(log_dir), "--json"),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, stdin=subprocess.DEVNULL)
    return emu, proc


def _fly_pair(runs: list[tuple[str, int, Path]], truth: Path) -> list[dict]:
    """Lockstep flights of the daemon (default model) against emulators flying ``truth``, two at
    a time (two cores); their JSON summaries. A link that never came up (no HEARTBEAT: the free
    port was taken by another process on this shared machine before the daemon bound it) is
    retried once on new ports."""
    started = [_start(e, seed, truth, d) for e, seed, d in runs]
    out = []
    for (e, seed, d), (emu, proc) in zip(runs, started):
        try:
            so, se = proc.communicate(timeout=600)
        finally:
            emu.close()
        if proc.returncode == 3 and "no HEARTBEAT" in se:
            for stale in d.glob("*.mcap"):      # the failed attempt's log (it records the error)
                stale.unlink()
            emu, proc = _start(e, seed, truth, d)
            try:
                so, se = proc.communicate(timeout=600)
            finally:
                emu.close()
        assert proc.returncode == 0, se[-2000:]
        out.append(json.loads(so))
    return out


def _validation(experiment: str, d: Path) -> str:
    """The validation flight's experiment: a PRBS cut to one period (it repeats: the same
    spectrum; VAF 99.6-99.9 % as with two), a sweep as in the catalogue (cut to 30 s it dwells
    too briefly at low frequency: VAF on u and v fell to 80-86 %)."""
    raw = yaml.safe_load((experiments_dir() / f"{experiment}.yaml").read_text())
    if raw["signal"]["type"] != "prbs":
        return experiment
    raw["signal"]["periods"] = 1
    p = d / f"{experiment}.yaml"
    p.write_text(yaml.safe_dump(raw, sort_keys=False))
    return str(p)


@pytest.fixture(scope="module")
def flights(truth, tmp_path_factory) -> dict[tuple[str, int], Path]:
    """Per experiment: the estimation flight (seed 1, the catalogue experiment) and a validation
    flight (seed 2; a PRBS cut to one period), flown at the same time."""
    out, summaries = {}, {}
    vdir = tmp_path_factory.mktemp("validation")
    for e in EXPERIMENTS:
        runs = [(e, 1, tmp_path_factory.mktemp(f"{e}_s1")),
                (_validation(e, vdir), 2, tmp_path_factory.mktemp(f"{e}_s2"))]
        for (_e, seed, d), s in zip(runs, _fly_pair(runs, truth)):
            (log,) = d.glob(f"*_{e}.mcap")
            out[(e, seed)] = log
            summaries[(e, seed)] = s
    out["summaries"] = summaries
    return out


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_identification_flight_is_a_complete_catalogue_flight(flights, experiment):
    # the catalogue's sweeps and PRBS flown end to end over UDP (torque stage, e2e.UDP_STAGE):
    # the checks every catalogue flight gets (tests/test_fly_e2e.py for the doublets)
    assert UDP_STAGE[experiment] == "torque"
    s = flights["summaries"][(experiment, 1)]
    check_catalogue_flight(s, experiment, "torque")


@pytest.fixture(scope="module")
def identified(flights, tmp_path_factory) -> tuple[dict, Path]:
    out = tmp_path_factory.mktemp("model") / "identified.yaml"
    est = [str(flights[(e, 1)]) for e in EXPERIMENTS]
    val = [a for e in EXPERIMENTS for a in ("--validate", str(flights[(e, 2)]))]
    # --skip 5: the first seconds of the excitation still carry the end of the take-off (w and
    # z settling); with them the lateral fit is biased (Y_v -5 %, 3.5 sigma), without them every
    # parameter is within 1.2 sigma over the whole 0.5-15 Hz sweep
    p = subprocess.run([sys.executable, "-m", "antx_offboard", "identify", *est, *val,
                        "--skip", "5", "--out", str(out), "--json"],
                       capture_output=True, text=True, env=ENV, timeout=300)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout), out


#: The reported sigmas are Cramer-Rao bounds: lower bounds, optimistic when the residuals are
#: not white (turbulence, the rate loop's unmodelled lag). Measured on the long_sweep flight of
#: this truth, t = 0 held, seeds 1, 3, 4, 5: X_d off by 4.2, 2.6, 1.0 and 1.4 of its bounds
#: (-9.6, +5.8, +2.3, -3.0 %), about 2.5x the spread the bound claims; X_q 1.5, 1.7, 0.4, 0.2.
#: Maine & Iliff put real errors at 2-5 CR bounds. So: 3 sigma of twice the bound.
CR_FACTOR = 2.0


def test_every_excited_parameter_within_3_sigma_of_the_truth(identified, truth):
    res, _ = identified
    t = load_model(truth)
    off = {}
    for k, e in res["parameters"].items():
        sigma = CR_FACTOR * abs(e["value"]) * e["sigma_pct"] / 100.0
        n = abs(e["value"] - t.value(k)) / sigma
        off[k] = round(n, 2)
    assert all(n <= 3.0 for n in off.values()), off


def test_control_derivatives_and_damping_within_10_pct(identified, truth):
    res, _ = identified
    t = load_model(truth)
    err = {k: abs(res["parameters"][k]["value"] / t.value(k) - 1.0) * 100 for k in WITHIN_10_PCT}
    assert all(v < 10.0 for v in err.values()), err


def test_vaf_above_90_pct_on_the_validation_flights(identified):
    res, _ = identified
    assert set(res["validation"]) == {"q", "u", "p", "v", "r", "w"}
    assert all(v["vaf_pct"] > 90.0 for v in res["validation"].values()), res["validation"]
    assert all(v["vaf_pct"] > 90.0 for v in res["fit"].values()), res["fit"]


def test_model_file_loads_unchanged_with_every_axis_and_provenance(identified, flights):
    res, path = identified
    assert res["model_file"] == str(path)
    written = yaml.safe_load(path.read_text())
    model = load_model(path)
    assert model_to_dict(model) == written
    for k, e in res["parameters"].items():
        assert model.value(k) == e["value"]
    ident = model.meta["identification"]
    assert set(ident["axes"]) == set(AXES)
    assert ident["axes"]["longitudinal"]["log"] == str(flights[("long_sweep", 1)])
    assert ident["axes"]["longitudinal"]["band_hz"][1] <= 15.0
    assert ident["skip_s"] == 5.0
    assert res["band_hz"]["directional"] is None

"""`identify` on small synthetic logs (no flights): the quad-X allocation inversion, the input
reconstructed from `/vehicle/actuator_outputs`, and the one-line errors on bad logs."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer

sys.path.insert(0, str(Path(__file__).parent))
from flightlog_fixtures import METADATA, flight_events  # noqa: E402

from antx_offboard.cli import main  # noqa: E402
from antx_offboard.errors import LogError  # noqa: E402
from antx_offboard.flightlog.ident_data import ACTUATOR_OUTPUTS, read_ident_data  # noqa: E402
from antx_offboard.ident import IdentError  # noqa: E402
from antx_offboard.ident.allocation import invert_allocation, rotors_from_params  # noqa: E402
from antx_offboard.model.allocation import Rotor, allocation_matrix  # noqa: E402

#: PX4 quad-X (airframe 10040 numbering): front-right, rear-left, front-left, rear-right
QUADX = {"CA_ROTOR_COUNT": 4,
         "CA_ROTOR0_PX": 1.0, "CA_ROTOR0_PY": 1.0, "CA_ROTOR0_KM": 0.05,
         "CA_ROTOR1_PX": -1.0, "CA_ROTOR1_PY": -1.0, "CA_ROTOR1_KM": 0.05,
         "CA_ROTOR2_PX": 1.0, "CA_ROTOR2_PY": -1.0, "CA_ROTOR2_KM": -0.05,
         "CA_ROTOR3_PX": -1.0, "CA_ROTOR3_PY": 1.0, "CA_ROTOR3_KM": -0.05}
S = np.sqrt(0.5)
#: by hand: pinv of the effectiveness rows (-CT py, CT px, CT KM, -CT) has orthogonal columns
#: +-1/(4 CT) ...; PX4's normalization scales roll/pitch by sqrt(|c|^2 / (n/2)) -> 1/sqrt(2),
#: yaw by its largest element -> 1, thrust by its mean absolute element -> 1.
MIX_BY_HAND = np.array([[-S, S, 1.0, 1.0], [S, -S, 1.0, 1.0], [S, S, -1.0, 1.0],
                        [-S, -S, -1.0, 1.0]])


def test_quadx_allocation_matches_the_hand_calculation():
    mix = allocation_matrix(rotors_from_params(QUADX))
    np.testing.assert_allclose(mix, MIX_BY_HAND, atol=1e-12)


def test_inverting_a_hand_made_allocation_gives_the_torques_back():
    rng = np.random.default_rng(0)
    torques = np.column_stack([rng.uniform(-0.1, 0.1, (50, 3)), rng.uniform(0.3, 0.6, 50)])
    motors = torques @ MIX_BY_HAND.T
    np.testing.assert_allclose(invert_allocation(motors, MIX_BY_HAND), torques, atol=1e-12)
    # a hexa-X mix is not square: least squares still inverts it exactly
    hexa = tuple(Rotor(np.cos(a), np.sin(a), 0.05 * (-1) ** i)
                 for i, a in enumerate(np.radians([30, 90, 150, 210, 270, 330])))
    mix6 = allocation_matrix(hexa)
    np.testing.assert_allclose(invert_allocation(torques @ mix6.T, mix6), torques, atol=1e-10)


def test_missing_rotor_parameter_is_a_one_line_error():
    bad = dict(QUADX)
    del bad["CA_ROTOR2_KM"]
    with pytest.raises(IdentError, match="CA_ROTOR2_KM missing"):
        rotors_from_params(bad, "x.mcap")


# --------------------------------------------------------------------------- synthetic logs


def _write(path: Path, events, metadata: dict, extra: list | None = None) -> Path:
    """An MCAP with JSON channels written by the mcap library itself (not our writer)."""
    with open(path, "wb") as f:
        w = Writer(f)
        w.start("antx-offboard", "test")
        sid = w.register_schema("json", "jsonschema", b"{}")
        ch: dict[str, int] = {}
        seq: dict[str, int] = {}
        msgs = [(lt, name, msg, pt) for kind, name, msg, lt, pt in events if kind == "msg"]
        msgs += extra or []
        for lt, name, msg, pt in sorted(msgs, key=lambda m: m[0]):
            if name not in ch:
                ch[name] = w.register_channel(name, "json", sid)
                seq[name] = 0
            seq[name] += 1
            w.add_message(ch[name], lt, json.dumps(msg).encode(), pt, seq[name])
        for k, v in metadata.items():
            w.add_metadata(k, {a: (b if isinstance(b, str) else json.dumps(b))
                               for a, b in (v if isinstance(v, dict) else {"yaml": v}).items()})
        w.finish()
    return path


def _torque_stage(events):
    for kind, name, msg, lt, pt in events:
        if name == "/command":
            msg = {**msg, "output": "torque"}
        yield kind, name, msg, lt, pt


def _without_excite(events):
    for kind, name, msg, lt, pt in events:
        if name == "/excitation":
            continue
        if name == "/experiment/phase" and msg["phase"] == "excite":
            msg = {**msg, "phase": "recover"}
        yield kind, name, msg, lt, pt


def _errors(capsys, argv: list[str]) -> str:
    rc = main(["identify", *argv])
    err = capsys.readouterr().err
    assert rc != 0
    lines = [x for x in err.splitlines() if x.strip()]
    assert len(lines) == 1, err
    return lines[0]


def test_rates_stage_log_without_actuator_outputs_is_a_one_line_error(tmp_path, capsys):
    events = [e for e in flight_events(raw=False) if e[1] != "/vehicle/actuator_outputs"]
    p = _write(tmp_path / "rates.mcap", events, METADATA)
    line = _errors(capsys, [str(p)])
    assert "rates-stage log without /vehicle/actuator_outputs" in line and str(p) in line


def test_log_without_excitation_window_is_a_one_line_error(tmp_path, capsys):
    p = _write(tmp_path / "noexc.mcap", _without_excite(_torque_stage(flight_events(raw=False))),
               METADATA)
    assert "no excitation window" in _errors(capsys, [str(p)])


def test_axis_the_log_did_not_excite_is_a_one_line_error(tmp_path, capsys):
    p = _write(tmp_path / "long.mcap", _torque_stage(flight_events(raw=False)), METADATA)
    line = _errors(capsys, [str(p), "--axis", "lat"])
    assert "did not excite the lateral axis" in line and "longitudinal" in line


def test_window_too_short_is_a_one_line_error(tmp_path, capsys):
    # settle 3 s, then 0.6 s of excitation before the log ends
    p = _write(tmp_path / "short.mcap", _torque_stage(flight_events(seconds=3.6, raw=False)),
               METADATA)
    assert "too short" in _errors(capsys, [str(p)])


def test_bad_band_argument_is_a_one_line_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["identify", "x.mcap", "--band", "5,1"])
    assert e.value.code == 2
    assert "FMIN < FMAX" in capsys.readouterr().err


def test_input_reconstructed_from_actuator_outputs(tmp_path):
    # GIVEN a rates-stage flight whose vehicle logged its motor commands and CA_ROTOR* geometry
    events = list(flight_events(raw=False))
    rng = np.random.default_rng(4)
    extra, applied = [], []
    for kind, name, msg, lt, pt in events:
        if name == "/command":
            tq = np.array([0.01 * rng.standard_normal(), 0.02 * np.sin(msg["t_s"] * 7.0),
                           0.005 * rng.standard_normal(), 0.41])
            applied.append(tq)
            motors = MIX_BY_HAND @ tq
            extra.append((lt - 1000, ACTUATOR_OUTPUTS,
                          {"t_s": msg["t_s"], "time_usec": pt // 1000, "active": 4,
                           "outputs": [float(m) for m in motors]}, pt))
    meta = {**METADATA, "parameters": {k: str(v) for k, v in QUADX.items()}}
    p = _write(tmp_path / "rates_ao.mcap", events, meta, extra)
    # WHEN its longitudinal window is read
    d = read_ident_data(p)
    # THEN the input is the applied pitch torque (trim removed), not the rate setpoint on
    # /command
    assert d.input_source == "actuator_outputs"
    data = d.data["longitudinal"]
    pitch = np.array(applied)[:, 1]
    t_cmd = np.arange(len(pitch)) / 250.0
    ref = np.interp(data.t + 3.0, t_cmd, pitch)  # the window starts at the excite phase (3 s)
    ref = ref - np.median(pitch[: 3 * 250])
    np.testing.assert_allclose(data.u, ref, atol=2e-4)


def test_rates_log_without_rotor_parameters_is_a_one_line_error(tmp_path):
    events = list(flight_events(raw=False))
    extra = [(lt - 1000, ACTUATOR_OUTPUTS, {"t_s": msg["t_s"], "active": 4,
                                           "outputs": [0.4, 0.4, 0.4, 0.4]}, pt)
             for kind, name, msg, lt, pt in events if name == "/command"]
    p = _write(tmp_path / "rates_noparams.mcap", events, METADATA, extra)
    with pytest.raises(LogError, match="no CA_ROTOR"):
        read_ident_data(p)


def test_identify_writes_json_model_and_report(tmp_path, capsys):
    # GIVEN a torque-stage longitudinal sweep log (synthetic plant, not the thesis structure)
    p = _write(tmp_path / "20251213T115640Z_long_sweep.mcap",
               _torque_stage(flight_events(raw=False)), METADATA)
    out, rep = tmp_path / "m" / "ident.yaml", tmp_path / "rep"
    # WHEN identified into a model file, a report and JSON
    rc = main(["identify", str(p), "--out", str(out), "--report", str(rep), "--json"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    # THEN the JSON has the documented keys, with the names of the model file
    assert res["axis"] == "longitudinal" and res["model_file"] == str(out)
    assert set(res["parameters"]) == {"X_u", "X_q", "X_d", "M_u", "M_q", "M_d"}
    assert set(res["parameters"]["M_d"]) >= {"value", "unit", "sigma_pct"}
    assert set(res["fit"]) == {"q", "u"} and set(res["fit"]["q"]) == {"vaf_pct", "nrmse"}
    assert len(res["band_hz"]) == 2
    # AND the model file loads unchanged, other axes from the start model, provenance in meta
    import yaml

    from antx_offboard.files import load_model
    from antx_offboard.model.params import model_to_dict
    from antx_offboard.paths import default_model_path

    m = load_model(out)
    assert model_to_dict(m) == yaml.safe_load(out.read_text())
    assert m.value("M_d") == res["parameters"]["M_d"]["value"]
    assert m.value("N_r") == load_model(default_model_path()).value("N_r")
    assert m.meta["identification"]["axes"]["longitudinal"]["log"] == str(p)
    # AND the report has the frequency response, the time history and the summary
    names = {f.name for f in rep.iterdir()}
    assert {"longitudinal_frequency.png", "longitudinal_time.png", "identification.md"} <= names
    assert "| M_d" in (rep / "identification.md").read_text()


def test_rate_loop_from_a_rates_stage_log_into_the_rate_loop_block(tmp_path, capsys):
    # GIVEN the synthetic rates-stage flight: pitch rate follows its setpoint through
    # q += (q_sp - q) dt / 0.04 each 4 ms tick, i.e. a discrete pole 0.9 = exp(-dt / tau) with
    # tau = -0.004 / ln(0.9) = 0.038 s (and the new value logged with the setpoint: no delay)
    p = _write(tmp_path / "rates.mcap", flight_events(raw=False), METADATA)
    out = tmp_path / "rl.yaml"
    rc = main(["identify", str(p), "--axis", "rate", "--out", str(out), "--json"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    assert res["axis"] == ["roll", "pitch", "yaw"]
    tau = res["parameters"]["rate_loop.pitch.tau_s"]["value"]
    assert 0.030 < tau < 0.046, tau
    assert res["parameters"]["rate_loop.pitch.delay_s"]["value"] < 0.004
    from antx_offboard.files import load_model

    m = load_model(out)
    assert m.rate_loop is not None and m.rate_loop.pitch.tau_s.value == tau


def test_skip_drops_the_start_of_the_excitation_window(tmp_path):
    p = _write(tmp_path / "long.mcap", _torque_stage(flight_events(raw=False)), METADATA)
    full = read_ident_data(p).data["longitudinal"]
    cut = read_ident_data(p, skip_s=2.0).data["longitudinal"]
    assert len(full.u) - len(cut.u) == 500  # 2 s of 250 Hz ticks
    np.testing.assert_allclose(cut.u, full.u[500:])

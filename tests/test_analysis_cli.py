"""`antx-offboard analyze` end to end in process (small sample counts)."""

from __future__ import annotations

import json

import yaml

from antx_offboard.cli import main
from antx_offboard.paths import default_config_path, default_model_path


def _run(tmp_path, *args):
    out = tmp_path / "out"
    rc = main(["analyze", "--out", str(out), *args])
    return rc, out


def test_report_keys_and_files(tmp_path, capsys):
    rc, out = _run(tmp_path, "--output", "torque", "--samples", "20", "--json")
    assert rc == 0
    r = json.loads(capsys.readouterr().out)
    assert set(r["nominal"]) >= {"stable", "poles", "margins"}
    assert set(r["monte_carlo"]) >= {"samples", "fraction_stable", "worst_damping"}
    assert set(r["nu_gap"]) >= {"max", "b_pc", "fraction_guaranteed"}
    assert set(r["mu"]) >= {"peak_upper", "peak_lower", "peak_freq_rad_s", "robust",
                            "sigma_scale_limit"}
    assert r["weakest_channel"] == "yaw" and r["nominal"]["stable"] and r["mu"]["robust"]
    assert r["monte_carlo"]["samples"] == 20
    for f in ("report.json", "report.md", "mu.png", "poles.png", "margins.png", "steps.png"):
        assert (out / f).stat().st_size > 0
    assert "Weakest channel: yaw" in (out / "report.md").read_text()


def test_unstable_gains_and_no_sigmas_are_results(tmp_path, capsys):
    cfg = yaml.safe_load(default_config_path().read_text())
    cfg["controller"]["gains"]["roll"]["ki"] = 5000.0  # s^3 + 20 s^2 + 136 s + ki: unstable above 2720
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(cfg))
    model = yaml.safe_load(default_model_path().read_text())
    for axis in ("longitudinal", "lateral", "directional", "vertical"):
        for p in model[axis].values():
            p["sigma_pct"] = 0.0
    model.pop("rate_loop", None)
    (tmp_path / "nosig.yaml").write_text(yaml.safe_dump(model))
    rc, out = _run(tmp_path, "--config", str(tmp_path / "bad.yaml"), "--model",
                   str(tmp_path / "nosig.yaml"), "--output", "torque", "--samples", "10",
                   "--no-plots")
    assert rc == 0
    text = capsys.readouterr().out
    assert "UNSTABLE" in text and "no sigmas" in text
    r = json.loads((out / "report.json").read_text())
    assert not r["nominal"]["stable"] and r["weakest_channel"] == "roll"
    assert r["mu"]["robust"] is False and r["mu"]["peak_upper"] is None


def test_antx_model_ideal_rates_on_sih_is_unstable_and_sih_model_is_stable(tmp_path, capsys):
    sih = str(default_model_path().parent / "sih_quadx.yaml")
    rc, _out = _run(tmp_path, "--rates-stage", "ideal", "--plant", sih, "--samples", "10",
                   "--no-plots", "--json")
    assert rc == 0
    r = json.loads(capsys.readouterr().out)
    assert not r["nominal"]["stable"] and r["weakest_channel"] in ("roll", "pitch")
    rc, _out = _run(tmp_path, "--model", sih, "--samples", "10", "--no-plots", "--json")
    r = json.loads(capsys.readouterr().out)
    assert r["nominal"]["stable"] and r["monte_carlo"]["fraction_stable"] == 1.0


def test_bad_arguments_are_one_line_errors(tmp_path, capsys):
    rc = main(["analyze", "--model", str(tmp_path / "missing.yaml"), "--out", str(tmp_path)])
    assert rc != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing.yaml" in err[0]

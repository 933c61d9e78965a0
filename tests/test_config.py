"""configs/default.yaml and the typed loader."""

from pathlib import Path

import pytest

from antx_offboard.config import Config, config_from_dict
from antx_offboard.errors import ConfigError
from antx_offboard.files import load_config


def test_default_yaml_equals_declared_defaults_and_table5():
    cfg = load_config()
    assert cfg == Config()
    g = cfg.controller.gains
    assert (g.roll.kp, g.roll.ki, g.roll.kd) == (136, 200, 20)
    assert (g.pitch.kp, g.pitch.ki, g.pitch.kd) == (136, 200, 20)
    assert (g.u.kp, g.u.ki) == (1.8, 1) and (g.v.kp, g.v.ki) == (1.8, 1) and (g.w.kp, g.w.ki) == (1.8, 1)
    assert (g.yaw_rate.kp, g.yaw_rate.ki) == (45, 625)


def test_partial_override_keeps_other_defaults():
    cfg = config_from_dict({"controller": {"gains": {"roll": {"kp": 100}}}})
    assert cfg.controller.gains.roll.kp == 100 and cfg.controller.gains.roll.ki == 200


@pytest.mark.parametrize(
    "data, field",
    [
        ({"safety": {"tilt_soft_deg": "steep"}}, "safety.tilt_soft_deg"),
        ({"safety": {"tilt_sofft_deg": 3}}, "safety.tilt_sofft_deg"),
        ({"controller": {"output": "servo"}}, "controller.output"),
        ({"controller": {"rate_hz": 5}}, "controller.rate_hz"),
        ({"safety": {"tilt_soft_deg": 50, "tilt_hard_deg": 40}}, "safety.tilt_hard_deg"),
        ({"vehicle": {"hover_thrust": "guess"}}, "vehicle.hover_thrust"),
        ({"link": {"sysid": 1.5}}, "link.sysid"),
        ({"controller": {"law": "pid"}}, "controller.law"),
        ({"controller": {"rates_stage": "fast"}}, "controller.rates_stage"),
        ({"controller": {"baseline": {"roll_p": 20}}}, "controller.baseline.roll_p"),
        ({"controller": {"baseline": {"xy_vel_p": "x"}}}, "controller.baseline.xy_vel_p"),
        ({"controller": {"baseline": {"tilt_max_deg": 0.5}}}, "controller.baseline.tilt_max_deg"),
        ({"controller": {"baseline": {"yaw_weightt": 0.5}}}, "controller.baseline.yaw_weightt"),
    ],
)
def test_bad_fields_give_one_line_errors(tmp_path: Path, data, field):
    import yaml

    f = tmp_path / "cfg.yaml"
    f.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as exc:
        load_config(f)
    assert str(exc.value).startswith(f"{f}: {field}:") and "\n" not in str(exc.value)


def test_missing_config_file(tmp_path: Path):
    with pytest.raises(ConfigError, match="config file not found"):
        load_config(tmp_path / "missing.yaml")


def test_law_rates_stage_and_baseline_defaults():
    c = load_config().controller
    assert (c.law, c.rates_stage) == ("ndi", "inversion")
    assert (c.baseline.roll_p, c.baseline.pitch_p, c.baseline.yaw_p) == (6.5, 6.5, 2.8)
    cfg = config_from_dict({"controller": {"baseline": {"roll_p": 5.0}}})
    assert cfg.controller.baseline.roll_p == 5.0 and cfg.controller.baseline.pitch_p == 6.5
